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

What is refused, and what is reported. The readings must be finite and consistent
(:class:`~plants.maglev.measurement.Measurements` checks the shapes and types), cover every
coil at two commands and two positions, two or more evenly spaced clearances with at least
:data:`MIN_POSITIONS` positions each, and respond to each coil's command beyond the load
cell's noise (all-zero readings, noise alone or a dead amplifier are refused, naming the
coil). The settings' basis (:data:`MAX_BASIS`) and map (:data:`MAX_MAP_POINTS`) sizes are
checked before anything is allocated, and a knot coarser than a quarter of the readings'
span is refused. A fit that does not settle returns ``converged=False`` and says why in
``reason``: the iterations ran out, a coil offset left half a coil pitch (the profile is
not identified), an update became non-finite, or a coil's Jacobian lost rank.

The commutation. The fitted :class:`~plants.maglev.tabulated.TabulatedModel` (one shared
map, the coil offsets :math:`\\delta_k`) is the effectiveness model, and
``correction = (a, b)`` goes into :class:`allocator.Plan`: the plan solves
:math:`\\Gamma i = w` for the profile currents and commands :math:`(i - b)/a`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline

from allocator.arrays import FloatArray
from allocator.errors import ProblemError

from ._fit_checks import (
    MAX_BASIS,
    MAX_ITERATIONS,
    MAX_MAP_POINTS,
    MIN_POSITIONS,  # noqa: F401  (one of this module's names)
    check_readings,
    check_sizes,
    rms,
)
from ._fit_result import FitResult
from ._fit_result import predict_readings as _predict
from ._fit_steps import coil_steps, profile_coefficients, tabulate
from .growth import GrowthResult, GrowthSettings, grow_per_coil
from .measurement import Measurements
from .params import MaglevParameters

