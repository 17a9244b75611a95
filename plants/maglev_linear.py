"""The 3-DOF moving-magnet maglev linear actuator of seed 000 (commutation model).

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
:meth:`LinearMaglevActuator.flux_linkage_many` (virtual work), so force, torque and
back-EMF are mutually consistent for any θ.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from allocator import AllocationProblem, AllocationResult, Limits, allocate
from allocator._validate import FloatArray, as_float_array
from allocator.commutation import CommutationScheme
from allocator.errors import ProblemError

from .maglev_fast import MaglevCommutator
from .maglev_params import MaglevParameters

__all__ = ["LinearMaglevActuator"]


class LinearMaglevActuator:
    """Commutation model of the linear maglev actuator (seed 000).

    Parameters
    ----------
    params
        Device parameters; the defaults are documented in
        :class:`~plants.maglev_params.MaglevParameters` (sources and estimates).
    coil_offsets
        Optional per-coil corrections of the coil centres [m] used by the model (the
        paper's calibration adjusts these, section V).

    Notes
    -----
    Inputs: the coil currents (10). Outputs: the wrench ``[Fx, Fz, Ty]`` in N, N, N·m on
    the translator, about its centre of mass. Pose: ``px`` [m] along the coils (origin
    between coils 5 and 6), ``pz`` [m] the mechanical clearance, ``theta`` [rad].
    """

    name = "maglev_linear"
    wrench_names = ("Fx", "Fz", "Ty")

    def __init__(self, params: MaglevParameters | None = None, coil_offsets: object = None) -> None:
        self.params = params if params is not None else MaglevParameters()
        n = self.params.n_coils
        offsets = (
            np.zeros(n)
            if coil_offsets is None
            else as_float_array(coil_offsets, "coil_offsets", shape=(n,))
        )
        self.coil_offsets = offsets
        self.coil_centres: FloatArray = (
            np.arange(n) - (n - 1) / 2
        ) * self.params.coil_pitch + offsets
        self._schemes: dict[int, CommutationScheme] = {}
        self._commutators: dict[int, MaglevCommutator] = {}

    # ---- model ---------------------------------------------------------------------------
    @property
    def n_coils(self) -> int:
        """Number of coils."""
        return int(self.params.n_coils)

    def torque_arm(self, pz: float) -> float:
        """Distance from the coil force plane to the centre of mass at θ = 0 [m]."""
        return self.params.force_depth + float(pz) + self.params.com_height

    def _local(self, px: object, pz: object, theta: object) -> tuple[FloatArray, ...]:
        """Translator-frame coordinates of every coil's force point, (k, N) each."""
        x, z, th = np.broadcast_arrays(
            np.asarray(px, dtype=np.float64).reshape(-1),
            np.asarray(pz, dtype=np.float64).reshape(-1),
            np.asarray(theta, dtype=np.float64).reshape(-1),
        )
        f = self.params.force_depth
        cth, sth = np.cos(th)[:, None], np.sin(th)[:, None]
        dx = self.coil_centres[None, :] - x[:, None]  # c_k - px
        depth = z[:, None] + f  # force point below O at θ = 0
        u = cth * dx + sth * depth
        gap = cth * depth - sth * dx - f  # clearance seen by the coil top
        return x, z, cth, sth, u, gap

    def flux_linkage_many(self, px: object, pz: object, theta: object = 0.0) -> FloatArray:
        r"""Flux linkage per coil [Wb] of the model, shape (k, N).

        .. math:: \Lambda_k = -\frac{\tau_n}{\pi} K e^{-\lambda g_k}\cos(\pi u_k/\tau_n)

        Its gradient with respect to (px, pz, θ) is the force and torque (about the
        reference point O) per ampere, and its time derivative the back-EMF
        (reciprocity). Requires :math:`K_x = K_z` (a pure first harmonic).
        """
        p = self.params
        _, _, _, _, u, gap = self._local(px, pz, theta)
        return -(p.tau_n / np.pi) * p.k_x * np.exp(-p.lam * gap) * np.cos(np.pi * u / p.tau_n)

    def effectiveness_many(self, px: object, pz: object, theta: object = 0.0) -> FloatArray:
        """Γ for k poses at once, shape (k, 3, N) (arrays broadcast together)."""
        p = self.params
        x, z, cth, sth, u, gap = self._local(px, pz, theta)
        decay = np.exp(-p.lam * gap)
        phase = np.pi * u / p.tau_n
        ftx = -p.k_x * decay * np.sin(phase)
        ftz = p.k_z * decay * np.cos(phase)
        fx = cth * ftx + sth * ftz
        fz = -sth * ftx + cth * ftz
        # lever from the centre of mass to the force point (c_k, -force_depth)
        arm = p.com_height
        rx = self.coil_centres[None, :] - (x[:, None] + sth * arm)
        rz = -p.force_depth - (z[:, None] + cth * arm)
        ty = rz * fx - rx * fz
        return np.stack([fx, fz, ty], axis=1)

    def effectiveness(self, px: float, pz: float, theta: float = 0.0) -> FloatArray:
        """Model Γ(p), shape (3, N): wrench [N, N, N·m] per ampere of each coil (eq. 6)."""
        _check_pose(px, pz, theta)
        return self.effectiveness_many(px, pz, theta)[0]

    def loss_W(self, currents: object) -> FloatArray:
        """Ohmic loss :math:`\\sum_k R_k i_k^2` [W] of currents (..., N)."""
        i = np.asarray(currents, dtype=np.float64)
        return np.asarray(self.params.resistance * np.sum(i**2, axis=-1), dtype=np.float64)

    # ---- commutation ---------------------------------------------------------------------
    def scheme(self, n_active: int) -> CommutationScheme:
        """The commutation scheme with ``n_active`` coils (5..N; 5 is the minimum for
        decoupling three DOFs through the switches, paper ref. [5])."""
        if isinstance(n_active, bool) or not isinstance(n_active, (int, np.integer)):
            raise ProblemError(f"n_active: expected an integer, got {n_active!r}")
        n = int(n_active)
        if not 5 <= n <= self.n_coils:
            raise ProblemError(f"n_active: {n} does not fit; expected 5..{self.n_coils}")
        if n not in self._schemes:
            self._schemes[n] = CommutationScheme(n, self.params.coil_pitch, self.n_coils)
        return self._schemes[n]

    def commutate(
        self,
        wrench: object,
        px: float,
        pz: float,
        *,
        theta: float = 0.0,
        n_active: int = 5,
        backend: str = "closed-form",
        limits: Limits | None = None,
        **settings: Any,
    ) -> AllocationResult:
        """Currents of all N coils that produce ``wrench`` at pose (px, pz, θ).

        .. math::

            \\min_i \\sum_k i_k^2/d_k(p_x) \\quad\\text{s.t.}\\quad \\Gamma(p)\\,i = w

        with the raised-cosine weights :math:`d(p_x)` of the ``n_active`` scheme (0 for
        inactive coils, which therefore carry no current).

        Parameters
        ----------
        wrench
            ``[Fx, Fz, Ty]`` [N, N, N·m].
        px, pz, theta
            Pose: position along the stroke [m], mechanical clearance [m], angle [rad].
        n_active
            Active coils (5..10).
        backend
            Allocator backend name.
        limits
            Optional :class:`allocator.Limits` box for all N coils.
        **settings
            Passed to the backend.
        """
        sch = self.scheme(n_active)
        _check_pose(px, pz, theta)
        d = sch.full_weights(sch.check_position(px))
        gam = self.effectiveness_many(px, pz, theta)[0]
        problem = AllocationProblem(gam, wrench, d, limits=limits)
        return allocate(problem, backend=backend, **settings)

    def commutate_trajectory(
        self,
        wrenches: object,
        px: object,
        pz: object,
        *,
        theta: object = None,
        n_active: int = 5,
    ) -> FloatArray:
        """Closed-form currents (k, N) for k poses, vectorised (no loop over samples).

        Eq. 16 with the ``n_active`` scheme's weights at each ``px``; ``pz`` and ``theta``
        are scalars or arrays of shape (k,). Equals :meth:`commutate` sample by sample
        (tested) at a fraction of the cost; see :class:`~plants.maglev_fast.MaglevCommutator`.
        """
        return self.commutator(n_active).trajectory(wrenches, px, pz, theta)

    def commutator(self, n_active: int = 5) -> MaglevCommutator:
        """The persistent fast-path commutator of a scheme (built once, cached)."""
        com = self._commutators.get(n_active)
        if com is None:
            com = self._commutators[n_active] = MaglevCommutator(self, n_active)
        return com


def _check_pose(px: float, pz: float, theta: float) -> None:
    for name, v in (("px", px), ("pz", pz), ("theta", theta)):
        if not np.isfinite(v):
            raise ProblemError(f"{name}: must be finite, got {v}")
    if not pz > 0:
        raise ProblemError(f"pz: mechanical clearance must be > 0, got {pz}")
    if abs(theta) > 0.1:
        raise ProblemError(f"theta: {theta} rad is beyond the small-angle range |θ| <= 0.1 rad")
