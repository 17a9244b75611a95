"""Dynamics of the maglev actuator: amplifiers, coils, translator.

Per coil (all coils alike, :math:`R`, :math:`L` of
:class:`~plants.maglev.params.MaglevParameters`): an analog PI current loop drives the coil
through a supply-limited output stage,

.. math::

    v = \\mathrm{sat}_{\\pm V}\\big(K_p (r - i) + K_i \\xi\\big), \\quad
    L\\,\\dot i = v - R i - e, \\quad \\dot\\xi = r - i,

with the pole-zero cancelling gains :math:`K_p = \\omega_c L`, :math:`K_i = \\omega_c R`, so
that :math:`i/r = \\omega_c/(s + \\omega_c)` (``current_bandwidth``). :math:`r = g_k i_{cmd}
+ o_k` holds the amplifier's gain and offset errors and :math:`e = \\Gamma^T\\nu` is the
back-EMF of the twist :math:`\\nu = [v_x, v_z, \\omega_y]` of the centre of mass
(reciprocity).

Translator: a rigid body with mass :math:`m` and pitch inertia :math:`I_{yy}`, state the
centre of mass :math:`(x_c, z_c, \\theta)` and its twist,
:math:`M\\dot\\nu = \\Gamma_{true}\\,i - [0, m g, 0]`.

Discretisation over one controller sample :math:`T` (ZOH on :math:`r`, back-EMF and Γ held
at the mid-sample pose): the linear current loop is integrated exactly, together with
:math:`Q_1 = \\int_0^T i\\,dt` and :math:`Q_2 = \\int_0^T\\!\\int_0^t i`, from one matrix
exponential; then :math:`\\nu^+ = \\nu + M^{-1}(\\Gamma Q_1 + f_g T)` and
:math:`p^+ = p + \\nu T + M^{-1}(\\Gamma Q_2 + f_g T^2/2)`, exact for a constant Γ. When a
voltage leaves :math:`\\pm V` at either end of the sample, the sample is re-integrated in
``saturation_substeps`` exact R-L steps with the clamped voltage and a frozen integrator
(anti-windup).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.linalg import expm

from allocator.arrays import FloatArray
from allocator.errors import ProblemError

from .params import MaglevParameters

__all__ = ["CoilDrive", "CurrentLoops", "RigidTranslator", "StepResult"]


class CoilDrive(Protocol):
    """What the current loops read of a device: per-coil R [Ω] and L [H], the supply [V],
    the current-loop bandwidth [Hz] and the number of coils (both maglev actuators'
    parameter sets)."""

    @property
    def resistance(self) -> float:
        """Coil resistance :math:`R` [Ω]."""
        ...

    @property
    def inductance(self) -> float:
        """Coil inductance :math:`L` [H]."""
        ...

    @property
    def supply_voltage(self) -> float:
        """Amplifier supply :math:`V` [V]."""
        ...

    @property
    def current_bandwidth(self) -> float:
        """Closed-loop bandwidth of the current loops [Hz]."""
        ...

    @property
    def n_coils(self) -> int:
        """Number of coils."""
        ...


@dataclass(frozen=True)
class StepResult:
    """What the electrical side delivers over one sample.

    Parameters
    ----------
    q1, q2
        :math:`\\int i\\,dt` [A·s] and :math:`\\iint i\\,dt^2` [A·s²] per coil.
    v_peak
        Largest |voltage| of each coil over the sample ends [V].
    saturated
        True when any coil hit the supply during the sample.
    """

    q1: FloatArray
    q2: FloatArray
    v_peak: FloatArray
    saturated: bool


class CurrentLoops:
    """The N analog current loops with R-L coils, exactly discretised.

    Parameters
    ----------
    params
        Device parameters (R, L, supply, current-loop bandwidth, number of coils): a
        :class:`CoilDrive`, e.g. :class:`~plants.maglev.params.MaglevParameters` or
        :class:`~plants.maglev.planar.params.PlanarParameters`.
    dt
        Controller sample time [s].
    saturation_substeps
        Sub-steps used for a sample in which a voltage saturates.
    """

    def __init__(self, params: CoilDrive, dt: float, saturation_substeps: int = 10) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ProblemError(f"dt: sample time must be finite and > 0, got {dt}")
        if saturation_substeps < 1:
            raise ProblemError(f"saturation_substeps: must be >= 1, got {saturation_substeps}")
        self.R, self.L = float(params.resistance), float(params.inductance)
        self.V = float(params.supply_voltage)
        wc = 2.0 * math.pi * float(params.current_bandwidth)
        self.kp, self.ki = wc * self.L, wc * self.R
        self.dt, self.n_sub = float(dt), int(saturation_substeps)
        n = int(params.n_coils)
        a = np.zeros((6, 6))
        # states i, xi, q1, q2; inputs r, e
        a[0, :] = [
            -(self.R + self.kp) / self.L,
            self.ki / self.L,
            0,
            0,
            self.kp / self.L,
            -1 / self.L,
        ]
        a[1, :] = [-1, 0, 0, 0, 1, 0]
        a[2, 0] = 1.0
        a[3, 2] = 1.0
        phi = expm(a * self.dt)
        self._phi = phi[:4, :4].T.copy()  # row-vector form: x+ = x @ phi + u @ gam
        self._gam = phi[:4, 4:].T.copy()
        self.i: FloatArray = np.zeros(n)
        self.xi: FloatArray = np.zeros(n)

    def voltage(self, r: FloatArray, i: FloatArray, xi: FloatArray) -> FloatArray:
        """Unsaturated output-stage voltage [V].

        :math:`K_p(r - i) + K_i\\xi`.

        Parameters
        ----------
        r : ndarray
            Current references [A].
        i : ndarray
            Coil currents [A].
        xi : ndarray
            Integrator states :math:`\\xi = \\int (r - i)\\,dt` [A·s].

        Returns
        -------
        ndarray
            [V], before the supply's saturation.
        """
        return np.asarray(self.kp * (r - i) + self.ki * xi, dtype=np.float64)

    def set_steady(self, r: FloatArray, e: FloatArray | None = None) -> None:
        """Start at the steady state for a constant reference ``r``.

        With a constant back-EMF ``e`` (default 0).

        Parameters
        ----------
        r : ndarray
            Current references [A].
        e : ndarray, optional
            Back-EMF [V].
        """
        r = np.asarray(r, dtype=np.float64)
        emf = np.zeros_like(r) if e is None else np.asarray(e, dtype=np.float64)
        self.i = r.copy()
        self.xi = (self.R * r + emf) / self.ki

    def step(self, r: FloatArray, e: FloatArray) -> StepResult:
        """Advance one sample with ``r`` [A] and back-EMF ``e`` [V] held.

        Parameters
        ----------
        r : ndarray
            Current references [A].
        e : ndarray
            Back-EMF [V].

        Returns
        -------
        StepResult
            The current's integrals over the sample, the peak voltage and saturation.
        """
        ph, gm = self._phi, self._gam
        i0, xi0 = self.i, self.xi
        v0 = self.kp * (r - i0) + self.ki * xi0
        # x+ = [i, xi, 0, 0] @ phi + [r, e] @ gam, written out for N coils
        x = np.outer(i0, ph[0]) + np.outer(xi0, ph[1]) + np.outer(r, gm[0]) + np.outer(e, gm[1])
        v1 = self.kp * (r - x[:, 0]) + self.ki * x[:, 1]
        v_peak = np.maximum(np.abs(v0), np.abs(v1))
        if v_peak.max() <= self.V:
            self.i, self.xi = x[:, 0], x[:, 1]
            return StepResult(x[:, 2], x[:, 3], v_peak, False)
        return self._saturated_step(r, e)

    def _saturated_step(self, r: FloatArray, e: FloatArray) -> StepResult:
        h = self.dt / self.n_sub
        a = math.exp(-self.R * h / self.L)
        tau = self.L / self.R
        i, xi = self.i.copy(), self.xi.copy()
        q1, q2 = np.zeros_like(i), np.zeros_like(i)
        v_peak = np.zeros_like(i)
        for _ in range(self.n_sub):
            v_raw = self.voltage(r, i, xi)
            v = np.clip(v_raw, -self.V, self.V)
            v_peak = np.maximum(v_peak, np.abs(v))
            i_inf = (v - e) / self.R
            seg = i_inf * h + (i - i_inf) * (1.0 - a) * tau  # exact ∫ i over the sub-step
            seg2 = i_inf * h * h / 2 + (i - i_inf) * tau * (h - (1.0 - a) * tau)
            q2 += q1 * h + seg2
            q1 += seg
            free = np.abs(v_raw) <= self.V
            xi = np.where(free, xi + h * (r - i), xi)
            i = a * i + (1.0 - a) * i_inf
        self.i, self.xi = i, xi
        return StepResult(q1, q2, v_peak, True)


class RigidTranslator:
    """3-DOF rigid translator: centre of mass and its twist.

    The state is (x_c, z_c, θ) and its rate.

    Parameters
    ----------
    params
        Mass, pitch inertia and the centre-of-mass height above the magnet underside.
    gravity
        Gravitational acceleration along −z [m/s²]; 0 for the paper's rig on its side.
    """

    def __init__(self, params: MaglevParameters, gravity: float = 9.81) -> None:
        if not (math.isfinite(gravity) and gravity >= 0):
            raise ProblemError(f"gravity: must be finite and >= 0, got {gravity}")
        self.h = float(params.com_height)
        self.m_diag: FloatArray = np.array([params.mass, params.mass, params.inertia_yy])
        self.f_g: FloatArray = np.array([0.0, -params.mass * gravity, 0.0])
        self.p: FloatArray = np.zeros(3)
        self.v: FloatArray = np.zeros(3)

    def set_pose(self, px: float, pz: float, theta: float) -> None:
        """Place the reference point O at (px, pz) with angle θ, at rest.

        Parameters
        ----------
        px, pz, theta : float
            [m, m, rad].
        """
        self.p = np.array([px + math.sin(theta) * self.h, pz + math.cos(theta) * self.h, theta])
        self.v = np.zeros(3)

    def pose(self, p: FloatArray | None = None) -> FloatArray:
        """Pose (px, pz, θ) of O for a centre-of-mass state ``p``.

        Parameters
        ----------
        p : ndarray, optional
            A centre-of-mass position state (default: the current one).

        Returns
        -------
        ndarray, shape (3,)
            :math:`(p_x, p_z, \\theta)` of O [m, m, rad].
        """
        q = self.p if p is None else p
        th = float(q[2])
        return np.array([q[0] - math.sin(th) * self.h, q[1] - math.cos(th) * self.h, th])

    def mid_pose(self, dt: float) -> FloatArray:
        """Pose half a sample ahead, where Γ is frozen for the step.

        Parameters
        ----------
        dt : float
            Sample time [s].

        Returns
        -------
        ndarray, shape (3,)
        """
        return self.pose(self.p + 0.5 * dt * self.v)

    def step(self, gamma: FloatArray, q1: FloatArray, q2: FloatArray, dt: float) -> FloatArray:
        """Advance one sample; returns the mean wrench over it [N, N, N·m].

        With Γ frozen, the wrench over the sample is :math:`\\Gamma q_1 / \\Delta t` on
        average (and :math:`\\Gamma q_2` its second integral), which advances
        :math:`M\\ddot p = w - [0, m g, 0]^T` exactly.

        Parameters
        ----------
        gamma : ndarray, shape (3, N)
            Γ at the mid pose.
        q1, q2 : ndarray, shape (N,)
            :math:`\\int i\\,dt` [A·s] and :math:`\\iint i\\,dt^2` [A·s²] (:class:`StepResult`).
        dt : float
            Sample time [s].

        Returns
        -------
        ndarray, shape (3,)
        """
        impulse = gamma @ q1
        self.p = self.p + self.v * dt + (gamma @ q2 + self.f_g * dt * dt / 2) / self.m_diag
        self.v = self.v + (impulse + self.f_g * dt) / self.m_diag
        return np.asarray(impulse / dt, dtype=np.float64)
