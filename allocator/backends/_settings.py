"""The solver settings each backend accepts, read from the solver packages (internal).

Every backend checks the keywords it is constructed with by :func:`check_settings`, so
that a misspelt setting is a :class:`TypeError` at construction, for every backend, with
one wording::

    TypeError: backend 'daqp': unknown setting(s) ['bogus']; accepted: [...]

instead of a silently ignored keyword or a ``"solver_failed"`` on every later sample
(the error is :class:`UnknownSetting`, a :class:`TypeError` and an
:class:`~allocator.AllocatorError`).
Only the *names* are checked here; a wrong value of a known setting is the solver's
business (each backend's docstring says what it then raises or reports). The names come
from the installed packages wherever they expose them, and are read once per process
(importing the solver, which constructing the backend does anyway). Each backend class
declares its own (its ``settings_spec`` classmethod, :class:`allocator.backends.Backend`),
built from the readers of this module; a backend from another package declares its
names there too (:attr:`~allocator.backends._qp.QpBackend.accepted_settings`). The
built-in classes declare:

===================  ==================================================================
backend              accepted names
===================  ==================================================================
closed-form          none (eq. 16 has no settings)
daqp                 the keys of ``daqp.Model().settings``
osqp                 the fields of OSQP's ``OSQPSettings`` (what ``OSQP.update_settings``
                     loops over), plus the names ``update_settings`` handles itself:
                     ``rho``, ``solver_type``, ``cg_preconditioner`` and the deprecated
                     ``polish``, ``warm_start``
clarabel             the public data attributes of ``clarabel.DefaultSettings()``
qpsolvers:<solver>   ``initvals``, ``verbose`` (consumed by ``qpsolvers.solve_problem``)
                     plus, per solver, what its wrapper in ``qpsolvers/solvers/``
                     consumes or passes on:

                     - clarabel: as the native backend (``setattr`` on
                       ``DefaultSettings``)
                     - daqp: the keyword parameters of ``daqp.solve`` after its data
                       (``primal_start`` excluded: qpsolvers fills it from
                       ``initvals``)
                     - highs: every HiGHS option (``Highs.getOptionType`` answers for a
                       name; listed: ``HighsOptions`` attributes and
                       ``Highs.writeOptions``)
                     - osqp: as the native backend, plus ``raise_error`` (popped for
                       ``solve``)
                     - piqp: the attributes of ``piqp.DenseSolver().settings``, plus
                       ``backend``
                     - proxqp: the keyword parameters of ``proxsuite.proxqp.dense.solve``
                       (``sparse.solve`` with ``backend="sparse"``), which the wrapper
                       calls with the settings, plus ``backend``; not the attributes of
                       ``proxqp.Settings()``, some of which (``max_iter_in``) ``solve``
                       does not take
                     - quadprog: nothing more (``solve_qp`` takes only ``factorized``,
                       which changes the meaning of the Hessian argument)
                     - scs: the documented SCS settings that the installed extension
                       does not reject as an invalid keyword, plus ``linear_solver``
                       (read by ``scs.SCS``)
                     - any other solver: not introspectable; a 1-variable QP is solved
                       at construction with the settings, and an error naming one of
                       them becomes the TypeError
cvxpy[:<SOLVER>]     the keywords of ``cvxpy.Problem.solve`` (the parameters of
                     ``Problem._solve`` but ``solver``, plus ``solver_verbose``), plus
                     what cvxpy's interface to the solver (default CLARABEL) consumes:

                     - CLARABEL: as the native backend, plus ``use_quad_obj``,
                       ``accept_unknown``
                     - OSQP: as the native backend
                     - SCS: as qpsolvers:scs, plus ``eps``, ``use_indirect``,
                       ``use_quad_obj``
                     - PIQP: as qpsolvers:piqp
                     - PROXQP: ``backend``, ``eps_abs``, ``eps_rel``, ``max_iter``,
                       ``rho``, ``mu_eq``, ``mu_in`` (all cvxpy's interface reads)
                     - HIGHS: every HiGHS option, plus ``highs_options``,
                       ``write_model_file``
                     - DAQP: ``DAQP.ALLOWED_SOLVER_OPTS`` of cvxpy's interface
                     - SCIPY: ``scipy_options``
                     - any other solver: a 1-variable problem is solved at
                       construction, as for qpsolvers
===================  ==================================================================
"""

from __future__ import annotations

