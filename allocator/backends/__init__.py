"""Backend registry: one module per backend, imported on first use.

Each entry records the module and class that implement it, the solver packages it
needs (detected with :func:`importlib.util.find_spec`, so ``import allocator`` never
imports a solver) and the pip extra that installs them. A backend's capabilities are
class attributes of its class, declared there once; :meth:`BackendInfo.capabilities`
reads them (importing the backend's module, never its solver: every backend imports
its solver package in its constructor).
"""

from __future__ import annotations

import importlib
import importlib.util
from dataclasses import dataclass, fields
from typing import Any, Protocol

from ..errors import BackendNotFound
from ..problem import AllocationProblem
from ..result import AllocationResult

__all__ = [
    "REGISTRY",
    "Backend",
    "BackendInfo",
    "Capabilities",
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
        """Solve one problem (persistent backends reuse their set-up).

        Parameters
        ----------
        problem : AllocationProblem
            The validated problem.
        mode : {"priority", "weighted"}, optional
            ``"priority"``: the wrench first, then the least loss; ``"weighted"``: one
            objective :math:`\\gamma \\lVert S(\\Gamma i - w)\\rVert^2 + i^\\top D^{-1} i`.
        gamma : float, optional
            The weight :math:`\\gamma` of ``"weighted"`` mode.

        Returns
        -------
        AllocationResult
        """
        ...


@dataclass(frozen=True)
class Capabilities:
    r"""What a backend can do: the class attributes of the same names on its class.

    Parameters
    ----------
    bounds
        Current bounds are enforced (``False``: the closed form, which checks them and
        reports ``"limits_violated"``).
    cones
        The ohmic-power second-order cone :math:`\sum_k R_k i_k^2 \le P_{max}` is taken
        (otherwise :class:`~allocator.UnsupportedLimit`, or, for the closed form, only
        checked).
    warm_start
        A solve along a trajectory starts from the previous solution.
    updatable
        A persistent solver object per problem structure, whose values are updated in
        place on later samples.
    refine_wls
        WLS answers get the active-set polish (tolerance-based solvers).
    detects_infeasibility
        "Infeasible" means proven infeasible, not "no solution found".
    polish_eq
        Equality-QP answers with a coil near a bound get the active-set polish
        (interior-point-like solvers).
    objectives
        The ``objective=`` names it solves (``"loss"`` and ``"thermal"`` everywhere;
        ``"peak"``, an LP, on Clarabel, cvxpy and DAQP; ``"sparse"`` on Clarabel and
        cvxpy); any other raises :class:`~allocator.UnsupportedObjective`.
    direction
        ``mode="direction"`` (direction-preserving saturation, an LP for the scale).
    """

    bounds: bool
    cones: bool
    warm_start: bool
    updatable: bool
    refine_wls: bool
    detects_infeasibility: bool
    polish_eq: bool
    objectives: tuple[str, ...] = ("loss", "thermal")
    direction: bool = False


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
    """

    name: str
    module: str
    cls: str
    packages: tuple[str, ...] = ()
    extra: str | None = None

    def installed(self) -> bool:
        """True when every package it needs can be imported.

        Returns
        -------
        bool
        """
        return all(importlib.util.find_spec(p) is not None for p in self.packages)

    def backend_class(self) -> type:
        """The backend's class (imports its module, not its solver package).

        Returns
        -------
        type
            The class, constructed by :func:`make_backend`.

        Raises
        ------
        BackendNotFound
            The module fails to import.
        """
        return _import_class(self, self.name)

    def capabilities(self, solver: str | None = None) -> Capabilities:
        """The capabilities its class declares (no solver package is imported).

        ``solver`` (the part after ``":"``, qpsolvers only) applies that solver's
        differences (``QpsolversBackend.solver_capabilities``: the exact active-set
        solvers need no polish).

        Parameters
        ----------
        solver : str, optional
            The qpsolvers solver name.

        Returns
        -------
        Capabilities
        """
        cls = self.backend_class()
        caps: dict[str, Any] = {
            f.name: (
                tuple(getattr(cls, f.name))
                if f.name == "objectives"
                else bool(getattr(cls, f.name))
            )
            for f in fields(Capabilities)
        }
        per_solver = getattr(cls, "solver_capabilities", None)
        if solver is not None and per_solver is not None:
            caps.update(per_solver(solver))
        return Capabilities(**caps)


def _import_class(info: BackendInfo, name: str) -> type:
    try:
        module = importlib.import_module(info.module, __name__)
    except ModuleNotFoundError as exc:
        raise BackendNotFound(
            f"backend {name!r} failed to import ({exc}); pip install 'coilbench[{info.extra}]'"
        ) from exc
    cls: type = getattr(module, info.cls)
    return cls


REGISTRY: dict[str, BackendInfo] = {
    info.name: info
    for info in (
        BackendInfo("closed-form", ".closed_form", "ClosedFormBackend"),
        BackendInfo("daqp", ".daqp_", "DaqpBackend", ("daqp",), "daqp"),
        BackendInfo("osqp", ".osqp_", "OsqpBackend", ("osqp",), "osqp"),
        BackendInfo("clarabel", ".clarabel_", "ClarabelBackend", ("clarabel",), "clarabel"),
        BackendInfo("qpsolvers", ".qpsolvers_", "QpsolversBackend", ("qpsolvers",), "qpsolvers"),
        BackendInfo("cvxpy", ".cvxpy_", "CvxpyBackend", ("cvxpy",), "cvxpy"),
    )
}


def _split(name: str) -> tuple[str, str | None]:
    base, _, sub = name.partition(":")
    return base, (sub or None)


def backend_info(name: str) -> BackendInfo:
    """The registry entry of ``name`` (``"qpsolvers:quadprog"`` -> ``"qpsolvers"``).

    Parameters
    ----------
    name : str
        A backend name, e.g. ``"daqp"`` or ``"qpsolvers:quadprog"``.

    Returns
    -------
    BackendInfo

    Raises
    ------
    BackendNotFound
        No backend of that name (the message lists the known ones).
    """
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

    Parameters
    ----------
    name : str
        A name of :func:`available_backends` (or any registered one).
    **settings
        Solver settings, passed to the backend's constructor.

    Returns
    -------
    Backend

    Raises
    ------
    BackendNotFound
        Unknown name, or its solver package is not installed (the message gives the
        install command).
    TypeError
        A setting the backend does not accept (every backend checks its settings at
        construction: ``backend '<name>': unknown setting(s) [...]; accepted: [...]``).
    """
    info = backend_info(name)
    missing = [p for p in info.packages if importlib.util.find_spec(p) is None]
    if missing:
        raise BackendNotFound(
            f"backend {name!r} needs {missing}, which is not installed; "
            f"pip install 'coilbench[{info.extra}]'"
        )
    cls = _import_class(info, name)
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

    Returns
    -------
    list of str
        Backend names, for :class:`~allocator.Allocator` and :func:`make_backend`.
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
