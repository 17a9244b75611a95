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
    return slice(None, None, max(1, n // (1500 if quick else 6000)))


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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names: list[str] = []
    dpi = 60 if quick else 110
    for name, (sims, start) in traces.items():
        if quick and name not in _QUICK_TRACKING:
            continue
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5.6))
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
        names.append(fname)

    sims, start = nofc
    fig, ax = plt.subplots(figsize=(8, 3.6))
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
    names.append("no_force_compensation.png")

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=False)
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
    names.append("resolution.png")

    f = np.logspace(-1, 2, 300)
    s = 2j * np.pi * f
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5.4), sharex=True)
    paper = 11.11 / (s**2 + 110.9 * s + 18720)
    a1.semilogx(f, 20 * np.log10(np.abs(paper)), "k", lw=2, alpha=0.5, label="eq. 20 (paper)")
    a2.semilogx(f, np.degrees(np.angle(paper)), "k", lw=2, alpha=0.5)
    for coil, res in ident.items():
        h = 1.0 / (res["m_kg"] * s**2 + res["c_Ns_per_m"] * s + res["k_N_per_m"])
        a1.semilogx(f, 20 * np.log10(np.abs(h)), lw=1, ls="--", label=f"identified, {coil} coil")
        a2.semilogx(f, np.degrees(np.angle(h)), lw=1, ls="--")
    t, force, y = id_traces["macro"]
    n = y.size
    win = np.hanning(n)
    fy, ff = np.fft.rfft(y * win), np.fft.rfft(force * win)
    fr = np.fft.rfftfreq(n, t[1] - t[0])
    band = (fr > ident["macro"]["chirp"]["f0_Hz"]) & (fr < 80.0)
    etfe = fy[band] / ff[band] * np.exp(1j * np.pi * fr[band] * (t[1] - t[0]))
    a1.semilogx(
        fr[band], 20 * np.log10(np.abs(etfe)), ".", ms=1, color="0.5", label="data / force (ETFE)"
    )
    a1.set_ylabel("|X/F| [dB m/N]")
    a2.set_ylabel("phase [deg]")
    a2.set_xlabel("frequency [Hz]")
    a1.set_title("Fig. 8: displacement per applied force")
    a1.legend(fontsize=7)
    for ax in (a1, a2):
        ax.grid(alpha=0.3, which="both")
    save_figure(fig, dpi=dpi, path=out / "identification_bode.png")
    names.append("identification_bode.png")

    x = np.linspace(-stage.params.stroke, stage.params.stroke, 201)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, coil in zip(axes, ("macro", "micro"), strict=True):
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
        ax.set_title(f"Fig. 5 stand-in [ESTIMATE]: {coil} coil")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, dpi=dpi, path=out / "force_constants.png")
    names.append("force_constants.png")
    return names
