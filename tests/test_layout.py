"""The layout shows the architecture: allocator <- plants <- benchmarks, and no import cycles.

Every import counts, also those inside functions and under ``TYPE_CHECKING``: a cycle that
only type checkers see is still two modules that know each other.
"""

from __future__ import annotations

import ast
from pathlib import Path

from tests import REPO_ROOT

ROOT = REPO_ROOT
PACKAGES = ("allocator", "plants", "benchmarks")


def _modules() -> dict[str, Path]:
    """Every module by its dotted name: the ``.py`` files, and a compiled module by its
    ``.pyi`` stub (``allocator._native``: what it imports is in C, the stub names none)."""
    out = {}
    for pkg in PACKAGES:
        stubs = [p for p in (ROOT / pkg).rglob("*.pyi") if not p.with_suffix(".py").exists()]
        for path in [*(ROOT / pkg).rglob("*.py"), *stubs]:
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules that module ``name`` imports (resolved, any depth, any place)."""
    is_pkg = path.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base[: len(base) - (node.level - 1)]
                mod = ".".join(anchor + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # ``from pkg import sub`` imports the submodule; ``from mod import name`` the
            # module (the package of a submodule import is its anchor, not a dependency)
            subs = [f"{mod}.{a.name}" for a in node.names]
            targets = [t for t in subs if t in known] or [mod]
            if len(targets) < len(subs) and [mod] != targets:
                targets.append(mod)
        for t in targets:
            # the deepest project module named by the import
            parts = t.split(".")
            while parts and ".".join(parts) not in known:
                parts.pop()
            if parts and ".".join(parts) != name:
                found.add(".".join(parts))
    return found


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    return {name: _imports(name, path, known) for name, path in mods.items()}


def test_the_direction_of_imports() -> None:
    graph = _graph()
    for name, deps in graph.items():
        top = name.split(".")[0]
        for dep in deps:
            dtop = dep.split(".")[0]
            if top == "allocator":
                assert dtop == "allocator", f"{name} imports {dep}"
            if top == "plants":
                assert dtop != "benchmarks", f"{name} imports {dep}"


def test_no_two_modules_import_each_other_directly_or_through_others() -> None:
    graph = _graph()
    # a package's __init__ re-exporting its submodules is the package's face, not a
    # dependency of those submodules: an edge into a package __init__ from inside that
    # package would be a cycle, and is reported as one
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_the_model_does_not_know_its_commutators() -> None:
    """Γ knows its parameters, its geometry and its own compiled form, not the actuator,
    the plans or the loops that use it."""
    graph = _graph()
    assert not {d for d in graph["plants.maglev.model"] if d.startswith("plants.maglev.")} - {
        "plants.maglev.params",
        "plants.maglev.geometry",
        "plants.maglev.first_harmonic",  # the field physics it shares with the planar model
        "plants.maglev.compiled",  # closed_form_kernel: the generated C of this very Γ
        "plants.maglev.codegen",  # emit_c: the C text of this very Γ (allocator.emit)
    }
    gens = ("plants.maglev.compiled", "plants.maglev.codegen", "plants.maglev.planar.codegen")
    for gen in gens:  # the generators know each other only (codegen re-exports planar's)
        assert not {d for d in graph[gen] if d.startswith("plants.maglev.")} - set(gens), gen


def test_every_maglev_model_shares_one_geometry() -> None:
    """Γ's rigid-body geometry has one copy: every model and the true plant use it."""
    graph = _graph()
    for mod in ("model", "profile", "true"):
        assert "plants.maglev.geometry" in graph[f"plants.maglev.{mod}"], mod
    for mod in ("harmonic", "tabulated"):  # profile models: the geometry through ProfileModel
        assert "plants.maglev.profile" in graph[f"plants.maglev.{mod}"], mod
        assert "plants.maglev.geometry" not in graph[f"plants.maglev.{mod}"], mod
    assert {
        d for d in graph["plants.maglev.geometry"] if d.startswith(("plants", "allocator"))
    } == set()
