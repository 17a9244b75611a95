"""Commutation identified from load-cell readings: a shared coil profile, fitted.

The basis. All coils are wound alike and see one magnet array, so one coil's force per
ampere as a function of where it sits under the array, the *profile*
:math:`P(u, g) = (F^t_x, F^t_z, M)` over the coil-local coordinate :math:`u = c_k - p_x`
and the clearance :math:`g`, serves every coil, edge zone and higher harmonics included.
What differs per coil is where it sits and how strongly its amplifier drives it:

.. math::

    w_r = P(\\bar c_k + \\delta_k - p_{x,r},\\; g_r)\\,(a_k c_r + b_k) + \\varepsilon_r

for reading ``r`` of coil ``k`` at command :math:`c_r`, with the nominal centre
:math:`\\bar c_k`, the coil offset :math:`\\delta_k`, the scale :math:`a_k` and the offset
:math:`b_k` (the amplifier's :math:`g_k` and :math:`o_k` relative to the profile). At each
measured clearance :math:`g_j`, :math:`P(u, g_j)\\,e^{\\lambda g_j}` is a cubic B-spline in
:math:`u` with uniform knots (``knot``, 1 mm: the 5th harmonic's 8.5 mm period is 8.5
knots); between clearances it is interpolated as :class:`~plants.maglev.tabulated.TabulatedModel`
does (linear in :math:`g` of :math:`P e^{\\lambda g}` for two clearances). The third
component is fitted as :math:`Q = T_y + (f + g + h) F_x` (the moment about the point of
the translator above the coil's force plane, :math:`M - u F^t_z` at θ = 0), from which
:math:`M = Q + u F^t_z`.

The estimate. Separable least squares, alternating until the coil parameters settle:

1. given :math:`(a, b, \\delta)`, the spline coefficients of each clearance and component
   solve a regularised linear least-squares problem,
   :math:`\\min_\\beta \\|A\\beta - y\\|^2 + \\rho\\,\\frac{\\mathrm{tr}A^TA}{\\mathrm{tr}R^TR}\\|R\\beta\\|^2`,
   with :math:`R` the second difference of the coefficients (a curvature penalty);
2. given the profile, each coil's :math:`(a_k, b_k, \\delta_k)` takes a Gauss-Newton
   step on its Fx and Fz readings.

Only relative quantities are identifiable: a common shift of all :math:`\\delta_k` is a
shift of the profile, and a common factor of all :math:`a_k, b_k` is a factor of the
profile (coil gain and magnet strength cannot be told apart). The fit fixes
:math:`\\mathrm{mean}\\,\\delta = 0` and :math:`\\mathrm{mean}\\,a = 1`; commutation needs
nothing more. The currents of a plan on the fitted model are then in the profile's units,
within the mean amplifier gain (≈ 1 %/√N) of amperes.

The commutation. The fitted :class:`~plants.maglev.tabulated.TabulatedModel` (one shared
map, the coil offsets :math:`\\delta_k`) is the effectiveness model, and
``correction = (a, b)`` goes into :class:`allocator.Plan`: the plan solves
:math:`\\Gamma i = w` for the profile currents and commands :math:`(i - b)/a`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline
from scipy.sparse.linalg import splu

from allocator.arrays import FloatArray
from allocator.errors import ProblemError

from .measurement import Measurements
from .params import MaglevParameters
from .tabulated import TabulatedModel

__all__ = ["FitResult", "FitSettings", "fit_profile"]


@dataclass(frozen=True)
class FitSettings:
    """Settings of :func:`fit_profile`.

    Parameters
    ----------
    knot
        Knot spacing of the cubic B-spline profile [m].
    grid
        Coordinate step of the fitted model's map [m].
    regularisation
        Relative weight :math:`\\rho` of the curvature penalty.
    iterations
        Largest number of alternations.
    tolerance
        Stop when no coil offset moves more than this [m] (and no scale more than
        ``tolerance / knot``).
    """

    knot: float = 2e-3
    grid: float = 0.25e-3
    regularisation: float = 1e-3
    iterations: int = 50
    tolerance: float = 1e-9

    def __post_init__(self) -> None:
        for name in ("knot", "grid", "regularisation", "tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ProblemError(f"FitSettings.{name}: must be finite and > 0, got {v!r}")
        if isinstance(self.iterations, bool) or not (
            isinstance(self.iterations, int) and self.iterations >= 1
        ):
            raise ProblemError(
                f"FitSettings.iterations: must be an integer >= 1, got {self.iterations!r}"
            )


@dataclass(frozen=True)
class FitResult:
    """The identified commutation model and what the fit reports.

    Parameters
    ----------
    model
        The fitted effectiveness model: one shared map, coil offsets :math:`\\delta_k`.
    gains, offsets
        Per-coil amplifier scale :math:`a_k` [-] and offset :math:`b_k` [A, profile units]
        relative to the profile: ``correction = (gains, offsets)``.
    iterations
        Alternations run.
    converged
        Whether the coil parameters settled within the tolerance.
    condition
        Largest condition number of the regularised normal matrices of step 1.
    coil_condition
        Largest condition number of the per-coil Gauss-Newton Jacobians of step 2.
    residual_rms
        RMS of reading minus prediction, ``[Fx, Fz, Ty]`` [N, N, N·m]; near the load
        cell's noise when the basis holds.
    sigma
        The load cell's 1σ noise (from the measurements).
    readings
        Load-cell readings used.
    """

    model: TabulatedModel
    gains: FloatArray
    offsets: FloatArray
    iterations: int
    converged: bool
    condition: float
    coil_condition: float
    residual_rms: FloatArray
    sigma: FloatArray
    readings: int

    @property
    def correction(self) -> tuple[FloatArray, FloatArray]:
        """``(gain, offset)`` for :class:`allocator.Plan`'s ``correction``."""
        return self.gains, self.offsets

    def predict(self, m: Measurements) -> FloatArray:
        """The predicted readings (r, 3) of the sweeps ``m``."""
        return _predict(self.model, self.gains, self.offsets, m)


