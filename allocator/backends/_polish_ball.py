"""Polish inside the power limit's ball, for the QP backends (internal).

With a power limit :math:`\\lVert \\mathrm{diag}(c)\\,u\rVert \\le \\sqrt{P_{max}}`
(:class:`~allocator.backends._polish.Power`) the active-set polish of
:mod:`allocator.backends._polish` holds the active bounds and, when the cone binds,
solves the remaining problem on the sphere by a one-dimensional search for the cone's
multiplier :math:`\\mu` (a trust-region step): :func:`refine_ball_ls` for the least
squares of stage 1, :func:`refine_ball_eq` for the least loss at the wrench, and
:func:`into_ball` to bring a point inside the box and the ball. A candidate is accepted
only if it satisfies the KKT conditions of its form.
"""

from __future__ import annotations

import numpy as np

from ..arrays import FloatArray
from ._polish import _RCOND, Power, _faces, _outside_box, _wrong_sign

__all__ = ["into_ball", "refine_ball_eq", "refine_ball_ls"]

_INF = float("inf")
_sum = np.add.reduce
_min = np.minimum.reduce
_max = np.maximum.reduce


def into_ball(u: FloatArray, lb: FloatArray, ub: FloatArray, pw: Power | None) -> FloatArray | None:
    """``u`` if (nearly) feasible, pulled onto the cone, else None.

    The box must hold to 1e-9; within 1e-7 outside the cone's boundary ``u`` is scaled
    onto it (exactly feasible then, if the box still holds).
    """
    x = np.asarray(u, dtype=np.float64)
    if pw is not None:
        norm = float(np.linalg.norm(pw.coef * x))
        if norm > pw.root_max * (1 + 1e-7):
            return None
        if norm > pw.root_max:
            x = x * (pw.root_max / norm)
    if ((x < lb - 1e-9) | (x > ub + 1e-9)).any():
        return None
    return x


def refine_ball_ls(
    sg: FloatArray, sw: FloatArray, lb: FloatArray, ub: FloatArray, pw: Power, u: FloatArray
) -> FloatArray | None:
    """Exact stage-1 minimiser when the power cone binds, or None.

    With the bounds active at ``u`` held, stage 1 on the free variables is a
    trust-region problem, :math:`\\min \\lVert S G_F u_F - r\\rVert` subject to
    :math:`\\lVert C_F u_F\\rVert \\le \\rho`. When the cone binds its solution is
    :math:`u_F(\\mu) = (G_F^\\top S^2 G_F + \\mu C_F^2)^{-1} G_F^\\top S r` with the unique
    :math:`\\mu > 0` of :math:`\\lVert C_F u_F(\\mu)\\rVert = \\rho` (the norm falls
    monotonically in μ; found by Brent's method). Accepted when the free variables stay
    in their bounds and the KKT signs hold on the active ones. Returns None when the cone
    does not bind (the box-only minimiser lies inside it), so callers keep their path.
    An interior point leaves these answers up to 1e-3 A off along the ball, where the
    wrench error is nearly flat.
    """
    from scipy.optimize import brentq

    c2 = pw.coef**2
    for at_lo, at_hi, free, uu in _faces(u, lb, ub):
        rho2 = pw.root_max**2 - float(np.sum(c2[~free] * uu[~free] ** 2))
        if not free.any() or rho2 <= 0.0:
            continue
        gf = sg[:, free]
        r = sw - sg[:, ~free] @ uu[~free]
        h, b, cf = gf.T @ gf, gf.T @ r, c2[free]

        lo_mu = 1e-14 * max(1.0, float(np.max(np.abs(h))))
        if _ball_excess(lo_mu, h, b, cf, rho2) <= 0.0:
            return None  # the cone does not bind
        hi_mu = 1.0
        while _ball_excess(hi_mu, h, b, cf, rho2) > 0.0:
            hi_mu *= 10.0
            if hi_mu > 1e30:
                return None
        mu = float(
            brentq(_ball_excess, lo_mu, hi_mu, args=(h, b, cf, rho2), xtol=1e-300, rtol=1e-15)
        )
        uu[free] = np.linalg.solve(h + mu * np.diag(cf), b)
        if _outside_box(uu, lb, ub):
            continue
        grad = sg.T @ (sg @ uu - sw) + mu * c2 * uu
        gtol = 1e-9 * max(1.0, float(np.max(np.abs(sg))) * float(np.max(np.abs(sw))))
        if _wrong_sign(grad, at_lo, at_hi, gtol):
            continue
        norm = float(np.sqrt(np.sum(c2 * uu**2)))
        if norm > pw.root_max:
            uu = uu * (pw.root_max / norm)
        return np.asarray(np.clip(uu, lb, ub), dtype=np.float64)
    return None


