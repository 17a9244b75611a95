"""qpsolvers backend: any QP solver that ``qpsolvers`` finds (``"qpsolvers:<solver>"``).

qpsolvers (Caron et al., https://github.com/qpsolvers/qpsolvers) puts one interface in
front of quadprog, proxqp, piqp, HiGHS, OSQP, Clarabel, SCS, DAQP, ... Every call goes
through ``qpsolvers.solve_problem``, which converts the data and builds the solver from
scratch: no persistent object and no warm start. That costs about 0.5 ms per solve for
OSQP or Clarabel (their native backends cost 30-50 µs) but makes every solver
comparable on the same problems. qpsolvers cannot tell infeasibility from failure
(``found`` is False for both): a not-found solve whose solver status shows a hit limit
(see "Limits" below) is a failure, any other one counts as infeasible, so that a
not-found equality QP runs the two priority stages, and the status follows from their
results.

Per-solver default settings keep every answer within 1e-6 A of the reference (e.g.
proxqp at ``eps_abs = 1e-3`` reports "solved" 0.058 A off on ``peak_limit_short``).
quadprog needs a positive-definite Hessian, so its stage 1 is solved by proximal-point
iterations. Warm start: no. Cones: no.

Limits (no hangs)
-----------------
Every solver call is bounded by the solver's own time or iteration limit, set in
:data:`DEFAULT_SETTINGS` under the solver's own setting name (a user's setting of the
same name overrides it):

========  ==================================  ==============================================
solver    default limit                       reported as
========  ==================================  ==============================================
highs     ``time_limit = 1.0`` [s]            no model status through qpsolvers: a
                                              not-found solve whose run time reached
                                              ``time_limit``
osqp      ``max_iter = 20000``,               status "maximum iterations reached" /
          ``time_limit = 1.0`` [s]            "run time limit reached" / "solved
                                              inaccurate"
clarabel  ``max_iter = 200``,                 ``MaxIterations`` / ``MaxTime``
          ``time_limit = 1.0`` [s]
scs       ``max_iters = 200000``,             "solved (inaccurate - reached max_iters /
          ``time_limit_secs = 1.0`` [s]       time_limit_secs)"
proxqp    ``max_iter = 1000`` (outer          ``PROXQP_MAX_ITER_REACHED``
          iterations)
piqp      ``max_iter = 250``                  ``PIQP_MAX_ITER_REACHED``
daqp      ``iter_limit = 1000``               not reported by qpsolvers (reads as "no
                                              solution found")
quadprog  none                                (Goldfarb-Idnani dual active set: finite
                                              termination, at most 15 iterations on the
                                              test suite)
========  ==================================  ==============================================

On the test suite the solves that succeed need at most 14325 OSQP, 26 PIQP and 39
ProxQP (outer) iterations and 48 ms (SCS); a solve that cannot converge (NaN data, a
degenerate stage 1 on which HiGHS's QP solver otherwise never stops) ends within about
a second. A solve that runs out of its limit gives a FAILED kernel result whose message
names the limit (e.g. ``"highs: time limit reached (time_limit = 1.0 s)"``), and the
allocation ends ``"solver_failed"`` unless the active-set polish proves the point it
returned optimal. ProxQP has no time limit, and its ``max_iter`` counts outer
(proximal) iterations, each of up to ``max_iter_in = 1500`` inner ones that qpsolvers'
ProxQP interface cannot set: an outer iteration costs one inner iteration (10-15 µs
here) when all goes well, up to 1500 on badly scaled data. ``max_iter = 1000`` stops a
non-converging solve within about 15 ms in the first case and within seconds in the
worst (2.6 s measured on unscaled Γ×1e-6, u ≥ -2, w×1e12, given to the kernel
directly); the allocator hands the kernels data normalised by
:mod:`allocator.backends._scale`, on which ProxQP needs at most 39.

proxqp and infinite bounds: qpsolvers hands a box :math:`\\ell \\le x \\le \\upsilon` to
ProxQP as :math:`n` inequality rows :math:`\\ell \\le I x \\le \\upsilon`, ±inf included (the
free slack variables of the lifted forms always have them). ProxQP keeps such rows
(clamped to ±1.3e154), and with a badly scaled :math:`\\Gamma` (e.g. ×1e-6) its inner
semi-smooth Newton loop then runs to ``max_iter_in`` on every outer iteration
(270000 inner iterations per 1000 outer, seconds, where the same problem without them
is solved in 6) or stops "solved" at a wrong point. For proxqp the bounds are therefore
passed only where finite, as rows of :math:`G x \\le h` (qpsolvers' own inequality form)
with no box; a box that is finite everywhere is passed as is.

Settings
--------
Each solver accepts ``initvals`` and ``verbose`` (consumed by qpsolvers) and the names
its qpsolvers wrapper consumes or passes on to the solver, read from the solver package
(:mod:`allocator.backends._settings` has the table: e.g. every HiGHS option for highs,
the keyword parameters of ``proxsuite.proxqp.dense.solve`` for proxqp, nothing more for
quadprog). Any other name is a :class:`TypeError` at construction; for a solver that
lists no settings, a 1-variable QP is solved at construction with them, and an error
naming one becomes that TypeError. A wrong value of a known setting is not checked at
construction: the solver refuses it in the first solve (qpsolvers passes its error on,
and the allocation ends ``"solver_failed"`` with it in the message), except HiGHS,
which ignores an option value it refuses (``setOptionValue`` returns an error status
that qpsolvers does not read).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..errors import BackendNotFound, SolverError
from . import _settings
from ._qp import FAILED, INFEASIBLE, SOLVED, Power, QpBackend, RawSolve, settings_with
from ._settings import check_settings, quiet_highs_banner
from ._spec import SettingsSpec

__all__ = ["DEFAULT_SETTINGS", "EXACT_SOLVERS", "QpsolversBackend"]

#: Per-solver settings that keep every answer within 1e-6 A of the reference, with each
#: solver's time or iteration limit (see "Limits" above).
DEFAULT_SETTINGS: dict[str, dict[str, Any]] = {
    "osqp": {
        "eps_abs": 1e-7,
        "eps_rel": 1e-7,
        "polishing": True,
        "polish_refine_iter": 10,
        "max_iter": 20000,
        "time_limit": 1.0,
        "verbose": False,
    },
    "clarabel": {
        "tol_gap_abs": 1e-10,
        "tol_gap_rel": 1e-10,
        "tol_feas": 1e-10,
        "tol_ktratio": 1e-8,
        "max_iter": 200,
        "time_limit": 1.0,
        "verbose": False,
    },
    "proxqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 1000},
    "piqp": {"eps_abs": 1e-11, "eps_rel": 1e-11, "max_iter": 250},
    "scs": {
        "eps_abs": 1e-10,
        "eps_rel": 1e-10,
        "max_iters": 200000,
        "time_limit_secs": 1.0,
        "verbose": False,
    },
    "highs": {
        "output_flag": False,
        "primal_feasibility_tolerance": 1e-10,
        "dual_feasibility_tolerance": 1e-10,
        "time_limit": 1.0,
    },
    "daqp": {"primal_tol": 1e-10, "iter_limit": 1000},
}

#: Solvers given only their finite bounds, as rows of ``G x <= h`` (see "Limits" above).
FINITE_ROW_SOLVERS = frozenset({"proxqp"})

#: Active-set solvers: exact answers, no WLS polish needed.
EXACT_SOLVERS = frozenset({"quadprog", "daqp", "qpoases"})

#: Solvers that need a strictly positive-definite Hessian.
PD_SOLVERS = frozenset({"quadprog"})


def _iterations(extras: Any) -> int | None:
    if not isinstance(extras, dict):
        return None
    for key in ("iter", "iterations"):
        if key in extras:
            val = np.asarray(extras[key]).ravel()
            return int(val[0]) if val.size else None
    info = extras.get("info")
    for attr in ("iter", "iterations", "iter_ext"):
        if info is not None and hasattr(info, attr):
            return int(getattr(info, attr))
    return None


def _status_name(status: Any) -> str:
    """``QPSolverOutput.PROXQP_MAX_ITER_REACHED`` -> ``PROXQP_MAX_ITER_REACHED``."""
    return str(getattr(status, "name", status)).rsplit(".", 1)[-1]


def _limit_hit(solver: str, sol: Any, settings: dict[str, Any]) -> str | None:
    """The limit a not-found solve ran out of, as a message naming it, else None.

    Read from the status qpsolvers passes on in ``sol.extras``; HiGHS passes none, so a
    HiGHS solve counts as timed out when its run time reached ``time_limit``.
    """
    extras = sol.extras if isinstance(sol.extras, dict) else {}

    def limit(name: str, what: str, unit: str = "") -> str:
        return f"{solver}: {what} reached ({name} = {settings.get(name, 'default')}{unit})"

    if solver == "highs":
        tl = settings.get("time_limit")
        run = getattr(sol, "solve_time", None)
        if tl is not None and run is not None and float(run) >= 0.999 * float(tl):
            return limit("time_limit", "time limit", " s")
        return None
    if solver == "clarabel":
        name = _status_name(extras.get("status"))
        if name == "MaxIterations":
            return limit("max_iter", "iteration limit")
        if name == "MaxTime":
            return limit("time_limit", "time limit", " s")
        return None
    if solver == "scs":
        text = str(extras.get("status", ""))
        if "max_iters" in text:
            return limit("max_iters", "iteration limit") + f": {text}"
        if "time_limit" in text:
            return limit("time_limit_secs", "time limit", " s") + f": {text}"
        return None
    info = extras.get("info")
    if info is None:
        return None
    if solver == "osqp":
        text = str(getattr(info, "status", ""))
        if "iterations" in text:
            return limit("max_iter", "iteration limit") + f": {text}"
        if "time limit" in text:
            return limit("time_limit", "time limit", " s") + f": {text}"
        if "inaccurate" in text and "infeasible" not in text:
            # OSQP ends "solved inaccurate" when a limit stops it short of the tolerance
            return (
                f"{solver}: {text} (max_iter = {settings.get('max_iter', 'default')}, "
                f"time_limit = {settings.get('time_limit', 'default')} s)"
            )
        return None
    if "MAX_ITER" in _status_name(getattr(info, "status", "")):
        return limit("max_iter", "iteration limit")
    return None


class QpsolversBackend(QpBackend):
    """Registry backend ``"qpsolvers:<solver>"``.

    Parameters
    ----------
    solver_name
        A name in ``qpsolvers.available_solvers`` (required; the registry passes the
        part after ``"qpsolvers:"``).
    **settings
        Solver settings, applied over the solver's entry of :data:`DEFAULT_SETTINGS`
        and passed through unchanged.

    Raises
    ------
    TypeError
        A setting the solver (or qpsolvers) does not take (see "Settings" above).

    Notes
    -----
    The capabilities below are the class's; an exact active-set solver
    (:data:`EXACT_SOLVERS`) sets ``refine_wls`` and ``polish_eq`` off on its instance
    (:meth:`solver_capabilities`).
    """

    bounds = True
    cones = False
    warm_start = False
    updatable = False
    refine_wls = True
    detects_infeasibility = False
    polish_eq = True

    @staticmethod
    def solver_capabilities(solver_name: str) -> dict[str, bool]:
        """The capabilities that ``solver_name`` sets differently from the class's.

        Parameters
        ----------
        solver_name : str
            The qpsolvers solver, e.g. ``"quadprog"``.

        Returns
        -------
        dict of str to bool
            Capability name to value.
        """
        if solver_name in EXACT_SOLVERS:
            return {"refine_wls": False, "polish_eq": False}
        return {}

    @classmethod
    def registry_names(cls) -> list[str]:
        """``"qpsolvers:<solver>"`` for every solver qpsolvers finds (imports qpsolvers).

        Returns
        -------
        list[str]
            Those names, sorted by solver.
        """
        import qpsolvers

        return [f"qpsolvers:{s}" for s in sorted(qpsolvers.available_solvers)]

    @classmethod
    def settings_spec(cls, solver: str | None, settings: Mapping[str, object]) -> SettingsSpec:
        """What ``qpsolvers.solve_problem`` and the wrapper of ``solver`` consume.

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
            qpsolvers' own keywords and the names of ``solver``'s table; for a solver
            without a table, a probe that tries the settings.
        """
        return _settings._qpsolvers_spec(solver or "", settings)

    def __init__(self, solver_name: str | None = None, **settings: object) -> None:
        import qpsolvers

        if solver_name is None:
            raise BackendNotFound(
                "backend 'qpsolvers' needs a solver: 'qpsolvers:<solver>' with <solver> one "
                f"of {sorted(qpsolvers.available_solvers)}"
            )
        if solver_name not in qpsolvers.available_solvers:
            raise BackendNotFound(
                f"qpsolvers solver {solver_name!r} is not available (found: "
                f"{sorted(qpsolvers.available_solvers)}); pip install 'coilbench[qpsolvers]' "
                f"or the solver's own package"
            )
        self._qps = qpsolvers
        self.solver_name = solver_name
        self.name = f"qpsolvers:{solver_name}"
        for cap, value in self.solver_capabilities(solver_name).items():
            setattr(self, cap, value)
        if solver_name == "highs":
            quiet_highs_banner()
        check_settings(self.name, settings, spec=self.settings_spec(solver_name, settings))
        self.settings = settings_with(DEFAULT_SETTINGS.get(solver_name, {}), settings)

    def _call(
        self,
        hdiag: FloatArray,
        q: FloatArray,
        a: FloatArray,
        b: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
    ) -> RawSolve:
        qps = self._qps
        if self.solver_name in FINITE_ROW_SOLVERS and not (
            np.isfinite(lb).all() and np.isfinite(ub).all()
        ):
            # only the finite bounds, as rows of G x <= h (see "Limits" above)
            fin_lo = np.isfinite(lb)
            fin_hi = np.isfinite(ub)
            eye = np.eye(lb.shape[0])
            gmat = np.vstack((eye[fin_hi], -eye[fin_lo]))
            h = np.concatenate((ub[fin_hi], -lb[fin_lo]))
            prob = (
                qps.Problem(np.diag(hdiag), q, gmat, h, a, b)
                if h.shape[0]
                else qps.Problem(np.diag(hdiag), q, None, None, a, b)
            )
        else:
            prob = qps.Problem(np.diag(hdiag), q, None, None, a, b, lb, ub)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sol = qps.solve_problem(prob, solver=self.solver_name, **self.settings)
        except Exception as exc:  # solvers raise their own error types
            raise SolverError(f"{self.name}: {type(exc).__name__}: {exc}") from exc
        iters = _iterations(sol.extras)
        if sol.found and sol.x is not None:
            return RawSolve(np.asarray(sol.x, dtype=np.float64), SOLVED, iters, "")
        hit = _limit_hit(self.solver_name, sol, self.settings)
        if hit is not None:
            x = None if sol.x is None else np.asarray(sol.x, dtype=np.float64)
            if x is not None and (x.shape != q.shape or not np.isfinite(x).all()):
                x = None
            return RawSolve(x, FAILED, iters, hit)
        return RawSolve(None, INFEASIBLE, iters, f"{self.solver_name}: no solution found")

    def _lifted(
        self,
        sg: FloatArray,
        sw: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
        hu: float,
        hr: float,
        center: FloatArray | None = None,
    ) -> RawSolve:
        m, nu = sg.shape
        a = np.hstack((sg, -np.eye(m)))
        big = np.full(m, np.inf)
        hdiag = np.concatenate((np.full(nu, hu), np.full(m, hr)))
        q = np.zeros(nu + m)
        if center is not None:
            q[:nu] = -hu * center
        return self._call(hdiag, q, a, sw, np.concatenate((lb, -big)), np.concatenate((ub, big)))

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
        """One ``qpsolvers.solve_problem`` call (quadprog's stage 1: several), from scratch.

        Form E: :math:`P = I`; the lifted forms: :math:`P = \\mathrm{diag}(h_u I, h_r I)`
        over :math:`(u, r)` with :math:`(h_u, h_r) = (0, 1)` (L) or :math:`(1, \\gamma)`
        (W) and the slack free. A solver of :data:`PD_SOLVERS` solves L by proximal-point
        iterations instead (its Hessian must be positive definite). ``pw`` is never given.
        """
        if form == "E":
            nu = g.shape[1]
            return self._call(np.ones(nu), np.zeros(nu), g, b, lb, ub)
        if form == "W":
            assert gamma is not None
            return self._lifted(g, b, lb, ub, 1.0, gamma)
        if self.solver_name not in PD_SOLVERS:
            return self._lifted(g, b, lb, ub, 0.0, 1.0)
        return self._proximal_stage1(g, b, lb, ub)

    def _proximal_stage1(
        self, sg: FloatArray, sw: FloatArray, lb: FloatArray, ub: FloatArray
    ) -> RawSolve:
        """Form L as min ‖r‖² + ε‖u − u_k‖², iterated: converges to an exact stage 1.

        Only the wrench :math:`G u` of a minimiser matters (stage 2 fixes the rest).
        """
        eps = 1e-9 * max(1.0, float(np.max(np.abs(sg))) ** 2)
        nu = sg.shape[1]
        u = np.clip(np.zeros(nu), lb, ub)
        z = sg @ u
        total = 0
        for _ in range(200):
            raw = self._lifted(sg, sw, lb, ub, eps, 1.0, center=u)
            if raw.state != SOLVED or raw.x is None:
                return raw
            total += raw.iterations or 0
            u = raw.x[:nu]
            z_new = sg @ u
            step = float(np.max(np.abs(z_new - z)))
            z = z_new
            if step <= 1e-12 * max(1.0, float(np.max(np.abs(sw)))):
                return RawSolve(raw.x, SOLVED, total, "")
        return RawSolve(
            None, FAILED, total, f"{self.solver_name}: proximal stage 1 did not converge"
        )
