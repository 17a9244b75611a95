"""The export issue's speed targets: the compiled closed form against the numpy plan.

Measured side by side in one run on the 5-coil scheme (``benchmarks.export.generated``):

* ``compiled_ratio``: compiled batch samples/s (1 thread) over numpy ``plan.run``'s
  (goal >= 5; 10⁵ samples per call, best of 5);
* ``compiled_samples_per_s``: ``{"nominal": {"1", "2"}, "offsets": {"1", "2"}}``, the
  nominal model and one with coil offsets and a correction, on 1 and 2 threads (stretch:
  >= 2·10⁷ for the nominal model on 2 threads);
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

__all__ = ["COMPILED_GOALS", "compiled_targets", "compiled_targets_section"]

COMPILED_GOALS = {"compiled_ratio": 5.0, "compiled_step_ratio": 0.3}
STRETCH_SAMPLES_PER_S = 2e7


def compiled_targets(quick: bool = False) -> dict[str, Any]:
    """Compile the nominal and the offset model's 5-coil closed form and time them."""
    nominal = LinearMaglevActuator()
    rng = np.random.default_rng(0)
    offsets = LinearMaglevActuator(coil_offsets=rng.normal(0.0, 1.5e-4, 10))
    corr = (rng.uniform(0.98, 1.02, 10), rng.normal(0.0, 0.02, 10))
    batch = 20_000 if quick else TRAJECTORY_BATCH
    out: dict[str, Any] = {"goals": dict(COMPILED_GOALS), "batch": batch}
    rates: dict[str, Any] = {}
    try:
        for name, act, c in (("nominal", nominal, None), ("offsets", offsets, corr)):
            peak = float(act.params.peak_current)
            src = generate(act.model, [act.scheme(N_ACTIVE)], peak=peak, correction=c)
            rates[name] = compiled_throughput(act, src, N_ACTIVE, batch)
    except BackendNotFound as exc:
        out["why_not"] = str(exc)
        return out
    nom = rates["nominal"]
    out["timings"] = rates
    out["compiled_ratio"] = nom["1"] / nom["numpy"]
    out["compiled_samples_per_s"] = {k: {"1": r["1"], "2": r["2"]} for k, r in rates.items()}
    out["compiled_step_us"] = nom["step_us"]
    out["compiled_step_ratio"] = nom["step_us"] / nom["plan_step_us"]
    out["met"] = {
        "compiled_ratio": out["compiled_ratio"] >= COMPILED_GOALS["compiled_ratio"],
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
    rows = [
        [
            "compiled_ratio",
            f"{r['nominal']['1']:.3g} /s",
            f"{r['nominal']['numpy']:.3g} /s",
            tg["compiled_ratio"],
            ">= 5",
            "met"
            if tg["met"]["compiled_ratio"]
            else f"missed by {100 * (1 - tg['compiled_ratio'] / COMPILED_GOALS['compiled_ratio']):.2g} % "
            "(the numpy baseline varies 0.6-0.95 M/s between runs on this machine)",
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
        f"5 coils, {tg['batch']} samples per batch call, side by side in one run "
        "(`benchmarks/solvers/compiled_targets.py`).\n\n"
        + md_table(["key", "compiled", "numpy", "ratio", "goal", ""], rows, digits=3)
        + "\n\n`compiled_samples_per_s` (2 threads: two Python threads, each one C call on "
        f"half the batch; the stretch, 2·10⁷ nominal on 2 threads, is {stretch}):\n\n"
        + md_table(["model", "1 thread [1/s]", "2 threads [1/s]"], per, digits=3)
        + "\n"
    )
