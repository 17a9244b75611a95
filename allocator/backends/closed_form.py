"""Closed-form weighted minimum-norm allocation (seed 000, eq. 16).

.. math::

    i = D \\Gamma^\\top (\\Gamma D \\Gamma^\\top)^{-1} w, \\qquad D = \\mathrm{diag}(d)

the unique minimiser of :math:`i^\\top D^{-1} i` subject to :math:`\\Gamma i = w` when
:math:`\\Gamma D \\Gamma^\\top` is non-singular (coils with :math:`d_k = 0` get
:math:`i_k = 0` because their column of :math:`D\\Gamma^\\top` is zero). No iterations, no
warm start; limits are *checked*, never enforced: a violated limit gives status
``"limits_violated"`` and the size of the violation, never a clipped current.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence

import numpy as np

from .._compiled import NATIVE as _NATIVE
from ..arrays import FloatArray
from ..errors import ProblemError, SingularProblem
from ..problem import AllocationProblem
from ..result import AllocationResult, Status
from ._judge import CLOSED_FORM_WRENCH_RTOL, judge
from ._spec import SettingsSpec

__all__ = [
    "ClosedFormBackend",
    "batch_currents",
    "closed_form_currents",
    "currents_and_error",
    "floor_clear",
    "gram_singularity",
    "met_unbounded",
    "min_norm",
    "solve_one",
    "verdict",
]

#: Smallest accepted det(M) / prod(diag(M)) of the weighted Gram matrix M = Γ D Γᵀ.
#: This "Hadamard ratio" is the determinant of the correlation matrix of M: 1 for
#: orthogonal rows, 0 for singular M, and insensitive to the units of the rows.
SINGULARITY_RATIO = 1e-12

#: Relative wrench tolerance of the closed form (the judge's, see
#: :mod:`allocator.backends._judge`).
WRENCH_TOL = CLOSED_FORM_WRENCH_RTOL

_max = np.maximum.reduce
_min = np.minimum.reduce
_abs = np.abs
_vdot = np.vdot
_INF = float("inf")


def gram_singularity(gram: FloatArray) -> FloatArray:
    """Hadamard ratio det(M)/prod(diag(M)) of one or a stack of Gram matrices.

    Returns 0 where a diagonal entry is 0 (a wrench component no active coil reaches).

    .. math:: h(M) = \\det M / \\textstyle\\prod_j M_{jj} \\in [0, 1]

    (1 for a diagonal :math:`M`, 0 for a singular one; Hadamard's inequality).

    Parameters
    ----------
    gram : ndarray, shape (m, m) or (k, m, m)
        Symmetric positive semi-definite matrices :math:`\\Gamma D \\Gamma^\\top`.

    Returns
    -------
    ndarray
        :math:`h` per matrix, shape () or (k,).
    """
    diag = np.diagonal(gram, axis1=-2, axis2=-1)
    prod = np.prod(diag, axis=-1)
    det = np.linalg.det(gram)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(prod > 0, det / np.where(prod > 0, prod, 1.0), 0.0)
    return np.asarray(ratio, dtype=np.float64)


def floor_clear(gam: FloatArray, scale: FloatArray, d: FloatArray, floor: float) -> bool:
    """Whether :math:`\\sigma_{min}(S \\Gamma D^{1/2}) \\ge` ``floor`` holds clearly.

    .. math:: S \\Gamma D \\Gamma^\\top S - f^2 I \\succ 0

    by a Cholesky factorisation in C (:mod:`allocator._native`) whose every pivot must
    exceed 1e-8 times the largest diagonal entry of :math:`S\\Gamma D\\Gamma^\\top S`.
    ``True`` only where any other factorisation of the same matrix (LAPACK's, whose
    pivots differ by rounding) succeeds too; ``False`` where it is not clear, where a
    value is not finite, or without the extension: the caller's own test then decides.
    A schedule's rank test (the planar one's σ_min floor) calls it first.

    Parameters
    ----------
    gam : ndarray, shape (m, a)
        :math:`\\Gamma` of the active coils, m <= 8 (any strides).
    scale : ndarray, shape (m,)
        The row scale :math:`S` (a diagonal).
    d : ndarray, shape (a,)
        The weights :math:`d`.
    floor : float
        :math:`f` [the units of :math:`S\\Gamma`], >= 0.

    Returns
    -------
    bool
        ``True``: the floor holds, clearly; ``False``: undecided here.
    """
    if _NATIVE is None:
        return False
    return bool(_NATIVE.floor_clear(gam, scale, d, float(floor) ** 2))


def _cofactor3(
    m00: float,
    m01: float,
    m02: float,
    m11: float,
    m12: float,
    m22: float,
    w0: float,
    w1: float,
    w2: float,
) -> tuple[tuple[float, float, float] | None, float]:
    """3 × 3 symmetric solve by cofactors (far cheaper than LAPACK at this size).

    Returns ``(λ, ratio)`` with the Hadamard ratio det(M)/prod(diag(M)); ``λ`` is None
    when the ratio is not above :data:`SINGULARITY_RATIO` (NaN included).
    """
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    det = m00 * c00 + m01 * c01 + m02 * c02
    prod = m00 * m11 * m22
    ratio = det / prod if prod > 0.0 else 0.0
    if not ratio > SINGULARITY_RATIO:
        return None, ratio
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    return (
        (c00 * w0 + c01 * w1 + c02 * w2) / det,
        (c01 * w0 + c11 * w1 + c12 * w2) / det,
        (c02 * w0 + c12 * w1 + c22 * w2) / det,
    ), ratio


def _solve3(gram: FloatArray, w: FloatArray) -> tuple[FloatArray | None, float]:
    """:func:`_cofactor3` of a (3, 3) Gram array and w (3,)."""
    (m00, m01, m02), (_, m11, m12), (_, _, m22) = gram.tolist()
    lam, ratio = _cofactor3(m00, m01, m02, m11, m12, m22, *w.tolist())
    return (None if lam is None else np.array(lam)), ratio


def solve_one(
    cols: Sequence[Sequence[float]], d: Sequence[float], w: Sequence[float]
) -> list[float] | None:
    """Eq. 16 of one 3-component sample on Python floats: :func:`min_norm` made fast.

    ``cols`` are the a columns of Γ, ``d`` their weights, ``w`` the wrench. Returns the
    a currents, or ``None`` when the (unequilibrated) Hadamard ratio test fails or a
    value overflows: then :func:`min_norm` decides, on the equilibrated data (the
    ratio is invariant under row and weight scaling, so both tests agree wherever no
    value overflows). Per-sample paths use it where numpy's per-call overhead would
    dominate the arithmetic.

    Parameters
    ----------
    cols : list of tuple of float
        The a columns :math:`(F_x, F_z, T_y)` of Γ.
    d : list of float
        Their weights.
    w : list of float
        The wrench (3 components).

    Returns
    -------
    list of float or None
        The a currents [A], or ``None`` (see above).
    """
    if _NATIVE is not None:  # the same operations in C, bit for bit (allocator/_c/native.c)
        out = _NATIVE.solve3(cols, d, w, SINGULARITY_RATIO, WRENCH_TOL)
        if out is not NotImplemented:  # (anything but lists or tuples of floats: below)
            return out
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    for (gx, gz, gt), dk in zip(cols, d, strict=True):
        dgx, dgz, dgt = dk * gx, dk * gz, dk * gt
        m00 += dgx * gx
        m01 += dgx * gz
        m02 += dgx * gt
        m11 += dgz * gz
        m12 += dgz * gt
        m22 += dgt * gt
    lam, _ratio = _cofactor3(m00, m01, m02, m11, m12, m22, w[0], w[1], w[2])
    if lam is None:
        return None
    l0, l1, l2 = lam
    i = []
    rx = rz = rt = 0.0
    for (gx, gz, gt), dk in zip(cols, d, strict=True):
        ik = dk * (gx * l0 + gz * l1 + gt * l2)
        i.append(ik)
        rx += gx * ik
        rz += gz * ik
        rt += gt * ik
    w0, w1, w2 = w
    err = max(abs(rx - w0), abs(rz - w1), abs(rt - w2))
    # the judge's common case (NaN fails it): ‖Γi − w‖∞ <= ε ‖w‖∞
    if not err <= WRENCH_TOL * max(abs(w0), abs(w1), abs(w2)):
        return None
    return i


def min_norm(gam: FloatArray, d: FloatArray, rhs: FloatArray) -> FloatArray:
    """Eq. 16 for k problems and r right-hand sides: the one copy of the m × m solve.

    .. math::

        X_j = D_j \\Gamma_j^\\top (\\Gamma_j D_j \\Gamma_j^\\top)^{-1} R_j, \\qquad j = 1..k

    with Γ (k, m, a), d (k, a) and R (k, m, r); returns X (k, a, r). ``R = w`` gives
    the currents, ``R = I`` the commutation matrix :math:`T(p)` of
    :meth:`allocator.Plan.table`.

    Eq. 16 is invariant under :math:`\\Gamma \\to C^{-1}\\Gamma,\\ R \\to C^{-1} R` and
    :math:`d \\to d / \\max d`, so the singularity test and the solve run on the
    equilibrated data (C the largest :math:`|\\Gamma|` of each row): weights of 1e-200
    or Γ of 1e200 are not called singular, and no Gram entry overflows. For m = 3 the
    Gram matrices are inverted by cofactors (:func:`_cofactor3`, vectorised over k in
    :func:`_inverse3`), otherwise by LAPACK.

    Parameters
    ----------
    gam : ndarray, shape (k, m, a)
        :math:`\\Gamma_j`.
    d : ndarray, shape (k, a)
        The weights :math:`d_j`.
    rhs : ndarray, shape (k, m, r)
        The right-hand sides :math:`R_j`.

    Returns
    -------
    ndarray, shape (k, a, r)
        :math:`X_j`.

    Raises
    ------
    SingularProblem
        The Hadamard ratio of the equilibrated :math:`\\Gamma D \\Gamma^\\top` of a
        sample is at most :data:`SINGULARITY_RATIO`.
    """
    # a demand beyond float64 overflows in the equilibration or the solve: the callers
    # find the non-finite currents and raise a typed error naming the wrench, so
    # numpy's RuntimeWarnings would only repeat it
    with np.errstate(over="ignore", invalid="ignore"):
        return _min_norm(gam, d, rhs)


def _min_norm(gam: FloatArray, d: FloatArray, rhs: FloatArray) -> FloatArray:
    """:func:`min_norm` without the warning filter."""
    k, m, _ = gam.shape
    if k == 1 and m != 3 and rhs.shape[2] == 1:
        one = _min_norm_one(gam[0], d[0], rhs[0, :, 0])
        if one is not None:
            return one[None, :, None]
    if m == 3 and (k > 1 or rhs.shape[2] > 1):
        got = _as_given3(gam, d, rhs)
        if got is not None:
            return np.asarray(got[0].transpose(2, 0, 1))
    c = np.max(np.abs(gam), axis=2)
    c = np.where(c > 0.0, c, 1.0)
    dmax = np.max(d, axis=1, keepdims=True)
    ge = gam / c[:, :, None]
    gd = ge * (d / np.where(dmax > 0.0, dmax, 1.0))[:, None, :]
    re = rhs / c[:, :, None]
    if m == 3:  # cofactors, vectorised over k (LAPACK's per-matrix calls cost far more)
        if k == 1 and rhs.shape[2] == 1:
            gram1 = gd[0] @ ge[0].T
            lam3, r3 = _solve3(gram1, re[0, :, 0])
            if lam3 is not None:
                return np.asarray((lam3 @ gd[0])[None, :, None], dtype=np.float64)
            ratio = np.array([r3])
        else:
            gt = np.ascontiguousarray(ge.transpose(1, 2, 0))
            dgt = np.ascontiguousarray(gd.transpose(1, 2, 0))
            x, ratio = _batch3(gt, dgt, np.ascontiguousarray(re.transpose(1, 2, 0)))
            if bool((ratio > SINGULARITY_RATIO).all()):
                return np.ascontiguousarray(x.transpose(2, 0, 1))
    else:
        gram = gd @ ge.transpose(0, 2, 1)
        ratio = gram_singularity(gram)
    bad = ~(ratio > SINGULARITY_RATIO)
    if bad.any():
        j = int(np.argmax(bad))
        where = "" if k == 1 else f" of sample {j}"
        raise SingularProblem(
            f"effectiveness/weights: Γ D Γᵀ{where} is singular (det/prod(diag) = "
            f"{ratio[j]:.3g} <= {SINGULARITY_RATIO:g}); the active coils cannot produce "
            f"every wrench component (weights = {np.array2string(d[j], precision=3)})"
        )
    lam_g = np.linalg.solve(gram, re)
    return np.asarray(gd.transpose(0, 2, 1) @ lam_g, dtype=np.float64)


def _min_norm_one(gam: FloatArray, d: FloatArray, w: FloatArray) -> FloatArray | None:
    """:func:`min_norm` of one problem Γ (m, a), d (a,), w (m,) with m != 3: the same
    equilibration, Gram matrix, Hadamard ratio and LAPACK solve on 2-D arrays (no
    stacked broadcasting, whose set-up costs more than the arithmetic at this size).

    ``None`` when the ratio test fails (NaN included) or a row of Γ or every weight is
    0: :func:`min_norm` then decides and words the error.
    """
    c = _max(_abs(gam), axis=1)
    dmax = float(_max(d))
    if not (float(_min(c)) > 0.0 and dmax > 0.0):
        return None
    ge = gam / c[:, None]
    gd = ge * (d / dmax)
    gram = gd @ ge.T
    prod = float(np.prod(np.diagonal(gram)))
    if not prod > 0.0:
        return None
    ratio = float(np.linalg.det(gram)) / prod
    if not ratio > SINGULARITY_RATIO:
        return None
    return np.asarray(gd.T @ np.linalg.solve(gram, w / c), dtype=np.float64)


def _batch3(gt: FloatArray, dgt: FloatArray, rt: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`_cofactor3` vectorised over k, in the layout (·, ·, k).

    ``gt`` (3, a, k) is Γ, ``dgt`` (3, a, k) is Γ D and ``rt`` (3, r, k) the
    right-hand sides; returns X (a, r, k) and the Hadamard ratios (k,). Every operation
    is a contiguous vector over the samples (numpy's loops over a short last axis cost
    far more than the arithmetic).
    """
    m00, m01, m02, m11, m12, m22 = (
        np.einsum("ak,ak->k", dgt[i], gt[j])
        for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    )
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    det = m00 * c00 + m01 * c01 + m02 * c02
    prod = m00 * m11 * m22
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(prod > 0.0, det / np.where(prod > 0.0, prod, 1.0), 0.0)
        inv_det = 1.0 / det
    w0, w1, w2 = rt[0], rt[1], rt[2]  # (r, k) each
    l0 = (c00 * w0 + c01 * w1 + c02 * w2) * inv_det
    l1 = (c01 * w0 + c11 * w1 + c12 * w2) * inv_det
    l2 = (c02 * w0 + c12 * w1 + c22 * w2) * inv_det
    x = dgt[0][:, None, :] * l0
    x += dgt[1][:, None, :] * l1
    x += dgt[2][:, None, :] * l2
    return x, ratio


