"""Objectives beyond the least loss, and direction-preserving saturation (internal).

With :math:`A = \\{k : d_k > 0\\}` (the other coils carry 0), :math:`z` the wrench to
make and the limits :math:`i_{lo} \\le i \\le i_{hi}` (and the ohmic cone, if any):

* ``"loss"``: :math:`\\min \\sum_{k \\in A} i_k^2 / d_k` (eq. 16 and the QP engine, unchanged).
* ``"thermal"``: :math:`\\min \\sum_{k \\in A} R_k(T_k)\\, i_k^2 / d_k` with
  :math:`R_k(T) = R_{k,20}\\,(1 + \\alpha (T_k - 20\\,^\\circ\\mathrm{C}))`: the loss with
  :math:`d_k` scaled by :math:`1/R_k(T_k)` (normalised to a largest weight of 1, which
  leaves the minimiser unchanged), so eq. 16 solves it exactly and every QP backend too.
* ``"peak"``: the LP :math:`\\min t` s.t. :math:`\\Gamma i = z`, :math:`|i_k| \\le t`
  (:math:`k \\in A`), then the least loss among its minimisers: the loss QP with the box
  narrowed to :math:`|i_k| \\le t^*(1 + 10^{-9})`.
* ``"sparse"``: the LP :math:`\\min \\sum_{k \\in A} \\tau_k / d_k` s.t.
  :math:`\\Gamma i = z`, :math:`-\\tau \\le i \\le \\tau`, then the least loss with
  :math:`\\sum_k \\tau_k / d_k \\le L^*(1 + 10^{-9})` (a QP with linear constraints).

In ``mode="priority"`` :math:`z = w` when the limits admit it; otherwise :math:`z` is the
attainable wrench of the engine's stage 1 (least :math:`\\lVert S(\\Gamma i - w)\\rVert`,
unique however many currents make it). ``mode="direction"`` (QCAT's ``dir_alloc``)
first solves the LP :math:`\\max \\lambda` s.t. :math:`\\Gamma i = \\lambda w`,
:math:`0 \\le \\lambda \\le 1`, within the limits, then the objective at
:math:`z = \\lambda w`.

The LPs and the sparse objective's QP go to the backend's ``_program`` (Clarabel and
cvxpy, capability ``objectives``); peak's, thermal's and direction's least-loss stage goes
through the backend's own certified loss engine. Every answer is judged by
:func:`~allocator.backends._judge.judge` against the wrench it was asked to make.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..arrays import FloatArray, as_float_array
from ..errors import ProblemError, UnsupportedObjective
from ..problem import AllocationProblem
from ..result import AllocationResult, Status
from ._driver import SOLVED, RawSolve
from ._judge import QP_WRENCH_RTOL, judge
from ._polish import Power
from ._qp import QpBackend

if TYPE_CHECKING:
    from . import Backend

__all__ = [
    "ALPHA_CU",
    "OBJECTIVES",
    "T_REF",
    "check_objective",
    "check_support",
    "solve_arrays",
    "solve_problem",
    "thermal_resistance",
    "thermal_weights",
]

#: The objectives of ``objective=...`` (design.md).
OBJECTIVES = ("loss", "peak", "sparse", "thermal")
#: Temperature coefficient of copper's resistance at 20 °C [1/K]: 0.00393 /K, the
#: International Annealed Copper Standard (IEC 60028:1925).
ALPHA_CU = 3.93e-3
#: Reference temperature of :math:`R_{k,20}` [°C].
T_REF = 20.0
#: Relative slack of the second stage's constraint on the first stage's optimum.
TIE_RTOL = 1e-9
#: Relative shrinks of the direction LP's scale λ* tried in turn for stage 2 (the
#: interior-point λ* is accurate to about 1e-9 relative; at λ* itself the feasible set
#: of Γ i = λ w is a point).
SHRINK = (1e-9, 1e-8, 1e-7)

Outcome = tuple[FloatArray, Status, int | None, str, dict[str, Any]]
Power3 = tuple[FloatArray, float] | None


def check_objective(objective: object) -> str:
    """``objective`` if it is one of :data:`OBJECTIVES`, else :class:`ProblemError`."""
    if not isinstance(objective, str) or objective not in OBJECTIVES:
        raise ProblemError(f"objective: expected one of {OBJECTIVES}, got {objective!r}")
    return objective


def check_support(backend: Backend, objective: str, mode: str) -> None:
    """Raise :class:`UnsupportedObjective` unless ``backend`` solves ``objective`` in ``mode``.

    The backend class declares ``objectives`` (a tuple of names) and ``direction``
    (``mode="direction"``); peak and sparse have no weighted-least-squares form.
    """
    name = backend.name
    have = tuple(backend.objectives)
    if objective not in have:
        raise UnsupportedObjective(
            f"objective={objective!r}: backend {name!r} cannot solve it (it solves {have}); "
            "use 'clarabel' or 'cvxpy'"
        )
    if mode == "direction" and not backend.direction:
        raise UnsupportedObjective(
            f"mode='direction': backend {name!r} has no LP for the direction scale; "
            "use 'clarabel' or 'cvxpy'"
        )
    if mode == "wls" and objective in ("peak", "sparse"):
        raise UnsupportedObjective(
            f"objective={objective!r} with mode='wls': the WLS blend is a loss objective; "
            "use mode='priority' or mode='direction'"
        )


def thermal_resistance(resistance: object, temperatures: object, n: int) -> FloatArray:
    """:math:`R_k(T_k) = R_{k,20}(1 + \\alpha (T_k - 20))` [Ω] for n coils.

    Parameters
    ----------
    resistance
        :math:`R_{k,20}` [Ω] at 20 °C (``limits.resistance``): a scalar or (n,).
    temperatures
        :math:`T_k` [°C], a scalar or (n,); ``None`` = 20 °C for every coil.

    Raises
    ------
    ProblemError
        No resistance, a temperature that is not finite, of the wrong shape, or at which
        the linear model gives :math:`R \\le 0` (below :math:`20 - 1/\\alpha \\approx`
        -234.5 °C).
    """
    if resistance is None:
        raise ProblemError(
            "objective='thermal': needs limits.resistance (R_k at 20 °C [ohm], a scalar or one per coil)"
        )
    r20 = np.broadcast_to(np.asarray(resistance, dtype=np.float64), (n,))
    if temperatures is None:
        return np.array(r20)
    t = as_float_array(temperatures, "temperatures")
    if t.ndim == 0:
        t = np.full(n, float(t))
    if t.shape != (n,):
        raise ProblemError(
            f"temperatures: expected a scalar or {n} entries (°C per coil), got shape {t.shape}"
        )
    factor = 1.0 + ALPHA_CU * (t - T_REF)
    bad = ~(factor > 0.0)
    if bad.any():
        k = int(np.argmax(bad))
        raise ProblemError(
            f"temperatures: {t[k]} °C for coil {k} is below {T_REF - 1.0 / ALPHA_CU:.1f} °C, where "
            "R(T) = R_20 (1 + alpha (T - 20)) is not positive"
        )
    return np.asarray(r20 * factor)


def thermal_weights(d: FloatArray, r: FloatArray) -> FloatArray:
    """:math:`d_k / R_k`, scaled to a largest entry of 1 (0 where :math:`d_k = 0`)."""
    q = d / r
    top = float(np.max(q, initial=0.0))
    if top == 0.0:
        return np.array(d)
    out = q / top
    if bool(((out == 0.0) & (d > 0.0)).any()):
        raise ProblemError("temperatures/limits.resistance: the thermal weights d/R underflow to 0")
    return np.asarray(out)


# ---- the loss engine of either kind of backend --------------------------------------------
def _loss(
    be: Any,
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    s: FloatArray | None,
    power: Power3,
    mode: str,
    gamma: float,
) -> tuple[FloatArray, Status, int | None, str, int]:
    """The backend's own least-loss answer (QP engine, or eq. 16 with the limits checked)."""
    if isinstance(be, QpBackend):
        out: tuple[FloatArray, Status, int | None, str, int] = be.solve_core(
            gam, w, d, lo, hi, s, power, mode, gamma
        )
        return out
    from .closed_form import closed_form_currents, verdict

    i = closed_form_currents(gam, w, d)
    status, msg = verdict(gam, w, d, lo, hi, i, power)
    return i, status, None, msg, 1


