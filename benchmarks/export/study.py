"""The interpolation error of a commutation table against the exact plan, and its plot."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from allocator.tables import CommutationTable
from plants.maglev.actuator import LinearMaglevActuator

from ..constants import CLEARANCE, WRENCH
from ..report import save_figure

__all__ = ["SWEEP_POSES", "error_plot", "interpolation_error"]

#: Poses of the exact sweep along each stroke.
SWEEP_POSES = 20_001


def interpolation_error(
    act: LinearMaglevActuator,
    n: int,
    steps: tuple[float, ...],
    build: Callable[[float], CommutationTable],
    model: Any = None,
) -> list[dict[str, Any]]:
    """Per grid step: the largest current error of linear and cubic interpolation.

    Along the ``n``-coil stroke at w = [10, 10, 0] N and 2 mm, as a fraction of the
    sweep's peak current (exact: ``plan.run`` of ``model``, default the actuator's).
    """
    x = np.linspace(*act.scheme(n).stroke, SWEEP_POSES)
    poses = np.stack([x, np.full_like(x, CLEARANCE), np.zeros_like(x)], axis=1)
    exact = (
        (act.plan(n) if model is None else act.plan(n, model=model))
        .run(np.broadcast_to(WRENCH, (x.size, 3)), poses)
        .currents
    )
    peak = float(np.abs(exact).max())
    rows = []
    for step in steps:
        tab = build(step)
        row: dict[str, Any] = {"step_mm": step * 1e3, "breakpoints": int(tab.breakpoints[0].size)}
        for method in ("linear", "cubic"):
            approx = tab.interpolate(x[:, None], method) @ WRENCH
            row[method] = float(np.abs(approx - exact).max()) / peak
        rows.append(row)
    return rows


def error_plot(schemes: dict[str, Any], default_step: float, out: Path) -> str:
    """interpolation_error.png: error against the grid step, linear and cubic, per scheme."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5), layout="constrained")
    for j, (n, s) in enumerate(schemes.items()):
        rows = s["interpolation_error"]
        steps = [r["step_mm"] for r in rows]
        c = f"C{j}"
        ax.loglog(steps, [r["linear"] for r in rows], "o-", color=c, label=f"{n} coils, linear")
        ax.loglog(steps, [r["cubic"] for r in rows], "s--", color=c, label=f"{n} coils, cubic")
    ax.axhline(1e-4, color="tab:red", lw=0.8, ls=":", label="1e-4 of the peak current")
    ax.axvline(default_step * 1e3, color="0.4", lw=0.8, ls="-.", label="default grid")
    ax.set_xlabel("grid step along px [mm]")
    ax.set_ylabel("max current error / peak current")
    ax.set_title("Table interpolation against the exact plan (w = [10, 10, 0] N, 2 mm)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    name = "interpolation_error.png"
    save_figure(fig, out / name)
    return name
