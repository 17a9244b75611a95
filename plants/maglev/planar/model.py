"""The pose-aware first-harmonic model Γ(p) of the HPPA-like planar actuator (§3.2).

Pose :math:`(p_x, p_y, p_z, r_x, r_y, r_z)`: the reference point at the centre of the
magnet face, above the stator centre at :math:`p = 0`, :math:`p_z` its gap above the coil
plane; :math:`R = R_z(r_z) R_y(r_y) R_x(r_x)`. The reference point sits at a first-harmonic
:math:`B_z` maximum (both coil-axis waves at a crest), so the field is invariant under a 90°
rotation and orientation 1 follows from orientation 0. Coil ``j`` has centre
:math:`c_j = (c_x, c_y, 0)` and orientation :math:`o_j` (0: long sides ∥ y, 1: ∥ x).

Per coil, with the shared physics of :mod:`plants.maglev.first_harmonic`:

1. :math:`q = R^\\top (c_j - p)`: the coil centre in translator axes; its gap
   :math:`g_j = -q_z` (at zero rotation :math:`p_z`), :math:`\\delta = -q_{xy}`;
2. :math:`K = 4NB_z\\tau_n e^{-\\lambda g_j}`, :math:`K_z = 4\\sqrt2 NB_{xy}\\tau_n
   e^{-\\lambda g_j}`, :math:`K_t = 2\\sqrt2 NB_{xy}\\tau_n^2 e^{-\\lambda g_j}`,
   :math:`\\varphi_{x,y} = \\pi\\delta_{x,y}/\\tau_n`;
3. orientation 0: :math:`F^t = (K\\sin\\varphi_x, 0, K_z\\cos\\varphi_x)`,
   :math:`T^t = (-K_t\\sin\\varphi_y, 0, 0)`; orientation 1:
   :math:`F^t = (0, K\\sin\\varphi_y, K_z\\cos\\varphi_y)`,
   :math:`T^t = (0, K_t\\sin\\varphi_x, 0)`, in translator axes;
4. :math:`F = R F^t`, :math:`T = R T^t + r \\times F` with :math:`r = c_j - p_{cm}`,
   :math:`p_{cm} = p + R (0, 0, h_{cm})`: the wrench about the centre of mass, world axes.

At zero rotation :math:`R = I` exactly, and this is §3.2's zero-rotation formula term by
term. There Γ is evaluated in a basis form that uses the structure: by the
angle-difference identity every entry is a fixed per-coil combination of 16 functions of
the pose (:func:`_flat_basis`), so Γ of all coils is one matrix product (the same formula,
tested equal to the general branch to rounding, ~1e-14). The model neglects the coil's own tilt and yaw in the field (second order for the
gap, first order in the yaw of the long sides across the wave): docs/planar.md gives its
error against a filament Lorentz integral. Reciprocity gives the back-EMF
:math:`e = \\Gamma^\\top \\nu` with :math:`\\nu = (v_{cm}, \\omega)` in world axes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from allocator.arrays import BoolArray, FloatArray, IntArray, as_float_array
from allocator.commutation import CoilSchedule
from allocator.emit import ClosedFormKernel, CTarget, ModelC, ScheduleC
from allocator.errors import OutOfDomain, ProblemError

from ..first_harmonic import end_torque, wave_force
from ..model import GAMMA_FLOOR
from .params import PlanarParameters

__all__ = ["PlanarModel", "coil_layout", "rotation_entries"]

#: Poses per block of the basis form. At 64 the (64 × 16) · (16 × 504) product stays
#: single-threaded in OpenBLAS: with blocks of 1024 its threads cost plan.run 3× on a
#: loaded 2-core machine (measured: 1.9·10⁴ against 5.9·10⁴ samples/s with one thread).
_FLAT_BLOCK = 64


def coil_layout(params: PlanarParameters) -> tuple[FloatArray, IntArray]:
    """Coil centres (n, 2) [m] and orientations (n,) of the stator.

    Blocks ``(I, J)`` of :math:`4.5\\tau_n` centred on the stator, row by row (``J``
    outer, ``I`` inner), the corner blocks (0, 0) and (blocks_x − 1, blocks_y − 1)
    removed; in each block three parallel coils at offsets :math:`-1.5\\tau_n, 0,
    1.5\\tau_n` across their long sides; orientation 0 where ``I + J`` is even.

    Parameters
    ----------
    params : PlanarParameters

    Returns
    -------
    centres : ndarray, shape (n, 2)
        [m].
    orientations : ndarray of int, shape (n,)
        0 or 1.
    """
    b, tn = params.block_size, params.tau_n
    nx, ny = params.blocks_x, params.blocks_y
    sx, sy = params.stator_size
    centres, orient = [], []
    for j in range(ny):
        for i in range(nx):
            if (i, j) in ((0, 0), (nx - 1, ny - 1)):
                continue
            bx, by = (i + 0.5) * b - sx / 2, (j + 0.5) * b - sy / 2
            o = (i + j) % 2
            for off in (-1.5 * tn, 0.0, 1.5 * tn):
                centres.append((bx + off, by) if o == 0 else (bx, by + off))
                orient.append(o)
    c = np.array(centres, dtype=np.float64)
    o_arr = np.array(orient, dtype=np.intp)
    c.setflags(write=False)
    o_arr.setflags(write=False)
    return c, o_arr


def rotation_entries(poses: FloatArray) -> tuple[Any, ...]:
    """The nine entries :math:`R_{00}, R_{01}, \\dots, R_{22}` of
    :math:`R = R_z(r_z) R_y(r_y) R_x(r_x)` at poses (k, 6): Python floats for one pose,
    (k, 1) arrays otherwise (the one copy of the rotation formula).

    Parameters
    ----------
    poses : ndarray, shape (k, 6)
        :math:`(p_x, p_y, p_z, r_x, r_y, r_z)` [m, rad].

    Returns
    -------
    tuple of 9 float or ndarray
    """
    ax: Any
    ay: Any
    az: Any
    cos: Any
    sin: Any
    if poses.shape[0] == 1:
        ax, ay, az = poses[0, 3].item(), poses[0, 4].item(), poses[0, 5].item()
        cos, sin = math.cos, math.sin
    else:
        ax, ay, az = poses[:, 3:4], poses[:, 4:5], poses[:, 5:6]
        cos, sin = np.cos, np.sin
    cx, sx, cy, sy, cz, sz = cos(ax), sin(ax), cos(ay), sin(ay), cos(az), sin(az)
    return (
        cz * cy,
        cz * sy * sx - sz * cx,
        cz * sy * cx + sz * sx,
        sz * cy,
        sz * sy * sx + cz * cx,
        sz * sy * cx - cz * sx,
        -sy,
        cy * sx,
        cy * cx,
    )


def _check_layout(layout: object) -> tuple[FloatArray, IntArray]:
    """A user's ``(centres, orientations)``, checked and read-only."""
    if not isinstance(layout, tuple | list) or len(layout) != 2:
        raise ProblemError(f"layout: expected (centres (n, 2), orientations (n,)), got {layout!r}")
    c = np.array(as_float_array(layout[0], "layout.centres", shape=(None, 2)))
    o_raw = np.asarray(layout[1])
    if o_raw.shape != (c.shape[0],) or not np.isin(o_raw, (0, 1)).all():
        raise ProblemError(
            f"layout.orientations: expected {c.shape[0]} values in {{0, 1}}, got {o_raw!r}"
        )
    if c.shape[0] < 6:
        raise ProblemError(f"layout.centres: 6 DOF need at least 6 coils, got {c.shape[0]}")
    o = o_raw.astype(np.intp)
    c.setflags(write=False)
    o.setflags(write=False)
    return c, o