__all__ = [
    "MAX_BASIS",
    "MAX_ITERATIONS",
    "MAX_MAP_POINTS",
    "FitResult",
    "FitSettings",
    "GrowthResult",
    "GrowthSettings",
    "fit_profile",
    "grow_per_coil",
]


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
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float | np.integer | np.floating)
                or not (math.isfinite(v) and v > 0)
            ):
                raise ProblemError(f"FitSettings.{name}: must be finite and > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        it = self.iterations
        if isinstance(it, bool) or not (
            isinstance(it, int | np.integer) and 1 <= it <= MAX_ITERATIONS
        ):
            raise ProblemError(
                f"FitSettings.iterations: must be an integer in 1..{MAX_ITERATIONS}, got {it!r}"
            )
        object.__setattr__(self, "iterations", int(it))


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

    Returns
    -------
    FitResult

    Raises
    ------
    ProblemError
        If the readings cannot determine the model
        (:func:`~plants.maglev._fit_checks.check_readings`: no readings, non-finite values, a coil without readings or without two commands, fewer than
        two evenly spaced clearances or four positions per clearance, readings that do
        not respond to a coil's command), or the settings' basis or map would exceed
        :data:`MAX_BASIS` or :data:`MAX_MAP_POINTS` (checked before anything is
        allocated).

    Notes
    -----
    A fit that does not settle returns ``converged=False`` with ``reason`` saying why;
    the model is then that of the last finite iterate.
    """
    p = params if params is not None else MaglevParameters()
    cfg = settings if settings is not None else FitSettings()
    if not isinstance(cfg, FitSettings):
        raise ProblemError(f"settings: expected FitSettings, got {type(cfg).__name__}")
    m = measurements
    gaps = check_readings(m, p)
    n = int(p.n_coils)
    nominal = (np.arange(n) - (n - 1) / 2) * p.coil_pitch
    f, h, lam = float(p.force_depth), float(p.com_height), float(p.lam)
    # the readings as profile samples: Fx, Fz, Q = Ty + (f + g + h) Fx, times e^{λ g}
    y = m.wrench.copy()
    y[:, 2] += (f + m.pz + h) * y[:, 0]
    y *= np.exp(lam * m.pz)[:, None]
    u_nom = nominal[m.coil] - m.px
    check_sizes(float(u_nom.max() - u_nom.min()), cfg.knot, cfg.grid)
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

    def _profile(
        delta: FloatArray, gain: FloatArray, off: FloatArray, conditioning: bool = False
    ) -> tuple[list[FloatArray], float]:
        return profile_coefficients(
            m, y, u_nom + delta[m.coil], gain[m.coil] * m.command + off[m.coil],
            at_gap, knots, penalty, cfg.regularisation, conditioning,
        )  # fmt: skip

    reach = min(float(p.coil_pitch) / 2, margin)  # |δ| beyond it: not identified
    gain, off, delta, it, converged, coil_cond, reason = _alternate(
        _profile, m, y, nominal, gaps, by_coil, knots, cfg, reach
    )
    coefs, cond = _profile(delta, gain, off, conditioning=True)
    model = tabulate(p, cfg.knot, cfg.grid, u_nom, delta, gaps, knots, coefs)
    resid = m.wrench - _predict(model, gain, off, m)
    return FitResult(
        model=model,
        gains=gain,
        offsets=off,
        iterations=it,
        converged=converged,
        condition=cond,
        coil_condition=coil_cond,
        residual_rms=np.array([rms(resid[:, q]) for q in range(3)], dtype=np.float64),
        sigma=m.sigma,
        readings=m.readings,
        reason=reason,
    )


def _alternate(
    profile: Callable[..., tuple[list[FloatArray], float]],
    m: Measurements,
    y: FloatArray,
    nominal: np.ndarray,
    gaps: FloatArray,
    by_coil: list[np.ndarray],
    knots: FloatArray,
    cfg: FitSettings,
    reach: float,
) -> tuple[FloatArray, FloatArray, FloatArray, int, bool, float, str]:
    """The alternation of steps 1 and 2 until the coil parameters settle.

    From :math:`a = 1, b = 0, \\delta = 0`: step 1 (``profile``) and step 2
    (:func:`~plants.maglev._fit_steps.coil_steps`), then the gauge
    (:math:`\\mathrm{mean}\\,\\delta = 0`, :math:`\\mathrm{mean}\\,a = 1`). Stops when no
    offset moves more than ``cfg.tolerance`` (nor a scale more than
    ``tolerance / knot``), or says why it could not: a rank-deficient coil, a degenerate
    gauge, non-finite parameters, an offset beyond ``reach``, the iterations spent.

    Returns
    -------
    gain, off, delta : ndarray
        The last finite coil parameters.
    iterations : int
    converged : bool
    coil_condition : float
    reason : str
        Empty when converged.
    """
    n = len(by_coil)
    gain, off, delta = np.ones(n), np.zeros(n), np.zeros(n)
    converged, it, coil_cond, reason = False, 0, 0.0, ""
    moved = (math.inf, math.inf)
    for it in range(1, cfg.iterations + 1):
        coefs, _ = profile(delta, gain, off)
        splines = [BSpline(knots, c[:, :2], 3) for c in coefs]
        slopes = [s.derivative() for s in splines]
        step, short, conds = coil_steps(
            m, y, nominal, delta, gain, off, gaps, by_coil, splines, slopes
        )
        # the largest over every coil and iteration (coil_condition's meaning)
        coil_cond = max([coil_cond, *conds])
        if short:
            reason = (
                f"iteration {it}: the readings do not determine coil(s) {short}'s scale, "
                "offset and position (a rank-deficient or non-finite Jacobian)"
            )
            break
        new_gain, new_off = gain + step[:, 0], off + step[:, 1]
        new_delta = delta + step[:, 2]
        new_delta -= new_delta.mean()  # the gauge: mean offset 0, mean scale 1
        s = float(new_gain.mean())
        if not (math.isfinite(s) and s > 0):
            reason = f"iteration {it}: the mean coil scale became {s:.3g} (the gauge needs > 0)"
            break
        new_gain, new_off = new_gain / s, new_off / s
        if not (np.isfinite(new_gain).all() and np.isfinite(new_off).all()):
            reason = f"iteration {it}: the coil parameters became non-finite"
            break
        if not np.abs(new_delta).max() < reach:
            reason = (
                f"iteration {it}: a coil offset reached {np.abs(new_delta).max() * 1e3:.4g} mm, "
                f"beyond {reach * 1e3:.4g} mm (half a coil pitch, or the basis' margin): "
                "the profile is not identified"
            )
            break
        moved = np.abs(new_delta - delta).max(), np.abs(new_gain - gain).max()
        gain, off, delta = new_gain, new_off, new_delta
        if moved[0] < cfg.tolerance and moved[1] < cfg.tolerance / cfg.knot:
            converged = True
            break
    if not converged and not reason:
        reason = (
            f"{cfg.iterations} iterations: the coil offsets still moved {moved[0]:.3g} m and "
            f"the scales {moved[1]:.3g} in the last (tolerance {cfg.tolerance:.3g} m, "
            f"{cfg.tolerance / cfg.knot:.3g})"
        )
    return gain, off, delta, it, converged, coil_cond, reason
