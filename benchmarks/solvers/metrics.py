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
from plants.maglev.actuator import LinearMaglevActuator

from ..timing import time_warm_and_interleaved
from . import scenarios as sc
from .performance import WARM_BLOCK, closed_form_performance, constrained_peers
from .targets import GOALS, engine_targets

__all__ = ["RAW", "TOL", "performance", "run_backend"]

TOL = 1e-6  # [A]


def _met(s: sc.Sample) -> bool:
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


def performance(scen: sc.Scenario, quick: bool) -> dict[str, Any]:
    """The persistent allocator against the raw solver calls.

    Same samples (every coil weighted > 0, all finite bounds), interleaved sample by
    sample in rotating order (benchmarks.timing), each side with its own persistent solver
    object; two passes.
    """
    samples = [s for s in scen.samples if (s.weights > 0).all()]
    out: dict[str, Any] = {}
    passes = 1 if quick else 2
    perf = time.perf_counter
    cf = Allocator("closed-form")
    cf_t = []
    for _ in range(passes):
        for s in samples:
            t0 = perf()
            cf.solve_arrays(s.effectiveness, s.wrench, s.weights)
            cf_t.append(perf() - t0)
    cf_med = float(np.median(cf_t) * 1e6)
    k = len(samples)
    for name, make in RAW.items():
        if name not in allocator.available_backends():
            continue
        ours = Allocator(name)
        ours_problem = Allocator(name)
        nocheck = Allocator(name)
        raw = make(samples[0])

        def run_ours(j: int, al: Allocator = ours) -> allocator.AllocationResult:
            s = samples[j % k]
            return al.solve_arrays(s.effectiveness, s.wrench, s.weights, s.lower, s.upper)

        def run_raw(j: int, fn: Callable[[sc.Sample], FloatArray] = raw) -> object:
            return fn(samples[j % k])

        def run_problem(j: int, al: Allocator = ours_problem) -> object:
            s = samples[j % k]
            lim = allocator.Limits(s.lower, s.upper)
            return al.solve(allocator.AllocationProblem(s.effectiveness, s.wrench, s.weights, lim))

        def run_nocheck(j: int, al: Allocator = nocheck) -> object:
            s = samples[j % k]
            return al.solve_arrays(
                s.effectiveness, s.wrench, s.weights, s.lower, s.upper, check=False
            )

        # warm blocks and one call at a time, in rotating order (benchmarks.timing)
        times = time_warm_and_interleaved(
            {"ours": run_ours, "raw": run_raw, "problem": run_problem, "nocheck": run_nocheck},
            passes * k,
            block=WARM_BLOCK,
        )
        worst = max(float(np.max(np.abs(run_ours(j).currents - raw(samples[j])))) for j in range(k))
        t_o, t_r = times["ours"], times["raw"]
        out[name] = {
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
    out["closed_form_median_us"] = cf_med
    constrained = [
        v["ours_median_us"] for k, v in out.items() if isinstance(v, dict) and "ours_median_us" in v
    ]
    if constrained:
        out["best_constrained_vs_closed_form"] = min(constrained) / cf_med
    # closed-form commutation: our fast path against plain numpy (interleaved), and the
    # batched trajectory throughput at 10^5 samples per call (best of 5)
    cf_perf = closed_form_performance(n_samples=500 if quick else 3000, batch=100_000)
    out["commutation_sample_us"] = cf_perf["commutation_sample_us"]
    out["commutation_sample_p99_us"] = cf_perf["commutation_sample_p99_us"]
    out["trajectory_samples_per_s"] = cf_perf["trajectory_samples_per_s"]
    out["closed_form_commutation"] = cf_perf
    targets = engine_targets(quick)
    out["engine_targets"] = targets
    for key in (*GOALS, "construction_us"):
        if key in targets:
            out[key] = targets[key]
    out["peers"] = constrained_peers(samples, 200 if quick else 1000, 30 if quick else 150)
    act = LinearMaglevActuator()
    x0, x1 = act.scheme(sc.N_ACTIVE).stroke
    # constrained commutation along a trajectory (Plan.run: Γ, weights, peak and slew
    # boxes, one persistent solver), 12 V slew window, wall time per sample
    from allocator.limits import Amplifier

    p = act.params
    amp = Amplifier(p.peak_current, sc.FAST_SUPPLY, p.resistance, p.inductance)
    kp = 100 if quick else 800
    xp = np.linspace(x0 + 0.1 * (x1 - x0), x1 - 0.1 * (x1 - x0), kp)
    wp = np.tile([20.0, p.mass * 9.81, 0.0], (kp, 1))
    vp = np.tile([1.0, 0.0, 0.0], (kp, 1))
    poses = np.stack([xp, np.full(kp, sc.CLEARANCE), np.zeros(kp)], axis=1)
    path_us: dict[str, float] = {}
    for name in ("daqp", "osqp"):
        if name not in allocator.available_backends():
            continue
        for j in (5, kp):  # the first call imports the solver and sets it up
            t0 = perf()
            plan = act.plan(sc.N_ACTIVE, name, amplifier=amp)
            plan.run(wp[:j], poses[:j], vp[:j])
        path_us[name] = (perf() - t0) / kp * 1e6
    out["constrained_path_sample_us"] = path_us
    # the same samples one call at a time (the real-time loop): Plan.step
    if "daqp" in allocator.available_backends():
        com = act.plan(sc.N_ACTIVE, "daqp", amplifier=amp)
        step_t = []
        for rep in range(2):  # the first pass sets the solver up
            com.reset()
            for j in range(kp):
                t0 = perf()
                com.step(wp[j], poses[j], vp[j])
                step_t.append(perf() - t0)
            if rep == 0:
                step_t.clear()
        st = np.asarray(step_t) * 1e6
        out["constrained_step_us"] = {
            "median_us": float(np.median(st)),
            "p99_us": float(np.percentile(st, 99)),
            "max_us": float(np.max(st)),
            "samples": int(st.size),
        }
    out["scenario"] = scen.name
    return out
