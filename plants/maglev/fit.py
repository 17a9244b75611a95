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
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline
from scipy.sparse.linalg import splu

from allocator.arrays import FloatArray
from allocator.errors import ProblemError

from .geometry import coil_frame, stage_wrench
from .measurement import Measurements
from .params import MaglevParameters
from .tabulated import TabulatedModel

BoolArray = np.ndarray[tuple[int], np.dtype[np.bool_]]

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

#: Largest number of B-spline basis functions per clearance and component: step 1 solves
#: sparse systems of this size, and the reported condition number is a dense one (the
#: default 2 mm knot over a 5-coil sweep needs about 100).
MAX_BASIS = 2000
#: Largest number of coordinate points of the fitted map (the default 0.25 mm grid over a
#: 5-coil sweep needs about 900; TabulatedModel keeps 12 coefficients per point and gap).
MAX_MAP_POINTS = 100_000
#: Largest number of alternations: each is a few ms; the default fit settles in 10-20.
MAX_ITERATIONS = 10_000
#: Smallest distinct positions per clearance: a cubic needs four points to be determined.
MIN_POSITIONS = 4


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
    reason
        Why the fit did not converge (empty when it did): the iterations ran out, an
        update became non-finite or the gauge degenerate, or a coil's parameters were
        not determined by its readings.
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
    reason: str = ""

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
    """The readings the fitted model predicts: its map through the θ = 0 geometry.

    :func:`~plants.maglev.geometry.coil_frame` and :func:`~plants.maglev.geometry.
    stage_wrench` as the model's ``effectiveness`` applies them, without its domain check:
    a reading where a coil's field is nil (far from the magnets) is predicted as nil,
    not refused.
    """
    p = model.params
    f, h = float(p.force_depth), float(p.com_height)
    c = model.coil_centres[m.coil]
    one, zero = np.ones_like(m.px), np.zeros_like(m.px)
    u, gap = coil_frame(m.px, m.pz, one, zero, c, f)
    ftx, ftz, mom = model.lookup(u, gap, m.coil)
    gam = np.stack(stage_wrench(ftx, ftz, mom, m.px, m.pz, one, zero, c, f, h), axis=1)
    return np.asarray(gam * (gains[m.coil] * m.command + offsets[m.coil])[:, None])