def _ball_excess(mu: float, h: FloatArray, b: FloatArray, cf: FloatArray, rho2: float) -> float:
    """Squared cone norm of u(μ) minus ρ², for :func:`refine_ball_ls`."""
    x = np.linalg.solve(h + mu * np.diag(cf), b)
    return float(np.sum(cf * x**2)) - rho2


def refine_ball_eq(
    g: FloatArray, b: FloatArray, lb: FloatArray, ub: FloatArray, pw: Power, u: FloatArray
) -> FloatArray | None:
    """Exact minimiser of :math:`\\lVert u\\rVert^2` on :math:`Gu = b`, box and cone, or None.

    With the bounds active at ``u`` held, the free variables solve
    :math:`\\min \\lVert u_F\\rVert^2` s.t. :math:`G_F u_F = r`,
    :math:`\\lVert C_F u_F\\rVert \\le \\rho`. Without the cone this is the minimum-norm
    solution; when that violates the cone, the KKT conditions give
    :math:`u_F(\\mu) = M^{-1} G_F^\\top (G_F M^{-1} G_F^\\top)^{-1} r` with
    :math:`M = I + \\mu C_F^2` and the :math:`\\mu > 0` of
    :math:`\\lVert C_F u_F(\\mu)\\rVert = \\rho` (Brent's method). Accepted when the free
    variables stay in their bounds and the multipliers of the active bounds have the
    right sign. Interior points report "almost solved" on such problems when the cone
    nearly pinches the feasible set.
    """
    from scipy.optimize import brentq

    c2 = pw.coef**2
    for at_lo, at_hi, free, uu in _faces(u, lb, ub):
        rho2 = pw.root_max**2 - float(np.sum(c2[~free] * uu[~free] ** 2))
        gf = g[:, free]
        if rho2 < 0.0 or gf.shape[1] < gf.shape[0]:
            continue
        r = b - g[:, ~free] @ uu[~free]
        cf = c2[free]
        mu = 0.0
        if _eq_excess(0.0, gf, r, cf, rho2) > 0.0:
            hi_mu = 1.0
            while _eq_excess(hi_mu, gf, r, cf, rho2) > 0.0:
                hi_mu *= 10.0
                if hi_mu > 1e30:
                    break
            if hi_mu > 1e30:
                continue  # the cone cuts this face off
            mu = float(brentq(_eq_excess, 0.0, hi_mu, args=(gf, r, cf, rho2), rtol=1e-15))
        uf, lam = _eq_point(mu, gf, r, cf)
        uu[free] = uf
        if _outside_box(uu, lb, ub):
            continue
        grad = uu + mu * c2 * uu - g.T @ lam
        gtol = 1e-9 * max(1.0, float(np.max(np.abs(uu))))
        if _wrong_sign(grad, at_lo, at_hi, gtol):
            continue
        norm = float(np.sqrt(np.sum(c2 * uu**2)))
        if norm > pw.root_max * (1 + 1e-9):
            continue
        if norm > pw.root_max:
            uu = uu * (pw.root_max / norm)
        return np.asarray(np.clip(uu, lb, ub), dtype=np.float64)
    return None


def _eq_point(
    mu: float, gf: FloatArray, r: FloatArray, cf: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """:math:`u_F(\\mu)` and :math:`\\lambda` of :func:`refine_ball_eq`."""
    minv = 1.0 / (1.0 + mu * cf)
    lam = np.linalg.lstsq((gf * minv) @ gf.T, r, rcond=_RCOND**2)[0]
    return np.asarray(minv * (gf.T @ lam), dtype=np.float64), np.asarray(lam, dtype=np.float64)


def _eq_excess(mu: float, gf: FloatArray, r: FloatArray, cf: FloatArray, rho2: float) -> float:
    """Squared cone norm of u(μ) minus ρ², for :func:`refine_ball_eq`."""
    uf, _ = _eq_point(mu, gf, r, cf)
    return float(np.sum(cf * uf**2)) - rho2
