"""The 2-D coil schedule of the planar actuator: the seed's raised cosine over the footprint.

For coil ``j`` with half outer sizes :math:`(h_x, h_y) = (0.75\\tau_n, 2.25\\tau_n)`
(orientation 0; swapped for 1) and :math:`\\delta = -q_{xy}`, its centre relative to the
translator in translator axes (:mod:`plants.maglev.planar.model`, so the rule turns with
:math:`r_z` and is continuous in it), the distance of the coil's outline beyond the
full-weight window is

.. math::

    s_j = \\max(|\\delta_x| + h_x,\\; |\\delta_y| + h_y) - (a/2 - m_e),

and its weight :math:`d_j = 1` for :math:`s_j \\le 0`,
:math:`\\tfrac12 + \\tfrac12\\cos(\\pi s_j/\\rho)` for :math:`0 < s_j < \\rho`, 0 beyond
(§3.3; :math:`a` the array side, :math:`m_e` the edge margin, :math:`\\rho` the ramp).
:math:`d` is continuous in the pose (a max of continuous functions through a continuous
ramp that reaches 0 and 1 at its ends), so the currents of eq. 16 are too wherever
:math:`\\Gamma D \\Gamma^\\top` stays regular.

**A fixed number of active coils.** :class:`allocator.Plan` takes ``n_active`` coils per
sample; the number with :math:`d > 0` varies with the pose (30-33 measured over the
nominal stroke at 1 mm; the data sheet says 26-33).
The schedule pads the set with distinct coils of weight 0 (the lowest-numbered inactive
ones), which eq. 16 and every backend hold at exactly 0: no engine change.
``n_active`` is an upper bound of the count over the whole domain, found exactly at
construction (:func:`capacity`).

**6-DOF controllability.** :meth:`PlanarSchedule.active` raises
:class:`~allocator.errors.SingularProblem` where
:math:`\\sigma_{min}(S\\Gamma D^{1/2}) <` ``params.sigma_floor`` (S weighs torques by
:math:`2/a`, so both are N/A), naming the pose and the value: the remaining coils cannot
control 6 DOF there, and no near-singular answer is returned.
"""

from __future__ import annotations

import math
from typing import TypeGuard

import numpy as np

from allocator.arrays import BoolArray, FloatArray, IntArray, as_float_array
from allocator.backends.closed_form import floor_clear
from allocator.errors import ProblemError, SingularProblem

from .model import PlanarModel, rotation_entries

__all__ = ["PlanarSchedule", "capacity"]

#: Largest gap [m] the schedule covers (beyond it the force constants fall below 17 %).
MAX_GAP = 0.01


def _half_sizes(model: PlanarModel) -> tuple[FloatArray, FloatArray]:
    tn = model.params.tau_n
    o = model.coil_orientations
    return np.where(o == 0, 0.75 * tn, 2.25 * tn), np.where(o == 0, 2.25 * tn, 0.75 * tn)