def _as_given3(
    gam: FloatArray, d: FloatArray, rhs: FloatArray
) -> tuple[FloatArray, FloatArray] | None:
    """:func:`_batch3` on the data as given: X (a, r, k) and Γ in (3, a, k), or ``None``.

    The Hadamard ratio is invariant under row and weight scaling, so the equilibration
    of :func:`min_norm` is needed only where a value overflows or the test fails: then
    ``None``, and the caller takes the equilibrated path (which decides and reports).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        gt = np.ascontiguousarray(gam.transpose(1, 2, 0))
        x, ratio = _batch3(gt, gt * d.T, np.ascontiguousarray(rhs.transpose(1, 2, 0)))
    if bool((ratio > SINGULARITY_RATIO).all()) and bool(np.isfinite(x).all()):
        return x, gt
    return None


def currents_and_error(
    gam: FloatArray, d: FloatArray, w: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Eq. 16 for k samples and its wrench error: i (k, a) and Γi − w (k, m).

    :func:`min_norm` with one right-hand side; for m = 3 the error is formed in the
    same (·, k) layout as the solve.

    Parameters
    ----------
    gam : ndarray, shape (k, m, a)
        :math:`\\Gamma` of the active coils.
    d : ndarray, shape (k, a)
        Their weights.
    w : ndarray, shape (k, m)
        The wrenches.

    Returns
    -------
    currents : ndarray, shape (k, a)
    error : ndarray, shape (k, m)
        :math:`\\Gamma i - w`.
    """
    if gam.shape[1] == 3:
        got = _as_given3(gam, d, w[:, :, None])
        if got is not None:
            x, gt = got
            it = x[:, 0, :]  # (a, k)
            err = np.einsum("mak,ak->mk", gt, it) - w.T
            return it.T, err.T
    i = min_norm(gam, d, w[:, :, None])[:, :, 0]
    return i, np.einsum("kma,ka->km", gam, i) - w


