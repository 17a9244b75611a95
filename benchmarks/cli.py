"""The ``coilbench`` console script.

Each subcommand is a subpackage of :mod:`benchmarks` whose ``__init__`` is a
:class:`Subcommand` (its help text, its place in a plain ``coilbench``, its own options
and its run). The command finds them by a package scan (:func:`discover`) and names
none of them; a plain ``coilbench`` runs every one in their ``ORDER`` and writes
``DIR/index.md`` last. Why a package scan and not an entry-point group: a subcommand
belongs to this repository (it reports on its plants, next to the others, design.md's
"one subpackage per subcommand"), and a scan needs no reinstall after a new folder is
added, where an entry point is only seen once the distribution's metadata is rebuilt
(``pip install -e .`` again), the trap a newcomer falls into first. A backend from
another package, by contrast, registers itself (:func:`allocator.register_backend`).

The command fails early and clearly (the contract of docs/usage.md):

* every option is checked (argparse, then each subcommand's ``check_options``), then
  ``--json`` and ``--out``, before any folder is made or anything is computed;
* every error ends in one line on stderr, ``coilbench: error: ...``: argparse's own
  (:class:`_Parser`), a bad option or any :class:`~allocator.errors.AllocatorError`
  (status 2), an OS error while writing (status 1), Ctrl-C (``coilbench: interrupted``,
  130), and an unexpected exception, a bug (``coilbench: internal error: ...``, 3;
  ``COILBENCH_TRACEBACK=1`` shows its traceback);
* warnings raised during the run are held back and printed after a successful run
  only, so that none precedes the one line of an error;
* ``run`` writes into a temporary sibling of ``DIR/<subcommand>/`` that replaces the
  old folder only once it is complete (:func:`benchmarks.report.staged_dir`).
"""

from __future__ import annotations

import argparse
import importlib
import itertools
import os
import pkgutil
import re
import sys
import tempfile
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn, Protocol, runtime_checkable

import benchmarks
from allocator.errors import AllocatorError, BackendNotFound

from .report import atomic_write_json, atomic_write_text, md_table, staged_dir

__all__ = ["SUBCOMMANDS", "Subcommand", "discover", "main"]


@runtime_checkable
class Subcommand(Protocol):
    """What a ``coilbench`` subcommand is: the ``__init__`` of a subpackage of :mod:`benchmarks`.

    Attributes
    ----------
    NAME
        The subcommand's name (``coilbench NAME``; its report folder ``DIR/NAME``).
    HELP
        One line for ``coilbench --help`` and the index.
    ORDER
        Its place in a plain ``coilbench`` (ascending; ties by name).
    PLAIN_QUICK
        A plain ``coilbench`` runs it at its quick size even without ``--quick`` (the
        index says so).
    TAKES_ACTIVE
        ``--active`` selects its schemes. A plain ``coilbench`` gives ``--active`` only to
        the subcommands that take it; named alone, one that takes none refuses it.
    OUTPUTS
        Folders it writes under ``DIR`` besides ``DIR/NAME`` (checked with ``--out``,
        and never a ``--json`` target).

    Notes
    -----
    The common options (``--out``, ``--quick``, ``--json``, ``--active``, ``-q``) are the
    command's; the rest are the subcommand's own: :meth:`add_arguments` adds them,
    :meth:`options` reads them back as keywords, and :meth:`check_options` and
    :meth:`run` take them. ``run`` is keyword-only, as users and tests call it from
    Python (``run(out, quick=True, active=[5])``), so the command passes ``options(args)``
    rather than the namespace itself.
    """

    NAME: str
    HELP: str
    ORDER: int
    PLAIN_QUICK: bool
    TAKES_ACTIVE: bool
    OUTPUTS: tuple[str, ...]

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        """Add its own options to its subparser."""
        ...

    def options(self, args: argparse.Namespace) -> dict[str, Any]:
        """Its own options from the parsed namespace, as keywords of :meth:`run`."""
        ...

    def check_options(self, *, quick: bool = False, active: Any = None, **options: Any) -> object:
        """Raise a ProblemError naming an option outside its domain (before any output)."""
        ...

    def run(
        self, out: Path, *, quick: bool, active: Any, verbose: bool, **options: Any
    ) -> dict[str, Any]:
        """Write ``report.md``, ``results.json`` and PNGs into ``out``; the results."""
        ...

    def summary(self, results: dict[str, Any]) -> str:
        """The table printed after the run."""
        ...


