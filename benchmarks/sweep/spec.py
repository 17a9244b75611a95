"""What a tolerance sweep computes: its size, its tasks, their seeds and their rows.

Plain Python and numpy only (no dask, no pyarrow): the workers import it, and so does
the command before it knows whether the extra is installed.

One task is one draw of the true plant at one tolerance level. Its seeds derive from
the root seed, the level and the draw index alone (:func:`draw_seeds`), so a task's rows
do not depend on which worker runs it, in which order, or in which run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from allocator.errors import ProblemError
from plants.maglev.true_params import TrueMaglevParameters

__all__ = [
    "DRAW_COLUMNS",
    "KEY_COLUMNS",
    "MAX_LEVEL",
    "MAX_SEED",
    "MAX_TASKS",
    "METRIC_COLUMNS",
    "MODELS",
    "RIPPLE_STEP",
    "SCHEME_KEY",
    "SIZES",
    "SWEEP_VERSION",
    "TIMING_COLUMNS",
    "SweepSpec",
    "TaskSpec",
    "draw_seeds",
    "scheme_key",
    "sigmas",
]

#: Bumped whenever a task's rows would change for the same key, so that old rows in a
#: dataset are never mixed with new ones (they are keyed by it).
SWEEP_VERSION = 1
#: The calibrations compared, in the order of ``benchmarks.commutation.models``; the
#: oracle is left out (it is an upper bound, not something a user can run on a build).
MODELS = ("nominal", "section_v", "fitted")
#: [m] position step of the open-loop ripple sweep along each stroke. Fixed (not
#: ``--quick`` dependent) so a quick run's rows are the default run's rows. At 0.1 mm the
#: 5th field harmonic (period 2τn/5 = 8.5 mm) has 85 samples per period. Against a 5 µm
#: sweep (draw 0 of level 1, every scheme and model) the RMS values agree within 0.5 %
#: (Fx 0.14 %, Fz 0.20 %, Ty 0.49 %) and the peaks within 0.45 %, at 1/20 of the cost.
RIPPLE_STEP = 0.1e-3

#: Columns that identify a row: one per (version, root seed, level, draw, scheme,
#: model, closed loop, σ's).
KEY_COLUMNS: dict[str, str] = {
    "sweep_version": "int64",
    "root_seed": "int64",
    "level": "float64",
    "draw": "int64",
    "scheme": "int64",
    "model": "string",
    "closed_loop": "bool",
    "coil_offset_std_m": "float64",
    "amp_offset_std_A": "float64",
    "amp_gain_std": "float64",
}
#: What was drawn (the same for every row of a draw).
DRAW_COLUMNS: dict[str, str] = {
    "tolerance_seed": "int64",
    "coil_offset_rms_m": "float64",
    "amp_offset_rms_A": "float64",
    "amp_gain_error_rms": "float64",
}
#: The measured quantities, SI. The ``fast_*`` columns are null without ``--closed-loop``.
METRIC_COLUMNS: dict[str, str] = {
    "fx_rms_N": "float64",
    "fz_rms_N": "float64",
    "ty_rms_Nm": "float64",
    "fx_peak_N": "float64",
    "fz_peak_N": "float64",
    "ty_peak_Nm": "float64",
    "fast_x_rms_m": "float64",
    "fast_x_peak_m": "float64",
    "fast_z_peak_m": "float64",
    "fast_theta_peak_rad": "float64",
}
#: Where and how long: not part of a row's identity (excluded when runs are compared).
TIMING_COLUMNS: dict[str, str] = {
    "task_s": "float64",
    "worker": "string",
    "run_id": "string",
}


#: The key of one (draw, scheme): every key column but ``model``, in that order.
SCHEME_KEY = tuple(c for c in KEY_COLUMNS if c != "model")


def scheme_key(task: TaskSpec, scheme: int) -> dict[str, Any]:
    """The :data:`SCHEME_KEY` columns of ``task``'s rows for ``scheme``."""
    return {
        "sweep_version": SWEEP_VERSION,
        "root_seed": task.root_seed,
        "level": task.level,
        "draw": task.draw,
        "scheme": scheme,
        "closed_loop": task.closed_loop,
        **sigmas(task.level),
    }


def sigmas(level: float, params: TrueMaglevParameters | None = None) -> dict[str, float]:
    """The tolerance σ's of ``level`` × the defaults of :class:`TrueMaglevParameters`.

    Keys are the σ columns of :data:`KEY_COLUMNS`.
    """
    p = params if params is not None else TrueMaglevParameters()
    return {
        "coil_offset_std_m": level * p.coil_offset_std,
        "amp_offset_std_A": level * p.amp_offset_std,
        "amp_gain_std": level * p.amp_gain_std,
    }