def closed_form_currents(gam: FloatArray, w: FloatArray, d: FloatArray) -> FloatArray:
    """Eq. 16 for one problem (:func:`min_norm` with k = 1).

    Parameters
    ----------
    gam : ndarray
        :math:`\\Gamma`, shape (m, n) or (k, m, n).
    w : ndarray
        The wrench (m,) or wrenches (k, m).
    d : ndarray
        The weights (n,) or (k, n).

    Returns
    -------
    ndarray
        :math:`i = D\\Gamma^\\top(\\Gamma D\\Gamma^\\top)^{-1} w`, (n,) or (k, n) [A].
    """
    return min_norm(gam[None], d[None], w[None, :, None])[0, :, 0]


def batch_currents(gam: FloatArray, w: FloatArray, d: FloatArray) -> FloatArray:
    """Eq. 16 for k problems at once: Γ (k, m, n), w (k, m), d (k, n) -> i (k, n).

    Parameters
    ----------
    gam : ndarray
        :math:`\\Gamma`, shape (m, n) or (k, m, n).
    w : ndarray
        The wrench (m,) or wrenches (k, m).
    d : ndarray
        The weights (n,) or (k, n).

    Returns
    -------
    ndarray
        :math:`i = D\\Gamma^\\top(\\Gamma D\\Gamma^\\top)^{-1} w`, (n,) or (k, n) [A].
    """
    return min_norm(gam, d, w[..., None])[..., 0]


