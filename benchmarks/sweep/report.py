"""``DIR/sweep/report.md`` of ``coilbench sweep``."""

from __future__ import annotations

from typing import Any

from ..report import md_figures, md_table
from .analysis import DEMAND, TY_SPEC
from .spec import MODELS, RIPPLE_STEP

__all__ = ["report_md"]

_NAMES = {"nominal": "nominal", "section_v": "section V", "fitted": "fitted"}


def _num(v: float | None) -> str:
    return "-" if v is None else f"{v:.3g}"


def _mn(v: float | None) -> float | None:
    return None if v is None else v * 1e3


def _pct(v: float | None) -> float | None:
    return None if v is None else 100.0 * v


def _ripple_tables(results: dict[str, Any]) -> list[str]:
    sweep = results["sweep"]
    parts = []
    for n in sweep["schemes"]:
        rows = []
        for model in MODELS:
            for lv, schemes in results["levels"].items():
                e = schemes[str(n)][model]
                rows.append(
                    [
                        _NAMES[model],
                        lv,
                        e["draws"],
                        _mn(e["fx_rms_p50_N"]),
                        _mn(e["fx_rms_p95_N"]),
                        _mn(e["fx_rms_p99_N"]),
                        _mn(e["fz_rms_p95_N"]),
                        _mn(e["ty_rms_p95_Nm"]),
                        _pct(e["yield"]),
                        e["spec_for_95_yield"],
                    ]
                )
        parts.append(
            f"### {n} active coils\n\n"
            + md_table(
                [
                    "model",
                    "level",
                    "draws",
                    "Fx RMS P50 [mN]",
                    "P95 [mN]",
                    "P99 [mN]",
                    "Fz RMS P95 [mN]",
                    "Ty RMS P95 [mN·m]",
                    "yield [%]",
                    "spec for 95 % yield",
                ],
                rows,
                digits=3,
            )
        )
    return parts


def _recovery_table(results: dict[str, Any]) -> str:
    rows = []
    for lv, schemes in results["recovery"].items():
        for n, models in schemes.items():
            rows.append(
                [lv, n]
                + [_pct(models[m]["p95_removed_fraction"]) for m in MODELS[1:]]
                + [models[m]["median_ratio_nominal_over_model"] for m in MODELS[1:]]
            )
    return md_table(
        [
            "level",
            "coils",
            "section V: P95 removed [%]",
            "fitted: P95 removed [%]",
            "section V: median nominal/model",
            "fitted: median nominal/model",
        ],
        rows,
        digits=3,
    )


def _closed_loop_table(results: dict[str, Any]) -> str:
    rows = []
    for lv, schemes in results["levels"].items():
        for n, models in schemes.items():
            rows.append(
                [lv, n]
                + [
                    None
                    if models[m]["fast_x_peak_p95_m"] is None
                    else models[m]["fast_x_peak_p95_m"] * 1e6
                    for m in MODELS
                ]
                + [
                    None
                    if models[m]["fast_theta_peak_p95_rad"] is None
                    else models[m]["fast_theta_peak_p95_rad"] * 1e6
                    for m in MODELS
                ]
            )
    return md_table(
        ["level", "coils"]
        + [f"{_NAMES[m]} x peak P95 [µm]" for m in MODELS]
        + [f"{_NAMES[m]} θ peak P95 [µrad]" for m in MODELS],
        rows,
        digits=3,
    )


