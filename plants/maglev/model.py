"""The commutation model Γ(px, pz, θ) of the linear maglev actuator (seed 000, eqs. 3-6).

Single-coil model (eqs. 3-5) with the translator angle θ: coil ``k`` at :math:`c_k`,
translator reference point O (the magnet underside below the centre of mass) at
:math:`(p_x, p_z)` above the coil tops, rotated by θ about y. The coil's force point P_k
lies ``f = force_depth`` below its top; in the translator frame it sits at
:math:`(u_k, -(g_k + f))` with

.. math::

    u_k = \\cos\\theta\\,(c_k - p_x) + \\sin\\theta\\,(p_z + f), \\qquad
    g_k = \\cos\\theta\\,(p_z + f) - \\sin\\theta\\,(c_k - p_x) - f,

and the force on the translator is, in that frame,

.. math::

    F^t_k = i_k\\,e^{-\\lambda g_k}
    \\begin{bmatrix} K_x \\sin(-\\pi u_k/\\tau_n) \\\\ K_z \\cos(\\pi u_k/\\tau_n)\\end{bmatrix},
    \\qquad K_x = 4NB_z\\tau_n,\\; K_z = 4\\sqrt2 NB_{xy}\\tau_n .

Rotated back to the coil frame, :math:`F = R(\\theta) F^t`, it acts at the coil's force
plane (``force_depth`` below the coil top), so the torque about the centre of mass is
:math:`T_y = r_z F_x - r_x F_z`. At θ = 0 this is exactly eqs. 3-4 with the torque arm
``force_depth + pz + com_height``. The model derives from the flux linkage
:meth:`MaglevModel.flux_linkage` (virtual work), so force, torque and back-EMF are
mutually consistent for any θ.

At θ = 0 with nominal coil centres the coils sit exactly 270° apart electrically
(pitch :math:`3/2\\,\\tau_n`), so every force entry is :math:`\\pm K e^{-\\lambda p_z}\\sin\\varphi`
or :math:`\\pm K e^{-\\lambda p_z}\\cos\\varphi` of one angle φ: :meth:`MaglevModel.effectiveness`
then evaluates two trigonometric functions per pose. That is the same formula with
:math:`\\cos\\theta = 1`, :math:`\\sin\\theta = 0` and :math:`\\varphi_k = \\varphi_0 - 3\\pi k/2`
(tested equal to the general branch and to the gradient of the flux linkage).
"""

from __future__ import annotations

import numpy as np

from allocator.arrays import FloatArray, IntArray
from allocator.errors import ProblemError

from .params import MaglevParameters

__all__ = ["MAX_THETA", "MaglevModel"]

#: Largest |θ| [rad] of the model (the small-angle range of the paper's set-up).
MAX_THETA = 0.1

# (sin, cos) of φ − 3π/2·j in terms of (sin φ, cos φ): period 4 in j
_QUAD = np.array(
    [((1, 0), (0, 1)), ((0, 1), (-1, 0)), ((-1, 0), (0, -1)), ((0, -1), (1, 0))], dtype=np.float64
)


