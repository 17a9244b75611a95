"""The plots of ``coilbench planar``: stator maps, currents, tracking errors, ripple."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from plants.maglev.planar.loop import PlanarRun

from ..report import save_figure
from .experiments import REFERENCE, Bench

__all__ = ["plots"]

_DOF = ("x", "y", "z", "rx", "ry", "rz")


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _stator(bench: Bench, run: PlanarRun, out: Path) -> str:
    """The stator at three instants of a move: coils coloured by current, the translator
    footprint, and the schedule's weights as the coil outline's width."""
    plt = _plt()
    from matplotlib.patches import Polygon, Rectangle

    p = bench.params
    tn = p.tau_n
    c, o = bench.model.coil_positions, bench.model.coil_orientations
    ks = [0, int(np.argmax(np.abs(run.currents).sum(axis=1))), run.t.size - 1]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    sched = bench.model.schedule()
    vmax = float(np.abs(run.currents).max())
    cmap = plt.get_cmap("coolwarm")
    for ax, k in zip(axes, ks, strict=True):
        pose = run.pose[k]
        w = sched.weights(pose[None, :])[0]
        for j in range(c.shape[0]):
            hx, hy = (0.75 * tn, 2.25 * tn) if o[j] == 0 else (2.25 * tn, 0.75 * tn)
            i = run.currents[k, j]
            ax.add_patch(
                Rectangle(
                    (c[j, 0] - hx, c[j, 1] - hy),
                    2 * hx,
                    2 * hy,
                    facecolor=cmap(0.5 + 0.5 * i / vmax),
                    edgecolor="k",
                    linewidth=0.3 + 2.0 * w[j],
                )
            )
        a = 0.5 * p.array_side
        rz = pose[5]
        rot = np.array([[np.cos(rz), -np.sin(rz)], [np.sin(rz), np.cos(rz)]])
        sq = (rot @ np.array([[-a, -a], [a, -a], [a, a], [-a, a]]).T).T + pose[:2]
        ax.add_patch(Polygon(sq, fill=False, edgecolor="green", linewidth=2.0))
        sx, sy = p.stator_size
        ax.set_xlim(-sx / 2, sx / 2)
        ax.set_ylim(-sy / 2, sy / 2)
        ax.set_aspect("equal")
        ax.set_title(
            f"t = {run.t[k] * 1e3:.0f} ms, p = ({pose[0] * 1e3:.0f}, {pose[1] * 1e3:.0f}) mm, "
            f"{int((w > 0).sum())} active"
        )
        ax.set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(-vmax, vmax))
    fig.colorbar(sm, ax=axes, label="coil current [A] (outline width: schedule weight)")
    name = "stator_map.png"
    save_figure(fig, out / name)
    return name


def _currents(run: PlanarRun, out: Path) -> str:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4))
    top = np.argsort(-np.abs(run.currents).max(axis=0))[:6]
    for j in top:
        ax.plot(run.t * 1e3, run.currents[:, j], label=f"coil {j}")
    ax.axhline(10.0, color="k", linestyle=":", linewidth=0.8)
    ax.axhline(-10.0, color="k", linestyle=":", linewidth=0.8)
    ax.set_xlabel("t [ms]")
    ax.set_ylabel("current [A]")
    ax.set_title("currents of the six most loaded coils through the x move (±10 A dotted)")
    ax.legend(fontsize=7, ncol=3)
    name = "currents_x.png"
    save_figure(fig, out / name)
    return name


def _errors(runs: dict[str, PlanarRun], out: Path) -> str:
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(14, 6.5), sharex=False)
    for j, ax in enumerate(axes.ravel()):
        for name, run in runs.items():
            scale = 1e6
            ax.plot(run.t * 1e3, run.error[:, j] * scale, label=name, linewidth=0.8)
        lim = REFERENCE["xyz_um"] if j < 3 else REFERENCE["rot_urad"]
        ax.axhline(lim, color="k", linestyle=":", linewidth=0.8)
        ax.axhline(-lim, color="k", linestyle=":", linewidth=0.8)
        ax.set_title(f"{_DOF[j]} error [{'µm' if j < 3 else 'µrad'}]")
        ax.set_xlabel("t [ms]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("tracking error of the centre of mass (dotted: the seed's 30 µm / 100 µrad)")
    fig.tight_layout()
    name = "tracking_errors.png"
    save_figure(fig, out / name)
    return name


def _ripple(traces: dict[str, Any], out: Path) -> str:
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(14, 6.5))
    labels = ("Fx [N]", "Fy [N]", "Fz [N]", "Tx [N·m]", "Ty [N·m]", "Tz [N·m]")
    for j, ax in enumerate(axes.ravel()):
        for name, (poses, err, _) in traces.items():
            s = np.linspace(0.0, 1.0, poses.shape[0])
            ax.plot(s, err[:, j], label=name, linewidth=0.8)
        ax.set_title(f"true − demanded {labels[j]}")
        ax.set_xlabel("fraction of the sweep")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    name = "ripple.png"
    save_figure(fig, out / name)
    return name


def plots(
    out: Path, bench: Bench, runs: dict[str, PlanarRun], ripple_traces: dict[str, Any]
) -> list[str]:
    """Write every PNG; their names."""
    return [
        _stator(bench, runs["x"], out),
        _currents(runs["x"], out),
        _errors(runs, out),
        _ripple(ripple_traces, out),
    ]
