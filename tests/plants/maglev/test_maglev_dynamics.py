"""Current loops, rigid body, setpoints and the closed loop on the true maglev plant."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from allocator.errors import OutOfStroke, ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.control import ControllerSettings, simulate
from plants.maglev.dynamics import CurrentLoops, RigidTranslator
from plants.maglev.params import MaglevParameters
from plants.maglev.true import TrueMaglevActuator
from plants.maglev.true_setpoints import move, top_speed

P = MaglevParameters()
DT = 1.0 / P.sample_rate


def _ode(r: float, e: float):
    """The continuous PI current loop and R-L coil, with ∫i and ∬i appended."""
    wc = 2 * math.pi * P.current_bandwidth
    kp, ki = wc * P.inductance, wc * P.resistance

    def f(_t, y):
        i, xi, q1, _q2 = y
        v = kp * (r - i) + ki * xi
        return [(v - P.resistance * i - e) / P.inductance, r - i, i, q1]

    return f


def test_current_loop_exact_discretisation_matches_ode():
    loops = CurrentLoops(P, DT)
    y = np.zeros(4)
    for r, e in ((1.0, 0.0), (1.0, 3.0), (-0.5, -2.0), (0.2, 7.0)):
        out = loops.step(np.full(10, r), np.full(10, e))
        sol = solve_ivp(_ode(r, e), (0, DT), [y[0], y[1], 0, 0], rtol=1e-11, atol=1e-14)
        y = sol.y[:, -1]
        assert not out.saturated
        assert loops.i[0] == pytest.approx(y[0], abs=1e-9)
        assert out.q1[0] == pytest.approx(y[2], abs=1e-12)
        assert out.q2[0] == pytest.approx(y[3], abs=1e-15)


def test_current_loop_bandwidth_and_steady_state():
    loops = CurrentLoops(P, DT)
    loops.step(np.ones(10), np.zeros(10))
    wc = 2 * math.pi * P.current_bandwidth
    assert loops.i[0] == pytest.approx(1 - math.exp(-wc * DT), rel=1e-9)  # first order
    loops.set_steady(np.full(10, 2.0), np.full(10, 5.0))
    loops.step(np.full(10, 2.0), np.full(10, 5.0))
    np.testing.assert_allclose(loops.i, 2.0, rtol=1e-12)


def test_supply_saturation_limits_the_slew():
    loops = CurrentLoops(P, DT)
    out = loops.step(np.full(10, 10.0), np.zeros(10))
    assert out.saturated
    assert np.all(out.v_peak <= P.supply_voltage + 1e-9)
    tau = P.inductance / P.resistance
    full = P.supply_voltage / P.resistance * (1 - math.exp(-DT / tau))
    assert loops.i[0] == pytest.approx(full, rel=1e-9)  # clamped at +V for the whole sample


def test_rigid_body_free_fall_and_constant_force_are_exact():
    body = RigidTranslator(P, gravity=9.81)
    body.set_pose(0.0, 2e-3, 0.0)
    gam = np.zeros((3, 10))
    gam[0, 0] = 5.0  # 5 N/A along x on coil 1
    q1 = np.zeros(10)
    q1[0] = 2.0 * DT  # 2 A held
    q2 = np.zeros(10)
    q2[0] = 2.0 * DT**2 / 2
    for _ in range(40):
        w = body.step(gam, q1, q2, DT)
    t = 40 * DT
    assert w[0] == pytest.approx(10.0)
    pose = body.pose()
    assert pose[0] == pytest.approx(0.5 * (10.0 / P.mass) * t * t, rel=1e-12)
    assert pose[1] == pytest.approx(2e-3 - 0.5 * 9.81 * t * t, rel=1e-12)


def test_corrected_plan_equals_the_vectorised_closed_form():
    """The closed loop's plan (``correction=(1, offset)``) commands eq. 16 minus the offsets."""
    model = LinearMaglevActuator(coil_offsets=np.linspace(-1e-4, 1e-4, 10))
    rng = np.random.default_rng(3)
    oc = rng.normal(0.0, 0.02, 10)
    for n in range(5, 11):
        plan = model.plan(n, correction=(np.ones(10), oc))
        lo, hi = model.scheme(n).stroke
        x = np.linspace(lo, hi, 37)
        w = rng.normal(size=(37, 3)) * 10
        ref = model.commutate_trajectory(w, x, 2.1e-3, theta=1e-3, n_active=n)
        steps = [plan.step(w[k], (x[k], 2.1e-3, 1e-3)) for k in range(37)]
        mine = np.array([r.commanded for r in steps])
        np.testing.assert_allclose(mine, ref - oc, atol=1e-12)
        # the currents, the wrench error and the limits stay physical
        np.testing.assert_allclose(np.array([r.currents for r in steps]), ref, atol=1e-12)
        assert max(float(np.abs(r.wrench_error).max()) for r in steps) < 1e-9
        poses = np.stack([x, np.full(37, 2.1e-3), np.full(37, 1e-3)], axis=1)
        path = plan.run(w, poses)
        assert path.commanded is not None
        np.testing.assert_allclose(path.commanded, ref - oc, atol=1e-12)
        np.testing.assert_allclose(path.currents, ref, atol=1e-12)
    # a gain other than 1: (i - offset) / gain
    gain = rng.uniform(0.9, 1.1, 10)
    plan = model.plan(5, correction=(gain, oc))
    res = plan.step(w[0], (0.0, 2e-3, 0.0))
    np.testing.assert_allclose(res.commanded, (res.currents - oc) / gain, rtol=1e-15)


