"""The ``coilbench`` console script.

Each subcommand lives in its own module of :mod:`benchmarks` exposing ``NAME``,
``run(out, *, quick, active, verbose) -> dict`` (writes ``report.md``, ``results.json``
and PNGs into ``out``) and ``summary(results) -> str``. A plain ``coilbench`` runs every
registered subcommand and writes ``DIR/index.md``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

from allocator.errors import AllocatorError, BackendNotFound

from .report import atomic_write_json, atomic_write_text, md_table

__all__ = ["SUBCOMMANDS", "main"]

#: Subcommand name -> module, in the order a plain ``coilbench`` runs them.
SUBCOMMANDS: dict[str, str] = {
    "commutation": "benchmarks.commutation",
    "solvers": "benchmarks.solvers",
    "stage": "benchmarks.stage",
}

_DESCRIPTIONS = {
    "commutation": "5-10 (or --active) coils on the maglev actuator: loss, stroke, slew, ripple, tracking",
    "solvers": "every available backend on the same scenarios",
    "stage": "the dual-coil stage experiments of seed 001",
}


def _module(name: str) -> ModuleType:
    return importlib.import_module(SUBCOMMANDS[name])


def _parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--out", type=Path, default=Path("reports"), help="report directory (default ./reports)"
    )
    common.add_argument("--quick", action="store_true", help="small and fast run (for tests)")
    common.add_argument(
        "--json", type=Path, default=None, metavar="FILE", help="also write the results to FILE"
    )
    common.add_argument(
        "--active",
        type=int,
        nargs="+",
        default=None,
        metavar="N",
        help="numbers of active coils (commutation)",
    )
    common.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    parser = argparse.ArgumentParser(
        prog="coilbench",
        parents=[common],
        description="Model-based commutation benchmarks: reports under DIR/<subcommand>/.",
    )
    sub = parser.add_subparsers(dest="command")
    for name in SUBCOMMANDS:
        sub.add_parser(name, parents=[common], help=_DESCRIPTIONS.get(name, name))
    return parser


def _run_one(name: str, args: argparse.Namespace) -> tuple[dict[str, Any], float]:
    mod = _module(name)
    t0 = time.perf_counter()
    results = mod.run(args.out / name, quick=args.quick, active=args.active, verbose=not args.quiet)
    elapsed = time.perf_counter() - t0
    print(f"== {name} ({elapsed:.1f} s) -> {args.out / name / 'report.md'}")
    print(mod.summary(results))
    return results, elapsed


def _index(
    args: argparse.Namespace, times: dict[str, float], total: float, skipped: dict[str, str]
) -> str:
    rows: list[list[object]] = [
        [f"[{n}]({n}/report.md)", _DESCRIPTIONS.get(n, ""), times[n]] for n in times
    ]
    rows += [[n, f"skipped: {why}", None] for n, why in skipped.items()]
    mode = "--quick" if args.quick else "default size"
    return (
        "# coilbench reports\n\n"
        f"Run at {mode}; the whole run took {total:.1f} s of wall time.\n\n"
        + md_table(["report", "what", "wall time [s]"], rows, digits=3)
        + "\n\nEach directory also holds `results.json` (for machines) and the PNG plots.\n"
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``coilbench`` console script."""
    args = _parser().parse_args(argv)
    try:
        if args.command:
            results, _ = _run_one(args.command, args)
            if args.json:
                atomic_write_json(args.json, results)
            return 0
        t0 = time.perf_counter()
        all_results: dict[str, Any] = {}
        times: dict[str, float] = {}
        skipped: dict[str, str] = {}
        for name in SUBCOMMANDS:
            try:
                all_results[name], times[name] = _run_one(name, args)
            except BackendNotFound as exc:  # an optional package is missing: say so, go on
                print(f"coilbench: skipped {name}: {exc}", file=sys.stderr)
                skipped[name] = str(exc)
        total = time.perf_counter() - t0
        atomic_write_text(args.out / "index.md", _index(args, times, total, skipped))
        if args.json:
            atomic_write_json(args.json, all_results)
        print(f"index: {args.out / 'index.md'} ({total:.1f} s)")
        return 0
    except AllocatorError as exc:
        print(f"coilbench: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
