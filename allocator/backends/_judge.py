"""The one judge of every answer: the returned currents checked against the problem.

Whatever a solver reports, the status of a result comes from these checks on the
currents :math:`i` it returned, in the problem's own units (internal).

* **Finite**: every :math:`i_k` is finite.
* **Limits**: with the *current scale* :math:`s` (the largest finite
  :math:`|i_{lo,k}|, |i_{hi,k}|`; the largest :math:`|i_k|` when no bound is finite),
  every bound holds within :data:`BOUND_RTOL` :math:`\\cdot s`, every coil with
  :math:`d_k = 0` carries :math:`|i_k| \\le` :data:`BOUND_RTOL` :math:`\\cdot s`, and the
  ohmic cone holds within :math:`\\lVert \\sqrt{R}\\, i\\rVert \\le \\sqrt{P_{max}} +`
  :data:`BOUND_RTOL` :math:`\\cdot s \\sqrt{\\max R}`.
* **Demand met**: :math:`\\lVert\\Gamma i - w\\rVert_\\infty \\le \\epsilon\\, \\max(\\lVert
  w\\rVert_\\infty,\\ 10^{-5} \\max_r \\sum_k |\\Gamma_{rk}|\\,|i_k|)`, with
  :math:`\\epsilon` = :data:`QP_WRENCH_RTOL` for the constrained backends and
  :data:`CLOSED_FORM_WRENCH_RTOL` for eq. 16. The second term is the size of the
  products that make up :math:`\\Gamma i` (the round-off scale): it only matters when
  :math:`w` is far smaller than they are, e.g. :math:`w = 0` with bounds that exclude 0.

A failed wrench check is ``"wrench_limited"`` only when the limits hold, the KKT
conditions of stage 1 (least weighted wrench error within the limits) hold, checked by
:func:`stage1_certified`, and, in priority mode, the loss is certified least on the
stage-1 face by :func:`stage2_certificate` (a duality gap); otherwise it is
``"solver_failed"``, unless the certificate's own exact minimiser replaces the answer.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..arrays import FloatArray

BoolArray = NDArray[np.bool_]

__all__ = [
    "BOUND_RTOL",
    "CLOSED_FORM_WRENCH_RTOL",
    "KKT_RTOL",
    "LOSS_RTOL",
    "QP_WRENCH_RTOL",
    "Stage2",
    "Verdict",
    "current_scale",
    "judge",
    "stage1_certified",
    "stage2_certificate",
    "wls_certified",
    "wrench_met",
    "wrench_met_many",
]

#: Relative bound (and cone) tolerance: 1e-6 of the current scale, 1e-6 A at ampere scale.
BOUND_RTOL = 1e-6
#: Relative wrench tolerance of the constrained backends.
QP_WRENCH_RTOL = 1e-7
#: Relative wrench tolerance of the closed form (eq. 16 is exact up to round-off).
CLOSED_FORM_WRENCH_RTOL = 1e-9
#: Relative tolerance of the KKT certificates (gradient signs and stationarity): the
#: drivers meet Gu = z to 1e-7, which moves the gradient by about 1e-6 of its size.
KKT_RTOL = 1e-5
#: Relative tolerance of the stage-2 certificate: the loss of a ``wrench_limited``
#: answer may exceed the least loss on its stage-1 face by this fraction of its loss on
#: the coils that face leaves free (see :func:`stage2_certificate`).
LOSS_RTOL = 1e-6

_max = np.maximum.reduce
_min = np.minimum.reduce
_abs = np.abs
_INF = float("inf")


class Verdict(NamedTuple):
    """What the judge found: limits held, demand met, and why not (message)."""

    limits_hold: bool
    met: bool
    message: str


def current_scale(lo: FloatArray, hi: FloatArray, i: FloatArray) -> float:
    """The problem's current scale :math:`s` [A] (see the module docstring)."""
    b = np.concatenate((lo, hi))
    fin = b[np.isfinite(b)]
    if fin.size:
        return float(_max(_abs(fin)))
    return float(_max(_abs(i), initial=0.0))