def met_unbounded(gam: FloatArray, w: FloatArray, d: FloatArray, i: FloatArray) -> bool:
    r"""True when :func:`verdict` of eq. 16's currents ``i`` without bounds or cone is
    surely ``"optimal"``: ``i`` finite, exactly 0 on the coils with weight 0, and
    :math:`\lVert\Gamma i - w\rVert_\infty \le` :data:`WRENCH_TOL`
    :math:`\lVert w\rVert_\infty` (the judge's common case, on Python floats).

    ``False`` means only "ask :func:`verdict`", which decides and words the status.

    Parameters
    ----------
    gam : ndarray, shape (m, n)
        :math:`\Gamma` [N/A, N·m/A].
    w : ndarray, shape (m,)
        The wrench [N, N·m].
    d : ndarray, shape (n,)
        The weights :math:`d_k \in [0, 1]`.
    i : ndarray, shape (n,)
        Eq. 16's currents [A].

    Returns
    -------
    bool
        True when all three tests pass; False when any fails (a NaN or ±inf entry of
        ``i`` or of the residual included).
    """
    il = i.tolist()
    r = (gam.dot(i) - w).tolist()
    tot = sum(il) + sum(r)  # NaN or ±inf when an entry is (max() would skip a NaN)
    if not tot - tot == 0.0:
        return False
    for dk, ik in zip(d.tolist(), il, strict=True):
        if dk == 0.0 and ik != 0.0:
            return False
    return max(map(abs, r)) <= WRENCH_TOL * max(map(abs, w.tolist()))