import difflib
import functools
import inspect
import os
import re
import sys
import tempfile
import textwrap
import warnings
from collections.abc import Mapping
from typing import Any

from ..errors import UnknownSetting
from ._spec import Probe, SettingsSpec

__all__ = [
    "SettingsSpec",
    "UnknownSetting",
    "accepted_settings",
    "check_settings",
    "clarabel_names",
    "daqp_model",
    "osqp_names",
    "quiet_highs_banner",
    "unknown_settings",
]


#: Keywords ``qpsolvers.solve_problem`` consumes for every solver.
QPSOLVERS_OWN = frozenset({"initvals", "verbose"})

#: Names ``OSQP.update_settings`` (osqp 1.x, ``osqp/interface.py``) handles before its
#: loop over the fields of ``OSQPSettings``.
_OSQP_HANDLED = frozenset({"rho", "solver_type", "cg_preconditioner", "polish", "warm_start"})

#: SCS's documented settings (https://www.cvxgrp.org/scs/api/settings.html, SCS 3.x);
#: only those the installed extension takes are accepted (see :func:`_scs`).
_SCS_DOCUMENTED = (
    "verbose",
    "normalize",
    "scale",
    "adaptive_scale",
    "adaptive_diag_scale",
    "rho_x",
    "max_iters",
    "eps_abs",
    "eps_rel",
    "eps_infeas",
    "alpha",
    "time_limit_secs",
    "acceleration_lookback",
    "acceleration_interval",
    "acceleration_type_1",
    "acceleration_regularization",
    "acceleration_relaxation",
    "write_data_filename",
    "log_csv_filename",
)

#: What cvxpy's PROXQP interface (``qp_solvers/proxqp_qpif.py``) reads of the settings.
_CVXPY_PROXQP = frozenset({"backend", "eps_abs", "eps_rel", "max_iter", "rho", "mu_eq", "mu_in"})

#: The old private name of :class:`~allocator.backends._spec.SettingsSpec`.
_Spec = SettingsSpec


# ---- message --------------------------------------------------------------------------


def unknown_settings(backend: str, unknown: list[str], accepted: frozenset[str]) -> str:
    """The uniform message: backend, the unknown names, close matches, the accepted ones."""
    msg = f"backend {backend!r}: unknown setting(s) {sorted(unknown)}"
    hints = []
    for k in sorted(unknown):
        close = difflib.get_close_matches(k, sorted(accepted), n=1)
        if close:
            hints.append(f"{close[0]!r} for {k!r}")
    if hints:
        msg += f" (did you mean {', '.join(hints)}?)"
    if not accepted:
        return msg + "; accepted: none"
    listed = repr(sorted(accepted))
    if len(listed) <= 80:
        return f"{msg}; accepted: {listed}"
    lines = textwrap.wrap(listed, width=92, break_on_hyphens=False)
    return f"{msg}; accepted ({len(accepted)}):\n" + "\n".join("    " + ln for ln in lines)


# ---- the names, per solver (each imports its package) ---------------------------------


def _public(obj: Any) -> frozenset[str]:
    """Public data attributes of ``obj`` (methods such as ``default`` left out)."""
    return frozenset(
        k for k in dir(obj) if not k.startswith("_") and not callable(getattr(obj, k, None))
    )


@functools.cache
def daqp_model() -> frozenset[str]:
    import daqp

    return frozenset(daqp.Model().settings)


@functools.cache
def _daqp_solve() -> frozenset[str]:
    import daqp

    params = list(inspect.signature(daqp.solve).parameters)
    data = {"H", "f", "A", "bupper", "blower", "sense", "primal_start"}
    return frozenset(p for p in params if p not in data)


@functools.cache
def osqp_names() -> frozenset[str]:
    import osqp

    ext = osqp.OSQP().ext  # the default algebra's extension module
    # the fields (properties) of OSQPSettings: what update_settings loops over
    fields = {
        k for k, v in vars(ext.OSQPSettings).items() if not k.startswith("_") and not callable(v)
    }
    return frozenset(fields) | _OSQP_HANDLED


@functools.cache
def clarabel_names() -> frozenset[str]:
    import clarabel

    return _public(clarabel.DefaultSettings())


@functools.cache
def _piqp() -> frozenset[str]:
    import piqp

    return _public(piqp.DenseSolver().settings) | _public(piqp.SparseSolver().settings)


