"""Metrics of ``coilbench solvers``: per-backend runs and the raw-solver comparison.

:func:`run_backend` runs one backend along one scenario in a persistent
:class:`allocator.Allocator` (``solve_arrays``, timed per call) and returns the metrics
of ``solvers/results.json``; :func:`performance` times the persistent allocator against
the raw use of the same solver (its own persistent object, arrays built from Γ, w, d
and the bounds), sample by sample, interleaved.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

import allocator
from allocator import Allocator
from allocator.arrays import FloatArray
from allocator.errors import AllocatorError
from allocator.limits import Amplifier
from plants.maglev.actuator import LinearMaglevActuator

from ..constants import GRAVITY, TRAJECTORY_BATCH, WARM_BLOCK
from ..timing import time_warm_and_interleaved
from . import scenarios as sc
from .compiled_targets import compiled_targets
from .constrained_c import constrained_c_figures
from .model_targets import MODEL_GOALS, model_targets
from .performance import closed_form_performance, constrained_peers
from .planar_targets import PLANAR_GOALS, planar_targets
from .targets import GOALS, engine_targets

__all__ = ["RAW", "TOL", "performance", "run_backend"]

TOL = 1e-6  # [A]


def _met(s: sc.Sample) -> bool:
    """Whether the sample's reference meets its wrench (relative 1e-7)."""
    if s.reference is None:
        return False
    err = float(np.max(np.abs(s.effectiveness @ s.reference - s.wrench)))
    return err <= 1e-7 * max(1.0, float(np.max(np.abs(s.wrench))))


def run_backend(name: str, scen: sc.Scenario, cap: int | None) -> dict[str, Any]:
    """Run one backend along one scenario; its metrics."""
    al = Allocator(name, mode=scen.mode, gamma=scen.gamma)
    samples = scen.samples if cap is None else scen.samples[:cap]
    times: list[float] = []
    ok = 0
    eq_res: list[float] = []
    viol: list[float] = []
    dev: list[float] = []
    iters: list[int] = []
    statuses: dict[str, int] = {}
    currents = []
    perf = time.perf_counter
    for s in samples:
        t0 = perf()
        try:
            res = al.solve_arrays(
                s.effectiveness, s.wrench, s.weights, s.lower, s.upper, s.priority_weights
            )
        except AllocatorError as exc:
            times.append(perf() - t0)
            key = type(exc).__name__
            statuses[key] = statuses.get(key, 0) + 1
            currents.append(np.full(s.weights.shape, np.nan))
            continue
        times.append(perf() - t0)
        statuses[res.status] = statuses.get(res.status, 0) + 1
        i = res.currents
        currents.append(i)
        finite = bool(np.isfinite(i).all())
        v = res.bound_violation if finite else np.inf
        dv = (
            float(np.max(np.abs(i - s.reference))) if finite and s.reference is not None else np.inf
        )
        viol.append(v)
        dev.append(dv)
        if _met(s) and finite:
            eq_res.append(res.relative_wrench_error)
        if res.iterations is not None:
            iters.append(int(res.iterations))
        if res.ok and v <= TOL and dv <= TOL:
            ok += 1
    t_us = np.asarray(times[1:] if len(times) > 1 else times) * 1e6
    n = len(samples)
    return {
        "median_us": float(np.median(t_us)),
        "p99_us": float(np.percentile(t_us, 99)),
        "max_us": float(np.max(t_us)),
        "setup_us": float(times[0] * 1e6),
        "success_rate": ok / n if n else None,
        "max_equality_residual": float(max(eq_res)) if eq_res else None,
        "max_bound_violation": float(max(viol)) if viol else None,
        "max_deviation_from_reference": float(max(dev)) if dev else None,
        "median_iterations": float(np.median(iters)) if iters else None,
        "samples": n,
        "statuses": statuses,
        "_currents": np.array(currents),
    }


