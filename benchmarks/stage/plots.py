"""Plots of ``coilbench stage`` like the paper's Figs. 5-13."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from plants.dual_coil.stage import DualCoilStage

from ..report import save_figure
from .experiments import MODES, RES_HOLD, RES_PRE

__all__ = ["COLOR", "LABEL", "plots"]

LABEL = {
    "macro": "macro only",
    "macro_micro": "macro + micro (paper)",
    "allocation": "allocation split",
}
COLOR = {"macro": "tab:red", "macro_micro": "tab:blue", "allocation": "tab:green"}


_QUICK_TRACKING = ("sine_0.5mm_1Hz",)


def _dec(n: int, quick: bool) -> slice:
    """A stride that thins ``n`` points to about 1500 (``quick``) or 6000."""
    return slice(None, None, max(1, n // (1500 if quick else 6000)))


def _plt() -> Any:
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _tracking_plot(
    out: Path, name: str, sims: dict[str, Any], start: float, quick: bool, dpi: int
) -> str:
    """tracking_<name>.png: reference and positions per mode, and the scored tracking error."""
    fig, (ax1, ax2) = _plt().subplots(2, 1, figsize=(8, 5.6))
    ref = sims["macro"]
    sl = _dec(ref.t.size, quick)
    ax1.plot(ref.t[sl], ref.reference[sl] * 1e3, "k", lw=1.0, label="reference")
    scale, unit = (1e9, "nm") if name.startswith("step") else (1e6, "µm")
    for mode, sim in sims.items():
        ax1.plot(
            sim.t[sl],
            sim.position[sl] * 1e3,
            color=COLOR[mode],
            lw=0.7,
            ls="--",
            label=LABEL[mode],
        )
        sel = sim.t >= start
        ax2.plot(
            sim.t[sel][_dec(int(sel.sum()), quick)],
            sim.error()[sel][_dec(int(sel.sum()), quick)] * scale,
            color=COLOR[mode],
            lw=0.6,
            label=LABEL[mode],
        )
    ax1.axvspan(start, ref.t[-1], color="0.92", zorder=0)
    ax1.set_ylabel("position [mm]")
    ax1.set_title(f"{name}: tracking (scored window shaded)")
    ax1.legend(fontsize=7, loc="upper right")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel(f"error r − x [{unit}]")
    ax2.set_title("tracking error on the true position")
    ax2.legend(fontsize=7, loc="upper right")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fname = f"tracking_{name}.png"
    save_figure(fig, dpi=dpi, path=out / fname)
    return fname


def _no_force_compensation_plot(out: Path, nofc: Any, dpi: int) -> str:
    """no_force_compensation.png (Fig. 6): macro + micro error with the F-I blocks on and off."""
    sims, start = nofc
    fig, ax = _plt().subplots(figsize=(8, 3.6))
    for (mode, fc), sim in sims.items():
        if mode != "macro_micro":
            continue
        sel = sim.t >= start
        ax.plot(
            sim.t[sel],
            sim.error()[sel] * 1e6,
            lw=0.7,
            label=f"macro + micro, F-I blocks {'on' if fc else 'off (13.5, 0.5 N/A)'}",
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("error [µm]")
    ax.set_title("Fig. 6: 2.5 mm 1 Hz with and without the Force-to-Current blocks")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    save_figure(fig, dpi=dpi, path=out / "no_force_compensation.png")
    return "no_force_compensation.png"


def _resolution_plot(out: Path, resolution: dict[str, Any], dpi: int) -> str:
    """resolution.png (Fig. 13): two staircases, true position per mode."""
    fig, axes = _plt().subplots(1, 2, figsize=(10, 3.8), sharey=False)
    shown = ("10", "50") if "macro:50" in resolution["traces"] else ("10", "100")
    for ax, size in zip(axes, shown, strict=True):
        for mode in MODES:
            sim = resolution["traces"][f"{mode}:{size}"]
            ax.plot(
                sim.t - RES_PRE, sim.position * 1e9, color=COLOR[mode], lw=0.5, label=LABEL[mode]
            )
        ax.plot(sim.t - RES_PRE, sim.reference * 1e9, "k", lw=1.0, label="reference")
        ax.set_xlim(-0.1, 5 * RES_HOLD)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("true position [nm]")
        ax.set_title(f"Fig. 13: {size} nm staircase")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, dpi=dpi, path=out / "resolution.png")
    return "resolution.png"


def _etfe(ident: dict[str, Any], id_traces: dict[str, Any]) -> tuple[Any, Any]:
    """The macro record's empirical transfer function (Hann window, ZOH half-sample shift)."""
    t, force, y = id_traces["macro"]
    n = y.size
    win = np.hanning(n)
    fy, ff = np.fft.rfft(y * win), np.fft.rfft(force * win)
    fr = np.fft.rfftfreq(n, t[1] - t[0])
    band = (fr > ident["macro"]["chirp"]["f0_Hz"]) & (fr < 80.0)
    etfe = fy[band] / ff[band] * np.exp(1j * np.pi * fr[band] * (t[1] - t[0]))
    return fr[band], etfe


