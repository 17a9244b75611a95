"""The speed targets of design.md's performance budget, each measured side by side with the baseline a user writes.

Two baselines, written out as a user would:

* **the numpy sample** (:func:`numpy_sample`): 5 active coils, w = [10, 10, 0] N,
  pz = 2 mm, px swept over the stroke. It finds the active coils' indices from the
  pitch, builds their Γ (3 × 5) and raised-cosine weights, and calls
  ``np.linalg.solve`` for eq. 16; batched over k samples for ``run``
  (:func:`numpy_batch`);
* **the raw DAQP call** (:class:`RawDaqp`) on a bound-limited 3 × 6 problem:
  ``daqp.solve(H, f, A, bupper, blower, sense)`` with H = 2·diag(1/d), f, the
  constraint matrix [I; Γ] and sense prebuilt, the two bound vectors concatenated in
  the loop.

The ratios (ours / baseline time, or baseline / ours throughput for ``run``) go into
the ``performance`` object of ``solvers/results.json``; they are never asserted in
tests (absolute times vary 3× between machines, ratios much less).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

import allocator
from allocator import AllocationProblem, Limits
from allocator.backends.closed_form import solve_one
from allocator.limits import Amplifier
from plants.maglev.actuator import LinearMaglevActuator

from ..constants import CLEARANCE, N_ACTIVE, TRAJECTORY_BATCH, WARM_BLOCK, WRENCH
from ..timing import throughput, time_warm_and_interleaved

__all__ = ["GOALS", "RawDaqp", "engine_targets", "numpy_batch", "numpy_sample", "targets_section"]

#: The goals of design.md's performance budget (ours / baseline; ``plan_run_ratio``: baseline / ours).
GOALS = {
    "commutate_ratio": 0.5,
    "plan_step_ratio": 0.4,
    "plan_step_daqp_ratio": 1.0,
    "typed_solve_ratio": 2.0,
    "plan_run_ratio": 2.5,
}


class _Geometry:
    """What the numpy user reads off the actuator once: pitch, centres, constants."""

    def __init__(self, act: LinearMaglevActuator, n_active: int) -> None:
        p, sch = act.params, act.scheme(n_active)
        self.n = n_active
        self.c = np.asarray(act.coil_centres)
        self.tau, self.lam, self.kx, self.kz = p.tau_n, p.lam, p.k_x, p.k_z
        self.arm = p.force_depth + p.com_height
        self.pitch, self.rmin = sch.pitch, sch.r_min
        self.amin, self.amax = sch.alphas[0], sch.alphas[-1]
        self.first0 = sch.first_coil(0)
        self.offsets = np.arange(n_active)


def numpy_sample(g: _Geometry, w: np.ndarray, px: float, pz: float) -> tuple[np.ndarray, ...]:
    """Eq. 16 at one pose, as a user writes it: returns (coils, Γ (3, n), d (n,), i (n,))."""
    alpha = min(max(math.floor((px - g.rmin) / g.pitch), g.amin), g.amax)
    coils = alpha + g.first0 + g.offsets
    c = g.c[coils]
    phi = np.pi * (px - c) / g.tau
    amp = math.exp(-g.lam * pz)
    fx = g.kx * amp * np.sin(phi)
    fz = g.kz * amp * np.cos(phi)
    gam = np.array([fx, fz, (px - c) * fz - (g.arm + pz) * fx])
    cw = math.cos(math.pi * (px - alpha * g.pitch - g.rmin) / g.pitch)
    d = np.ones(g.n)
    d[0] = 0.5 + 0.5 * cw
    d[-1] = 0.5 - 0.5 * cw
    gd = gam * d
    return coils, gam, d, gd.T @ np.linalg.solve(gd @ gam.T, w)


def numpy_batch(g: _Geometry, w: np.ndarray, px: np.ndarray, pz: float) -> np.ndarray:
    """:func:`numpy_sample` batched over k samples: currents of the active coils (k, n)."""
    alpha = np.clip(np.floor((px - g.rmin) / g.pitch), g.amin, g.amax)
    coils = (alpha.astype(np.intp) + g.first0)[:, None] + g.offsets
    c = g.c[coils]
    x = px[:, None]
    phi = np.pi * (x - c) / g.tau
    amp = math.exp(-g.lam * pz)
    fx = g.kx * amp * np.sin(phi)
    fz = g.kz * amp * np.cos(phi)
    gam = np.stack([fx, fz, (x - c) * fz - (g.arm + pz) * fx], axis=1)
    cw = np.cos(np.pi * (px - alpha * g.pitch - g.rmin) / g.pitch)
    d = np.ones((px.shape[0], g.n))
    d[:, 0] = 0.5 + 0.5 * cw
    d[:, -1] = 0.5 - 0.5 * cw
    gd = gam * d[:, None, :]
    lam = np.linalg.solve(np.einsum("kmn,kpn->kmp", gd, gam), w[..., None])
    return np.asarray(np.einsum("kmn,kmr->kn", gd, lam), dtype=np.float64)


class RawDaqp:
    """One-shot ``daqp.solve`` of min i'D⁻¹i s.t. Γi = w, lo <= i <= hi (a user's call)."""

    def __init__(self, gam: np.ndarray, d: np.ndarray) -> None:
        import daqp

        m, n = gam.shape
        self.solve_fn = daqp.solve
        self.h = np.ascontiguousarray(2.0 * np.diag(1.0 / d))
        self.f = np.zeros(n)
        self.a = np.ascontiguousarray(gam)  # DAQP: the first n bounds are simple bounds
        self.sense = np.concatenate([np.zeros(n), np.full(m, 5)]).astype(np.int32)

    def __call__(self, w: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        x, _fval, flag, _info = self.solve_fn(
            self.h, self.f, self.a, np.concatenate([hi, w]), np.concatenate([lo, w]), self.sense
        )
        if flag < 1:
            raise RuntimeError(f"raw daqp failed: exit flag {flag}")
        return np.asarray(x)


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


def engine_targets(quick: bool = False) -> dict[str, Any]:
    """Every target of design.md's performance budget, measured side by side (warm medians)."""
    act = LinearMaglevActuator()
    g = _Geometry(act, N_ACTIVE)
    k = 300 if quick else 2000
    x = np.linspace(*act.scheme(N_ACTIVE).stroke, k)
    xs = x.tolist()
    poses = np.stack([x, np.full(k, CLEARANCE), np.zeros(k)], axis=1)
    w = WRENCH.copy()
    plan = act.plan(N_ACTIVE)
    # where plan.step's time goes: its three parts alone, on the same samples
    sched, model = act.scheme(N_ACTIVE), act.model
    pts = [tuple(p) for p in poses.tolist()]
    acts = [sched.active_at(pt) for pt in pts]
    cols = [model.effectiveness_at(pt, c) for pt, (c, _) in zip(pts, acts, strict=True)]
    wl = w.tolist()
    cases: dict[str, Any] = {
        "numpy_sample": lambda j: numpy_sample(g, w, xs[j], CLEARANCE),
        "commutate": lambda j: act.commutate(w, xs[j], CLEARANCE, n_active=N_ACTIVE),
        "plan_step": lambda j: plan.step(w, poses[j]),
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
            _, gam, d, _i = numpy_sample(g, w, xs[j], CLEARANCE)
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

        cases.update(
            raw_daqp=raw_daqp,
            typed_solve=typed_solve,
            limits_construction=limits_only,
            problem_construction=problem_only,
        )
    times = time_warm_and_interleaved(cases, k, block=WARM_BLOCK)
    med = {name: float(v["median_us"]) for name, v in times.items()}
    out["timings"] = times
    out["commutate_ratio"] = med["commutate"] / med["numpy_sample"]
    out["plan_step_ratio"] = med["plan_step"] / med["numpy_sample"]
    if have_daqp:
        out["plan_step_daqp_ratio"] = med["plan_step_daqp"] / med["numpy_then_raw_daqp"]
        out["typed_solve_ratio"] = med["typed_solve"] / med["raw_daqp"]
        out["construction_us"] = {
            "problem": med["problem_construction"],
            "limits": med["limits_construction"],
            "raw": med["raw_daqp"],
        }
    batch = 20_000 if quick else TRAJECTORY_BATCH
    xb = np.linspace(*act.scheme(N_ACTIVE).stroke, batch)
    wb = np.broadcast_to(WRENCH, (batch, 3)).copy()
    pb = np.stack([xb, np.full(batch, CLEARANCE), np.zeros(batch)], axis=1)
    for _ in range(-(-(2**17) // batch) + 1):  # warm by use: past the plan's compile point
        plan.run(wb, pb)
    ours_tp = throughput(lambda: plan.run(wb, pb), batch)
    numpy_tp = throughput(lambda: numpy_batch(g, wb, xb, CLEARANCE), batch)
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
    parts = sum(med.get(k, 0.0) for k in med if k.startswith("part_"))
    where = (
        f"Where `plan.step`'s {med['plan_step']:.2f} µs go: the schedule's `active_at` "
        f"{med.get('part_schedule_active_at', float('nan')):.2f} µs, the model's "
        f"`effectiveness_at` {med.get('part_model_effectiveness_at', float('nan')):.2f} µs, "
        f"`solve_one` {med.get('part_solve_one', float('nan')):.2f} µs (the three: "
        f"{parts:.2f} µs); the rest ({med['plan_step'] - parts:.2f} µs) is the checks of the "
        "wrench and pose, the result object and the currents array."
    )
    if "typed_solve" in med:
        rest = med["typed_solve"] - med["problem_construction"] - med["limits_construction"]
        where += (
            f" The typed DAQP call's {med['typed_solve']:.2f} µs: `AllocationProblem` "
            f"{med['problem_construction']:.2f} + `Limits` {med['limits_construction']:.2f} + "
            f"the solve and its result {rest:.2f} µs (DAQP's update and solve plus our scaling "
            f"and fused judge, on ~10 small numpy calls), against {med['raw_daqp']:.2f} µs for "
            "the raw call."
        )
    return (
        "### The engine's targets\n\n"
        "Each ratio is ours / its baseline, measured side by side in one run (warm medians; "
        "`plan_run_ratio` is baseline time / ours, i.e. our samples per second over numpy's). "
        "The baselines are written out in `benchmarks/solvers/targets.py` as a user would "
        "write them.\n\n"
        + md_table(["key", "ours", "baseline", "ratio", "goal", ""], rows, digits=3)
        + "\n\nConstruction: `AllocationProblem` "
        f"{cons.get('problem', float('nan')):.2f} µs, `Limits` {cons.get('limits', float('nan')):.2f} µs, "
        f"against the raw DAQP call {cons.get('raw', float('nan')):.2f} µs (goal: each <= the raw call).\n\n"
        + where
        + "\n\n"
        + md_table(["case", "warm median [µs]", "interleaved median [µs]"], timing_rows, digits=3)
        + "\n"
    )
