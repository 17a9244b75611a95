"""The sections of ``solvers/report.md``, one function each, in report order.

:func:`benchmarks.solvers.run` joins them (with the engine's targets of
:mod:`~benchmarks.solvers.targets` and the real-time tables of
:mod:`~benchmarks.solvers.performance`) into the report.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..report import md_figures, md_table
from . import scenarios as sc
from .constrained_c import constrained_c_note

__all__ = [
    "closed_form_note",
    "coil_failure_note",
    "fast_move_note",
    "figures",
    "intro",
    "machine_note",
    "performance_intro",
    "performance_table",
    "scenario_section",
    "scenarios_table",
]


def intro(slow: Sequence[str], slow_cap: int) -> str:
    """Title and method: persistent allocator, timing, the slow paths' cap, success."""
    return (
        "# Solvers on the same allocation scenarios\n"
        "\n"
        "Every backend runs in a persistent `allocator.Allocator` through `solve_arrays`, "
        "sample after sample (warm-started where the solver can). Times are per call, "
        "first call (solver set-up) excluded and reported as `setup_us` in results.json. "
        f"Slow paths ({', '.join(slow)}, and every `cvxpy:*`) run on the first "
        f"{slow_cap} samples of each scenario. A sample "
        "succeeds when its status is optimal or wrench_limited and its bound violation and "
        "deviation from the reference are both <= 1e-6 A. `max eq. residual` is the "
        "relative wrench error over the samples whose reference meets the demand.\n"
    )


def scenarios_table(scen: dict[str, sc.Scenario]) -> str:
    """Every scenario: name, number of samples, description."""
    return md_table(
        ["scenario", "samples", "what"],
        [[n, len(s.samples), s.description] for n, s in scen.items()],
    )


def fast_move_note(fm: dict[str, Any]) -> str:
    """``fast_move``: speed, move, supply, and how often the slew window binds."""
    return (
        f"\n`fast_move`: top speed {fm['top_speed_m_per_s']:.3f} m/s, move "
        f"{fm['move_m'] * 1e3:.1f} mm, supply {fm['supply_V']:g} V at {fm['sample_rate_Hz']:g} Hz: "
        f"the slew window binds on {100 * fm['slew_binding_fraction']:.1f} % of the samples.\n"
    )


def coil_failure_note(cf: dict[str, Any]) -> str:
    """``coil_failure``: the dead coil and the conditioning of Γ D Γᵀ."""
    conds = np.asarray(cf["cond_gram"])
    return (
        f"`coil_failure`: coil {cf['failed_coil'] + 1} dead; cond(Γ D Γᵀ) median "
        f"{np.median(conds):.3g}, max {np.max(conds):.3g} over the active sets.\n"
    )


def scenario_section(sname: str, rows: dict[str, Any]) -> str:
    """One scenario: latency, success and accuracy per backend."""
    keys = (
        "samples",
        "median_us",
        "p99_us",
        "max_us",
        "success_rate",
        "max_equality_residual",
        "max_bound_violation",
        "max_deviation_from_reference",
        "median_iterations",
    )
    table = md_table(
        [
            "backend",
            "samples",
            "median [µs]",
            "p99 [µs]",
            "max [µs]",
            "success",
            "max eq. residual",
            "max bound viol. [A]",
            "max dev. [A]",
            "median iter.",
        ],
        [[b, *(r[k] for k in keys)] for b, r in rows.items()],
        digits=3,
    )
    return f"\n## {sname}\n\n{table}"