def verdict(
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    i: FloatArray,
    power: tuple[FloatArray, float] | None,
) -> tuple[Status, str]:
    """Status and message of eq. 16's currents ``i`` (the judge, wrench tolerance
    :data:`WRENCH_TOL`): ``"limits_violated"`` when they break a limit (checked, never
    enforced), ``"solver_failed"`` when they miss the demand (Γ D Γᵀ ill-conditioned),
    else ``"optimal"``; :class:`~allocator.ProblemError` naming ``wrench`` when they
    overflow.

    Parameters
    ----------
    gam : ndarray, shape (m, n)
        :math:`\\Gamma`.
    w : ndarray, shape (m,)
        The wrench.
    d : ndarray, shape (n,)
        The weights.
    lo, hi : ndarray, shape (n,)
        Current bounds [A].
    i : ndarray, shape (n,)
        Eq. 16's currents.
    power : tuple of (ndarray, float) or None
        The ohmic cone :math:`(R, P_{max})`.

    Returns
    -------
    status : str
    message : str

    Raises
    ------
    ProblemError
        Naming ``wrench`` when the currents overflow.
    """
    if not bool(np.isfinite(i).all()):
        # (the judge would call these "limits broken"; the inputs are finite and Γ D Γᵀ
        # regular, so the demand overflows: the constrained backends raise the same)
        raise ProblemError(
            f"wrench: eq. 16's currents overflow float64 (wrench {w.tolist()}, largest "
            f"|Γ| {float(np.max(np.abs(gam))):.3g}): the demand is beyond any representable "
            "current"
        )
    v = judge(gam, w, d, lo, hi, i, power, WRENCH_TOL)
    if not v.limits_hold:
        return (
            "limits_violated",
            f"eq. 16 breaks the limits: {v.message}; use a constrained backend",
        )
    if not v.met:
        with np.errstate(over="ignore", invalid="ignore"):
            reached = gam @ i
        if not bool(np.isfinite(reached).all()):
            # finite currents whose wrench Γi overflows: the demand, not the solve, is at fault
            raise ProblemError(
                f"wrench: the wrench of eq. 16's currents overflows float64 (wrench "
                f"{w.tolist()}, largest |i| {float(np.max(np.abs(i))):.3g} A): the demand is "
                "beyond any representable wrench"
            )
        return "solver_failed", f"eq. 16 misses the demand: {v.message}; Γ D Γᵀ ill-conditioned"
    return "optimal", ""


