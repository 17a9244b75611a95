"""Backend registry: one module per backend, imported on first use.

Each entry records the module and class that implement it, the solver packages it
needs (detected with :func:`importlib.util.find_spec`, so ``import allocator`` never
imports a solver), the pip extra that installs them, and its capabilities.
"""

from __future__ import annotations

import importlib
import importlib.util
from dataclasses import dataclass
from typing import Any, Protocol

from ..errors import BackendNotFound
from ..problem import AllocationProblem
from ..result import AllocationResult

__all__ = [
    "REGISTRY",
    "Backend",
    "BackendInfo",
    "available_backends",
    "backend_info",
    "make_backend",
]


class Backend(Protocol):
    """The shape every backend has: a name and a ``solve`` method."""

    name: str

    def solve(
        self, problem: AllocationProblem, *, mode: str = "priority", gamma: float = 1e6
    ) -> AllocationResult:
        """Solve one problem (persistent backends reuse their set-up)."""
        ...


@dataclass(frozen=True)
class BackendInfo:
    """A registry entry.

    Parameters
    ----------
    name
        Registry name (``"qpsolvers"`` and ``"cvxpy"`` also accept ``":<solver>"``).
    module, cls
        Where the implementation lives (relative to :mod:`allocator.backends`).
    packages
        Import names of the solver packages it needs.
    extra
        The ``coilbench`` extra that installs them.
    bounds, cones, warm_start, updatable
        Capabilities: current bounds, the ohmic-power cone, warm start along a
        trajectory, values updated in a persistent solver object.
    """

    name: str
    module: str
    cls: str
    packages: tuple[str, ...] = ()
    extra: str | None = None
    bounds: bool = True
    cones: bool = False
    warm_start: bool = False
    updatable: bool = False

    def installed(self) -> bool:
        """True when every package it needs can be imported."""
        return all(importlib.util.find_spec(p) is not None for p in self.packages)


REGISTRY: dict[str, BackendInfo] = {
    info.name: info
    for info in (
        BackendInfo("closed-form", ".closed_form", "ClosedFormBackend", bounds=False),
        BackendInfo(
            "daqp", ".daqp_", "DaqpBackend", ("daqp",), "daqp", warm_start=False, updatable=True
        ),
        BackendInfo(
            "osqp", ".osqp_", "OsqpBackend", ("osqp",), "osqp", warm_start=True, updatable=True
        ),
        BackendInfo(
            "clarabel",
            ".clarabel_",
            "ClarabelBackend",
            ("clarabel",),
            "clarabel",
            cones=True,
            updatable=True,
        ),
        BackendInfo("qpsolvers", ".qpsolvers_", "QpsolversBackend", ("qpsolvers",), "qpsolvers"),
        BackendInfo("cvxpy", ".cvxpy_", "CvxpyBackend", ("cvxpy",), "cvxpy", cones=True),
    )
}


def _split(name: str) -> tuple[str, str | None]:
    base, _, sub = name.partition(":")
    return base, (sub or None)


def backend_info(name: str) -> BackendInfo:
    """The registry entry of ``name`` (``"qpsolvers:quadprog"`` -> ``"qpsolvers"``)."""
    if not isinstance(name, str):
        raise BackendNotFound(
            f"backend: expected a registry name (str), got {name!r}; registered: {sorted(REGISTRY)}"
        )
    base, _ = _split(name)
    try:
        return REGISTRY[base]
    except KeyError:
        raise BackendNotFound(
            f"backend {name!r} is unknown; registered: {sorted(REGISTRY)} "
            "(qpsolvers and cvxpy also take ':<solver>')"
        ) from None


def make_backend(name: str, **settings: Any) -> Backend:
    """Import and construct the backend ``name`` with solver ``settings``.

    Raises
    ------
    BackendNotFound
        Unknown name, or its solver package is not installed (the message gives the
        install command).
    """
    info = backend_info(name)
    missing = [p for p in info.packages if importlib.util.find_spec(p) is None]
    if missing:
        raise BackendNotFound(
            f"backend {name!r} needs {missing}, which is not installed; "
            f"pip install 'coilbench[{info.extra}]'"
        )
    try:
        module = importlib.import_module(info.module, __name__)
    except ModuleNotFoundError as exc:
        raise BackendNotFound(
            f"backend {name!r} failed to import ({exc}); pip install 'coilbench[{info.extra}]'"
        ) from exc
    cls = getattr(module, info.cls)
    _, sub = _split(name)
    if sub is not None:
        backend: Backend = cls(sub, **settings)
    else:
        backend = cls(**settings)
    return backend


def available_backends() -> list[str]:
    """Names of the backends whose packages are installed (qpsolvers ones expanded).

    ``"qpsolvers:<solver>"`` is listed for every solver qpsolvers reports as
    available (this imports qpsolvers, but no other solver package).
    """
    names: list[str] = []
    for info in REGISTRY.values():
        if not info.installed():
            continue
        if info.name == "qpsolvers":
            import qpsolvers

            names.extend(f"qpsolvers:{s}" for s in sorted(qpsolvers.available_solvers))
        else:
            names.append(info.name)
    return names
