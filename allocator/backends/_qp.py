"""Scaled, lifted QP forms and the priority driver shared by the QP backends (internal).

Scaled variables
----------------
Coils with :math:`d_k = 0` are removed (their current is 0); the others are solved in
:math:`u = D^{-1/2} i`, so the loss :math:`i^\\top D^{-1} i = u^\\top u` has an identity
Hessian however close a weight is to 0 at a switch:

.. math::

    G = \\Gamma_{:,A} D_A^{1/2},\\qquad
    \\ell = D_A^{-1/2} i_{lo,A},\\qquad \\upsilon = D_A^{-1/2} i_{hi,A},\\qquad
    \\sum_k R_k i_k^2 = \\lVert \\mathrm{diag}(\\sqrt{R_A d_A})\\, u \\rVert^2 .

The three forms every backend solves (all Hessians diagonal):

* **E** (equality QP, also stage 2): :math:`\\min \\tfrac12 u^\\top u` s.t.
  :math:`G u = b`, :math:`\\ell \\le u \\le \\upsilon`.
* **L** (stage 1, lifted least squares): :math:`\\min_{u,r} \\tfrac12 r^\\top r` s.t.
  :math:`S G u - r = S w`, :math:`\\ell \\le u \\le \\upsilon`.
* **W** (lifted WLS): :math:`\\min_{u,s} \\tfrac12 (u^\\top u + \\gamma s^\\top s)` s.t.
  :math:`S G u - s = S w`, :math:`\\ell \\le u \\le \\upsilon`.

The lifted forms keep the Hessian diagonal; the dense WLS Hessian
:math:`2(\\gamma G^\\top S^2 G + I)` with :math:`\\gamma = 10^6` is so ill-conditioned that
interior-point and ADMM solvers report success while 0.1-0.2 A off.

Priority driver
---------------
``mode="priority"``: solve E with :math:`b = w`; only when it is infeasible solve L
(stage 1: :math:`u_1`, projected onto the box so that its wrench is reachable), then E
again with :math:`b = G u_1` (stage 2: least loss among the minimisers of the wrench
error, which all share the same :math:`G u`). ``mode="wls"``: solve W. The active-set
polish that makes tolerance-based answers exact, and the cheap per-sample checks, live
in :mod:`allocator.backends._polish`.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import numpy as np

from .._validate import FloatArray
from ..errors import UnsupportedLimit
from ..problem import AllocationProblem
from ..result import AllocationResult, Status
from ._polish import (
    Power,
    check_sample_values,
    into_ball,
    polish_near,
    refine_ball_eq,
    refine_ball_ls,
    refine_eq,
    refine_ls,
    refine_wls,
)

__all__ = [
    "ALMOST",
    "FAILED",
    "INFEASIBLE",
    "SOLVED",
    "WRENCH_TOL",
    "Power",
    "QpBackend",
    "RawSolve",
    "check_sample_values",
    "refine_eq",
    "refine_ls",
    "refine_wls",
]

#: The demand counts as met when ‖Γi − w‖∞ ≤ WRENCH_TOL·max(1, ‖w‖∞) (decides
#: ``"optimal"`` against ``"wrench_limited"`` after a fallback or a WLS solve).
WRENCH_TOL = 1e-7

SOLVED, INFEASIBLE, FAILED, ALMOST = 0, 1, 2, 3


class RawSolve(NamedTuple):
    """What a kernel returns: solution, state, iterations, message.

    ``state`` is SOLVED, INFEASIBLE (proven, or for qpsolvers "no solution found"),
    FAILED (iteration/time limits, numerical trouble) or ALMOST (a reduced-accuracy
    "almost solved"), each with the solver's own status in ``message``.
    """

    x: FloatArray | None
    state: int
    iterations: int | None
    message: str


class QpBackend:
    """Base of the QP backends: scaling, priority driver, result.

    Subclasses implement the kernels :meth:`_eq`, :meth:`_ls` and :meth:`_wls` on
    scaled data and set :attr:`name`, :attr:`cones`.
    """

    name: str = "qp"
    #: True when the backend takes the ohmic-power second-order cone.
    cones: bool = False
    #: True for tolerance-based solvers, whose WLS answers get the active-set polish
    #: of :func:`refine_wls` (exact active-set solvers need none).
    refine_wls: bool = True
    #: True when INFEASIBLE really means "proven infeasible" (not "no solution found").
    detects_infeasibility: bool = True
    #: True for interior-point-like solvers: an answer of form E with a coil *near* (not
    #: at) a bound gets the active-set polish of :func:`refine_eq` through
    #: :func:`~allocator.backends._polish.polish_near` (an interior point is accurate to
    #: about the square root of its gap there: 7e-6 A at gap 1e-10 on ``fast_move``).
    polish_eq: bool = False

    @staticmethod
    def _ball_binds(
        sg: FloatArray, sw: FloatArray, lb: FloatArray, ub: FloatArray, u1: FloatArray
    ) -> bool:
        """True when dropping the power cone lowers stage 1's least wrench error.

        The box-only least squares is solved exactly (scipy's BVLS), so the test does not
        depend on the solver's tolerance.
        """
        from scipy.optimize import lsq_linear

        free = lsq_linear(sg, sw, bounds=(lb, ub), method="bvls")
        r_free = float(np.linalg.norm(sg @ free.x - sw))
        r_ball = float(np.linalg.norm(sg @ u1 - sw))
        return r_ball > r_free + 1e-9 * max(1.0, float(np.linalg.norm(sw)))

    # ---- kernels (scaled data; override) -------------------------------------------------
    def _eq(
        self, g: FloatArray, b: FloatArray, lb: FloatArray, ub: FloatArray, pw: Power | None
    ) -> RawSolve:
        raise NotImplementedError

    def _ls(
        self, sg: FloatArray, sw: FloatArray, lb: FloatArray, ub: FloatArray, pw: Power | None
    ) -> RawSolve:
        raise NotImplementedError

    def _wls(
        self,
        sg: FloatArray,
        sw: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
        gamma: float,
        pw: Power | None,
    ) -> RawSolve:
        raise NotImplementedError

    def solve_sample(
        self,
        gam: FloatArray,
        w: FloatArray,
        d: FloatArray,
        lo: FloatArray | None,
        hi: FloatArray | None,
        check: bool = True,
    ) -> tuple[FloatArray, int | None] | None:
        """Optional per-sample entry of :meth:`allocator.Allocator.solve_arrays`.

        For ``mode="priority"``, :math:`S = I`, no power limit and float64 arrays (a
        bound ``None`` is unbounded): the currents and iterations when the equality QP
        is solved (status ``"optimal"``) with every value check of ``check`` done, else
        ``None``, and the generic :meth:`solve_core` runs (and validates). Backends
        without a leaner path than :meth:`solve_core` do not override this.
        """
        return None

    # ---- public ----------------------------------------------------------------------
    def solve(
        self, problem: AllocationProblem, *, mode: str = "priority", gamma: float = 1e6
    ) -> AllocationResult:
        """Solve ``problem`` (``mode`` ``"priority"`` or ``"wls"``)."""
        t0 = time.perf_counter()
        lim = problem.limits
        if lim is not None and lim.max_power is not None:
            if not self.cones:
                raise UnsupportedLimit(
                    f"limits.max_power: backend {self.name!r} cannot take the ohmic-power "
                    "cone Σ R_k i_k² ≤ P_max; use 'clarabel' or 'cvxpy'"
                )
            r = np.broadcast_to(np.asarray(lim.resistance, dtype=np.float64), problem.weights.shape)
            power: tuple[FloatArray, float] | None = (r, float(lim.max_power))
        else:
            power = None
        i, status, iters, msg, stages = self.solve_core(
            problem.effectiveness,
            problem.wrench,
            problem.weights,
            problem.lower,
            problem.upper,
            problem.priority_weights,
            power,
            mode,
            gamma,
        )
        res = AllocationResult(
            problem,
            i,
            status,
            self.name,
            solve_time_s=time.perf_counter() - t0,
            iterations=iters,
            message=msg,
        )
        if stages != 1:
            res.extras["stages"] = stages
        return res

    def solve_core(
        self,
        gam: FloatArray,
        w: FloatArray,
        d: FloatArray,
        lo: FloatArray,
        hi: FloatArray,
        s: FloatArray | None,
        power: tuple[FloatArray, float] | None,
        mode: str,
        gamma: float,
        *,
        check: bool = False,
    ) -> tuple[FloatArray, Status, int | None, str, int]:
        """Scale, drive the kernels and unscale: the per-sample path.

        Returns currents (n,), status, iterations, message and the number of QPs.
        ``s`` ``None`` means :math:`S = I`. ``check`` runs
        :func:`check_sample_values` first.
        """
        if check:
            check_sample_values(gam, w, d, lo, hi)
        n = d.shape[0]
        if np.count_nonzero(d) == n:
            on = None
            sq = np.sqrt(d)
            g = gam * sq
            lb = lo / sq
            ub = hi / sq
        else:
            on = d.nonzero()[0]
            sq = np.sqrt(d[on])
            g = gam[:, on] * sq
            lb = lo[on] / sq
            ub = hi[on] / sq
        pw = None
        if power is not None:
            rr = power[0] if on is None else power[0][on]
            pw = Power(np.sqrt(rr) * sq, float(np.sqrt(power[1])))
        u, status, iters, msg, stages = self._drive(g, w, s, lb, ub, pw, mode, gamma)
        if on is None:
            i = u * sq
        else:
            i = np.zeros(n)
            i[on] = u * sq
        return i, status, iters, msg, stages

    # ---- driver ----------------------------------------------------------------------
    def _drive(
        self,
        g: FloatArray,
        w: FloatArray,
        s: FloatArray | None,
        lb: FloatArray,
        ub: FloatArray,
        pw: Power | None,
        mode: str,
        gamma: float,
    ) -> tuple[FloatArray, Status, int | None, str, int]:
        nu = g.shape[1]
        if mode == "wls":
            tol = WRENCH_TOL * max(1.0, float(np.max(np.abs(w))))
            sg, sw = (g, w) if s is None else (g * s[:, None], s * w)
            raw = _finite(self._wls(sg, sw, lb, ub, gamma, pw))
            if raw.state in (FAILED, ALMOST) and raw.x is not None and pw is None:
                # a solver limit: the answer is still accepted if the active-set polish
                # proves it optimal (KKT checked)
                ur = refine_wls(sg, sw, lb, ub, gamma, np.clip(raw.x[:nu], lb, ub))
                if ur is not None:
                    met = float(np.max(np.abs(g @ ur - w))) <= tol
                    msg = f"{raw.message}; active-set polish accepted (KKT verified)"
                    return ur, ("optimal" if met else "wrench_limited"), raw.iterations, msg, 1
            if raw.state != SOLVED or raw.x is None:
                return _failed(raw, nu, "WLS")
            u = raw.x[:nu]
            msg = raw.message
            if self.refine_wls and pw is None:
                ur = refine_wls(sg, sw, lb, ub, gamma, u)
                if ur is not None:
                    u = ur
                else:
                    msg = (msg + "; " if msg else "") + "active-set polish rejected"
            met = float(np.max(np.abs(g @ u - w))) <= tol
            return u, ("optimal" if met else "wrench_limited"), raw.iterations, msg, 1
        raw = _finite(self._eq(g, w, lb, ub, pw))
        if raw.state == SOLVED and raw.x is not None:
            u = raw.x
            if self.polish_eq and pw is None:
                u = polish_near(g, w, lb, ub, u)
            elif pw is not None:
                # an interior point on the cone is accurate to about 1e-6 A here; the
                # exact minimiser on its face, where the KKT check accepts it
                ur = refine_ball_eq(g, w, lb, ub, pw, np.clip(u[:nu], lb, ub))
                if ur is not None:
                    u = ur
            return u, "optimal", raw.iterations, raw.message, 1
        if raw.state in (FAILED, ALMOST):
            if raw.x is not None and pw is None:
                ur = refine_eq(g, w, lb, ub, np.clip(raw.x[:nu], lb, ub))
                if ur is not None:
                    msg = f"{raw.message}; active-set polish accepted (KKT verified)"
                    return ur, "optimal", raw.iterations, msg, 1
            if raw.x is not None and pw is not None:
                ur = refine_ball_eq(g, w, lb, ub, pw, np.clip(raw.x[:nu], lb, ub))
                if ur is not None:
                    msg = f"{raw.message}; cone polish accepted (KKT verified)"
                    return ur, "optimal", raw.iterations, msg, 1
            return _failed(raw, nu, "equality QP")
        # the equality QP is infeasible: exact priority in two stages
        tol = WRENCH_TOL * max(1.0, float(np.max(np.abs(w))))
        sg, sw = (g, w) if s is None else (g * s[:, None], s * w)
        raw1 = _finite(self._ls(sg, sw, lb, ub, pw))
        if raw1.state != SOLVED or raw1.x is None:
            return _failed(raw1, nu, "stage 1 (least wrench error)")
        u1 = np.clip(raw1.x[:nu], lb, ub)
        if pw is None:
            # only the wrench of stage 1 matters: make it exact on its active face
            ur1 = refine_ls(sg, sw, lb, ub, u1)
            if ur1 is not None:
                u1 = ur1
        if pw is not None:
            p1 = float(np.linalg.norm(pw.coef * u1))
            if p1 > pw.root_max:
                u1 = u1 * (pw.root_max / p1)
            ub1 = refine_ball_ls(sg, sw, lb, ub, pw, u1)
            if ub1 is not None:
                # the cone binds: the stage-1 minimiser is unique (two would put their
                # midpoint strictly inside the ball with the same error), so it is also
                # the stage-2 answer; no second solve
                met = float(np.max(np.abs(g @ ub1 - w))) <= tol
                iters = _add(raw.iterations, raw1.iterations)
                msg1 = "the power limit binds: stage 1's unique minimiser (trust-region polish)"
                return ub1, ("optimal" if met else "wrench_limited"), iters, msg1, 3
        z = g @ u1
        raw2 = _finite(self._eq(g, z, lb, ub, pw))
        if raw2.state == SOLVED and raw2.x is not None:
            u = raw2.x
            if self.polish_eq and pw is None:
                u = polish_near(g, z, lb, ub, u)
            msg2 = raw2.message
        elif (
            raw2.state == ALMOST
            and raw2.x is not None
            and (near := into_ball(raw2.x, lb, ub, pw)) is not None
        ):
            # with the cone active the stage-2 feasible set is (nearly) one point; the
            # answer, pulled onto the ball where it is 1e-7 outside, is within all limits
            u = near
            msg2 = f"stage 2: {raw2.message}, accepted: feasible set is nearly one point"
        else:
            # nearly a single feasible point: polish on the active set of stage 1
            ur = None
            if pw is None:
                for cand in (raw2.x, u1):
                    if cand is not None and np.all(np.isfinite(cand)):
                        ur = refine_eq(g, z, lb, ub, np.asarray(cand[:nu]))
                        if ur is not None:
                            break
            if ur is None and pw is not None and self._ball_binds(sg, sw, lb, ub, u1):
                # The power limit binds at the stage-1 optimum (dropping it lowers the
                # wrench error), so the stage-1 minimiser is unique: two minimisers would
                # put their midpoint strictly inside the ball with the same error, and the
                # limit would not bind. Stage 2's feasible set is that single point.
                ur = u1
                msg2 = (
                    f"stage 2: {raw2.message}; the power limit binds at the stage-1 optimum, "
                    "whose minimiser is then unique: returned it"
                )
            if ur is None and raw2.state == INFEASIBLE and self.detects_infeasibility:
                # the solver finds {G u = G u1, box} empty although u1 lies in it: the
                # set is numerically a single point, so u1 is the stage-2 answer
                ur = u1
                msg2 = (
                    f"stage 2: {raw2.message} on a set that contains the stage-1 point; "
                    "returned it (stage-2 feasible set numerically one point)"
                )
            if ur is None:
                # stage 1's point respects every limit and minimises the wrench error;
                # its loss is not minimal, so the status stays "solver_failed"
                return (
                    u1,
                    "solver_failed",
                    _add(_add(raw.iterations, raw1.iterations), raw2.iterations),
                    f"stage 2 (least loss): {raw2.message}; returned the stage-1 currents "
                    "(within the limits, least wrench error, loss not minimised)",
                    3,
                )
            elif ur is not u1:
                msg2 = f"stage 2: {raw2.message}; active-set polish accepted"
            u = ur
        met = float(np.max(np.abs(g @ u - w))) <= tol
        iters = _add(_add(raw.iterations, raw1.iterations), raw2.iterations)
        return u, ("optimal" if met else "wrench_limited"), iters, msg2, 3


def _finite(raw: RawSolve) -> RawSolve:
    """A "solved" answer with NaN or inf in it is a failure."""
    if raw.state == SOLVED and raw.x is not None and not np.isfinite(raw.x).all():
        return RawSolve(raw.x, FAILED, raw.iterations, "solver returned non-finite values")
    return raw


def _add(a: int | None, b: int | None) -> int | None:
    if a is None or b is None:
        return a if b is None else b
    return a + b


def _failed(raw: RawSolve, nu: int, what: str) -> tuple[FloatArray, Status, int | None, str, int]:
    """Currents are the solver's (not clipped), or NaN when it returned none."""
    if raw.x is not None and np.all(np.isfinite(raw.x[:nu])):
        u = np.asarray(raw.x[:nu], dtype=np.float64)
    else:
        u = np.full(nu, np.nan)
    return u, "solver_failed", raw.iterations, f"{what}: {raw.message}", 1


def settings_with(defaults: dict[str, Any], settings: dict[str, Any]) -> dict[str, Any]:
    """Defaults overridden by the user's settings (passed through)."""
    out = dict(defaults)
    out.update(settings)
    return out