def wrench_met(gam: FloatArray, w: FloatArray, i: FloatArray, rtol: float) -> tuple[bool, float]:
    """``(met, relative error)`` of the demand test of the module docstring."""
    err = float(_max(_abs(gam @ i - w), initial=0.0))
    wmax = float(_max(_abs(w), initial=0.0))
    if err <= rtol * wmax:  # the common case: no need for the round-off term
        return True, (err / wmax if wmax > 0.0 else 0.0)
    scale = max(wmax, 1e-5 * float(_max(_abs(gam) @ _abs(i), initial=0.0)))
    rel = err / scale if scale > 0.0 else (0.0 if err == 0.0 else _INF)
    return bool(err <= rtol * scale), rel


def wrench_met_many(
    gam: FloatArray, w: FloatArray, i: FloatArray, err: FloatArray, rtol: float
) -> BoolArray:
    """:func:`wrench_met` for k samples: Γ (k, m, a), w (k, m), i (k, a), err = Γi − w."""
    e = _max(_abs(err.T), axis=0)  # reductions over the long axis are the fast ones
    wmax = _max(_abs(w.T), axis=0)
    met = e <= rtol * wmax  # the common case: no need for the round-off term
    if not met.all():
        rest = ~met
        products = _max(np.einsum("kma,ka->km", _abs(gam[rest]), _abs(i[rest])), axis=1)
        met[rest] = e[rest] <= rtol * np.maximum(wmax[rest], 1e-5 * products)
    return np.asarray(met)


def judge(
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    i: FloatArray,
    power: tuple[FloatArray, float] | None,
    rtol: float,
) -> Verdict:
    """Check currents ``i`` against the problem (Γ, w, d, bounds, cone).

    ``power`` is ``(R (n,), P_max)`` or ``None``; ``rtol`` the wrench tolerance. The
    common answer (every bound exactly held, the demand met) costs a handful of array
    operations; the current scale is computed only when a bound is touched.
    """
    if not bool(np.isfinite(i).all()):
        return Verdict(False, False, "the currents are not finite")
    viol = max(float(_max(lo - i)), float(_max(i - hi))) if i.shape[0] else 0.0
    dead = 0.0
    if float(_min(d, initial=1.0)) == 0.0:
        dead = float(_max(_abs(i[d == 0.0]), initial=0.0))
    s = -1.0
    if viol > 0.0 or dead > 0.0 or power is not None:
        s = current_scale(lo, hi, i)
        tol = BOUND_RTOL * s
        if viol > tol or dead > tol:
            return Verdict(
                False,
                False,
                f"the currents break the bounds by {max(viol, dead):.3g} A "
                f"(tolerance {tol:.3g} A = {BOUND_RTOL:g} x current scale {s:.3g} A)",
            )
    if power is not None:
        r, p_max = power
        norm = float(np.sqrt(np.sum(r * i * i)))
        ctol = BOUND_RTOL * s * float(np.sqrt(_max(r)))
        if norm > np.sqrt(p_max) + ctol:
            return Verdict(
                False,
                False,
                f"the currents dissipate {norm * norm:.6g} W, above max_power {p_max:.6g} W",
            )
    met, rel = wrench_met(gam, w, i, rtol)
    if met:
        return Verdict(True, True, "")
    return Verdict(True, False, f"relative wrench error {rel:.3g} (tolerance {rtol:g})")