def discover() -> dict[str, str]:
    """Subcommand name -> module: every subpackage of :mod:`benchmarks` that is a :class:`Subcommand`.

    In ``ORDER`` (ties by name). A subpackage that is not one (no ``NAME``, ...) is no
    subcommand; one whose ``NAME`` is not its folder's name is a bug, raised here.
    """
    found: list[tuple[int, str, str]] = []
    for info in pkgutil.iter_modules(benchmarks.__path__, "benchmarks."):
        if not info.ispkg:
            continue
        mod = importlib.import_module(info.name)
        if not isinstance(mod, Subcommand):
            continue
        if mod.NAME != info.name.rpartition(".")[2]:
            raise RuntimeError(f"{info.name}: NAME is {mod.NAME!r}, not its folder's name")
        found.append((mod.ORDER, mod.NAME, info.name))
    return {name: module for _, name, module in sorted(found)}


#: Subcommand name -> module, in the order a plain ``coilbench`` runs them (:func:`discover`).
SUBCOMMANDS: dict[str, str] = discover()

_INT = re.compile(r"[+-]?\d+")
#: Environment variable: an unexpected exception shows its traceback (a bug report).
TRACEBACK_ENV = "COILBENCH_TRACEBACK"


class UsageError(Exception):
    """A bad option or path (exit status 2); argparse's own errors are raised as one."""


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors raised as one-line :class:`UsageError` (no usage block)."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{message} (see {self.prog} --help)")


def _path(text: str) -> Path:
    """An ``--out``/``--json`` value: any non-empty path (``''`` would be the cwd)."""
    if not text:
        raise argparse.ArgumentTypeError("expected a path, got an empty string")
    return Path(text)


def _module(name: str) -> Subcommand:
    mod = importlib.import_module(SUBCOMMANDS[name])
    if not isinstance(mod, Subcommand):
        raise RuntimeError(f"{SUBCOMMANDS[name]} is not a coilbench Subcommand")
    return mod


def _add_options(parser: argparse.ArgumentParser, defaults: bool) -> None:
    """The options of ``coilbench`` and of every subcommand.

    The subcommands' copies have ``argparse.SUPPRESS`` defaults (``defaults=False``):
    argparse copies a subparser's namespace over the main one, so real defaults there
    would overwrite the values given before the subcommand.
    """

    def default(value: Any) -> Any:
        return value if defaults else argparse.SUPPRESS

    takes = ", ".join(n for n in SUBCOMMANDS if _module(n).TAKES_ACTIVE)

    parser.add_argument(
        "--out",
        type=_path,
        default=default(Path("reports")),
        metavar="DIR",
        help="report directory, created if missing (default ./reports)",
    )
    parser.add_argument(
        "--quick", action="store_true", default=default(False), help="small and fast run"
    )
    parser.add_argument(
        "--json",
        type=_path,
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
        help=f"numbers of active coils ({takes}: 5-10); may be repeated",
    )
    parser.add_argument(
        "-q", "--quiet", action="store_true", default=default(False), help="no progress lines"
    )


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="coilbench",
        description="Model-based commutation benchmarks: reports under DIR/<subcommand>/. "
        "Options go before or after the subcommand (after wins).",
    )
    _add_options(parser, defaults=True)
    sub = parser.add_subparsers(dest="command")
    for name in SUBCOMMANDS:
        mod = _module(name)
        sp = sub.add_parser(name, help=mod.HELP)
        _add_options(sp, defaults=False)
        mod.add_arguments(sp)
    return parser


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


def _commands(args: argparse.Namespace) -> list[str]:
    """The subcommands this call runs: the one named, or every one."""
    return [args.command] if args.command else list(SUBCOMMANDS)


