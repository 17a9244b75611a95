"""Plots of the true-plant part of ``coilbench commutation``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from allocator.arrays import FloatArray
from plants.maglev.control import ClosedLoopResult

from ..report import save_figure

__all__ = ["delay_plot", "readings_plot", "ripple_models_plot", "tracking_plot", "wrench_plot"]

_ROWS = (("Fx [N]", 1.0), ("Fz [N]", 1.0), ("Ty [N·m]", 1.0))
_ERR = (("x error [µm]", 1e6), ("z error [µm]", 1e6), ("θ error [µrad]", 1e6))


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _thin(n: int, limit: int = 4000) -> slice:
    return slice(None, None, max(1, n // limit))


def wrench_plot(
    n: int,
    x: FloatArray,
    predicted: FloatArray,
    raw: FloatArray,
    calibrated: FloatArray,
    out: Path,
) -> str:
    """Predicted vs true wrench along the stroke.

    Before and after calibration.
    """
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True, layout="constrained")
    s = _thin(x.size)
    xm = x[s] * 1e3
    for j, (ax, (label, scale)) in enumerate(zip(axes, _ROWS, strict=True)):
        ax.plot(xm, raw[s, j] * scale, lw=0.9, color="tab:red", label="true, uncalibrated")
        ax.plot(xm, calibrated[s, j] * scale, lw=0.9, color="tab:blue", label="true, calibrated")
        ax.plot(xm, predicted[s, j] * scale, lw=1.4, color="k", ls="--", label="predicted (model)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_title(
        f"{n} active coils: open-loop wrench along the stroke (demand Fx = Fz = 10 N, Ty = 0)"
    )
    axes[0].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[-1].set_xlabel("translator position $p_x$ [mm]")
    name = f"wrench_true_{n}.png"
    save_figure(fig, out / name)
    return name


def tracking_plot(runs: dict[int, dict[str, ClosedLoopResult]], out: Path) -> str:
    """Tracking error vs time for every scheme.

    Slow sweep on top, fast move below.
    """
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), layout="constrained")
    for row, kind in enumerate(("slow", "fast")):
        for n, r in runs.items():
            run = r[kind]
            s = _thin(run.t.size)
            for col, (_label, scale) in enumerate(_ERR):
                axes[row, col].plot(run.t[s], run.error[s, col] * scale, lw=0.8, label=f"{n}")
        for col, (label, _) in enumerate(_ERR):
            ax = axes[row, col]
            ax.set_ylabel(label)
            ax.set_xlabel("time [s]")
            ax.grid(alpha=0.3)
            what = "slow sweep 0.02 m/s" if kind == "slow" else "fast move 14 m/s²"
            ax.set_title(f"{what}", fontsize=9)
    axes[0, 2].legend(title="active", fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle("Closed-loop tracking error on the true plant (calibrated commutation)")
    name = "tracking_error.png"
    save_figure(fig, out / name)
    return name


def delay_plot(n: int, runs: dict[str, ClosedLoopResult], out: Path) -> str:
    """Fast move with and without delay compensation."""
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True, layout="constrained")
    on, off = runs["fast"], runs["fast_uncompensated"]
    axes[0].plot(on.t, np.gradient(on.reference[:, 0], on.t), color="k")
    axes[0].set_ylabel("reference speed [m/s]")
    for j, (label, scale) in enumerate(_ERR):
        ax = axes[j + 1]
        ax.plot(off.t, off.error[:, j] * scale, lw=0.9, color="tab:red", label="uncompensated")
        ax.plot(on.t, on.error[:, j] * scale, lw=0.9, color="tab:blue", label="compensated")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    axes[0].grid(alpha=0.3)
    axes[0].set_title(f"{n} active coils, fast move: commutation delay compensation on/off")
    axes[-1].set_xlabel("time [s]")
    name = f"delay_compensation_{n}.png"
    save_figure(fig, out / name)
    return name


_MODEL_STYLE = {
    "nominal": ("tab:red", "-"),
    "section_v": ("tab:orange", "-"),
    "fitted": ("tab:blue", "-"),
    "oracle": ("k", ":"),
}


def ripple_models_plot(
    curves: dict[int, tuple[FloatArray, dict[str, FloatArray]]], labels: dict[str, str], out: Path
) -> str:
    """Force error magnitude along the stroke per model, one panel per scheme (log scale).

    ``curves[n] = (x, {model: error (k, 3)})``.
    """
    plt = _plt()
    rows = (len(curves) + 2) // 3
    fig, axes = plt.subplots(rows, 3, figsize=(13, 3.4 * rows), layout="constrained", squeeze=False)
    for ax, (n, (x, errors)) in zip(axes.flat, curves.items(), strict=False):
        s = _thin(x.size, 2000)
        for name, err in errors.items():
            color, ls = _MODEL_STYLE.get(name, ("0.5", "-"))
            mag = np.hypot(err[s, 0], err[s, 1])
            ax.semilogy(x[s] * 1e3, np.maximum(mag, 1e-6), lw=0.8, color=color, ls=ls, label=name)
        ax.set_title(f"{n} active coils", fontsize=9)
        ax.set_xlabel("$p_x$ [mm]")
        ax.set_ylabel("|F error| (Fx, Fz) [N]")
        ax.grid(alpha=0.3, which="both")
    for ax in list(axes.flat)[len(curves) :]:
        ax.set_visible(False)
    handles, names = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, [labels.get(k, k) for k in names], loc="outside lower center", ncol=4)
    fig.suptitle("Open-loop force error along the stroke per commutation model (2 mm, 10 N + 10 N)")
    name = "ripple_models.png"
    save_figure(fig, out / name)
    return name


def readings_plot(study: list[dict[str, Any]], budget: int, chosen: int, out: Path) -> str:
    """Held-out force error and fitted ripple against the number of load-cell readings."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    r = [row["readings"] for row in study]
    a1.loglog(r, [row["held_out_max_error_pct"] for row in study], "o-")
    a1.axhline(1.0, color="tab:red", ls="--", lw=0.8, label="limit 1 % of peak")
    a1.set_ylabel("held-out force error, worst coil [% of peak]")
    for n in study[0]["ripple_rms_N"]:
        a2.loglog(r, [row["ripple_rms_N"][n] for row in study], "o-", label=f"{n} coils")
    a2.set_ylabel("fitted open-loop ripple RMS [N]")
    for ax in (a1, a2):
        ax.axvline(budget, color="0.4", ls=":", lw=0.8, label=f"budget {budget}")
        ax.axvline(chosen, color="tab:green", ls="-.", lw=0.8, label=f"protocol {chosen}")
        ax.set_xlabel("load-cell readings")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle("Fit error against the number of readings (2 mm clearance held out)")
    name = "fit_readings.png"
    save_figure(fig, out / name)
    return name
