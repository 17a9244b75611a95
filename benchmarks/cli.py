"""The ``coilbench`` console script.

Each subcommand lives in its own module of :mod:`benchmarks` exposing ``NAME``,
``run(out, *, quick, active, verbose) -> dict`` (writes ``report.md``, ``results.json``
and PNGs into ``out``) and ``summary(results) -> str``. A plain ``coilbench`` runs every
registered subcommand and writes ``DIR/index.md`` last.

The command fails early and clearly: ``--out`` and ``--json`` are checked before any
computation, every error raised on purpose (and Ctrl-C) ends in one line on stderr, and
``run`` writes into a temporary sibling of ``DIR/<subcommand>/`` that replaces the old
folder only once it is complete (:func:`benchmarks.report.staged_dir`).
"""

from __future__ import annotations

import argparse
import importlib
import itertools
import re
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

from allocator.errors import AllocatorError, BackendNotFound

from .report import atomic_write_json, atomic_write_text, md_table, staged_dir

__all__ = ["SUBCOMMANDS", "main"]

#: Subcommand name -> module, in the order a plain ``coilbench`` runs them.
SUBCOMMANDS: dict[str, str] = {
    "commutation": "benchmarks.commutation",
    "solvers": "benchmarks.solvers",
    "stage": "benchmarks.stage",
    "export": "benchmarks.export",
    "sweep": "benchmarks.sweep",
}

_DESCRIPTIONS = {
    "commutation": "5-10 (or --active) coils on the maglev actuator: loss, stroke, slew, ripple, tracking",
    "solvers": "every available backend on the same scenarios",
    "stage": "the dual-coil stage experiments of seed 001",
    "export": "commutation for controllers: lookup tables (.mat, CSV, .npz, C header) and generated C",
    "sweep": "Monte-Carlo tolerance study on dask.distributed (extra [sweep]): ripple percentiles, "
    "yield, calibration recovery",
}

_INT = re.compile(r"[+-]?\d+")


class UsageError(Exception):
    """A bad option found after parsing (exit status 2, like argparse's own errors)."""


def _module(name: str) -> ModuleType:
    return importlib.import_module(SUBCOMMANDS[name])


def _add_options(parser: argparse.ArgumentParser, defaults: bool) -> None:
    """The options of ``coilbench`` and of every subcommand.

    The subcommands' copies have ``argparse.SUPPRESS`` defaults (``defaults=False``):
    argparse copies a subparser's namespace over the main one, so real defaults there
    would overwrite the values given before the subcommand.
    """

    def default(value: Any) -> Any:
        return value if defaults else argparse.SUPPRESS

    parser.add_argument(
        "--out",
        type=Path,
        default=default(Path("reports")),
        metavar="DIR",
        help="report directory, created if missing (default ./reports)",
    )
    parser.add_argument(
        "--quick", action="store_true", default=default(False), help="small and fast run"
    )
    parser.add_argument(
        "--json",
        type=Path,
        default=default(None),
        metavar="FILE",
        help="also write the results to FILE",
    )
    parser.add_argument(
        "--active",
        type=int,
        nargs="+",
        action="extend",
        default=default(None),
        metavar="N",
        help="numbers of active coils (commutation); may be repeated",
    )
    parser.add_argument(
        "-q", "--quiet", action="store_true", default=default(False), help="no progress lines"
    )


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="coilbench",
        description="Model-based commutation benchmarks: reports under DIR/<subcommand>/. "
        "Options go before or after the subcommand (after wins).",
    )
    _add_options(parser, defaults=True)
    sub = parser.add_subparsers(dest="command")
    for name in SUBCOMMANDS:
        sp = sub.add_parser(name, help=_DESCRIPTIONS.get(name, name))
        _add_options(sp, defaults=False)
        if name == "export":
            sp.add_argument(
                "--clearance-grid",
                type=float,
                nargs=3,
                default=None,
                metavar=("START", "STOP", "STEP"),
                help="also grid the clearance [mm] (a 2-D table over px and pz)",
            )
            sp.add_argument(
                "--model",
                choices=("nominal", "section_v", "fitted", "harmonic"),
                default="nominal",
                help="the commutation model exported as tables and C (default nominal)",
            )
            sp.add_argument(
                "--actuator",
                choices=("linear", "planar"),
                default="linear",
                help="the actuator whose commutation is exported (planar: its C only)",
            )
        if name == "sweep":
            _add_sweep_options(sp)
    return parser


def _add_sweep_options(sp: argparse.ArgumentParser) -> None:
    """The options of ``coilbench sweep`` (defaults: the sweep's own, or ``--quick``'s)."""
    sp.add_argument(
        "--draws",
        type=int,
        default=None,
        metavar="N",
        help="draws per level (default 200, --quick 25)",
    )
    sp.add_argument(
        "--levels",
        type=float,
        nargs="+",
        default=None,
        metavar="L",
        help="multipliers of the default tolerance sigmas (default 0.5 1 2, --quick 1 2)",
    )
    sp.add_argument("--seed", type=int, default=1, metavar="S", help="root seed (default 1)")
    sp.add_argument(
        "--spec",
        type=float,
        default=0.01,
        metavar="F",
        help="ripple spec as a fraction of the 10 N demand (default 0.01)",
    )
    sp.add_argument("--closed-loop", action="store_true", help="also run the fast move")
    sp.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="connect to a running dask scheduler instead of a local cluster",
    )
    sp.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local workers (default: one per core)",
    )
    sp.add_argument(
        "--scale-tasks",
        type=int,
        default=None,
        metavar="N",
        help="tasks per worker of the 1-vs-2-worker speed-up run (default 8, --quick 3; 0 skips it)",
    )


