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

import allocator
from allocator.errors import BackendNotFound
from plants.maglev.actuator import LinearMaglevActuator

from ..options import no_active
from ..report import Progress, atomic_write_json, atomic_write_text, run_meta
from . import report_sections as rs
from . import scenarios as sc
from .compiled_targets import compiled_targets_section
from .metrics import TOL, performance, run_backend
from .model_targets import model_targets_section
from .objectives import compare_objectives, objectives_section
from .performance import report_section
from .planar_targets import planar_targets_section
from .plots import currents_plot, latency_plot
from .targets import targets_section

__all__ = [
    "HELP",
    "NAME",
    "ORDER",
    "OUTPUTS",
    "PLAIN_QUICK",
    "SLOW",
    "TAKES_ACTIVE",
    "TOL",
    "add_arguments",
    "backends",
    "check_options",
    "options",
    "run",
    "run_backend",
    "summary",
]

NAME = "solvers"
#: One line for ``coilbench --help`` and the index.
HELP = "every available backend on the same scenarios"
#: Its place in a plain ``coilbench``.
ORDER = 20
#: A plain ``coilbench`` runs it at its size (--quick or default).
PLAIN_QUICK = False
#: Folders written under ``--out`` besides its own: none.
OUTPUTS: tuple[str, ...] = ()
#: Fixed scenarios: no ``--active``.
TAKES_ACTIVE = False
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
    """Whether backend ``name`` runs on the first :data:`SLOW_CAP` samples only."""
    return name.startswith("cvxpy") or name in SLOW


def backends() -> list[str]:
    """The closed form and every available constrained backend."""
    return ["closed-form", *allocator.available_backends()]


# ---- report ------------------------------------------------------------------------------
def _plots(
    out: Path, results: dict[str, Any], scen: dict[str, sc.Scenario], curr: dict[str, Any]
) -> list[str]:
    """Write the PNGs (latency, currents) into ``out``; their names."""
    return [latency_plot(out, results, SCENARIO_ORDER), currents_plot(out, scen, curr)]


def _report(
    results: dict[str, Any], scen: dict[str, sc.Scenario], plots: list[str], quick: bool
) -> str:
    """``report.md``: method, scenarios, one table per scenario, performance, machine, PNGs."""
    perf = results["performance"]
    parts = [
        rs.intro(SLOW, SLOW_CAP["quick" if quick else "default"]),
        rs.scenarios_table(scen),
        rs.fast_move_note(scen["fast_move"].info),
        rs.coil_failure_note(scen["coil_failure"].info),
        *(rs.scenario_section(sname, rows) for sname, rows in results["scenarios"].items()),
        objectives_section(results["objectives"]),
        rs.performance_intro(perf),
        rs.performance_table(perf),
        rs.closed_form_note(perf),
        targets_section(perf),
        model_targets_section(perf),
        compiled_targets_section(perf),
        planar_targets_section(perf),
        report_section(perf),
        rs.machine_note(results["meta"]),
        rs.figures(plots),
    ]
    return "\n".join(parts)


def run(
    out: Path, *, quick: bool = False, active: list[int] | None = None, verbose: bool = True
) -> dict[str, Any]:
    """Run every backend on every scenario and write the report.

    Writes ``report.md``, ``results.json`` and the PNGs into ``out``."""
    check_options(active=active)
    missing = [p for p in ("cvxpy", "clarabel") if importlib.util.find_spec(p) is None]
    if missing:
        raise BackendNotFound(
            f"coilbench solvers needs {missing} for its reference solutions (cvxpy + "
            "Clarabel); pip install 'coilbench[solvers]'"
        )
    size = "quick" if quick else "default"
    k = SAMPLES[size]
    cap = SLOW_CAP[size]
    prog = Progress(NAME, 11, enabled=verbose)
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
    objectives = compare_objectives(scen["fast_move"], LinearMaglevActuator().params.resistance)
    prog.step("objectives on the fast move")
    results: dict[str, Any] = {
        "scenarios": table,
        "performance": perf,
        "objectives": objectives,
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
    """Options of this subcommand besides the common ones: none."""


def options(args: argparse.Namespace) -> dict[str, Any]:
    """Its own options from the parsed namespace: none."""
    return {}


def check_options(*, quick: bool = False, active: list[int] | None = None) -> None:
    """Refuse ``--active``: the scenarios are fixed (ProblemError naming it)."""
    no_active(active, NAME, "fixed scenarios (maglev and aircraft)")
