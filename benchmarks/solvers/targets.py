"""The speed targets of design.md's performance budget, each measured side by side with the baseline a user writes.

Two baselines, written out as a user would (:mod:`benchmarks.solvers.baselines`):

* **the numpy sample** (:func:`~benchmarks.solvers.baselines.maglev_sample`): 5 active
  coils, w = [10, 10, 0] N, pz = 2 mm, px swept over the stroke. It finds the active
  coils' indices from the pitch, builds their Γ (3 × 5) and raised-cosine weights, and
  calls ``np.linalg.solve`` for eq. 16; batched over k samples for ``run``
  (:func:`~benchmarks.solvers.baselines.maglev_batch`);
* **the raw DAQP call** (:class:`~benchmarks.solvers.baselines.RawDaqp`) on a
  bound-limited 3 × 6 problem: ``daqp.solve(H, f, A, bupper, blower, sense)`` with
  H = 2·diag(1/d), f, the constraint matrix [I; Γ] and sense prebuilt, the two bound
  vectors concatenated in the loop.

The ratios (ours / baseline time, or baseline / ours throughput for ``run``) go into
the ``performance`` object of ``solvers/results.json``; they are never asserted in
tests (absolute times vary 3× between machines, ratios much less).
"""

from __future__ import annotations

from typing import Any

import numpy as np

import allocator
from allocator import AllocationProblem, Limits
from allocator.backends._judge import QP_WRENCH_RTOL
from allocator.backends.closed_form import solve_one
from allocator.backends.daqp_ import DEFAULT_SETTINGS
from allocator.limits import Amplifier
from plants.maglev.actuator import LinearMaglevActuator

from ..constants import CLEARANCE, N_ACTIVE, TRAJECTORY_BATCH, WARM_BLOCK, WRENCH
from ..timing import throughput, time_warm_and_interleaved
from .baselines import MaglevSheet, RawDaqp, maglev_batch, maglev_sample

__all__ = [
    "CONSTRUCTION_GOAL_US",
    "GOALS",
    "engine_targets",
    "targets_section",
    "where_the_time_goes",
]

#: design.md: ``AllocationProblem`` and ``Limits`` construction at most this each [µs].
CONSTRUCTION_GOAL_US = 5.0
#: The goals of design.md's performance budget (ours / baseline; ``plan_run_ratio``:
#: baseline / ours).
GOALS = {
    "commutate_ratio": 0.5,
    "plan_step_ratio": 0.4,
    "plan_step_daqp_ratio": 1.0,
    "typed_solve_ratio": 2.0,
    "plan_run_ratio": 2.5,
}


def _bound_limited(act: LinearMaglevActuator, k: int) -> list[tuple[np.ndarray, ...]]:
    """k bound-limited 3 × 6 problems along the 6-coil stroke: Γ, w, d, lo, hi.

    The box is the tightest of 95, 97 and 99 % of eq. 16's largest current that keeps
    the demand reachable (DAQP solves it with a bound active); poses where none does
    are skipped.
    """
    sch = act.scheme(6)
    x = np.linspace(*sch.stroke, k + 2)[1:-1]
    out: list[tuple[np.ndarray, ...]] = []
    for px in x:
        _, coils = sch.locate(float(px))
        idx = np.asarray(coils)
        gam = act.effectiveness(float(px), CLEARANCE)[:, idx]
        d = sch.weights(float(px))
        d = np.maximum(d, 0.05)  # every weight > 0 (H = 2 diag(1/d))
        i = allocator.allocate(AllocationProblem(gam, WRENCH, d)).currents
        raw = RawDaqp(gam, d)
        for frac in (0.95, 0.97, 0.99):
            cap = frac * float(np.max(np.abs(i)))
            box = (np.full(6, -cap), np.full(6, cap))
            try:
                raw(WRENCH, *box)
            except RuntimeError:
                continue
            out.append((np.ascontiguousarray(gam), WRENCH.copy(), d, *box))
            break
    if not out:
        raise RuntimeError("no bound-limited 3 x 6 problem found along the 6-coil stroke")
    return out