def _runtime(results: dict[str, Any]) -> str:
    rt = results["runtime"]
    proj = results["projection"]
    sp = rt.get("speedup_2_vs_1")
    if sp is None:
        verdict = f"not measured ({rt.get('why_no_speedup', 'unknown')})"
    elif rt["speedup_met"]:
        verdict = f"{sp:.2f}× (meets the {rt['speedup_target']}× target)"
    else:
        short = rt["speedup_target"] - sp
        verdict = f"{sp:.2f}× (misses the {rt['speedup_target']}× target by {short:.2f})"
    why = ""
    comp = rt.get("compute_speedup_2_vs_1")
    if sp is not None and not rt["speedup_met"] and comp is not None:
        slower = rt["task_s_2"] / rt["task_s_1"] - 1.0
        why = (
            f"\n\n**Why the speed-up misses:** a task ran {100 * slower:.0f} % slower beside "
            f"another than alone ({rt['task_s_1']:.2f} against {rt['task_s_2']:.2f} s, median), "
            f"so the tasks' own times allow only {comp:.2f}×; the rest "
            f"({100 * max(0.0, 1 - sp / comp):.0f} %) is the engine (submission, the last "
            "task's tail). Two workers share the machine's cache, memory bandwidth and, on a "
            "virtual machine, its host; rerun to see the run-to-run spread."
        )
    rows = [
        [
            "tasks run now (done / failed after retry / retried)",
            f"{rt['tasks']} ({rt['done']} / {rt['failed']} / {rt['retried']})",
        ],
        ["tasks skipped as already in the dataset (resume)", rt["skipped_finished"]],
        ["workers", f"{rt['workers']} ({rt['scheduler']})"],
        ["cluster start-up [s]", rt["startup_s"]],
        ["wall time of the tasks [s]", rt["wall_s"]],
        ["tasks/s", rt["tasks_per_s"]],
        ["median task time [s]", rt["task_s_median"]],
        ["tasks/s on 1 worker (scale run)", rt.get("tasks_per_s_1")],
        ["tasks/s on 2 workers (scale run)", rt.get("tasks_per_s_2")],
        ["speed-up 2 vs 1", verdict],
        [
            "median task time alone / beside another [s]",
            f"{_num(rt.get('task_s_1'))} / {_num(rt.get('task_s_2'))}",
        ],
        ["compute-only speed-up (2 × alone / beside)", rt.get("compute_speedup_2_vs_1")],
        ["no-op round trip, one at a time [ms]", rt["noop_roundtrip_ms"]],
        ["no-op, pipelined, per task [ms]", rt["noop_pipelined_ms"]],
        ["whole command [s]", rt["total_s"]],
    ]
    text = md_table(["", "value"], rows, digits=3) + why
    if proj.get("available"):
        text += (
            f"\n\n**Projection, not a measurement:** {proj['draws']:,} draws on a "
            f"{proj['cores']}-core cluster at this run's median task time "
            f"({proj['task_s']:.2f} s) and the measured 2-worker efficiency "
            f"({100 * proj['parallel_efficiency']:.0f} %) need about "
            f"{proj['compute_s'] / 60:.0f} min of compute; the scheduler's per-task cost "
            f"(the pipelined no-op) adds up to {proj['scheduler_overhead_s'] / 60:.1f} min, "
            "overlapped with it. Network, data transfer and a different CPU are not in it."
        )
    return text


def report_md(results: dict[str, Any], plots: list[str]) -> str:
    """The Markdown report."""
    sweep = results["sweep"]
    fails = results["failures"]
    spec_n = sweep["spec"] * DEMAND
    out = [
        "# coilbench sweep: Monte-Carlo tolerance study",
        "",
        f"{sweep['draws']} draws per level at levels {', '.join(f'{v:g}' for v in sweep['levels'])} "
        "(× the default σ's of docs/true_plant.md: coil placement 0.15 mm, amplifier offset "
        f"20 mA, amplifier gain 1 %), root seed {sweep['seed']}, schemes "
        f"{', '.join(map(str, sweep['schemes']))}. Per draw: section V calibration and the "
        "fitted profile (15 360 load-cell readings), then the §V constant wrench "
        f"(10 N, 10 N, 0) along every stroke every {RIPPLE_STEP * 1e3:g} mm at 2 mm "
        "through the true plant; ripple = RMS of true minus demanded wrench, mean included."
        + (" With `--closed-loop`, the fast move too." if sweep["closed_loop"] else ""),
        "",
        f"Rows in this report: {sweep['rows']}, from the dataset `{sweep['dataset']}` (all "
        "runs of this sweep, resumed ones included).",
        "",
        f"**Yield** = fraction of draws with max(Fx RMS, Fz RMS) ≤ {spec_n:g} N "
        f'({sweep["spec"]:g} × {DEMAND:g} N) and Ty RMS ≤ {TY_SPEC:g} N·m; "spec for 95 % '
        'yield" is the smallest `--spec` that 95 % of the draws would meet (- where Ty fails '
        "for more than 5 %).",
        "",
        "## Ripple percentiles and yield",
        "",
        *[p + "\n" for p in _ripple_tables(results)],
        "## What each calibration recovers",
        "",
        "Fraction of the nominal commutation's P95 force ripple (max of Fx, Fz RMS) that the "
        "calibration removes, and the median over draws of nominal / calibrated on the same "
        "build.",
        "",
        _recovery_table(results),
        "",
    ]
    if sweep["closed_loop"]:
        out += ["## Closed loop: the fast move", "", _closed_loop_table(results), ""]
    out += [
        "## Failures",
        "",
        f"Failed attempts recorded: {fails['attempts_failed']}; draws without rows after "
        f"their retry: {fails['draws_without_rows']}.",
        "",
    ]
    if fails["examples"]:
        out += [
            md_table(
                ["level", "draw", "attempt", "error"],
                [[e["level"], e["draw"], e["attempt"], e["error"]] for e in fails["examples"]],
            ),
            "",
        ]
    out += ["## Runtime", "", _runtime(results), ""]
    if plots:
        out += ["## Plots", "", md_figures(plots), ""]
    return "\n".join(out)
