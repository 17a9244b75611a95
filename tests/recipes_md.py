"""The code of docs/developing.md's recipes, taken from the page itself.

Every fenced block whose info string is ``python file=<path>`` is one file of the recipes.
:func:`installed` writes them into a folder, puts it on ``sys.path`` (and its
``benchmarks/`` part on :mod:`benchmarks`' package path, where ``coilbench`` finds
subcommands), and undoes all of it afterwards: the modules, the path entries and the
backend the recipe registers. So the tests run the recipes exactly as written.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import benchmarks
from allocator.backends import REGISTRY
from tests import REPO_ROOT

ROOT = REPO_ROOT
DOC = ROOT / "docs" / "developing.md"
_BLOCK = re.compile(r"^```python file=(\S+)\n(.*?)^```$", re.M | re.S)
#: Where a block's path starts with this, it is a subcommand in the project's package.
BENCH = "benchmarks/"
#: The packages the recipes define (removed from ``sys.modules`` afterwards).
PACKAGES = ("ringdemo", "slsqp_backend", "benchmarks.ring")
#: The backend name the backend recipe registers.
BACKEND = "slsqp"


def blocks() -> dict[str, str]:
    """File path -> code of every recipe block, in page order (a path given twice fails)."""
    out: dict[str, str] = {}
    for path, code in _BLOCK.findall(DOC.read_text(encoding="utf-8")):
        if path in out:
            raise AssertionError(f"docs/developing.md: {path} is given twice")
        out[path] = code
    return out


def write(root: Path) -> tuple[Path, Path]:
    """Write every block under ``root``: packages in ``root/src``, subcommands in ``root/bench``."""
    src, bench = root / "src", root / "bench"
    for path, code in blocks().items():
        dest = bench / path[len(BENCH) :] if path.startswith(BENCH) else src / path
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(code, encoding="utf-8")
    return src, bench


def _forget() -> None:
    for name in list(sys.modules):
        if any(name == p or name.startswith(p + ".") for p in PACKAGES):
            del sys.modules[name]
    REGISTRY.pop(BACKEND, None)


@contextmanager
def installed(root: Path) -> Iterator[tuple[Path, Path]]:
    """The recipes written under ``root`` and importable while the block runs."""
    src, bench = write(root)
    sys.path.insert(0, str(src))
    benchmarks.__path__.append(str(bench))
    try:
        yield src, bench
    finally:
        sys.path.remove(str(src))
        benchmarks.__path__.remove(str(bench))
        _forget()
