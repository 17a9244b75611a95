"""The compiled kernels' speed targets (docs/export.md): the compiled closed form against the numpy plan.

Measured side by side in one run on the 5-coil scheme (``benchmarks.export.generated``):

* ``compiled_ratio``: compiled batch samples/s (1 thread) over numpy ``plan.run``'s
  (goal >= 5), and ``fitted_compiled_ratio`` the same for the fitted map (the ``fitted``
  model of ``coilbench commutation``, its spline coefficients compiled in);
  ``compiled_ratio_2_threads`` the 2-thread batch over numpy ``plan.run``;
* ``compiled_samples_per_s``: ``{"nominal", "offsets", "fitted"}`` × ``{"1", "2"}``, the
  nominal model, one with coil offsets and a correction, and the fitted map, on 1 and 2
  threads (``CompiledCommutation.run(threads=...)``: contiguous chunks, one C call each
  with the GIL released), :data:`~benchmarks.export.generated.COMPILED_BATCH` = 10⁶
  samples per call in ``--quick`` too (goal: >= 2·10⁷ for the nominal model on 2 threads);
* ``compiled_wrapper_share``: the share of the 2-thread batch's time outside the C calls
  (allocating and first touching the result arrays, the status scan), and
  ``plan_run_kernel_share``: the share of ``plan.run``'s time (through the kernel) spent in
  the kernel call;
* ``compiled_step_ratio``: one sample through ctypes with preallocated buffers
  (``CompiledCommutation.step_into``) over the closed-form ``plan.step`` (goal <= 0.3),
  and ``compiled_step_us``.

Without a C compiler the figures are absent and ``compiled_targets`` says why.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from allocator.errors import BackendNotFound
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.codegen import generate

from ..constants import N_ACTIVE, TRAJECTORY_BATCH
from ..export.generated import compiled_throughput
from ..export.variants import variant

__all__ = ["COMPILED_GOALS", "compiled_targets", "compiled_targets_section"]

COMPILED_GOALS = {"compiled_ratio": 5.0, "fitted_compiled_ratio": 5.0, "compiled_step_ratio": 0.3}
STRETCH_SAMPLES_PER_S = 2e7


def compiled_targets(quick: bool = False) -> dict[str, Any]:
    """Compile the nominal, the offset and the fitted model's 5-coil closed form and time
    them against their numpy ``plan.run``."""
    nominal = LinearMaglevActuator()
    rng = np.random.default_rng(0)
    offsets = LinearMaglevActuator(coil_offsets=rng.normal(0.0, 1.5e-4, 10))
    corr = (rng.uniform(0.98, 1.02, 10), rng.normal(0.0, 0.02, 10))
    fitted = variant(nominal, "fitted")
    batch = 20_000 if quick else TRAJECTORY_BATCH
    out: dict[str, Any] = {"goals": dict(COMPILED_GOALS), "batch": batch}
    rates: dict[str, Any] = {}
    try:
        for name, act, model, c in (
            ("nominal", nominal, None, None),
            ("offsets", offsets, None, corr),
            ("fitted", nominal, fitted.model, fitted.correction),
        ):
            peak = float(act.params.peak_current)
            m = act.model if model is None else model
            src = generate(m, [act.scheme(N_ACTIVE)], peak=peak, correction=c)
            rates[name] = compiled_throughput(act, src, N_ACTIVE, batch, model=model, correction=c)
    except BackendNotFound as exc:
        out["why_not"] = str(exc)
        return out
    nom = rates["nominal"]
    out["timings"] = rates
    out["compiled_batch"] = int(nom["compiled_batch"])
    out["compiled_ratio"] = nom["1"] / nom["numpy"]
    out["compiled_ratio_2_threads"] = nom["2"] / nom["numpy"]
    out["fitted_compiled_ratio"] = rates["fitted"]["1"] / rates["fitted"]["numpy"]
    out["compiled_samples_per_s"] = {k: {"1": r["1"], "2": r["2"]} for k, r in rates.items()}
    out["compiled_wrapper_share"] = 1.0 - nom["2"] / nom["kernel_2"]
    out["plan_run_kernel_share"] = nom.get("plan_run_kernel_share")
    out["compiled_step_us"] = nom["step_us"]
    out["compiled_step_ratio"] = nom["step_us"] / nom["plan_step_us"]
    out["met"] = {
        "compiled_ratio": out["compiled_ratio"] >= COMPILED_GOALS["compiled_ratio"],
        "fitted_compiled_ratio": out["fitted_compiled_ratio"]
        >= COMPILED_GOALS["fitted_compiled_ratio"],
        "compiled_step_ratio": out["compiled_step_ratio"] <= COMPILED_GOALS["compiled_step_ratio"],
        "stretch_2_threads": nom["2"] >= STRETCH_SAMPLES_PER_S,
    }
    return out


def compiled_targets_section(perf: dict[str, Any]) -> str:
    """The Markdown of the compiled closed form's targets."""
    from ..report import md_table

    tg = perf.get("compiled_targets")
    if not tg:
        return ""
    if "why_not" in tg:
        return f"### Compiled closed form\n\nNot measured: {tg['why_not']}\n"
    r = tg["timings"]

    def verdict(key: str) -> str:
        if tg["met"][key]:
            return "met"
        return f"missed by {100 * (1 - tg[key] / COMPILED_GOALS[key]):.2g} % (see below)"

    rows = [
        [
            "compiled_ratio",
            f"{r['nominal']['1']:.3g} /s",
            f"{r['nominal']['numpy']:.3g} /s",
            tg["compiled_ratio"],
            ">= 5",
            verdict("compiled_ratio"),
        ],
        [
            "fitted_compiled_ratio",
            f"{r['fitted']['1']:.3g} /s",
            f"{r['fitted']['numpy']:.3g} /s",
            tg["fitted_compiled_ratio"],
            ">= 5",
            verdict("fitted_compiled_ratio"),
        ],
        [
            "compiled_ratio_2_threads",
            f"{r['nominal']['2']:.3g} /s",
            f"{r['nominal']['numpy']:.3g} /s",
            tg["compiled_ratio_2_threads"],
            "",
            "",
        ],
        [
            "compiled_step_ratio",
            f"{tg['compiled_step_us']:.3g} µs",
            f"{r['nominal']['plan_step_us']:.3g} µs",
            tg["compiled_step_ratio"],
            "<= 0.3",
            "met"
            if tg["met"]["compiled_step_ratio"]
            else f"missed by {tg['compiled_step_ratio'] / COMPILED_GOALS['compiled_step_ratio']:.3g}×",
        ],
    ]
    per = [[k, v["1"], v["2"]] for k, v in tg["compiled_samples_per_s"].items()]
    two = tg["compiled_samples_per_s"]["nominal"]["2"]
    stretch = (
        "met"
        if tg["met"]["stretch_2_threads"]
        else f"not met, by {STRETCH_SAMPLES_PER_S / two:.2g}×"
    )
    return (
        "### Compiled closed form (generated C) against the numpy plan\n\n"
        f"5 coils, side by side in one run (`benchmarks/solvers/compiled_targets.py`): numpy "
        f"`plan.run` on {tg['batch']} samples per call, the compiled batch on "
        f"{tg['compiled_batch']} per call.\n\n"
        + md_table(["key", "compiled", "numpy", "ratio", "goal", ""], rows, digits=3)
        + "\n\n`compiled_samples_per_s` (`CompiledCommutation.run(threads=2)`: two chunks, "
        "one C call each on a worker thread with the GIL released; the goal, 2·10⁷ nominal "
        f"on 2 threads, is {stretch}):\n\n"
        + md_table(["model", "1 thread [1/s]", "2 threads [1/s]"], per, digits=3)
        + f"\n\nThe wrapper's share of the 2-thread batch (allocating and first touching "
        f"the result arrays, the status scan): {tg['compiled_wrapper_share']:.2g}; the kernel "
        f"call's share of `plan.run` through the kernel: "
        f"{tg['plan_run_kernel_share'] or float('nan'):.2g} (the rest: the input checks, the "
        "wrench-error test and the result arrays).\n"
    )
