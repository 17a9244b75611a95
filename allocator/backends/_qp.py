"""Scaled, lifted QP forms shared by the QP backends, and their one judge (internal).

Scaled variables
----------------
Coils with :math:`d_k = 0` are removed (their current is 0); the others are solved in
:math:`u = D^{-1/2} i`, so the loss :math:`i^\\top D^{-1} i = u^\\top u` has an identity
Hessian however close a weight is to 0 at a switch:

.. math::

    G = \\Gamma_{:,A} D_A^{1/2},\\qquad
    \\ell = D_A^{-1/2} i_{lo,A},\\qquad \\upsilon = D_A^{-1/2} i_{hi,A},\\qquad
    \\sum_k R_k i_k^2 = \\lVert \\mathrm{diag}(\\sqrt{R_A d_A})\\, u \\rVert^2 .

then normalised (:mod:`allocator.backends._scale`) so that no solver tolerance is
absolute in the problem's units. The three forms every backend solves, all through
its one method :meth:`QpBackend._kernel` (all Hessians diagonal):

* **E** (equality QP, also stage 2): :math:`\\min \\tfrac12 u^\\top u` s.t.
  :math:`G u = b`, :math:`\\ell \\le u \\le \\upsilon`.
* **L** (stage 1, lifted least squares): :math:`\\min_{u,r} \\tfrac12 r^\\top r` s.t.
  :math:`S G u - r = S w`, :math:`\\ell \\le u \\le \\upsilon`.
* **W** (lifted WLS): :math:`\\min_{u,s} \\tfrac12 (u^\\top u + \\gamma s^\\top s)` s.t.
  :math:`S G u - s = S w`, :math:`\\ell \\le u \\le \\upsilon`.

The lifted forms keep the Hessian diagonal; the dense WLS Hessian
:math:`2(\\gamma G^\\top S^2 G + I)` with :math:`\\gamma = 10^6` is so ill-conditioned that
interior-point and ADMM solvers report success while 0.1-0.2 A off. The drivers live in
:mod:`allocator.backends._driver`, the polishes in :mod:`allocator.backends._polish`.
Whatever a driver or solver reports, the status comes from
:func:`~allocator.backends._judge.judge` on the returned currents.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar, final

import numpy as np

from ..arrays import FloatArray
from ..errors import ProblemError, UnsupportedLimit
from ..problem import AllocationProblem
from ..result import AllocationResult, Status
from ._driver import (
    ALMOST,
    FAILED,
    INFEASIBLE,
    SOLVED,
    WRENCH_TOL,
    RawSolve,
    bvls_stage1,
    drive,
)
from ._judge import (
    QP_WRENCH_RTOL,
    judge,
    stage1_certified,
    stage2_certificate,
    wls_certified,
)
from ._polish import Power, check_sample_values, refine_eq, refine_ls, refine_wls
from ._scale import relax, scaling
from ._spec import SettingsSpec

_max_reduce = np.maximum.reduce
_INF = float("inf")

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


class QpBackend(ABC):
    """Base of the QP backends: scaling, priority driver, result.

    Subclasses implement the one kernel :meth:`_kernel` (forms E, L and W on scaled
    data, see the module docstring), set :attr:`name` and declare their capabilities
    as class attributes (read by :meth:`allocator.backends.BackendInfo.capabilities`
    without constructing the backend or importing its solver). :meth:`_eq`,
    :meth:`_ls` and :meth:`_wls` are the kernel's three forms, not to be overridden.
    """

    name: str = "qp"
    # ---- capabilities (class attributes, declared by every backend) -------------------
    #: True when the current bounds are enforced (the closed form only checks them).
    bounds: bool = True
    #: True when the backend takes the ohmic-power second-order cone.
    cones: bool = False
    #: True when a solve along a trajectory starts from the previous solution.
    warm_start: bool = False
    #: True when a persistent solver object is set up once per structure and only its
    #: values are updated on later samples.
    updatable: bool = False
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
    #: The ``objective=`` names solved (``"thermal"`` is the loss with :math:`d_k/R_k`);
    #: ``"peak"`` and ``"sparse"`` need :meth:`_program` (an LP).
    objectives: tuple[str, ...] = ("loss", "thermal")
    #: True when ``mode="direction"`` is solved (its scale is an LP: :meth:`_program`).
    direction: bool = False
    #: The solver settings accepted (a backend whose names come from its solver
    #: package overrides :meth:`settings_spec` instead).
    accepted_settings: ClassVar[frozenset[str]] = frozenset()

    @classmethod
    def settings_spec(cls, solver: str | None, settings: Mapping[str, object]) -> SettingsSpec:
        """The setting names accepted: :attr:`accepted_settings` (see :class:`~allocator.backends.Backend`).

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
            :attr:`accepted_settings`.
        """
        return SettingsSpec(cls.accepted_settings)

    @staticmethod
    def _ball_binds(
        sg: FloatArray, sw: FloatArray, lb: FloatArray, ub: FloatArray, u1: FloatArray
    ) -> bool:
        """True when dropping the power cone lowers stage 1's least wrench error.

        The box-only least squares is solved exactly (scipy's BVLS, through the driver's
        :func:`~allocator.backends._driver.bvls_stage1`, which also holds coils pinned by
        a zero-width box), so the test does not depend on the solver's tolerance.
        """
        free = bvls_stage1(sg, sw, lb, ub)
        r_free = float(np.linalg.norm(sg @ free - sw))
        r_ball = float(np.linalg.norm(sg @ u1 - sw))
        return r_ball > r_free + 1e-9 * max(1.0, float(np.linalg.norm(sw)))

    # ---- the kernel (scaled data) ----------------------------------------------------
    @abstractmethod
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
        r"""Solve one QP of form ``form`` on scaled data: the backend's only solver call.

        With :math:`G` = ``g`` (m, n), :math:`b` = ``b`` (m,), bounds
        :math:`\ell` = ``lb``, :math:`\upsilon` = ``ub`` (n,; ±inf allowed) on the
        currents :math:`u` only, and, when ``pw`` is given, the ohmic-power cone
        :math:`\lVert c \circ u \rVert_2 \le \rho` (``pw.coef`` :math:`c`,
        ``pw.root_max`` :math:`\rho`):

        * ``"E"`` (equality QP, also stage 2), variables :math:`u`:

          .. math:: \min_u \tfrac12 \lVert u \rVert^2 \quad \text{s.t.} \quad
                    G u = b,\ \ell \le u \le \upsilon

        * ``"L"`` (stage 1, lifted least squares), variables :math:`(u, r)`, :math:`r`
          free:

          .. math:: \min_{u, r} \tfrac12 \lVert r \rVert^2 \quad \text{s.t.} \quad
                    G u - r = b,\ \ell \le u \le \upsilon

        * ``"W"`` (lifted WLS), variables :math:`(u, s)`, :math:`s` free:

          .. math:: \min_{u, s} \tfrac12 (\lVert u \rVert^2 + \gamma \lVert s \rVert^2)
                    \quad \text{s.t.} \quad G u - s = b,\ \ell \le u \le \upsilon

        For L and W the driver passes :math:`SG` and :math:`Sw` as ``g`` and ``b``.

        Parameters
        ----------
        form
            ``"E"``, ``"L"`` or ``"W"``.
        g, b
            Constraint matrix (m, n) and right-hand side (m,), scaled.
        lb, ub
            Bounds (n,) on :math:`u`.
        gamma
            :math:`\gamma > 0` of form W; ``None`` for E and L.
        pw
            The ohmic-power cone, or ``None`` (only backends with ``cones`` get one).

        Returns
        -------
        RawSolve
            ``x`` is :math:`u` (n,) for E and :math:`(u, r)` or :math:`(u, s)` (n + m,)
            for L and W, with the state and the solver's iterations and message. A
            backend may raise instead (the driver's
            :func:`~allocator.backends._driver.kernel_call` turns a solver exception into
            a FAILED state).
        """

    @final
    def _eq(
        self, g: FloatArray, b: FloatArray, lb: FloatArray, ub: FloatArray, pw: Power | None
    ) -> RawSolve:
        """Form E: :meth:`_kernel` ``("E", ...)``."""
        return self._kernel("E", g, b, lb, ub, None, pw)

    @final
    def _ls(
        self, sg: FloatArray, sw: FloatArray, lb: FloatArray, ub: FloatArray, pw: Power | None
    ) -> RawSolve:
        """Form L: :meth:`_kernel` ``("L", ...)``."""
        return self._kernel("L", sg, sw, lb, ub, None, pw)

    @final
    def _wls(
        self,
        sg: FloatArray,
        sw: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
        gamma: float,
        pw: Power | None,
    ) -> RawSolve:
        """Form W: :meth:`_kernel` ``("W", ...)``."""
        return self._kernel("W", sg, sw, lb, ub, gamma, pw)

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

        Parameters
        ----------
        gam : ndarray, shape (m, n)
            :math:`\\Gamma`.
        w : ndarray, shape (m,)
            The wrench.
        d : ndarray, shape (n,)
            The weights :math:`d`.
        lo, hi : ndarray or None
            Current bounds (n,) [A]; ``None``: unbounded.
        check : bool, optional
            Run the value checks (finite Γ and w, :math:`0 \\le d \\le 1`).

        Returns
        -------
        tuple of (ndarray, int or None), or None
            The currents (n,) [A] and the iterations, or ``None`` to take the generic path.
        """
        return None

    # ---- public ----------------------------------------------------------------------
    def solve(
        self, problem: AllocationProblem, *, mode: str = "priority", gamma: float = 1e6
    ) -> AllocationResult:
        """Solve ``problem`` (``mode`` ``"priority"`` or ``"wls"``).

        Parameters
        ----------
        problem : AllocationProblem
            The validated problem.
        mode : {"priority", "wls"}, optional
            Priority (wrench, then loss) or the weighted sum of the two.
        gamma : float, optional
            The wrench weight :math:`\\gamma` of ``"wls"``.

        Returns
        -------
        AllocationResult

        Raises
        ------
        UnsupportedLimit
            A power limit on a backend without the cone.
        """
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
        """Scale, drive the kernels, unscale and judge: the per-sample path.

        Returns currents (n,), status, iterations, message and the number of QPs.
        ``s`` ``None`` means :math:`S = I`. ``check`` runs
        :func:`check_sample_values` first. The status is the judge's
        (:func:`~allocator.backends._judge.judge`), whatever the solver reported.

        Parameters
        ----------
        gam : ndarray, shape (m, n)
            :math:`\\Gamma`.
        w : ndarray, shape (m,)
            The wrench.
        d : ndarray, shape (n,)
            The weights :math:`d`.
        lo, hi : ndarray, shape (n,)
            Current bounds [A] (±inf where unbounded).
        s : ndarray or None
            Priority weights (m,); ``None``: :math:`S = I`.
        power : tuple of (ndarray, float) or None
            The ohmic cone :math:`(R, P_{max})`, or ``None``.
        mode : {"priority", "wls"}
            Priority (wrench, then loss) or the weighted sum of the two.
        gamma : float
            The wrench weight :math:`\\gamma` of ``"wls"``.
        check : bool, optional
            Run :func:`~allocator.backends._polish.check_sample_values` first.

        Returns
        -------
        currents : ndarray, shape (n,)
        status : str
            The judge's.
        iterations : int or None
        message : str
        qps : int
            The number of QPs solved.
        """
        if check:
            check_sample_values(gam, w, d, lo, hi)
        if s is not None:
            s = _normalised_priority(s, mode, gamma)
        # coils pinned by a zero-width box carry a known current: moved to the right-hand
        # side, so that they neither enter the solver nor set its scale (a coil held at
        # its slew-window edge with a weight floor of 1e-6 is 1000x the others in the
        # scaled variables, and tolerance-based stage-2 answers drifted by 0.06 A)
        w_free, d_free, fixed = w, d, None
        if power is None:
            pinned = (lo == hi) & (d > 0.0)
            if pinned.any():
                fixed = np.where(pinned, lo, 0.0)
                w_free = w - gam @ fixed
                d_free = np.where(pinned, 0.0, d)
                if not d_free.any():  # every coil pinned: nothing left to solve
                    fixed, status, msg = self._verdict(
                        gam, w, d, lo, hi, s, power, mode, gamma, fixed, "optimal", ""
                    )
                    return fixed, status, 0, msg, 1
        i, status, iters, msg, stages = self._solve_free(
            gam, w_free, d_free, lo, hi, s, power, mode, gamma
        )
        if fixed is not None:
            i = i + fixed
        i, status, msg = self._verdict(gam, w, d, lo, hi, s, power, mode, gamma, i, status, msg)
        return i, status, iters, msg, stages

    def _solve_free(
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
    ) -> tuple[FloatArray, Status, int | None, str, int]:
        """:meth:`solve_core` on the coils with :math:`d_k > 0` (the others carry 0),
        before the judge."""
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
        u, status, iters, msg, stages = self._solve_scaled(g, w, s, lb, ub, pw, mode, gamma)
        if on is None:
            i = u * sq
        else:
            i = np.zeros(n)
            i[on] = u * sq
        return i, status, iters, msg, stages

    def _solve_scaled(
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
        """The driver on the normalised problem of :mod:`allocator.backends._scale`."""
        c, sigma = scaling(g, w, lb, ub)
        if not sigma < _INF:
            # ‖w‖∞ / max|Γ√d| is beyond float64 (1e300 N from 1e-10 N/A): no current
            # scale, and the answer's currents would not be representable either
            raise ProblemError(
                f"wrench: ‖w‖∞ = {float(np.max(np.abs(w))):.3g} over the largest |Γ√d| = "
                f"{c:.3g} overflows float64: the demand is beyond any representable current"
            )
        if c == 0.0 or sigma == 0.0:
            # no coil reaches any wrench component (c = 0), or a zero demand that the
            # box admits (sigma = 0): every point of the box makes the same wrench, so
            # the answer is the box's point of least loss (stage 2 of exact priority)
            u0 = np.clip(np.zeros(g.shape[1]), lb, ub)
            return u0, "optimal", 0, "Γ√d u is the same for every u: least loss in the box", 1
        cg = 1.0 if mode == "wls" else c  # WLS keeps its rows (γ would change otherwise)
        g1 = g / cg
        w1 = w / (cg * sigma)
        lb1 = lb / sigma
        ub1 = ub / sigma
        pw1 = None
        if pw is not None:
            root = pw.root_max if pw.root_max > 0.0 else 1.0
            pw1 = Power(pw.coef * (sigma / root), pw.root_max / root)
        lbr, ubr, relaxed = relax(lb1, ub1)
        out = drive(self, g1, w1, s, lbr, ubr, pw1, mode, gamma)
        if relaxed:
            slack = 1e-9 * max(1.0, float(np.max(np.abs(out[0]))))
            if ((out[0] < lb1 - slack) | (out[0] > ub1 + slack)).any():
                out = drive(self, g1, w1, s, lb1, ub1, pw1, mode, gamma)
        return out[0] * sigma, out[1], out[2], out[3], out[4]

    def _verdict(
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
        i: FloatArray,
        status: Status,
        msg: str,
    ) -> tuple[FloatArray, Status, str]:
        """The currents and status of the judge for currents ``i`` (the driver's message
        kept).

        A ``wrench_limited`` answer of priority mode must also pass the stage-2
        certificate (:func:`~allocator.backends._judge.stage2_certificate`); one that
        fails it is replaced by the certificate's exact least-loss point on the same
        face when it found one (and that point passes the judge and stage 1 again),
        else it is ``"solver_failed"``.
        """
        if status == "solver_failed":
            return i, status, msg
        v = judge(gam, w, d, lo, hi, i, power, QP_WRENCH_RTOL)
        if not v.limits_hold:
            return i, "solver_failed", f"rejected by the judge: {v.message} (reported {status})"
        if v.met:
            return i, "optimal", msg
        if mode == "wls":
            if wls_certified(gam, w, d, lo, hi, s, i, gamma):
                return i, "wrench_limited", msg
            return (
                i,
                "solver_failed",
                _join(msg, f"demand not met ({v.message}) and the WLS KKT conditions do not hold"),
            )
        if not stage1_certified(gam, w, d, lo, hi, s, i, power):
            return (
                i,
                "solver_failed",
                _join(
                    msg,
                    f"demand not met ({v.message}) and the stage-1 (least wrench error) KKT "
                    "conditions do not hold",
                ),
            )
        c2 = stage2_certificate(gam, w, d, lo, hi, s, i, power)
        if c2.ok:
            return i, "wrench_limited", msg
        why = (
            f"the loss is not certified least on the stage-1 face (duality bound "
            f"{c2.excess:.3g} A² above it, tolerance {c2.tol:.3g} A²)"
        )
        p = c2.polished
        if p is not None:
            vp = judge(gam, w, d, lo, hi, p, power, QP_WRENCH_RTOL)
            if vp.limits_hold and not vp.met and stage1_certified(gam, w, d, lo, hi, s, p, power):
                return (
                    p,
                    "wrench_limited",
                    _join(
                        msg,
                        f"{why}; replaced by the face's exact least-loss point (stage-2 polish)",
                    ),
                )
        return i, "solver_failed", _join(msg, why)


def _normalised_priority(s: FloatArray, mode: str, gamma: float) -> FloatArray:
    """The priority weights the drivers use: :math:`s / \\max s` in priority mode when
    :math:`\\max s` is beyond 1e±100.

    Both priority stages keep their minimisers under :math:`S \\to cS`, so dividing by
    the largest weight changes no answer, and weights of 1e300 (whose squares overflow
    in :math:`\\Gamma^\\top S^2 r`) solve like their ratios. Ordinary weights are kept
    as given (the solvers' tolerances are not scale-free: Clarabel's answer on one
    maglev sample changed when the actuator's [1, 1, 9] became [0.11, 0.11, 1]). WLS weighs
    :math:`\\gamma \\lVert S r\\rVert^2` against the loss, so there :math:`S` is kept and
    :math:`\\gamma \\max(s)^2` must be finite.
    """
    top = float(_max_reduce(s))
    if mode == "wls":
        if not gamma * top * top < _INF:
            raise ProblemError(
                f"priority_weights: with mode='wls' and gamma={gamma:g}, gamma x max(s)^2 "
                f"overflows (max(s) = {top:g})"
            )
        return s
    if 1e-100 <= top <= 1e100:
        return s  # squares far from overflow: kept, so that ordinary weights solve as given
    return np.asarray(s / top, dtype=np.float64)


def _join(a: str, b: str) -> str:
    return f"{a}; {b}" if a else b


def settings_with(defaults: dict[str, Any], settings: dict[str, Any]) -> dict[str, Any]:
    """Defaults overridden by the user's settings (passed through)."""
    out = dict(defaults)
    out.update(settings)
    return out