# ---- raw solver calls (performance comparison) --------------------------------------------
def _raw_daqp(s0: sc.Sample) -> Callable[[sc.Sample], FloatArray]:
    """DAQP as a user drives it: one persistent model, A and bounds updated per sample."""
    import daqp

    from allocator.backends.daqp_ import DEFAULT_SETTINGS

    m, n = s0.effectiveness.shape
    model = daqp.Model()
    sense = np.zeros(n + m, dtype=np.int32)
    sense[n:] = 5
    bu0 = np.concatenate((np.full(n, np.inf), s0.wrench))
    model.setup(np.eye(n), np.zeros(n), s0.effectiveness, bu0, -bu0, sense)
    model.settings = dict(DEFAULT_SETTINGS)

    def solve(s: sc.Sample) -> FloatArray:
        sq = np.sqrt(s.weights)
        bu = np.concatenate((s.upper / sq, s.wrench))
        bl = np.concatenate((s.lower / sq, s.wrench))
        # the working set reset, as in the backend (DAQP's reuse after an update of A
        # is unreliable, docs/constrained.md)
        model.update(A=s.effectiveness * sq, bupper=bu, blower=bl, sense=sense)
        x, _f, _flag, _info = model.solve()
        return np.asarray(x * sq)

    return solve


def _raw_osqp(s0: sc.Sample) -> Callable[[sc.Sample], FloatArray]:
    """OSQP as a user drives it: one persistent solver, A and bounds updated per sample."""
    import osqp
    import scipy.sparse as sp

    from allocator.backends.osqp_ import DEFAULT_SETTINGS

    m, n = s0.effectiveness.shape
    a = sp.csc_matrix(np.vstack((np.ones((m, n)), np.eye(n))))
    solver = osqp.OSQP()
    big = np.full(m + n, 1e3)
    solver.setup(sp.identity(n, format="csc"), np.zeros(n), a, -big, big, **DEFAULT_SETTINGS)

    def solve(s: sc.Sample) -> FloatArray:
        sq = np.sqrt(s.weights)
        g = s.effectiveness * sq
        ax = np.vstack((g, np.ones((1, n)))).T.ravel()
        lo = np.concatenate((s.wrench, s.lower / sq))
        hi = np.concatenate((s.wrench, s.upper / sq))
        solver.update(Ax=ax, l=lo, u=hi)
        res = solver.solve(raise_error=False)
        return np.asarray(res.x * sq)

    return solve


def _raw_clarabel(s0: sc.Sample) -> Callable[[sc.Sample], FloatArray]:
    """Clarabel as a user drives it: one persistent solver, A and b updated per sample."""
    import clarabel
    import scipy.sparse as sp

    from allocator.backends.clarabel_ import DEFAULT_SETTINGS

    m, n = s0.effectiveness.shape
    eye = np.eye(n)
    st = clarabel.DefaultSettings()
    for k, v in DEFAULT_SETTINGS.items():
        setattr(st, k, v)
    a0 = sp.csc_matrix(np.vstack((np.ones((m, n)), eye, -eye)))
    b0 = np.concatenate((s0.wrench, np.ones(2 * n)))
    cones = [clarabel.ZeroConeT(m), clarabel.NonnegativeConeT(2 * n)]
    solver = clarabel.DefaultSolver(sp.identity(n, format="csc"), np.zeros(n), a0, b0, cones, st)

    def solve(s: sc.Sample) -> FloatArray:
        sq = np.sqrt(s.weights)
        a = sp.csc_matrix(np.vstack((s.effectiveness * sq, eye, -eye)))
        b = np.concatenate((s.wrench, s.upper / sq, -s.lower / sq))
        solver.update(A=a.data, b=b)
        return np.asarray(solver.solve().x) * sq

    return solve


RAW: dict[str, Callable[[sc.Sample], Callable[[sc.Sample], FloatArray]]] = {
    "daqp": _raw_daqp,
    "osqp": _raw_osqp,
    "clarabel": _raw_clarabel,
}


def _closed_form_median_us(samples: list[sc.Sample], passes: int) -> float:
    """Median time of ``Allocator("closed-form").solve_arrays`` over the samples [µs]."""
    perf = time.perf_counter
    cf = Allocator("closed-form")
    cf_t = []
    for _ in range(passes):
        for s in samples:
            t0 = perf()
            cf.solve_arrays(s.effectiveness, s.wrench, s.weights)
            cf_t.append(perf() - t0)
    return float(np.median(cf_t) * 1e6)