def _identification_plot(
    out: Path, ident: dict[str, Any], id_traces: dict[str, Any], dpi: int
) -> str:
    """identification_bode.png (Fig. 8): eq. 20, the identified models and the data."""
    f = np.logspace(-1, 2, 300)
    s = 2j * np.pi * f
    fig, (a1, a2) = _plt().subplots(2, 1, figsize=(7, 5.4), sharex=True)
    paper = 11.11 / (s**2 + 110.9 * s + 18720)
    a1.semilogx(f, 20 * np.log10(np.abs(paper)), "k", lw=2, alpha=0.5, label="eq. 20 (paper)")
    a2.semilogx(f, np.degrees(np.angle(paper)), "k", lw=2, alpha=0.5)
    for coil, res in ident.items():
        h = 1.0 / (res["m_kg"] * s**2 + res["c_Ns_per_m"] * s + res["k_N_per_m"])
        a1.semilogx(f, 20 * np.log10(np.abs(h)), lw=1, ls="--", label=f"identified, {coil} coil")
        a2.semilogx(f, np.degrees(np.angle(h)), lw=1, ls="--")
    fr, etfe = _etfe(ident, id_traces)
    a1.semilogx(
        fr, 20 * np.log10(np.abs(etfe)), ".", ms=1, color="0.5", label="data / force (ETFE)"
    )
    a1.set_ylabel("|X/F| [dB m/N]")
    a2.set_ylabel("phase [deg]")
    a2.set_xlabel("frequency [Hz]")
    a1.set_title("Fig. 8: displacement per applied force")
    a1.legend(fontsize=7)
    for ax in (a1, a2):
        ax.grid(alpha=0.3, which="both")
    save_figure(fig, dpi=dpi, path=out / "identification_bode.png")
    return "identification_bode.png"


def _force_constant_axis(ax: Any, stage: DualCoilStage, coil: str, x: Any) -> None:
    """One coil's force constant: model and true plant, push and pull, and the average."""
    for push, ls in ((True, "-"), (False, "--")):
        word = "push" if push else "pull"
        ax.plot(
            x * 1e3,
            stage.k_curve(coil, x, push),
            ls=ls,
            color="tab:blue",
            label=f"model (F-I block), {word}",
        )
        ax.plot(
            x * 1e3,
            stage.k_curve(coil, x, push, true=True),
            ls=ls,
            color="tab:orange",
            lw=0.8,
            label=f"true plant, {word}",
        )
    ax.axhline(
        stage.params.k_macro if coil == "macro" else stage.params.k_micro,
        color="k",
        lw=0.7,
        label="average (Fig. 6 case)",
    )
    ax.set_xlabel("position [mm]")
    ax.set_ylabel("force constant [N/A]")
    ax.set_title(f"Fig. 5, fitted family: {coil} coil")
    ax.grid(alpha=0.3)


def _force_constants_plot(out: Path, stage: DualCoilStage, dpi: int) -> str:
    """force_constants.png (Fig. 5, fitted family): both coils' force constants along the stroke."""
    x = np.linspace(-stage.params.stroke, stage.params.stroke, 201)
    fig, axes = _plt().subplots(1, 2, figsize=(10, 3.6))
    for ax, coil in zip(axes, ("macro", "micro"), strict=True):
        _force_constant_axis(ax, stage, coil, x)
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, dpi=dpi, path=out / "force_constants.png")
    return "force_constants.png"


def plots(
    out: Path,
    stage: DualCoilStage,
    traces: dict[str, Any],
    nofc: Any,
    resolution: dict[str, Any],
    ident: dict[str, Any],
    id_traces: dict[str, Any],
    quick: bool,
) -> list[str]:
    """Write every PNG into ``out``; returns their names."""
    dpi = 60 if quick else 110
    names = [
        _tracking_plot(out, name, sims, start, quick, dpi)
        for name, (sims, start) in traces.items()
        if not (quick and name not in _QUICK_TRACKING)
    ]
    names.append(_no_force_compensation_plot(out, nofc, dpi))
    names.append(_resolution_plot(out, resolution, dpi))
    names.append(_identification_plot(out, ident, id_traces, dpi))
    names.append(_force_constants_plot(out, stage, dpi))
    return names