def stage1_certified(
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    s: FloatArray | None,
    i: FloatArray,
    power: tuple[FloatArray, float] | None,
) -> bool:
    """True when ``i`` satisfies the KKT conditions of stage 1 (within the limits).

    Stage 1 minimises :math:`\\tfrac12\\lVert S(\\Gamma i - w)\\rVert^2` over the box (and
    the cone). With :math:`g = \\Gamma^\\top S^2 (\\Gamma i - w)` on the coils with
    :math:`d_k > 0`, and :math:`\\mu \\ge 0` the cone multiplier (0 when the cone is
    absent or slack, else the least-squares fit on the free coils), the gradient
    :math:`g + \\mu\\, 2 R i` must vanish on free coils and point out of every active
    bound, all within :data:`KKT_RTOL` of :math:`\\max_k \\sum_r |\\Gamma_{rk}| s_r^2
    |(\\Gamma i - w)_r|`. The convex problem's KKT conditions are sufficient, so a
    certified ``i`` is a least-error point.
    """
    on = d > 0.0
    g_on = gam[:, on]
    u = i[on]
    s2 = np.ones(w.shape[0]) if s is None else s * s
    res = g_on @ u - w
    grad = g_on.T @ (s2 * res)
    # the gradient's scale: each coil's column size times the largest weighted residual
    # (not the residual of the rows it reaches: with a zero or unreachable row those can be
    # round-off alone), floored by the round-off of Γi − w
    colsum = float(_max(_abs(g_on).T @ s2, initial=0.0))
    gscale = max(
        colsum * float(_max(_abs(res), initial=0.0)),
        1e-9 * float(_max(_abs(g_on.T) @ (s2 * (_abs(w) + _abs(g_on) @ _abs(u))), initial=0.0)),
    )
    if gscale == 0.0:
        return True  # the wrench error has no gradient: every feasible point is optimal
    sc = current_scale(lo, hi, i)
    atol = 1e-7 * max(sc, 1e-300)
    at_lo, at_hi, free = _faces(u, lo[on], hi[on], atol)
    if power is not None:
        r, p_max = power
        ri = 2.0 * r[on] * u
        norm = float(np.sqrt(np.sum(r[on] * u * u)))
        if norm >= np.sqrt(p_max) * (1 - 1e-6) and free.any():
            denom = float(ri[free] @ ri[free])
            mu = max(0.0, -float(grad[free] @ ri[free]) / denom) if denom > 0.0 else 0.0
            grad = grad + mu * ri
    return _box_kkt(grad, at_lo, at_hi, free, KKT_RTOL * gscale)


def _faces(
    u: FloatArray, lb: FloatArray, ub: FloatArray, atol: float
) -> tuple[BoolArray, BoolArray, BoolArray]:
    """Coils at their lower bound only, at their upper bound only, and free.

    A coil at both (a box narrower than ``atol``, e.g. a slew window that pins it) is
    in none of them: its multiplier may have either sign.
    """
    lo_on = u <= lb + atol
    hi_on = u >= ub - atol
    return lo_on & ~hi_on, hi_on & ~lo_on, ~(lo_on | hi_on)


def _box_kkt(
    grad: FloatArray, at_lo: BoolArray, at_hi: BoolArray, free: BoolArray, gtol: float
) -> bool:
    """Gradient 0 on free coils, pointing out of every active bound (within ``gtol``)."""
    if (_abs(grad[free]) > gtol).any():
        return False
    return not bool((grad[at_lo] < -gtol).any() or (grad[at_hi] > gtol).any())


def wls_certified(
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    s: FloatArray | None,
    i: FloatArray,
    gamma: float,
) -> bool:
    """True when ``i`` satisfies the KKT conditions of the WLS problem.

    In :math:`u = D^{-1/2} i`, :math:`G = \\Gamma D^{1/2}` (coils with :math:`d_k > 0`) the
    gradient of :math:`\\tfrac12(u^\\top u + \\gamma \\lVert S(Gu - w)\\rVert^2)` is
    :math:`u + \\gamma G^\\top S^2 (G u - w)`; it must vanish on free coils and point out
    of every active bound, within :data:`KKT_RTOL` of the size of its terms.
    """
    on = d > 0.0
    sq = np.sqrt(d[on])
    g = gam[:, on] * sq
    u = i[on] / sq
    s2 = np.ones(w.shape[0]) if s is None else s * s
    res = g @ u - w
    grad = u + gamma * (g.T @ (s2 * res))
    gscale = max(
        float(_max(_abs(u), initial=0.0)),
        gamma * float(_max(_abs(g.T) @ (s2 * _abs(res)), initial=0.0)),
    )
    if gscale == 0.0:
        return True
    lb, ub = lo[on] / sq, hi[on] / sq
    atol = 1e-7 * max(float(_max(_abs(u), initial=0.0)), 1e-300)
    at_lo, at_hi, free = _faces(u, lb, ub, atol)
    return _box_kkt(grad, at_lo, at_hi, free, KKT_RTOL * gscale)