def _raw_comparison(
    name: str,
    make: Callable[[sc.Sample], Callable[[sc.Sample], FloatArray]],
    samples: list[sc.Sample],
    passes: int,
) -> dict[str, Any]:
    """One backend: ours (checked, unchecked, with the problem built) against its raw solver."""
    k = len(samples)
    ours = Allocator(name)
    ours_problem = Allocator(name)
    nocheck = Allocator(name)
    raw = make(samples[0])

    def run_ours(j: int) -> allocator.AllocationResult:
        """``solve_arrays`` with its cheap checks."""
        s = samples[j % k]
        return ours.solve_arrays(s.effectiveness, s.wrench, s.weights, s.lower, s.upper)

    def run_raw(j: int) -> object:
        """The solver's own persistent object."""
        return raw(samples[j % k])

    def run_problem(j: int) -> object:
        """``AllocationProblem`` construction + ``Allocator.solve``."""
        s = samples[j % k]
        lim = allocator.Limits(s.lower, s.upper)
        return ours_problem.solve(
            allocator.AllocationProblem(s.effectiveness, s.wrench, s.weights, lim)
        )

    def run_nocheck(j: int) -> object:
        """``solve_arrays(check=False)``."""
        s = samples[j % k]
        return nocheck.solve_arrays(
            s.effectiveness, s.wrench, s.weights, s.lower, s.upper, check=False
        )

    # warm blocks and one call at a time, in rotating order (benchmarks.timing)
    times = time_warm_and_interleaved(
        {"ours": run_ours, "raw": run_raw, "problem": run_problem, "nocheck": run_nocheck},
        passes * k,
        block=WARM_BLOCK,
    )
    worst = max(float(np.max(np.abs(run_ours(j).currents - raw(samples[j])))) for j in range(k))
    return _comparison_figures(times, worst)


def _comparison_figures(times: dict[str, Any], worst: float) -> dict[str, Any]:
    """The figures of one raw comparison from its timings and largest current difference [A]."""
    t_o, t_r = times["ours"], times["raw"]
    return {
        "ours_median_us": t_o["median_us"],
        "raw_median_us": t_r["median_us"],
        "ratio": float(t_o["median_us"]) / float(t_r["median_us"]),
        "ours_p99_us": t_o["p99_us"],
        "raw_p99_us": t_r["p99_us"],
        "ours_interleaved_median_us": t_o["interleaved_median_us"],
        "raw_interleaved_median_us": t_r["interleaved_median_us"],
        "ratio_interleaved": float(t_o["interleaved_median_us"])
        / float(t_r["interleaved_median_us"]),
        "ours_interleaved_p99_us": t_o["interleaved_p99_us"],
        "ours_unchecked_median_us": times["nocheck"]["median_us"],
        "ours_with_problem_construction_median_us": times["problem"]["median_us"],
        "max_difference_A": worst,
        "samples": t_o["samples"],
    }


def _commutation_figures(quick: bool) -> dict[str, Any]:
    """Closed-form commutation: one sample against plain numpy, and the batched throughput."""
    # our fast path against plain numpy (interleaved), and the batched trajectory
    # throughput at 10^5 samples per call (best of 5)
    cf_perf = closed_form_performance(n_samples=500 if quick else 3000, batch=TRAJECTORY_BATCH)
    return {
        "commutation_sample_us": cf_perf["commutation_sample_us"],
        "commutation_sample_p99_us": cf_perf["commutation_sample_p99_us"],
        "trajectory_samples_per_s": cf_perf["trajectory_samples_per_s"],
        "closed_form_commutation": cf_perf,
    }


def _engine_target_figures(quick: bool) -> dict[str, Any]:
    """The engine's targets, and their goal ratios and construction times at the top level."""
    targets = engine_targets(quick)
    out: dict[str, Any] = {"engine_targets": targets}
    for key in (*GOALS, "construction_us"):
        if key in targets:
            out[key] = targets[key]
    models = model_targets(quick)
    out["model_targets"] = models
    for key in MODEL_GOALS:
        out[key] = models[key]
    comp = compiled_targets(quick)
    out["compiled_targets"] = comp
    for key in (
        "compiled_ratio",
        "fitted_compiled_ratio",
        "compiled_samples_per_s",
        "compiled_step_ratio",
        "compiled_step_us",
    ):
        if key in comp:
            out[key] = comp[key]
    planar = planar_targets(quick)
    out["planar_targets"] = planar
    for key in PLANAR_GOALS:
        if key in planar:
            out[key] = planar[key]
    return out


