"""The HPPA-like 6-DOF planar actuator: a thin face over allocator.Plan.

The actuator holds the data sheet (:class:`~plants.maglev.planar.params.PlanarParameters`),
the pose-aware model (:class:`~plants.maglev.planar.model.PlanarModel`) and the 2-D
schedule (:class:`~plants.maglev.planar.schedule.PlanarSchedule`). Commutation is
:class:`allocator.Plan`: :meth:`PlanarMaglevActuator.plan` builds one, and
:meth:`~PlanarMaglevActuator.commutate` is a stateless call onto plans kept in a small
cache.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

import numpy as np

from allocator import AllocationResult, Limits, Plan
from allocator.arrays import FloatArray, IntArray, as_float_array
from allocator.errors import ProblemError
from allocator.limits import Amplifier

from ..._checks import check_instance
from .model import PlanarModel
from .params import PlanarParameters
from .schedule import PlanarSchedule

__all__ = ["PLAN_CACHE_SIZE", "PlanarMaglevActuator"]

#: Plans kept by :meth:`PlanarMaglevActuator.commutate` (the oldest is dropped first).
PLAN_CACHE_SIZE = 16


class PlanarMaglevActuator:
    """Commutation model of the HPPA-like planar actuator (seed 000, section VI).

    Parameters
    ----------
    params
        The data sheet; the defaults are ``shared/plant-parameters.md`` §3 with their
        tags (:meth:`PlanarParameters.table`).

    Notes
    -----
    Inputs: the currents of the 84 coils [A]. Outputs: the wrench
    ``[Fx, Fy, Fz, Tx, Ty, Tz]`` [N, N·m] on the translator about its centre of mass,
    world axes. Pose ``(px, py, pz, rx, ry, rz)``: the centre of the magnet face [m]
    (``pz`` its gap above the coil plane) and the rotation
    :math:`R = R_z(r_z)R_y(r_y)R_x(r_x)` [rad]. Velocity: the twist
    ``[vx, vy, vz, wx, wy, wz]`` of the centre of mass in world axes.
    """

    name = "maglev_planar"
    wrench_names = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
    pose_names = ("px", "py", "pz", "rx", "ry", "rz")

    def __init__(self, params: PlanarParameters | None = None) -> None:
        if params is not None:
            check_instance(params, PlanarParameters, "params")
        self.params = params if params is not None else PlanarParameters()
        #: The commutation model Γ(p) (an :class:`allocator.EffectivenessModel`).
        self.model = PlanarModel(self.params)
        self._schedule = PlanarSchedule(self.model)
        #: :math:`s` of the wrench error: torques over half the array side, so that N and
        #: N·m errors weigh alike (the force at the array's edge giving that torque).
        self.priority_weights = np.array([1.0, 1.0, 1.0] + [2.0 / self.params.array_side] * 3)
        self.priority_weights.setflags(write=False)
        self._plans: OrderedDict[tuple[Any, ...], Plan] = OrderedDict()

    def __repr__(self) -> str:
        return f"PlanarMaglevActuator({self.n_coils} coils, HPPA-like)"

    # ---- model -----------------------------------------------------------------------------
    @property
    def n_coils(self) -> int:
        """Number of coils (84)."""
        return self.model.n_coils

    @property
    def coil_positions(self) -> FloatArray:
        """Coil centres (84, 2) [m] in the coil plane, origin at the stator centre."""
        return self.model.coil_positions

    @property
    def coil_orientations(self) -> IntArray:
        """Coil orientations (84,) int: 0 = long sides ∥ y, 1 = long sides ∥ x."""
        return self.model.coil_orientations

    def effectiveness(self, pose: object) -> FloatArray:
        """Model Γ(p), shape (6, 84): wrench [N, N·m] per ampere of each coil.

        Parameters
        ----------
        pose : sequence of float
            One pose (6,).

        Returns
        -------
        ndarray, shape (6, 84)
        """
        p = as_float_array(pose, "pose", shape=(6,))
        return np.array(self.model.full(p[None, :])[0])  # the caller's own copy

    def effectiveness_many(self, poses: object) -> FloatArray:
        """Γ for k poses (k, 6) at once, shape (k, 6, 84).

        Parameters
        ----------
        poses : ndarray, shape (k, 6)
            :math:`(p_x, p_y, p_z, r_x, r_y, r_z)` [m, rad].

        Returns
        -------
        ndarray, shape (k, 6, 84)
        """
        p = as_float_array(poses, "poses", shape=(None, 6))
        return self.model.full(p)

    def amplifier(self) -> Amplifier:
        """The data sheet's amplifier of every coil (peak current, supply, R, L).

        Returns
        -------
        Amplifier
        """
        p = self.params
        return Amplifier(p.peak_current, p.supply_voltage, p.resistance, p.inductance)

    def loss_W(self, currents: object) -> FloatArray:
        """Ohmic loss :math:`\\sum_k R i_k^2` [W] of currents (..., 84).

        Parameters
        ----------
        currents : array_like, shape (..., 84)
            [A].

        Returns
        -------
        ndarray, shape (...)
            [W].

        Raises
        ------
        ProblemError
            Currents whose last axis is not 84, or not real.
        """
        i = as_float_array(currents, "currents")
        if i.ndim == 0 or i.shape[-1] != self.n_coils:
            raise ProblemError(
                f"currents: expected shape (..., {self.n_coils}) (one per coil), got {i.shape}"
            )
        return np.asarray(self.params.resistance * np.sum(i**2, axis=-1), dtype=np.float64)

    # ---- commutation -----------------------------------------------------------------------
    def schedule(self) -> PlanarSchedule:
        """The 2-D coil schedule (``contains``, ``active``, ``stroke``, ``weights``).

        Returns
        -------
        PlanarSchedule
        """
        return self._schedule

    def plan(
        self,
        backend: str = "closed-form",
        *,
        limits: Limits | None = None,
        amplifier: Amplifier | None = None,
        dt: float | None = None,
        mode: str = "priority",
        gamma: float = 1e6,
        priority_weights: object = None,
        correction: object = None,
        settings: Mapping[str, Any] | None = None,
    ) -> Plan:
        """A commutation :class:`allocator.Plan` of the planar actuator.

        .. math::

            \\min_i \\sum_k i_k^2/d_k(p) \\quad\\text{s.t.}\\quad \\Gamma(p)\\,i = w,
            \\quad i_{lo} \\le i \\le i_{hi}

        Parameters
        ----------
        backend, limits, amplifier, mode, gamma, correction, settings
            As in :class:`allocator.Plan` (``limits`` a box for all 84 coils).
        dt
            Sample time [s] of the slew window; with an ``amplifier`` the default is
            ``1/params.sample_rate``.
        priority_weights
            :math:`s` of the wrench error (6,); default :attr:`priority_weights`.

        Returns
        -------
        Plan
        """
        if amplifier is not None and dt is None:
            dt = 1.0 / self.params.sample_rate
        return Plan(
            self.model,
            self._schedule,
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

    def commutate(
        self,
        wrench: object,
        pose: object,
        *,
        backend: str = "closed-form",
        limits: Limits | None = None,
        amplifier: Amplifier | None = None,
        dt: float | None = None,
        mode: str = "priority",
        gamma: float = 1e6,
        priority_weights: object = None,
        correction: object = None,
        settings: Mapping[str, Any] | None = None,
        previous_currents: object = None,
        velocity: object = None,
    ) -> AllocationResult:
        """Currents of all 84 coils that produce ``wrench`` at ``pose``.

        A stateless call onto a cached :meth:`plan`: ``plan.reset(previous_currents)``
        then ``plan.step(wrench, pose, velocity)``. The cache keeps
        :data:`PLAN_CACHE_SIZE` plans keyed by the options' values; options that cannot
        be hashed build a plan for the call alone.

        Parameters
        ----------
        wrench
            ``[Fx, Fy, Fz, Tx, Ty, Tz]`` [N, N·m] about the centre of mass.
        pose
            ``(px, py, pz, rx, ry, rz)`` [m, rad].
        backend, limits, amplifier, dt, mode, gamma, priority_weights, correction, settings
            As in :meth:`plan`.
        previous_currents
            Currents of all 84 coils at the previous sample [A] (the slew window); needs
            ``amplifier``.
        velocity
            Twist ``[vx, vy, vz, wx, wy, wz]`` of the centre of mass, world axes, for the
            back-EMF :math:`\\Gamma^\\top\\nu` (default 0).

        Returns
        -------
        AllocationResult

        Raises
        ------
        ProblemError
            A malformed argument (named), or ``previous_currents`` without ``amplifier``.
        OutOfStroke
            A pose outside the schedule.
        """
        if previous_currents is not None and amplifier is None:
            raise ProblemError("previous_currents: the slew window needs amplifier=Amplifier(...)")
        options: dict[str, Any] = {
            "backend": backend,
            "limits": limits,
            "amplifier": amplifier,
            "dt": dt,
            "mode": mode,
            "gamma": gamma,
            "priority_weights": priority_weights,
            "correction": correction,
            "settings": settings,
        }
        key = _key(options)
        plan = None if key is None else self._plans.get(key)
        if plan is None:
            plan = self.plan(**options)
            if key is not None:
                self._plans[key] = plan
                if len(self._plans) > PLAN_CACHE_SIZE:
                    self._plans.popitem(last=False)
        plan.reset(previous_currents)
        return plan.step(wrench, pose, velocity)


def _key(options: Mapping[str, Any]) -> tuple[Any, ...] | None:
    """A hashable cache key of the options (by value and type), or ``None``."""
    out: list[Any] = []
    for name, v in options.items():
        if isinstance(v, np.ndarray):
            v = (v.shape, v.dtype.str, v.tobytes())
        elif isinstance(v, Mapping):
            v = tuple(sorted(((str(k), type(x), x) for k, x in v.items()), key=lambda t: t[0]))
        elif isinstance(v, list | tuple):
            v = tuple(_key({"": x}) if isinstance(x, np.ndarray) else (type(x), x) for x in v)
        out.append((name, type(v), v))
    key = tuple(out)
    try:
        hash(key)
    except TypeError:
        return None
    return key