class Stage2(NamedTuple):
    """What :func:`stage2_certificate` found.

    ``ok``: the loss is certified least on the stage-1 face within ``tol`` [A²];
    ``excess``: the certified upper bound on the loss minus that least loss [A²];
    ``polished``: when the answer fails, the face's exact least-loss currents (all
    coils) if the certificate found them, else ``None``.
    """

    ok: bool
    excess: float
    tol: float
    polished: FloatArray | None


def stage2_certificate(
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    s: FloatArray | None,
    i: FloatArray,
    power: tuple[FloatArray, float] | None,
) -> Stage2:
    """Certify that ``i`` has the least loss on its stage-1 face (a duality gap).

    Stage 2 of exact priority minimises the loss :math:`\\sum_k i_k^2/d_k` over the
    stage-1 minimisers, which all make the same wrench :math:`z` (:math:`\\lVert
    S(\\Gamma i - w)\\rVert^2` is strictly convex in :math:`\\Gamma i`). The coils whose
    stage-1 gradient :math:`g = \\Gamma^\\top S^2(\\Gamma i - w)` points out of the bound
    they sit at (beyond round-off, the driver's rule) are held there, and so are the
    coils whose box is one point (their loss is a constant of the face, and would
    otherwise swell the tolerance: a forced coil at d = 1e-6 carries 10⁴ times the loss of
    the free ones); on the others,
    in :math:`u = D^{-1/2} i` with :math:`G = \\Gamma D^{1/2}` and the box
    :math:`[\\ell, \\upsilon]`, the face is :math:`\\{u : Gu = b\\}` with :math:`b = Gu`
    the answer's own wrench. For any multiplier :math:`\\lambda`, with
    :math:`t = G^\\top\\lambda` and :math:`c = \\mathrm{clip}(t, \\ell, \\upsilon)`, weak
    duality bounds the excess loss:

    .. math::

        \\lVert u\\rVert^2 - \\min_{Gv = b,\\ \\ell \\le v \\le \\upsilon} \\lVert v\\rVert^2
        \\;\\le\\; \\sum_k (u_k - c_k)(u_k + c_k - 2 t_k) \\;=:\\; E(\\lambda) \\;\\ge 0

    (each term is the difference of the squared distances from :math:`t_k` to
    :math:`u_k` and to the box, so no large terms cancel). :math:`\\lambda` comes from
    least squares on the free coils, :math:`G_F^\\top \\lambda \\approx u_F`, then, if
    :math:`E` is above tolerance, from up to 20 semismooth Newton steps on the convex
    :math:`E(\\lambda)` (gradient :math:`2G(c - u)`, generalised Hessian
    :math:`2 G_I G_I^\\top` over the coils with :math:`t_k` inside the box). Certified:
    :math:`E \\le` :data:`LOSS_RTOL` :math:`\\cdot \\lVert u\\rVert^2`. The bound holds
    whatever produced :math:`\\lambda`, so a pass is rigorous; a fail only means no
    multiplier proving it was found. When Newton's :math:`\\lambda` makes
    :math:`c` meet :math:`Gc = b` (to 1e-12 of the size of its terms), :math:`c` is the
    face's exact minimiser and is returned as ``polished``.

    With the ohmic cone (``power``) no coil is held. When the cone is slack at ``i``
    the bound above still holds (the cone only removes points); when it binds, the
    cone's multiplier :math:`\\mu \\ge 0` enters: :math:`t_k/(1 + \\mu R_k d_k)` is
    clipped and each term is weighted by :math:`1 + \\mu R_k d_k`, plus
    :math:`\\mu (P_{max} - \\sum_k R_k i_k^2)`; :math:`(\\lambda, \\mu)` from least
    squares on the free coils. When the cone binds stage 1 itself (the least wrench
    error in the box alone, by BVLS, is below the answer's), the stage-1 minimiser is
    unique (two would put their midpoint strictly inside the ball with the same error),
    so the face is one point and the answer certified. No polish is offered with the
    cone.
    """
    on = d > 0.0
    idx = np.flatnonzero(on)
    if power is None:
        g_on = gam[:, on]
        u_on = i[on]
        s2 = np.ones(w.shape[0]) if s is None else s * s
        res = g_on @ u_on - w
        grad = g_on.T @ (s2 * res)
        tau = 1e-9 * float(_max(_abs(g_on.T) @ (s2 * _abs(res)), initial=0.0))
        atol = 1e-9 * max(1.0, float(_max(_abs(u_on), initial=0.0)))
        held = ((grad > tau) & (u_on <= lo[on] + atol)) | ((grad < -tau) & (u_on >= hi[on] - atol))
        # a coil whose box is one point (a slew window that forces it) is a constant of
        # the face: left out, so that its loss does not swell the tolerance
        move = idx[~held & (lo[on] < hi[on])]
    else:
        move = idx
    if move.size == 0:
        return Stage2(True, 0.0, 0.0, None)
    sq = np.sqrt(d[move])
    g = _row_space(gam[:, move] * sq)
    lb, ub = lo[move] / sq, hi[move] / sq
    u = np.minimum(np.maximum(i[move] / sq, lb), ub)
    tol = LOSS_RTOL * float(u @ u)
    lam, excess = _best_multiplier(g, u, lb, ub, tol)
    if excess <= tol:
        return Stage2(True, excess, tol, None)
    if power is not None:
        r, p_max = power
        c2 = r[move] * d[move]
        if float(c2 @ (u * u)) >= p_max * (1.0 - 1e-6):
            ex_c = _cone_excess(g, u, lb, ub, c2, p_max)
            if ex_c <= tol or _cone_binds_stage1(gam, w, d, lo, hi, s, i):
                return Stage2(True, min(excess, ex_c), tol, None)
            return Stage2(False, min(excess, ex_c), tol, None)
        return Stage2(False, excess, tol, None)
    v = np.minimum(np.maximum(g.T @ lam, lb), ub)
    size = float(_max(_abs(g) @ _abs(u), initial=0.0))
    if float(_max(_abs(g @ (v - u)), initial=0.0)) <= 1e-12 * max(size, 1e-300):
        out = np.array(i, dtype=np.float64)
        out[move] = v * sq
        return Stage2(False, excess, tol, out)
    return Stage2(False, excess, tol, None)


