"""The 3-DOF moving-magnet maglev linear actuator of seed 000: a thin face over allocator.Plan.

The actuator holds the device parameters, its commutation model
(:class:`~plants.maglev.model.MaglevModel`, Γ of eqs. 3-6) and its raised-cosine
schedules (:class:`allocator.CommutationScheme`, eqs. 7-9 and 13-15). Commutation is
:class:`allocator.Plan`: :meth:`LinearMaglevActuator.plan` builds one, and
:meth:`~LinearMaglevActuator.commutate` and
:meth:`~LinearMaglevActuator.commutate_trajectory` are stateless calls onto plans
kept in a small cache.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

import numpy as np

from allocator import AllocationResult, CommutationScheme, Limits, Plan
from allocator.arrays import FloatArray
from allocator.errors import ProblemError
from allocator.limits import Amplifier

from .._checks import as_count, as_pose, as_real_array, as_sample_vector, as_scalar, check_instance
from .model import MaglevModel
from .params import MaglevParameters

__all__ = ["PLAN_CACHE_SIZE", "LinearMaglevActuator"]

#: Plans kept by :meth:`LinearMaglevActuator.commutate` and
#: :meth:`~LinearMaglevActuator.commutate_trajectory` (the oldest is dropped first).
PLAN_CACHE_SIZE = 32
_F = float
_isfinite = math.isfinite


class LinearMaglevActuator:
    """Commutation model of the linear maglev actuator (seed 000).

    Parameters
    ----------
    params
        Device parameters; the defaults are documented in
        :class:`~plants.maglev.params.MaglevParameters` (sources and estimates).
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
            None
            if coil_offsets is None
            else as_real_array(coil_offsets, "coil_offsets", shape=(n,))
        )
        #: The commutation model Γ(px, pz, θ) (an :class:`allocator.EffectivenessModel`).
        self.model = MaglevModel(self.params, offsets)
        self.coil_offsets: FloatArray = self.model.coil_offsets
        self.coil_centres: FloatArray = self.model.coil_centres
        #: Default :math:`s` of the wrench error: the torque over half the magnet-array
        #: length (0.1115 m), the force at the translator's end that gives that torque.
        self.priority_weights = np.array([1.0, 1.0, 2.0 / self.params.array_length])
        self.priority_weights.setflags(write=False)
        self._all = np.arange(n)
        self._schemes: dict[int, CommutationScheme] = {}
        self._plans: OrderedDict[tuple[Any, ...], Plan] = OrderedDict()

    # ---- model ---------------------------------------------------------------------------
    @property
    def n_coils(self) -> int:
        """Number of coils."""
        return int(self.params.n_coils)

    def torque_arm(self, pz: float) -> float:
        """Distance from the coil force plane to the centre of mass at θ = 0 [m].

        Parameters
        ----------
        pz : float
            Mechanical clearance [m].

        Returns
        -------
        float
            :math:`f + p_z + h` [m] (force depth, clearance, centre-of-mass height).
        """
        return self.params.force_depth + as_scalar(pz, "pz") + self.params.com_height

    def poses(self, px: object, pz: object, theta: object = 0.0) -> FloatArray:
        """Poses (k, 3) from broadcastable px, pz, theta (finite, real; checked).

        Parameters
        ----------
        px, pz, theta : float or array_like
            Position along the stroke [m], mechanical clearance [m] and angle [rad]; arrays
            broadcast together.

        Returns
        -------
        ndarray, shape (k, 3)

        Raises
        ------
        ProblemError
            A value that is not real and finite, or shapes that do not broadcast.
        """
        x = as_real_array(px, "px")
        z = as_real_array(pz, "pz")
        th = as_real_array(theta, "theta")
        try:
            shape = np.broadcast_shapes(x.shape, z.shape, th.shape)
        except ValueError as exc:
            raise ProblemError(
                f"px, pz, theta: shapes {x.shape}, {z.shape}, {th.shape} do not broadcast"
            ) from exc
        return np.stack([np.broadcast_to(a, shape).reshape(-1) for a in (x, z, th)], axis=1)

    def flux_linkage_many(self, px: object, pz: object, theta: object = 0.0) -> FloatArray:
        """Flux linkage per coil [Wb], shape (k, N) (see :meth:`MaglevModel.flux_linkage`).

        Parameters
        ----------
        px, pz, theta : float or array_like
            Position along the stroke [m], mechanical clearance [m] and angle [rad]; arrays
            broadcast together.

        Returns
        -------
        ndarray, shape (k, N)
        """
        return self.model.flux_linkage(self.poses(px, pz, theta))

    def effectiveness_many(self, px: object, pz: object, theta: object = 0.0) -> FloatArray:
        """Γ for k poses at once, shape (k, 3, N) (arrays broadcast together).

        Parameters
        ----------
        px, pz, theta : float or array_like
            Position along the stroke [m], mechanical clearance [m] and angle [rad]; arrays
            broadcast together.

        Returns
        -------
        ndarray, shape (k, 3, N)
        """
        poses = self.poses(px, pz, theta)
        coils = np.broadcast_to(self._all, (poses.shape[0], self.n_coils))
        return self.model.effectiveness(poses, coils)

    def effectiveness(self, px: float, pz: float, theta: float = 0.0) -> FloatArray:
        """Model Γ(p), shape (3, N): wrench [N, N, N·m] per ampere of each coil (eq. 6).

        Parameters
        ----------
        px, pz, theta : float
            Position along the stroke [m], mechanical clearance [m] and angle [rad].

        Returns
        -------
        ndarray, shape (3, N)
        """
        pose = np.array([_finite(*as_pose(px, pz, theta))])
        return self.model.effectiveness(pose, self._all[None, :])[0]

    def loss_W(self, currents: object) -> FloatArray:
        """Ohmic loss :math:`\\sum_k R_k i_k^2` [W] of currents (..., N).

        Parameters
        ----------
        currents : array_like, shape (..., N)
            Coil currents [A].

        Returns
        -------
        ndarray, shape (...)
            The loss [W].

        Raises
        ------
        ProblemError
            Currents whose last axis is not N, or not real.
        """
        i = as_real_array(currents, "currents")
        if i.ndim == 0 or i.shape[-1] != self.n_coils:
            raise ProblemError(
                f"currents: expected shape (..., {self.n_coils}) (one per coil), got {i.shape}"
            )
        return np.asarray(self.params.resistance * np.sum(i**2, axis=-1), dtype=np.float64)

    # ---- commutation ---------------------------------------------------------------------
    def scheme(self, n_active: int) -> CommutationScheme:
        """The commutation scheme with ``n_active`` coils (5..N; 5 is the minimum for
        decoupling three DOFs through the switches, paper ref. [5]).

        Parameters
        ----------
        n_active : int
            Active coils, 5..N.

        Returns
        -------
        CommutationScheme
        """
        n = as_count(n_active, "n_active", 5, self.n_coils)
        sch = self._schemes.get(n)
        if sch is None:
            sch = self._schemes[n] = CommutationScheme(n, self.params.coil_pitch, self.n_coils)
        return sch

    def plan(
        self,
        n_active: int,
        backend: str = "closed-form",
        *,
        limits: Limits | None = None,
        amplifier: Amplifier | None = None,
        dt: float | None = None,
        model: Any = None,
        mode: str = "priority",
        gamma: float = 1e6,
        priority_weights: object = None,
        correction: object = None,
        settings: Mapping[str, Any] | None = None,
    ) -> Plan:
        """A commutation :class:`allocator.Plan` of the ``n_active`` scheme.

        .. math::

            \\min_i \\sum_k i_k^2/d_k(p_x) \\quad\\text{s.t.}\\quad \\Gamma(p)\\,i = w,
            \\quad i_{lo} \\le i \\le i_{hi}

        Parameters
        ----------
        n_active
            Active coils (5..10).
        backend, limits, amplifier, mode, gamma, correction, settings
            As in :class:`allocator.Plan`.
        dt
            Sample time [s] of the slew window; with an ``amplifier`` the default is
            ``1/params.sample_rate``.
        model
            Another effectiveness model of the same 10 coils (pose ``(px, pz, theta)``,
            wrench ``[Fx, Fz, Ty]``) to use instead of :attr:`model`.
        priority_weights
            :math:`s` of the wrench error; default :attr:`priority_weights`, so that
            N and N·m errors are weighed alike.

        Returns
        -------
        Plan

        Raises
        ------
        ProblemError
            ``n_active`` outside 5..N, or a model of other coils.
        """
        mdl = self.model if model is None else model
        if model is not None:
            for name, want in (("n_coils", self.n_coils), ("n_dof", 3), ("pose_size", 3)):
                got = getattr(model, name, None)
                if got != want:
                    raise ProblemError(
                        f"model.{name}: the actuator needs {want} (its coils, [Fx, Fz, Ty] and "
                        f"(px, pz, theta)), got {got!r}"
                    )
        if amplifier is not None and dt is None:
            dt = 1.0 / self.params.sample_rate
        return Plan(
            mdl,
            self.scheme(n_active),
            backend,
            limits=limits,
            amplifier=amplifier,
            dt=dt,
            mode=mode,
            gamma=gamma,
            priority_weights=self.priority_weights
            if priority_weights is None
            else priority_weights,
            correction=correction,
            settings=settings,
        )

    def _cached_plan(self, key: tuple[Any, ...] | None, **options: Any) -> Plan:
        """The plan of ``options`` from the cache (``key`` ``None``: not cacheable)."""
        if key is None:
            return self.plan(**options)
        plans = self._plans
        plan = plans.get(key)
        if plan is None:
            plan = self.plan(**options)
            plans[key] = plan
            if len(plans) > PLAN_CACHE_SIZE:
                plans.popitem(last=False)
        return plan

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
        settings: Mapping[str, Any] | None = None,
    ) -> AllocationResult:
        """Currents of all N coils that produce ``wrench`` at pose (px, pz, θ).

        A stateless call onto a cached :meth:`plan` (the previous currents come in as an
        argument): ``plan.reset(previous_currents)`` then ``plan.step(wrench, (px, pz,
        theta), velocity)``. The cache keeps :data:`PLAN_CACHE_SIZE` plans, keyed by
        ``(n_active, backend, limits, amplifier, dt, mode, gamma, priority_weights,
        settings)`` by value, the oldest dropped first (:class:`allocator.Limits` and
        :class:`allocator.limits.Amplifier` are immutable and hashable by value);
        options that cannot be hashed build a plan for the call alone.

        .. math::

            \\min_i \\sum_k i_k^2/d_k(p_x) \\quad\\text{s.t.}\\quad \\Gamma(p)\\,i = w,
            \\quad i_{lo} \\le i \\le i_{hi}

        The box is that of :class:`allocator.Plan`: ``limits`` (a ready box for all N
        coils), the amplifier's peak current scaled by the fading weight, and with
        ``previous_currents`` the voltage-slew window (back-EMF
        :math:`\\Gamma^\\top [v_x, v_z, \\omega_y]`).

        Parameters
        ----------
        wrench
            ``[Fx, Fz, Ty]`` [N, N, N·m].
        px, pz, theta
            Pose: position along the stroke [m], mechanical clearance [m], angle [rad].
        n_active
            Active coils (5..10).
        backend, limits, amplifier, mode, gamma, settings
            As in :class:`allocator.Plan`.
        previous_currents
            Currents of all N coils at the previous sample [A]; needs ``amplifier``.
        velocity
            Velocity twist ``[vx, vz, wy]`` of the centre of mass [m/s, m/s, rad/s] for
            the back-EMF (default 0).
        dt
            Sample time [s] of the slew window (default ``1/params.sample_rate``).
        priority_weights
            :math:`s` of the wrench error (default :attr:`priority_weights`).

        Returns
        -------
        AllocationResult
            Currents of all N coils and the judge's status.

        Raises
        ------
        ProblemError
            A malformed argument (named), or ``previous_currents`` without ``amplifier``.
        OutOfStroke
            ``px`` outside the scheme's stroke.
        """
        if previous_currents is not None and amplifier is None:
            raise ProblemError("previous_currents: the slew window needs amplifier=Amplifier(...)")
        if priority_weights is None and settings is None:
            # the types too: 5 + 0j == 5 and 1e6 + 0j == 1e6 must not find a checked plan
            key: tuple[Any, ...] | None = (
                n_active,
                type(n_active),
                backend,
                limits,
                amplifier,
                dt,
                type(dt),
                mode,
                gamma,
                type(gamma),
            )
        else:
            key = _key(
                n_active, backend, limits, amplifier, dt, mode, gamma, priority_weights, settings
            )
        plan = None
        if key is not None:
            try:
                plan = self._plans.get(key)
            except TypeError:  # an option that cannot be hashed: a plan for this call alone
                key = None
        if plan is None:
            plan = self._cached_plan(
                key,
                n_active=n_active,
                backend=backend,
                limits=limits,
                amplifier=amplifier,
                dt=dt,
                mode=mode,
                gamma=gamma,
                priority_weights=priority_weights,
                settings=settings,
            )
        if type(px) is _F and type(pz) is _F and type(theta) is _F:
            pose: tuple[float, float, float] = (px, pz, theta)
        else:
            pose = as_pose(px, pz, theta)
        if not (_isfinite(pose[0]) and _isfinite(pose[1]) and _isfinite(pose[2])):
            _finite(*pose)
        plan.reset(previous_currents)
        return plan.step(wrench, pose, velocity)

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
        are scalars or arrays of shape (k,): the currents of a closed-form
        :meth:`plan`'s :meth:`~allocator.Plan.run`.

        Parameters
        ----------
        wrenches : array_like, shape (k, 3)
            ``[Fx, Fz, Ty]`` per sample [N, N, N·m].
        px : array_like, shape (k,)
            Positions [m].
        pz : float or array_like
            Clearances [m], a scalar or (k,).
        theta : float or array_like, optional
            Angles [rad] (default 0).
        n_active : int, optional
            Active coils (5..N).

        Returns
        -------
        ndarray, shape (k, N)
            Currents [A].

        Raises
        ------
        ProblemError
            Malformed or mismatched arrays.
        OutOfStroke
            A position outside the stroke.
        """
        x = as_real_array(px, "px", shape=(None,))
        k = x.shape[0]
        z = as_sample_vector(pz, "pz", k)
        th = np.zeros(k) if theta is None else as_sample_vector(theta, "theta", k)
        w = as_real_array(wrenches, "wrenches", shape=(k, 3))
        n = as_count(n_active, "n_active", 5, self.n_coils)
        plan = self._cached_plan(("trajectory", n), n_active=n)
        res = plan.run(w, np.stack((x, z, th), axis=1))
        if not res.ok.all():  # only currents come back: a sample eq. 16 missed is an error
            j = int(np.argmax(~res.ok))
            raise ProblemError(
                f"wrenches[{j}]: eq. 16 gives status {str(res.status[j])!r} at px = "
                f"{float(x[j])!r} m: {res.messages[j] if res.messages else ''}"
            )
        return res.currents


def _finite(px: float, pz: float, theta: float) -> tuple[float, float, float]:
    """The pose, or a :class:`~allocator.ProblemError` naming its non-finite coordinate."""
    for name, v in (("px", px), ("pz", pz), ("theta", theta)):
        if not _isfinite(v):
            raise ProblemError(f"{name}: must be finite, got {v}")
    return px, pz, theta


def _key(*options: Any) -> tuple[Any, ...] | None:
    """A hashable cache key of commutate's options, or ``None`` when one is not hashable."""
    out = []
    for v in options:
        if isinstance(v, np.ndarray):
            v = (v.shape, v.dtype.str, v.tobytes())
        elif isinstance(v, Mapping):
            items = sorted(v.items(), key=lambda kv: str(kv[0]))
            v = ("settings", tuple((k, type(x), x) for k, x in items))
        elif isinstance(v, list | tuple):
            v = ("sequence", tuple((type(x), x) for x in v))
        out.append((type(v), v))
    key = tuple(out)
    try:
        hash(key)
    except TypeError:
        return None
    return key