def capacity(model: PlanarModel) -> int:
    """The most coils with weight > 0 at any pose of the domain (an exact upper bound).

    A coil has :math:`d > 0` only where :math:`|q_x| < H_x = a/2 - m_e + \\rho - h_x` and
    :math:`|q_y| < H_y`. With :math:`d' = R_z^\\top (c - p)` (:math:`d'_z = -p_z`),
    :math:`q_x = \\cos r_y d'_x + \\sin r_y p_z` and :math:`q_y = \\cos r_x d'_y +
    \\sin r_x (\\sin r_y d'_x - \\cos r_y p_z)`, so over :math:`|r| \\le r_{max} = \\theta`
    and gaps up to :data:`MAX_GAP` = g, :math:`|d'_x| < B_x = (H_x + g\\sin\\theta)/\\cos\\theta`,
    :math:`|d'_y| < B_y = (H_y + \\sin\\theta\\,(B_x\\sin\\theta + g))/\\cos\\theta`, and the world
    offset lies in the box of half sizes :math:`B_x\\cos\\theta + B_y\\sin\\theta`,
    :math:`B_x\\sin\\theta + B_y\\cos\\theta` (per orientation). The most points of a finite
    set inside a sliding closed box is reached with a box edge on a point in x and one
    in y, so the candidates are finite and the count is their maximum (the open box of
    the strict inequality is that closed box shrunk by 0.1 µm).

    Parameters
    ----------
    model : PlanarModel

    Returns
    -------
    int
    """
    p = model.params
    hx, hy = _half_sizes(model)
    w = p.array_side / 2 - p.edge_margin + p.ramp
    cs, sn, g = math.cos(p.max_rotation), math.sin(p.max_rotation), MAX_GAP
    b_x = (w - hx + g * sn) / cs
    b_y = (w - hy + sn * (b_x * sn + g)) / cs
    # d > 0 needs a strict inequality: the open box, i.e. a closed box 0.1 µm smaller
    bx = b_x * cs + b_y * sn - 1e-7
    by = b_x * sn + b_y * cs - 1e-7
    c = model.coil_positions
    xs = np.concatenate((c[:, 0] + bx, c[:, 0] - bx))  # box edges on a point
    ys = np.concatenate((c[:, 1] + by, c[:, 1] - by))
    inx = np.abs(c[None, :, 0] - xs[:, None]) <= bx[None, :]  # (candidates, coils)
    iny = np.abs(c[None, :, 1] - ys[:, None]) <= by[None, :]
    counts = inx.astype(np.int64) @ iny.T.astype(np.int64)
    return int(counts.max())


def _poses(poses: object, finite: bool) -> FloatArray:
    """``poses`` as a float64 array (k, 6): the plan's checked array as it is, anything
    else checked (a real array of that shape; finite where ``finite``), else a
    :class:`~allocator.ProblemError` naming ``poses``."""
    if (
        type(poses) is np.ndarray
        and poses.dtype == np.float64
        and poses.ndim == 2
        and poses.shape[1] == 6
    ):
        return poses
    if finite:
        return as_float_array(poses, "poses", shape=(None, 6))
    raw = np.asarray(poses) if not isinstance(poses, str | bytes) else np.array(None)
    if raw.dtype.kind not in "iuf" or raw.ndim != 2 or raw.shape[1] != 6:
        raise ProblemError(
            f"poses: expected real numbers of shape (k, 6), got {raw.dtype} of shape {raw.shape}"
        )
    return raw.astype(np.float64)


def _one(pose: object) -> FloatArray:
    """One pose (6,) as a (1, 6) float array (finite, checked)."""
    if _finite_floats(pose):  # the plan's tuple of floats: the same array, fewer checks
        return np.array([pose])
    return as_float_array(pose, "pose", shape=(6,)).reshape(1, 6)


def _finite_floats(pose: object) -> TypeGuard[tuple[float, ...]]:
    """True for a tuple of 6 finite Python floats (a sum that overflows says False, and
    the caller's full check then decides)."""
    if type(pose) is not tuple or len(pose) != 6:
        return False
    for v in pose:
        if type(v) is not float:
            return False
    tot = sum(pose)
    return tot - tot == 0.0