#: Singular values of the free coils' Γ D^½ below this fraction of the largest are
#: round-off: a wrench component that those coils cannot make (entries of 1e-15 of the
#: others, e.g. Fz at a pose where every free coil sits at a zero of its vertical force).
ROW_SPACE_RTOL = 1e-10


def _row_space(g: FloatArray) -> FloatArray:
    """``g`` itself when its rows are independent, else a basis of its row space.

    The face :math:`\\{u : Gu = b\\}` is meant in exact arithmetic. A row that the free
    coils cannot make (round-off entries) would otherwise become a constraint with a
    round-off right-hand side, and that artificial face passes answers whose loss is
    well above the true face's least: :math:`\\Sigma_r V_r^\\top` keeps the same face
    without it.
    """
    if g.shape[0] < 2:
        return g
    _, sv, vt = np.linalg.svd(g, full_matrices=False)
    keep = sv > ROW_SPACE_RTOL * sv[0]
    if keep.all():
        return g
    return np.asarray(sv[keep, None] * vt[keep], dtype=np.float64)


def _excess(g: FloatArray, u: FloatArray, lb: FloatArray, ub: FloatArray, lam: FloatArray) -> float:
    """:math:`E(\\lambda)` of :func:`stage2_certificate` (inf when not finite)."""
    t = g.T @ lam
    c = np.minimum(np.maximum(t, lb), ub)
    e = float(np.sum((u - c) * (u + c - 2.0 * t)))
    return e if e < _INF else _INF  # NaN and inf: not certified


