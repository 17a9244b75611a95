"""The 6-DOF closed loop of the planar actuator: the model's commutation on the true plant.

Per sample :math:`T_s = 1/f_s` (``sample_rate``, 4 kHz):

1. **measure** the reference point's pose with white sensor noise and quantisation
   (:class:`LoopSettings`), and from it the centre of mass
   :math:`(x, y, z, r_x, r_y, r_z)`; its velocity is the backward difference;
2. **control**: a decoupled PID per DOF on the centre-of-mass error with the gains of
   :func:`plants.maglev.control.pid_gains` (:math:`K_p = J\\omega_b^2/\\sqrt{10}`, lead
   zero at :math:`\\omega_b/3`, integral at :math:`\\omega_b/10`, :math:`J` the mass or
   the principal inertia), plus the feed-forward of mass and inertia times the
   reference acceleration (taken :math:`t_d` ahead) and of gravity:
   :math:`w = M a_{ref}(t + t_d) + m g e_z + K_p e + K_i\\int e + K_d \\dot e`;
3. **commutate** :math:`w` through an :class:`allocator.Plan` of the model (closed form of
   eq. 16) at the pose predicted :math:`t_d` ahead (delay compensation);
4. the currents reach the amplifiers **one sample later** (computation delay), through
   the true plant's amplifier errors, R-L coils with back-EMF and supply limits
   (:class:`~plants.maglev.dynamics.CurrentLoops`, the linear actuator's), the true
   Γ at the mid-sample pose and the 6-DOF rigid body
   (:class:`~plants.maglev.planar.dynamics.RigidBody6`).

:math:`t_d = T_{delay} + T_s/2 + 1/\\omega_c` (delay, ZOH, current loop), as in the
linear loop. Errors are those of the true centre of mass against its reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from allocator import Plan
from allocator.arrays import BoolArray, FloatArray, IntArray
from allocator.commutation import CoilSchedule

from ..._checks import as_count, as_flag, as_scalar, check_instance
from ..control import pid_gains
from ..dynamics import CurrentLoops, StepResult
from ..true_setpoints import move
from .actuator import PlanarMaglevActuator
from .dynamics import RigidBody6
from .params import PlanarParameters
from .true import TruePlanarActuator, rotation

__all__ = [
    "CoilFailure",
    "LoopSettings",
    "MaskedSchedule",
    "PlanarReference",
    "PlanarRun",
    "planar_move",
    "simulate_planar",
]

_DOF = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True)
class LoopSettings:
    """The planar loop's settings (all stated in docs/planar.md).

    Parameters
    ----------
    bandwidth_xy_hz, bandwidth_z_hz, bandwidth_tilt_hz, bandwidth_rz_hz
        Crossover of the x/y, z, rx/ry and rz loops [Hz] (estimate: 100 Hz each, within
        the tens of Hz to ~150 Hz of an 8.2 kg translator at 4 kHz with one sample of
        delay).
    delay_samples
        Computation delay (0 or 1 samples).
    delay_compensation
        Commutate at the pose predicted :math:`t_d` ahead.
    noise_position, noise_angle
        RMS white noise of the position [m] and angle [rad] sensors (estimate: 0.2 µm,
        1 µrad; a 2-D encoder and capacitive gap sensors).
    quant_position, quant_angle
        Quantisation steps [m], [rad] (estimate: 10 nm, 0.1 µrad).
    gravity
        [m/s²] acting on the translator and fed forward.
    seed
        Seed of the sensor noise.
    """

    bandwidth_xy_hz: float = 100.0
    bandwidth_z_hz: float = 100.0
    bandwidth_tilt_hz: float = 100.0
    bandwidth_rz_hz: float = 100.0
    delay_samples: int = 1
    delay_compensation: bool = True
    noise_position: float = 0.2e-6
    noise_angle: float = 1e-6
    quant_position: float = 10e-9
    quant_angle: float = 0.1e-6
    gravity: float = 9.81
    seed: int = 7

    def __post_init__(self) -> None:
        for name in ("bandwidth_xy_hz", "bandwidth_z_hz", "bandwidth_tilt_hz", "bandwidth_rz_hz"):
            v = as_scalar(getattr(self, name), f"LoopSettings.{name}")
            if not v > 0:
                from allocator.errors import ProblemError

                raise ProblemError(f"LoopSettings.{name}: must be > 0, got {v}")
            object.__setattr__(self, name, v)
        for name in ("noise_position", "noise_angle", "quant_position", "quant_angle", "gravity"):
            v = as_scalar(getattr(self, name), f"LoopSettings.{name}")
            if v < 0:
                from allocator.errors import ProblemError

                raise ProblemError(f"LoopSettings.{name}: must be >= 0, got {v}")
            object.__setattr__(self, name, v)
        object.__setattr__(
            self, "delay_samples", as_count(self.delay_samples, "LoopSettings.delay_samples", 0, 1)
        )
        object.__setattr__(
            self,
            "delay_compensation",
            as_flag(self.delay_compensation, "LoopSettings.delay_compensation"),
        )
        object.__setattr__(self, "seed", as_count(self.seed, "LoopSettings.seed", 0))

    def bandwidths(self) -> FloatArray:
        """Crossover per DOF (x, y, z, rx, ry, rz) [Hz].

        Returns
        -------
        ndarray, shape (6,)
        """
        b = (self.bandwidth_xy_hz, self.bandwidth_z_hz, self.bandwidth_tilt_hz)
        return np.array([b[0], b[0], b[1], b[2], b[2], self.bandwidth_rz_hz])


@dataclass(frozen=True)
class PlanarReference:
    """A sampled reference of the reference point: pose (n, 6), and the centre of mass's
    velocity and acceleration (n, 6) in world axes (rx = ry = 0 throughout).

    Attributes
    ----------
    t : ndarray, shape (n,)
        [s].
    pose : ndarray, shape (n, 6)
        [m, rad].
    vel, acc : ndarray, shape (n, 6)
        [m/s, rad/s] and [m/s², rad/s²].
    top_speed : float
        [m/s].
    move_end : float
        When the move ends [s].
    """

    t: FloatArray
    pose: FloatArray
    vel: FloatArray
    acc: FloatArray
    top_speed: float
    move_end: float


def planar_move(
    start: FloatArray,
    direction: FloatArray,
    distance: float,
    *,
    v_max: float,
    accel: float,
    jerk_time: float,
    dt: float,
    dwell_before: float = 0.01,
    dwell_after: float = 0.1,
) -> PlanarReference:
    """A jerk-limited move of the pose ``start`` (6,) by ``distance`` along the unit
    ``direction`` (6,) of pose space (e.g. (1, 0, 0, 0, 0, 0) for x, (0, …, 1) for rz),
    the linear actuator's profile (:func:`plants.maglev.true_setpoints.move`).

    Parameters
    ----------
    start : ndarray, shape (6,)
    direction : ndarray, shape (6,)
        A unit vector of pose space.
    distance : float
        [m] or [rad].
    v_max, accel, jerk_time : float
        As :func:`plants.maglev.true_setpoints.move`.
    dt : float
        Sample time [s].
    dwell_before, dwell_after : float, optional
        [s].

    Returns
    -------
    PlanarReference
    """
    sp = move(
        0.0,
        distance,
        v_max=v_max,
        accel=accel,
        jerk_time=jerk_time,
        dt=dt,
        dwell_before=dwell_before,
        dwell_after=dwell_after,
    )
    d = np.asarray(direction, dtype=np.float64)
    pose = np.asarray(start, dtype=np.float64)[None, :] + sp.x[:, None] * d[None, :]
    end = float(sp.t[-1] - dwell_after)
    return PlanarReference(sp.t, pose, sp.v[:, None] * d, sp.a[:, None] * d, sp.top_speed, end)


class MaskedSchedule:
    """A schedule with some coils' weights forced to 0 (a failed amplifier).

    Parameters
    ----------
    base
        The schedule (a :class:`~plants.maglev.planar.schedule.PlanarSchedule`).
    """

    def __init__(self, base: Any) -> None:
        self.base = base
        self.n_active = base.n_active
        self.stroke = base.stroke
        self.mask = np.ones(base.model.n_coils)

    def contains(self, poses: FloatArray) -> BoolArray:
        """As the base schedule.

        Parameters
        ----------
        poses : ndarray, shape (k, 6)

        Returns
        -------
        ndarray of bool, shape (k,)
        """
        return np.asarray(self.base.contains(poses), dtype=bool)

    def contains_at(self, pose: object) -> bool:
        """As the base schedule.

        Parameters
        ----------
        pose : sequence of float

        Returns
        -------
        bool
        """
        return bool(self.base.contains_at(pose))

    def describe_miss(self, poses: FloatArray, j: int) -> str:
        """As the base schedule.

        Parameters
        ----------
        poses : ndarray, shape (k, 6)

        j : int

        Returns
        -------
        str
        """
        return str(self.base.describe_miss(poses, j))

    def active(self, poses: FloatArray) -> tuple[IntArray, FloatArray]:
        """The base schedule's coils, their weights times the mask.

        Parameters
        ----------
        poses : ndarray, shape (k, 6)

        Returns
        -------
        coils : ndarray of int, shape (k, a)
        weights : ndarray, shape (k, a)
        """
        coils, d = self.base.active(poses)
        return coils, d * self.mask[coils]

    def active_at(self, pose: object) -> tuple[tuple[int, ...], list[float]]:
        """:meth:`active` of one pose.

        Parameters
        ----------
        pose : sequence of float

        Returns
        -------
        coils : tuple of int
        weights : list of float
        """
        coils, d = self.base.active_at(pose)
        m = self.mask
        return coils, [w * m[c] for c, w in zip(coils, d, strict=True)]


@dataclass(frozen=True)
class CoilFailure:
    """Coil ``coil``'s amplifier switched off at ``time`` [s]: the coil is open from that
    sample on (no current), and the schedule sets its weight to 0 at the same sample.

    Attributes
    ----------
    coil : int
        The coil (0-based).
    time : float
        [s] from the start of the recorded run.
    """

    coil: int
    time: float


@dataclass
class PlanarRun:
    """Time series of one planar closed-loop run, one row per sample.

    Attributes
    ----------
    t : ndarray, shape (n,)
        [s].
    reference, com : ndarray, shape (n, 6)
        Reference and true centre of mass [m, rad].
    pose : ndarray, shape (n, 6)
        True reference point.
    commanded, computed, currents : ndarray, shape (n, N)
        Commands applied, the plan's commands of each sample (applied one sample later),
        coil currents [A].
    v_peak : ndarray, shape (n, N)
        [V].
    wrench_demand, wrench_true : ndarray, shape (n, 6)
        [N, N·m].
    measured : ndarray, shape (n, 6)
        The sensors' pose.
    saturated_samples : int
    top_speed, move_end, supply_voltage, resistance : float
        [m/s], [s], [V], [Ω].
    """

    t: FloatArray
    reference: FloatArray  # centre of mass (n, 6)
    com: FloatArray  # true centre of mass (n, 6)
    pose: FloatArray  # true reference point (n, 6)
    commanded: FloatArray
    computed: FloatArray  # the plan's currents of each sample (applied one sample later)
    currents: FloatArray
    v_peak: FloatArray
    wrench_demand: FloatArray
    wrench_true: FloatArray
    measured: FloatArray
    saturated_samples: int
    top_speed: float
    move_end: float
    supply_voltage: float
    resistance: float

    @property
    def error(self) -> FloatArray:
        """Reference minus true centre of mass (n, 6) [m, rad]."""
        return np.asarray(self.reference - self.com, dtype=np.float64)

    def metrics(self) -> dict[str, float]:
        """Peak and RMS error per DOF [µm, µrad] over the whole run (the move and 0.1 s
        after it), peak current, voltage and copper loss.

        Returns
        -------
        dict of str to float
        """
        e = self.error
        out: dict[str, float] = {}
        for j, name in enumerate(_DOF):
            unit = "um" if j < 3 else "urad"
            out[f"{name}_peak_{unit}"] = float(np.max(np.abs(e[:, j])) * 1e6)
            out[f"{name}_rms_{unit}"] = float(np.sqrt(np.mean(e[:, j] ** 2)) * 1e6)
        after = self.t > self.move_end
        if after.any():
            out["settled_xyz_peak_um"] = float(np.abs(e[after, :3]).max() * 1e6)
            out["settled_rot_peak_urad"] = float(np.abs(e[after, 3:]).max() * 1e6)
        out["top_speed_m_per_s"] = self.top_speed
        out["peak_current_A"] = float(np.abs(self.currents).max())
        out["peak_voltage_V"] = float(self.v_peak.max())
        loss = self.resistance * (self.currents**2).sum(axis=1)
        out["peak_loss_W"] = float(loss.max())
        out["mean_loss_W"] = float(loss.mean())
        out["saturated_samples"] = float(self.saturated_samples)
        out["duration_s"] = float(self.t[-1] - self.t[0])
        return out


def _com(pose: FloatArray, h: float) -> FloatArray:
    """Centre-of-mass pose of a reference-point pose (6,)."""
    r = rotation(float(pose[3]), float(pose[4]), float(pose[5]))
    return np.concatenate([pose[:3] + r[:, 2] * h, pose[3:]])


def _checked_args(
    plant: TruePlanarActuator,
    model: PlanarMaglevActuator,
    reference: PlanarReference,
    settings: LoopSettings | None,
    settle: float,
) -> tuple[LoopSettings, float]:
    """:func:`simulate_planar`'s arguments checked: its settings (the default if None)
    and ``settle`` as a float."""
    check_instance(plant, TruePlanarActuator, "plant")
    check_instance(model, PlanarMaglevActuator, "model")
    check_instance(reference, PlanarReference, "reference")
    cfg = settings if settings is not None else LoopSettings()
    check_instance(cfg, LoopSettings, "settings")
    settle = as_scalar(settle, "settle")
    return cfg, settle


def _measure(
    q: FloatArray, noise: FloatArray, quant: FloatArray, rng: np.random.Generator
) -> FloatArray:
    """The sensors' reading of the true pose ``q`` (6,): noise, then quantisation.

    :math:`q + \\sigma\\varepsilon` (``noise`` σ, ``rng``'s standard normal ε) rounded to
    each sensor's resolution ``quant`` where > 0.
    """
    m = q + noise * rng.standard_normal(6)
    return np.where(quant > 0, np.round(m / np.where(quant > 0, quant, 1.0)) * quant, m)


def _plant_step(
    plant: TruePlanarActuator,
    body: RigidBody6,
    loops: CurrentLoops,
    i_applied: FloatArray,
    enabled: FloatArray,
    failure: CoilFailure | None,
    dt: float,
) -> tuple[StepResult, FloatArray]:
    """One sample of the plant: the current loops on Γ at the mid-sample pose, a failed
    coil held open, the body advanced; the loops' step and the impulse Γ q1 [N s, N m s]."""
    mid = body.mid_pose(dt)
    gam = plant.effectiveness(mid)
    step = loops.step(plant.amplifier(i_applied) * enabled, gam.T @ body.twist())
    if failure is not None and enabled[failure.coil] == 0.0:
        # an amplifier switched off leaves its coil open: no current from then on
        loops.i[failure.coil] = loops.xi[failure.coil] = 0.0
        step.q1[failure.coil] = step.q2[failure.coil] = 0.0
    q1 = gam @ step.q1
    q2 = gam[:3] @ step.q2
    body.step(q1, q2, dt)
    return step, q1


def _planar_run(
    reference: PlanarReference,
    ref_com: FloatArray,
    out: dict[str, FloatArray],
    out_cmd: FloatArray,
    out_new: FloatArray,
    out_i: FloatArray,
    out_v: FloatArray,
    saturated: int,
    p: PlanarParameters,
) -> PlanarRun:
    """The :class:`PlanarRun` of :func:`simulate_planar`'s recorded samples."""
    return PlanarRun(
        t=reference.t,
        reference=ref_com,
        com=out["com"],
        pose=out["pose"],
        commanded=out_cmd,
        computed=out_new,
        currents=out_i,
        v_peak=out_v,
        wrench_demand=out["wd"],
        wrench_true=out["wt"],
        measured=out["meas"],
        saturated_samples=saturated,
        top_speed=reference.top_speed,
        move_end=reference.move_end,
        supply_voltage=p.supply_voltage,
        resistance=p.resistance,
    )


def simulate_planar(
    plant: TruePlanarActuator,
    model: PlanarMaglevActuator,
    reference: PlanarReference,
    *,
    settings: LoopSettings | None = None,
    settle: float = 0.1,
    failure: CoilFailure | None = None,
) -> PlanarRun:
    """Run the loop of the module docstring along ``reference``.

    Parameters
    ----------
    plant
        The true actuator.
    model
        The commutation model (its closed-form plan commutates).
    reference
        The reference (its sample time must be ``1/sample_rate``).
    settings
        :class:`LoopSettings`.
    settle
        Time [s] the translator first levitates at the start pose, not recorded.
    failure
        An amplifier switched off during the run, or None.

    Returns
    -------
    PlanarRun

    Raises
    ------
    OutOfStroke
        If the translator leaves the stroke (from the plan).
    """
    cfg, settle = _checked_args(plant, model, reference, settings, settle)
    p = plant.params.base
    dt = 1.0 / p.sample_rate
    schedule = MaskedSchedule(model.schedule())
    sched: CoilSchedule = schedule
    plan = Plan(model.model, sched, "closed-form", priority_weights=model.priority_weights)
    loops = CurrentLoops(p, dt)
    body = RigidBody6(p, cfg.gravity)
    inertia = np.array([p.mass, p.mass, p.mass, p.inertia_xx, p.inertia_yy, p.inertia_zz])
    gains = [pid_gains(j, b) for j, b in zip(inertia, cfg.bandwidths(), strict=True)]
    kp, ki, kd = (np.array(g) for g in zip(*gains, strict=True))
    lead = cfg.delay_samples * dt + 0.5 * dt + 1.0 / (2.0 * math.pi * p.current_bandwidth)
    rng = np.random.default_rng(cfg.seed)
    noise = np.array([cfg.noise_position] * 3 + [cfg.noise_angle] * 3)
    quant = np.array([cfg.quant_position] * 3 + [cfg.quant_angle] * 3)
    n, nc = reference.t.size, plant.n_coils
    h = p.com_height
    ref_com = np.array([_com(q, h) for q in reference.pose])
    a_ff = np.column_stack(
        [np.interp(reference.t + lead, reference.t, reference.acc[:, j]) for j in range(6)]
    )
    w_grav = np.array([0.0, 0.0, p.mass * cfg.gravity, 0.0, 0.0, 0.0])
    body.set_pose(reference.pose[0])
    i_applied = plan.step(w_grav, reference.pose[0]).currents
    loops.set_steady(plant.amplifier(i_applied))
    pre = math.ceil(settle / dt)
    out = {k: np.empty((n, 6)) for k in ("com", "pose", "wd", "wt", "meas")}
    out_cmd, out_i, out_v = np.empty((n, nc)), np.empty((n, nc)), np.empty((n, nc))
    out_new = np.empty((n, nc))
    integ = np.zeros(6)
    prev: FloatArray | None = None
    saturated = 0
    enabled = np.ones(nc)

    for kk in range(-pre, n):
        k = max(kk, 0)
        t_now = float(reference.t[k]) if kk >= 0 else -math.inf
        if failure is not None and t_now >= failure.time and enabled[failure.coil] == 1.0:
            enabled[failure.coil] = 0.0
            schedule.mask[failure.coil] = 0.0
        true_com, true_pose = body.com_pose(), body.pose()
        meas = _measure(true_pose, noise, quant, rng)
        com_m = _com(meas, h)
        vel = np.zeros(6) if prev is None else (com_m - prev) / dt
        prev = com_m
        e = ref_com[k] - com_m
        integ += e * dt
        w = kp * e + ki * integ + kd * (reference.vel[k] - vel) + w_grav
        if kk >= 0:
            w = w + inertia * a_ff[k]
        pc = meas.copy()
        if cfg.delay_compensation:
            pc += vel * lead  # the centre of mass's twist; at small tilts the point's
        i_new = plan.step(w, pc).currents
        if cfg.delay_samples == 0:
            i_applied = i_new
        step, q1 = _plant_step(plant, body, loops, i_applied, enabled, failure, dt)
        if kk >= 0:
            saturated += int(step.saturated)
            out["com"][k], out["pose"][k] = true_com, true_pose
            out["wd"][k], out["wt"][k], out["meas"][k] = w, q1 / dt, meas
            out_cmd[k], out_i[k], out_v[k] = i_applied, loops.i, step.v_peak
            out_new[k] = i_new
        i_applied = i_new
    return _planar_run(reference, ref_com, out, out_cmd, out_new, out_i, out_v, saturated, p)