def _native_solve(probs: list[tuple[np.ndarray, ...]]) -> Any:
    """The compiled call alone (``allocator._native.Workspace.solve``: the √d scaling,
    DAQP's update and solve, the fused judge) on the problems' arrays, or ``None`` when
    the extension was not built."""
    from allocator._compiled import NATIVE

    if NATIVE is None:
        return None
    import daqp

    m, n = probs[0][0].shape
    model = daqp.Model()
    model.settings = dict(DEFAULT_SETTINGS)
    ws = NATIVE.Workspace(m, n, model.settings, QP_WRENCH_RTOL)

    def call(j: int) -> object:
        gam, w, d, lo, hi = probs[j]
        return ws.solve(gam, w, d, lo, hi, False)

    return call


def _daqp_workspace(probs: list[tuple[np.ndarray, ...]]) -> Any:
    """DAQP's own share of a typed solve: one persistent ``daqp.Model`` (H = I) updated
    with the scaled data Γ√d, [lo/√d, w], [hi/√d, w] (prepared beforehand) and solved
    from an empty working set, as :mod:`allocator.backends.daqp_` sends it."""
    import daqp

    m, n = probs[0][0].shape
    data = []
    for gam, w, d, lo, hi in probs:
        sq = np.sqrt(d)
        data.append(
            (
                np.ascontiguousarray(gam * sq),
                np.concatenate([hi / sq, w]),
                np.concatenate([lo / sq, w]),
            )
        )
    sense = np.concatenate([np.zeros(n), np.full(m, 5)]).astype(np.int32)
    model = daqp.Model()
    a0, bu0, bl0 = data[0]
    model.setup(np.eye(n), np.zeros(n), a0.copy(), bu0.copy(), bl0.copy(), sense)
    model.settings = dict(DEFAULT_SETTINGS)

    def call(j: int) -> object:
        a, bu, bl = data[j]
        model.update(A=a, bupper=bu, blower=bl, sense=sense)
        return model.solve()

    return call


