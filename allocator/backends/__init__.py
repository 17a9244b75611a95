"""Backend registry: one class per backend, its module imported on first use.

Each entry records the class that implements a backend (for the built-in ones, the
module and class name, imported on first use), the solver packages it needs (detected
with :func:`importlib.util.find_spec`, so ``import allocator`` never imports a solver)
and how to install them. Everything else a backend *is* it declares on its class, once
(:class:`Backend`): its capabilities (read by :meth:`BackendInfo.capabilities` without
constructing it or importing its solver), the ``objective=`` names it solves, and the
solver settings it accepts (:meth:`Backend.settings_spec`, which the settings check
asks). A backend from another package joins with :func:`register_backend` when that
package is imported, and is then listed by :func:`available_backends` (and run by
``coilbench solvers``) like the built-in ones; an installed package that names its module
in the entry-point group :data:`ENTRY_POINTS` (``coilbench.backends``) is imported by the
first listing or lookup of an unknown name, so its backend is there in a fresh process too.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from ..arrays import FloatArray
from ..errors import BackendNotFound, ProblemError
from ..problem import AllocationProblem
from ..result import AllocationResult
from ._spec import SettingsSpec

__all__ = [
    "ENTRY_POINTS",
    "REGISTRY",
    "Backend",
    "BackendInfo",
    "Capabilities",
    "ListsSolvers",
    "PerSolverCapabilities",
    "SampleBackend",
    "SettingsSpec",
    "available_backends",
    "backend_info",
    "load_plugins",
    "make_backend",
    "register_backend",
    "settings_spec",
]

#: The capability flags every backend class declares (the booleans of :class:`Capabilities`).
CAPABILITY_FLAGS = (
    "bounds",
    "cones",
    "warm_start",
    "updatable",
    "refine_wls",
    "detects_infeasibility",
    "polish_eq",
    "direction",
)


class Backend(Protocol):
    """What every backend is: its class's declarations, and ``solve``.

    The registry reads the class attributes from the class (no solver is imported);
    :class:`allocator.Allocator` constructs it with the solver settings (``cls(**settings)``,
    or ``cls(solver, **settings)`` for a ``"<name>:<solver>"`` registry name) and calls
    :meth:`solve`. :class:`~allocator.backends._qp.QpBackend` gives all of it but the
    kernel; see docs/developing.md, "Add a backend".

    Attributes
    ----------
    name
        The registry name (results and messages name the backend by it).
    bounds, cones, warm_start, updatable, refine_wls, detects_infeasibility, polish_eq, direction
        The capabilities (see :class:`Capabilities`).
    objectives
        The ``objective=`` names it solves.
    """

    name: str
    bounds: bool
    cones: bool
    warm_start: bool
    updatable: bool
    refine_wls: bool
    detects_infeasibility: bool
    polish_eq: bool
    objectives: tuple[str, ...]
    direction: bool

    @classmethod
    def settings_spec(cls, solver: str | None, settings: Mapping[str, object]) -> SettingsSpec:
        """The setting names it accepts (for ``solver``, the part after ``":"``).

        May import the solver package: it is called when the backend is constructed.

        Parameters
        ----------
        solver : str or None
            The solver: the part of the registry name after ``":"`` (None for a bare
            name). Only the backends over several solvers (cvxpy, qpsolvers) read it.
        settings : Mapping[str, object]
            The settings given. Only qpsolvers reads them (a solver's table may depend
            on one, as proxqp's on ``backend``).

        Returns
        -------
        SettingsSpec
            The accepted names (and, where the solver lists none, how to check a
            name otherwise); :func:`~allocator.backends._settings.check_settings` reads it.
        """
        ...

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


@runtime_checkable
class PerSolverCapabilities(Protocol):
    """Optional: a backend over several solvers whose capabilities differ by solver.

    ``solver_capabilities(solver)`` gives the flags that ``solver`` (the part after
    ``":"`` of the registry name) sets differently from the class's (qpsolvers: the
    exact active-set solvers need no polish).
    """

    @staticmethod
    def solver_capabilities(solver: str) -> dict[str, bool]:
        """The flags that differ from the class's for ``solver``.

        Parameters
        ----------
        solver : str
            The solver: the part of the registry name after ``":"``.

        Returns
        -------
        dict[str, bool]
            :class:`Capabilities` field name -> value, for the fields that differ from
            the class attributes (empty when none do).
        """
        ...


@runtime_checkable
class ListsSolvers(Protocol):
    """Optional: a backend over several solvers lists its registry names itself.

    ``registry_names()`` gives the ``"<name>:<solver>"`` names of the solvers installed
    (:func:`available_backends` lists them instead of the bare name; qpsolvers).
    """

    @classmethod
    def registry_names(cls) -> list[str]:
        """The registry names of its installed solvers.

        Returns
        -------
        list[str]
            ``"<name>:<solver>"`` for every installed solver.
        """
        ...


@runtime_checkable
class SampleBackend(Protocol):
    """Optional: a per-sample entry for :meth:`allocator.Allocator.solve_arrays`.

    ``solve_sample(gam, w, d, lo, hi, check)`` returns ``(currents, iterations)`` for
    the common sample (the demand met within every bound, every value check of
    ``check`` kept), or None: the generic driver then decides (its statuses, its
    messages). See docs/developing.md, "Add a backend", step 6.
    """

    def solve_sample(
        self,
        gam: FloatArray,
        w: FloatArray,
        d: FloatArray,
        lo: FloatArray | None,
        hi: FloatArray | None,
        check: bool = True,
    ) -> tuple[FloatArray, int | None] | None:
        """Currents and iterations of one common sample, or None.

        Parameters
        ----------
        gam : ndarray, shape (m, n)
            The effectiveness matrix Γ at the sample's pose [N/A, N·m/A].
        w : ndarray, shape (m,)
            The demanded wrench [N, N·m].
        d : ndarray, shape (n,)
            The commutation weights :math:`d_k \\in [0, 1]` (:math:`D = \\mathrm{diag}(d)`).
        lo, hi : ndarray, shape (n,), or None
            The current bounds [A] (None: unbounded).
        check : bool, optional
            Run the value checks of the inputs (finite Γ and w); False when the caller
            has made them.

        Returns
        -------
        tuple of (ndarray, int or None), or None
            The currents :math:`i` [A], shape (n,), and the solver's iteration count
            (None: not an iterative method), when the sample is the common case (the
            wrench met within every bound); None otherwise, and the generic driver
            solves it with its statuses and messages.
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
        Where the implementation lives (relative to :mod:`allocator.backends`, or
        absolute), imported on first use.
    packages
        Import names of the solver packages it needs.
    extra
        The ``coilbench`` extra that installs them.
    install
        The install command of a backend from another package (its messages give it
        instead of the extra's).
    impl
        The class itself, for a backend registered by :func:`register_backend` (then
        ``module`` and ``cls`` only describe it).
    """

    name: str
    module: str
    cls: str
    packages: tuple[str, ...] = ()
    extra: str | None = None
    install: str | None = None
    impl: type[Backend] | None = None

    def installed(self) -> bool:
        """True when every package it needs can be imported.

        Returns
        -------
        bool
        """
        return all(importlib.util.find_spec(p) is not None for p in self.packages)

    def install_hint(self) -> str:
        """How to install what it needs (``pip install ...``).

        Returns
        -------
        str
            :attr:`install` when given, else ``pip install 'coilbench[<extra>]'``.
        """
        if self.install is not None:
            return self.install
        return f"pip install 'coilbench[{self.extra}]'"

    def backend_class(self) -> type[Backend]:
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
        if self.impl is not None:
            return self.impl
        return _import_class(self, self.name)

    def capabilities(self, solver: str | None = None) -> Capabilities:
        """The capabilities its class declares (no solver package is imported).

        ``solver`` (the part after ``":"``) applies that solver's differences, for a
        class that has them (:class:`PerSolverCapabilities`; qpsolvers: the exact
        active-set solvers need no polish).

        Parameters
        ----------
        solver : str, optional
            The qpsolvers solver name.

        Returns
        -------
        Capabilities
        """
        cls = self.backend_class()
        flags = {
            "bounds": cls.bounds,
            "cones": cls.cones,
            "warm_start": cls.warm_start,
            "updatable": cls.updatable,
            "refine_wls": cls.refine_wls,
            "detects_infeasibility": cls.detects_infeasibility,
            "polish_eq": cls.polish_eq,
            "direction": cls.direction,
        }
        if solver is not None and isinstance(cls, PerSolverCapabilities):
            flags.update(cls.solver_capabilities(solver))
        return Capabilities(
            objectives=tuple(cls.objectives), **{k: bool(v) for k, v in flags.items()}
        )


def _import_class(info: BackendInfo, name: str) -> type[Backend]:
    try:
        module = importlib.import_module(info.module, __name__)
    except ModuleNotFoundError as exc:
        raise BackendNotFound(
            f"backend {name!r} failed to import ({exc}); {info.install_hint()}"
        ) from exc
    cls: type[Backend] = getattr(module, info.cls)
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


def _missing_members(cls: type) -> list[str]:
    """The :class:`Backend` members that class ``cls`` lacks or declares wrongly."""
    bad = [f for f in CAPABILITY_FLAGS if not isinstance(getattr(cls, f, None), bool)]
    objectives = getattr(cls, "objectives", None)
    if not (
        isinstance(objectives, tuple) and objectives and all(isinstance(o, str) for o in objectives)
    ):
        bad.append("objectives")
    bad += [m for m in ("settings_spec", "solve") if not callable(getattr(cls, m, None))]
    return bad


def register_backend(
    name: str,
    backend_class: type[Backend],
    *,
    packages: Sequence[str] = (),
    install: str | None = None,
    replace: bool = False,
) -> BackendInfo:
    """Register a backend from any package under registry name ``name``.

    It is then listed by :func:`available_backends` (when ``packages`` import), built by
    :class:`allocator.Allocator`, :func:`allocator.allocate` and :class:`allocator.Plan`
    by that name, and run by ``coilbench solvers``. Call it on import of the package
    that defines the backend (its ``__init__``).

    Parameters
    ----------
    name
        The registry name: a non-empty string without ``":"`` (reserved for a
        backend's solvers), equal to ``backend_class.name``.
    backend_class
        The class (a :class:`Backend`: capability flags, ``objectives``,
        ``settings_spec``, ``solve``; subclassing
        :class:`~allocator.backends._qp.QpBackend` gives all but the kernel).
    packages
        Import names of the solver packages it needs (found with
        :func:`importlib.util.find_spec`; none is imported here).
    install
        What to tell a user whose ``packages`` are missing (e.g. ``"pip install mysolver"``).
    replace
        Allow replacing an entry of the same name (never a built-in one). The same
        class registered again (its module imported anew) replaces its entry anyway.

    Returns
    -------
    BackendInfo
        The entry, as stored in :data:`REGISTRY`.

    Raises
    ------
    ProblemError
        A bad name, a name already registered (without ``replace``), a built-in name, or
        a class that is not a :class:`Backend` (the message names the missing members).
    """
    if not isinstance(name, str) or not name or ":" in name or name != name.strip():
        raise ProblemError(
            f"register_backend: name must be a non-empty string without ':', got {name!r}"
        )
    if not isinstance(backend_class, type):
        raise ProblemError(
            f"register_backend({name!r}): expected a class, got {type(backend_class).__name__}"
        )
    old = REGISTRY.get(name)
    again = old is not None and (old.module, old.cls) == (
        backend_class.__module__,
        backend_class.__qualname__,
    )  # the same class, its module imported again (a reload): replaced
    if old is not None and (old.impl is None or not (replace or again)):
        why = "a built-in backend" if old.impl is None else "registered (pass replace=True)"
        raise ProblemError(f"register_backend: {name!r} is already {why}")
    missing = _missing_members(backend_class)
    if missing:
        raise ProblemError(
            f"register_backend({name!r}): {backend_class.__qualname__} is not a Backend: "
            f"it lacks {missing} (see allocator.backends.Backend)"
        )
    if getattr(backend_class, "name", None) != name:
        raise ProblemError(
            f"register_backend({name!r}): {backend_class.__qualname__}.name is "
            f"{getattr(backend_class, 'name', None)!r}; results name the backend by it, so "
            "the two must agree"
        )
    if isinstance(packages, str) or not all(isinstance(p, str) for p in packages):
        raise ProblemError(f"register_backend: packages must be import names, got {packages!r}")
    info = BackendInfo(
        name,
        backend_class.__module__,
        backend_class.__qualname__,
        tuple(packages),
        None,
        install or f"pip install the package that provides backend {name!r}",
        backend_class,
    )
    REGISTRY[name] = info
    return info


#: The entry-point group through which an installed package offers its backends: each
#: entry names a module whose import registers them (:func:`register_backend`).
ENTRY_POINTS = "coilbench.backends"
_plugins_loaded = False


def load_plugins() -> None:
    """Import, once per process, every module of the :data:`ENTRY_POINTS` group.

    Called by :func:`available_backends` and by a lookup of an unknown name, so that a
    backend from an installed package is there in a fresh process (``coilbench solvers``)
    without an import of its package. A module that fails to import is a warning naming
    it, never an error of every later allocation.
    """
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    import warnings
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINTS):
        try:
            ep.load()
        except Exception as exc:
            warnings.warn(
                f"backend plugin {ep.name!r} ({ep.value}) failed to import: "
                f"{type(exc).__name__}: {exc}",
                RuntimeWarning,
                stacklevel=2,
            )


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
    if base not in REGISTRY:
        load_plugins()
    try:
        return REGISTRY[base]
    except KeyError:
        raise BackendNotFound(
            f"backend {name!r} is unknown; registered: {sorted(REGISTRY)} "
            "(qpsolvers and cvxpy also take ':<solver>')"
        ) from None


def settings_spec(name: str, settings: Mapping[str, object]) -> SettingsSpec:
    """The setting names backend ``name`` accepts, as its class declares them.

    Parameters
    ----------
    name : str
        A registry name, with its solver after ``":"`` where it takes one
        (``"qpsolvers:proxqp"``).
    settings : Mapping[str, object]
        The settings given (a solver's table may depend on one, as proxqp's on
        ``backend``).

    Returns
    -------
    SettingsSpec
        What the backend's class returns from its ``settings_spec`` classmethod.

    Raises
    ------
    BackendNotFound
        An unknown name.
    """
    base, sub = _split(name)
    return backend_info(base).backend_class().settings_spec(sub, settings)


def make_backend(name: str, **settings: object) -> Backend:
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
            f"backend {name!r} needs {missing}, which is not installed; {info.install_hint()}"
        )
    cls = info.backend_class()
    _, sub = _split(name)
    factory: _Factory = cls  # type: ignore[assignment]  # a Backend class, called
    return factory(sub, **settings) if sub is not None else factory(**settings)


class _Factory(Protocol):
    """A backend class seen as its constructor."""

    def __call__(self, *solver: str, **settings: object) -> Backend: ...


def available_backends() -> list[str]:
    """Names of the backends whose packages are installed (qpsolvers ones expanded).

    A backend over several solvers (:class:`ListsSolvers`) lists its own names:
    ``"qpsolvers:<solver>"`` for every solver qpsolvers reports as available (this
    imports qpsolvers, but no other solver package). Backends
    registered by :func:`register_backend` follow the built-in ones, in the order
    they were registered; the modules of the :data:`ENTRY_POINTS` group are imported
    first (:func:`load_plugins`).

    Returns
    -------
    list of str
        Backend names, for :class:`~allocator.Allocator` and :func:`make_backend`.
    """
    load_plugins()
    names: list[str] = []
    for info in list(REGISTRY.values()):
        if not info.installed():
            continue
        cls = info.backend_class()
        if isinstance(cls, ListsSolvers):
            names.extend(cls.registry_names())
        else:
            names.append(info.name)
    return names