def _nb_keywords(fn: Any) -> frozenset[str]:
    """Parameter names of a nanobind (or pybind11) function, from its signatures."""
    sigs = getattr(fn, "__nb_signature__", None)
    if sigs:
        texts = [s[0] for s in sigs]
    else:
        texts = [ln for ln in (fn.__doc__ or "").splitlines() if ln.lstrip().startswith("solve(")]
    names: set[str] = set()
    for text in texts:
        names.update(re.findall(r"[(,]\s*(\w+)\s*:", text.split(") ->")[0]))
    return frozenset(names)


@functools.cache
def _proxqp(sparse: bool) -> frozenset[str]:
    from proxsuite import proxqp

    fn = proxqp.sparse.solve if sparse else proxqp.dense.solve
    data = {"H", "g", "A", "b", "C", "l", "u", "l_box", "u_box"}
    return _nb_keywords(fn) - data


@functools.cache
def _scs() -> frozenset[str]:
    """The documented SCS settings the installed extension takes, and ``linear_solver``.

    Each name is passed, with a value of no valid type, to ``scs.SCS`` on a 1-variable
    cone program: the extension parses its keywords before anything else and rejects an
    unknown one with "'<name>' is an invalid keyword argument", a known one with a
    type error. ``linear_solver`` is read by ``scs.SCS`` itself (SCS 3.3).
    """
    import numpy as np
    import scipy.sparse as sp
    import scs

    one = sp.csc_matrix(np.ones((1, 1)))
    data = {"P": one, "A": one, "b": np.ones(1), "c": np.zeros(1)}
    taken = set()
    for name in _SCS_DOCUMENTED:
        try:
            scs.SCS(data, {"l": 1}, **{name: object()})
        except Exception as exc:
            if "invalid keyword" in str(exc):
                continue
        taken.add(name)
    if hasattr(scs, "LinearSolver"):
        taken.add("linear_solver")
    return frozenset(taken)


_HIGHS_QUIET = False


def quiet_highs_banner() -> None:
    """Create the process's first ``highspy.Highs()`` with stdout pointed at /dev/null.

    HiGHS prints its banner on stdout (file descriptor 1, from C++) when the first
    ``Highs`` object of a process is built, before any option such as ``output_flag``
    can be set; later objects stay quiet. Without this the banner lands in the middle
    of a caller's output (it did in ``coilbench solvers``).
    """
    global _HIGHS_QUIET
    if _HIGHS_QUIET:
        return
    import highspy

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    _HIGHS_QUIET = True


@functools.cache
def _highs_solver() -> Any:
    """A quiet ``highspy.Highs`` whose ``getOptionType`` answers for option names."""
    import highspy

    quiet_highs_banner()
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    return h


def _highs_known(name: str) -> bool:
    import highspy

    return bool(_highs_solver().getOptionType(name)[0] == highspy.HighsStatus.kOk)


@functools.cache
def _highs() -> frozenset[str]:
    """The HiGHS options listed by ``HighsOptions`` and by ``Highs.writeOptions``."""
    h = _highs_solver()
    names = set(_public(h.getOptions()))
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "options.txt")
        h.writeOptions(path)
        with open(path) as fh:
            for line in fh:
                key, eq, _ = line.partition("=")
                if eq and not line.startswith("#"):
                    names.add(key.strip())
    return frozenset(n for n in names if _highs_known(n))


# ---- probes, for solvers that list nothing -------------------------------------------


def _qpsolvers_probe(solver: str) -> Probe:
    def probe(settings: dict[str, Any]) -> BaseException | None:
        import numpy as np
        import qpsolvers

        one = np.ones((1, 1))
        prob = qpsolvers.Problem(
            one, np.zeros(1), None, None, one, np.full(1, 0.5), -np.ones(1), np.ones(1)
        )
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                qpsolvers.solve_problem(prob, solver=solver, **settings)
        except Exception as exc:
            return exc
        return None

    return probe


def _cvxpy_probe(solver: str) -> Probe:
    def probe(settings: dict[str, Any]) -> BaseException | None:
        import cvxpy as cp

        x = cp.Variable(1)
        prob = cp.Problem(cp.Minimize(cp.sum_squares(x)), [x >= 0.5, x <= 1.0])
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                prob.solve(solver=solver, **settings)
        except Exception as exc:
            return exc
        return None

    return probe


# ---- per backend ----------------------------------------------------------------------