class _Trajectory:
    """The constrained-commutation trajectory: 12 V slew window, hover plus 20 N, 1 m/s."""

    def __init__(self, quick: bool) -> None:
        self.act = act = LinearMaglevActuator()
        x0, x1 = act.scheme(sc.N_ACTIVE).stroke
        p = act.params
        self.amp = Amplifier(p.peak_current, sc.FAST_SUPPLY, p.resistance, p.inductance)
        self.k = kp = 100 if quick else 800
        xp = np.linspace(x0 + 0.1 * (x1 - x0), x1 - 0.1 * (x1 - x0), kp)
        self.wrenches = np.tile([20.0, p.mass * GRAVITY, 0.0], (kp, 1))
        self.twists = np.tile([1.0, 0.0, 0.0], (kp, 1))
        self.poses = np.stack([xp, np.full(kp, sc.CLEARANCE), np.zeros(kp)], axis=1)


def _constrained_path_us(tr: _Trajectory) -> dict[str, float]:
    """Wall time per sample of ``Plan.run`` along the trajectory (DAQP, OSQP) [µs]."""
    # Plan.run: Γ, weights, peak and slew boxes, one persistent solver
    perf = time.perf_counter
    kp, wp, poses, vp = tr.k, tr.wrenches, tr.poses, tr.twists
    path_us: dict[str, float] = {}
    for name in ("daqp", "osqp"):
        if name not in allocator.available_backends():
            continue
        for j in (5, kp):  # the first call imports the solver and sets it up
            t0 = perf()
            plan = tr.act.plan(sc.N_ACTIVE, name, amplifier=tr.amp)
            plan.run(wp[:j], poses[:j], vp[:j])
        path_us[name] = (perf() - t0) / kp * 1e6
    return path_us


def _constrained_step_us(tr: _Trajectory) -> dict[str, Any] | None:
    """The same samples one ``Plan.step`` at a time (the real-time loop), DAQP; None without it."""
    if "daqp" not in allocator.available_backends():
        return None
    perf = time.perf_counter
    com = tr.act.plan(sc.N_ACTIVE, "daqp", amplifier=tr.amp)
    step_t = []
    for rep in range(2):  # the first pass sets the solver up
        com.reset()
        for j in range(tr.k):
            t0 = perf()
            com.step(tr.wrenches[j], tr.poses[j], tr.twists[j])
            step_t.append(perf() - t0)
        if rep == 0:
            step_t.clear()
    st = np.asarray(step_t) * 1e6
    return {
        "median_us": float(np.median(st)),
        "p99_us": float(np.percentile(st, 99)),
        "max_us": float(np.max(st)),
        "samples": int(st.size),
    }


def performance(scen: sc.Scenario, quick: bool) -> dict[str, Any]:
    """The persistent allocator against the raw solver calls.

    Same samples (every coil weighted > 0, all finite bounds), interleaved sample by
    sample in rotating order (benchmarks.timing), each side with its own persistent solver
    object; two passes. Then the closed-form commutation, the engine's targets, the
    peers, and constrained commutation along a trajectory.
    """
    samples = [s for s in scen.samples if (s.weights > 0).all()]
    passes = 1 if quick else 2
    cf_med = _closed_form_median_us(samples, passes)
    out: dict[str, Any] = {}
    for name, make in RAW.items():
        if name in allocator.available_backends():
            out[name] = _raw_comparison(name, make, samples, passes)
    out["closed_form_median_us"] = cf_med
    constrained = [
        v["ours_median_us"] for k, v in out.items() if isinstance(v, dict) and "ours_median_us" in v
    ]
    if constrained:
        out["best_constrained_vs_closed_form"] = min(constrained) / cf_med
    out.update(_commutation_figures(quick))
    out.update(_engine_target_figures(quick))
    out["peers"] = constrained_peers(samples, 200 if quick else 1000, 30 if quick else 150)
    trajectory = _Trajectory(quick)
    out["constrained_path_sample_us"] = _constrained_path_us(trajectory)
    step = _constrained_step_us(trajectory)
    if step is not None:
        out["constrained_step_us"] = step
    out.update(constrained_c_figures(quick))  # the constrained C (issue 25)
    out["scenario"] = scen.name
    return out
