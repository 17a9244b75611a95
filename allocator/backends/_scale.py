"""Problem scaling and degenerate equality rows, before any solver sees a problem (internal).

Solvers' tolerances are absolute (DAQP's ``primal_tol``, OSQP's ``eps_abs``, Clarabel's
``tol_feas``, HiGHS's feasibility tolerance), so the same physics in other units would
get other answers: at :math:`\\lVert\\Gamma\\sqrt d\\rVert \\sim 10^{-6}` DAQP met
:math:`G u = w` only to 100 %. Every QP backend therefore solves the scaled problem

.. math::

    u = \\sigma u', \\qquad G' = G / c, \\qquad w' = w / (c\\sigma), \\qquad
    \\ell' = \\ell / \\sigma, \\quad \\upsilon' = \\upsilon / \\sigma,

with :math:`c = \\max |G_{rk}|` (so :math:`\\max |G'_{rk}| = 1`) and the current scale
:math:`\\sigma = \\max(\\lVert w\\rVert_\\infty / c,\\ f)`, where
:math:`f = \\max_k \\operatorname{dist}(0, [\\ell_k, \\upsilon_k])` is the least current
the box forces (so :math:`\\lVert w'\\rVert_\\infty \\le 1` and every forced bound is at most
1 in size). Forms E and L keep their minimisers under these changes (their objectives
only change by the factors :math:`\\sigma^2` and :math:`c^2\\sigma^2`); the WLS form W is
scaled by :math:`\\sigma` alone (:math:`G' = G`, :math:`w' = w/\\sigma`), because a row
factor :math:`c` would change its weight :math:`\\gamma` to :math:`\\gamma c^2`.

Bounds farther than :data:`RELAX_BOUND` from 0 in the scaled units (a 1e15 A box, or
OSQP's 1e30 that it takes for infinity) are given to the solver as infinite: when the
relaxed problem's answer respects them, it is the answer of the original problem (a
relaxation's optimum that is feasible for the original is optimal for it); when it does
not, the backend solves again with every bound.

For form E (an equality QP, also stage 2) :func:`equality_rows` removes what an
active-set solver cannot factor: rows of :math:`G` that are exactly zero are dropped
when their demand is 0 (and make the demand unreachable otherwise), the other rows are
equilibrated (each divided by its largest entry), and a rank-deficient :math:`G` (two
equal rows, fewer coils than rows) is replaced by its row space from the SVD when the
demand lies in its range, or the demand is declared unreachable (the priority stages
then find the least wrench error).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..arrays import FloatArray

__all__ = [
    "POLISH_RATIO",
    "RANK_RATIO",
    "RELAX_BOUND",
    "Scaling",
    "equality_rows",
    "near_singular",
    "scaling",
]

#: Scaled bounds beyond ±RELAX_BOUND go to the solver as ±inf (checked afterwards).
RELAX_BOUND = 1e9
#: det(M)/prod(diag(M)) of the equilibrated Gram matrix M = G Gᵀ below which G's rank is
#: found by an SVD.
RANK_RATIO = 1e-10
#: det(M)/prod(diag(M)) of the rows' equilibrated Gram matrix below which the rows count
#: as near-singular (:func:`near_singular`): every backend's equality-QP answer is then
#: polished, an exact active-set solver's too (qpsolvers→DAQP met Gu = b to its
#: tolerance 0.24 A from the minimiser at a singular value of 1e-7 of the largest).
POLISH_RATIO = 1e-6
#: Singular values below SV_RTOL × the largest count as zero.
SV_RTOL = 1e-9
#: Relative size of the demand outside G's range that makes it unreachable.
RANGE_RTOL = 1e-9

_max = np.maximum.reduce
_INF = float("inf")


class Scaling(NamedTuple):
    """Row factor ``c`` and current factor ``sigma`` of one problem."""

    c: float
    sigma: float


def scaling(g: FloatArray, w: FloatArray, lb: FloatArray, ub: FloatArray) -> Scaling:
    """The factors of the module docstring; ``c = 0`` when G is zero, ``sigma = 0``
    when the demand is 0 and the box admits 0 (the answer is then u = 0)."""
    c = float(_max(np.abs(g), axis=None, initial=0.0))
    if not c > 0.0:
        return Scaling(0.0, 0.0)
    forced = max(float(_max(lb, initial=0.0)), float(-np.minimum.reduce(ub, initial=0.0)))
    sigma = max(float(_max(np.abs(w), initial=0.0)) / c, forced)
    return Scaling(c, sigma)


def relax(lb: FloatArray, ub: FloatArray) -> tuple[FloatArray, FloatArray, bool]:
    """Bounds beyond :data:`RELAX_BOUND` replaced by ±inf; True when any was finite."""
    far_lo = lb < -RELAX_BOUND
    far_hi = ub > RELAX_BOUND
    if not (far_lo.any() or far_hi.any()):
        return lb, ub, False
    changed = bool(np.isfinite(lb[far_lo]).any() or np.isfinite(ub[far_hi]).any())
    return np.where(far_lo, -_INF, lb), np.where(far_hi, _INF, ub), changed


def _hadamard(gram: FloatArray) -> float:
    """det(M)/prod(diag(M)) of a symmetric M (written out up to 3 × 3)."""
    m = gram.shape[0]
    if m <= 3:
        q = gram.tolist()
        if m == 1:
            return 1.0 if q[0][0] > 0.0 else 0.0
        if m == 2:
            prod = q[0][0] * q[1][1]
            return (prod - q[0][1] * q[0][1]) / prod if prod > 0.0 else 0.0
        (a, b, c), (_, e, f), (_, _, i) = q
        prod = a * e * i
        if not prod > 0.0:
            return 0.0
        return (a * (e * i - f * f) - b * (b * i - c * f) + c * (b * f - c * e)) / prod
    diag = np.diagonal(gram)
    prod = float(np.prod(diag))
    if not prod > 0.0:
        return 0.0
    return float(np.linalg.det(gram)) / prod


def equality_rows(g: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """``G u = b`` as full-row-rank, equilibrated rows, or None when b is unreachable.

    Returns ``(G'', b'')`` with the same solution set as ``G u = b`` (within
    :data:`RANGE_RTOL`): zero rows with zero demand dropped, rows equilibrated, and a
    rank-deficient system replaced by :math:`\\Sigma_r V_r^\\top u = U_r^\\top b` from
    the SVD :math:`G = U \\Sigma V^\\top` (rank r). With no row left, ``G''`` has shape
    (0, n).
    """
    rows = _max(np.abs(g), axis=1, initial=0.0)
    zero = rows == 0.0
    if zero.any():
        if (b[zero] != 0.0).any():
            return None
        keep = ~zero
        g, b, rows = g[keep], b[keep], rows[keep]
    m, n = g.shape
    ge = g / rows[:, None]
    be = b / rows
    if m == 0:
        return ge, be
    if m <= n and _hadamard(ge @ ge.T) > RANK_RATIO:
        return ge, be
    uu, sv, vt = np.linalg.svd(ge, full_matrices=False)
    r = int(np.count_nonzero(sv > SV_RTOL * sv[0]))
    proj = uu[:, :r].T @ be
    outside = be - uu[:, :r] @ proj
    if float(_max(np.abs(outside))) > RANGE_RTOL * max(float(_max(np.abs(be))), 1e-300):
        return None
    return sv[:r, None] * vt[:r], proj


def near_singular(g: FloatArray) -> bool:
    """True when the rows of ``g`` are nearly dependent: the Hadamard ratio of their
    equilibrated Gram matrix is below :data:`POLISH_RATIO` (or they are fewer coils than
    rows). Rows from :func:`equality_rows`' SVD branch (scaled by their singular values)
    are judged the same way."""
    m, n = g.shape
    if m == 0:
        return False
    if m > n:
        return True
    rows = _max(np.abs(g), axis=1, initial=0.0)
    if not float(np.minimum.reduce(rows)) > 0.0:
        return True
    ge = g / rows[:, None]
    return not _hadamard(ge @ ge.T) > POLISH_RATIO