def draw_seeds(root_seed: int, level: float, draw: int) -> tuple[int, int, int]:
    """Seeds of one draw: (tolerances, section V load cell, fit load cell).

    From :class:`numpy.random.SeedSequence` with entropy ``root_seed`` and spawn key
    (level in thousandths, draw): independent streams for every (level, draw), fixed by
    those numbers alone.
    """
    seq = np.random.SeedSequence(root_seed, spawn_key=(_level_key(level), int(draw)))
    a, b, c = (int(v) for v in seq.generate_state(3, dtype=np.uint32))
    return a, b, c


def _level_key(level: float) -> int:
    return round(level * 1000)


@dataclass(frozen=True)
class TaskSpec:
    """One draw to run: its level, index, the schemes wanted and whether to run the loop."""

    root_seed: int
    level: float
    draw: int
    schemes: tuple[int, ...]
    closed_loop: bool

    @property
    def key(self) -> tuple[int, float, int, bool]:
        """(root seed, level, draw, closed loop): the task's identity in the dataset."""
        return (self.root_seed, self.level, self.draw, self.closed_loop)


#: Most tasks (draws x levels) of one sweep: its task list is built in memory (about
#: 160 MB per million tasks, measured with tracemalloc).
MAX_TASKS = 1_000_000
#: Largest tolerance level: at 100 x the default σ's the amplifier-gain σ is 100 %.
MAX_LEVEL = 100.0
#: Root seeds are stored as int64.
MAX_SEED = 2**63 - 1


@dataclass(frozen=True)
class SweepSpec:
    """The size of a sweep (``coilbench sweep`` options).

    Parameters
    ----------
    draws
        Draws per level (>= 1; draws × levels at most :data:`MAX_TASKS`).
    levels
        Multipliers of the default tolerance σ's (in (0, :data:`MAX_LEVEL`], distinct to
        0.001).
    seed
        Root seed (0 to :data:`MAX_SEED`).
    spec
        Ripple specification as a fraction of the per-axis demand (10 N), in (0, 1]: a
        draw passes when max(Fx RMS, Fz RMS) <= spec × 10 N and Ty RMS <= 0.01 N·m.
    closed_loop
        Also run the fast move for every scheme and model.
    schemes
        Active-coil counts (5-10, distinct).
    """

    draws: int
    levels: tuple[float, ...]
    seed: int
    spec: float
    closed_loop: bool
    schemes: tuple[int, ...]

    def __post_init__(self) -> None:
        if self.draws < 1:
            raise ProblemError(f"--draws: must be >= 1, got {self.draws}")
        if not self.levels:
            raise ProblemError("--levels: give at least one level")
        for lv in self.levels:
            if not (math.isfinite(lv) and lv > 0):
                raise ProblemError(f"--levels: each must be finite and > 0, got {lv}")
            if lv > MAX_LEVEL:
                raise ProblemError(
                    f"--levels: each must be <= {MAX_LEVEL:g} (x the default σ's), got {lv}"
                )
        if self.draws * len(self.levels) > MAX_TASKS:
            raise ProblemError(
                f"--draws {self.draws} x {len(self.levels)} levels: at most {MAX_TASKS} tasks "
                "in one sweep"
            )
        keys = [_level_key(lv) for lv in self.levels]
        if len(set(keys)) != len(keys) or min(keys) < 1:
            raise ProblemError(
                f"--levels: must be distinct and >= 0.001 at 0.001 resolution, got {self.levels}"
            )
        if not 0 <= self.seed <= MAX_SEED:
            raise ProblemError(f"--seed: must be in 0..{MAX_SEED} (int64), got {self.seed}")
        if not (math.isfinite(self.spec) and 0 < self.spec <= 1):
            raise ProblemError(
                f"--spec: must be a fraction in (0, 1] of the 10 N demand, got {self.spec}"
            )
        for n in self.schemes:
            if not 5 <= n <= 10:
                raise ProblemError(f"--active: the maglev schemes are 5-10 coils, got {n}")
        if len(set(self.schemes)) != len(self.schemes):
            raise ProblemError(f"--active: each scheme once, got {list(self.schemes)}")

    def tasks(self) -> list[TaskSpec]:
        """Every task of the sweep, level by level, draw by draw."""
        return [
            TaskSpec(self.seed, float(lv), d, self.schemes, self.closed_loop)
            for lv in self.levels
            for d in range(self.draws)
        ]


#: ``coilbench sweep`` sizes, (draws per level, levels): the default and ``--quick``.
SIZES: dict[str, tuple[int, tuple[float, ...]]] = {
    "default": (200, (0.5, 1.0, 2.0)),
    "quick": (25, (1.0, 2.0)),
}