def test_setpoint_is_consistent_and_reaches_the_distance():
    sp = move(-0.05, 0.1, v_max=1.4, accel=14.0, jerk_time=5e-3, dt=DT / 8)
    assert sp.x[-1] == pytest.approx(0.05, abs=1e-12)
    assert np.max(sp.v) == pytest.approx(sp.top_speed, rel=1e-6)  # peak between samples
    assert np.max(np.abs(sp.a)) == pytest.approx(14.0, rel=1e-9)
    np.testing.assert_allclose(np.gradient(sp.x, sp.t), sp.v, atol=1e-3)
    v = top_speed(0.0255, 1.4, 14.0, 5e-3)  # 80 % of the 10-coil stroke
    assert v * (v / 14.0 + 5e-3) == pytest.approx(0.0255)
    assert top_speed(0.5, 1.4, 14.0, 5e-3) == 1.4


@pytest.fixture(scope="module")
def plant_and_model():
    return TrueMaglevActuator(seed=1), LinearMaglevActuator()


def _fast(model, n):
    lo, hi = model.scheme(n).stroke
    d = 0.8 * (hi - lo)
    return move(-d / 2, d, v_max=1.4, accel=14.0, jerk_time=5e-3, dt=DT, dwell_after=0.03)


def test_closed_loop_is_stable_deterministic_and_delay_compensation_helps(plant_and_model):
    plant, model = plant_and_model
    sp = _fast(model, 5)
    on = simulate(plant, model, sp, 5)
    again = simulate(plant, model, sp, 5)
    off = simulate(plant, model, sp, 5, settings=ControllerSettings(delay_compensation=False))
    np.testing.assert_array_equal(on.pose, again.pose)
    m_on, m_off = on.metrics(), off.metrics()
    assert m_on["top_speed_m_per_s"] == 1.4
    assert m_on["x_peak_um"] < 30 and m_on["theta_peak_urad"] < 100
    assert m_on["z_peak_um"] < 0.5 * m_off["z_peak_um"]
    assert np.all(np.abs(on.error[-20:, 0]) < 5e-6)  # settled after the move
    assert m_on["voltage_headroom_used"] < 1.0


def test_slow_sweep_is_stable(plant_and_model):
    plant, model = plant_and_model
    lo, _ = model.scheme(7).stroke
    sp = move(lo + 1e-3, 4e-3, v_max=0.02, accel=14.0, jerk_time=5e-3, dt=DT, dwell_after=0.02)
    m = simulate(plant, model, sp, 7).metrics()
    assert m["x_peak_um"] < 10 and m["z_peak_um"] < 10 and m["theta_peak_urad"] < 50


def test_back_emf_power_equals_mechanical_power(plant_and_model):
    """Reciprocity: e = Γᵀν, so Σ e_k i_k = wᵀν for any currents and twist."""
    plant, _ = plant_and_model
    gam = plant.effectiveness_one(0.01, 2e-3, 1e-4)
    rng = np.random.default_rng(0)
    i, nu = rng.normal(size=10), rng.normal(size=3)
    assert plant.back_emf(gam, nu) @ i == pytest.approx((gam @ i) @ nu, rel=1e-12)


def test_bad_inputs_are_clear_errors(plant_and_model):
    plant, model = plant_and_model
    lo, hi = model.scheme(7).stroke
    sp = move(lo + 1e-3, hi - lo, v_max=0.5, accel=14.0, jerk_time=5e-3, dt=DT)
    with pytest.raises(OutOfStroke, match=r"setpoint\.x\[\d+\]: .* leaves the 7-coil stroke"):
        simulate(plant, model, sp, 7)
    with pytest.raises(ProblemError, match=r"setpoint\.t: sample time"):
        simulate(plant, model, move(0, 1e-3, v_max=1, accel=1, jerk_time=0, dt=DT / 2), 7)
    with pytest.raises(ProblemError, match="mass"):
        replace(P, mass=-1.0)
    with pytest.raises(ProblemError, match="inductance"):
        replace(P, inductance=0.0)
    with pytest.raises(ProblemError, match="gravity"):
        RigidTranslator(P, gravity=-9.81)
    with pytest.raises(ProblemError, match="delay_samples"):
        ControllerSettings(delay_samples=3)
    with pytest.raises(ProblemError, match="distance"):
        top_speed(-1.0, 1.4, 14.0, 0.0)