class ClosedFormBackend:
    """Registry backend ``"closed-form"``: eq. 16, limits checked but not enforced.

    Parameters
    ----------
    **settings
        None are accepted (eq. 16 has no settings).

    Raises
    ------
    TypeError
        Any setting, in the wording of every backend
        (:func:`~allocator.backends._settings.check_settings`).
    """

    name = "closed-form"
    # capabilities (see allocator.backends.Capabilities)
    bounds = False  # limits are checked (status "limits_violated"), never enforced
    cones = False  # the power limit too: checked, not enforced
    warm_start = False
    updatable = False
    refine_wls = False
    detects_infeasibility = False
    polish_eq = False
    objectives: tuple[str, ...] = ("loss", "thermal")  # thermal: eq. 16 with d_k / R_k
    direction = False

    @classmethod
    def settings_spec(cls, solver: str | None, settings: Mapping[str, object]) -> SettingsSpec:
        """None: eq. 16 has no settings.

        Parameters
        ----------
        solver : str or None
            The solver: the part of the registry name after ``":"`` (None for a bare
            name). Only the backends over several solvers (cvxpy, qpsolvers) read it.
        settings : Mapping[str, object]
            The settings given. Only qpsolvers reads them (a solver's table may depend
            on one, as proxqp's on ``backend``).

        Returns
        -------
        SettingsSpec
            The empty set of names (every setting is unknown).
        """
        return SettingsSpec(frozenset())

    def __init__(self, **settings: object) -> None:
        if settings:
            from ._settings import check_settings

            check_settings(self.name, settings, spec=self.settings_spec(None, settings))

    def solve_sample(
        self,
        gam: FloatArray,
        w: FloatArray,
        d: FloatArray,
        lo: FloatArray | None,
        hi: FloatArray | None,
        check: bool = True,
    ) -> tuple[FloatArray, int | None] | None:
        r"""Eq. 16 for one 3-component sample of ``Allocator.solve_arrays``, or ``None``.

        ``None`` (take :meth:`solve` with its full checks and statuses) unless: the
        shapes fit with m = 3, :math:`0 \le d \le 1` (on a Python list; a NaN that
        slips past it reaches the tests below), Γ and w are finite (one ``vdot`` each,
        with ``check``), the Hadamard ratio of :math:`\Gamma D \Gamma^\top` is above
        :data:`SINGULARITY_RATIO`, :math:`\lVert\Gamma i - w\rVert_2 \le`
        :data:`WRENCH_TOL` :math:`\lVert w\rVert_2/\sqrt 3` (stricter than the
        ∞-norm test of :meth:`solve`), and every given bound holds exactly
        (a NaN or crossed bound fails it). The currents are then
        those of :meth:`solve` with status ``"optimal"``.

        Parameters
        ----------
        gam : ndarray, shape (m, n)
            :math:`\Gamma`.
        w : ndarray, shape (m,)
            The wrench.
        d : ndarray, shape (n,)
            The weights :math:`d`.
        lo, hi : ndarray or None
            Current bounds (n,) [A]; ``None``: unbounded.
        check : bool, optional
            Run the value checks (finite Γ and w, :math:`0 \le d \le 1`).

        Returns
        -------
        tuple of (ndarray, int or None), or None
            The currents (n,) [A] and the iterations, or ``None`` to take the generic path.
        """
        shape = gam.shape
        if (
            len(shape) != 2
            or shape[0] != 3
            or w.shape != (3,)
            or d.shape != shape[1:]
            or (lo is not None and lo.shape != d.shape)
            or (hi is not None and hi.shape != d.shape)
        ):
            return None
        dl = d.tolist()
        if not (min(dl, default=-1.0) >= 0.0 and max(dl) <= 1.0):
            return None
        ww = float(w.dot(w))
        if check and not ww + float(_vdot(gam, gam)) < _INF:
            return None
        gd = gam * d
        lam, _ratio = _solve3(gd @ gam.T, w)
        if lam is None:
            return None
        i = lam @ gd
        r = gam @ i - w
        if not float(r.dot(r)) <= WRENCH_TOL**2 * ww / 3.0:
            return None
        if lo is not None and not _max(lo - i) <= 0.0:
            return None
        if hi is not None and not _max(i - hi) <= 0.0:
            return None
        return i, None

    def solve(
        self, problem: AllocationProblem, *, mode: str = "priority", gamma: float = 1e6
    ) -> AllocationResult:
        """Solve ``problem`` by eq. 16 (``mode`` and ``gamma`` do not apply).

        The status is the judge's (:func:`~allocator.backends._judge.judge`, wrench
        tolerance :data:`WRENCH_TOL` relative): ``"limits_violated"`` when eq. 16 breaks
        a limit, ``"solver_failed"`` when its residual is too large (an ill-conditioned
        Γ D Γᵀ), else ``"optimal"``.

        Parameters
        ----------
        problem : AllocationProblem
            The validated problem.
        mode : {"priority", "wls"}, optional
            Priority (wrench, then loss) or the weighted sum of the two.
        gamma : float, optional
            The wrench weight :math:`\\gamma` of ``"wls"``.

        Returns
        -------
        AllocationResult
        """
        t0 = time.perf_counter()
        i = closed_form_currents(problem.effectiveness, problem.wrench, problem.weights)
        elapsed = time.perf_counter() - t0
        res = AllocationResult(problem, i, "optimal", self.name, solve_time_s=elapsed)
        lim = problem.limits
        power = None
        if lim is not None and lim.max_power is not None and lim.resistance is not None:
            r = np.broadcast_to(lim.resistance, i.shape)
            power = (np.asarray(r, dtype=np.float64), float(lim.max_power))
        res.status, res.message = verdict(
            problem.effectiveness,
            problem.wrench,
            problem.weights,
            problem.lower,
            problem.upper,
            i,
            power,
        )
        return res