class MaglevModel:
    """Γ of the maglev actuator: an :class:`allocator.EffectivenessModel`.

    Parameters
    ----------
    params
        Device parameters (:class:`~plants.maglev.params.MaglevParameters`).
    coil_offsets
        Per-coil corrections of the coil centres [m] (section V's calibration), shape
        (n_coils,), finite; ``None`` = nominal.

    Notes
    -----
    Pose ``(px, pz, theta)``: position along the coils [m] (origin between the two
    middle coils), mechanical clearance [m] (> 0), angle about y [rad]
    (:math:`|\\theta| \\le` :data:`MAX_THETA`). Wrench ``[Fx, Fz, Ty]`` [N, N, N·m] about
    the centre of mass, per ampere.
    """

    n_dof = 3
    pose_size = 3

    def __init__(self, params: MaglevParameters, coil_offsets: FloatArray | None = None) -> None:
        self.params = params
        self.n_coils = n = int(params.n_coils)
        nominal = (np.arange(n) - (n - 1) / 2) * params.coil_pitch
        offsets = np.zeros(n) if coil_offsets is None else np.asarray(coil_offsets, np.float64)
        if offsets.shape != (n,) or not np.isfinite(offsets).all():
            raise ProblemError(f"coil_offsets: expected {n} finite values [m], got {offsets!r}")
        self.coil_offsets = offsets.copy()
        self.coil_centres: FloatArray = nominal + self.coil_offsets
        for arr in (self.coil_offsets, self.coil_centres):
            arr.setflags(write=False)
        # the two-trig structure: nominal centres at a pitch of exactly 3/2 τn
        self._periodic = bool(
            not self.coil_offsets.any() and params.coil_pitch == 1.5 * params.tau_n
        )

    def __repr__(self) -> str:
        kind = "nominal" if not self.coil_offsets.any() else "calibrated"
        return f"MaglevModel({self.n_coils} coils, {kind} centres)"

    # ---- the pose domain (the one copy of the maglev pose checks) -----------------------
    @staticmethod
    def check_poses(poses: FloatArray) -> None:
        """Raise :class:`~allocator.ProblemError` unless every ``pz > 0`` and
        :math:`|\\theta| \\le` :data:`MAX_THETA` (poses (k, 3), finite)."""
        z, th = poses[:, 1], poses[:, 2]
        bad_z = ~(z > 0.0)
        if bad_z.any():
            j = int(np.argmax(bad_z))
            where = "pz" if poses.shape[0] == 1 else f"pz[{j}]"
            raise ProblemError(f"{where}: mechanical clearance must be > 0, got {z[j]}")
        bad_t = ~(np.abs(th) <= MAX_THETA)
        if bad_t.any():
            j = int(np.argmax(bad_t))
            where = "theta" if poses.shape[0] == 1 else f"theta[{j}]"
            raise ProblemError(
                f"{where}: {th[j]} rad is beyond the small-angle range |θ| <= {MAX_THETA} rad"
            )

    # ---- Γ ------------------------------------------------------------------------------
    def effectiveness(self, poses: FloatArray, coils: IntArray) -> FloatArray:
        """Γ (k, 3, a) of coils (k, a) at poses (k, 3) (see the module docstring)."""
        self.check_poses(poses)
        p = self.params
        x, z, th = poses[:, 0:1], poses[:, 1:2], poses[:, 2:3]
        c = self.coil_centres[coils]  # (k, a)
        f, h = p.force_depth, p.com_height
        if self._periodic and not th.any():
            amp = np.exp(-p.lam * z)
            phi = (np.pi / p.tau_n) * (x - self.coil_centres[0])
            s, co = amp * np.sin(phi), amp * np.cos(phi)
            q = _QUAD[coils % 4]  # (k, a, 2, 2)
            gx = p.k_x * (q[..., 0, 0] * s + q[..., 0, 1] * co)
            gz = p.k_z * (q[..., 1, 0] * s + q[..., 1, 1] * co)
            gt = (x - c) * gz - (f + z + h) * gx
            return np.stack((gx, gz, gt), axis=1)
        ct, st = np.cos(th), np.sin(th)
        dx = c - x
        depth = z + f
        decay = np.exp(-p.lam * (ct * depth - st * dx - f))
        phase = (np.pi / p.tau_n) * (ct * dx + st * depth)
        ftx = -p.k_x * decay * np.sin(phase)
        ftz = p.k_z * decay * np.cos(phase)
        gx = ct * ftx + st * ftz
        gz = ct * ftz - st * ftx
        # lever from the centre of mass to the force point (c_k, -force_depth)
        gt = (-f - (z + ct * h)) * gx - (c - (x + st * h)) * gz
        return np.stack((gx, gz, gt), axis=1)

    def flux_linkage(self, poses: FloatArray) -> FloatArray:
        r"""Flux linkage per coil [Wb] at poses (k, 3), shape (k, n_coils).

        .. math:: \Lambda_k = -\frac{\tau_n}{\pi} K e^{-\lambda g_k}\cos(\pi u_k/\tau_n)

        Its gradient with respect to (px, pz, θ) is the force and torque (about the
        reference point O) per ampere, and its time derivative the back-EMF
        (reciprocity). Requires :math:`K_x = K_z` (a pure first harmonic).
        """
        self.check_poses(poses)
        p = self.params
        x, z, th = poses[:, 0:1], poses[:, 1:2], poses[:, 2:3]
        ct, st = np.cos(th), np.sin(th)
        dx = self.coil_centres[None, :] - x
        depth = z + p.force_depth
        u = ct * dx + st * depth
        gap = ct * depth - st * dx - p.force_depth
        return -(p.tau_n / np.pi) * p.k_x * np.exp(-p.lam * gap) * np.cos(np.pi * u / p.tau_n)