class PlanarSchedule:
    """The 2-D raised-cosine schedule: an :class:`allocator.CoilSchedule`.

    Parameters
    ----------
    model
        The planar model (its coils, parameters and Γ for the σ_min test).

    Notes
    -----
    ``stroke`` is ``((x_min, x_max), (y_min, y_max))`` [m]: the reference point's
    positions that keep the (unrotated) magnet array over the stator's outline.
    :meth:`contains` also requires a gap in (0, :data:`MAX_GAP`] and rotations within the
    model's range; the model checks the finer domain (the array's corners).
    """

    def __init__(self, model: PlanarModel) -> None:
        self.model = model
        p = model.params
        self.params = p
        self._hx, self._hy = _half_sizes(model)
        self._inner = p.array_side / 2 - p.edge_margin
        sx, sy = p.stator_size
        ex, ey = (sx - p.array_side) / 2, (sy - p.array_side) / 2
        self.stroke: tuple[tuple[float, float], tuple[float, float]] = ((-ex, ex), (-ey, ey))
        self.n_active = capacity(model)
        self.sigma_floor = float(p.sigma_floor)
        self._scale = np.array([1.0, 1.0, 1.0] + [2.0 / p.array_side] * 3)
        self._floor2 = self.sigma_floor**2 * np.eye(6)
        self._scale_col = self._scale[:, None]
        # the one-pose path's constants: coil centres (2, n) and half sizes (2, n)
        c = model.coil_positions
        self._c2 = np.ascontiguousarray(c.T)
        self._h2 = np.ascontiguousarray(np.stack((self._hx, self._hy)))
        # ... and the scalars of the rule as (n,) arrays: the same operations, element by
        # element, without numpy's per-call handling of a Python scalar
        n = c.shape[0]
        self._k_inner, self._k_zero = np.full(n, self._inner), np.zeros(n)
        self._k_ramp, self._k_phase = np.full(n, p.ramp), np.full(n, np.pi / p.ramp)
        self._k_half = np.full(n, 0.5)

    def __repr__(self) -> str:
        return f"PlanarSchedule(n_active={self.n_active}, HPPA-like)"

    # ---- coverage ------------------------------------------------------------------------
    def contains(self, poses: FloatArray) -> BoolArray:
        """True (k,) where a pose (k, 6) lies in the stroke (False for NaN).

        Parameters
        ----------
        poses : ndarray, shape (k, 6)
            :math:`(p_x, p_y, p_z, r_x, r_y, r_z)` [m, rad].

        Returns
        -------
        ndarray of bool, shape (k,)
        """
        poses = _poses(poses, finite=False)
        (x0, x1), (y0, y1) = self.stroke
        lim = self.params.max_rotation
        if poses.shape[0] == 1:  # one pose: the same test on floats
            x_, y_, z_, a, b, c = poses[0].tolist()
            one = (
                x0 <= x_ <= x1
                and y0 <= y_ <= y1
                and 0.0 < z_ <= MAX_GAP
                and abs(a) <= lim
                and abs(b) <= lim
                and abs(c) <= lim
            )
            return np.array([one])
        x, y, z = poses[:, 0], poses[:, 1], poses[:, 2]
        rot_ok = (np.abs(poses[:, 3:6]) <= lim).all(axis=1)
        return np.asarray(
            (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1) & (z > 0.0) & (z <= MAX_GAP) & rot_ok
        )

    def contains_at(self, pose: object) -> bool:
        """:meth:`contains` of one pose (6,).

        Parameters
        ----------
        pose : sequence of float
            One pose (6,).

        Returns
        -------
        bool
        """
        if _finite_floats(pose):  # contains' one-pose test, on the floats themselves
            x_, y_, z_, a, b, c = pose
            (x0, x1), (y0, y1) = self.stroke
            lim = self.params.max_rotation
            return (
                x0 <= x_ <= x1
                and y0 <= y_ <= y1
                and 0.0 < z_ <= MAX_GAP
                and abs(a) <= lim
                and abs(b) <= lim
                and abs(c) <= lim
            )
        return bool(self.contains(_one(pose))[0])

    def active_at(self, pose: object) -> tuple[tuple[int, ...], list[float]]:
        """:meth:`active` of one covered pose (6,): coils and weights as Python values.

        Parameters
        ----------
        pose : sequence of float
            One pose (6,).

        Returns
        -------
        coils : tuple of int
        weights : list of float
        """
        coils, d = self.active(_one(pose))
        return tuple(coils[0].tolist()), d[0].tolist()

    def describe_miss(self, poses: FloatArray, j: int) -> str:
        """The message of an uncovered pose ``j``, in mm and mrad.

        Parameters
        ----------
        poses : ndarray, shape (k, 6)
            :math:`(p_x, p_y, p_z, r_x, r_y, r_z)` [m, rad].

        j : int
            The uncovered pose's row.

        Returns
        -------
        str
        """
        where = "pose" if poses.shape[0] == 1 else f"poses[{j}]"
        (x0, x1), (y0, y1) = self.stroke
        v = poses[j]
        return (
            f"{where}: (px, py) = ({v[0] * 1e3:.6g}, {v[1] * 1e3:.6g}) mm, pz = "
            f"{v[2] * 1e3:.6g} mm, (rx, ry, rz) = ({v[3] * 1e3:.6g}, {v[4] * 1e3:.6g}, "
            f"{v[5] * 1e3:.6g}) mrad is outside the stroke: px in [{x0 * 1e3:.6g}, "
            f"{x1 * 1e3:.6g}] mm, py in [{y0 * 1e3:.6g}, {y1 * 1e3:.6g}] mm, pz in (0, "
            f"{MAX_GAP * 1e3:g}] mm, |r| <= {self.params.max_rotation * 1e3:g} mrad"
        )

    # ---- weights -------------------------------------------------------------------------
    def weights(self, poses: FloatArray) -> FloatArray:
        """The raised-cosine weight of every coil (k, n_coils) at poses (k, 6).

        Parameters
        ----------
        poses : ndarray, shape (k, 6)
            :math:`(p_x, p_y, p_z, r_x, r_y, r_z)` [m, rad].

        Returns
        -------
        ndarray, shape (k, n_coils)
        """
        poses = _poses(poses, finite=True)
        if poses.shape[0] == 1:
            return self._weights_one(poses)[None]
        c = self.model.coil_positions
        dx = c[None, :, 0] - poses[:, 0:1]
        dy = c[None, :, 1] - poses[:, 1:2]
        if poses[:, 3:6].any():
            r00, r01, _, r10, r11, _, r20, r21, _ = rotation_entries(poses)
            dz = -poses[:, 2:3]
            qx = r00 * dx + r10 * dy + r20 * dz  # q = Rᵀ(c − p), as in the model
            qy = r01 * dx + r11 * dy + r21 * dz
        else:  # R = I
            qx, qy = dx, dy
        s = np.maximum(np.abs(qx) + self._hx, np.abs(qy) + self._hy) - self._inner
        ramp = self.params.ramp
        # cos(0) = 1 and cos(π ± 1 ulp) = −1 exactly: d = 1 for s <= 0, d = 0 for s >= ramp
        # min(max(s, 0), ramp): np.clip's result, without its Python-level dispatch
        clipped = np.minimum(np.maximum(s, 0.0), ramp)
        return np.asarray(0.5 + 0.5 * np.cos(clipped * (np.pi / ramp)))

    def _weights_one(self, poses: FloatArray) -> FloatArray:
        """:meth:`weights` of one checked pose (1, 6) as (n_coils,): the same operations,
        element by element, on the (2, n) centres with the pose's values as floats."""
        _px, _py, pz, ax, ay, az = poses[0].tolist()
        q = self._c2 - poses[0, 0:2, None]  # (c − p)_xy, (2, n)
        if ax != 0.0 or ay != 0.0 or az != 0.0:
            r00, r01, _, r10, r11, _, r20, r21, _ = rotation_entries(poses)
            dx, dy = q[0], q[1]
            dz = -pz
            q = np.stack((r00 * dx + r10 * dy + r20 * dz, r01 * dx + r11 * dy + r21 * dz))
        np.abs(q, out=q)
        q += self._h2
        s = np.maximum(q[0], q[1], out=q[0])
        s -= self._k_inner
        np.maximum(s, self._k_zero, out=s)
        np.minimum(s, self._k_ramp, out=s)
        s *= self._k_phase
        np.cos(s, out=s)
        s *= self._k_half
        s += self._k_half
        return s

    def active(self, poses: FloatArray) -> tuple[IntArray, FloatArray]:
        """Active coils (k, n_active) and weights, padded with weight-0 coils; checked.

        Parameters
        ----------
        poses : ndarray, shape (k, 6)
            :math:`(p_x, p_y, p_z, r_x, r_y, r_z)` [m, rad].

        Returns
        -------
        coils : ndarray of int, shape (k, n_active)
        weights : ndarray, shape (k, n_active)

        Raises
        ------
        SingularProblem
            Where :math:`\\sigma_{min}(S\\Gamma D^{1/2})` is below ``sigma_floor``.
        ProblemError
            More coils with weight > 0 at a pose than ``n_active``.
        """
        poses = _poses(poses, finite=True)
        one = poses.shape[0] == 1
        if one:
            d_one = self._weights_one(poses)
            on_one = np.greater(d_one, self._k_zero)  # d > 0
            most = int(np.count_nonzero(on_one))
        else:
            d_all = self.weights(poses)
            on = d_all > 0.0
            most = int(on.sum(axis=1).max())
        if most > self.n_active:  # impossible by capacity(); kept honest
            raise ProblemError(
                f"schedule: {most} coils have weight > 0, more than the capacity n_active = "
                f"{self.n_active}"
            )
        if one:  # the coils with d > 0 in index order, then the others
            # a stable sort of ~on: the same order, in one call
            c1 = np.argsort(~on_one, kind="stable")[: self.n_active]
            coils = c1[None, :]
            d = d_one[None, :][:, c1]
        else:
            order = np.argsort(~on, axis=1, kind="stable")[:, : self.n_active]
            coils = np.ascontiguousarray(order.astype(np.intp))
            d = np.take_along_axis(d_all, coils, axis=1)
        self._check_rank(poses, coils, d)
        return coils, d

    def sigma_min(self, poses: FloatArray, coils: IntArray, d: FloatArray) -> FloatArray:
        """:math:`\\sigma_{min}(S\\Gamma_A D_A^{1/2})` (k,) [N/A] of the active coils.

        Parameters
        ----------
        poses : ndarray, shape (k, 6)
            :math:`(p_x, p_y, p_z, r_x, r_y, r_z)` [m, rad].

        coils : ndarray of int, shape (k, a)
        d : ndarray, shape (k, a)
            Their weights.

        Returns
        -------
        ndarray, shape (k,)
        """
        gam = self.model.effectiveness(poses, coils) * np.sqrt(d)[:, None, :]
        gam *= self._scale[None, :, None]
        gram = gam @ gam.transpose(0, 2, 1)
        lam = np.linalg.eigvalsh(gram)[:, 0]
        return np.sqrt(np.maximum(lam, 0.0))

    def _check_rank(self, poses: FloatArray, coils: IntArray, d: FloatArray) -> None:
        gam = self.model.effectiveness(poses, coils)
        if poses.shape[0] == 1:  # one pose on 2-D arrays (no stacked broadcasting)
            # where the floor holds clearly (a Cholesky factorisation with a pivot margin,
            # in C), the factorisation below succeeds too: nothing to decide
            if floor_clear(gam[0], self._scale, d[0], self.sigma_floor):
                return
            gs1 = gam[0] * self._scale_col  # S Γ
            gram = (gs1 * d[0]) @ gs1.T  # S Γ D Γᵀ S
        else:
            gs = gam * self._scale[None, :, None]
            gram = (gs * d[:, None, :]) @ gs.transpose(0, 2, 1)
        gram -= self._floor2
        try:  # σ_min >= floor  <=>  S Γ D Γᵀ S − floor² I is positive definite
            np.linalg.cholesky(gram)
            return
        except np.linalg.LinAlgError:
            pass
        sig = self.sigma_min(poses, coils, d)
        bad = ~(sig >= self.sigma_floor)
        if bad.any():
            j = int(np.argmax(bad))
            where = "pose" if poses.shape[0] == 1 else f"poses[{j}]"
            raise SingularProblem(
                f"{where}: {poses[j].tolist()}: σ_min(S·Γ·D^½) = {sig[j]:.4g} N/A is below "
                f"the floor {self.sigma_floor:g} N/A: the {int((d[j] > 0).sum())} coils "
                "under the array cannot control 6 DOF here"
            )
