"""6-DOF rigid-body dynamics of the planar translator (Newton-Euler, with gravity).

State: the centre of mass :math:`p_{cm}` [m] and its velocity :math:`v` [m/s] in world
axes, the attitude :math:`R` (3 × 3, body to world) and the angular momentum about the
centre of mass :math:`L` [N·m·s] in world axes. With the wrench :math:`(F, T)` about the
centre of mass held over a sample :math:`T_s`,

.. math::

    m\\dot v = F - m g e_z, \\qquad \\dot L = T, \\qquad
    \\dot R = [\\omega]_\\times R, \\quad \\omega = R J^{-1} R^\\top L,

(:math:`J` the principal inertia in body axes; :math:`\\dot L = T` is Euler's equation
:math:`J\\dot\\Omega + \\Omega\\times J\\Omega = R^\\top T` written in world axes). The
translation is integrated exactly (the current loops give the charge
:math:`\\int i\\,dt` and its integral, as in :class:`~plants.maglev.dynamics.RigidTranslator`);
:math:`L` exactly for the held torque; :math:`R` by the exponential map of the
mid-sample :math:`\\omega` (one fixed-point pass), which keeps :math:`R` orthonormal. With
no torque, :math:`L` is conserved exactly and the kinetic energy to the order of
:math:`(\\omega T_s)^3` per step.

The pose of the reference point (the model's) is :math:`p = p_{cm} - R(0, 0, h)` and
:math:`(r_x, r_y, r_z)` from :math:`R = R_z R_y R_x`.
"""

from __future__ import annotations

import math

import numpy as np

from allocator.arrays import FloatArray
from allocator.errors import ProblemError

from .params import PlanarParameters
from .true import rotation

__all__ = ["RigidBody6", "angles", "expm_so3"]


def expm_so3(w: FloatArray) -> FloatArray:
    """Rodrigues' formula: :math:`\\exp([w]_\\times)` (3, 3) for a rotation vector ``w``.

    .. math:: e^{[w]_\\times} = I + \\frac{\\sin\\phi}{\\phi}[w]_\\times
              + \\frac{1 - \\cos\\phi}{\\phi^2}[w]_\\times^2, \\qquad \\phi = \\lVert w \\rVert

    Parameters
    ----------
    w : ndarray, shape (3,)
        [rad].

    Returns
    -------
    ndarray, shape (3, 3)
    """
    th = float(math.sqrt(float(w @ w)))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-8:  # series to second order; the error is below rounding here
        return np.eye(3) + k + 0.5 * (k @ k)
    return np.eye(3) + (math.sin(th) / th) * k + ((1.0 - math.cos(th)) / th**2) * (k @ k)


def angles(rot: FloatArray) -> tuple[float, float, float]:
    """``(rx, ry, rz)`` of :math:`R = R_z(r_z) R_y(r_y) R_x(r_x)`.

    Parameters
    ----------
    rot : ndarray, shape (3, 3)

    Returns
    -------
    rx, ry, rz : float
    """
    ry = -math.asin(max(-1.0, min(1.0, float(rot[2, 0]))))
    rx = math.atan2(float(rot[2, 1]), float(rot[2, 2]))
    rz = math.atan2(float(rot[1, 0]), float(rot[0, 0]))
    return rx, ry, rz


