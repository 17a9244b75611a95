"""``performance`` keys of the constrained commutation in C (``coilbench solvers``).

* ``constrained_c_us`` → ``{median_us, p99_us, max_us, max_iterations}``: each
  ``cbl_step`` of :mod:`allocator.emit_limits` timed inside C (``CLOCK_MONOTONIC`` around
  the call) over the 10⁵-sample fast move of :func:`benchmarks.export.constrained.fast_move`
  (10 kHz, 14 m/s², 12 V slew window, the nominal model's 6-coil scheme on DAQP), in the
  quick and the default run alike; ``max_iterations`` the most DAQP iterations of a sample.
* ``constrained_c_ratio``: that median over the median of :meth:`allocator.Plan.step` on
  DAQP along the first :data:`PY_SAMPLES` samples of the same move (goal ≤ 0.1).
* ``constrained_c``: the details (the samples, the equivalence over the Python samples:
  status mismatches and the largest current difference), or why it was not measured.
"""

from __future__ import annotations

from typing import Any

from allocator.emit_limits import CompiledConstrained
from allocator.errors import BackendNotFound
from plants.maglev.actuator import LinearMaglevActuator

from ..export.constrained import Move, compare, constrained_plan, fast_move, python_path

__all__ = ["PY_SAMPLES", "constrained_c_figures", "constrained_c_note"]

#: Samples of ``plan.step`` timed (and compared) in the quick and the default run.
PY_SAMPLES = {"quick": 5_000, "default": 20_000}


def constrained_c_figures(quick: bool) -> dict[str, Any]:
    """The ``constrained_c_us``, ``constrained_c_ratio`` and ``constrained_c`` keys."""
    act = LinearMaglevActuator()
    plan = constrained_plan(act)
    try:
        cc = CompiledConstrained(plan)
    except BackendNotFound as exc:
        return {
            "constrained_c_us": None,
            "constrained_c_ratio": None,
            "constrained_c": {"why_not": str(exc)},
        }
    move = fast_move(act)
    k = PY_SAMPLES["quick" if quick else "default"]
    sub = Move(move.poses[:k], move.wrenches[:k], move.velocities[:k], move.start)
    eq = compare(cc, python_path(constrained_plan(act), sub), move)
    return {
        "constrained_c_us": eq["c_us"],
        "constrained_c_ratio": eq["c_us"]["median_us"] / eq["python_step_median_us"],
        "constrained_c": {
            "samples_timed": eq["samples_timed"],
            "python_samples": eq["samples"],
            "python_step_median_us": eq["python_step_median_us"],
            "cpu_time_us": eq["c_cpu_us"],
            "status_mismatches": eq["status_mismatches"],
            "max_current_difference_A": eq["max_current_difference_A"],
            "wrench_limited_samples": eq["wrench_limited_samples"],
            "bound_active_samples": eq["bound_active_samples"],
        },
    }


def constrained_c_note(perf: dict[str, Any]) -> str:
    """One sentence of the report on the constrained C (empty when not measured)."""
    us, ratio = perf.get("constrained_c_us"), perf.get("constrained_c_ratio")
    info = perf.get("constrained_c") or {}
    if not us or ratio is None:
        why = info.get("why_not")
        return f" Constrained C not measured: {why}." if why else ""
    return (
        f" The same commutation as generated C on DAQP's C (`coilbench export --limits`, "
        f"{info['samples_timed']} samples of the 10 kHz fast move timed inside C): "
        f"{us['median_us']:.2f} µs median, p99 {us['p99_us']:.2f} µs, max {us['max_us']:.0f} µs, "
        f"at most {us['max_iterations']} DAQP iterations a sample (thread CPU time: max "
        f"{info['cpu_time_us']['max_us']:.1f} µs); "
        f"`constrained_c_ratio` {ratio:.3g} against `plan.step` ({info['python_step_median_us']:.1f} "
        f"µs median over {info['python_samples']} samples; goal ≤ 0.1), "
        f"{info['status_mismatches']} status mismatches and at most "
        f"{info['max_current_difference_A']:.2g} A apart on those samples."
    )