def _check(m: Measurements, params: MaglevParameters) -> FloatArray:
    """The measured clearances (uniform, >= 2), or a ProblemError naming the field.

    Refused: no readings, a non-finite value, a coil without readings, fewer than two
    distinct commands per coil, fewer than two clearances (or unevenly spaced ones, which
    the fitted map cannot hold), fewer than :data:`MIN_POSITIONS` distinct positions per
    clearance or two per coil, and readings that do not respond to a coil's command
    beyond the load cell's noise (a dead amplifier, all-zero readings).
    """
    if not isinstance(m, Measurements):
        raise ProblemError(f"measurements: expected Measurements, got {type(m).__name__}")
    if not isinstance(params, MaglevParameters):
        raise ProblemError(f"params: expected MaglevParameters, got {type(params).__name__}")
    if m.readings == 0:
        raise ProblemError("measurements: no readings")
    for name in ("command", "px", "pz", "wrench"):
        v = getattr(m, name)
        if not np.isfinite(v).all():
            j = int(np.argmax(~np.isfinite(v).reshape(m.readings, -1).all(axis=1)))
            raise ProblemError(
                f"measurements.{name}: readings must be finite, got {v[j]} at reading {j}"
            )
    n = int(params.n_coils)
    if m.coil.min() < 0 or m.coil.max() >= n or np.unique(m.coil).size != n:
        raise ProblemError(
            f"measurements.coil: every coil 0..{n - 1} needs readings, got {np.unique(m.coil)}"
        )
    gaps = np.unique(m.pz)
    if gaps.size < 2:
        raise ProblemError(f"measurements.pz: need >= 2 clearances, got {gaps}")
    if not gaps[0] > 0:
        raise ProblemError(f"measurements.pz: clearances must be > 0 m, got {gaps[0]}")
    step = np.diff(gaps)
    if np.abs(step - step.mean()).max() > 1e-9 * gaps[-1]:
        raise ProblemError(
            f"measurements.pz: the clearances must be uniformly spaced (the fitted map's "
            f"grid), got {gaps}"
        )
    for g in gaps:
        npos = np.unique(m.px[m.pz == g]).size
        if npos < MIN_POSITIONS:
            raise ProblemError(
                f"measurements.px: clearance {g * 1e3:.6g} mm has {npos} distinct position(s); "
                f"the cubic profile needs >= {MIN_POSITIONS}"
            )
    for k in range(n):
        mine = m.coil == k
        if np.unique(m.command[mine]).size < 2:
            raise ProblemError(f"measurements.command: coil {k} needs >= 2 distinct commands")
        if np.unique(m.px[mine]).size < 2:
            raise ProblemError(f"measurements.px: coil {k} needs >= 2 distinct positions")
    # the response to the command at a fixed pose: readings minus their mean per
    # (coil, px, pz); noise alone leaves about sigma, a live coil several newtons
    _, group = np.unique(np.stack([m.coil, m.px, m.pz], axis=1), axis=0, return_inverse=True)
    group = group.reshape(-1)
    count = np.bincount(group)
    force = m.wrench[:, :2]
    dev = force - np.stack([np.bincount(group, force[:, q]) / count for q in range(2)], 1)[group]
    floor = max(3.0 * float(m.sigma[:2].max()), 1e-12 * float(np.abs(force).max()))
    for k in range(n):
        rms = float(_rms(dev[m.coil == k]))
        if not rms > floor:
            raise ProblemError(
                f"measurements.wrench: coil {k}'s Fx, Fz readings do not change with its command "
                f"beyond the load cell's noise (RMS change {rms:.3g} N <= {floor:.3g} N): a "
                "dead coil or amplifier, or readings that carry no signal (all zero)"
            )
    return gaps


def _rms(a: FloatArray, axis: int | None = None) -> FloatArray:
    """Root mean square, scaled so that neither huge nor tiny values over- or underflow."""
    s = float(np.abs(a).max()) if a.size else 0.0
    if not (s > 0 and math.isfinite(s)):
        return np.asarray(np.sqrt(np.mean(np.square(a), axis=axis)))
    return np.asarray(s * np.sqrt(np.mean(np.square(a / s), axis=axis)))


