"""Report plumbing: atomic file writes and folders, run metadata, Markdown tables, progress.

Files are written to a temporary sibling and renamed into place; a whole report folder is
built as a temporary sibling (:func:`staged_dir`) and swapped in by renames. Both get the
permissions a plain ``open``/``mkdir`` would give under the process umask (0644 and 0755
under umask 022), not the private 0600/0700 of :mod:`tempfile`.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import importlib.metadata
import json
import math
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import allocator

__all__ = [
    "Progress",
    "atomic_write_json",
    "atomic_write_text",
    "jsonable",
    "md_figures",
    "md_table",
    "run_meta",
    "save_figure",
    "staged_dir",
]

_DEPENDENCIES = (
    "numpy",
    "scipy",
    "matplotlib",
    "osqp",
    "clarabel",
    "daqp",
    "qpsolvers",
    "cvxpy",
    "quadprog",
    "piqp",
    "proxsuite",
    "highspy",
    "dask",
    "distributed",
    "pyarrow",
    "tqdm",
    "control",
)


def _umask() -> int:
    """The process umask (``os.umask`` can only be read by setting it)."""
    old = os.umask(0)
    os.umask(old)
    return old


def _publish(path: str | Path, directory: bool = False) -> None:
    """Give a :mod:`tempfile` file (0600) or folder (0700) the umask's normal mode.

    A file system without Unix modes (a refusing ``chmod``) keeps what it has.
    """
    with contextlib.suppress(PermissionError, NotImplementedError):
        os.chmod(path, (0o777 if directory else 0o666) & ~_umask())


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        _publish(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path | str, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    _atomic_write_bytes(Path(path), text.encode("utf-8"))


def jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays and tuples for JSON; NaN and ±inf become ``None``."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "tolist"):
        return jsonable(obj.tolist())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return obj


def atomic_write_json(path: Path | str, obj: Any) -> None:
    """Write ``obj`` as indented JSON (NaN as null), atomically."""
    text = json.dumps(jsonable(obj), indent=2, allow_nan=False, sort_keys=False)
    atomic_write_text(path, text + "\n")


def save_figure(fig: Any, path: Path | str, dpi: int = 110) -> None:
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".png", dir=target.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
        _publish(tmp)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
        plt.close(fig)


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold a Ctrl-C (SIGINT) that arrives inside the block until the block is done.

    Only in the main thread (the only one that may set signal handlers); elsewhere the
    block runs unprotected.
    """
    old = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or old is None:
        yield  # not ours to change (None: a handler set outside Python)
        return
    caught: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, _frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
    if caught and callable(old):
        old(signal.SIGINT, None)  # the default handler raises KeyboardInterrupt


def _swap_dir(new: Path, final: Path) -> None:
    """Put folder ``new`` at ``final`` by renames; an old ``final`` is removed afterwards.

    old -> aside, new -> final, aside removed, with Ctrl-C held off so that ``final`` is
    always either the old folder or the new one (if the second rename fails, the old one
    is put back).
    """
    aside = new.with_name(new.name.replace(".tmp-", ".old-", 1))
    with _sigint_deferred():
        try:
            os.rename(final, aside)
            had_old = True
        except FileNotFoundError:
            had_old = False
        try:
            os.rename(new, final)
        except BaseException:
            if had_old:
                os.rename(aside, final)
            raise
        if had_old:
            _remove(aside)


def _remove(path: Path) -> None:
    """Remove a folder tree, or a file or symlink (what an old ``final`` may have been)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


@contextlib.contextmanager
def staged_dir(final: Path | str) -> Iterator[Path]:
    """Build folder ``final`` as a whole: yield a temporary sibling, then swap it in.

    The temporary folder is ``PARENT/.NAME.tmp-XXXX`` (same file system, so the swap is
    a rename). When the block ends normally it replaces ``final`` (whose old content is
    dropped); when it raises (including KeyboardInterrupt) the temporary folder is
    removed and ``final`` is left as it was. Meant for report folders that each run
    rewrites; a store meant to grow across runs must not be written through it.

    Parameters
    ----------
    final : Path or str
        The folder to replace; its parent is created if missing.

    Yields
    ------
    Path
        The temporary folder to write into.
    """
    target = Path(final)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    try:
        _publish(tmp, directory=True)
        yield tmp
        _swap_dir(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _git_commit() -> str | None:
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def run_meta(seeds: dict[str, int] | None = None) -> dict[str, Any]:
    """The ``meta`` object of every ``results.json``."""
    versions: dict[str, str | None] = {}
    for dist in _DEPENDENCIES:
        try:
            versions[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            versions[dist] = None
    try:
        version = importlib.metadata.version("coilbench")
    except importlib.metadata.PackageNotFoundError:
        version = None
    return {
        "package": "coilbench",
        "version": version,
        "git_commit": _git_commit(),
        "seeds": dict(seeds or {}),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu": _cpu(),
        "cpu_count": os.cpu_count(),
        "dependencies": versions,
        # the typed calls' compiled common path (allocator._native, setup.py)
        "native": allocator.native_available(),
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }


def _fmt(v: Any, digits: int) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "–"
        return f"{v:.{digits}g}"
    return str(v)


def md_table(headers: Sequence[str], rows: Iterable[Sequence[Any]], digits: int = 4) -> str:
    """A Markdown table; floats with ``digits`` significant digits, None as an en dash."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(v, digits) for v in row) + " |")
    return "\n".join(lines)


def md_figures(names: Iterable[str]) -> str:
    """Markdown image links, one paragraph per PNG name."""
    return "\n\n".join(f"![{name}]({name})" for name in names)


class Progress:
    """Progress lines on stderr for long runs (silent when ``enabled`` is False)."""

    def __init__(self, label: str, total: int, enabled: bool = True) -> None:
        self.label, self.total, self.enabled = label, max(int(total), 1), enabled
        self.done = 0
        self._t0 = time.perf_counter()

    def step(self, what: str = "", n: int = 1) -> None:
        """Advance by ``n`` and print one line."""
        self.done += n
        if self.enabled:
            pct = 100.0 * self.done / self.total
            dt = time.perf_counter() - self._t0
            print(f"[{self.label}] {pct:5.1f}% {what} ({dt:.1f} s)", file=sys.stderr, flush=True)