class RigidBody6:
    """The planar translator as a rigid body (see the module docstring).

    Parameters
    ----------
    params
        Mass, principal inertias (body axes) and the centre-of-mass height above the
        magnet face.
    gravity
        Gravitational acceleration along −z [m/s²] (≥ 0).
    """

    def __init__(self, params: PlanarParameters, gravity: float = 9.81) -> None:
        if not (math.isfinite(gravity) and gravity >= 0):
            raise ProblemError(f"gravity: must be finite and >= 0, got {gravity}")
        self.mass = float(params.mass)
        self.inertia = np.array([params.inertia_xx, params.inertia_yy, params.inertia_zz])
        self.h = float(params.com_height)
        self.g = float(gravity)
        self.p: FloatArray = np.zeros(3)
        self.v: FloatArray = np.zeros(3)
        self.R: FloatArray = np.eye(3)
        self.L: FloatArray = np.zeros(3)

    # ---- state ----------------------------------------------------------------------------
    def set_pose(self, pose: FloatArray) -> None:
        """Place the reference point at ``pose`` (6,), at rest.

        Parameters
        ----------
        pose : ndarray, shape (6,)
        """
        self.R = rotation(float(pose[3]), float(pose[4]), float(pose[5]))
        self.p = np.asarray(pose[:3], dtype=np.float64) + self.R[:, 2] * self.h
        self.v = np.zeros(3)
        self.L = np.zeros(3)

    def omega(self, rot: FloatArray | None = None, mom: FloatArray | None = None) -> FloatArray:
        """Angular velocity in world axes, :math:`R J^{-1} R^\\top L` [rad/s].

        Parameters
        ----------
        rot : ndarray, shape (3, 3), optional
            :math:`R` (default: the body's).
        mom : ndarray, shape (3,), optional
            :math:`L` (default: the body's).

        Returns
        -------
        ndarray, shape (3,)
        """
        r = self.R if rot is None else rot
        lm = self.L if mom is None else mom
        return np.asarray(r @ ((r.T @ lm) / self.inertia), dtype=np.float64)

    def twist(self) -> FloatArray:
        """``[v, ω]`` (6,) of the centre of mass, world axes.

        Returns
        -------
        ndarray, shape (6,)
        """
        return np.concatenate([self.v, self.omega()])

    def pose(self) -> FloatArray:
        """Pose (6,) of the reference point.

        Returns
        -------
        ndarray, shape (6,)
        """
        p = self.p - self.R[:, 2] * self.h
        return np.array([p[0], p[1], p[2], *angles(self.R)])

    def com_pose(self) -> FloatArray:
        """``(x, y, z, rx, ry, rz)`` of the centre of mass.

        Returns
        -------
        ndarray, shape (6,)
        """
        return np.array([*self.p, *angles(self.R)])

    def kinetic_energy(self) -> float:
        """:math:`\\tfrac12 m v^2 + \\tfrac12 L\\cdot\\omega` [J].

        Returns
        -------
        float
        """
        return float(0.5 * self.mass * (self.v @ self.v) + 0.5 * (self.L @ self.omega()))

    def mid_pose(self, dt: float) -> FloatArray:
        """The reference point's pose half a sample ahead (where Γ is held).

        Parameters
        ----------
        dt : float
            Sample time [s].

        Returns
        -------
        ndarray, shape (6,)
        """
        rot = expm_so3(0.5 * dt * self.omega()) @ self.R
        p = self.p + 0.5 * dt * self.v - rot[:, 2] * self.h
        return np.array([p[0], p[1], p[2], *angles(rot)])

    # ---- one sample -----------------------------------------------------------------------
    def step(self, wrench_q1: FloatArray, wrench_q2: FloatArray, dt: float) -> None:
        """Advance one sample.

        Parameters
        ----------
        wrench_q1
            :math:`\\int_0^{T_s} (F, T)\\,dt` (6,) [N·s, N·m·s] of the actuator.
        wrench_q2
            :math:`\\int_0^{T_s}\\!\\int_0^t F` (3,) [N·s²] (only the force is needed).
        dt
            The sample time [s].
        """
        g = np.array([0.0, 0.0, -self.g])
        self.p = self.p + self.v * dt + wrench_q2[:3] / self.mass + 0.5 * g * dt * dt
        self.v = self.v + wrench_q1[:3] / self.mass + g * dt
        l_mid = self.L + 0.5 * wrench_q1[3:]
        w0 = self.omega(self.R, l_mid)
        r_half = expm_so3(0.5 * dt * w0) @ self.R
        w_mid = self.omega(r_half, l_mid)
        self.R = expm_so3(dt * w_mid) @ self.R
        self.L = self.L + wrench_q1[3:]
