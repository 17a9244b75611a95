"""cvxpy backend: the modelling reference (``"cvxpy"`` or ``"cvxpy:<SOLVER>"``).

cvxpy (Diamond, Boyd, "CVXPY: a Python-embedded modeling language for convex
optimization", JMLR 17(83), 2016; Agrawal et al., "A rewriting system for convex
optimization problems", J. Control Decis. 5(1), 2018). One ``cvxpy.Problem`` is built per
structure (form, active coils, which bounds are finite, cone present) with every number
a ``cvxpy.Parameter``, so that the problem is disciplined parametrized (DPP) and its
canonicalisation is cached; each sample only sets parameter values. The ohmic-power
limit is a ``cvxpy.SOC`` constraint. cvxpy re-enters the solver on every call (about
1 ms per solve), so this is the reference, not the fast path. Default solver Clarabel
at gap and feasibility tolerances 1e-10.

Limits (no hangs): each solver's entry of :data:`DEFAULT_SETTINGS` bounds its solves
with the solver's own setting, under the name cvxpy passes on to it:

========  ====================================================================
CLARABEL  ``max_iter = 200``, ``time_limit = 1.0`` s
OSQP      ``max_iter = 20000``, ``time_limit = 1.0`` s
SCS       ``max_iters = 200000``, ``time_limit_secs = 1.0`` s
PIQP      ``max_iter = 250``
PROXQP    ``max_iter = 1000`` (outer iterations; cvxpy passes no other ProxQP limit)
HIGHS     ``time_limit = 1.0`` s
DAQP      ``iter_limit = 1000``
========  ====================================================================

Any other cvxpy solver runs with its own defaults. Solves that succeed on the test suite need at most 15 Clarabel and 2875 OSQP
iterations. cvxpy reports a hit limit as status ``"user_limit"`` (SCS: "optimal
inaccurate" with SCS's own status "solved (inaccurate - reached max_iters)"), which ends
FAILED, also in stage 1, with a message that names the limits in force
(``"cvxpy/CLARABEL status 'user_limit': iteration or time limit reached (max_iter =
200, time_limit = 1.0 s)"``).

Warm start: no (the interior-point solvers have none). Cones: the second-order cone.

Settings: the keywords of ``cvxpy.Problem.solve`` (``verbose``, ``warm_start``, ...) and
the names cvxpy's interface to the solver takes, read from the solver package where it
lists them (:mod:`allocator.backends._settings` has the table); any other name is a
:class:`TypeError` at construction. A wrong value of a known setting is not checked at
construction: cvxpy or the solver refuses it in the first solve, and that allocation
ends ``"solver_failed"`` with the error in its message.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..errors import BackendNotFound, SolverError
from . import _settings
from ._qp import ALMOST, FAILED, INFEASIBLE, SOLVED, Power, QpBackend, RawSolve, settings_with
from ._settings import check_settings
from ._spec import SettingsSpec

__all__ = ["DEFAULT_SETTINGS", "CvxpyBackend"]

#: Per-solver settings (cvxpy solver names) that keep answers within 1e-6 A, with each
#: solver's iteration or time limit (see the module docstring).
DEFAULT_SETTINGS: dict[str, dict[str, Any]] = {
    "CLARABEL": {
        "tol_gap_abs": 1e-10,
        "tol_gap_rel": 1e-10,
        "tol_feas": 1e-10,
        "tol_ktratio": 1e-8,
        "max_iter": 200,
        "time_limit": 1.0,
    },
    "OSQP": {
        "eps_abs": 1e-9,
        "eps_rel": 1e-9,
        "polishing": True,
        "max_iter": 20000,
        "time_limit": 1.0,
    },
    "SCS": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iters": 200000, "time_limit_secs": 1.0},
    "PIQP": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 250},
    "PROXQP": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 1000},
    "HIGHS": {"time_limit": 1.0},
    "DAQP": {"iter_limit": 1000},
}

#: The iteration and time limits among the settings, named in a hit limit's message.
LIMIT_SETTINGS = ("max_iter", "max_iters", "iter_limit", "time_limit", "time_limit_secs")


class _Model:
    """A parametrised cvxpy problem and its parameters."""

    __slots__ = ("b", "coef", "g", "hi", "lo", "problem", "root", "x")

    def __init__(
        self,
        problem: Any,
        g: Any,
        b: Any,
        lo: Any,
        hi: Any,
        root: Any,
        coef: Any,
        x: Any,
    ) -> None:
        self.problem = problem
        self.g = g
        self.b = b
        self.lo = lo
        self.hi = hi
        self.root = root
        self.coef = coef
        self.x = x


class CvxpyBackend(QpBackend):
    """Registry backend ``"cvxpy"`` or ``"cvxpy:<SOLVER>"``.

    Parameters
    ----------
    solver_name
        A cvxpy solver name (case-insensitive), default ``"CLARABEL"``.
    **settings
        Solver settings passed to ``Problem.solve``, applied over the solver's entry of
        :data:`DEFAULT_SETTINGS`.

    Raises
    ------
    TypeError
        A setting neither cvxpy nor its interface to the solver takes.
    """

    bounds = True
    cones = True
    warm_start = False
    updatable = False
    refine_wls = True
    detects_infeasibility = True
    polish_eq = True
    objectives: tuple[str, ...] = ("loss", "peak", "sparse", "thermal")
    direction = True

    @classmethod
    def settings_spec(cls, solver: str | None, settings: Mapping[str, object]) -> SettingsSpec:
        """The keywords of ``Problem.solve`` and what the interface to ``solver`` reads.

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
            Those names, for ``solver`` upper-cased (None: CLARABEL); for a solver
            without a table, cvxpy's own keywords and a probe that tries the settings.
        """
        return _settings._cvxpy_spec((solver or "CLARABEL").upper())

    def __init__(self, solver_name: str | None = None, **settings: object) -> None:
        import cvxpy as cp

        solver = (solver_name or "CLARABEL").upper()
        if solver not in cp.installed_solvers():
            raise BackendNotFound(
                f"cvxpy solver {solver!r} is not installed (found: {cp.installed_solvers()}); "
                "pip install 'coilbench[cvxpy]' or the solver's own package"
            )
        self._cp = cp
        self.solver_name = solver
        self.name = "cvxpy" if solver_name is None else f"cvxpy:{solver_name}"
        check_settings(self.name, settings, spec=self.settings_spec(solver_name, settings))
        self.settings = settings_with(DEFAULT_SETTINGS.get(solver, {}), settings)
        self._models: dict[tuple[Any, ...], _Model] = {}

    def _model(
        self, form: str, m: int, nu: int, fin_lo: Any, fin_hi: Any, pw: Power | None, gamma: float
    ) -> _Model:
        cp = self._cp
        key = (form, m, nu, gamma, fin_lo.tobytes(), fin_hi.tobytes(), pw is not None)
        model = self._models.get(key)
        if model is not None:
            return model
        u = cp.Variable(nu)
        g = cp.Parameter((m, nu))
        b = cp.Parameter(m)
        lo = hi = None
        cons = []
        if fin_lo.any():
            lo = cp.Parameter(int(fin_lo.sum()))
            cons.append(u[np.flatnonzero(fin_lo)] >= lo)
        if fin_hi.any():
            hi = cp.Parameter(int(fin_hi.sum()))
            cons.append(u[np.flatnonzero(fin_hi)] <= hi)
        coef = root = None
        if pw is not None:
            coef = cp.Parameter(nu, nonneg=True)
            root = cp.Parameter(nonneg=True)
            cons.append(cp.SOC(root, cp.multiply(coef, u)))
        if form == "E":
            cons.append(g @ u == b)
            obj = cp.sum_squares(u)
            x = u
        else:
            r = cp.Variable(m)
            cons.append(g @ u - r == b)
            obj = (
                cp.sum_squares(r) if form == "L" else cp.sum_squares(u) + gamma * cp.sum_squares(r)
            )
            x = cp.hstack([u, r])
        problem = cp.Problem(cp.Minimize(0.5 * obj), cons)
        model = _Model(problem=problem, g=g, b=b, lo=lo, hi=hi, root=root, coef=coef, x=x)
        self._models[key] = model
        return model

    def _kernel(
        self,
        form: str,
        g: FloatArray,
        b: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
        gamma: float | None,
        pw: Power | None,
    ) -> RawSolve:
        """One parametrised ``cvxpy.Problem`` per structure; each call sets its values.

        The model of form E or L is keyed with :math:`\\gamma = 0` (it has none); W's
        objective carries ``gamma``. With ``pw`` the power limit is a ``cvxpy.SOC``
        constraint. Stage 1 (L) accepts "optimal inaccurate": it only fixes the
        attainable wrench.
        """
        cp = self._cp
        m, nu = g.shape
        if form != "W" or gamma is None:
            gamma = 0.0
        fin_lo = np.isfinite(lb)
        fin_hi = np.isfinite(ub)
        model = self._model(form, m, nu, fin_lo, fin_hi, pw, gamma)
        model.g.value = g
        model.b.value = b
        if model.lo is not None:
            model.lo.value = lb[fin_lo]
        if model.hi is not None:
            model.hi.value = ub[fin_hi]
        if pw is not None:
            model.coef.value = pw.coef
            model.root.value = pw.root_max
        try:
            with warnings.catch_warnings():
                # "solution may be inaccurate" is reported through the status instead
                warnings.simplefilter("ignore", UserWarning)
                model.problem.solve(solver=self.solver_name, **self.settings)
        except cp.error.SolverError as exc:
            return RawSolve(
                None, FAILED, None, f"cvxpy/{self.solver_name}: {exc} ({self._limits(False)})"
            )
        except Exception as exc:  # a solver's own exception types
            raise SolverError(f"{self.name}: {type(exc).__name__}: {exc}") from exc
        status = model.problem.status
        stats = model.problem.solver_stats
        iters = None if stats is None or stats.num_iters is None else int(stats.num_iters)
        # a hit limit: "user_limit", or SCS's "solved (inaccurate - reached max_iters)"
        extra = None if stats is None else stats.extra_stats
        info = extra.get("info", extra) if isinstance(extra, dict) else None
        text = str(info.get("status", "")) if isinstance(info, dict) else ""
        hit = status == cp.USER_LIMIT or (status == cp.OPTIMAL_INACCURATE and "reached" in text)
        ok = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) if form == "L" else (cp.OPTIMAL,)
        if status in ok and model.x.value is not None and not hit:
            # stage 1 only fixes the attainable wrench; stage 2 must be fully solved
            return RawSolve(np.asarray(model.x.value, dtype=np.float64), SOLVED, iters, "")
        msg = f"cvxpy/{self.solver_name} status {status!r}"
        if hit or status == cp.OPTIMAL_INACCURATE:
            msg += f": {self._limits(hit)}"
        x = None if model.x.value is None else np.asarray(model.x.value, dtype=np.float64)
        if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return RawSolve(None, INFEASIBLE, iters, msg)
        if status == cp.OPTIMAL_INACCURATE and x is not None and not hit:
            return RawSolve(x, ALMOST, iters, msg)
        return RawSolve(x, FAILED, iters, msg)

    def _limits(self, hit: bool) -> str:
        """The limits in force, for the message of a solve that ran (or may have run) out."""
        named = ", ".join(
            f"{k} = {self.settings[k]}{' s' if k.startswith('time') else ''}"
            for k in LIMIT_SETTINGS
            if k in self.settings
        )
        if hit:
            return f"iteration or time limit reached ({named or 'the solver defaults'})"
        return f"limits in force: {named or 'the solver defaults'}"

    def _program(
        self,
        h: FloatArray,
        c: FloatArray,
        a_eq: FloatArray,
        b_eq: FloatArray,
        a_le: FloatArray,
        b_le: FloatArray,
        pw: Power | None,
    ) -> RawSolve:
        """One LP/QP of the objectives (:mod:`allocator.backends._objectives`), built anew.

        .. math:: \\min_x \\tfrac12 \\sum_j h_j x_j^2 + c^\\top x \\quad \\text{s.t.} \\quad
                  A_{eq} x = b_{eq},\\ A_{le} x \\le b_{le},\\
                  \\lVert c_{pw} \\circ x_{1..n} \\rVert_2 \\le \\rho
        """
        cp = self._cp
        x = cp.Variable(c.shape[0])
        obj = c @ x
        if np.any(h):
            obj = obj + 0.5 * cp.sum(cp.multiply(h, cp.square(x)))
        cons = [a_eq @ x == b_eq, a_le @ x <= b_le]
        if pw is not None:
            cons.append(
                cp.SOC(cp.Constant(pw.root_max), cp.multiply(pw.coef, x[: pw.coef.shape[0]]))
            )
        problem = cp.Problem(cp.Minimize(obj), cons)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=self.solver_name, **self.settings)
        except cp.error.SolverError as exc:
            return RawSolve(None, FAILED, None, f"cvxpy/{self.solver_name}: {exc}")
        stats = problem.solver_stats
        iters = None if stats is None or stats.num_iters is None else int(stats.num_iters)
        if problem.status == cp.OPTIMAL and x.value is not None:
            return RawSolve(np.asarray(x.value, dtype=np.float64), SOLVED, iters, "")
        msg = f"cvxpy/{self.solver_name} status {problem.status!r}"
        if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return RawSolve(None, INFEASIBLE, iters, msg)
        val = None if x.value is None else np.asarray(x.value, dtype=np.float64)
        return RawSolve(val, FAILED, iters, msg)