def _predict(
    model: TabulatedModel, gains: FloatArray, offsets: FloatArray, m: Measurements
) -> FloatArray:
    poses = np.stack([m.px, m.pz, np.zeros_like(m.px)], axis=1)
    gam = model.effectiveness(poses, m.coil[:, None])[:, :, 0]
    return np.asarray(gam * (gains[m.coil] * m.command + offsets[m.coil])[:, None])


def _check(m: Measurements, params: MaglevParameters) -> FloatArray:
    """The measured clearances (uniform, >= 2), or a ProblemError naming the field."""
    if not isinstance(m, Measurements):
        raise ProblemError(f"measurements: expected Measurements, got {type(m).__name__}")
    if not isinstance(params, MaglevParameters):
        raise ProblemError(f"params: expected MaglevParameters, got {type(params).__name__}")
    if not np.isfinite(m.wrench).all():
        raise ProblemError("measurements.wrench: readings must be finite")
    n = int(params.n_coils)
    if m.coil.min() < 0 or m.coil.max() >= n or np.unique(m.coil).size != n:
        raise ProblemError(
            f"measurements.coil: every coil 0..{n - 1} needs readings, got {np.unique(m.coil)}"
        )
    gaps = np.unique(m.pz)
    if gaps.size < 2:
        raise ProblemError(f"measurements.pz: need >= 2 clearances, got {gaps}")
    for k in range(n):
        if np.unique(m.command[m.coil == k]).size < 2:
            raise ProblemError(f"measurements.command: coil {k} needs >= 2 distinct commands")
    return gaps