def _best_multiplier(
    g: FloatArray, u: FloatArray, lb: FloatArray, ub: FloatArray, tol: float
) -> tuple[FloatArray, float]:
    """:math:`\\lambda` and :math:`E(\\lambda)`: least squares, then semismooth Newton."""
    m = g.shape[0]
    atol = 1e-7 * max(float(_max(_abs(u), initial=0.0)), 1e-300)
    free = (u > lb + atol) & (u < ub - atol)
    if free.any():
        lam = np.asarray(np.linalg.lstsq(g[:, free].T, u[free], rcond=None)[0], dtype=np.float64)
    else:
        lam = np.zeros(m)
    ex = _excess(g, u, lb, ub, lam)
    ridge = 1e-12 * max(float(np.sum(g * g)), 1e-300)
    for _ in range(20):
        if ex <= tol:
            break
        t = g.T @ lam
        inside = (t > lb) & (t < ub)
        c = np.minimum(np.maximum(t, lb), ub)
        gi = g[:, inside]
        try:
            step = np.linalg.solve(gi @ gi.T + ridge * np.eye(m), g @ (u - c))
        except np.linalg.LinAlgError:
            break
        alpha = 1.0
        for _ in range(50):
            cand = np.asarray(lam + alpha * step, dtype=np.float64)
            ex_c = _excess(g, u, lb, ub, cand)
            if ex_c < ex:
                lam, ex = cand, ex_c
                break
            alpha *= 0.5
        else:
            break
    return lam, ex


def _cone_excess(
    g: FloatArray, u: FloatArray, lb: FloatArray, ub: FloatArray, c2: FloatArray, p_max: float
) -> float:
    """The excess bound with the cone :math:`\\sum_k c_k^2 u_k^2 \\le P_{max}` binding."""
    atol = 1e-7 * max(float(_max(_abs(u), initial=0.0)), 1e-300)
    free = (u > lb + atol) & (u < ub - atol)
    m = g.shape[0]
    if not free.any():
        return _INF
    a_mat = np.hstack((g[:, free].T, -(c2 * u)[free][:, None]))
    sol = np.linalg.lstsq(a_mat, u[free], rcond=None)[0]
    lam, mu = sol[:m], float(sol[m])
    if not mu >= 0.0:
        lam, mu = np.linalg.lstsq(g[:, free].T, u[free], rcond=None)[0], 0.0
    a = 1.0 + mu * c2
    tt = (g.T @ lam) / a
    v = np.minimum(np.maximum(tt, lb), ub)
    e = float(np.sum(a * (u - v) * (u + v - 2.0 * tt))) + mu * (p_max - float(c2 @ (u * u)))
    return e if e < _INF else _INF


def _cone_binds_stage1(
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    s: FloatArray | None,
    i: FloatArray,
) -> bool:
    """True when the box alone admits a smaller weighted wrench error than ``i`` has
    (so the ohmic cone binds stage 1 and its minimiser is unique)."""
    from scipy.optimize import lsq_linear

    on = d > 0.0
    sv = np.ones(w.shape[0]) if s is None else s
    sg = gam[:, on] * sv[:, None]
    sw = sv * w
    lb, ub = lo[on], hi[on]
    # scipy's bounded-variable least squares (an exact active-set method); coils pinned
    # by a zero-width box held there (BVLS needs lower < upper)
    pinned = lb >= ub
    free = np.where(pinned, lb, 0.0)
    move = ~pinned
    if move.any():
        rhs = sw - sg[:, pinned] @ free[pinned]
        res = lsq_linear(sg[:, move], rhs, bounds=(lb[move], ub[move]), method="bvls", tol=1e-15)
        free[move] = np.clip(res.x, lb[move], ub[move])
    r_free = float(np.linalg.norm(sg @ free - sw))
    r_ball = float(np.linalg.norm(sg @ i[on] - sw))
    size = float(np.linalg.norm(np.abs(sg) @ np.abs(i[on]))) + float(np.linalg.norm(sw))
    return r_ball > r_free + 1e-9 * size