def _qpsolvers_spec(solver: str, settings: Mapping[str, Any]) -> SettingsSpec:
    own = QPSOLVERS_OWN
    if solver == "clarabel":
        return SettingsSpec(own | clarabel_names())
    if solver == "daqp":
        return SettingsSpec(own | _daqp_solve())
    if solver == "highs":
        return SettingsSpec(own | _highs(), known=_highs_known)
    if solver == "osqp":
        return SettingsSpec(own | osqp_names() | {"raise_error"})
    if solver == "piqp":
        return SettingsSpec(own | _piqp() | {"backend"})
    if solver == "proxqp":
        return SettingsSpec(own | _proxqp(settings.get("backend") == "sparse") | {"backend"})
    if solver == "quadprog":
        return SettingsSpec(own)
    if solver == "scs":
        return SettingsSpec(own | _scs())
    return SettingsSpec(own, probe=_qpsolvers_probe(solver))


@functools.cache
def _cvxpy_own() -> frozenset[str]:
    import cvxpy as cp

    params = set(inspect.signature(cp.Problem._solve).parameters)
    params -= {"self", "solver", "kwargs"}
    return frozenset(params | {"solver_verbose"})  # popped from the keywords by _solve


def _cvxpy_spec(solver: str) -> SettingsSpec:
    own = _cvxpy_own()
    if solver == "CLARABEL":
        from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import CLARABEL

        extra = {"use_quad_obj", str(getattr(CLARABEL, "ACCEPT_UNKNOWN", "accept_unknown"))}
        return SettingsSpec(own | clarabel_names() | extra)
    if solver == "OSQP":
        return SettingsSpec(own | osqp_names())
    if solver == "SCS":
        return SettingsSpec(own | _scs() | {"eps", "use_indirect", "use_quad_obj"})
    if solver == "PIQP":
        return SettingsSpec(own | _piqp() | {"backend"})
    if solver == "PROXQP":
        return SettingsSpec(own | _CVXPY_PROXQP)
    if solver == "HIGHS":
        return SettingsSpec(
            own | _highs() | {"highs_options", "write_model_file"}, known=_highs_known
        )
    if solver == "DAQP":
        from cvxpy.reductions.solvers.qp_solvers.daqp_qpif import DAQP

        return SettingsSpec(own | frozenset(DAQP.ALLOWED_SOLVER_OPTS))
    if solver == "SCIPY":
        return SettingsSpec(own | {"scipy_options"})
    return SettingsSpec(own, probe=_cvxpy_probe(solver))


def _spec(backend: str, settings: Mapping[str, Any]) -> SettingsSpec:
    """What the class registered as ``backend`` declares (:meth:`Backend.settings_spec`)."""
    from . import settings_spec

    return settings_spec(backend, settings)


def accepted_settings(backend: str) -> frozenset[str]:
    """The setting names backend ``backend`` accepts (a registry name with its solver).

    For a solver that lists none (see the module docstring), the names qpsolvers or
    cvxpy consume themselves. Imports the solver package.
    """
    return _spec(backend, {}).names


def check_settings(
    backend: str,
    settings: Mapping[str, Any],
    accepted: frozenset[str] | None = None,
    *,
    spec: SettingsSpec | None = None,
) -> None:
    """Raise :class:`TypeError` when ``settings`` has a name ``backend`` does not accept.

    ``spec`` is what the backend's class declares (its ``settings_spec``: every backend
    passes its own); ``accepted``, the same as a plain set of names; with neither, the
    class registered as ``backend`` is asked.

    Raises
    ------
    UnknownSetting
        A :class:`TypeError`: ``backend '<name>': unknown setting(s) [...]; accepted:
        [...]``.
    """
    if not settings:
        return
    if spec is None:
        spec = SettingsSpec(accepted) if accepted is not None else _spec(backend, settings)
    unknown = [
        k
        for k in settings
        if k not in spec.names and not (spec.known is not None and spec.known(k))
    ]
    if not unknown:
        return
    if spec.probe is None:
        raise UnknownSetting(unknown_settings(backend, unknown, spec.names))
    # no list of names: the solver itself decides, on a 1-variable problem
    exc = spec.probe(dict(settings))
    if exc is None:
        return
    text = str(exc)
    named = [k for k in unknown if re.search(rf"\b{re.escape(k)}\b", text)]
    if named:
        raise UnknownSetting(
            f"{unknown_settings(backend, named, spec.names)}\n(the solver lists no settings; "
            f"it rejected these on a 1-variable problem: {type(exc).__name__}: {text})"
        ) from exc