def fit_profile(
    measurements: Measurements,
    params: MaglevParameters | None = None,
    settings: FitSettings | None = None,
) -> FitResult:
    """Fit the shared-profile commutation model to single-coil sweeps.

    Parameters
    ----------
    measurements
        Load-cell readings (:func:`plants.maglev.measurement.measure`).
    params
        Nominal device parameters (pitch, nominal coil centres, force depth,
        centre-of-mass height); the fit reads nothing else about the plant.
    settings
        Basis and iteration settings.

    Raises
    ------
    ProblemError
        If the readings do not cover every coil at two commands and two clearances.
    """
    p = params if params is not None else MaglevParameters()
    cfg = settings if settings is not None else FitSettings()
    m = measurements
    gaps = _check(m, p)
    n = int(p.n_coils)
    nominal = (np.arange(n) - (n - 1) / 2) * p.coil_pitch
    f, h, lam = float(p.force_depth), float(p.com_height), float(p.lam)
    # the readings as profile samples: Fx, Fz, Q = Ty + (f + g + h) Fx, times e^{λ g}
    y = m.wrench.copy()
    y[:, 2] += (f + m.pz + h) * y[:, 0]
    y *= np.exp(lam * m.pz)[:, None]
    u_nom = nominal[m.coil] - m.px
    margin = 3.0 * cfg.knot
    lo = math.floor((u_nom.min() - margin) / cfg.knot) * cfg.knot
    hi = math.ceil((u_nom.max() + margin) / cfg.knot) * cfg.knot
    inner = np.linspace(lo, hi, round((hi - lo) / cfg.knot) + 1)
    knots = np.concatenate([[lo] * 3, inner, [hi] * 3])
    nb = knots.size - 4
    curv = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(nb - 2, nb), dtype=np.float64)
    penalty = (curv.T @ curv).tocsc()
    at_gap = [np.flatnonzero(m.pz == g) for g in gaps]
    by_coil = [np.flatnonzero(m.coil == k) for k in range(n)]
    gain, off, delta = np.ones(n), np.zeros(n), np.zeros(n)

    def profile(
        delta: FloatArray, gain: FloatArray, off: FloatArray, conditioning: bool = False
    ) -> tuple[list[FloatArray], float]:
        u = u_nom + delta[m.coil]
        scale = gain[m.coil] * m.command + off[m.coil]
        coefs, cond = [], 0.0
        for rows in at_gap:
            a = BSpline.design_matrix(u[rows], knots, 3).multiply(scale[rows, None]).tocsr()
            ata = (a.T @ a).tocsc()
            weight = cfg.regularisation * ata.diagonal().sum() / penalty.diagonal().sum()
            normal = (ata + weight * penalty).tocsc()
            coefs.append(splu(normal).solve(np.asarray(a.T @ y[rows])))
            if conditioning:
                cond = max(cond, float(np.linalg.cond(normal.toarray())))
        return coefs, cond

    converged, it, coil_cond = False, 0, 0.0
    for it in range(1, cfg.iterations + 1):
        coefs, _ = profile(delta, gain, off)
        splines = [BSpline(knots, c[:, :2], 3) for c in coefs]
        slopes = [s.derivative() for s in splines]
        step = np.zeros((n, 3))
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
            step[k] = np.linalg.lstsq(jk, rk, rcond=None)[0]
            coil_cond = (
                float(np.linalg.cond(jk)) if it == 1 else max(coil_cond, float(np.linalg.cond(jk)))
            )
        new_gain, new_off = gain + step[:, 0], off + step[:, 1]
        new_delta = delta + step[:, 2]
        new_delta -= new_delta.mean()  # the gauge: mean offset 0, mean scale 1
        s = new_gain.mean()
        new_gain, new_off = new_gain / s, new_off / s
        moved = np.abs(new_delta - delta).max(), np.abs(new_gain - gain).max()
        gain, off, delta = new_gain, new_off, new_delta
        if moved[0] < cfg.tolerance and moved[1] < cfg.tolerance / cfg.knot:
            converged = True
            break
    coefs, cond = profile(delta, gain, off, conditioning=True)
    grid = cfg.grid
    u_lo = math.ceil((u_nom.min() + delta.min() - grid) / grid) * grid
    u_hi = math.floor((u_nom.max() + delta.max() + grid) / grid) * grid
    ug = np.linspace(u_lo, u_hi, round((u_hi - u_lo) / grid) + 1)
    values = np.empty((1, 3, gaps.size, ug.size))
    for j, g in enumerate(gaps):
        fx, fz, q = BSpline(knots, coefs[j], 3)(ug).T * math.exp(-lam * g)
        values[0, :, j] = (fx, fz, q + ug * fz)  # M = Q + u Fz
    model = TabulatedModel(p, ug, gaps, values, delta, outside="error")
    resid = m.wrench - _predict(model, gain, off, m)
    return FitResult(
        model=model,
        gains=gain,
        offsets=off,
        iterations=it,
        converged=converged,
        condition=cond,
        coil_condition=coil_cond,
        residual_rms=np.sqrt(np.mean(resid**2, axis=0)),
        sigma=m.sigma,
        readings=m.readings,
    )
