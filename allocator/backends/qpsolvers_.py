"""qpsolvers backend: any QP solver that ``qpsolvers`` finds (``"qpsolvers:<solver>"``).

qpsolvers (Caron et al., https://github.com/qpsolvers/qpsolvers) puts one interface in
front of quadprog, proxqp, piqp, HiGHS, OSQP, Clarabel, SCS, DAQP, ... Every call goes
through ``qpsolvers.solve_problem``, which converts the data and builds the solver from
scratch: no persistent object and no warm start. That costs about 0.5 ms per solve for
OSQP or Clarabel (their native backends cost 30-50 µs) but makes every solver
comparable on the same problems. qpsolvers cannot tell infeasibility from failure
(``found`` is False for both), so a not-found equality QP runs the two priority stages,
and the status follows from their results.

Per-solver default settings keep every answer within 1e-6 A of the reference (e.g.
proxqp at ``eps_abs = 1e-3`` reports "solved" 0.058 A off on ``peak_limit_short``).
quadprog needs a positive-definite Hessian, so its stage 1 is solved by proximal-point
iterations. Warm start: no. Cones: no.
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import Any

import numpy as np

from .._validate import FloatArray
from ..errors import BackendNotFound, SolverError
from ._qp import FAILED, INFEASIBLE, SOLVED, Power, QpBackend, RawSolve, settings_with

__all__ = ["DEFAULT_SETTINGS", "EXACT_SOLVERS", "QpsolversBackend"]

#: Per-solver settings that keep every answer within 1e-6 A of the reference.
DEFAULT_SETTINGS: dict[str, dict[str, Any]] = {
    "osqp": {
        "eps_abs": 1e-7,
        "eps_rel": 1e-7,
        "polishing": True,
        "polish_refine_iter": 10,
        "max_iter": 20000,
        "verbose": False,
    },
    "clarabel": {
        "tol_gap_abs": 1e-10,
        "tol_gap_rel": 1e-10,
        "tol_feas": 1e-10,
        "tol_ktratio": 1e-8,
        "verbose": False,
    },
    "proxqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 100_000},
    "piqp": {"eps_abs": 1e-11, "eps_rel": 1e-11},
    "scs": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iters": 200000, "verbose": False},
    "highs": {
        "output_flag": False,
        "primal_feasibility_tolerance": 1e-10,
        "dual_feasibility_tolerance": 1e-10,
    },
    "daqp": {"primal_tol": 1e-10},
}

#: Active-set solvers: exact answers, no WLS polish needed.
EXACT_SOLVERS = frozenset({"quadprog", "daqp", "qpoases"})

#: Solvers that need a strictly positive-definite Hessian.
PD_SOLVERS = frozenset({"quadprog"})


_HIGHS_QUIET = False


def _quiet_highs_banner() -> None:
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
    """

    cones = False
    detects_infeasibility = False

    def __init__(self, solver_name: str | None = None, **settings: Any) -> None:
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
        self.refine_wls = solver_name not in EXACT_SOLVERS
        self.polish_eq = solver_name not in EXACT_SOLVERS
        self.settings = settings_with(DEFAULT_SETTINGS.get(solver_name, {}), settings)
        if solver_name == "highs":
            _quiet_highs_banner()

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
        return RawSolve(None, INFEASIBLE, iters, f"{self.solver_name}: no solution found")

    def _eq(
        self, g: FloatArray, b: FloatArray, lb: FloatArray, ub: FloatArray, pw: Power | None
    ) -> RawSolve:
        nu = g.shape[1]
        return self._call(np.ones(nu), np.zeros(nu), g, b, lb, ub)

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

    def _ls(
        self, sg: FloatArray, sw: FloatArray, lb: FloatArray, ub: FloatArray, pw: Power | None
    ) -> RawSolve:
        if self.solver_name not in PD_SOLVERS:
            return self._lifted(sg, sw, lb, ub, 0.0, 1.0)
        # proximal point: min |r|² + eps |u - u_k|², converging to an exact stage 1;
        # only the wrench G u of a minimiser matters (stage 2 fixes the rest)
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

    def _wls(
        self,
        sg: FloatArray,
        sw: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
        gamma: float,
        pw: Power | None,
    ) -> RawSolve:
        return self._lifted(sg, sw, lb, ub, 1.0, gamma)
