"""The planar actuator's speed targets: 84 coils through the engine against plain numpy.

Measured side by side in one run on the HPPA-like actuator at hover, zero rotation, a
1 mm gap and poses along a diagonal of the stroke (every pose new, so nothing is reused
between samples):

The closed-form step is also timed at rotated poses (``planar_plan_step_rotated``), where
the model takes its general branch; the ratios use the zero-rotation poses of the baseline.

* **the numpy sample** (:func:`~benchmarks.solvers.baselines.planar_sample`): what a user writes from §3.2-3.3,
  vectorised over the coils with no Python loop per coil. It computes the weights of all
  84 coils, keeps those with d > 0, builds their Γ (6 × a) and solves the 6 × 6 system of
  eq. 16. ``planar_step_ratio`` = closed-form ``plan.step`` / it (goal <= 0.5), the plan
  warmed by use under the default policy (its runs past the compile point build the
  compiled closed form, whose one-sample call the step takes), and
  ``planar_step_numpy_ratio`` the same with ``compiled = False`` (the numpy path);
* **batched numpy** (:func:`~benchmarks.solvers.baselines.planar_batch`): the same over k samples, every coil in
  the batch (d = 0 drops the others). ``planar_run_ratio`` = ``plan.run`` samples/s /
  numpy's (goal >= 2.5): ``plan.run`` takes the planar model's compiled closed form
  (:mod:`allocator.emit`, ``PlanarModel.emit_c``), the numpy path without a C compiler;
* **numpy + raw DAQP**: the numpy sample, the peak box :math:`|i| \\le d\\,i_{peak}` met
  with the R-L slew window from the previous currents, and one raw ``daqp.solve``.
  ``planar_daqp_ratio`` = ``plan.step`` on DAQP with the amplifier (peak box and slew
  window at 4 kHz) / it (goal <= 1.0).

The absolute times sit beside the 250 µs of a 4 kHz sample. Tests never assert them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

import allocator
from allocator.backends.closed_form import min_norm
from plants.maglev.planar.actuator import PlanarMaglevActuator

from ..timing import throughput, time_warm_and_interleaved
from .baselines import PlanarSheet, RawDaqp, planar_batch, planar_sample

__all__ = [
    "PLANAR_GOALS",
    "planar_numpy_batch",
    "planar_numpy_sample",
    "planar_targets",
    "planar_targets_section",
]

#: Goals (``planar_run_ratio``: at least; the others: at most).
PLANAR_GOALS = {"planar_step_ratio": 0.5, "planar_run_ratio": 2.5, "planar_daqp_ratio": 1.0}
#: The time of one sample at 4 kHz [µs].
SAMPLE_US = 250.0


#: The baselines under the names this module gave them before they moved to
#: :mod:`benchmarks.solvers.baselines`.
_Sheet = PlanarSheet
planar_numpy_sample = planar_sample
planar_numpy_batch = planar_batch


def planar_targets(quick: bool = False) -> dict[str, Any]:
    """The three planar ratios and their absolute times, measured side by side."""
    act = PlanarMaglevActuator()
    p = act.params
    s = PlanarSheet(act)
    k = 300 if quick else 2000
    (x0, x1), (y0, y1) = act.schedule().stroke
    t = np.linspace(0.02, 0.98, k)
    xs, ys = x0 + (x1 - x0) * t, y0 + (y1 - y0) * t
    pz = float(p.gap)
    poses = np.column_stack([xs, ys, np.full(k, pz), np.zeros((k, 3))])
    w = np.array([0.0, 0.0, p.mass * 9.81, 0.0, 0.0, 0.0])
    turned = poses + np.array([0.0, 0.0, 0.0, 3e-4, -2e-4, 1e-3])
    xl, yl = xs.tolist(), ys.tolist()
    batch = 2000 if quick else 20_000
    tb = np.linspace(0.02, 0.98, batch)
    xb, yb = x0 + (x1 - x0) * tb, y0 + (y1 - y0) * tb
    pb = np.column_stack([xb, yb, np.full(batch, pz), np.zeros((batch, 3))])
    wb = np.tile(w, (batch, 1))
    # the closed-form plan.step timed as a real-time loop runs it, warmed by use under the
    # default policy (as the linear plan of engine_targets): its runs past the compile
    # point build the model's compiled closed form, whose one-sample call the step then
    # takes; the numpy path is timed beside it on a plan with compiled = False
    plan = act.plan()
    for _ in range(-(-(2**17) // batch) + 1):
        plan.run(wb, pb)
    plan_np = act.plan()
    plan_np.compiled = False
    sched = act.schedule()
    acts = [sched.active(poses[j : j + 1]) for j in range(k)]
    gams = [act.model._gamma(poses[j : j + 1], acts[j][0]) for j in range(k)]
    w3 = w[None, :, None]
    cases: dict[str, Any] = {
        "planar_numpy_sample": lambda j: planar_sample(s, w, xl[j], yl[j], pz),
        "planar_plan_step": lambda j: plan.step(w, poses[j]),
        "planar_plan_step_numpy": lambda j: plan_np.step(w, poses[j]),
        # the same poses turned by 0.3, -0.2 and 1 mrad: the general (rotated) branch
        "planar_plan_step_rotated": lambda j: plan.step(w, turned[j]),
        "part_schedule_active": lambda j: sched.active(poses[j : j + 1]),
        "part_model_effectiveness": lambda j: act.model._gamma(poses[j : j + 1], acts[j][0]),
        # eq. 16 on the active coils' Γ and weights, as the step calls it
        "part_min_norm": lambda j: min_norm(gams[j], acts[j][1], w3),
    }
    have_daqp = "daqp" in allocator.available_backends()
    if have_daqp:
        plan_d = act.plan("daqp", amplifier=act.amplifier())
        dt = 1.0 / p.sample_rate
        a = math.exp(-p.resistance * dt / p.inductance)
        span = (1.0 - a) * p.supply_voltage / p.resistance
        prev = np.zeros(act.n_coils)

        def numpy_then_daqp(j: int) -> object:
            coils, gam, d, _i = planar_sample(s, w, xl[j], yl[j], pz)
            cap = d * p.peak_current
            base = a * prev[coils]
            lo = np.maximum(-cap, base - span)
            hi = np.minimum(cap, base + span)
            i = RawDaqp(gam, d)(w, lo, hi)
            prev[:] = 0.0
            prev[coils] = i
            return i

        cases["planar_numpy_then_raw_daqp"] = numpy_then_daqp
        cases["planar_plan_step_daqp"] = lambda j: plan_d.step(w, poses[j])
    times = time_warm_and_interleaved(cases, k, block=25)
    med = {name: float(v["median_us"]) for name, v in times.items()}
    out: dict[str, Any] = {"goals": dict(PLANAR_GOALS), "timings": times}
    out["n_active"] = act.schedule().n_active
    out["planar_step_ratio"] = med["planar_plan_step"] / med["planar_numpy_sample"]
    out["planar_step_numpy_ratio"] = med["planar_plan_step_numpy"] / med["planar_numpy_sample"]
    out["planar_step_kernel_built"] = getattr(plan, "_k1", None) is not None
    if have_daqp:
        out["planar_daqp_ratio"] = med["planar_plan_step_daqp"] / med["planar_numpy_then_raw_daqp"]
    # plan.run as a warm user's plan runs it: through the model's compiled closed form
    # (allocator.emit; built once into the user cache), the numpy path without a compiler
    run_plan = act.plan()
    run_plan.compiled = True
    ours_tp = throughput(lambda: run_plan.run(wb, pb), batch, repeat=3)
    numpy_tp = throughput(lambda: planar_batch(s, wb, xb, yb, pz), batch, repeat=3)
    out["batch"] = batch
    out["plan_run_samples_per_s"] = ours_tp
    out["numpy_run_samples_per_s"] = numpy_tp
    out["planar_run_ratio"] = ours_tp / numpy_tp
    out["met"] = {
        key: (out[key] >= goal if key == "planar_run_ratio" else out[key] <= goal)
        for key, goal in PLANAR_GOALS.items()
        if key in out
    }
    return out


def planar_targets_section(perf: dict[str, Any]) -> str:
    """The Markdown of the planar targets, with the absolute times beside 250 µs."""
    from ..report import md_table

    tg = perf.get("planar_targets")
    if not tg:
        return ""
    med = {name: float(v["median_us"]) for name, v in tg["timings"].items()}
    what = {
        "planar_step_ratio": ("planar_plan_step", "planar_numpy_sample"),
        "planar_daqp_ratio": ("planar_plan_step_daqp", "planar_numpy_then_raw_daqp"),
    }
    rows = []
    for key, goal in PLANAR_GOALS.items():
        if key not in tg:
            continue
        if key == "planar_run_ratio":
            ours = f"{tg['plan_run_samples_per_s']:.3g} /s"
            base = f"{tg['numpy_run_samples_per_s']:.3g} /s"
            sign = ">="
            verdict = "met" if tg["met"][key] else f"missed by {goal / tg[key]:.2f}x (report only)"
        else:
            o, b = what[key]
            ours, base = f"{med[o]:.1f} µs", f"{med[b]:.1f} µs"
            sign = "<="
            verdict = "met" if tg["met"][key] else f"missed by {tg[key] / goal:.2f}x"
        rows.append([key, ours, base, tg[key], f"{sign} {goal:g}", verdict])
    step = (
        med["planar_plan_step_numpy"]
        if "planar_plan_step_numpy" in med
        else med["planar_plan_step"]
    )
    how = (
        f"The closed-form `plan.step` took {med['planar_plan_step']:.1f} µs through the "
        "compiled closed form's one-sample call (`step_into`; the kernel built by the plan's "
        "own warm-up runs, as in a real-time loop past 2¹⁷ samples). "
        if tg.get("planar_step_kernel_built")
        else "No kernel was built for the timed plan (no C compiler): its step took the numpy path. "
    )
    parts = med["part_schedule_active"] + med["part_model_effectiveness"]
    solve = med.get("part_min_norm", float("nan"))
    sched_share = med["part_schedule_active"] / med["planar_numpy_sample"]
    where = how + (
        f"Where the numpy path's `plan.step` ({step:.1f} µs, {100 * step / SAMPLE_US:.0f} % of "
        f"a {SAMPLE_US:.0f} µs sample at 4 kHz; `compiled = False`, "
        f"{step / med['planar_numpy_sample']:.2f}× the numpy sample) goes: the schedule's `active` (the weights of "
        f"84 coils, the padding to {tg['n_active']} coils and the σ_min test, which "
        f"evaluates Γ) {med['part_schedule_active']:.1f} µs, the model's Γ of the "
        f"{tg['n_active']} coils {med['part_model_effectiveness']:.1f} µs (the plan reuses the "
        f"σ_min test's), eq. 16 on those coils (`min_norm`: the equilibration, the 6 × 6 "
        f"Gram matrix, its Hadamard ratio and the LAPACK solve) {solve:.1f} µs, the rest "
        f"({step - parts - solve:.1f} µs with the Γ counted once more) the engine's checks, "
        "the judge of the answer and the result. The schedule's part alone is "
        f"{sched_share:.2f}× the numpy sample, which computes the same weights"
        + (
            f" (above the goal {PLANAR_GOALS['planar_step_ratio']:g} on its own)"
            if sched_share > PLANAR_GOALS["planar_step_ratio"]
            else ""
        )
        + ". At a rotated pose (0.3, "
        f"−0.2, 1 mrad) the warmed step takes {med['planar_plan_step_rotated']:.1f} µs."
    )
    if "planar_plan_step_daqp" in med:
        daqp = med["planar_plan_step_daqp"]
        where += (
            f" The DAQP step ({daqp:.1f} µs, against {med['planar_numpy_then_raw_daqp']:.1f} µs "
            "for the numpy sample, the peak box and slew window and one raw `daqp.solve`) "
            f"shares the schedule's {med['part_schedule_active']:.1f} µs and the Γ; the other "
            f"{daqp - parts:.1f} µs are the box of the active coils (peak and slew window), "
            "the scaled DAQP solve with its judge, and the result."
        )
    timing_rows = [
        [n, v["median_us"], v["interleaved_median_us"]] for n, v in tg["timings"].items()
    ]
    return (
        "### The planar actuator's targets (84 coils, 6 DOF)\n\n"
        "Ours / a plain numpy baseline over the active coils, side by side in one run "
        "(`benchmarks/solvers/planar_targets.py`; hover, zero rotation, a 1 mm gap, new "
        "poses along the stroke's diagonal).\n\n"
        + md_table(["key", "ours", "baseline", "ratio", "goal", ""], rows, digits=3)
        + "\n\n"
        + where
        + "\n\n"
        + md_table(["case", "warm median [µs]", "interleaved median [µs]"], timing_rows, digits=3)
        + "\n"
    )
