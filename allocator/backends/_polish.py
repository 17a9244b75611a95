"""Active-set polish and cheap checks shared by the QP backends (internal).

Tolerance-based solvers (ADMM, interior point) meet their tolerances a little away from
the optimum where a bound is nearly active, or where the loss is a tiny part of the
objective (WLS with γ = 1e6). Each function here takes a solver's answer, holds the
bounds active at it, solves the remaining equality-constrained least-norm / least-squares
problem exactly, and accepts the candidate only if it satisfies the KKT conditions of the
form in question, so a polish can never make an answer worse than "rejected".
The polishes inside the power limit's ball are in :mod:`allocator.backends._polish_ball`.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..arrays import FloatArray
from ..errors import ProblemError
from .closed_form import _solve3

__all__ = [
    "Power",
    "check_sample_values",
    "polish_near",
    "refine_eq",
    "refine_ls",
    "refine_wls",
]

_INF = float("inf")
#: Relative singular-value cut-off of the least-squares steps: a face whose free columns
#: are (numerically) dependent gets the minimum-norm step in their significant range,
#: not a 1e14 step along a round-off direction.
_RCOND = 1e-10
BoolArray = NDArray[np.bool_]
_sum = np.add.reduce
_min = np.minimum.reduce
_max = np.maximum.reduce
_all = np.logical_and.reduce
_le = np.less_equal


class Power(NamedTuple):
    """Scaled ohmic cone of the power limit.

    :math:`\\lVert \\mathrm{diag}(c)\\,u\\rVert \\le \\sqrt{P_{max}}`."""

    coef: FloatArray
    root_max: float


def _faces(
    u: FloatArray, lb: FloatArray, ub: FloatArray, fill: float | None = None
) -> Iterator[tuple[BoolArray, BoolArray, BoolArray, FloatArray]]:
    """Candidate active faces of ``u``: the bounds within 1e-7, 1e-5, 1e-3 of max|u| held.

    Yields ``(at_lo, at_hi, free, uu)``, ``uu`` holding the active bounds and ``u`` (or
    ``fill``) on the free coils, for the polishes to solve on. A coil pinned by a box
    narrower than the tolerance is neither ``at_lo`` nor ``at_hi`` (no sign condition on
    its multiplier) nor free.
    """
    scale = max(1.0, float(np.max(np.abs(u))))
    for tol_a in (1e-7 * scale, 1e-5 * scale, 1e-3 * scale):
        lo_hit = u <= lb + tol_a
        hi_hit = (u >= ub - tol_a) & ~lo_hit
        # a coil pinned by a box narrower than the tolerance (a slew window that leaves
        # one value) is held at its bound but its multiplier may take either sign
        pinned = lo_hit & (u >= ub - tol_a)
        free = ~(lo_hit | hi_hit)
        rest = u if fill is None else fill
        uu = np.where(lo_hit, lb, np.where(hi_hit, ub, rest))
        yield lo_hit & ~pinned, hi_hit, free, uu


def _outside_box(uu: FloatArray, lb: FloatArray, ub: FloatArray) -> bool:
    """True when ``uu`` leaves its box by more than 1e-9 relative."""
    slack = 1e-9 * max(1.0, float(np.max(np.abs(uu))))
    return bool(((uu < lb - slack) | (uu > ub + slack)).any())


def _wrong_sign(grad: FloatArray, at_lo: BoolArray, at_hi: BoolArray, gtol: float) -> bool:
    """True when a gradient points into an active bound (a negative multiplier)."""
    return bool((grad[at_lo] < -gtol).any() or (grad[at_hi] > gtol).any())


def check_sample_values(
    gam: FloatArray, w: FloatArray, d: FloatArray, lo: FloatArray, hi: FloatArray
) -> None:
    """The cheap per-sample value checks of ``solve_arrays``.

    Used by :meth:`allocator.Allocator.solve_arrays`.

    Γ and w finite, 0 ≤ d ≤ 1 with some d > 0, lower ≤ upper (which also rejects NaN),
    no lower bound +inf and no upper bound −inf,
    coils with d = 0 admit 0. Raises :class:`~allocator.ProblemError` naming the field.
    """
    n = d.shape[0]
    if n == 0:
        raise ProblemError("weights: no coils (n = 0)")
    if not abs(float(_sum(gam, None)) + float(_sum(w))) < _INF:
        for name, arr in (("effectiveness", gam), ("wrench", w)):
            if not np.isfinite(arr).all():
                raise ProblemError(f"{name}: contains NaN or inf")
    if not (_min(d) >= 0.0 and _max(d) <= 1.0):
        raise ProblemError(f"weights: every weight must lie in [0, 1], got {d}")
    if not (_all(_le(lo, hi)) and _max(lo) < _INF and _min(hi) > -_INF):
        bad = ~(lo <= hi) | (lo == _INF) | (hi == -_INF)
        k = int(np.argmax(bad))
        raise ProblemError(
            f"lower/upper: coil {k} has bounds [{lo[k]}, {hi[k]}] (NaN, lower > upper, "
            "lower = +inf or upper = -inf admit no current)"
        )
    nz = np.count_nonzero(d)
    if nz < n:
        if nz == 0:
            raise ProblemError("weights: all weights are zero, so every current is forced to 0")
        bad = (d == 0.0) & ((lo > 0.0) | (hi < 0.0))
        if bad.any():
            k = int(np.argmax(bad))
            raise ProblemError(
                f"lower/upper: coil {k} has weight 0 (current forced to 0) but bounds "
                f"[{lo[k]}, {hi[k]}] exclude 0"
            )


def refine_wls(
    sg: FloatArray,
    sw: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    gamma: float,
    u: FloatArray,
) -> FloatArray | None:
    """Exact WLS solution on the active set of ``u``, or ``None``.

    With the bounds active at ``u`` held (within 1e-7, then 1e-5, then 1e-3 of ``max|u|``), the free
    variables :math:`F` of :math:`\\min \\tfrac12(u^\\top u + \\gamma\\lVert S G u - S w\\rVert^2)`
    follow from one m × m solve (push-through identity, no dense n × n Hessian):

    .. math::

        u_F = G_F^\\top \\left(G_F G_F^\\top + \\gamma^{-1} I\\right)^{-1}
              (S w - G_A u_A), \\qquad G = S\\Gamma D^{1/2}.

    The candidate is accepted only if it satisfies the KKT conditions: free variables
    inside their bounds and the gradient :math:`u + \\gamma G^\\top(Gu - Sw)` pointing out
    of every active bound. Interior-point and ADMM solvers meet their tolerances while
    the loss term, :math:`10^{-6}` of the objective at :math:`\\gamma = 10^6`, is still
    0.1-1e-4 A off; this polish makes them exact.
    """
    m = sg.shape[0]
    for at_lo, at_hi, free, uu in _faces(u, lb, ub, fill=0.0):
        gf = sg[:, free]
        rhs = sw - sg @ uu
        try:
            lam = np.linalg.solve(gf @ gf.T + np.eye(m) / gamma, rhs)
        except np.linalg.LinAlgError:
            continue
        uu[free] = gf.T @ lam
        if _outside_box(uu, lb, ub):
            continue
        grad = uu + gamma * (sg.T @ (sg @ uu - sw))
        gtol = 1e-9 * max(1.0, float(np.max(np.abs(grad))), gamma * float(np.max(np.abs(sw))))
        if _wrong_sign(grad, at_lo, at_hi, gtol):
            continue
        return np.asarray(uu, dtype=np.float64)
    return None


def _eq_dual_point(
    g: FloatArray, b: FloatArray, lb: FloatArray, ub: FloatArray, u: FloatArray
) -> FloatArray | None:
    """Form E's exact minimiser from the face of ``u`` (bounds within 1e-7), or None.

    The KKT conditions of :math:`\\min \\tfrac12\\lVert u\\rVert^2` s.t. :math:`Gu = b`,
    :math:`\\ell \\le u \\le \\upsilon` say exactly that :math:`u = \\mathrm{clip}(G^\\top
    \\lambda, \\ell, \\upsilon)` with :math:`G u = b` (a free coil is :math:`G^\\top\\lambda`,
    a coil at its lower bound has :math:`G^\\top\\lambda \\le \\ell`, at its upper
    :math:`\\ge \\upsilon`). So :math:`\\lambda` from the least-norm solve on the free
    coils of ``u``'s face, and the one test :math:`\\lVert G\\,\\mathrm{clip}(G^\\top
    \\lambda) - b\\rVert_\\infty \\le 10^{-9}\\max(1, \\lVert b\\rVert_\\infty)` certifies the
    clipped point (its box and multiplier signs hold by construction).
    """
    tol_a = 1e-7 * max(1.0, float(_max(np.abs(u))))
    lo_hit = u <= lb + tol_a
    hi_hit = u >= ub - tol_a
    free = ~(lo_hit | hi_hit)
    gf = g[:, free]
    if gf.shape[1] < g.shape[0]:
        return None  # λ is not determined by the free coils: the loop's lstsq
    rhs = b - g @ np.where(lo_hit, lb, np.where(hi_hit, ub, 0.0))
    gram = gf @ gf.T
    quick = _solve3(gram, rhs)[0] if gram.shape[0] == 3 else None  # cofactors: 1 µs
    if quick is not None:
        lam: FloatArray = quick
    else:
        try:
            lam = np.asarray(np.linalg.solve(gram, rhs), dtype=np.float64)
        except np.linalg.LinAlgError:
            return None
    v = np.minimum(np.maximum(g.T @ lam, lb), ub)
    if not float(_max(np.abs(g @ v - b))) <= 1e-9 * max(1.0, float(_max(np.abs(b)))):
        return None  # NaN fails too
    return np.asarray(v, dtype=np.float64)


def refine_eq(
    g: FloatArray, b: FloatArray, lb: FloatArray, ub: FloatArray, u: FloatArray
) -> FloatArray | None:
    """Exact form-E solution on the active set of ``u``, or ``None``.

    With the bounds active at ``u`` held, the free variables are the least-norm
    solution of :math:`G_F u_F = b - G_A u_A`; the candidate is accepted only if it
    meets the equality (1e-9 relative), stays in its bounds and the bound multipliers
    :math:`\\nu = u - G^\\top\\lambda` have the right signs. Used when an iterative
    solver reports "inaccurate" on a stage-2 problem whose feasible set is nearly a
    single point (many bounds active after stage 1).

    The first face is tried by :func:`_eq_dual_point` (a third of the cost); the loop
    over the three tolerances runs only when it fails.
    """
    quick = _eq_dual_point(g, b, lb, ub, u)
    if quick is not None:
        return quick
    for at_lo, at_hi, free, uu in _faces(u, lb, ub, fill=0.0):
        gf = g[:, free]
        rhs = b - g @ uu
        gram = gf @ gf.T
        try:
            lam = np.linalg.solve(gram, rhs)
        except np.linalg.LinAlgError:  # fewer free coils than wrench components
            lam = np.linalg.lstsq(gram, rhs, rcond=_RCOND**2)[0]
        uu[free] = gf.T @ lam
        btol = 1e-9 * max(1.0, float(np.max(np.abs(b))))
        if float(np.max(np.abs(g @ uu - b))) > btol and gf.shape[1]:
            # the Gram solve squares the condition number of near-singular rows: the
            # least-norm point by SVD instead (backward stable), its multiplier from it
            uu[free] = np.linalg.lstsq(gf, rhs, rcond=None)[0]
            lam = np.linalg.lstsq(gf.T, uu[free], rcond=None)[0]
        if float(np.max(np.abs(g @ uu - b))) > btol:
            continue
        if _outside_box(uu, lb, ub):
            continue
        nu_ = uu - g.T @ lam
        # the multipliers of near-singular rows are large: allow the round-off of Gᵀλ
        ntol = 1e-9 * max(1.0, float(np.max(np.abs(uu)))) + 1e-12 * float(
            np.max(np.abs(g.T) @ np.abs(lam))
        )
        if _wrong_sign(nu_, at_lo, at_hi, ntol):
            continue
        return np.asarray(uu, dtype=np.float64)
    return dual_newton_eq(g, b, lb, ub, u)


def _dual_value(
    lam: FloatArray, g: FloatArray, b: FloatArray, lb: FloatArray, ub: FloatArray
) -> float:
    """The dual function of form E, :math:`q(\\lambda) = \\lambda^\\top b - \\sum_k
    (t_k c_k - \\tfrac12 c_k^2)`, :math:`t = G^\\top\\lambda`, :math:`c = \\mathrm{clip}(t)`."""
    t = g.T @ lam
    c = np.minimum(np.maximum(t, lb), ub)
    q = float(lam @ b) - float(np.sum(t * c - 0.5 * c * c))
    return q if q == q else -_INF


def dual_newton_eq(
    g: FloatArray,
    b: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    u: FloatArray,
    steps: int = 8,
) -> FloatArray | None:
    """Form E's exact minimiser by semismooth Newton on its dual, from ``u``; or None.

    The minimiser is :math:`\\mathrm{clip}(G^\\top\\lambda^*, \\ell, \\upsilon)` where
    :math:`\\lambda^*` maximises the concave, piecewise quadratic dual
    :math:`q(\\lambda)` (:func:`_dual_value`), whose gradient is
    :math:`b - G\\,\\mathrm{clip}(G^\\top\\lambda)` and generalised Hessian
    :math:`-G_I G_I^\\top` over the coils with :math:`G^\\top\\lambda` inside the box.
    Started from the least-squares multiplier of ``u``'s free coils, up to ``steps``
    (8) damped Newton steps, and only when the minimiser is within half of
    :math:`\\max(1, \\lVert u\\rVert_\\infty)` of ``u`` (scaled units): it polishes a
    solver's point near the optimum (OSQP's point after its 20000 iterations on a maglev
    sample, 0.15 off, took 6 steps) and does not stand in for a solver stopped far from
    it (OSQP after 3 iterations, 1.0 off, stays ``"solver_failed"``; the threshold is a
    heuristic between those two measured cases); accepted when :math:`\\lVert G c - b\\rVert_\\infty \\le
    10^{-9}\\max(1, \\lVert b\\rVert_\\infty)` and the Newton correction that residual
    asks of the currents, :math:`G_I^\\top (G_I G_I^\\top)^{-1} r`, is below 1e-10 of
    :math:`\\max(1, \\lVert c\\rVert_\\infty)` (on near-singular rows a residual of 1e-9
    alone can hide a point 1e-4 A away); ``c`` is in the box and has the right
    multiplier signs by construction. Used when no face of a solver's point within
    1e-3 of its bounds is the optimal one (an ADMM point at its iteration limit, 1e-4
    from several bounds).
    """
    m = g.shape[0]
    if not np.isfinite(u).all():
        return None
    scale = 1e-7 * max(1.0, float(_max(np.abs(u))))
    free = (u > lb + scale) & (u < ub - scale)
    if free.any():
        lam = np.asarray(np.linalg.lstsq(g[:, free].T, u[free], rcond=None)[0], dtype=np.float64)
    else:
        lam = np.zeros(m)
    ridge = 1e-14 * max(float(np.sum(g * g)), 1e-300)
    q = _dual_value(lam, g, b, lb, ub)
    for _ in range(steps):
        t = g.T @ lam
        c = np.minimum(np.maximum(t, lb), ub)
        r = b - g @ c
        inside = (t > lb) & (t < ub)
        gi = g[:, inside]
        try:
            step = np.linalg.solve(gi @ gi.T + ridge * np.eye(m), r)
        except np.linalg.LinAlgError:
            return None
        # converged when the residual's correction in the currents is negligible (on
        # near-singular rows a residual of 1e-9 can be a correction of 1e-4 A)
        move = float(_max(np.abs(gi.T @ step), initial=0.0))
        small = float(_max(np.abs(r))) <= 1e-9 * max(1.0, float(_max(np.abs(b))))
        if small and move <= 1e-10 * max(1.0, float(_max(np.abs(c)))):
            near = 0.5 * max(1.0, float(_max(np.abs(u))))
            if float(_max(np.abs(c - u))) > near:
                return None  # a solve from a rough point, not a polish of a near one
            return np.asarray(c, dtype=np.float64)
        if small:
            # near the solution: full Newton steps (q changes by round-off only there,
            # so a line search on it would stall)
            lam = np.asarray(lam + step, dtype=np.float64)
            q = _dual_value(lam, g, b, lb, ub)
            continue
        alpha = 1.0
        for _ in range(40):
            cand = np.asarray(lam + alpha * step, dtype=np.float64)
            qc = _dual_value(cand, g, b, lb, ub)
            if qc > q:
                lam, q = cand, qc
                break
            alpha *= 0.5
        else:
            return None
    return None


def refine_ls(
    sg: FloatArray, sw: FloatArray, lb: FloatArray, ub: FloatArray, u: FloatArray
) -> FloatArray | None:
    """Exact stage-1 minimiser on the active face of ``u``, or None.

    With the bounds active at ``u`` held (within 1e-7, 1e-5, 1e-3 of ``max|u|``), the
    free variables are the least-squares solution of :math:`S G_F u_F \\approx S w - S G_A
    u_A` nearest to ``u``; accepted when they stay in their bounds and the gradient
    :math:`G^\\top S^2 (G u - w)` points out of every active bound and vanishes on the
    free ones (1e-9 relative). Solver tolerances (DAQP's proximal iterations, an
    interior point) otherwise leave the stage-1 wrench, and with it stage 2, up to
    1e-6 A off.
    """
    for at_lo, at_hi, free, uu in _faces(u, lb, ub):
        gf = sg[:, free]
        if gf.shape[1]:
            step = np.linalg.lstsq(gf, sw - sg @ uu, rcond=_RCOND)[0]
            uu[free] += step
        if _outside_box(uu, lb, ub):
            continue
        grad = sg.T @ (sg @ uu - sw)
        gtol = 1e-9 * max(1.0, float(np.max(np.abs(sg))) * float(np.max(np.abs(sw))))
        if _wrong_sign(grad, at_lo, at_hi, gtol):
            continue
        if (np.abs(grad[free]) > gtol).any():
            continue
        return np.asarray(np.clip(uu, lb, ub), dtype=np.float64)
    return None


def polish_near(
    g: FloatArray, b: FloatArray, lb: FloatArray, ub: FloatArray, u: FloatArray
) -> FloatArray:
    """``u`` polished by :func:`refine_eq` when near a bound.

    Near: 1e-9 to 1e-4 of ``max|u|`` from a bound, not at it.
    """
    gap = np.minimum(u - lb, ub - u)
    scale = max(1.0, float(np.max(np.abs(u))))
    if not ((gap > 1e-9 * scale) & (gap < 1e-4 * scale)).any():
        return u
    ur = refine_eq(g, b, lb, ub, u)
    return u if ur is None else ur