def _options(name: str, args: argparse.Namespace) -> dict[str, Any]:
    """The keyword options of ``name``'s ``check_options`` and ``run`` (``verbose`` aside).

    A plain ``coilbench`` gives ``--active`` only to the subcommands that take it (the
    subcommand named alone gets it whatever it is, and refuses it if it takes none), and
    runs a ``PLAIN_QUICK`` one at its quick size.
    """
    mod = _module(name)
    plain = args.command is None
    return {
        "quick": args.quick or (plain and mod.PLAIN_QUICK),
        "active": args.active if not plain or mod.TAKES_ACTIVE else None,
        **mod.options(args),
    }


def _check_options(args: argparse.Namespace) -> None:
    """Every option of every subcommand to run, in its domain (a ProblemError if not)."""
    for name in _commands(args):
        _module(name).check_options(**_options(name, args))


def _name_max(folder: Path) -> int:
    """The longest file name ``folder``'s file system takes, in bytes (255 if unknown)."""
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):
        return 255


def _nearest(path: Path) -> Path:
    """``path`` or its nearest existing ancestor."""
    base = path
    while not base.exists() and base != base.parent:
        base = base.parent
    return base


def _cannot_write(folder: Path, names: Sequence[str] = ()) -> str | None:
    """Why no folder can be made in ``folder`` (None if one can).

    A missing ``folder`` is judged by its nearest existing ancestor, where it would be
    created, and by the length of each component to create (and of ``names``, the
    file names to be written in it); the probe is a real :func:`tempfile.mkdtemp`,
    removed at once.
    """
    base = _nearest(folder)
    if not base.is_dir():
        return f"{base} is not a directory"
    longest = _name_max(base)
    for part in [*folder.relative_to(base).parts, *names]:
        if len(os.fsencode(part)) > longest:
            return f"the name {part[:40]}... is longer than the {longest} bytes {base} takes"
    try:
        Path(tempfile.mkdtemp(prefix=".coilbench-check-", dir=base)).rmdir()
    except OSError as exc:
        return f"cannot create a folder in {base} ({exc.strerror})"
    return None


