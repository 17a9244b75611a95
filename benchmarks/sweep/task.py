"""One sweep task: draw a build, calibrate it three ways, measure its ripple.

Runs on a dask worker (or anywhere): it imports :mod:`allocator`, :mod:`plants` and the
commutation benchmark's models, never dask or pyarrow, and returns plain rows.

Per draw (:func:`run_task`):

1. Tolerances :math:`\\delta_k \\sim N(0, \\sigma_c)`, :math:`o_k \\sim N(0, \\sigma_o)`,
   :math:`g_k - 1 \\sim N(0, \\sigma_g)` of :meth:`Tolerances.draw` at the level's σ's,
   on the default true plant, with every imperfection of
   :class:`~plants.maglev.true_params.Imperfections` at σ × level (per-coil shapes from
   one set of cached shape tables, the lab's chain, the amplifier drift).
2. The calibrations of :class:`~plants.maglev.calibrated.CalibratedModels`: section V
   (crossings and offset ratios) and the lab-grade fitted profile (the chain calibrated
   against reference masses and a touch-down, 23 040 readings at four clearances, grown
   per coil to the cross-validated rank), each with its own load-cell noise seed.
3. For each scheme and model: the §V constant wrench (10 N, 10 N, 0) along the whole
   stroke every :data:`~benchmarks.sweep.spec.RIPPLE_STEP` at 2 mm, through the
   amplifiers into the true plant; RMS and peak of true minus demanded wrench.
4. With ``closed_loop``: the fast move of ``coilbench commutation`` with each model.
"""

from __future__ import annotations

import functools
import os
import socket
import time
from dataclasses import replace
from typing import Any

import numpy as np

from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.calibrated import CalibratedModels
from plants.maglev.calibration import LabSettings
from plants.maglev.control import simulate
from plants.maglev.true import TrueMaglevActuator
from plants.maglev.true_params import Imperfections, Tolerances, TrueMaglevParameters

from ..commutation.true import ripple_metrics, setpoints
from ..constants import CLEARANCE, WRENCH
from .spec import MODELS, RIPPLE_STEP, TaskSpec, draw_seeds, scheme_key, sigmas

__all__ = ["SPEED_ENV", "noop", "run_task", "warm_up", "worker_name"]


@functools.lru_cache(maxsize=1)
def _devices() -> tuple[LinearMaglevActuator, TrueMaglevParameters]:
    """The nominal commutation model and the default true-plant parameters (per process)."""
    return LinearMaglevActuator(), TrueMaglevParameters()


def worker_name() -> str:
    """``host:pid`` of the process running the task."""
    return f"{socket.gethostname()}:{os.getpid()}"


#: Environment variables that decide a worker's speed (reported with the runtime).
SPEED_ENV = ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def warm_up() -> dict[str, str | None]:
    """Import everything, build the coil table and run one small task, before any timing.

    Returns the worker's name and its :data:`SPEED_ENV` variables.
    """
    run_task(TaskSpec(0, 1.0, 0, (5,), False))  # first plans, fit, compiled kernel: untimed
    return {"worker": worker_name(), **{k: os.environ.get(k) for k in SPEED_ENV}}


def noop(x: int) -> int:
    """A task that does nothing: its round trip is the engine's own overhead."""
    return x


def _stroke_grid(act: LinearMaglevActuator, n: int) -> np.ndarray:
    lo, hi = act.scheme(n).stroke
    k = int(np.ceil((hi - lo) / RIPPLE_STEP)) + 1
    return np.linspace(lo, hi, k)


def run_task(task: TaskSpec) -> dict[str, Any]:
    """Run one draw; return ``{"rows": [...], "task_s": float, "worker": str}``.

    Rows carry the key, draw and metric columns of :mod:`benchmarks.sweep.spec`, one
    per (scheme in ``task.schemes``, model in :data:`~benchmarks.sweep.spec.MODELS`).

    Raises
    ------
    AllocatorError
        Whatever the calibration or the commutation raises for this build (e.g. a coil
        whose Fx crossing has the wrong sign at a large level): the engine records it.
    """
    t0 = time.perf_counter()
    act, base = _devices()
    sig = sigmas(task.level, base)
    scaled = replace(
        base,
        coil_offset_std=sig["coil_offset_std_m"],
        amp_offset_std=sig["amp_offset_std_A"],
        amp_gain_std=sig["amp_gain_std"],
    )
    seed_tol, seed_cal, seed_fit = draw_seeds(task.root_seed, task.level, task.draw)
    tol = Tolerances.draw(scaled, seed_tol)
    # every imperfection of issue 24 at the level (σ × level), drawn from the build's seed;
    # the fitted model is the lab-grade one (chain calibrated, four clearances, grown)
    imperfections = Imperfections().scaled(task.level)
    plant = TrueMaglevActuator(base, tol, seed=seed_tol, imperfections=imperfections)
    com = CalibratedModels.build(
        act,
        plant,
        calibration_seed=seed_cal,
        fit_seed=seed_fit,
        oracle=False,
        lab=LabSettings(),
    )
    com.compiled = False  # rows independent of a compiler and its cache, to the last bit
    drawn = {
        "tolerance_seed": seed_tol,
        "coil_offset_rms_m": float(np.sqrt(np.mean(tol.coil_offsets**2))),
        "amp_offset_rms_A": float(np.sqrt(np.mean(tol.amp_offsets**2))),
        "amp_gain_error_rms": float(np.sqrt(np.mean((tol.amp_gains - 1.0) ** 2))),
    }
    rows = []
    for n in task.schemes:
        x = _stroke_grid(act, n)
        fast = setpoints(act, n, CLEARANCE)[1] if task.closed_loop else None
        for name in MODELS:
            err = com.true_wrench(name, n, x, CLEARANCE, WRENCH) - WRENCH
            row: dict[str, Any] = {
                **scheme_key(task, n),
                "model": name,
                **drawn,
                **ripple_metrics(err),
            }
            row.update(_fast_move(com, act, plant, name, n, fast))
            rows.append(row)
    return {"rows": rows, "task_s": time.perf_counter() - t0, "worker": worker_name()}


def _fast_move(
    com: CalibratedModels,
    act: LinearMaglevActuator,
    plant: TrueMaglevActuator,
    name: str,
    n: int,
    fast: Any,
) -> dict[str, float | None]:
    keys = ("fast_x_rms_m", "fast_x_peak_m", "fast_z_peak_m", "fast_theta_peak_rad")
    if fast is None:
        return dict.fromkeys(keys)
    m = simulate(plant, act, fast, n, plan=com.plan(name, n)).metrics()
    return {
        "fast_x_rms_m": m["x_rms_um"] * 1e-6,
        "fast_x_peak_m": m["x_peak_um"] * 1e-6,
        "fast_z_peak_m": m["z_peak_um"] * 1e-6,
        "fast_theta_peak_rad": m["theta_peak_urad"] * 1e-6,
    }