def performance_intro(perf: dict[str, Any]) -> str:
    """Heading and method of the persistent-allocator against raw-solver comparison."""
    return (
        "\n## Performance: persistent allocator against the raw solver\n"
        "\n"
        f"Scenario `{perf['scenario']}` (samples with every weight > 0). Warm: blocks of "
        "consecutive calls per case in rotating order; interleaved: one call of each case in "
        "turn (`benchmarks/timing.py`). *ours*: `Allocator.solve_arrays` with its cheap "
        "checks; *raw*: the "
        "solver's own persistent object, arrays built from Γ, w, d and the bounds (scaling "
        "included), update + solve (OSQP warm-started, DAQP with its working set reset). *unchecked*: `solve_arrays(check=False)`; "
        "*with problem*: `AllocationProblem(...)` construction + `Allocator.solve`.\n"
    )


def performance_table(perf: dict[str, Any]) -> str:
    """Per raw-compared backend: ours against raw, warm and interleaved, and the variants."""
    return md_table(
        [
            "backend",
            "ours [µs]",
            "raw [µs]",
            "ratio",
            "ours p99 [µs]",
            "interleaved ours / raw [µs]",
            "ratio interleaved",
            "unchecked [µs]",
            "with problem [µs]",
            "max |ours − raw| [A]",
        ],
        [
            [
                k,
                v["ours_median_us"],
                v["raw_median_us"],
                v["ratio"],
                v["ours_p99_us"],
                f"{v['ours_interleaved_median_us']:.2f} / {v['raw_interleaved_median_us']:.2f}",
                v["ratio_interleaved"],
                v["ours_unchecked_median_us"],
                v["ours_with_problem_construction_median_us"],
                v["max_difference_A"],
            ]
            for k, v in perf.items()
            if isinstance(v, dict) and "ours_median_us" in v
        ],
        digits=3,
    )


_N = sc.N_ACTIVE  # the constrained path runs the scenarios' scheme


def closed_form_note(perf: dict[str, Any]) -> str:
    """Closed form, one commutation sample, the batched trajectory and the constrained path."""
    return (
        f"\nClosed form (`Allocator('closed-form').solve_arrays`): {perf['closed_form_median_us']:.2f} µs "
        f"median; best constrained / closed form = {perf.get('best_constrained_vs_closed_form', float('nan')):.2f}. "
        f"One commutation sample (Γ build + closed form, `act.plan(5).step`): "
        f"{perf['commutation_sample_us']:.2f} µs; batched trajectory: "
        f"{perf['trajectory_samples_per_s'] / 1e6:.2f} M samples/s. Constrained commutation "
        f"along a trajectory (`act.plan({_N}, backend, amplifier=...).run`, d-scaled 10 A peak "
        "and 12 V slew window, one persistent solver), wall time per sample: "
        + ", ".join(
            f"{b} {v:.1f} µs" for b, v in perf.get("constrained_path_sample_us", {}).items()
        )
        + "."
        + _step_note(perf.get("constrained_step_us"))
        + constrained_c_note(perf)
        + "\n"
    )


def _step_note(step: dict[str, float] | None) -> str:
    """The constrained samples one ``Plan.step`` at a time (empty without DAQP)."""
    if not step:
        return ""
    return (
        " The same samples one call at a time through "
        f"`act.plan({_N}, 'daqp', amplifier=...).step` (the real-time loop: "
        f"Γ and weights of the active coils, bounds, DAQP): {step['median_us']:.1f} µs "
        f"median, p99 {step['p99_us']:.1f} µs, max {step['max_us']:.0f} µs."
    )


def machine_note(meta: dict[str, Any]) -> str:
    """CPU, Python and the installed dependencies' versions."""
    deps = ", ".join(f"{k} {v}" for k, v in meta["dependencies"].items() if v)
    built = meta.get("native")
    native = (
        "built" if built is True else "not built (the Python steps ran)" if built is False else "?"
    )
    return (
        f"\nCPU: {meta['cpu']} ({meta['cpu_count']} cores); Python {meta['python']}; {deps}. "
        f"The typed calls' compiled common path (`allocator._native`): {native}.\n"
    )


def figures(plots: list[str]) -> str:
    """The PNGs."""
    return "\n" + md_figures(plots) + "\n"
