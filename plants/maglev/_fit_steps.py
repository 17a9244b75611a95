"""The two steps of :func:`~plants.maglev.fit.fit_profile`'s alternation, and its map.

Step 1 (:func:`profile_coefficients`) fits the profile's splines given the coil
parameters, step 2 (:func:`coil_steps`) moves every coil's parameters given the profile;
:func:`tabulate` turns the settled splines into the
:class:`~plants.maglev.tabulated.TabulatedModel` that commutation uses.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline
from scipy.sparse.linalg import splu

from allocator.arrays import FloatArray

from ._fit_checks import check_sizes
from .measurement import Measurements
from .params import MaglevParameters
from .tabulated import TabulatedModel

__all__: list[str] = []


def profile_coefficients(
    m: Measurements,
    y: FloatArray,
    u: FloatArray,
    scale: FloatArray,
    at_gap: list[np.ndarray],
    knots: FloatArray,
    penalty: sp.csc_matrix,
    regularisation: float,
    conditioning: bool,
) -> tuple[list[FloatArray], float]:
    """Step 1: the profile's spline coefficients per clearance, given the coil parameters.

    .. math::

        \\min_\beta \\|A\beta - y\\|^2 + \rho\\,\frac{\\mathrm{tr}A^TA}{\\mathrm{tr}R^TR}\\|R\beta\\|^2,
        \\qquad A = \\mathrm{diag}(a_k c_r + b_k)\\,B(u_r)

    with :math:`B` the cubic B-spline basis on ``knots`` and :math:`R` the second
    difference (``penalty`` is :math:`R^TR`). Returns the coefficients (nb, 3) per
    clearance and, when ``conditioning``, the largest condition number of the normal
    matrices (else 0).
    """
    coefs, cond = [], 0.0
    for rows in at_gap:
        a = BSpline.design_matrix(u[rows], knots, 3).multiply(scale[rows, None]).tocsr()
        ata = (a.T @ a).tocsc()
        weight = regularisation * ata.diagonal().sum() / penalty.diagonal().sum()
        normal = (ata + weight * penalty).tocsc()
        coefs.append(splu(normal).solve(np.asarray(a.T @ y[rows])))
        if conditioning:
            cond = max(cond, float(np.linalg.cond(normal.toarray())))
    return coefs, cond


def coil_steps(
    m: Measurements,
    y: FloatArray,
    nominal: np.ndarray,
    delta: FloatArray,
    gain: FloatArray,
    off: FloatArray,
    gaps: FloatArray,
    by_coil: list[np.ndarray],
    splines: list[BSpline],
    slopes: list[BSpline],
) -> tuple[FloatArray, list[int], list[float]]:
    """Step 2: one Gauss-Newton step of every coil's :math:`(a_k, b_k, \\delta_k)`.

    On coil k's Fx and Fz readings, the residual :math:`y_r - (a_k c_r + b_k)
    P(\bar c_k + \\delta_k - p_{x,r}, g_r)` and its Jacobian
    :math:`[c_r P,\\; P,\\; (a_k c_r + b_k)\\,\\partial_u P]`. Returns the steps (n, 3),
    the coils whose Jacobian is rank-deficient or non-finite, and the condition number
    of each finite Jacobian.
    """
    n = len(by_coil)
    step = np.zeros((n, 3))
    short: list[int] = []
    conds: list[float] = []
    for k, rows in enumerate(by_coil):
        jac, res = [], []
        u = nominal[k] + delta[k] - m.px[rows]
        scale = gain[k] * m.command[rows] + off[k]
        for j, g in enumerate(gaps):
            sel = m.pz[rows] == g
            pr, dp = splines[j](u[sel]), slopes[j](u[sel])  # (s, 2): Fx, Fz
            c = m.command[rows][sel]
            for q in range(2):
                jac.append(np.stack([c * pr[:, q], pr[:, q], scale[sel] * dp[:, q]], axis=1))
                res.append(y[rows][sel, q] - scale[sel] * pr[:, q])
        jk, rk = np.vstack(jac), np.concatenate(res)
        if not (np.isfinite(jk).all() and np.isfinite(rk).all()):
            short.append(k)
            continue
        sol, _, rank, _ = np.linalg.lstsq(jk, rk, rcond=None)
        step[k] = sol
        if rank < 3:
            short.append(k)
        conds.append(float(np.linalg.cond(jk)))
    return step, short, conds


def tabulate(
    p: MaglevParameters,
    knot: float,
    grid: float,
    u_nom: FloatArray,
    delta: FloatArray,
    gaps: FloatArray,
    knots: FloatArray,
    coefs: list[FloatArray],
) -> TabulatedModel:
    """The fitted profile as a :class:`TabulatedModel` map on the ``grid`` step [m].

    :math:`P(u, g_j) = B(u)\beta_j\\,e^{-\\lambda g_j}` for Fx and Fz, and the moment
    :math:`M = Q + u F^t_z`, over the span of :math:`u` the fitted coil offsets reach.
    """
    lam = float(p.lam)
    span = float(u_nom.max() + delta.max() - u_nom.min() - delta.min())
    check_sizes(span, knot, grid, "the span of u with the fitted coil offsets")
    u_lo = math.ceil((u_nom.min() + delta.min() - grid) / grid) * grid
    u_hi = math.floor((u_nom.max() + delta.max() + grid) / grid) * grid
    ug = np.linspace(u_lo, u_hi, round((u_hi - u_lo) / grid) + 1)
    values = np.empty((1, 3, gaps.size, ug.size))
    for j, g in enumerate(gaps):
        fx, fz, q = BSpline(knots, coefs[j], 3)(ug).T * math.exp(-lam * g)
        values[0, :, j] = (fx, fz, q + ug * fz)  # M = Q + u Fz
    return TabulatedModel(p, ug, gaps, values, delta, outside="error")
