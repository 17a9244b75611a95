"""The stage-2 certificate of the judge: is the loss least on the stage-1 face? (internal)

In priority mode a ``wrench_limited`` answer must, beyond the stage-1 KKT conditions
(:func:`~allocator.backends._judge.stage1_certified`), carry the least loss among the
currents that keep its wrench error: :func:`stage2_certificate` bounds the excess loss by
a duality gap and, where it cannot certify, returns the exact minimiser of the face. Its
tolerance is :data:`LOSS_RTOL`; :mod:`allocator.backends._judge` re-exports all three.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..arrays import FloatArray

__all__ = ["LOSS_RTOL", "Stage2", "stage2_certificate"]

#: Relative tolerance of the stage-2 certificate: the loss of a ``wrench_limited``
#: answer may exceed the least loss on its stage-1 face by this fraction of its loss on
#: the coils that face leaves free (see :func:`stage2_certificate`).
LOSS_RTOL = 1e-6

_max = np.maximum.reduce
_abs = np.abs
_INF = float("inf")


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
    otherwise swell the tolerance: a forced coil at d = 1e-6 counts 10⁶ i² in it); on the
    others,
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
