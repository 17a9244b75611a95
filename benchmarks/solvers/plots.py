"""Plots of ``coilbench solvers``: latency per backend, and currents along the scenarios."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from plants.maglev.actuator import LinearMaglevActuator

from ..report import save_figure
from . import scenarios as sc

__all__ = ["currents_plot", "latency_plot"]


def _plt() -> Any:
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def latency_plot(out: Path, results: dict[str, Any], order: Sequence[str]) -> str:
    """latency.png: median and p99 per backend, one series per scenario (in ``order``)."""
    plt = _plt()
    table = results["scenarios"]
    bk = sorted({b for s in table.values() for b in s}, key=lambda b: (b != "closed-form", b))
    fig, ax = plt.subplots(figsize=(10, 4.8))
    for j, sname in enumerate(order):
        if sname not in table:
            continue
        xs, med, p99 = [], [], []
        for k, b in enumerate(bk):
            r = table[sname].get(b)
            if r is None:
                continue
            xs.append(k + (j - 3.5) * 0.08)
            med.append(r["median_us"])
            p99.append(r["p99_us"])
        ax.errorbar(
            xs,
            med,
            yerr=[np.zeros(len(med)), np.array(p99) - np.array(med)],
            fmt="o",
            ms=4,
            capsize=2,
            label=sname,
        )
    ax.set_yscale("log")
    ax.set_xticks(range(len(bk)))
    ax.set_xticklabels(bk, rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("solve time per sample [µs] (median, bar to p99)")
    ax.set_title("Latency per backend and scenario (persistent Allocator.solve_arrays)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=4)
    save_figure(fig, out / "latency.png")
    return "latency.png"


def _stroke_currents(ax: Any, sname: str, title: str, s: sc.Scenario, i: Any) -> None:
    """One maglev scenario's currents (per coil) along the stroke, the peak box dotted."""
    x_lo, x_hi = LinearMaglevActuator().scheme(sc.N_ACTIVE).stroke
    x_mm = np.linspace(x_lo * 1e3, x_hi * 1e3, len(s.samples))
    if i is not None:
        full = np.zeros((i.shape[0], 10))
        for j, smp in enumerate(s.samples):
            full[j, smp.coils] = i[j]
        for c in range(full.shape[1]):
            if np.any(full[:, c] != 0):
                ax.plot(x_mm, full[:, c], lw=1.0, label=f"coil {c + 1}")
    if sname == "peak_limit_short":
        env = np.max(np.array([sm.upper for sm in s.samples]), axis=1)
        ax.plot(x_mm, env, color="0.5", lw=0.6, ls=":")
        ax.plot(x_mm, -env, color="0.5", lw=0.6, ls=":")
    ax.set_xlabel("translator position $p_x$ [mm]")
    ax.set_ylabel("current [A]")
    ax.set_title(f"{sname}: {title}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=5)


def _fast_move_currents(ax: Any, fm: sc.Scenario) -> None:
    """``fast_move``: DAQP's currents over time with the slew-binding fraction."""
    t = np.asarray(fm.info["t"]) * 1e3
    i_full = np.asarray(fm.info["currents_daqp"])
    for c in range(i_full.shape[1]):
        if np.any(i_full[:, c] != 0):
            ax.plot(t[: i_full.shape[0]], i_full[:, c], lw=1.0, label=f"coil {c + 1}")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("current [A]")
    ax.set_title(
        f"fast_move: {sc.FAST_SUPPLY:g} V slew window + 10 A peak (DAQP); "
        f"slew binds on {100 * fm.info['slew_binding_fraction']:.1f} % of samples"
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=5)


def currents_plot(out: Path, scen: dict[str, sc.Scenario], curr: dict[str, Any]) -> str:
    """currents.png: the sweep (closed form), the short peak box (DAQP) and the fast move."""
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(9, 9.5))
    for ax, sname, title in (
        (axes[0], "sweep", "no limits (closed form)"),
        (axes[1], "peak_limit_short", f"|i_k| <= d_k·{sc.PEAK_SHORT} A (DAQP, exact priority)"),
    ):
        _stroke_currents(ax, sname, title, scen[sname], curr.get(sname))
    _fast_move_currents(axes[2], scen["fast_move"])
    fig.tight_layout()
    save_figure(fig, out / "currents.png")
    return "currents.png"