def _flat_basis(
    c: FloatArray, o: IntArray, k: float, k_z: float, k_t: float, k_phase: float
) -> FloatArray:
    """C (n, 6, 16): Γ of each coil at zero rotation as C_j · v(p).

    With :math:`S_x, C_x = \\sin, \\cos(k_\\varphi p_x)` (and y), the angle-difference
    identity gives :math:`\\sin\\varphi_x = S_x\\cos a_x - C_x\\sin a_x`,
    :math:`\\cos\\varphi_x = C_x\\cos a_x + S_x\\sin a_x` with
    :math:`a_x = k_\\varphi c_x`, so every entry of steps 1-4 at R = I is a fixed
    combination of :math:`v = e^{-\\lambda p_z}\\,(S_x, C_x, S_y, C_y) \\otimes (1, p_x, p_y,
    p_z + h)`. The same formula, evaluated with one gather and one product.
    """
    n = c.shape[0]
    ax, ay = k_phase * c[:, 0], k_phase * c[:, 1]
    z = np.zeros(n)
    s_x = np.stack([np.cos(ax), -np.sin(ax), z, z], axis=1)  # sin φx in (Sx, Cx, Sy, Cy)
    c_x = np.stack([np.sin(ax), np.cos(ax), z, z], axis=1)  # cos φx
    s_y = np.stack([z, z, np.cos(ay), -np.sin(ay)], axis=1)
    c_y = np.stack([z, z, np.sin(ay), np.cos(ay)], axis=1)
    one = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))  # multipliers in (1, px, py, pz + h)
    arm = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    rx = np.stack([c[:, 0], -np.ones(n), z, z], axis=1)  # c_x − p_x
    ry = np.stack([c[:, 1], z, -np.ones(n), z], axis=1)  # c_y − p_y

    def t(a: FloatArray, b: FloatArray) -> FloatArray:
        return np.einsum("ni,nj->nij", a, b).reshape(n, 16)

    zero = np.zeros((n, 16))
    rows0 = [  # orientation 0: F = (K sin φx, 0, Kz cos φx), T_int = (−Kt sin φy, 0, 0)
        k * t(s_x, one),
        zero,
        k_z * t(c_x, one),
        -k_t * t(s_y, one) + k_z * t(c_x, ry),  # T_int,x + r_y F_z − r_z F_y
        -k * t(s_x, arm) - k_z * t(c_x, rx),  # r_z F_x − r_x F_z, r_z = −(pz + h)
        -k * t(s_x, ry),  # r_x F_y − r_y F_x
    ]
    rows1 = [  # orientation 1: F = (0, K sin φy, Kz cos φy), T_int = (0, Kt sin φx, 0)
        zero,
        k * t(s_y, one),
        k_z * t(c_y, one),
        k_z * t(c_y, ry) + k * t(s_y, arm),
        k_t * t(s_x, one) - k_z * t(c_y, rx),
        k * t(s_y, rx),
    ]
    b0, b1 = np.stack(rows0, axis=1), np.stack(rows1, axis=1)  # (n, 6, 16)
    out = np.where((o == 0)[:, None, None], b0, b1)
    out.setflags(write=False)
    return np.asarray(out, dtype=np.float64)