def _sizes(span: float, cfg: FitSettings, what: str = "the readings' span of u") -> None:
    """Refuse settings whose basis or map would be too large, or too coarse to hold a
    profile, before anything is allocated."""
    nb = span / cfg.knot + 9  # knots over the span, the 3-knot margins, the cubic's 3
    if nb > MAX_BASIS:
        raise ProblemError(
            f"FitSettings.knot: {cfg.knot:.6g} m over {what} ({span:.6g} m) would need "
            f"{nb:.4g} basis functions, more than {MAX_BASIS} "
            f"(knot >= {span / (MAX_BASIS - 9):.3g} m)"
        )
    if cfg.knot > span / 4:
        raise ProblemError(
            f"FitSettings.knot: {cfg.knot:.6g} m is coarser than a quarter of {what} "
            f"({span:.6g} m): the profile would have no shape (knot <= {span / 4:.3g} m)"
        )
    points = span / cfg.grid + 3
    if points > MAX_MAP_POINTS:
        raise ProblemError(
            f"FitSettings.grid: {cfg.grid:.6g} m over {what} ({span:.6g} m) would need "
            f"{points:.4g} map points, more than {MAX_MAP_POINTS} "
            f"(grid >= {span / (MAX_MAP_POINTS - 3):.3g} m)"
        )
    if points < 4 + 3:
        raise ProblemError(
            f"FitSettings.grid: {cfg.grid:.6g} m gives fewer than 4 map points over {what} "
            f"({span:.6g} m) (grid <= {span / 4:.3g} m)"
        )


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
        If the readings cannot determine the model (see :func:`_check`: no readings,
        non-finite values, a coil without readings or without two commands, fewer than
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
    gaps = _check(m, p)
    n = int(p.n_coils)
    nominal = (np.arange(n) - (n - 1) / 2) * p.coil_pitch
    f, h, lam = float(p.force_depth), float(p.com_height), float(p.lam)
    # the readings as profile samples: Fx, Fz, Q = Ty + (f + g + h) Fx, times e^{λ g}
    y = m.wrench.copy()
    y[:, 2] += (f + m.pz + h) * y[:, 0]
    y *= np.exp(lam * m.pz)[:, None]
    u_nom = nominal[m.coil] - m.px
    _sizes(float(u_nom.max() - u_nom.min()), cfg)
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

    converged, it, coil_cond, reason = False, 0, 0.0, ""
    reach = min(float(p.coil_pitch) / 2, margin)  # |δ| beyond it: not identified
    moved = (math.inf, math.inf)
    for it in range(1, cfg.iterations + 1):
        coefs, _ = profile(delta, gain, off)
        splines = [BSpline(knots, c[:, :2], 3) for c in coefs]
        slopes = [s.derivative() for s in splines]
        step = np.zeros((n, 3))
        short: list[int] = []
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
            coil_cond = (
                float(np.linalg.cond(jk)) if it == 1 else max(coil_cond, float(np.linalg.cond(jk)))
            )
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
    coefs, cond = profile(delta, gain, off, conditioning=True)
    grid = cfg.grid
    span = float(u_nom.max() + delta.max() - u_nom.min() - delta.min())
    _sizes(span, cfg, "the span of u with the fitted coil offsets")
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
        residual_rms=np.array([_rms(resid[:, q]) for q in range(3)], dtype=np.float64),
        sigma=m.sigma,
        readings=m.readings,
        reason=reason,
    )


# ---- the family grown where held-out readings support it (issue 24) ----------------------


@dataclass(frozen=True)
class GrowthSettings:
    """Settings of :func:`grow_per_coil`.

    Parameters
    ----------
    knot
        Knot spacing of the per-coil correction profiles [m] (default 4 mm: a coil's
        shape error changes its profile smoothly, the 3rd and 5th harmonics included).
    regularisation
        Relative weight of the curvature penalty (as :attr:`FitSettings.regularisation`).
    ridge
        Relative weight of a penalty on the coefficients themselves: where a coil has no
        readings its correction is pulled to zero instead of extrapolated.
    folds
        Cross-validation folds (positions interleaved: position index mod ``folds``).
    max_rank
        Largest rank tried (None: the number of coils, a free profile per coil).
    """

    knot: float = 4e-3
    regularisation: float = 1e-3
    ridge: float = 1e-6
    folds: int = 5
    max_rank: int | None = None

    def __post_init__(self) -> None:
        for name in ("knot", "regularisation", "ridge"):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not (math.isfinite(v) and v > 0)
            ):
                raise ProblemError(f"GrowthSettings.{name}: must be finite and > 0, got {v!r}")
        if isinstance(self.folds, bool) or not isinstance(self.folds, int) or self.folds < 2:
            raise ProblemError(
                f"GrowthSettings.folds: expected an integer >= 2, got {self.folds!r}"
            )
        r = self.max_rank
        if r is not None and (isinstance(r, bool) or not isinstance(r, int) or r < 0):
            raise ProblemError(f"GrowthSettings.max_rank: expected an integer >= 0, got {r!r}")


@dataclass(frozen=True)
class GrowthResult:
    """The per-coil growth of a shared-profile fit, its order chosen by held-out error.

    Parameters
    ----------
    fit
        The grown fit (its model has one map per coil when ``rank`` > 0; else the input).
    rank
        The chosen rank of the per-coil corrections (0: the shared profile stays).
    cv_error
        Held-out RMS of the whitened residual (1.0 = the load cell's noise) per rank
        tried, index = rank.
    base
        The shared-profile fit it grew from (its residual is what the readings show
        beyond the shared family).
    """

    fit: FitResult
    rank: int
    cv_error: tuple[float, ...]
    base: FitResult