_SWEEP_OPTIONS = (
    "draws",
    "levels",
    "seed",
    "spec",
    "closed_loop",
    "scheduler",
    "workers",
    "scale_tasks",
)


def _spread_active(argv: Sequence[str]) -> list[str]:
    """Rewrite ``--active 5 6`` as ``--active=5 --active=6``.

    argparse gives an ``nargs="+"`` option every plain word that follows, so in
    ``coilbench --active 5 6 commutation`` it would read ``commutation`` as a coil count.
    One value per ``--active`` ends the list at the last integer; ``--active``
    accumulates (``action="extend"``), so the values are the same. Abbreviations
    (``--act``) are rewritten too; nothing after ``--`` is.
    """
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        i += 1
        if tok == "--":
            return [*out, tok, *argv[i:]]
        values = []
        if len(tok) >= 3 and "--active".startswith(tok):
            values = list(itertools.takewhile(_INT.fullmatch, argv[i:]))
        if values:
            out += [f"--active={v}" for v in values]
            i += len(values)
        else:
            out.append(tok)
    return out


def _cannot_write(folder: Path) -> str | None:
    """Why no folder can be made in ``folder`` (None if one can).

    A missing ``folder`` is judged by its nearest existing ancestor, where it would be
    created; the probe is a real :func:`tempfile.mkdtemp`, removed at once.
    """
    base = folder
    try:
        while not base.exists() and base != base.parent:
            base = base.parent
        if not base.is_dir():
            return f"{base} is not a directory"
        Path(tempfile.mkdtemp(prefix=".coilbench-check-", dir=base)).rmdir()
    except OSError as exc:
        return f"cannot create a folder in {base} ({exc.strerror})"
    return None


def _check_json(js: Path) -> str | None:
    if js.is_dir():
        return "is a directory"
    if js.exists() and not js.is_file():
        return "not a regular file"
    return _cannot_write(js.parent)


def _check_out(out: Path) -> str | None:
    if out.exists() and not out.is_dir():
        return "not a directory"
    why = _cannot_write(out)
    if why is None:
        out.mkdir(parents=True, exist_ok=True)
    return why


def _check_paths(args: argparse.Namespace) -> None:
    """Check ``--json`` and ``--out`` and create ``--out``, before any computation."""
    checks = (("--json", args.json, _check_json), ("--out", args.out, _check_out))
    for option, path, check in checks:
        if path is None:
            continue
        try:
            why = check(path)
        except OSError as exc:
            why = f"cannot use it ({exc.strerror})"
        if why:
            raise UsageError(f"{option} {path}: {why}")


def _run_one(name: str, args: argparse.Namespace) -> tuple[dict[str, Any], float]:
    """Run one subcommand into a temporary folder and swap it in as ``DIR/<name>``."""
    mod = _module(name)
    final: Path = args.out / name
    t0 = time.perf_counter()
    with staged_dir(final) as tmp:
        quick = args.quick
        extra: dict[str, Any] = {}
        if name == "export":
            extra = {
                "clearance_grid": getattr(args, "clearance_grid", None),
                "model": getattr(args, "model", "nominal"),
                "actuator": getattr(args, "actuator", "linear"),
            }
        elif name == "sweep":
            # a plain `coilbench` runs the sweep at its quick size (the index says so)
            quick = quick or args.command is None
            extra = {k: getattr(args, k) for k in _SWEEP_OPTIONS if hasattr(args, k)}
            extra["data_dir"] = args.out / "sweep-data"
        results = mod.run(tmp, quick=quick, active=args.active, verbose=not args.quiet, **extra)
    elapsed = time.perf_counter() - t0
    print(f"== {name} ({elapsed:.1f} s) -> {final / 'report.md'}")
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
    sweep = (
        " The sweep ran at its quick size (`coilbench sweep` runs the full one)."
        if "sweep" in times and not args.quick
        else ""
    )
    return (
        "# coilbench reports\n\n"
        f"Run at {mode}; the whole run took {total:.1f} s of wall time.{sweep}\n\n"
        + md_table(["report", "what", "wall time [s]"], rows, digits=3)
        + "\n\nEach directory also holds `results.json` (for machines) and the PNG plots.\n"
    )


def _run_all(args: argparse.Namespace) -> None:
    """Every subcommand in turn, then ``--json`` and, last, ``DIR/index.md``."""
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
    if args.json:
        atomic_write_json(args.json, all_results)
    atomic_write_text(args.out / "index.md", _index(args, times, total, skipped))
    print(f"index: {args.out / 'index.md'} ({total:.1f} s)")


def _fail(message: str, status: int) -> int:
    """Print ``coilbench: MESSAGE`` as one line on stderr; return ``status``."""
    print("coilbench: " + " ".join(message.split()), file=sys.stderr)
    return status


def _os_message(exc: OSError) -> str:
    if exc.filename is None:
        return str(exc)
    return f"cannot write {exc.filename}: {exc.strerror}"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``coilbench`` console script.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0 done, 1 an OS error while writing, 2 a bad option or an
        :class:`~allocator.errors.AllocatorError`, 130 interrupted (Ctrl-C).
    """
    try:
        args = _parser().parse_args(_spread_active(sys.argv[1:] if argv is None else argv))
        _check_paths(args)
        if args.command:
            results, _ = _run_one(args.command, args)
            if args.json:
                atomic_write_json(args.json, results)
        else:
            _run_all(args)
        return 0
    except KeyboardInterrupt:
        return _fail("interrupted", 130)
    except (UsageError, AllocatorError) as exc:
        return _fail(f"error: {exc}", 2)
    except OSError as exc:
        return _fail(f"error: {_os_message(exc)}", 1)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