class PlanarModel:
    """Γ of the planar actuator: an :class:`allocator.EffectivenessModel` (6 × 84).

    Parameters
    ----------
    params
        Device parameters (:class:`~plants.maglev.planar.params.PlanarParameters`).
    layout
        Optional ``(centres (n, 2) [m], orientations (n,) in {0, 1})`` of another stator
        (default :func:`coil_layout` of ``params``).

    Notes
    -----
    Pose ``(px, py, pz, rx, ry, rz)`` [m, m, m, rad, rad, rad]; wrench
    ``[Fx, Fy, Fz, Tx, Ty, Tz]`` [N, N·m] about the centre of mass in world axes, per
    ampere. Domain (:attr:`pz_max`, :meth:`check_poses`): :math:`0 < p_z \\le p_{z,max}`,
    where the largest force constant :math:`\\max(K, K_z)\\,e^{-\\lambda p_z}` falls to
    :data:`~plants.maglev.model.GAMMA_FLOOR` (the linear models' floor: a pose that far
    from the coils is not a commutation problem), :math:`|r| \\le` ``params.max_rotation``,
    and the magnet face's lowest corner above the coil plane. Outside it every path raises
    :class:`~allocator.OutOfDomain`.
    """

    n_dof = 6
    pose_size = 6

    def __init__(
        self, params: PlanarParameters, layout: tuple[object, object] | None = None
    ) -> None:
        self.params = params
        if layout is None:
            self.coil_positions, self.coil_orientations = coil_layout(params)
        else:
            self.coil_positions, self.coil_orientations = _check_layout(layout)
        self.n_coils = int(self.coil_positions.shape[0])
        self._o = self.coil_orientations.astype(np.float64)
        self._c3 = np.column_stack([self.coil_positions, np.zeros(self.n_coils)])
        self._row_offsets = (self.n_coils * np.arange(6))[None, :, None]
        self._sign = 1.0 - 2.0 * self._o  # +1 for orientation 0, −1 for 1 (the torque)
        self._consts = (
            float(params.k),
            float(params.k_z),
            float(params.k_t),
            float(params.lam),
            math.pi / params.tau_n,
            float(params.com_height),
        )
        self._memo: tuple[tuple[bytes, tuple[int, ...], str, bytes], FloatArray] | None = None
        #: [m] the largest gap of the domain: max(K, Kz)·e^(−λ pz) = GAMMA_FLOOR there
        self.pz_max = math.log(max(float(params.k), float(params.k_z)) / GAMMA_FLOOR) / float(
            params.lam
        )
        self._basis = _flat_basis(
            self.coil_positions,
            self.coil_orientations,
            params.k,
            params.k_z,
            params.k_t,
            math.pi / params.tau_n,
        )
        # (16, 6·n): a product with v gives Γ of every coil in the (6, n) layout
        self._basis_t = np.ascontiguousarray(self._basis.transpose(2, 1, 0).reshape(16, -1))

    def __repr__(self) -> str:
        return f"PlanarModel({self.n_coils} coils, HPPA-like)"

    # ---- the pose domain --------------------------------------------------------------
    def check_poses(self, poses: FloatArray) -> None:
        """Raise :class:`~allocator.OutOfDomain` unless every pose (k, 6) is in the domain.

        Parameters
        ----------
        poses : ndarray, shape (k, 6)
            :math:`(p_x, p_y, p_z, r_x, r_y, r_z)` [m, rad].

        Raises
        ------
        OutOfDomain
            Naming the first pose outside.
        """
        z, rot = poses[:, 2], poses[:, 3:6]
        lim = self.params.max_rotation
        half = 0.5 * self.params.array_side
        if poses.shape[0] == 1:  # one pose on floats; a miss words its error below
            pz, ax, ay, az = poses[0, 2:6].tolist()
            if (
                0.0 < pz <= self.pz_max
                and abs(ax) <= lim
                and abs(ay) <= lim
                and abs(az) <= lim
                and pz - half * (abs(math.sin(ay)) + abs(math.cos(ay) * math.sin(ax))) > 0.0
            ):
                return
        ok_z = (z > 0.0) & (z <= self.pz_max)
        ok_r: BoolArray = np.asarray((np.abs(rot) <= lim).all(axis=1))
        # the lowest corner of the magnet face: pz + R[2, :2]·(±a/2, ±a/2)
        low = z - half * (np.abs(np.sin(rot[:, 1])) + np.abs(np.cos(rot[:, 1]) * np.sin(rot[:, 0])))
        ok = ok_z & ok_r & (low > 0.0)
        if ok.all():
            return
        j = int(np.argmax(~ok))
        idx = "" if poses.shape[0] == 1 else f"[{j}]"
        if not ok_z[j]:
            raise OutOfDomain(
                f"pz{idx}: the gap above the coils must be in (0, {self.pz_max:.6g}] m (beyond, "
                f"the field is below {GAMMA_FLOOR:g} N/A), got {z[j]}"
            )
        if not ok_r[j]:
            names = ("rx", "ry", "rz")
            c = int(np.argmax(np.abs(rot[j]) > lim))
            raise OutOfDomain(
                f"{names[c]}{idx}: {rot[j, c]} rad is beyond the model's small-angle range "
                f"|r| <= {lim} rad"
            )
        raise OutOfDomain(
            f"pose{idx}: the magnet array's lowest corner is {low[j]} m above the coils at "
            f"pz = {z[j]} m, rx = {rot[j, 0]}, ry = {rot[j, 1]} rad: it touches the stator"
        )

    # ---- Γ --------------------------------------------------------------------------------
    def effectiveness(self, poses: FloatArray, coils: IntArray) -> FloatArray:
        """Γ (k, 6, a) of coils (k, a) at poses (k, 6) (see the module docstring).

        The last one-pose answer is kept (read-only) and returned again for the same pose
        and coils: the schedule's σ_min test and the plan ask for the same Γ in a step.

        Parameters
        ----------
        poses : ndarray, shape (k, 6)
            :math:`(p_x, p_y, p_z, r_x, r_y, r_z)` [m, rad].

        coils : ndarray of int, shape (k, a)

        Returns
        -------
        ndarray, shape (k, 6, a)
        """
        memo = self._memo
        if poses.shape[0] == 1:
            key = (poses.tobytes(), coils.shape, coils.dtype.str, coils.tobytes())
            if memo is not None and memo[0] == key:
                return memo[1]
        self.check_poses(poses)
        out = self._gamma(poses, coils)
        if poses.shape[0] == 1:
            out.flags.writeable = False
            self._memo = (key, out)
        return out

    def _gamma(self, poses: FloatArray, coils: IntArray) -> FloatArray:
        """Γ (k, 6, a) of checked poses: steps 1-4 of the module docstring."""
        k_, kz, kt, lam, kph, h = self._consts
        if poses.shape[0] == 1:  # one pose: the rotation test and the basis form on floats
            px, py, pz, ax, ay, az = poses[0].tolist()
            if ax == 0.0 and ay == 0.0 and az == 0.0:
                return self._gamma_flat_one(px, py, pz, coils)
        elif not poses[:, 3:6].any():  # R = I: the basis form
            return self._gamma_flat(poses, coils)
        kk = poses.shape[0]
        ent = rotation_entries(poses)
        if kk == 1:
            rot = np.array(ent).reshape(1, 3, 3)
        else:
            rot = np.concatenate(ent, axis=1).reshape(kk, 3, 3)
        d = self._c3[coils] - poses[:, None, 0:3]  # c − p, (k, a, 3)
        q = d @ rot  # rows of Rᵀ(c − p)
        o = self._o[coils]
        qx, qy = q[..., 0], q[..., 1]
        u = qx + o * (qy - qx)  # offset along the coil's wave: q_x (o = 0) or q_y (o = 1)
        v = qy + o * (qx - qy)  # ... along its long sides
        gap = -q[..., 2]
        fpar, fz = wave_force(u, gap, k_, kz, lam, kph, np.sin, np.cos, np.exp)
        t = self._sign[coils] * end_torque(v, gap, kt, lam, kph, np.sin, np.exp)
        # F = R Fᵗ and R Tᵗ: F∥ and the intrinsic torque lie along the same translator
        # axis, R's column o (x for orientation 0, y for 1); Fz along its column 2
        rt = rot.transpose(0, 2, 1)[:, None]  # (k, 1, 3, 3): rows are R's columns
        axis = rt[:, :, 0] + o[..., None] * (rt[:, :, 1] - rt[:, :, 0])  # (k, a, 3)
        f = fpar[..., None] * axis + fz[..., None] * rt[:, :, 2]
        r = d - h * rt[:, :, 2]  # c − p_cm, p_cm = p + R (0, 0, h)
        out = np.empty((kk, 6, coils.shape[1]))
        f0, f1, f2 = f[..., 0], f[..., 1], f[..., 2]
        r0, r1, r2 = r[..., 0], r[..., 1], r[..., 2]
        out[:, 0], out[:, 1], out[:, 2] = f0, f1, f2
        ta = t[..., None] * axis
        out[:, 3] = ta[..., 0] + r1 * f2 - r2 * f1  # T = R Tᵗ + r × F
        out[:, 4] = ta[..., 1] + r2 * f0 - r0 * f2
        out[:, 5] = ta[..., 2] + r0 * f1 - r1 * f0
        return out

    def _gamma_flat(self, poses: FloatArray, coils: IntArray) -> FloatArray:
        """Γ (k, 6, a) at zero rotation as :math:`C_j v(p)` (:func:`_flat_basis`)."""
        lam, kph, h = self._consts[3], self._consts[4], self._consts[5]
        if poses.shape[0] == 1:
            px, py, pz = poses[0, 0:3].tolist()
            return self._gamma_flat_one(px, py, pz, coils)
        k = poses.shape[0]
        out = np.empty((k, 6, coils.shape[1]))
        n6 = 6 * self.n_coils
        for start in range(0, k, _FLAT_BLOCK):
            sl = slice(start, start + _FLAT_BLOCK)
            x, y, z = poses[sl, 0], poses[sl, 1], poses[sl, 2]
            amps = np.exp(-lam * z)
            sx, sy = kph * x, kph * y
            trig = np.stack([np.sin(sx), np.cos(sx), np.sin(sy), np.cos(sy)], 1)
            mult = np.stack([np.ones_like(x), x, y, z + h], axis=1)
            v = (amps[:, None, None] * trig[:, :, None] * mult[:, None, :]).reshape(-1, 16)
            g_all = v @ self._basis_t  # every coil at once, (kb, 6·n)
            kb = g_all.shape[0]
            rows = n6 * np.arange(kb)[:, None, None] + self._row_offsets  # (kb, 6, 1)
            out[sl] = g_all.ravel()[rows + coils[sl, None, :]]
        return out

    def _gamma_flat_one(self, px: float, py: float, pz: float, coils: IntArray) -> FloatArray:
        """:meth:`_gamma_flat` of one pose at zero rotation: v on Python floats."""
        lam, kph, h = self._consts[3], self._consts[4], self._consts[5]
        amp = math.exp(-lam * pz)
        arm = pz + h
        vals: list[float] = []
        for tr in (
            math.sin(kph * px),
            math.cos(kph * px),
            math.sin(kph * py),
            math.cos(kph * py),
        ):
            a = amp * tr
            vals += (a, a * px, a * py, a * arm)
        g1 = (np.array(vals) @ self._basis_t).reshape(6, self.n_coils)
        # g1[:, coils] (not take): its layout (F-ordered) is what the plan's BLAS calls saw
        return g1[:, coils[0]][None]

    # ---- generated C (allocator.emit) --------------------------------------------------------
    def emit_c(self, target: CTarget) -> ModelC:
        """The C of Γ and of the domain (:class:`allocator.emit.EmittableModel`):
        :func:`plants.maglev.codegen.planar_c`.

        Parameters
        ----------
        target : CTarget

        Returns
        -------
        ModelC
        """
        from ..codegen import planar_c

        return planar_c(self, target)

    def emit_schedule_c(self, schedule: CoilSchedule, target: CTarget) -> ScheduleC | None:
        """The C of a :class:`~plants.maglev.planar.schedule.PlanarSchedule` of this model
        (:func:`plants.maglev.codegen.planar_schedule_c`), None for another schedule.

        Recognised by what it is built on (this model, the attributes of its rule), not by
        its class: the schedule's module imports this one.

        Parameters
        ----------
        schedule : object
        target : CTarget

        Returns
        -------
        ScheduleC or None
        """
        from ..codegen import planar_schedule_c

        need = ("_hx", "_hy", "_inner", "_scale", "sigma_floor", "stroke", "n_active")
        if getattr(schedule, "model", None) is not self or not all(
            hasattr(schedule, a) for a in need
        ):
            return None
        return planar_schedule_c(schedule, target)

    def closed_form_kernel(
        self, schedule: CoilSchedule, *, build: bool = True
    ) -> ClosedFormKernel | None:
        """The compiled closed form on ``schedule`` for :meth:`allocator.Plan.run`, or None
        (:func:`plants.maglev.compiled.closed_form_kernel`).

        Parameters
        ----------
        schedule : object
        build : bool, optional
            Compile when the library is not in the cache.

        Returns
        -------
        ClosedFormKernel or None
        """
        from ..compiled import closed_form_kernel

        return closed_form_kernel(self, schedule, build=build)

    def full(self, poses: FloatArray) -> FloatArray:
        """Γ (k, 6, n_coils) of every coil at poses (k, 6).

        Parameters
        ----------
        poses : ndarray, shape (k, 6)
            :math:`(p_x, p_y, p_z, r_x, r_y, r_z)` [m, rad].

        Returns
        -------
        ndarray, shape (k, 6, n_coils)
        """
        coils = np.broadcast_to(np.arange(self.n_coils), (poses.shape[0], self.n_coils))
        return self.effectiveness(poses, coils)
