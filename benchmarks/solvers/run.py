"""``coilbench solvers``: every available backend on the same allocation scenarios.

Scenarios (:mod:`benchmarks.solvers.scenarios`): ``sweep``, ``peak_limit_ok``,
``peak_limit_short``, ``fast_move``, ``coil_failure`` (maglev actuator, reference cvxpy +
Clarabel at tolerance 1e-10, made exact on its active face), ``f18_sls``, ``f18_wls``, ``admire7``
(aircraft cases, published references). Each backend runs in a persistent
:class:`allocator.Allocator` through :meth:`~allocator.Allocator.solve_arrays`, sample
after sample (warm-started where the solver can), timed per call. The slow paths
(cvxpy, and qpsolvers to OSQP, Clarabel, HiGHS or SCS, which rebuild the solver on
every call) run on the first :data:`SLOW_CAP` samples of a scenario.

A sample succeeds when its status is ``"optimal"`` or ``"wrench_limited"`` and both its
bound violation and its deviation from the reference are at most 1e-6 A.
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path
from typing import Any

import numpy as np

import allocator
from allocator.errors import BackendNotFound
from plants.maglev.actuator import LinearMaglevActuator

from ..report import Progress, atomic_write_json, atomic_write_text, md_table, run_meta, save_figure
from . import scenarios as sc
from .metrics import TOL, performance, run_backend
from .performance import report_section
from .targets import targets_section

__all__ = ["NAME", "SLOW", "TOL", "backends", "run", "run_backend", "summary"]

NAME = "solvers"
#: Backends that rebuild a solver (or a cvxpy canonicalisation) on every call.
SLOW = ("cvxpy", "qpsolvers:osqp", "qpsolvers:clarabel", "qpsolvers:highs", "qpsolvers:scs")
SLOW_CAP = {"default": 200, "quick": 8}
SAMPLES = {"default": 500, "quick": 24}
SCENARIO_ORDER = (
    "sweep",
    "peak_limit_ok",
    "peak_limit_short",
    "fast_move",
    "coil_failure",
    "f18_sls",
    "f18_wls",
    "admire7",
)


def _is_slow(name: str) -> bool:
    return name.startswith("cvxpy") or name in SLOW


def backends() -> list[str]:
    """The closed form and every available constrained backend."""
    return ["closed-form", *allocator.available_backends()]


# ---- report ------------------------------------------------------------------------------
def _plots(
    out: Path, results: dict[str, Any], scen: dict[str, sc.Scenario], curr: dict[str, Any]
) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    table = results["scenarios"]
    bk = sorted({b for s in table.values() for b in s}, key=lambda b: (b != "closed-form", b))
    fig, ax = plt.subplots(figsize=(10, 4.8))
    for j, sname in enumerate(SCENARIO_ORDER):
        if sname not in table:
            continue
        xs, med, p99 = [], [], []
        for k, b in enumerate(bk):
            r = table[sname].get(b)
            if r is None:
                continue
            xs.append(k + (j - 3.5) * 0.08)
            med.append(r["median_us"])
            p99.append(r["p99_us"])
        ax.errorbar(
            xs,
            med,
            yerr=[np.zeros(len(med)), np.array(p99) - np.array(med)],
            fmt="o",
            ms=4,
            capsize=2,
            label=sname,
        )
    ax.set_yscale("log")
    ax.set_xticks(range(len(bk)))
    ax.set_xticklabels(bk, rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("solve time per sample [µs] (median, bar to p99)")
    ax.set_title("Latency per backend and scenario (persistent Allocator.solve_arrays)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=4)
    save_figure(fig, out / "latency.png")
    names.append("latency.png")

    fig, axes = plt.subplots(3, 1, figsize=(9, 9.5))
    for ax, sname, title in (
        (axes[0], "sweep", "no limits (closed form)"),
        (axes[1], "peak_limit_short", f"|i_k| <= d_k·{sc.PEAK_SHORT} A (DAQP, exact priority)"),
    ):
        s = scen[sname]
        x_lo, x_hi = LinearMaglevActuator().scheme(sc.N_ACTIVE).stroke
        x_mm = np.linspace(x_lo * 1e3, x_hi * 1e3, len(s.samples))
        i = curr.get(sname)
        if i is not None:
            full = np.zeros((i.shape[0], 10))
            for j, smp in enumerate(s.samples):
                full[j, smp.coils] = i[j]
            for c in range(full.shape[1]):
                if np.any(full[:, c] != 0):
                    ax.plot(x_mm, full[:, c], lw=1.0, label=f"coil {c + 1}")
        if sname == "peak_limit_short":
            env = np.max(np.array([sm.upper for sm in s.samples]), axis=1)
            ax.plot(x_mm, env, color="0.5", lw=0.6, ls=":")
            ax.plot(x_mm, -env, color="0.5", lw=0.6, ls=":")
        ax.set_xlabel("translator position $p_x$ [mm]")
        ax.set_ylabel("current [A]")
        ax.set_title(f"{sname}: {title}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, ncol=5)
    fm = scen["fast_move"]
    t = np.asarray(fm.info["t"]) * 1e3
    i_full = np.asarray(fm.info["currents_daqp"])
    ax = axes[2]
    for c in range(i_full.shape[1]):
        if np.any(i_full[:, c] != 0):
            ax.plot(t[: i_full.shape[0]], i_full[:, c], lw=1.0, label=f"coil {c + 1}")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("current [A]")
    ax.set_title(
        f"fast_move: {sc.FAST_SUPPLY:g} V slew window + 10 A peak (DAQP); "
        f"slew binds on {100 * fm.info['slew_binding_fraction']:.1f} % of samples"
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=5)
    fig.tight_layout()
    save_figure(fig, out / "currents.png")
    names.append("currents.png")
    return names


def _report(
    results: dict[str, Any], scen: dict[str, sc.Scenario], plots: list[str], quick: bool
) -> str:
    parts = ["# Solvers on the same allocation scenarios\n"]
    parts.append(
        "Every backend runs in a persistent `allocator.Allocator` through `solve_arrays`, "
        "sample after sample (warm-started where the solver can). Times are per call, "
        "first call (solver set-up) excluded and reported as `setup_us` in results.json. "
        f"Slow paths ({', '.join(SLOW)}, and every `cvxpy:*`) run on the first "
        f"{SLOW_CAP['quick' if quick else 'default']} samples of each scenario. A sample "
        "succeeds when its status is optimal or wrench_limited and its bound violation and "
        "deviation from the reference are both <= 1e-6 A. `max eq. residual` is the "
        "relative wrench error over the samples whose reference meets the demand.\n"
    )
    parts.append(
        md_table(
            ["scenario", "samples", "what"],
            [[n, len(s.samples), s.description] for n, s in scen.items()],
        )
    )
    fm = scen["fast_move"].info
    parts.append(
        f"\n`fast_move`: top speed {fm['top_speed_m_per_s']:.3f} m/s, move "
        f"{fm['move_m'] * 1e3:.1f} mm, supply {fm['supply_V']:g} V at {fm['sample_rate_Hz']:g} Hz: "
        f"the slew window binds on {100 * fm['slew_binding_fraction']:.1f} % of the samples.\n"
    )
    cf = scen["coil_failure"].info
    conds = np.asarray(cf["cond_gram"])
    parts.append(
        f"`coil_failure`: coil {cf['failed_coil'] + 1} dead; cond(Γ D Γᵀ) median "
        f"{np.median(conds):.3g}, max {np.max(conds):.3g} over the active sets.\n"
    )
    for sname, rows in results["scenarios"].items():
        parts.append(f"\n## {sname}\n")
        parts.append(
            md_table(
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
                [
                    [
                        b,
                        r["samples"],
                        r["median_us"],
                        r["p99_us"],
                        r["max_us"],
                        r["success_rate"],
                        r["max_equality_residual"],
                        r["max_bound_violation"],
                        r["max_deviation_from_reference"],
                        r["median_iterations"],
                    ]
                    for b, r in rows.items()
                ],
                digits=3,
            )
        )
    perf = results["performance"]
    parts.append("\n## Performance: persistent allocator against the raw solver\n")
    parts.append(
        f"Scenario `{perf['scenario']}` (samples with every weight > 0). Warm: blocks of "
        "consecutive calls per case in rotating order; interleaved: one call of each case in "
        "turn (`benchmarks/timing.py`). *ours*: `Allocator.solve_arrays` with its cheap "
        "checks; *raw*: the "
        "solver's own persistent object, arrays built from Γ, w, d and the bounds (scaling "
        "included), update + solve (OSQP warm-started, DAQP with its working set reset). *unchecked*: `solve_arrays(check=False)`; "
        "*with problem*: `AllocationProblem(...)` construction + `Allocator.solve`.\n"
    )
    parts.append(
        md_table(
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
    )
    parts.append(
        f"\nClosed form (`Allocator('closed-form').solve_arrays`): {perf['closed_form_median_us']:.2f} µs "
        f"median; best constrained / closed form = {perf.get('best_constrained_vs_closed_form', float('nan')):.2f}. "
        f"One commutation sample (Γ build + closed form, `act.plan(5).step`): "
        f"{perf['commutation_sample_us']:.2f} µs; batched trajectory: "
        f"{perf['trajectory_samples_per_s'] / 1e6:.2f} M samples/s. Constrained commutation "
        "along a trajectory (`act.plan(5, backend, amplifier=...).run`, d-scaled 10 A peak "
        "and 12 V slew window, one persistent solver), wall time per sample: "
        + ", ".join(
            f"{b} {v:.1f} µs" for b, v in perf.get("constrained_path_sample_us", {}).items()
        )
        + "."
        + _step_note(perf.get("constrained_step_us"))
        + "\n"
    )
    parts.append(targets_section(perf))
    parts.append(report_section(perf))
    meta = results["meta"]
    deps = ", ".join(f"{k} {v}" for k, v in meta["dependencies"].items() if v)
    parts.append(
        f"\nCPU: {meta['cpu']} ({meta['cpu_count']} cores); Python {meta['python']}; {deps}.\n"
    )
    parts.append("\n" + "\n\n".join(f"![{p}]({p})" for p in plots) + "\n")
    return "\n".join(parts)


def _step_note(step: dict[str, float] | None) -> str:
    if not step:
        return ""
    return (
        " The same samples one call at a time through "
        "`act.plan(5, 'daqp', amplifier=...).step` (the real-time loop: "
        f"Γ and weights of the active coils, bounds, DAQP): {step['median_us']:.1f} µs "
        f"median, p99 {step['p99_us']:.1f} µs, max {step['max_us']:.0f} µs."
    )


def run(
    out: Path, *, quick: bool = False, active: list[int] | None = None, verbose: bool = True
) -> dict[str, Any]:
    """Run every backend on every scenario and write the report.

    Writes ``report.md``, ``results.json`` and the PNGs into ``out``."""
    missing = [p for p in ("cvxpy", "clarabel") if importlib.util.find_spec(p) is None]
    if missing:
        raise BackendNotFound(
            f"coilbench solvers needs {missing} for its reference solutions (cvxpy + "
            "Clarabel); pip install 'coilbench[solvers]'"
        )
    size = "quick" if quick else "default"
    k = SAMPLES[size]
    cap = SLOW_CAP[size]
    prog = Progress(NAME, 10, enabled=verbose)
    scen_list = sc.maglev_scenarios(k, quick)
    prog.step("maglev scenarios and cvxpy references built")
    scen_list += [sc.f18("priority"), sc.f18("wls"), sc.admire7()]
    scen = {s.name: s for s in scen_list}
    names = backends()
    table: dict[str, dict[str, Any]] = {}
    currents: dict[str, Any] = {}
    for s in scen_list:
        rows: dict[str, Any] = {}
        for b in names:
            if s.mode == "wls" and b == "closed-form":
                continue
            r = run_backend(b, s, cap if _is_slow(b) else None)
            i = r.pop("_currents")
            if (s.name, b) in (("sweep", "closed-form"), ("peak_limit_short", "daqp")):
                currents[s.name] = i
            rows[b] = r
        table[s.name] = rows
        prog.step(f"{s.name}: {len(s.samples)} samples x {len(rows)} backends")
    perf = performance(scen["peak_limit_ok"], quick)
    prog.step("performance")
    results: dict[str, Any] = {
        "scenarios": table,
        "performance": perf,
        "settings": {
            "samples_per_maglev_scenario": k,
            "slow_cap": cap,
            "slow_backends": [*SLOW, "cvxpy:*"],
            "tolerance_A": TOL,
            "reference": "cvxpy + Clarabel, tol 1e-10, separate model, stage 1 by scipy BVLS, "
            "made exact on the active face (maglev); "
            "QCAT/DBB published references (aircraft)",
        },
        "meta": run_meta({}),
    }
    out.mkdir(parents=True, exist_ok=True)
    plots = _plots(out, results, scen, currents)
    results["plots"] = plots
    atomic_write_json(out / "results.json", results)
    atomic_write_text(out / "report.md", _report(results, scen, plots, quick))
    return results


def summary(results: dict[str, Any]) -> str:
    """Median latency [µs] and success rate per scenario and backend."""
    lines = []
    for sname, rows in results["scenarios"].items():
        cells = ", ".join(
            f"{b} {r['median_us']:.0f}µs/{100 * (r['success_rate'] or 0):.0f}%"
            for b, r in rows.items()
        )
        lines.append(f"{sname}: {cells}")
    perf = results["performance"]
    lines.append(
        "performance: "
        + ", ".join(
            f"{k} {v['ours_median_us']:.1f}/{v['raw_median_us']:.1f} µs (x{v['ratio']:.2f})"
            for k, v in perf.items()
            if isinstance(v, dict) and "ours_median_us" in v
        )
    )
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of this subcommand (besides the common ones)."""