# ---- the LPs on scaled data -----------------------------------------------------------------
class _Scaled:
    """The active coils' data in scaled units: :math:`u = i_A/\\sigma`, rows over their size."""

    def __init__(
        self,
        gam: FloatArray,
        rhs: FloatArray,
        d: FloatArray,
        lo: FloatArray,
        hi: FloatArray,
        power: Power3,
        sigma: float,
    ) -> None:
        on = np.flatnonzero(d > 0.0)
        self.on, self.sigma, self.n = on, sigma, int(on.shape[0])
        g = gam[:, on] * sigma
        rho = np.maximum(np.max(np.abs(g), axis=1, initial=0.0), np.abs(rhs))
        keep = rho > 0.0
        self.g = g[keep] / rho[keep, None]
        self.rhs = rhs[keep] / rho[keep]
        self.lb, self.ub = lo[on] / sigma, hi[on] / sigma
        self.pw: Power | None = None
        if power is not None:
            r, p_max = power
            root = float(np.sqrt(p_max))
            coef = np.sqrt(r[on]) * sigma
            self.pw = Power(coef / root, 1.0) if root > 0.0 else Power(coef, 0.0)

    def box_rows(self, nx: int) -> tuple[FloatArray, FloatArray]:
        """Rows ``A x <= b`` of the finite bounds on the first n variables."""
        eye = np.eye(self.n, nx)
        fh, fl = np.isfinite(self.ub), np.isfinite(self.lb)
        return np.vstack((eye[fh], -eye[fl])), np.concatenate((self.ub[fh], -self.lb[fl]))

    def abs_rows(self, nx: int, t_col: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        """Rows of :math:`\\pm u_k \\le t_k` (``t_col``: the column of each coil's bound)."""
        n = self.n
        a = np.zeros((2 * n, nx))
        k = np.arange(n)
        a[k, k] = 1.0
        a[n + k, k] = -1.0
        a[k, t_col] = -1.0
        a[n + k, t_col] = -1.0
        return a, np.zeros(2 * n)


def _current_scale(
    gam: FloatArray, rhs: FloatArray, d: FloatArray, lo: FloatArray, hi: FloatArray
) -> float:
    """A current scale [A]: the largest finite bound of an active coil, else the size of
    the least-norm currents."""
    on = d > 0.0
    b = np.concatenate((lo[on], hi[on]))
    fin = np.abs(b[np.isfinite(b)])
    if fin.size and float(fin.max()) > 0.0:
        return float(fin.max())
    x = np.linalg.lstsq(gam[:, on], rhs, rcond=None)[0]
    top = float(np.max(np.abs(x), initial=0.0))
    return top if top > 0.0 and np.isfinite(top) else 1.0


def _program(
    be: Any,
    h: FloatArray,
    c: FloatArray,
    a_eq: FloatArray,
    b_eq: FloatArray,
    a_le: FloatArray,
    b_le: FloatArray,
    pw: Power | None,
) -> RawSolve:
    """The backend's program solve; a solver exception becomes a failed state."""
    try:
        raw: RawSolve = be._program(h, c, a_eq, b_eq, a_le, b_le, pw)
    except Exception as exc:  # the solver's own exception types: a status, not a crash
        return RawSolve(None, 2, None, f"{be.name}: {type(exc).__name__}: {exc}")
    return raw


def _peak_lp(be: Any, sc: _Scaled) -> tuple[float | None, int | None, str]:
    """:math:`t^*` [A] of the peak LP, or ``None`` with the solver's message."""
    n = sc.n
    nx = n + 1
    c = np.zeros(nx)
    c[n] = 1.0
    a_eq = np.hstack((sc.g, np.zeros((sc.g.shape[0], 1))))
    a1, b1 = sc.abs_rows(nx, np.full(n, n, dtype=np.intp))
    a2, b2 = sc.box_rows(nx)
    raw = _program(
        be, np.zeros(nx), c, a_eq, sc.rhs, np.vstack((a1, a2)), np.concatenate((b1, b2)), sc.pw
    )
    if raw.state != SOLVED or raw.x is None:
        return None, raw.iterations, f"peak LP: {raw.message}"
    t = max(float(raw.x[n]), float(np.max(np.abs(raw.x[:n]), initial=0.0)))
    return t * sc.sigma, raw.iterations, ""


def _peak_qp(be: Any, sc: _Scaled, d: FloatArray, cap: float) -> FloatArray | None:
    """Least loss with :math:`|u_k| \\le` ``cap`` (scaled) by the backend's program."""
    n = sc.n
    dn = d[sc.on]
    h = float(dn.max()) / dn
    eye = np.eye(n)
    a2, b2 = sc.box_rows(n)
    a_le = np.vstack((eye, -eye, a2))
    b_le = np.concatenate((np.full(2 * n, cap), b2))
    raw = _program(be, h, np.zeros(n), sc.g, sc.rhs, a_le, b_le, sc.pw)
    if raw.state != SOLVED or raw.x is None:
        return None
    i = np.zeros(d.shape[0])
    i[sc.on] = raw.x * sc.sigma
    return i


def _sparse_lp(be: Any, sc: _Scaled, d: FloatArray) -> tuple[FloatArray | None, int | None, str]:
    """The sparse LP's currents :math:`u` (scaled, active coils), or ``None``.

    An interior-point LP solution lies in the relative interior of the optimal face (its
    analytic centre), so its support is the largest of any minimiser: stage 2 keeps it.
    """
    n = sc.n
    nx = 2 * n
    dn = d[sc.on]
    cw = float(dn.max()) / dn  # 1/d_k over 1/max d (>= 1)
    c = np.concatenate((np.zeros(n), cw))
    a_eq = np.hstack((sc.g, np.zeros((sc.g.shape[0], n))))
    a1, b1 = sc.abs_rows(nx, n + np.arange(n, dtype=np.intp))
    a2, b2 = sc.box_rows(nx)
    raw = _program(
        be, np.zeros(nx), c, a_eq, sc.rhs, np.vstack((a1, a2)), np.concatenate((b1, b2)), sc.pw
    )
    if raw.state != SOLVED or raw.x is None:
        return None, raw.iterations, f"sparse LP: {raw.message}"
    return np.asarray(raw.x[:n]), raw.iterations, ""


def _sparse_face(
    be: Any,
    gam: FloatArray,
    z: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    power: Power3,
    gamma: float,
    sc: _Scaled,
    u: FloatArray,
) -> tuple[FloatArray, Status, int | None, str, float]:
    """Stage 2 of sparse: the least loss on the LP's optimal face, by the loss engine.

    On the face the signs :math:`\varsigma_k` of the LP point are fixed (0 where it is 0:
    those coils get :math:`d_k = 0`; the others' box is cut at 0), and the L1 objective is
    the linear row :math:`\\sum_k \\varsigma_k i_k / d_k = L^*`, appended to Γ.
    """
    n = d.shape[0]
    i_lp = np.zeros(n)
    i_lp[sc.on] = u * sc.sigma
    tol = 1e-6 * float(np.max(np.abs(i_lp), initial=0.0))
    sign = np.where(i_lp > tol, 1.0, np.where(i_lp < -tol, -1.0, 0.0))
    sign[d == 0.0] = 0.0
    d2 = np.where(sign != 0.0, d, 0.0)
    lo2 = np.where(sign > 0.0, np.maximum(lo, 0.0), np.where(sign < 0.0, lo, np.maximum(lo, 0.0)))
    hi2 = np.where(sign < 0.0, np.minimum(hi, 0.0), np.where(sign > 0.0, hi, np.minimum(hi, 0.0)))
    with np.errstate(divide="ignore"):
        row = np.where(sign != 0.0, sign / np.where(d > 0.0, d, 1.0), 0.0)
    l1 = float(row @ i_lp)
    if not d2.any():
        return np.zeros(n), "optimal", 0, "", 0.0
    # a bound active at the analytic centre is active on the whole face: pinned there
    btol = 1e-6 * sc.sigma
    at_hi = (sign != 0.0) & np.isfinite(hi) & (i_lp >= hi - btol)
    at_lo = (sign != 0.0) & np.isfinite(lo) & (i_lp <= lo + btol) & ~at_hi
    pin = at_hi | at_lo
    i_pin = np.where(at_hi, hi, np.where(at_lo, lo, 0.0))
    free = (sign != 0.0) & ~pin
    lo2 = np.where(pin, i_pin, lo2)
    hi2 = np.where(pin, i_pin, hi2)
    g_s = gam[:, free]
    rank = int(np.linalg.matrix_rank(g_s)) if free.any() else 0
    if rank == int(free.sum()):
        # independent columns: the face is one point, the exact solution on the support
        i = i_pin.copy()
        if free.any():
            i[free] = np.linalg.lstsq(g_s, z - gam @ i_pin, rcond=None)[0]
        return i, "optimal", 0, "", float(row @ i)
    if int(np.linalg.matrix_rank(np.vstack((g_s, row[free])))) == rank:
        g2, z2 = gam, z  # the L1 row is implied by Γ i = z on the support
    else:
        g2, z2 = np.vstack((gam, row)), np.append(z, l1)
    i, st, it, msg, _ = _loss(be, g2, z2, d2, lo2, hi2, None, power, "priority", gamma)
    return i, st, it, msg, float(row @ i)


def direction_scale(
    be: Any,
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    power: Power3,
) -> tuple[float | None, int | None, str]:
    """The largest :math:`\\lambda \\in [0, 1]` with :math:`\\Gamma i = \\lambda w` within the
    limits (an LP), or ``None`` with the solver's message.

    A scale within :math:`10^{-9}` of 1 is 1 (the caller shrinks a smaller one, see
    :data:`SHRINK`).
    """
    if not bool(np.any(w != 0.0)):
        return 1.0, 0, ""
    sigma = _current_scale(gam, w, d, lo, hi)
    sc = _Scaled(gam, w, d, lo, hi, power, sigma)
    on = d > 0.0
    g = gam[:, on] * sigma
    rho = np.maximum(np.max(np.abs(g), axis=1, initial=0.0), np.abs(w))
    keep = rho > 0.0
    n = sc.n
    nx = n + 1
    c = np.zeros(nx)
    c[n] = -1.0
    a_eq = np.hstack((g[keep] / rho[keep, None], -(w[keep] / rho[keep])[:, None]))
    a2, b2 = sc.box_rows(nx)
    lam_rows = np.zeros((2, nx))
    lam_rows[0, n] = 1.0
    lam_rows[1, n] = -1.0
    a_le = np.vstack((a2, lam_rows))
    b_le = np.concatenate((b2, [1.0, 0.0]))
    raw = _program(be, np.zeros(nx), c, a_eq, np.zeros(a_eq.shape[0]), a_le, b_le, sc.pw)
    if raw.state != SOLVED or raw.x is None:
        return None, raw.iterations, f"direction LP (largest scale of w): {raw.message}"
    lam = min(1.0, max(0.0, float(raw.x[n])))
    if lam >= 1.0 - 1e-9:
        return 1.0, raw.iterations, ""
    return lam, raw.iterations, ""


# ---- the engine -----------------------------------------------------------------------------
def _at(
    be: Any,
    gam: FloatArray,
    z: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    s: FloatArray | None,
    power: Power3,
    gamma: float,
    objective: str,
    i_loss: FloatArray | None = None,
) -> tuple[FloatArray, Status, int | None, str, dict[str, Any]]:
    """The objective's optimum with :math:`\\Gamma i = z` (z attainable), judged against z.

    ``i_loss``: the certified least-loss currents that make z, if known (priority mode):
    when they are within the peak LP's :math:`t^*`, they are peak's tie-break too (the
    least loss over a larger set, and inside the smaller one).
    """
    extras: dict[str, Any] = {}
    if objective in ("loss", "thermal"):
        i, st, it, msg, stages = _loss(be, gam, z, d, lo, hi, s, power, "priority", gamma)
        if stages != 1:
            extras["stages"] = stages
        return i, st, it, msg, extras
    n = d.shape[0]
    sigma = _current_scale(gam, z, d, lo, hi)
    sc = _Scaled(gam, z, d, lo, hi, power, sigma)
    if sc.n == 0:
        i = np.zeros(n)
        v = judge(gam, z, d, lo, hi, i, power, QP_WRENCH_RTOL)
        return i, ("optimal" if v.limits_hold and v.met else "solver_failed"), 0, v.message, extras
    if objective == "peak":
        t, it, msg = _peak_lp(be, sc)
        if t is None:
            return np.full(n, np.nan), "solver_failed", it, msg, extras
        cap = t * (1.0 + TIE_RTOL) + 1e-300
        extras["objective_value"] = t
        if i_loss is not None and float(np.max(np.abs(i_loss), initial=0.0)) <= cap:
            return (
                i_loss,
                "optimal",
                it,
                "the least-loss currents are within the least peak",
                extras,
            )
        on = d > 0.0
        lo2 = np.where(on, np.maximum(lo, -cap), lo)
        hi2 = np.where(on, np.minimum(hi, cap), hi)
        i, st, it2, msg2, _ = _loss(be, gam, z, d, lo2, hi2, None, power, "priority", gamma)
        it = None if it is None or it2 is None else it + it2
        if st != "optimal":
            # the narrowed box leaves the equality QP nearly one point: the interior-point
            # QP directly, accepted when the judge passes it against z
            ip = _peak_qp(be, sc, d, t / sc.sigma * (1.0 + TIE_RTOL))
            if ip is not None:
                v = judge(gam, z, d, lo2, hi2, ip, power, QP_WRENCH_RTOL)
                if v.limits_hold and v.met:
                    return (
                        ip,
                        "optimal",
                        it,
                        "peak stage 2: interior-point QP on the narrowed box",
                        extras,
                    )
            why = f"peak stage 2 (least loss with |i_k| <= {t:.6g} A): {st}"
            return i, "solver_failed", it, f"{why}; {msg2}" if msg2 else why, extras
        return i, "optimal", it, msg2, extras
    u, it, msg = _sparse_lp(be, sc, d)
    if u is None:
        return np.full(n, np.nan), "solver_failed", it, msg, extras
    i_s, st, it2, msg, l1 = _sparse_face(be, gam, z, d, lo, hi, power, gamma, sc, u)
    extras["objective_value"] = l1
    it = None if it is None or it2 is None else it + it2
    v = judge(gam, z, d, lo, hi, i_s, power, QP_WRENCH_RTOL)
    if st != "optimal" or not (v.limits_hold and v.met):
        why = v.message or f"the least loss on the L1-optimal face ended {st}"
        return i_s, "solver_failed", it, f"sparse stage 2: {why}; {msg}", extras
    return i_s, "optimal", it, msg, extras


def solve_arrays(
    be: Any,
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    s: FloatArray | None,
    power: Power3,
    mode: str,
    gamma: float,
    objective: str,
    r_t: FloatArray | None,
) -> Outcome:
    """Currents, status, iterations, message and extras of ``objective`` in ``mode``.

    ``r_t`` is :math:`R_k(T_k)` [Ω] of the coils (``"thermal"`` only). The caller has run
    :func:`check_support`. Statuses: ``"optimal"`` (the demand met, the objective's
    optimum); ``"wrench_limited"`` (priority: the engine's certified least wrench error,
    then the objective; direction: :math:`\\lambda < 1`, ``extras["direction_scale"]``);
    ``"limits_violated"`` (the closed form only); ``"solver_failed"``.
    """
    if objective == "thermal":
        assert r_t is not None
        d = thermal_weights(d, r_t)
    if mode == "direction":
        lam_lp, it1, msg1 = direction_scale(be, gam, w, d, lo, hi, power)
        if lam_lp is None:
            return np.full(d.shape[0], np.nan), "solver_failed", it1, msg1, {}
        # at the LP's λ* the feasible set of Γi = λ* w is (nearly) one point: stage 2 at
        # λ* (1 - f), the least f of SHRINK whose stage 2 meets the scaled demand
        tries = [1.0] if lam_lp == 1.0 else []
        tries += [lam_lp * (1.0 - f) for f in SHRINK]
        for lam in tries:
            i, st, it2, msg, extras = _at(be, gam, lam * w, d, lo, hi, s, power, gamma, objective)
            if st == "optimal":
                break
        extras["direction_scale"] = lam
        it = None if it1 is None or it2 is None else it1 + it2
        if st == "optimal" and lam < 1.0:
            st = "wrench_limited"
        elif st == "wrench_limited":
            st = "solver_failed"
            msg = f"stage 2 missed the scaled demand {lam:.9g} w; {msg}"
        return i, st, it, msg, extras
    if objective in ("loss", "thermal"):
        i, st, it, msg, stages = _loss(be, gam, w, d, lo, hi, s, power, mode, gamma)
        return i, st, it, msg, ({"stages": stages} if stages != 1 else {})
    # peak or sparse, priority: the attainable wrench first (the engine's stage 1)
    i0, st0, it0, msg0, _ = _loss(be, gam, w, d, lo, hi, s, power, "priority", gamma)
    if st0 == "solver_failed":
        return i0, st0, it0, f"attainable wrench (least-loss engine): {msg0}", {}
    z = w if st0 == "optimal" else gam @ i0
    i, st, it, msg, extras = _at(be, gam, z, d, lo, hi, s, power, gamma, objective, i0)
    if st == "solver_failed" and st0 == "optimal":
        # the demand was met within tolerance, not exactly: the LP on its attained wrench
        z = gam @ i0
        i, st, it, msg, extras = _at(be, gam, z, d, lo, hi, s, power, gamma, objective, i0)
    it = None if it0 is None or it is None else it0 + it
    if st == "optimal" and st0 == "wrench_limited":
        st = "wrench_limited"
    return i, st, it, msg, extras


def solve_problem(
    be: Any,
    problem: AllocationProblem,
    objective: str,
    temperatures: object,
    mode: str,
    gamma: float,
) -> AllocationResult:
    """:func:`solve_arrays` on a validated problem, as an :class:`AllocationResult`.

    ``extras``: ``"objective"``; ``"objective_value"`` (peak: :math:`t^*` [A]; sparse:
    :math:`\\sum_k |i_k|/d_k` [A]; thermal: :math:`\\sum_k R_k(T_k) i_k^2` [W]);
    ``"direction_scale"`` (direction mode).
    """
    t0 = time.perf_counter()
    check_support(be, objective, mode)
    lim = problem.limits
    n = problem.weights.shape[0]
    power: Power3 = None
    if lim is not None and lim.max_power is not None:
        if not be.cones and be.bounds:
            from ..errors import UnsupportedLimit

            raise UnsupportedLimit(
                f"limits.max_power: backend {be.name!r} cannot take the ohmic-power "
                "cone Σ R_k i_k² ≤ P_max; use 'clarabel' or 'cvxpy'"
            )
        r = np.broadcast_to(np.asarray(lim.resistance, dtype=np.float64), (n,))
        power = (np.asarray(r), float(lim.max_power))
    r_t = None
    if objective == "thermal":
        r_t = thermal_resistance(None if lim is None else lim.resistance, temperatures, n)
    elif temperatures is not None:
        raise ProblemError(
            f"temperatures: only objective='thermal' uses them (objective={objective!r})"
        )
    i, st, it, msg, extras = solve_arrays(
        be,
        problem.effectiveness,
        problem.wrench,
        problem.weights,
        problem.lower,
        problem.upper,
        problem.priority_weights,
        power,
        mode,
        gamma,
        objective,
        r_t,
    )
    extras["objective"] = objective
    if r_t is not None:
        extras["objective_value"] = float(np.sum(r_t * i * i))
    return AllocationResult(
        problem,
        i,
        st,
        be.name,
        solve_time_s=time.perf_counter() - t0,
        iterations=it,
        message=msg,
        extras=extras,
    )
