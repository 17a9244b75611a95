"""The numpydoc rules that ``test_docstrings`` enforces on :mod:`allocator` and :mod:`plants`.

What counts as public
    Every module of the two packages whose dotted name has no component starting with
    ``_``; in it, every function and class its ``__all__`` names (re-exports from
    private modules included: what a user can reach is public); of
    such a class, every method, property and ``__call__`` with a public name, its own or
    inherited from a class of the two packages; and, inside any of these, every nested
    function with a public name (a helper returned to the caller is public too).

The rules (numpydoc's section names, parsed by :class:`numpydoc.docscrape.NumpyDocString`)
    * a docstring;
    * ``Parameters`` names every parameter of the signature except ``self`` and ``cls``
      (``*args`` and ``**kwargs`` by those names); a class's constructor parameters go
      in the class docstring (``Parameters``, or ``Attributes`` for a dataclass field),
      or in ``__init__``'s own docstring;
    * ``Returns`` (or ``Yields``) when the function returns a value: a return
      annotation other than ``None``, or a ``return <value>`` statement. Properties
      describe their value in the summary and need neither;
    * ``Raises`` names every exception that a ``raise`` statement in the function's own
      body raises (``raise Name(...)`` or ``raise module.Name``); a bare re-raise, and a
      raise inside a nested function (which has its own docstring), do not count.

This is the rule python-control's ``test_docstrings`` applies, restricted to what a
reader can check by eye: a raise is "where it raises" when the statement is in the
body, not when a callee raises.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
import textwrap
import types
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, fields, is_dataclass
from functools import cache
from pathlib import Path
from typing import Any

from numpydoc.docscrape import NumpyDocString

PACKAGES = ("allocator", "plants")

_FuncNode = ast.FunctionDef | ast.AsyncFunctionDef


@dataclass(frozen=True)
class Item:
    """One public callable to check: where it is and its AST node."""

    name: str  # where it is defined, e.g. ``allocator.plan.Plan.step``
    path: Path
    node: _FuncNode | ast.ClassDef
    is_property: bool = False
    init_params: tuple[str, ...] = ()  # a class: its constructor's parameters
    init_doc: str | None = None  # a class: ``__init__``'s own docstring


def public_modules() -> list[types.ModuleType]:
    """Every module of :data:`PACKAGES` with no private component in its name."""
    mods = []
    for pkg_name in PACKAGES:
        pkg = importlib.import_module(pkg_name)
        mods.append(pkg)
        for info in pkgutil.walk_packages(pkg.__path__, prefix=pkg_name + "."):
            if any(part.startswith("_") for part in info.name.split(".")):
                continue
            mods.append(importlib.import_module(info.name))
    return mods


def _ours(obj: Any) -> bool:
    mod = getattr(obj, "__module__", None) or ""
    return mod.split(".")[0] in PACKAGES


@cache
def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text())


def _find_def(path: Path, first_line: int, name: str) -> _FuncNode | ast.ClassDef | None:
    """The def or class statement named ``name`` whose first line (decorators included)
    is ``first_line``."""
    for node in ast.walk(_tree(path)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            if node.name != name:
                continue
            start = min([node.lineno] + [d.lineno for d in node.decorator_list])
            if first_line in (start, node.lineno):
                return node
    return None


def _function_item(name: str, func: Any, *, is_property: bool = False) -> Item | None:
    func = inspect.unwrap(func)
    code = getattr(func, "__code__", None)
    if code is None or not _ours(func):
        return None
    name = f"{func.__module__}.{func.__qualname__}"  # where it is defined
    path = Path(code.co_filename)
    node = _find_def(path, code.co_firstlineno, func.__name__)
    if node is None:
        return None
    return Item(name, path, node, is_property=is_property)


def _class_item(name: str, cls: type) -> Item | None:
    try:
        path = Path(inspect.getsourcefile(cls) or "")
        first = inspect.getsourcelines(cls)[1]
    except (OSError, TypeError):
        return None
    node = _find_def(path, first, cls.__name__)
    if node is None:
        return None
    name = f"{cls.__module__}.{cls.__qualname__}"
    init = cls.__dict__.get("__init__")
    params: tuple[str, ...] = ()
    init_doc = None
    if init is not None and _ours(init):
        sig = inspect.signature(init)
        params = tuple(_sig_names(sig, skip_first=True))
        init_doc = inspect.getdoc(init) if init.__doc__ else None
    elif is_dataclass(cls) and "__init__" in cls.__dict__:
        params = tuple(f.name for f in fields(cls) if f.init)
    return Item(name, path, node, init_params=params, init_doc=init_doc)


def _sig_names(sig: inspect.Signature, *, skip_first: bool) -> Iterator[str]:
    for i, p in enumerate(sig.parameters.values()):
        if skip_first and i == 0:
            continue
        if p.kind is p.VAR_POSITIONAL:
            yield "*" + p.name
        elif p.kind is p.VAR_KEYWORD:
            yield "**" + p.name
        else:
            yield p.name


def _nested(item: Item) -> Iterator[Item]:
    """Public functions defined inside ``item``'s body (not inside a nested class)."""
    assert not isinstance(item.node, ast.ClassDef)
    stack: list[ast.AST] = list(item.node.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if not node.name.startswith("_"):
                inner = Item(f"{item.name}.<locals>.{node.name}", item.path, node)
                yield inner
                yield from _nested(inner)
            continue
        if isinstance(node, (ast.ClassDef, ast.Lambda)):
            continue
        stack.extend(ast.iter_child_nodes(node))


def public_items() -> list[Item]:
    """Every public function, method, class and nested helper, each once."""
    seen: set[tuple[str, int]] = set()
    out: list[Item] = []

    def add(item: Item | None) -> None:
        if item is None:
            return
        key = (str(item.path), item.node.lineno)
        if key in seen:
            return
        seen.add(key)
        out.append(item)
        if not isinstance(item.node, ast.ClassDef):
            for inner in _nested(item):
                add(inner)

    for mod in public_modules():
        for attr in sorted(getattr(mod, "__all__", ())):
            obj = getattr(mod, attr)
            if attr.startswith("_") or not _ours(obj):
                continue
            qual = f"{mod.__name__}.{attr}"
            if inspect.isclass(obj):
                add(_class_item(qual, obj))
                for klass in obj.__mro__:
                    if not _ours(klass):
                        continue
                    for mname, member in vars(klass).items():
                        if mname.startswith("_") and mname != "__call__":
                            continue
                        mqual = f"{qual}.{mname}"
                        if isinstance(member, property):
                            if member.fget is not None:
                                add(_function_item(mqual, member.fget, is_property=True))
                        elif isinstance(member, (staticmethod, classmethod)):
                            add(_function_item(mqual, member.__func__))
                        elif inspect.isfunction(member):
                            add(_function_item(mqual, member))
                        elif type(member).__name__ == "cached_property":
                            add(_function_item(mqual, member.func, is_property=True))
            elif inspect.isfunction(obj):
                add(_function_item(qual, obj))
    return out


# ---- the rules ---------------------------------------------------------------------------


def _parse(doc: str) -> NumpyDocString:
    """The parsed docstring; numpydoc's ValueError (a section twice) propagates."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return NumpyDocString(textwrap.dedent(doc))


def _documented(entries: list[Any]) -> set[str]:
    names: set[str] = set()
    for entry in entries:
        for part in entry.name.split(","):
            part = part.strip()
            if part:
                names.add(part.replace("\\*", "*"))
    return names


def _raised_documented(entries: list[Any]) -> set[str]:
    """Exception names of a ``Raises`` section (numpydoc puts a lone name in ``type``)."""
    names: set[str] = set()
    for entry in entries:
        for text in (entry.name, entry.type):
            for part in text.replace(" or ", ",").split(","):
                part = part.strip().strip("`~:").split(".")[-1]
                if part:
                    names.add(part)
    return names


def _params_of(node: _FuncNode) -> list[str]:
    a = node.args
    names = [p.arg for p in a.posonlyargs + a.args]
    if names and names[0] in ("self", "cls"):
        names = names[1:]
    if a.vararg is not None:
        names.append("*" + a.vararg.arg)
    names += [p.arg for p in a.kwonlyargs]
    if a.kwarg is not None:
        names.append("**" + a.kwarg.arg)
    return names


def _own_body(node: _FuncNode) -> Iterator[ast.AST]:
    """Every node of ``node``'s body outside nested functions, classes and lambdas."""
    stack: list[ast.AST] = list(node.body)
    while stack:
        cur = stack.pop()
        if isinstance(cur, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
            continue
        yield cur
        stack.extend(ast.iter_child_nodes(cur))


def raised_names(node: _FuncNode) -> set[str]:
    """The exception names of the ``raise`` statements in ``node``'s own body."""
    names: set[str] = set()
    for cur in _own_body(node):
        if isinstance(cur, ast.Raise) and cur.exc is not None:
            exc = cur.exc.func if isinstance(cur.exc, ast.Call) else cur.exc
            if isinstance(exc, ast.Name):
                names.add(exc.id)
            elif isinstance(exc, ast.Attribute):
                names.add(exc.attr)
    # a raise of a caught variable (``raise err``) names no class: not counted
    return {n for n in names if n[:1].isupper()}


def _returns_value(node: _FuncNode) -> bool:
    ann = node.returns
    if ann is not None:
        text = ast.unparse(ann).strip("'\"")
        return text not in ("None", "NoReturn", "Never", "typing.NoReturn")
    return any(isinstance(c, ast.Return) and c.value is not None for c in _own_body(node))


def _is_stub(node: _FuncNode) -> bool:
    """A protocol's or an abstract method's body: a docstring and ``...`` or ``pass``."""
    body = list(node.body)
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        body = body[1:]
    return all(
        isinstance(s, ast.Pass) or (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))
        for s in body
    )


def problems(item: Item) -> list[str]:
    """What ``item``'s docstring lacks, one line each (empty when it passes)."""
    doc = ast.get_docstring(item.node, clean=True)
    if isinstance(item.node, ast.ClassDef):
        if not doc:
            return ["no docstring"]
        if not item.init_params:
            return []
        parsed = _parse(doc)
        have = _documented(parsed["Parameters"]) | _documented(parsed["Attributes"])
        if item.init_doc:
            have |= _documented(_parse(item.init_doc)["Parameters"])
        missing = [p for p in item.init_params if p not in have]
        return [f"constructor parameters not documented: {missing}"] if missing else []
    if not doc:
        return ["no docstring"]
    try:
        parsed = _parse(doc)
    except ValueError as exc:  # numpydoc refuses the layout (a section twice, ...)
        return [f"not numpydoc: {exc}".split("\n")[0]]
    out: list[str] = []
    node = item.node
    if not item.is_property and node.name != "__init__":
        want = _params_of(node)
        missing = [p for p in want if p not in _documented(parsed["Parameters"])]
        if missing:
            out.append(f"Parameters lacks {missing}")
        if _returns_value(node) and not (parsed["Returns"] or parsed["Yields"]):
            out.append("no Returns section")
    raised = raised_names(node)
    if raised and not _is_stub(node):
        have = _raised_documented(parsed["Raises"])
        missing = sorted(raised - have)
        if missing:
            out.append(f"Raises lacks {missing}")
    return out
