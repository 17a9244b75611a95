"""Plots of ``coilbench sweep``: ripple CDFs per scheme, percentiles against level."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..report import save_figure
from .analysis import DEMAND, Columns
from .spec import MODELS, SweepSpec

__all__ = ["cdf_plot", "percentile_plot"]

_COLOURS = {"nominal": "tab:red", "section_v": "tab:blue", "fitted": "tab:green"}
_LABELS = {"nominal": "nominal", "section_v": "section V", "fitted": "fitted"}
_STYLES = ("-", "--", ":", "-.")


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grid(n: int) -> tuple[int, int]:
    cols = min(3, n)
    return (n + cols - 1) // cols, cols


def _label(ax: Any, n: int, xlabel: str, ylabel: str) -> None:
    ax.set_title(f"{n} active coils")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)


def _finish(plt: Any, fig: Any, axes: Any, used: int, path: Path) -> str:
    """Hide the unused panels, add the legend, save ``path``; return its name."""
    for ax in list(axes.flat)[used:]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=6)
    # fixed margins: tight_layout took 1.0 s per figure here, subplots_adjust 2 ms
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.09, top=0.9, wspace=0.28, hspace=0.42)
    save_figure(fig, path)
    plt.close(fig)
    return path.name


def _force(c: Columns) -> np.ndarray:
    return np.asarray(np.maximum(c["fx_rms_N"], c["fz_rms_N"]), dtype=np.float64)


def cdf_plot(c: Columns, spec: SweepSpec, out: Path) -> str:
    """Empirical CDF of max(Fx RMS, Fz RMS) per scheme: models by colour, levels by line."""
    plt = _plt()
    rows, cols = _grid(len(spec.schemes))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False)
    force = _force(c)
    for ax, n in zip(axes.flat, spec.schemes, strict=False):
        for model in MODELS:
            for j, lv in enumerate(spec.levels):
                m = (c["scheme"] == n) & (c["model"] == model) & (c["level"] == lv)
                v = np.sort(force[m])
                if not v.size:
                    continue
                ax.step(
                    v,
                    np.arange(1, v.size + 1) / v.size,
                    where="post",
                    color=_COLOURS[model],
                    ls=_STYLES[j % len(_STYLES)],
                    label=f"{_LABELS[model]}, ×{lv:g}",
                )
        ax.axvline(spec.spec * DEMAND, color="k", lw=0.8, ls=":")
        ax.set_xscale("log")
        _label(ax, n, "max(Fx, Fz) RMS ripple [N]", "fraction of draws")
    fig.suptitle(f"Ripple CDF over draws (dotted: spec {spec.spec * DEMAND:g} N)")
    return _finish(plt, fig, axes, len(spec.schemes), out / "ripple_cdf.png")


def percentile_plot(stats: dict[str, Any], spec: SweepSpec, out: Path) -> str:
    """P50 (dashed) and P95 (solid) of the Fx RMS against tolerance level, per scheme."""
    plt = _plt()
    rows, cols = _grid(len(spec.schemes))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False)
    levels = list(spec.levels)
    for ax, n in zip(axes.flat, spec.schemes, strict=False):
        for model in MODELS:
            for q, ls in ((95, "-"), (50, "--")):
                v = [stats[f"{lv:g}"][str(n)][model][f"fx_rms_p{q}_N"] for lv in levels]
                y = np.array([np.nan if e is None else e for e in v], dtype=np.float64)
                ax.plot(
                    levels, y, ls, marker="o", color=_COLOURS[model], label=f"{_LABELS[model]} P{q}"
                )
        ax.set_yscale("log")
        _label(ax, n, "tolerance level (× default σ)", "Fx RMS ripple [N]")
    return _finish(plt, fig, axes, len(spec.schemes), out / "percentiles.png")
