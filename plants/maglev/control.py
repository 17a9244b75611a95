"""Closed-loop long-stroke control of the true maglev plant.

Per sample :math:`T = 1/f_s` (``sample_rate``, 4 kHz estimate): measure the pose, compute
the wrench with a PID per DOF plus acceleration and gravity feed-forward,

.. math::

    w = M\\,[a_{ref}(t + t_d), 0, 0]^T + [0, m g, 0]^T + K_p e + K_i \\textstyle\\int e
        + K_d \\dot e,

commutate it with the closed form of eq. 16 at the pose the translator will have when the
currents act, and send the currents one sample later (computation delay). The currents act
on average :math:`t_d = T_{delay} + T/2 + 1/\\omega_c` after the measurement (delay, ZOH,
current loop): 0.53 ms, i.e. 0.75 mm (6.4° electrical) at 1.4 m/s. Delay compensation
commutates at :math:`p_x + \\hat v_x t_d` instead of the measured :math:`p_x`.

Gains per DOF with inertia :math:`J` (m or :math:`I_{yy}`) for crossover :math:`\\omega_b`:
:math:`K_p = J\\omega_b^2/\\sqrt{10}`, :math:`K_d = 3K_p/\\omega_b` (lead zero at
:math:`\\omega_b/3`), :math:`K_i = K_p\\,\\omega_b/10`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from allocator import CommutationScheme, Plan
from allocator.arrays import FloatArray
from allocator.errors import OutOfStroke, ProblemError

from .._checks import as_count, as_flag, as_real_array, as_scalar, check_instance
from .actuator import LinearMaglevActuator
from .dynamics import CurrentLoops, RigidTranslator
from .true import TrueMaglevActuator
from .true_setpoints import Setpoint

__all__ = ["ClosedLoopResult", "ControllerSettings", "pid_gains", "simulate"]


@dataclass(frozen=True)
class ControllerSettings:
    """Settings of the position controller and the commutation timing.

    Parameters
    ----------
    bandwidth_hz, bandwidth_theta_hz
        Crossover frequency of the x/z and of the θ loop [Hz].
    delay_samples
        Computation delay in samples (0 or 1).
    delay_compensation
        Commutate at the predicted instead of the measured position.
    gravity
        Gravity [m/s²] acting on the translator (and fed forward); 0 for the rig on its side.
    """

    bandwidth_hz: float = 100.0
    bandwidth_theta_hz: float = 100.0
    delay_samples: int = 1
    delay_compensation: bool = True
    gravity: float = 9.81

    def __post_init__(self) -> None:
        for name in ("bandwidth_hz", "bandwidth_theta_hz"):
            v = as_scalar(getattr(self, name), f"ControllerSettings.{name}")
            if not v > 0:
                raise ProblemError(f"ControllerSettings.{name}: must be finite and > 0, got {v}")
            object.__setattr__(self, name, v)
        delay = as_count(self.delay_samples, "ControllerSettings.delay_samples", 0, 1)
        object.__setattr__(self, "delay_samples", delay)
        flag = as_flag(self.delay_compensation, "ControllerSettings.delay_compensation")
        object.__setattr__(self, "delay_compensation", flag)
        object.__setattr__(self, "gravity", as_scalar(self.gravity, "ControllerSettings.gravity"))


@dataclass
class ClosedLoopResult:
    """Time series of one closed-loop run, one row per sample.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times [s].
    reference, pose : ndarray, shape (n, 3)
        Reference and true pose [m, m, rad].
    commanded, currents : ndarray, shape (n, N)
        Amplifier commands and coil currents [A].
    v_peak : ndarray, shape (n, N)
        Peak coil voltage per sample [V].
    wrench_demand, wrench_true : ndarray, shape (n, 3)
        The controller's wrench and the one produced [N, N, N·m].
    saturated_samples : int
        Samples where a coil hit its supply.
    top_speed : float
        The setpoint's cruise speed [m/s].
    supply_voltage : float
        [V].
    settings : ControllerSettings
    """

    t: FloatArray
    reference: FloatArray
    pose: FloatArray
    commanded: FloatArray
    currents: FloatArray
    v_peak: FloatArray
    wrench_demand: FloatArray
    wrench_true: FloatArray
    saturated_samples: int
    top_speed: float
    supply_voltage: float
    settings: ControllerSettings = field(default_factory=ControllerSettings)

    @property
    def error(self) -> FloatArray:
        """Tracking error, reference minus pose (n, 3) [m, m, rad]."""
        return np.asarray(self.reference - self.pose, dtype=np.float64)

    def metrics(self) -> dict[str, float]:
        """RMS and peak errors [µm, µrad], slew and voltage used.

        Returns
        -------
        dict of str to float
        """
        e = self.error
        dt = float(self.t[1] - self.t[0])
        slew = np.abs(np.diff(self.currents, axis=0)) / dt
        scale = (1e6, 1e6, 1e6)
        out: dict[str, float] = {}
        for j, (name, unit) in enumerate((("x", "um"), ("z", "um"), ("theta", "urad"))):
            out[f"{name}_rms_{unit}"] = float(np.sqrt(np.mean(e[:, j] ** 2)) * scale[j])
            out[f"{name}_peak_{unit}"] = float(np.max(np.abs(e[:, j])) * scale[j])
        out["top_speed_m_per_s"] = self.top_speed
        out["peak_current_A"] = float(np.max(np.abs(self.currents)))
        out["max_slew_A_per_s"] = float(np.max(slew)) if slew.size else 0.0
        out["peak_voltage_V"] = float(np.max(self.v_peak))
        out["voltage_headroom_used"] = out["peak_voltage_V"] / self.supply_voltage
        out["saturated_samples"] = float(self.saturated_samples)
        out["duration_s"] = float(self.t[-1] + dt)
        return out


def pid_gains(j: float, bandwidth_hz: float) -> tuple[float, float, float]:
    """``(K_p, K_i, K_d)`` of one DOF of inertia ``j`` for crossover ``bandwidth_hz`` (the
    module docstring's rule; the planar loop uses the same).

    Parameters
    ----------
    j : float
        Mass [kg] or inertia [kg·m²].
    bandwidth_hz : float
        Crossover :math:`\\omega_b / 2\\pi` [Hz].

    Returns
    -------
    kp, ki, kd : float
        :math:`K_p = J\\omega_b^2/\\sqrt{10}`, :math:`K_i = K_p\\omega_b/10`,
        :math:`K_d = 3K_p/\\omega_b`.
    """
    wb = 2.0 * math.pi * bandwidth_hz
    kp = j * wb * wb / math.sqrt(10.0)
    return kp, kp * wb / 10.0, 3.0 * kp / wb


def _checked_args(
    plant: TrueMaglevActuator,
    model: LinearMaglevActuator,
    setpoint: Setpoint,
    settings: ControllerSettings | None,
    settle: float,
) -> tuple[ControllerSettings, float]:
    """:func:`simulate`'s arguments checked: its settings (the default if None) and
    ``settle`` as a float; a setpoint not sampled at ``1/sample_rate`` refused."""
    check_instance(plant, TrueMaglevActuator, "plant")
    check_instance(model, LinearMaglevActuator, "model")
    check_instance(setpoint, Setpoint, "setpoint")
    if settings is not None:
        check_instance(settings, ControllerSettings, "settings")
    settle = as_scalar(settle, "settle")
    cfg = settings if settings is not None else ControllerSettings()
    p = plant.params.base
    dt = 1.0 / p.sample_rate
    if setpoint.t.size < 2 or abs(float(setpoint.t[1] - setpoint.t[0]) - dt) > 1e-12:
        raise ProblemError(
            f"setpoint.t: sample time must be 1/sample_rate = {dt} s, "
            f"got {float(setpoint.t[1] - setpoint.t[0]) if setpoint.t.size > 1 else None}"
        )
    return cfg, settle


def _check_in_stroke(xc: float, lo: float, hi: float, n_active: int, t: float) -> None:
    """Raise :class:`OutOfStroke` unless the commutation position ``xc`` [m] is in
    ``[lo, hi]`` (at time ``t`` [s])."""
    if not lo <= xc <= hi:
        raise OutOfStroke(
            f"px: the translator left the {n_active}-coil stroke at t = {t:.4g} s "
            f"({xc * 1e3:.4g} mm; stroke [{lo * 1e3:.4g}, {hi * 1e3:.4g}] mm)"
        )


def simulate(
    plant: TrueMaglevActuator,
    model: LinearMaglevActuator,
    setpoint: Setpoint,
    n_active: int,
    *,
    settings: ControllerSettings | None = None,
    offset_correction: FloatArray | None = None,
    plan: Plan | None = None,
    settle: float = 0.1,
) -> ClosedLoopResult:
    """Run the closed loop along ``setpoint`` and return every sample.

    Parameters
    ----------
    plant
        The true actuator (tables, tolerances).
    model
        The commutation model used by the controller (possibly calibrated).
    setpoint
        Reference along x (its sample time must be ``1/sample_rate``); it must lie in the
        scheme's stroke.
    n_active
        Number of active coils.
    settings
        Controller settings (bandwidths, delay, delay compensation, gravity).
    offset_correction
        Estimated amplifier offsets over gains [A] (calibration), or None.
    plan
        A ready closed-form commutation of ``model``'s ``n_active`` scheme with its own
        effectiveness model and ``correction`` (e.g. a fitted or tabulated Γ); the
        default is ``model.plan(n_active, correction=(1, offset_correction))``. Its
        ``commanded`` currents (or its currents, without a correction) go to the
        amplifiers.
    settle
        Time [s] the translator first levitates at the start of the setpoint, not recorded
        (the integrators absorb the static model error before the move starts).

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    OutOfStroke
        If the setpoint, or the translator during the run, leaves the stroke.
    ProblemError
        A setpoint sampled at another rate, a negative ``settle``, or a plan that does not
        match the scheme.
    """
    cfg, settle = _checked_args(plant, model, setpoint, settings, settle)
    p = plant.params.base
    dt = 1.0 / p.sample_rate
    plan, scheme = _plan_for(model, n_active, plan, offset_correction)
    setpoint.check_stroke(scheme)
    loops = CurrentLoops(p, dt)
    body = RigidTranslator(p, cfg.gravity)
    m_diag = body.m_diag
    kp, ki, kd = _gains(m_diag, cfg)
    lead = cfg.delay_samples * dt + 0.5 * dt + 1.0 / (2.0 * math.pi * p.current_bandwidth)
    if not (math.isfinite(settle) and settle >= 0):
        raise ProblemError(f"settle: must be finite and >= 0, got {settle}")
    n, nc = setpoint.t.size, plant.n_coils
    pre = math.ceil(settle / dt)
    a_ff = np.interp(setpoint.t + lead, setpoint.t, setpoint.a)
    w_grav = np.array([0.0, p.mass * cfg.gravity, 0.0])
    ref = np.column_stack([setpoint.x, np.full(n, setpoint.pz), np.full(n, setpoint.theta)])
    ref_v = np.column_stack([setpoint.v, np.zeros(n), np.zeros(n)])
    body.set_pose(float(ref[0, 0]), float(ref[0, 1]), float(ref[0, 2]))
    i_applied = _commanded(plan, w_grav, ref[0])
    loops.set_steady(plant.amplifier(i_applied))
    out_pose, out_cmd = np.empty((n, 3)), np.empty((n, nc))
    out_i, out_v = np.empty((n, nc)), np.empty((n, nc))
    out_wd, out_wt = np.empty((n, 3)), np.empty((n, 3))
    integ = np.zeros(3)
    prev = body.pose()
    saturated = 0
    lo, hi = scheme.stroke
    for kk in range(-pre, n):
        k = max(kk, 0)
        pose = body.pose()
        vel = (pose - prev) / dt
        prev = pose
        e = ref[k] - pose
        integ += e * dt
        w = kp * e + ki * integ + kd * (ref_v[k] - vel) + w_grav
        if kk >= 0:
            w[0] += m_diag[0] * a_ff[k]
        xc = float(pose[0] + vel[0] * lead) if cfg.delay_compensation else float(pose[0])
        _check_in_stroke(xc, lo, hi, n_active, float(setpoint.t[k]))
        i_new = _commanded(plan, w, np.array((xc, float(pose[1]), float(pose[2]))))
        if cfg.delay_samples == 0:
            i_applied = i_new
        mid = body.mid_pose(dt)
        gam = plant.effectiveness_one(float(mid[0]), float(mid[1]), float(mid[2]))
        step = loops.step(plant.amplifier(i_applied), gam.T @ body.v)
        w_true = body.step(gam, step.q1, step.q2, dt)
        if kk >= 0:
            saturated += int(step.saturated)
            out_wt[k], out_pose[k], out_cmd[k], out_wd[k] = w_true, pose, i_applied, w
            out_i[k], out_v[k] = loops.i, step.v_peak
        i_applied = i_new
    return ClosedLoopResult(
        t=setpoint.t,
        reference=ref,
        pose=out_pose,
        commanded=out_cmd,
        currents=out_i,
        v_peak=out_v,
        wrench_demand=out_wd,
        wrench_true=out_wt,
        saturated_samples=saturated,
        top_speed=setpoint.top_speed,
        supply_voltage=p.supply_voltage,
        settings=cfg,
    )


def _plan_for(
    model: LinearMaglevActuator,
    n_active: int,
    plan: Plan | None,
    offset_correction: FloatArray | None,
) -> tuple[Plan, CommutationScheme]:
    """The plan the controller commutates with, checked against ``model``'s scheme.

    The default is section V's amplifier-offset correction: commands
    :math:`i - o/g` with gain 1.
    """
    nc_model = model.n_coils
    oc = (
        np.zeros(nc_model)
        if offset_correction is None
        else as_real_array(offset_correction, "offset_correction", shape=(nc_model,))
    )
    scheme = model.scheme(n_active)
    if plan is None:
        return model.plan(n_active, correction=(np.ones(nc_model), oc)), scheme
    check_instance(plan, Plan, "plan")
    if offset_correction is not None:
        raise ProblemError(
            "offset_correction: give the correction to the plan (Plan(correction=...)), not both"
        )
    if plan.schedule.n_active != scheme.n_active or plan.schedule.stroke != scheme.stroke:
        raise ProblemError(
            f"plan: its schedule ({plan.schedule.n_active} coils, stroke "
            f"{plan.schedule.stroke}) is not the model's {n_active}-coil scheme"
        )
    return plan, scheme


def _gains(m_diag: FloatArray, cfg: ControllerSettings) -> tuple[FloatArray, ...]:
    """``(K_p, K_i, K_d)`` per DOF (px, pz, θ), each (3,), by :func:`pid_gains`."""
    gains = [pid_gains(m_diag[0], cfg.bandwidth_hz), pid_gains(m_diag[1], cfg.bandwidth_hz)]
    gains.append(pid_gains(m_diag[2], cfg.bandwidth_theta_hz))
    return tuple(np.array(g) for g in zip(*gains, strict=True))


def _commanded(plan: Plan, wrench: FloatArray, pose: FloatArray) -> FloatArray:
    """The amplifier commands of one closed-form step (eq. 16, then the correction)."""
    res = plan.step(wrench, pose)
    return res.currents if res.commanded is None else res.commanded