def grow_per_coil(
    fit: FitResult,
    measurements: Measurements,
    params: MaglevParameters | None = None,
    settings: GrowthSettings | None = None,
) -> GrowthResult:
    """Grow the shared profile by per-coil low-rank corrections where the readings support it.

    The model. Coil :math:`k`'s profile becomes
    :math:`P_k(u, g) = P(u, g) + \\sum_{j \\le r} \\alpha_{kj} Q_j(u, g)`, the rank-:math:`r`
    part of free per-coil corrections: a coil's bundle width, height or winding pitch
    changes its profile along a few shared directions (their derivative profiles), which
    no shared profile can hold.

    The estimate. In the profile space of :func:`fit_profile` (Fx, Fz, Q, times
    :math:`e^{\\lambda g}`), the readings' residual of ``fit`` for coil :math:`k` at
    clearance :math:`g_j` is :math:`(a_k c + b_k) C_{kj}(u)`; :math:`C_{kj}` is a cubic
    B-spline (knot ``settings.knot``) fitted by regularised least squares (curvature and
    ridge penalties), each component whitened by the load cell's noise. The coefficients
    of all coils, stacked, are truncated to rank :math:`r` by an SVD.

    The order. For every :math:`r = 0 \\ldots` ``max_rank``, ``folds``-fold cross-validation
    over the positions (each fold holds out every ``folds``-th position of every coil
    and clearance): fitted on the rest, truncated to :math:`r`, the held-out whitened
    residual's RMS. The rank with the least held-out error is chosen: the truth is never
    consulted. (The shared profile and the coil parameters stay those of ``fit``, fitted
    on all readings; the corrections are cross-validated given them.)
    """
    p = params if params is not None else MaglevParameters()
    cfg = settings if settings is not None else GrowthSettings()
    m = measurements
    model = fit.model
    n = int(p.n_coils)
    f, h, lam = float(p.force_depth), float(p.com_height), float(p.lam)
    gaps = np.asarray(model.gaps)

    def to_profile(w: FloatArray) -> FloatArray:
        y = np.array(w, dtype=np.float64)
        y[:, 2] += (f + m.pz + h) * y[:, 0]
        return np.asarray(y * np.exp(lam * m.pz)[:, None])

    resid = to_profile(m.wrench) - to_profile(fit.predict(m))
    sig = np.array(
        [m.sigma[0], m.sigma[1], math.hypot(m.sigma[2], (f + float(gaps.mean()) + h) * m.sigma[0])]
    ) * math.exp(lam * float(gaps.mean()))
    white = resid / sig
    u = model.coil_centres[m.coil] - m.px
    scale = fit.gains[m.coil] * m.command + fit.offsets[m.coil]
    lo = math.floor((u.min() - 3 * cfg.knot) / cfg.knot) * cfg.knot
    hi = math.ceil((u.max() + 3 * cfg.knot) / cfg.knot) * cfg.knot
    inner = np.linspace(lo, hi, round((hi - lo) / cfg.knot) + 1)
    knots = np.concatenate([[lo] * 3, inner, [hi] * 3])
    nb = knots.size - 4
    curv = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(nb - 2, nb), dtype=np.float64)
    pen = (curv.T @ curv).tocsc()
    eye = sp.identity(nb, format="csc", dtype=np.float64)
    pos_index = np.searchsorted(np.unique(m.px), m.px)
    groups = [[np.flatnonzero((m.coil == k) & (m.pz == g)) for g in gaps] for k in range(n)]
    # per (coil, clearance): the basis at its rows (sparse), once. Sparse products, SuperLU
    # and einsum only: no threaded BLAS, so a draw's result is the same to the last bit on
    # any number of threads (the sweep compares rows exactly)
    basis_of = [
        [BSpline.design_matrix(u[rows], knots, 3).tocsr() for rows in per] for per in groups
    ]

    def solve(train: BoolArray) -> FloatArray:
        """Per-coil coefficients (n, gaps·nb·3) from the readings where ``train``."""
        out = np.zeros((n, gaps.size, nb, 3))
        for k in range(n):
            for j, rows in enumerate(groups[k]):
                keep = train[rows]
                if not keep.any():
                    continue
                r = rows[keep]
                a = basis_of[k][j][np.flatnonzero(keep)].multiply(scale[r, None]).tocsr()
                ata = (a.T @ a).tocsc()
                tr = float(ata.diagonal().sum())
                normal = (
                    ata
                    + (cfg.regularisation * tr / float(pen.diagonal().sum())) * pen
                    + (cfg.ridge * tr / nb) * eye
                ).tocsc()
                sol = splu(normal).solve(np.asarray(a.T @ white[r]))
                seen = np.asarray(abs(a).sum(axis=0)).reshape(-1) > 0
                sol[~seen] = 0.0  # no readings under it: no correction
                out[k, j] = sol
        return out.reshape(n, -1)

    def truncations(coef: FloatArray, top: int) -> list[FloatArray]:
        """``coef`` projected on its top 0..top left singular vectors (Gram eigenvectors)."""
        gram = np.einsum("ik,jk->ij", coef, coef)
        _, vec = np.linalg.eigh(gram)  # ascending; n x n, n = coils
        vec = vec[:, ::-1]
        out = [np.zeros_like(coef)]
        for rank in range(1, top + 1):
            if rank >= n:
                out.append(coef)
                continue
            v = vec[:, :rank]
            proj = np.einsum("ir,jr->ij", v, v)
            out.append(np.einsum("ij,jk->ik", proj, coef))
        return out

    def held_sse(coef: FloatArray, held: BoolArray) -> float:
        c = coef.reshape(n, gaps.size, nb, 3)
        total = 0.0
        for k in range(n):
            for j, rows in enumerate(groups[k]):
                keep = held[rows]
                r = rows[keep]
                pred = np.asarray(basis_of[k][j][np.flatnonzero(keep)] @ c[k, j]) * scale[r, None]
                total += float(np.einsum("ij,ij->", white[r] - pred, white[r] - pred))
        return total

    top = n if cfg.max_rank is None else min(cfg.max_rank, n)
    sse = np.zeros(top + 1)
    for fold in range(cfg.folds):
        held = pos_index % cfg.folds == fold
        for rank, c in enumerate(truncations(solve(~held), top)):
            sse[rank] += held_sse(c, held)
    cv = np.sqrt(sse / (3 * m.readings))
    rank = int(np.argmin(cv))
    if rank == 0:
        return GrowthResult(fit, 0, tuple(float(v) for v in cv), fit)
    coef = truncations(solve(np.ones(m.readings, dtype=bool)), rank)[rank]
    coef = coef.reshape(n, gaps.size, nb, 3)
    ug = np.asarray(model.u)
    shared = np.asarray(model.values)[0]
    values = np.repeat(shared[None], n, axis=0)
    basis = BSpline.design_matrix(np.clip(ug, lo, hi), knots, 3).tocsr()
    for k in range(n):
        for j, g in enumerate(gaps):
            dfx, dfz, dq = (np.asarray(basis @ coef[k, j]) * sig).T * math.exp(-lam * g)
            values[k, 0, j] += dfx
            values[k, 1, j] += dfz
            values[k, 2, j] += dq + ug * dfz  # M = Q + u Fz
    grown = TabulatedModel(p, ug, gaps, values, model.coil_offsets, outside=model.outside)
    res = m.wrench - _predict(grown, fit.gains, fit.offsets, m)
    out = replace(
        fit,
        model=grown,
        residual_rms=np.array([_rms(res[:, q]) for q in range(3)], dtype=np.float64),
    )
    return GrowthResult(out, rank, tuple(float(v) for v in cv), fit)
