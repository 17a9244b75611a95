"""Speed targets of a fitted model against the analytic one (design.md's ``model_*`` keys).

``coilbench solvers`` fits draw 1 of the true plant itself (load-cell sweeps of the
default protocol, :func:`plants.maglev.fit.fit_profile`, about a second) and times,
side by side in one run, closed-form plans of the 5-coil scheme on the analytic model
(eqs. 3-6) and on the fitted model (with its amplifier correction):

* ``model_step_ratio``: ``plan.step`` fitted / analytic, warm medians on the poses of
  ``plan_step_ratio`` (goal <= 2);
* ``model_run_ratio``: ``plan.run`` samples per second fitted / analytic, 10⁵ samples
  per call, best of 5 (goal >= 0.3). Both plans are timed on their numpy paths, as the
  goal was set; their ``run`` also takes a compiled kernel (docs/export.md), and those
  rates are reported beside them (``analytic_compiled``, ``fitted_compiled``).

Both go into the ``performance`` object of ``solvers/results.json``; tests never assert
them.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

from allocator import Plan
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.fit import fit_profile
from plants.maglev.measurement import measure
from plants.maglev.true import TrueMaglevActuator

from ..constants import CLEARANCE, N_ACTIVE, TRAJECTORY_BATCH, WARM_BLOCK, WRENCH
from ..export.generated import numpy_plan
from ..timing import throughput, time_warm_and_interleaved

__all__ = ["MODEL_GOALS", "model_targets", "model_targets_section"]

#: fitted / analytic goals (``model_run_ratio`` is a throughput ratio: at least).
MODEL_GOALS = {"model_step_ratio": 2.0, "model_run_ratio": 0.3}
#: The draw and load-cell seed of the fit (those of ``coilbench commutation``).
FIT_DRAW, FIT_NOISE_SEED = 1, 3


def model_targets(quick: bool = False) -> dict[str, Any]:
    """Time the analytic and the fitted model's plans side by side."""
    act = LinearMaglevActuator()
    plant = TrueMaglevActuator(seed=FIT_DRAW)
    fit = fit_profile(measure(plant, act.scheme(N_ACTIVE).stroke, seed=FIT_NOISE_SEED), act.params)
    plans = {
        "analytic": numpy_plan(act, N_ACTIVE),  # the numpy path, as the goal was set
        # the numpy path too: whether a plan finds its kernel in the user cache must not
        # decide the ratio (the fitted model has a compiled kernel too, docs/export.md)
        "fitted": numpy_plan(act, N_ACTIVE, model=fit.model, correction=fit.correction),
        "analytic_compiled": act.plan(N_ACTIVE),  # what the analytic plan takes now
        "fitted_compiled": act.plan(N_ACTIVE, model=fit.model, correction=fit.correction),
    }
    plans["analytic_compiled"].compiled = True  # a warm user's plans: through their kernels
    plans["fitted_compiled"].compiled = True
    k = 300 if quick else 2000
    x = np.linspace(*act.scheme(N_ACTIVE).stroke, k)
    poses = np.stack([x, np.full(k, CLEARANCE), np.zeros(k)], axis=1)
    w = WRENCH.copy()

    def stepper(plan: Plan) -> Callable[[int], object]:
        return lambda j: plan.step(w, poses[j])

    cases = {f"plan_step_{name}": stepper(plans[name]) for name in ("analytic", "fitted")}
    times = time_warm_and_interleaved(cases, k, block=WARM_BLOCK)
    med = {name: float(v["median_us"]) for name, v in times.items()}
    batch = 20_000 if quick else TRAJECTORY_BATCH
    xb = np.linspace(*act.scheme(N_ACTIVE).stroke, batch)
    wb = np.broadcast_to(WRENCH, (batch, 3)).copy()
    pb = np.stack([xb, np.full(batch, CLEARANCE), np.zeros(batch)], axis=1)
    rates: dict[str, float] = {}
    for _ in range(2):  # alternate, so that both see the same machine state
        for name, plan in plans.items():
            rate = throughput(partial(plan.run, wb, pb), batch)
            rates[name] = max(rates.get(name, 0.0), rate)
    out: dict[str, Any] = {
        "goals": dict(MODEL_GOALS),
        "timings": times,
        "run_samples_per_s": rates,
        "model_step_ratio": med["plan_step_fitted"] / med["plan_step_analytic"],
        "model_run_ratio": rates["fitted"] / rates["analytic"],
        "fit": {
            "readings": fit.readings,
            "iterations": fit.iterations,
            "map_nodes": int(fit.model.u.size * fit.model.gaps.size),
        },
    }
    out["met"] = {
        "model_step_ratio": out["model_step_ratio"] <= MODEL_GOALS["model_step_ratio"],
        "model_run_ratio": out["model_run_ratio"] >= MODEL_GOALS["model_run_ratio"],
    }
    return out


def model_targets_section(perf: dict[str, Any]) -> str:
    """The Markdown table of the measured-Γ speed targets."""
    from ..report import md_table

    tg = perf.get("model_targets")
    if not tg:
        return ""
    med = {name: float(v["median_us"]) for name, v in tg["timings"].items()}
    rates = tg["run_samples_per_s"]
    rows = [
        [
            "model_step_ratio",
            f"{med['plan_step_fitted']:.2f} µs",
            f"{med['plan_step_analytic']:.2f} µs",
            tg["model_step_ratio"],
            "<= 2",
            "met" if tg["met"]["model_step_ratio"] else "missed",
        ],
        [
            "model_run_ratio",
            f"{rates['fitted']:.4g} /s",
            f"{rates['analytic']:.4g} /s",
            tg["model_run_ratio"],
            ">= 0.3",
            "met" if tg["met"]["model_run_ratio"] else "missed",
        ],
    ]
    return (
        "### Measured Γ models: speed against the analytic model\n\n"
        f"The fitted model of draw 1 ({tg['fit']['readings']} load-cell readings, a "
        f"{tg['fit']['map_nodes']}-node map, cubic in u, linear in the clearance) against eqs. 3-6, "
        "closed form, 5 coils, the same poses as `plan_step_ratio`, side by side in one run "
        "(`plan.step`: warm medians; `plan.run`: samples/s, 10⁵ per call, best of 5).\n\n"
        + md_table(["key", "fitted", "analytic", "ratio", "goal", ""], rows, digits=3)
        + f"\n\nThe analytic `plan.run` above is its numpy path, as the goal was set. An analytic "
        f"plan's `run` now takes the compiled closed form (docs/export.md): "
        f"{rates['analytic_compiled']:.4g} samples/s in this run, "
        f"{rates['analytic_compiled'] / rates['fitted']:.2g}× the fitted model's numpy path; the "
        f"fitted plan through its own compiled kernel (allocator.emit): "
        f"{rates.get('fitted_compiled', float('nan')):.4g} samples/s.\n"
    )
