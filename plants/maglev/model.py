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

import math
from typing import Any

import numpy as np

from allocator.arrays import FloatArray, IntArray
from allocator.errors import ProblemError

from .first_harmonic import wave_force
from .geometry import coil_frame, stage_wrench
from .params import MaglevParameters

__all__ = ["MAX_THETA", "MaglevModel"]

#: Largest |θ| [rad] of the model (the small-angle range of the paper's set-up).
MAX_THETA = 0.1

# (sin, cos) of φ − 3π/2·j in terms of (sin φ, cos φ): period 4 in j
_QUAD = np.array(
    [((1, 0), (0, 1)), ((0, 1), (-1, 0)), ((-1, 0), (0, -1)), ((0, -1), (1, 0))], dtype=np.float64
)


def _in_domain(z: Any, th: Any) -> Any:
    """The pose domain, elementwise (floats or arrays): ``pz > 0`` and |θ| <= MAX_THETA."""
    return (z > 0.0) & (abs(th) <= MAX_THETA)


def _domain_error(z: float, th: float, j: int | None) -> None:
    """Raise the :class:`~allocator.ProblemError` of a pose outside the domain."""
    idx = "" if j is None else f"[{j}]"
    if not z > 0.0:
        raise ProblemError(f"pz{idx}: mechanical clearance must be finite and > 0, got {z}")
    raise ProblemError(
        f"theta{idx}: {th} rad is beyond the small-angle range |θ| <= {MAX_THETA} rad"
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
    #: Largest |θ| of the model [rad] (:data:`MAX_THETA`).
    max_theta = MAX_THETA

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
        self._centre_list = [float(c) for c in self.coil_centres]
        # the constants of _columns, read once (the parameters derive them on access)
        self._consts = (
            float(params.force_depth),
            float(params.com_height),
            float(params.lam),
            math.pi / params.tau_n,
            float(params.k_x),
            float(params.k_z),
        )
        # per coil k: Fx and Fz per ampere in terms of (sin φ, cos φ), φ = φ_0 at coil 0,
        # with the force constants folded in (the rows of _QUAD for k mod 4)
        q = _QUAD[np.arange(n) % 4]
        self._quad = (
            params.k_x * q[:, 0, 0],
            params.k_x * q[:, 0, 1],
            params.k_z * q[:, 1, 0],
            params.k_z * q[:, 1, 1],
        )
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
        """Raise :class:`~allocator.ProblemError` unless every pose (k, 3) is in the domain
        (:func:`_in_domain`: ``pz > 0`` and :math:`|\\theta| \\le` :data:`MAX_THETA`)."""
        z, th = poses[:, 1], poses[:, 2]
        ok = _in_domain(z, th)
        if not ok.all():
            j = int(np.argmax(~ok))
            _domain_error(float(z[j]), float(th[j]), None if poses.shape[0] == 1 else j)

    # ---- Γ ------------------------------------------------------------------------------
    def effectiveness(self, poses: FloatArray, coils: IntArray) -> FloatArray:
        """Γ (k, 3, a) of coils (k, a) at poses (k, 3) (see the module docstring).

        Evaluated in the layout (3, a, k), where every operation is a contiguous vector
        over the poses, and returned as a (k, 3, a) view of it.
        """
        self.check_poses(poses)
        p = self.params
        x, z, th = np.ascontiguousarray(poses.T)  # (k,) each, contiguous
        ct_ = np.ascontiguousarray(coils.T)  # (a, k)
        c = self.coil_centres[ct_]
        out = np.empty((3, ct_.shape[0], ct_.shape[1]))
        if self._periodic and not th.any():
            # θ = 0, nominal centres: φ_k = φ_0 − 3πk/2, two trig functions per pose
            amp = np.exp(-p.lam * z)
            phi = (np.pi / p.tau_n) * (x - self.coil_centres[0])
            s_, c_ = amp * np.sin(phi), amp * np.cos(phi)  # (k,)
            qxs, qxc, qzs, qzc = self._quad  # per coil: (sin, cos) of φ_k in (sin φ, cos φ)
            gx = np.multiply(qxs[ct_], s_, out=out[0])
            gx += qxc[ct_] * c_
            gz = np.multiply(qzs[ct_], s_, out=out[1])
            gz += qzc[ct_] * c_
            np.multiply(x - c, gz, out=out[2])
            out[2] -= (p.force_depth + z + p.com_height) * gx
        else:
            out[0], out[1], out[2] = self._columns(
                x, z, np.cos(th), np.sin(th), c, np.sin, np.cos, np.exp
            )
        return out.transpose(2, 0, 1)

    def effectiveness_at(
        self, pose: tuple[float, ...], coils: tuple[int, ...]
    ) -> list[tuple[float, float, float]]:
        """Γ of one pose as Python floats: one ``(Fx, Fz, Ty)`` column per coil.

        The same formula as :meth:`effectiveness` (:meth:`_columns`, evaluated on floats
        with :mod:`math`); :class:`allocator.Plan` uses it for one sample, where numpy's
        per-call overhead would dominate. ``pose`` is finite.
        """
        x, z, th = pose
        if not _in_domain(z, th):
            _domain_error(z, th, None)
        ct, st = math.cos(th), math.sin(th)
        centres = self._centre_list
        cols = self._columns
        sin, cos, exp = math.sin, math.cos, math.exp
        return [cols(x, z, ct, st, centres[k], sin, cos, exp) for k in coils]

    def _columns(
        self, x: Any, z: Any, ct: Any, st: Any, c: Any, sin: Any, cos: Any, exp: Any
    ) -> tuple[Any, Any, Any]:
        """``(Fx, Fz, Ty)`` per ampere of coils at centres ``c``: the model's one formula.

        Elementwise only, so that it runs on numpy arrays (poses (k, 1) against coils
        (k, a)) and on Python floats (one coil) alike; ``ct, st`` are cos θ and sin θ.
        """
        f, h, lam, k_phase, kx, kz = self._consts
        u, gap = coil_frame(x, z, ct, st, c, f)
        ftx, ftz = wave_force(u, gap, kx, kz, lam, k_phase, sin, cos, exp)
        return stage_wrench(ftx, ftz, 0.0, x, z, ct, st, c, f, h)

    def closed_form_kernel(self, schedule: Any, *, build: bool = True) -> Any:
        """The compiled closed form on ``schedule`` for :meth:`allocator.Plan.run`, or None.

        The generated C of :mod:`plants.maglev.codegen` (the same formulas), built into
        the user cache when ``build`` (:func:`plants.maglev.compiled.closed_form_kernel`);
        None without a C compiler, for a foreign schedule, with ``COILBENCH_NO_COMPILE``
        set, or (``build=False``) when it is not built yet.
        """
        from .compiled import closed_form_kernel

        return closed_form_kernel(self, schedule, build=build)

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