def _within(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _json_clash(js: Path, out: Path, names: Sequence[str], plain: bool) -> str | None:
    """Why ``--json`` would collide with what the run writes under ``--out`` (or None)."""
    js, out = js.resolve(), out.resolve()
    if _within(out, js):
        return f"the --out folder {out} is, or is inside, this path"
    for name in names:
        if js == out / name:
            return f"it is the folder of the {name} report"
    if plain and js == out / "index.md":
        return "it is the index.md that coilbench writes last"
    for name in names:
        for folder in _module(name).OUTPUTS:
            if _within(js, out / folder):
                return f"it is inside the {name}'s data store ({folder})"
    return None


def _check_json(js: Path) -> str | None:
    if js.is_dir():
        return "is a directory"
    if js.exists() and not js.is_file():
        return "not a regular file"
    if js.exists() and not os.access(js, os.W_OK):
        return "the file is read-only"
    # atomic_write_json writes a temporary ".NAME.XXXXXXXX" beside it, then renames
    tmp_name = f".{js.name}.XXXXXXXX"
    if js.parent.exists() and not js.parent.is_dir():
        return f"{js.parent} is not a directory"
    if not js.parent.exists():
        return _cannot_write(js.parent, [js.name, tmp_name])
    if len(os.fsencode(tmp_name)) > _name_max(js.parent):
        return f"the name is too long for {js.parent} (with the temporary file's suffix)"
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{js.name}.", dir=js.parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return f"cannot write a file in {js.parent} ({exc.strerror})"
    return None


def _check_out(out: Path, names: Sequence[str]) -> str | None:
    if out.exists() and not out.is_dir():
        return "not a directory"
    for name in names:
        for folder in _module(name).OUTPUTS:
            data = out / folder
            if data.exists() and not data.is_dir():
                return f"{data}, the {name}'s data store, is not a directory"
    why = _cannot_write(out)
    if why is None:
        out.mkdir(parents=True, exist_ok=True)
    return why


def _check_paths(args: argparse.Namespace) -> None:
    """Check ``--json`` and ``--out`` and create ``--out``, before any computation."""
    names = _commands(args)
    if args.json is not None:
        try:
            why = _json_clash(args.json, args.out, names, args.command is None)
            why = why or _check_json(args.json)
        except OSError as exc:
            why = f"cannot use it ({exc.strerror})"
        if why:
            raise UsageError(f"--json {args.json}: {why}")
    try:
        why = _check_out(args.out, names)
    except OSError as exc:
        why = f"cannot use it ({exc.strerror})"
    if why:
        raise UsageError(f"--out {args.out}: {why}")


def _run_one(name: str, args: argparse.Namespace) -> tuple[dict[str, Any], float]:
    """Run one subcommand into a temporary folder and swap it in as ``DIR/<name>``."""
    mod = _module(name)
    final: Path = args.out / name
    opts = _options(name, args)
    t0 = time.perf_counter()
    with staged_dir(final) as tmp:
        results = mod.run(tmp, verbose=not args.quiet, **opts)
    elapsed = time.perf_counter() - t0
    print(f"== {name} ({elapsed:.1f} s) -> {final / 'report.md'}")
    print(mod.summary(results))
    return results, elapsed


def _index(
    args: argparse.Namespace, times: dict[str, float], total: float, skipped: dict[str, str]
) -> str:
    rows: list[list[object]] = [[f"[{n}]({n}/report.md)", _module(n).HELP, times[n]] for n in times]
    rows += [[n, f"skipped: {why}", None] for n, why in skipped.items()]
    mode = "--quick" if args.quick else "default size"
    quick = [n for n in times if _module(n).PLAIN_QUICK]
    sweep = (
        "".join(
            f" The {n} ran at its quick size (`coilbench {n}` runs the full one)." for n in quick
        )
        if not args.quick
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
            skipped[name] = str(exc)
    total = time.perf_counter() - t0
    if args.json:
        atomic_write_json(args.json, all_results)
    atomic_write_text(args.out / "index.md", _index(args, times, total, skipped))
    print(f"index: {args.out / 'index.md'} ({total:.1f} s)")
    for name, why in skipped.items():  # after the run: no line before an error's one
        print(f"coilbench: skipped {name}: {why}", file=sys.stderr)


def _fail(message: str, status: int) -> int:
    """Print ``coilbench: MESSAGE`` as one line on stderr; return ``status``."""
    print("coilbench: " + " ".join(message.split()), file=sys.stderr)
    return status


def _os_message(exc: OSError) -> str:
    if exc.filename is None:
        return str(exc)
    return f"cannot write {exc.filename}: {exc.strerror}"


def _replay(caught: list[warnings.WarningMessage]) -> None:
    """Show the warnings held back during a run that succeeded, as Python would have."""
    for w in caught:
        warnings.showwarning(w.message, w.category, w.filename, w.lineno, w.file, w.line)


def _internal(exc: Exception) -> int:
    """One line for an unexpected exception (a bug), or its traceback on request."""
    if os.environ.get(TRACEBACK_ENV):
        raise exc
    text = " ".join(str(exc).split())
    if len(text) > 300:
        text = text[:297] + "..."
    return _fail(
        f"internal error: {type(exc).__name__}: {text} (a bug; {TRACEBACK_ENV}=1 shows "
        "the traceback)",
        3,
    )


def _main(argv: list[str]) -> None:
    args = _parser().parse_args(_spread_active(argv))
    _check_options(args)
    _check_paths(args)
    if args.command:
        results, _ = _run_one(args.command, args)
        if args.json:
            atomic_write_json(args.json, results)
    else:
        _run_all(args)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``coilbench`` console script.

    Every option is checked, then ``--json`` and ``--out``, before anything is computed.
    Warnings raised on the way are shown after a successful run only; an error is one
    line on stderr (the last one, after any progress lines; the only one with ``-q``).
    ``--help`` prints argparse's help and exits with status 0.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0 done, 1 an OS error while writing, 2 a bad option or path
        (argparse's errors included) or an :class:`~allocator.errors.AllocatorError`,
        3 an unexpected exception (a bug), 130 interrupted (Ctrl-C).
    """
    with warnings.catch_warnings(record=True) as caught:  # the filters stay as they are
        try:
            _main(sys.argv[1:] if argv is None else argv)
        except KeyboardInterrupt:
            return _fail("interrupted", 130)
        except (UsageError, AllocatorError) as exc:
            return _fail(f"error: {exc}", 2)
        except OSError as exc:
            return _fail(f"error: {_os_message(exc)}", 1)
        except Exception as exc:
            return _internal(exc)
    _replay(caught)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
