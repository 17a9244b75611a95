"""Per-coil growth of a shared-profile fit, where held-out readings support it.

:func:`~plants.maglev.fit.fit_profile` fits one profile that every coil shares; coils wound
a little differently (bundle width, height, winding pitch) differ from it along a few
shared directions. :func:`grow_per_coil` adds per-coil low-rank corrections and chooses
their rank by cross-validation over the positions; the truth is never consulted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline
from scipy.sparse.linalg import splu

from allocator.errors import ProblemError

from ._fit_checks import rms as _rms
from ._fit_result import FitResult
from ._fit_result import predict_readings as _predict
from .measurement import Measurements
from .params import MaglevParameters
from .tabulated import TabulatedModel

if TYPE_CHECKING:
    from allocator.arrays import FloatArray


BoolArray = np.ndarray[tuple[int], np.dtype[np.bool_]]

__all__ = ["GrowthResult", "GrowthSettings", "grow_per_coil"]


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

    Parameters
    ----------
    fit
        The shared-profile fit to grow (:func:`~plants.maglev.fit.fit_profile`).
    measurements
        The readings ``fit`` was fitted to.
    params
        Nominal device parameters (default :class:`MaglevParameters`), as given to
        :func:`~plants.maglev.fit.fit_profile`.
    settings
        Knot, penalties, folds and the largest rank (default :class:`GrowthSettings`).

    Returns
    -------
    GrowthResult
        The grown fit (``fit`` itself when rank 0 wins), the chosen rank and the held-out
        error of every rank tried.
    """
    p = params if params is not None else MaglevParameters()
    cfg = settings if settings is not None else GrowthSettings()
    m = measurements
    model = fit.model
    f, h, lam = float(p.force_depth), float(p.com_height), float(p.lam)
    gaps = np.asarray(model.gaps)

    resid = _to_profile(m.wrench, m, f, h, lam) - _to_profile(fit.predict(m), m, f, h, lam)
    sig = np.array(
        [m.sigma[0], m.sigma[1], math.hypot(m.sigma[2], (f + float(gaps.mean()) + h) * m.sigma[0])]
    ) * math.exp(lam * float(gaps.mean()))
    u = model.coil_centres[m.coil] - m.px
    lo = math.floor((u.min() - 3 * cfg.knot) / cfg.knot) * cfg.knot
    hi = math.ceil((u.max() + 3 * cfg.knot) / cfg.knot) * cfg.knot
    inner = np.linspace(lo, hi, round((hi - lo) / cfg.knot) + 1)
    knots = np.concatenate([[lo] * 3, inner, [hi] * 3])
    corr = _Corrections.build(int(p.n_coils), fit, m, cfg, gaps, knots, u, resid / sig)
    n, nb = corr.n, corr.nb
    pos_index = np.searchsorted(np.unique(m.px), m.px)
    top = n if cfg.max_rank is None else min(cfg.max_rank, n)
    sse = np.zeros(top + 1)
    for fold in range(cfg.folds):
        held = pos_index % cfg.folds == fold
        for rank, c in enumerate(_truncations(corr.solve(~held), top)):
            sse[rank] += corr.held_sse(c, held)
    cv = np.sqrt(sse / (3 * m.readings))
    rank = int(np.argmin(cv))
    if rank == 0:
        return GrowthResult(fit, 0, tuple(float(v) for v in cv), fit)
    coef = _truncations(corr.solve(np.ones(m.readings, dtype=bool)), rank)[rank]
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


def _to_profile(w: FloatArray, m: Measurements, f: float, h: float, lam: float) -> FloatArray:
    """Readings (r, 3) in the profile space: Fx, Fz, Q = Ty + (f + g + h) Fx, times e^{λg}."""
    y = np.array(w, dtype=np.float64)
    y[:, 2] += (f + m.pz + h) * y[:, 0]
    return np.asarray(y * np.exp(lam * m.pz)[:, None])


@dataclass(frozen=True)
class _Corrections:
    """The per-coil correction splines' least squares, on a subset of the readings.

    Per (coil, clearance): the B-spline basis at its readings times the command scale
    :math:`a_k c + b_k`, and the whitened residual it is fitted to.
    """

    n: int
    gaps: FloatArray
    nb: int
    groups: list[list[np.ndarray]]
    basis_of: list[list[sp.csr_matrix]]
    scale: FloatArray
    white: FloatArray
    pen: sp.csc_matrix
    eye: sp.csc_matrix
    cfg: GrowthSettings

    @classmethod
    def build(
        cls,
        n: int,
        fit: FitResult,
        m: Measurements,
        cfg: GrowthSettings,
        gaps: FloatArray,
        knots: FloatArray,
        u: FloatArray,
        white: FloatArray,
    ) -> _Corrections:
        """The bases and penalties of ``fit``'s readings ``m`` of ``n`` coils on ``knots``."""
        nb = knots.size - 4
        curv = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(nb - 2, nb), dtype=np.float64)
        pen = (curv.T @ curv).tocsc()
        eye = sp.identity(nb, format="csc", dtype=np.float64)
        groups = [[np.flatnonzero((m.coil == k) & (m.pz == g)) for g in gaps] for k in range(n)]
        # per (coil, clearance): the basis at its rows (sparse), once. Sparse products,
        # SuperLU and einsum only: no threaded BLAS, so a draw's result is the same to the
        # last bit on any number of threads (the sweep compares rows exactly)
        basis_of = [
            [BSpline.design_matrix(u[rows], knots, 3).tocsr() for rows in per] for per in groups
        ]
        scale = fit.gains[m.coil] * m.command + fit.offsets[m.coil]
        return cls(n, gaps, nb, groups, basis_of, scale, white, pen, eye, cfg)

    def solve(self, train: BoolArray) -> FloatArray:
        """Per-coil coefficients (n, gaps·nb·3) from the readings where ``train``."""
        n, gaps, nb, cfg, pen, eye = self.n, self.gaps, self.nb, self.cfg, self.pen, self.eye
        scale, white = self.scale, self.white
        out = np.zeros((n, gaps.size, nb, 3))
        for k in range(n):
            for j, rows in enumerate(self.groups[k]):
                keep = train[rows]
                if not keep.any():
                    continue
                r = rows[keep]
                a = self.basis_of[k][j][np.flatnonzero(keep)].multiply(scale[r, None]).tocsr()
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

    def held_sse(self, coef: FloatArray, held: BoolArray) -> float:
        """The whitened residual's sum of squares on the readings where ``held``."""
        c = coef.reshape(self.n, self.gaps.size, self.nb, 3)
        scale, white = self.scale, self.white
        total = 0.0
        for k in range(self.n):
            for j, rows in enumerate(self.groups[k]):
                keep = held[rows]
                r = rows[keep]
                pred = (
                    np.asarray(self.basis_of[k][j][np.flatnonzero(keep)] @ c[k, j]) * scale[r, None]
                )
                total += float(np.einsum("ij,ij->", white[r] - pred, white[r] - pred))
        return total


def _truncations(coef: FloatArray, top: int) -> list[FloatArray]:
    """``coef`` projected on its top 0..top left singular vectors (Gram eigenvectors)."""
    n = coef.shape[0]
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