def engine_targets(quick: bool = False) -> dict[str, Any]:
    """Every target of design.md's performance budget, measured side by side (warm medians)."""
    act = LinearMaglevActuator()
    g = MaglevSheet(act, N_ACTIVE)
    k = 300 if quick else 2000
    x = np.linspace(*act.scheme(N_ACTIVE).stroke, k)
    xs = x.tolist()
    poses = np.stack([x, np.full(k, CLEARANCE), np.zeros(k)], axis=1)
    w = WRENCH.copy()
    plan = act.plan(N_ACTIVE)
    batch = 20_000 if quick else TRAJECTORY_BATCH
    xb = np.linspace(*act.scheme(N_ACTIVE).stroke, batch)
    wb = np.broadcast_to(WRENCH, (batch, 3)).copy()
    pb = np.stack([xb, np.full(batch, CLEARANCE), np.zeros(batch)], axis=1)
    for _ in range(-(-(2**17) // batch) + 1):  # warm by use: past the plan's compile point
        plan.run(wb, pb)
    # a real-time loop runs far more than 2**17 samples: the plan.step and act.commutate
    # timed are warmed by use under the default policy (plan.step takes the kernel the
    # run built; act.commutate's cached plan finds it after its first 1024 steps), and the
    # numpy path is timed beside them on plans with compiled = False
    for px in np.resize(xs, 1100).tolist():
        act.commutate(w, px, CLEARANCE, n_active=N_ACTIVE)
    plan_np = act.plan(N_ACTIVE)
    plan_np.compiled = False
    act_np = LinearMaglevActuator()
    act_np.commutate(w, xs[0], CLEARANCE, n_active=N_ACTIVE)
    for cached in act_np._plans.values():  # its cached plan: the numpy path, always
        cached.compiled = False
    built = {
        "plan_step": getattr(plan, "_k1", None) is not None,
        "commutate": any(getattr(c, "_k1", None) is not None for c in act._plans.values()),
        "plan_step_numpy": False,
        "commutate_numpy": False,
    }
    # where plan.step's time goes: its three parts alone, on the same samples
    sched, model = act.scheme(N_ACTIVE), act.model
    pts = [tuple(p) for p in poses.tolist()]
    acts = [sched.active_at(pt) for pt in pts]
    cols = [model.effectiveness_at(pt, c) for pt, (c, _) in zip(pts, acts, strict=True)]
    wl = w.tolist()
    cases: dict[str, Any] = {
        "numpy_sample": lambda j: maglev_sample(g, w, xs[j], CLEARANCE),
        "commutate": lambda j: act.commutate(w, xs[j], CLEARANCE, n_active=N_ACTIVE),
        "plan_step": lambda j: plan.step(w, poses[j]),
        "commutate_numpy": lambda j: act_np.commutate(w, xs[j], CLEARANCE, n_active=N_ACTIVE),
        "plan_step_numpy": lambda j: plan_np.step(w, poses[j]),
        "part_schedule_active_at": lambda j: sched.active_at(pts[j]),
        "part_model_effectiveness_at": lambda j: model.effectiveness_at(pts[j], acts[j][0]),
        "part_solve_one": lambda j: solve_one(cols[j], acts[j][1], wl),
    }
    out: dict[str, Any] = {"goals": dict(GOALS)}
    have_daqp = "daqp" in allocator.available_backends()
    if have_daqp:
        p = act.params
        amp = Amplifier(p.peak_current, p.supply_voltage, p.resistance, p.inductance)
        plan_d = allocator.Plan(act.model, act.scheme(N_ACTIVE), "daqp", amplifier=amp)
        peak = float(p.peak_current)

        def numpy_then_daqp(j: int) -> object:
            _, gam, d, _i = maglev_sample(g, w, xs[j], CLEARANCE)
            # H = 2 diag(1/d) depends on the pose; a weight of 0 (a coil faded out at a
            # switch) is pinned by its box [0, 0], so a floor keeps H finite
            raw = RawDaqp(gam, np.maximum(d, 1e-9))
            return raw(w, -d * peak, d * peak)

        cases["numpy_then_raw_daqp"] = numpy_then_daqp
        cases["plan_step_daqp"] = lambda j: plan_d.step(w, poses[j])
        probs = _bound_limited(act, 64 if quick else 256)
        raws = [RawDaqp(gm, dd) for gm, _, dd, _, _ in probs]
        typed = allocator.Allocator("daqp")
        nprob = len(probs)

        def raw_daqp(j: int) -> object:
            _gm, ww, _dd, lo, hi = probs[j % nprob]
            return raws[j % nprob](ww, lo, hi)

        def typed_solve(j: int) -> object:
            gm, ww, dd, lo, hi = probs[j % nprob]
            return typed.solve(AllocationProblem(gm, ww, dd, limits=Limits(lo, hi)))

        def limits_only(j: int) -> object:
            _gm, _ww, _dd, lo, hi = probs[j % nprob]
            return Limits(lo, hi)

        lims = [Limits(lo, hi) for _, _, _, lo, hi in probs]

        def problem_only(j: int) -> object:
            gm, ww, dd, _lo, _hi = probs[j % nprob]
            return AllocationProblem(gm, ww, dd, limits=lims[j % nprob])

        # where the typed call's time goes: the solve of a ready problem, and DAQP's own
        # share (its workspace updated with the scaled data and solved, nothing else)
        ready = [
            AllocationProblem(gm, ww, dd, limits=lim)
            for (gm, ww, dd, _, _), lim in zip(probs, lims, strict=True)
        ]
        workspace = _daqp_workspace(probs)

        cases.update(
            raw_daqp=raw_daqp,
            typed_solve=typed_solve,
            limits_construction=limits_only,
            problem_construction=problem_only,
            part_typed_solve_only=lambda j: typed.solve(ready[j % nprob]),
            part_daqp_workspace=lambda j: workspace(j % nprob),
        )
        native = _native_solve(probs)
        if native is not None:
            cases["part_native_solve"] = lambda j: native(j % nprob)
    times = time_warm_and_interleaved(cases, k, block=WARM_BLOCK)
    med = {name: float(v["median_us"]) for name, v in times.items()}
    out["timings"] = times
    out["commutate_ratio"] = med["commutate"] / med["numpy_sample"]
    out["plan_step_ratio"] = med["plan_step"] / med["numpy_sample"]
    out["commutate_numpy_ratio"] = med["commutate_numpy"] / med["numpy_sample"]
    out["plan_step_numpy_ratio"] = med["plan_step_numpy"] / med["numpy_sample"]
    out["step_kernel_built"] = built
    if have_daqp:
        out["plan_step_daqp_ratio"] = med["plan_step_daqp"] / med["numpy_then_raw_daqp"]
        out["typed_solve_ratio"] = med["typed_solve"] / med["raw_daqp"]
        out["construction_us"] = {
            "problem": med["problem_construction"],
            "limits": med["limits_construction"],
            "raw": med["raw_daqp"],
        }
        out["construction_met"] = (
            med["problem_construction"] <= CONSTRUCTION_GOAL_US
            and med["limits_construction"] <= CONSTRUCTION_GOAL_US
        )
    ours_tp = throughput(lambda: plan.run(wb, pb), batch)
    numpy_tp = throughput(lambda: maglev_batch(g, wb, xb, CLEARANCE), batch)
    out["plan_run_samples_per_s"] = ours_tp
    out["numpy_run_samples_per_s"] = numpy_tp
    out["plan_run_ratio"] = ours_tp / numpy_tp
    out["met"] = {
        key: (out[key] >= goal if key == "plan_run_ratio" else out[key] <= goal)
        for key, goal in GOALS.items()
        if key in out
    }
    return out


_WHAT = {
    "commutate_ratio": ("`act.commutate(w, px, pz, n_active=5)`", "the numpy sample"),
    "plan_step_ratio": ("`act.plan(5).step(w, pose)`", "the numpy sample"),
    "plan_step_daqp_ratio": (
        "`Plan(..., 'daqp', amplifier=...).step(w, pose)` (peak box)",
        "the numpy sample + one raw `daqp.solve`",
    ),
    "typed_solve_ratio": (
        "`Allocator('daqp').solve(AllocationProblem(G, w, d, limits=Limits(lo, hi)))`",
        "one raw `daqp.solve` (bound-limited 3 × 6)",
    ),
    "plan_run_ratio": (
        "`act.plan(5).run(W, P)` samples/s (100 000 per call)",
        "batched numpy samples/s",
    ),
}


def where_the_time_goes(tg: dict[str, Any], med: dict[str, float]) -> str:
    """The Markdown bullets of where each per-sample target's time goes, from the parts
    timed beside it (``med``: warm medians [µs]); a ratio that misses its goal says how
    far the parts alone already are from it."""
    base = med["numpy_sample"]
    lines = []
    built = tg.get("step_kernel_built", {})
    if "plan_step_numpy" in med:
        how = (
            "through the compiled kernel's one-sample call (`step_into`; the kernel built "
            "by the plan's own warm-up run, as in a real-time loop past 2¹⁷ samples)"
            if built.get("plan_step")
            else "on the numpy path (no kernel was built for the timed plan)"
        )
        verdict = "met" if tg["met"]["plan_step_ratio"] else "missed"
        lines.append(
            f"- `plan_step_ratio` ({verdict}): `plan.step` {med['plan_step']:.2f} µs {how}; "
            "the numpy path "
            f"(`compiled = False`) {med['plan_step_numpy']:.2f} µs "
            f"({med['plan_step_numpy'] / base:.2f}× the numpy sample); `act.commutate` "
            f"{med['commutate']:.2f} µs "
            + ("(its cached plan took the kernel)" if built.get("commutate") else "(numpy)")
            + f", on the numpy path {med['commutate_numpy']:.2f} µs "
            f"({med['commutate_numpy'] / base:.2f}×)."
        )
    step = med.get("plan_step_numpy", med["plan_step"])
    three = (
        med["part_schedule_active_at"] + med["part_model_effectiveness_at"] + med["part_solve_one"]
    )
    floor = three / base
    lines.append(
        f"- the numpy path of `plan.step`: {step:.2f} µs = the schedule's "
        f"`active_at` {med['part_schedule_active_at']:.2f} + the model's `effectiveness_at` "
        f"{med['part_model_effectiveness_at']:.2f} + `solve_one` {med['part_solve_one']:.2f} "
        f"µs (together {three:.2f} µs, {floor:.2f}× the numpy sample"
        + (
            f", above the goal {GOALS['plan_step_ratio']:g} on their own, hence the compiled step"
            if floor > GOALS["plan_step_ratio"]
            else ""
        )
        + f") + {step - three:.2f} µs of the plan: the wrench and pose checks, the checks "
        "of the schedule's coil set and weights, the currents array and the result."
    )
    if "commutate" in med:
        verdict = "met" if tg["met"]["commutate_ratio"] else "missed"
        lines.append(
            f"- `commutate_ratio` ({verdict}): `act.commutate` {med['commutate']:.2f} µs = "
            f"`plan.step` {med['plan_step']:.2f} µs {med['commutate'] - med['plan_step']:+.2f} "
            "µs (the cached plan's "
            "lookup by its options and `reset`; the pose arrives as floats, which saves the "
            "conversion of an array)."
        )
    if "plan_step_daqp" in med:
        verdict = "met" if tg["met"]["plan_step_daqp_ratio"] else "missed"
        lines.append(
            f"- `plan_step_daqp_ratio` ({verdict}): the DAQP step {med['plan_step_daqp']:.2f} "
            f"µs against {med['numpy_then_raw_daqp']:.2f} µs for the numpy sample and one raw "
            "`daqp.solve`."
        )
    if "typed_solve" in med:
        verdict = "met" if tg["met"]["typed_solve_ratio"] else "missed"
        raw = med["raw_daqp"]
        cons = med["problem_construction"] + med["limits_construction"]
        solve = med["part_typed_solve_only"]
        ws = med["part_daqp_workspace"]
        head = (
            f"- `typed_solve_ratio` ({verdict}): {med['typed_solve']:.2f} µs = `Limits` "
            f"{med['limits_construction']:.2f} + `AllocationProblem` "
            f"{med['problem_construction']:.2f} + the solve of a ready problem {solve:.2f} µs"
        )
        if "part_native_solve" in med:
            nat = med["part_native_solve"]
            lines.append(
                f"{head}, of which the compiled call (`allocator._native`: the √d scaling, "
                f"DAQP's update and solve, the fused judge) {nat:.2f} µs and the dispatch "
                f"and the result object {solve - nat:.2f} µs. For comparison, DAQP's own "
                f"Python `Model.update` + `solve` on data prepared beforehand takes "
                f"{ws:.2f} µs, and the raw one-shot call {raw:.2f} µs (it concatenates the "
                "bounds and converts its arguments)."
            )
        else:
            lines.append(
                f"{head}, of which DAQP's own workspace update and solve {ws:.2f} µs; the "
                f"other {solve - ws:.2f} µs are the scaling by √d, the fused judge (residual "
                f"and bounds of the answer) and the result (`allocator._native` not built: "
                f"the Python steps). The raw call takes {raw:.2f} µs: the two constructions "
                f"and DAQP's share alone are {(cons + ws) / raw:.2f}× it."
            )
    return "\n".join(lines)


def targets_section(perf: dict[str, Any]) -> str:
    """The Markdown table of the engine's targets (measured against their baselines)."""
    from ..report import md_table

    tg = perf.get("engine_targets")
    if not tg:
        return ""
    rows = []
    for key, goal in GOALS.items():
        if key not in tg:
            continue
        ours, base = _WHAT[key]
        sign = ">=" if key == "plan_run_ratio" else "<="
        verdict = "met" if tg["met"][key] else f"missed by {tg[key] / goal:.2f}x"
        if key == "plan_run_ratio":
            verdict = "met" if tg["met"][key] else f"missed by {goal / tg[key]:.2f}x"
        rows.append([key, ours, base, tg[key], f"{sign} {goal:g}", verdict])
    times = tg["timings"]
    timing_rows = [[name, v["median_us"], v["interleaved_median_us"]] for name, v in times.items()]
    cons = tg.get("construction_us", {})
    med = {name: float(v["median_us"]) for name, v in times.items()}
    where = where_the_time_goes(tg, med)
    return (
        "### The engine's targets\n\n"
        "Each ratio is ours / its baseline, measured side by side in one run (warm medians; "
        "`plan_run_ratio` is baseline time / ours, i.e. our samples per second over numpy's). "
        "The baselines are written out in `benchmarks/solvers/baselines.py` as a user would "
        "write them.\n\n"
        + md_table(["key", "ours", "baseline", "ratio", "goal", ""], rows, digits=3)
        + "\n\nConstruction: `AllocationProblem` "
        f"{cons.get('problem', float('nan')):.2f} µs, `Limits` {cons.get('limits', float('nan')):.2f} µs, "
        f"against the raw DAQP call {cons.get('raw', float('nan')):.2f} µs (goal: <= "
        f"{CONSTRUCTION_GOAL_US:g} µs each, design.md: "
        f"{'met' if tg.get('construction_met') else 'missed'}).\n\n"
        + "**Where the time goes** (parts timed side by side in the same run):\n\n"
        + where
        + "\n\n"
        + md_table(["case", "warm median [µs]", "interleaved median [µs]"], timing_rows, digits=3)
        + "\n"
    )
