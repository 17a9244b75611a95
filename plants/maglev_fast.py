"""Fast paths for the maglev commutation: one sample in pure Python, trajectories batched.

A :class:`MaglevCommutator` is built once per scheme (``act.commutator(n_active)``): it
validates the structure then, so a sample only checks finiteness and the stroke. Both
paths compute exactly the model of :class:`~plants.maglev_linear.LinearMaglevActuator`
(same θ handling, same coil offsets) and eq. 16, restricted to the ``n`` active coils:

.. math::

    M = \\Gamma_\\alpha D_\\alpha \\Gamma_\\alpha^\\top \\;(3\\times3), \\qquad
    i_\\alpha = D_\\alpha \\Gamma_\\alpha^\\top M^{-1} w

with :math:`M^{-1}` from its cofactors. At θ = 0 with nominal coil positions the
neighbouring coils are exactly 270° apart electrically, so every force entry is
:math:`\\pm K e^{-\\lambda p_z}\\sin\\varphi` or :math:`\\pm K e^{-\\lambda p_z}\\cos\\varphi`
of one angle φ and the batched path evaluates two trigonometric functions per sample.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from allocator._validate import FloatArray
from allocator.backends.closed_form import SINGULARITY_RATIO
from allocator.errors import OutOfStroke, ProblemError, SingularProblem

from ._checks import as_count, as_pose, as_real_array, as_sample_vector, as_scalar, check_instance

if TYPE_CHECKING:
    from .maglev_linear import LinearMaglevActuator

__all__ = ["MaglevCommutator"]

# (sin, cos) of φ − 3π/2·j in terms of (s, c) = (sin φ, cos φ): period 4 in j
_CHUNK = 4096  # samples per block of the batched path (fits the working set in cache)
_QUAD = (((1, 0), (0, 1)), ((0, 1), (-1, 0)), ((-1, 0), (0, -1)), ((0, -1), (1, 0)))
_NDARRAY, _F64, _F64S, _SHAPE3 = np.ndarray, np.dtype(np.float64), np.float64, (3,)


def _wrench3(wrench: object) -> tuple[float, float, float]:
    """``[Fx, Fz, Ty]`` as three Python floats (not checked for finiteness).

    A float64 array of shape (3,) or a tuple/list of three floats takes a type test;
    anything else goes through the full coercion (complex, strings, ``None``, wrong
    shapes refused with :class:`~allocator.ProblemError` naming ``wrench``).
    """
    tp = type(wrench)
    if tp is _NDARRAY and wrench.dtype is _F64 and wrench.shape == _SHAPE3:  # type: ignore[attr-defined]
        wx, wz, wt = wrench.tolist()  # type: ignore[attr-defined]
        return wx, wz, wt
    if (tp is tuple or tp is list) and len(wrench) == 3:  # type: ignore[arg-type]
        wx, wz, wt = wrench  # type: ignore[misc]
        if type(wx) is float and type(wz) is float and type(wt) is float:
            return wx, wz, wt
    if wrench is None:
        raise ProblemError("wrench: a value is required, got None")
    arr = as_real_array(wrench, "wrench", allow_inf=True)
    if arr.shape != _SHAPE3:
        raise ProblemError(
            f"wrench: expected 3 numbers [Fx, Fz, Ty] (shape (3,)), got shape {arr.shape}: "
            f"{wrench!r}"
        )
    wx, wz, wt = arr.tolist()
    return wx, wz, wt


class MaglevCommutator:
    """Persistent closed-form commutation of one scheme (the real-time path).

    Parameters
    ----------
    actuator
        The model (its parameters and coil centres, including calibration offsets, are
        read once).
    n_active
        Number of active coils (5..10).
    """

    def __init__(self, actuator: LinearMaglevActuator, n_active: int) -> None:
        from .maglev_linear import LinearMaglevActuator

        check_instance(actuator, LinearMaglevActuator, "actuator")
        sch = actuator.scheme(n_active)
        p = actuator.params
        self.scheme = sch
        self.n_coils = actuator.n_coils
        self.n_active = sch.n_active
        self._centres = [float(c) for c in actuator.coil_centres]
        self._centre_arr = np.asarray(actuator.coil_centres, dtype=np.float64)
        self._nominal = bool(np.all(actuator.coil_offsets == 0.0))
        self._kx, self._kz, self._lam, self._tn = p.k_x, p.k_z, p.lam, p.tau_n
        self._f, self._h = p.force_depth, p.com_height
        self._pitch, self._rmin = sch.pitch, sch.r_min
        self._amin, self._amax = sch.alphas[0], sch.alphas[-1]
        self._first = sch._first_offset
        self._lo, self._hi = sch.stroke
        self._zeros = [0.0] * self.n_coils

    # ---- one sample -------------------------------------------------------------------
    def _coils(
        self, px: float, pz: float, theta: float
    ) -> tuple[int, list[tuple[float, float, float, float]]]:
        """Validated pose -> first active coil and its n columns ``(gx, gz, gt, d)``.

        Raises :class:`~allocator.OutOfStroke` outside the stroke (NaN included) and
        :class:`~allocator.ProblemError` on a non-finite pose or a bad clearance.
        """
        isf = math.isfinite
        if not (self._lo <= px <= self._hi):
            what = "is not finite, so" if not isf(px) else "mm is"
            raise OutOfStroke(
                f"px: {px * 1e3:.6g} {what} outside the {self.n_active}-coil stroke "
                f"[{self._lo * 1e3:.6g}, {self._hi * 1e3:.6g}] mm"
            )
        if not (pz > 0.0 and isf(pz)):
            raise ProblemError(f"pz: mechanical clearance must be finite and > 0, got {pz}")
        if not abs(theta) <= 0.1:
            what = "must be finite and within" if not isf(theta) else "rad is beyond"
            raise ProblemError(f"theta: {theta} {what} the small-angle range |θ| <= 0.1 rad")
        pitch, rmin = self._pitch, self._rmin
        a = math.floor((px - rmin) / pitch)
        a = self._amin if a < self._amin else (self._amax if a > self._amax else a)
        cw = math.cos(math.pi * (px - a * pitch - rmin) / pitch)
        first = a + self._first
        ct, st = math.cos(theta), math.sin(theta)
        f, lam, kx, kz, k_phase = self._f, self._lam, self._kx, self._kz, math.pi / self._tn
        depth = pz + f
        rz = -f - (pz + ct * self._h)
        comx = px + st * self._h
        n = self.n_active
        cols = []
        centres = self._centres
        for j in range(n):
            ck = centres[first + j]
            dx = ck - px
            e = math.exp(-lam * (ct * depth - st * dx - f))
            ph = k_phase * (ct * dx + st * depth)
            tx = -kx * e * math.sin(ph)
            tz = kz * e * math.cos(ph)
            gx = ct * tx + st * tz
            gz = ct * tz - st * tx
            d = 1.0 if 0 < j < n - 1 else (0.5 + 0.5 * cw if j == 0 else 0.5 - 0.5 * cw)
            cols.append((gx, gz, rz * gx - (ck - comx) * gz, d))
        return first, cols

    def window(
        self, px: float, pz: float, theta: float = 0.0
    ) -> tuple[int, FloatArray, FloatArray]:
        """The active coils at one pose: ``(first, Γ_α (3, n), d_α (n,))``.

        Coils ``first .. first + n - 1`` are active; every other coil has weight 0.
        Same model and checks as :meth:`currents`.
        """
        px, pz, theta = as_pose(px, pz, theta)
        first, cols = self._coils(px, pz, theta)
        rows = np.array(list(zip(*cols, strict=True)))  # (4, n): gx, gz, gt, d
        return first, rows[:3], rows[3]

    def currents(
        self,
        wrench: tuple[float, float, float] | FloatArray,
        px: float,
        pz: float,
        theta: float = 0.0,
    ) -> FloatArray:
        """Currents of all N coils for one sample (eq. 16), shape (N,).

        Raises :class:`~allocator.ProblemError` on a non-finite, complex, string or
        misshapen input (a pose that is not a float, e.g. a 1-element array) or a bad
        clearance, :class:`~allocator.OutOfStroke` outside the stroke (NaN ``px``
        included) and :class:`~allocator.SingularProblem` on a singular Γ D Γᵀ.
        """
        tp = type(wrench)
        if tp is tuple and len(wrench) == 3:
            wx, wz, wt = wrench
            if not (type(wx) is float and type(wz) is float and type(wt) is float):
                wx, wz, wt = _wrench3(wrench)
        elif tp is _NDARRAY and wrench.dtype is _F64 and wrench.shape == _SHAPE3:  # type: ignore[union-attr]
            wx, wz, wt = wrench.tolist()  # type: ignore[union-attr]
        else:
            wx, wz, wt = _wrench3(wrench)
        isf = math.isfinite
        if not (isf(wx) and isf(wz) and isf(wt)):
            raise ProblemError(f"wrench: must be finite, got {(wx, wz, wt)}")
        # NaN/inf are refused by _coils
        px, pz, theta = as_pose(px, pz, theta)
        first, cols = self._coils(px, pz, theta)
        m00 = m01 = m02 = m11 = m12 = m22 = 0.0
        for gx, gz, gt, d in cols:
            dgx, dgz, dgt = d * gx, d * gz, d * gt
            m00 += dgx * gx
            m01 += dgx * gz
            m02 += dgx * gt
            m11 += dgz * gz
            m12 += dgz * gt
            m22 += dgt * gt
        c00 = m11 * m22 - m12 * m12
        c01 = m02 * m12 - m01 * m22
        c02 = m01 * m12 - m02 * m11
        c11 = m00 * m22 - m02 * m02
        c12 = m01 * m02 - m00 * m12
        c22 = m00 * m11 - m01 * m01
        det = m00 * c00 + m01 * c01 + m02 * c02
        if not det > SINGULARITY_RATIO * m00 * m11 * m22:
            raise SingularProblem(f"Γ D Γᵀ is singular at px = {px * 1e3:.6g} mm")
        l0 = (c00 * wx + c01 * wz + c02 * wt) / det
        l1 = (c01 * wx + c11 * wz + c12 * wt) / det
        l2 = (c02 * wx + c12 * wz + c22 * wt) / det
        vals = [d * (gx * l0 + gz * l1 + gt * l2) for gx, gz, gt, d in cols]
        n = self.n_active
        return np.array(self._zeros[:first] + vals + self._zeros[first + n :])

    # ---- batched --------------------------------------------------------------------------
    def _active_effectiveness(
        self, x: FloatArray, z: FloatArray, th: FloatArray | None
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.intp]]:
        """Γ of the active coils as rows (gx, gz, gt), each (n, k); weights (n, k); first."""
        sch, n = self.scheme, self.n_active
        alpha = sch.alpha_of(x)
        first = (alpha + self._first).astype(np.intp)
        cw = np.cos(np.pi * (x - alpha * self._pitch - self._rmin) / self._pitch)
        d = np.ones((n, x.size))
        d[0] = 0.5 + 0.5 * cw
        d[-1] = 0.5 - 0.5 * cw
        f, h = self._f, self._h
        c = self._centre_arr[first[None, :] + np.arange(n)[:, None]]  # (n, k)
        if th is None and self._nominal:
            amp = np.exp(-self._lam * z)
            phi = np.pi * (x - c[0]) / self._tn
            s, co = amp * np.sin(phi), amp * np.cos(phi)
            gx = np.empty((n, x.size))
            gz = np.empty((n, x.size))
            for j in range(n):
                (a_s, a_c), (b_s, b_c) = _QUAD[j % 4]
                gx[j] = self._kx * (a_s * s + a_c * co)
                gz[j] = self._kz * (b_s * s + b_c * co)
            gt = (x - c) * gz - (f + z + h) * gx
            return gx, gz, gt, d, first
        ct = np.ones_like(x) if th is None else np.cos(th)
        st = np.zeros_like(x) if th is None else np.sin(th)
        dx = c - x
        depth = z + f
        e = np.exp(-self._lam * (ct * depth - st * dx - f))
        ph = (np.pi / self._tn) * (ct * dx + st * depth)
        tx = -self._kx * e * np.sin(ph)
        tz = self._kz * e * np.cos(ph)
        gx = ct * tx + st * tz
        gz = ct * tz - st * tx
        gt = (-f - (z + ct * h)) * gx - (c - (x + st * h)) * gz
        return gx, gz, gt, d, first

    def trajectory(
        self, wrenches: object, px: object, pz: object, theta: object = None
    ) -> FloatArray:
        """Closed-form currents (k, N) for k samples, vectorised over samples."""
        x = as_real_array(px, "px", shape=(None,))
        k = x.shape[0]
        z = as_sample_vector(pz, "pz", k)
        th = None if theta is None else as_sample_vector(theta, "theta", k)
        w = as_real_array(wrenches, "wrenches", shape=(k, 3))
        if not (z > 0).all():
            j = int(np.argmax(~(z > 0)))
            raise ProblemError(f"pz[{j}]: clearance must be > 0, got {z[j]}")
        if th is not None and not (np.abs(th) <= 0.1).all():
            j = int(np.argmax(~(np.abs(th) <= 0.1)))
            raise ProblemError(f"theta[{j}]: {th[j]} rad is beyond |θ| <= 0.1 rad")
        self.scheme.check_positions(x)
        out = np.zeros((k, self.n_coils))
        for start in range(0, k, _CHUNK):  # blocks that stay in cache, not samples
            sl = slice(start, start + _CHUNK)
            self._solve_block(w[sl], x[sl], z[sl], None if th is None else th[sl], out[sl])
        return out

    def _solve_block(
        self, w: FloatArray, x: FloatArray, z: FloatArray, th: FloatArray | None, out: FloatArray
    ) -> None:
        """Eq. 16 for one block of samples, written into ``out`` (rows of all N coils)."""
        gx, gz, gt, d, first = self._active_effectiveness(x, z, th)
        dgx, dgz, dgt = d * gx, d * gz, d * gt
        m00 = np.einsum("jk,jk->k", dgx, gx)
        m01 = np.einsum("jk,jk->k", dgx, gz)
        m02 = np.einsum("jk,jk->k", dgx, gt)
        m11 = np.einsum("jk,jk->k", dgz, gz)
        m12 = np.einsum("jk,jk->k", dgz, gt)
        m22 = np.einsum("jk,jk->k", dgt, gt)
        c00 = m11 * m22 - m12 * m12
        c01 = m02 * m12 - m01 * m22
        c02 = m01 * m12 - m02 * m11
        c11 = m00 * m22 - m02 * m02
        c12 = m01 * m02 - m00 * m12
        c22 = m00 * m11 - m01 * m01
        det = m00 * c00 + m01 * c01 + m02 * c02
        bad = ~(det > SINGULARITY_RATIO * m00 * m11 * m22)
        if bad.any():
            j = int(np.argmax(bad))
            raise SingularProblem(f"Γ D Γᵀ is singular at px = {x[j] * 1e3:.6g} mm")
        wx, wz, wt = w[:, 0] / det, w[:, 1] / det, w[:, 2] / det
        l0 = c00 * wx + c01 * wz + c02 * wt
        l1 = c01 * wx + c11 * wz + c12 * wt
        l2 = c02 * wx + c12 * wz + c22 * wt
        act = dgx * l0 + dgz * l1 + dgt * l2  # (n, k)
        flat = out.reshape(-1)
        base = np.arange(x.size) * self.n_coils + first
        for j in range(self.n_active):
            flat[base + j] = act[j]

    def table(
        self, pz: float, samples: int = 256, theta: float = 0.0
    ) -> tuple[FloatArray, FloatArray]:
        """Commutation matrix :math:`T(r) = D\\Gamma^\\top(\\Gamma D\\Gamma^\\top)^{-1}` over
        the repeating coordinate, for embedded targets.

        Returns ``(r, T)`` with ``r`` (samples,) spanning one window
        ``[r_min, r_min + p)`` and ``T`` (samples, n_active, 3): the active currents are
        ``T(r) @ w``. With nominal coil positions the table is the same for every α
        (the coil array repeats with the pitch), so ``r = px − α p`` indexes it.
        """
        samples = as_count(samples, "samples", 2)
        pz = as_scalar(pz, "pz")
        theta = as_scalar(theta, "theta")
        if not self._nominal:
            raise ProblemError("table: coil offsets break the periodicity; use trajectory()")
        r = self._rmin + self._pitch * np.arange(samples) / samples
        x = r + self.scheme.alphas[0] * self._pitch
        eye = np.eye(3)
        cols = [
            self.trajectory(
                np.broadcast_to(e, (samples, 3)), x, pz, None if theta == 0.0 else theta
            )
            for e in eye
        ]
        first = int(self.scheme.alpha_of(x[:1])[0]) + self._first
        t = np.stack([c[:, first : first + self.n_active] for c in cols], axis=2)
        return r, t
