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

from typing import TYPE_CHECKING, Any

import numpy as np

from allocator import AllocationProblem, AllocationResult, Limits
from allocator._validate import FloatArray
from allocator.commutation import CommutationScheme
from allocator.errors import ProblemError

from ._checks import as_count, as_real_array, as_scalar, check_instance
from .maglev_fast import MaglevCommutator
from .maglev_params import MaglevParameters
from .maglev_realtime import (
    ConstrainedCommutator,
    annotate,
    check_dt,
    check_options,
    check_path,
    slew_bounds,
)

if TYPE_CHECKING:
    from allocator import Allocator
    from allocator.limits import Amplifier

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
        if params is not None:
            check_instance(params, MaglevParameters, "params")
        self.params = params if params is not None else MaglevParameters()
        n = self.params.n_coils
        offsets = (
            np.zeros(n)
            if coil_offsets is None
            else as_real_array(coil_offsets, "coil_offsets", shape=(n,))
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
        return self.params.force_depth + as_scalar(pz, "pz") + self.params.com_height

    def _poses(self, px: object, pz: object, theta: object) -> tuple[FloatArray, ...]:
        """Validated pose arrays of the vectorised model (finite, real, broadcastable)."""
        x = as_real_array(px, "px")
        z = as_real_array(pz, "pz")
        th = as_real_array(theta, "theta")
        try:
            np.broadcast_shapes(x.shape, z.shape, th.shape)
        except ValueError as exc:
            raise ProblemError(
                f"px, pz, theta: shapes {x.shape}, {z.shape}, {th.shape} do not broadcast"
            ) from exc
        return x, z, th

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
        _, _, _, _, u, gap = self._local(*self._poses(px, pz, theta))
        return -(p.tau_n / np.pi) * p.k_x * np.exp(-p.lam * gap) * np.cos(np.pi * u / p.tau_n)

    def effectiveness_many(self, px: object, pz: object, theta: object = 0.0) -> FloatArray:
        """Γ for k poses at once, shape (k, 3, N) (arrays broadcast together)."""
        return self._effectiveness_many(*self._poses(px, pz, theta))

    def _effectiveness_many(self, px: object, pz: object, theta: object) -> FloatArray:
        """:meth:`effectiveness_many` of already validated poses."""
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
        px, pz, theta = _check_pose(px, pz, theta)
        return self._effectiveness_many(px, pz, theta)[0]

    def loss_W(self, currents: object) -> FloatArray:
        """Ohmic loss :math:`\\sum_k R_k i_k^2` [W] of currents (..., N)."""
        i = as_real_array(currents, "currents")
        if i.ndim == 0 or i.shape[-1] != self.n_coils:
            raise ProblemError(
                f"currents: expected shape (..., {self.n_coils}) (one per coil), got {i.shape}"
            )
        return np.asarray(self.params.resistance * np.sum(i**2, axis=-1), dtype=np.float64)

    # ---- commutation ---------------------------------------------------------------------
    def scheme(self, n_active: int) -> CommutationScheme:
        """The commutation scheme with ``n_active`` coils (5..N; 5 is the minimum for
        decoupling three DOFs through the switches, paper ref. [5])."""
        n = as_count(n_active, "n_active", 5, self.n_coils)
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
        amplifier: Amplifier | None = None,
        previous_currents: object = None,
        velocity: object = None,
        dt: float | None = None,
        mode: str = "priority",
        gamma: float = 1e6,
        priority_weights: object = None,
        solver: Allocator | None = None,
        **settings: Any,
    ) -> AllocationResult:
        """Currents of all N coils that produce ``wrench`` at pose (px, pz, θ).

        .. math::

            \\min_i \\sum_k i_k^2/d_k(p_x) \\quad\\text{s.t.}\\quad \\Gamma(p)\\,i = w,
            \\quad i_{lo} \\le i \\le i_{hi}

        with the raised-cosine weights :math:`d(p_x)` of the ``n_active`` scheme (0 for
        inactive coils, which therefore carry no current). The box is the intersection
        of

        * ``limits`` (a ready box for all N coils);
        * the amplifier's peak current scaled by the fading weight,
          :math:`|i_k| \\le d_k\\, i_{peak,k}`, so that the attainable wrench set shrinks
          continuously at a switch and the currents stay continuous there even where
          the demand becomes unreachable;
        * with ``previous_currents``, the voltage-slew window of
          :func:`allocator.limits.slew_window`: :math:`a\\,i_{prev} + (1-a)(\\pm V - e)/R`,
          :math:`a = e^{-R\\Delta t/L}`, back-EMF :math:`e = \\Gamma^\\top [v_x, v_z, \\omega_y]`.

        Where the slew window misses the other bounds of a coil, physics wins: that coil
        is held at the window's edge nearest to them (``extras["slew_overrides"]`` lists
        such coils, and the message says so). A coil with :math:`d_k = 0` that cannot
        reach 0 within one sample is held there with a weight floor of 1e-6
        (``extras["forced_coils"]``). The generic allocator then solves exactly this
        problem on the active coils; when the demand is out of reach it reports
        ``"wrench_limited"`` and the shortfall ``wrench_error`` (N, N, N·m).

        Parameters
        ----------
        wrench
            ``[Fx, Fz, Ty]`` [N, N, N·m].
        px, pz, theta
            Pose: position along the stroke [m], mechanical clearance [m], angle [rad].
        n_active
            Active coils (5..10).
        backend
            Allocator backend name (ignored when ``solver`` is given).
        limits
            Optional :class:`allocator.Limits` box for all N coils.
        amplifier
            Optional :class:`allocator.limits.Amplifier` (peak current, supply, R, L).
        previous_currents
            Currents of all N coils at the previous sample [A]; needs ``amplifier``.
        velocity
            Velocity twist ``[vx, vz, wy]`` of the centre of mass [m/s, m/s, rad/s] for
            the back-EMF (default 0).
        dt
            Sample time [s] of the slew window (default ``1/params.sample_rate``).
        mode, gamma
            Infeasible-demand handling (see :class:`allocator.Allocator`).
        priority_weights
            :math:`s` of the wrench error :math:`\\lVert S(\\Gamma i - w)\\rVert`. Default
            ``(1, 1, 2/array_length)``: the torque divided by half the magnet-array
            length (0.1115 m), the force at the translator's end that gives that torque,
            so that N and N·m errors are weighed alike.
        solver
            A persistent :class:`allocator.Allocator` to use (trajectories).
        **settings
            Passed to the backend.
        """
        from allocator import Allocator as _Allocator

        sch = self.scheme(n_active)
        px, pz, theta = _check_pose(px, pz, theta)
        w = as_real_array(wrench, "wrench", shape=(3,))
        n = self.n_coils
        check_options(limits, amplifier, solver, backend, mode, gamma)
        step = None if dt is None else check_dt(dt)
        nu = np.zeros(3) if velocity is None else as_real_array(velocity, "velocity", shape=(3,))
        i_prev = (
            None
            if previous_currents is None
            else as_real_array(previous_currents, "previous_currents", shape=(n,))
        )
        s = (
            np.array([1.0, 1.0, 2.0 / self.params.array_length])
            if priority_weights is None
            else as_real_array(priority_weights, "priority_weights", shape=(3,))
        )
        d = sch.full_weights(sch.check_position(px))
        gam = self._effectiveness_many(px, pz, theta)[0]
        lo, hi = (np.full(n, -np.inf), np.full(n, np.inf)) if limits is None else limits.box(n)
        overrides: list[int] = []
        forced: list[int] = []
        if amplifier is not None:
            plo, phi = amplifier.peak_box(n, weights=d)
            lo, hi = np.maximum(lo, plo), np.minimum(hi, phi)
            if i_prev is not None:
                if step is None:
                    step = 1.0 / self.params.sample_rate
                slo, shi = amplifier.slew_box(i_prev, step, gam.T @ nu)
                lo, hi, d, overrides, forced = slew_bounds(lo, hi, slo, shi, d)
        elif i_prev is not None:
            raise ProblemError("previous_currents: the slew window needs amplifier=Amplifier(...)")
        box = None
        if limits is not None and limits.max_power is not None:
            # keep the ohmic-power cone of the ready box
            box = Limits(lo, hi, limits.resistance, limits.max_power)
        elif np.isfinite(lo).any() or np.isfinite(hi).any():
            box = Limits(lo, hi)
        problem = AllocationProblem(gam, w, d, limits=box, priority_weights=s)
        if solver is None:
            solver = _Allocator(backend, mode=mode, gamma=gamma, **settings)
        return annotate(solver.solve(problem), overrides, forced)

    def commutate_path(
        self,
        wrenches: object,
        px: object,
        pz: object,
        *,
        theta: object = None,
        n_active: int = 5,
        backend: str = "daqp",
        limits: Limits | None = None,
        amplifier: Amplifier | None = None,
        velocity: object = None,
        dt: float | None = None,
        initial_currents: object = None,
        mode: str = "priority",
        gamma: float = 1e6,
        priority_weights: object = None,
        **settings: Any,
    ) -> list[AllocationResult]:
        """Constrained commutation along a trajectory, carrying the slew window.

        The poses and demands are validated in bulk; then one
        :class:`~plants.maglev_realtime.ConstrainedCommutator` (one persistent
        :class:`allocator.Allocator`, solver objects set up once) steps through the k
        samples and solves the problem :meth:`commutate` would build at each; the
        currents of sample j are the ``previous_currents`` of sample j + 1, so the
        slew window moves with them. Each step works on the active coils only; with an
        ohmic-power limit, or the closed form, it goes through :meth:`commutate`.

        Parameters
        ----------
        wrenches
            Demanded wrenches, shape (k, 3).
        px, pz, theta
            Poses: px (k,) [m]; pz and theta scalars or (k,).
        velocity
            Velocity twists (k, 3) for the back-EMF, or ``None`` (zero).
        initial_currents
            Currents before the first sample (all N coils); ``None`` means no slew
            window at the first sample (only the peak box), like QCAT's ``alloc_sim``
            starting from the position-limited solution.
        backend, limits, amplifier, dt, mode, gamma, priority_weights, **settings
            As in :meth:`commutate`.

        Returns
        -------
        list of AllocationResult
            One per sample; currents cover all N coils. A failed sample keeps the
            previous currents as the next sample's ``previous_currents``.
        """

        n = self.n_coils
        # validate everything at once (the commutator's options when it is built), then
        # one step per sample
        w, x, z, th, vel = check_path(wrenches, px, pz, theta, velocity)
        prev = (
            None
            if initial_currents is None
            else as_real_array(initial_currents, "initial_currents", shape=(n,))
        )
        self.scheme(n_active).check_positions(x)
        com = ConstrainedCommutator(
            self,
            n_active,
            backend,
            limits=limits,
            amplifier=amplifier,
            dt=dt,
            mode=mode,
            gamma=gamma,
            priority_weights=priority_weights,
            initial_currents=prev,
            **settings,
        )
        return com._path(w, x, z, th, vel)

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

    def constrained_commutator(
        self, n_active: int = 5, backend: str = "daqp", **options: Any
    ) -> ConstrainedCommutator:
        """A persistent constrained commutator: one sample per ``step`` (real-time loop).

        ``options`` are those of :class:`~plants.maglev_realtime.ConstrainedCommutator`
        (``limits``, ``amplifier``, ``dt``, ``mode``, ``gamma``, ``priority_weights``,
        ``initial_currents`` and solver settings). Each ``step(wrench, px, pz, theta,
        velocity)`` returns what :meth:`commutate` returns for that sample with the
        previous step's currents, on the active coils only.
        """
        return ConstrainedCommutator(self, n_active, backend, **options)

    def commutator(self, n_active: int = 5) -> MaglevCommutator:
        """The persistent fast-path commutator of a scheme (built once, cached)."""
        n = as_count(n_active, "n_active", 5, self.n_coils)
        com = self._commutators.get(n)
        if com is None:
            com = self._commutators[n] = MaglevCommutator(self, n)
        return com


def _check_pose(px: object, pz: object, theta: object) -> tuple[float, float, float]:
    """The pose as floats: real, finite, ``pz > 0`` and ``|θ| <= 0.1``."""
    x, z, th = as_scalar(px, "px"), as_scalar(pz, "pz"), as_scalar(theta, "theta")
    if not z > 0:
        raise ProblemError(f"pz: mechanical clearance must be > 0, got {z}")
    if abs(th) > 0.1:
        raise ProblemError(f"theta: {th} rad is beyond the small-angle range |θ| <= 0.1 rad")
    return x, z, th
