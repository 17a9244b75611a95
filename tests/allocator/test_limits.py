"""Limits: validation, the physics helpers against independent truth, and commutation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import allocator
from allocator import AllocationProblem, AllocationResult, Limits, ProblemError, UnsupportedLimit
from allocator.limits import Amplifier, back_emf, peak_limits, slew_window
from plants.maglev.actuator import LinearMaglevActuator
from tests import REPO_ROOT
from tests.constrained_problems import (
    box_qp_oracle,
    certify_box_kkt,
    certify_power_kkt,
    constrained_cases,
    power_kkt_oracle,
    power_oracle,
)
from tests.maglev_reference import reference_commutate


# ---- Limits / problem validation ------------------------------------------------------
def test_limits_reject_nan_and_crossed_bounds() -> None:
    with pytest.raises(ProblemError, match=r"limits\.lower: NaN"):
        Limits([0.0, np.nan], 1.0)
    with pytest.raises(ProblemError, match=r"lower 2.0 > upper 1.0 for coil 1"):
        Limits([0.0, 2.0], [1.0, 1.0])
    with pytest.raises(ProblemError, match=r"limits.lower: \+inf"):
        Limits([np.inf, 0.0], None)
    with pytest.raises(ProblemError, match=r"limits\.max_power: needs limits\.resistance"):
        Limits(max_power=3.0)


def test_inf_means_no_bound() -> None:
    lim = Limits([-np.inf, -1.0], [np.inf, 1.0])
    p = AllocationProblem(np.eye(2), [5.0, 0.5], limits=lim)
    assert p.lower[0] == -np.inf and p.upper[1] == 1.0


def test_zero_weight_coil_must_admit_zero() -> None:
    with pytest.raises(ProblemError, match="coil 1 has weight 0"):
        AllocationProblem(np.ones((1, 3)), [1.0], [1.0, 0.0, 1.0], Limits([-1, 0.2, -1], 1.0))


def test_power_limit_with_no_feasible_point() -> None:
    with pytest.raises(ProblemError, match="no feasible point"):
        AllocationProblem(
            np.eye(2), [1.0, 1.0], limits=Limits([1.0, 1.0], 2.0, resistance=1.0, max_power=1.0)
        )


# ---- physics helpers -------------------------------------------------------------------
def test_slew_window_is_the_exact_rl_step() -> None:
    """Compare with a numerical integration of L di/dt = v - R i - e at v = ±V."""
    r, ind, v, e, i0, dt = 2.5, 2.3e-3, 24.0, 3.0, 1.7, 2.5e-4
    lo, hi = slew_window([i0], dt, v, r, ind, e)
    for volt, edge in ((-v, lo[0]), (v, hi[0])):
        sol = solve_ivp(
            lambda _t, i, volt=volt: [(volt - r * i[0] - e) / ind],
            (0.0, dt),
            [i0],
            rtol=1e-12,
            atol=1e-14,
        )
        assert sol.y[0, -1] == pytest.approx(edge, abs=1e-9)
    # long dt: the window tends to the steady state (±V − e)/R
    lo, hi = slew_window([i0], 1.0, v, r, ind, e)
    assert hi[0] == pytest.approx((v - e) / r) and lo[0] == pytest.approx((-v - e) / r)


def test_slew_window_validation() -> None:
    with pytest.raises(ProblemError, match="dt"):
        slew_window([0.0], 0.0, 24.0, 2.5, 2.3e-3)
    with pytest.raises(ProblemError, match="inductance"):
        slew_window([0.0, 0.0], 1e-4, 24.0, 2.5, [2.3e-3, -1.0])
    with pytest.raises(ProblemError, match="previous_currents: NaN"):
        slew_window([np.nan], 1e-4, 24.0, 2.5, 2.3e-3)


def test_back_emf_reciprocity() -> None:
    """Electrical power Σ e_k i_k equals mechanical power wrench · twist."""
    act = LinearMaglevActuator()
    gam = act.effectiveness(0.013, 2e-3, 0.002)
    rng = np.random.default_rng(1)
    i = rng.normal(size=10)
    nu = np.array([1.2, -0.05, 0.3])
    e = back_emf(gam, nu)
    assert float(e @ i) == pytest.approx(float((gam @ i) @ nu), rel=1e-12)


def test_peak_limits_scale_with_weights() -> None:
    lim = peak_limits(10.0, 3, [1.0, 0.25, 0.0])
    lo, hi = lim.box(3)
    np.testing.assert_array_equal(hi, [10.0, 2.5, 0.0])
    np.testing.assert_array_equal(lo, [-10.0, -2.5, 0.0])
    with pytest.raises(ProblemError, match="peak_current"):
        peak_limits(-1.0, 3)


def test_amplifier_validation() -> None:
    with pytest.raises(ProblemError, match=r"Amplifier\.supply_voltage"):
        Amplifier(10.0, -5.0, 2.5, 2.3e-3)
    with pytest.raises(ProblemError, match=r"Amplifier\.inductance: NaN"):
        Amplifier(10.0, 24.0, 2.5, np.nan)
    amp = Amplifier(10.0, 24.0, 2.5, 2.3e-3)
    assert float(amp.time_constant()) == pytest.approx(0.92e-3)


# ---- commutation with limits -------------------------------------------------------------
ACT = LinearMaglevActuator()
P = ACT.params


def _amp(volt: float = 50.0, peak: float = 10.0) -> Amplifier:
    return Amplifier(peak, volt, P.resistance, P.inductance)


def test_commutate_peak_box_scaled_by_weight() -> None:
    pytest.importorskip("daqp")
    sch = ACT.scheme(6)
    x = sch.alpha_start(sch.alphas[2]) + 0.05 * sch.pitch  # an outer coil fading
    d = sch.full_weights(x)
    res = ACT.commutate(
        [10.0, 10.0, 0.0], x, 2e-3, n_active=6, backend="daqp", amplifier=_amp(peak=1.0)
    )
    assert res.ok
    assert np.all(np.abs(res.currents) <= d * 1.0 + 1e-9)
    assert res.currents.shape == (10,)
    assert np.all(res.currents[d == 0] == 0.0)


def test_commutate_unreachable_demand_is_wrench_limited() -> None:
    pytest.importorskip("daqp")
    res = ACT.commutate(
        [80.0, 80.0, 0.0], 0.01, 2e-3, n_active=6, backend="daqp", amplifier=_amp(peak=1.0)
    )
    assert res.status == "wrench_limited"
    assert res.bound_violation <= 1e-9
    assert np.max(np.abs(res.wrench_error)) > 1.0


def test_commutate_slew_window_and_override() -> None:
    pytest.importorskip("daqp")
    amp = _amp(volt=12.0)
    dt = 1.0 / P.sample_rate
    start = ACT.commutate([0.0, 20.0, 0.0], 0.01, 2e-3, n_active=6).currents
    res = ACT.commutate(
        [40.0, 20.0, 0.0],
        0.01,
        2e-3,
        n_active=6,
        backend="daqp",
        amplifier=amp,
        previous_currents=start,
        velocity=[1.0, 0.0, 0.0],
    )
    e = ACT.effectiveness(0.01, 2e-3).T @ np.array([1.0, 0.0, 0.0])
    lo, hi = amp.slew_box(start, dt, e)
    assert res.ok
    assert np.all(res.currents >= lo - 1e-9) and np.all(res.currents <= hi + 1e-9)
    # a previous current far above the peak box: the window lies above it, physics wins
    k = int(np.argmax(ACT.scheme(6).full_weights(0.01)))  # a coil with d = 1: 10 A box
    high = start.copy()
    high[k] = 16.0  # one sample later it is still above 11 A
    res = ACT.commutate(
        [0.0, 20.0, 0.0],
        0.01,
        2e-3,
        n_active=6,
        backend="daqp",
        amplifier=amp,
        previous_currents=high,
    )
    assert k in res.extras["slew_overrides"]
    assert "slew window" in res.message
    lo4, _ = amp.slew_box(high, dt, ACT.effectiveness(0.01, 2e-3).T @ np.zeros(3))
    assert lo4[k] > 10.0
    assert res.currents[k] == pytest.approx(lo4[k])


def test_commutate_needs_amplifier_for_previous_currents() -> None:
    with pytest.raises(ProblemError, match="amplifier"):
        ACT.commutate([1.0, 1.0, 0.0], 0.0, 2e-3, previous_currents=np.zeros(10))


def _poses(px: np.ndarray, pz: float = 2e-3) -> np.ndarray:
    return np.stack([px, np.full(px.size, pz), np.zeros(px.size)], axis=1)


def test_plan_run_carries_the_window() -> None:
    pytest.importorskip("daqp")
    amp = _amp(volt=12.0)
    k = 60
    px = np.linspace(-0.02, 0.01, k)
    wr = np.tile([30.0, 24.5, 0.0], (k, 1))
    wr[:10, 0] = 0.0  # a force step at sample 10
    plan = ACT.plan(6, "daqp", amplifier=amp)
    assert plan.dt == 1.0 / P.sample_rate  # the actuator's default sample time
    res = plan.run(wr, _poses(px))
    cur = res.currents
    assert cur.shape == (k, 10) and res.status.shape == (k,) and res.wrench_error.shape == (k, 3)
    dt = 1.0 / P.sample_rate
    for j in range(1, k):
        lo, hi = amp.slew_box(cur[j - 1], dt, np.zeros(10))  # no velocity: no back-EMF
        assert np.all(cur[j] >= lo - 1e-7) and np.all(cur[j] <= hi + 1e-7), j
    statuses = set(res.status.tolist())
    assert statuses <= {"optimal", "wrench_limited"} and res.all_ok
    assert "wrench_limited" in statuses  # the step needs more than 12 V in one sample
    assert res.status[-1] == "optimal"  # and is met a few samples later
    np.testing.assert_array_equal(plan.previous, cur[-1])  # the next run continues from it
    gam = ACT.effectiveness_many(px, 2e-3)
    np.testing.assert_allclose(
        res.wrench_error, np.einsum("kmn,kn->km", gam, cur) - wr, atol=1e-9, rtol=0
    )


def test_plan_run_equals_the_reference_loop() -> None:
    """plan.run solves exactly the problems of plan.step, and those are the problems
    the engine-free reference builds (``tests/maglev_reference.py``)."""
    pytest.importorskip("daqp")
    amp = _amp(volt=12.0)
    k = 80
    sch = ACT.scheme(6)
    x0 = sch.alpha_start(sch.alphas[1]) - 0.3 * sch.pitch  # crosses a switch
    px = np.linspace(x0, x0 + 0.8 * sch.pitch, k)
    wr = np.tile([25.0, 24.5, 0.1], (k, 1))
    wr[40:, 0] = -25.0  # a force step
    vel = np.tile([1.0, 0.0, 0.0], (k, 1))
    start = ACT.commutate([0.0, 24.5, 0.0], px[0], 2e-3, n_active=6).currents
    plan = ACT.plan(6, "daqp", amplifier=amp)
    plan.reset(start)
    path = plan.run(wr, _poses(px), vel)
    stepper = ACT.plan(6, "daqp", amplifier=amp)
    stepper.reset(start)
    prev = start
    for j in range(k):
        ref = reference_commutate(
            ACT,
            wr[j],
            float(px[j]),
            2e-3,
            n_active=6,
            backend="daqp",
            amplifier=amp,
            previous_currents=prev,
            velocity=vel[j],
        )
        one = stepper.step(wr[j], _poses(px[j : j + 1])[0], vel[j])
        assert path.status[j] == one.status == ref.status, j
        np.testing.assert_allclose(path.currents[j], ref.currents, atol=1e-9, rtol=0)
        np.testing.assert_allclose(one.currents, path.currents[j], atol=1e-12, rtol=0)
        np.testing.assert_allclose(path.wrench_error[j], ref.wrench_error, atol=1e-8, rtol=0)
        np.testing.assert_allclose(one.problem.lower, ref.problem.lower, atol=1e-12)
        np.testing.assert_allclose(one.problem.upper, ref.problem.upper, atol=1e-12)
        assert one.extras.get("slew_overrides") == ref.extras.get("slew_overrides")
        assert ("slew window" in path.messages[j]) == ("slew window" in ref.message)
        assert path.currents[j].shape == (10,)
        prev = ref.currents
    assert any(s == "wrench_limited" for s in path.status)


def test_plan_run_validates_in_bulk() -> None:
    plan = ACT.plan(5, "daqp") if "daqp" in allocator.available_backends() else ACT.plan(5)
    with pytest.raises(ProblemError, match=r"pz\[1\]"):
        plan.run(np.zeros((2, 3)), [[0.0, 2e-3, 0.0], [0.001, -1e-3, 0.0]])
    with pytest.raises(ProblemError, match="wrenches"):
        plan.run(np.full((2, 3), np.nan), _poses(np.array([0.0, 0.001])))
    with pytest.raises(ProblemError, match="velocities"):
        plan.run(np.zeros((2, 3)), _poses(np.array([0.0, 0.001])), np.zeros((3, 3)))
    with pytest.raises(ProblemError, match="poses"):
        plan.run(np.zeros((2, 3)), _poses(np.array([0.0, 0.001, 0.002])))
    assert plan.previous is None  # no sample ran


def test_commutate_keeps_the_power_limit() -> None:
    pytest.importorskip("clarabel")
    free = ACT.commutate([10.0, 10.0, 0.0], 0.01, 2e-3, n_active=6)
    p_free = float(ACT.loss_W(free.currents))
    lim = Limits(-10.0, 10.0, resistance=P.resistance, max_power=0.5 * p_free)
    res = ACT.commutate(
        [10.0, 10.0, 0.0],
        0.01,
        2e-3,
        n_active=6,
        backend="clarabel",
        limits=lim,
        amplifier=_amp(),
    )
    assert res.status == "wrench_limited"
    assert float(ACT.loss_W(res.currents)) <= 0.5 * p_free * (1 + 1e-6)
    with pytest.raises(UnsupportedLimit):
        ACT.commutate([10.0, 10.0, 0.0], 0.01, 2e-3, n_active=6, backend="daqp", limits=lim)


def test_docs_constrained_example_runs(capsys: pytest.CaptureFixture[str]) -> None:
    """The usage example of docs/constrained.md runs and prints what the text says."""
    pytest.importorskip("daqp")
    pytest.importorskip("osqp")

    text = (REPO_ROOT / "docs" / "constrained.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    exec(compile(code, "docs/constrained.md", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("wrench_limited")
    assert out[1] == "93 of 400 samples wrench-limited"
    assert out[2].startswith("priority wrench_limited [1.  1.  0.4]")
    assert out[4].startswith("optimal")


POWER_WRENCH = np.array([10.0, 10.0, 0.0])


def _power_limited(
    backend: str, frac: float, w: np.ndarray, px: float, n: int
) -> tuple[AllocationResult, float]:
    """Commutate with Σ R i² ≤ frac × the loss of the unlimited closed form."""
    free = ACT.commutate(w, px, 2e-3, n_active=n)
    p_max = frac * float(ACT.loss_W(free.currents))
    lim = Limits(-10.0, 10.0, resistance=P.resistance, max_power=p_max)
    return ACT.commutate(w, px, 2e-3, n_active=n, backend=backend, limits=lim), p_max


@pytest.mark.parametrize("backend", ["clarabel", "cvxpy"])
@pytest.mark.parametrize("frac", [0.3, 0.5, 0.6])  # below the least power of Γi = w: 0.72
def test_binding_power_limit_gives_the_trust_region_answer(backend: str, frac: float) -> None:
    """A binding Σ R i² ≤ P makes stage 1 a trust-region problem with a unique answer
    i(μ) = (ΓᵀS²Γ + μR)⁻¹ΓᵀS²w on the active coils, μ > 0 from Σ R i² = P (brentq)."""
    pytest.importorskip(backend)
    from scipy.optimize import brentq

    w, px, n = POWER_WRENCH, 0.01, 6
    res, p_max = _power_limited(backend, frac, w, px, n)
    assert res.status == "wrench_limited", res.message
    on = ACT.scheme(n).full_weights(px) > 0
    s2 = res.problem.priority_weights**2
    g = ACT.effectiveness(px, 2e-3)[:, on]
    r = P.resistance

    def current(mu: float) -> np.ndarray:
        return np.linalg.solve(
            g.T @ (s2[:, None] * g) + mu * r * np.eye(g.shape[1]), g.T @ (s2 * w)
        )

    mu = brentq(lambda m: r * float(current(m) @ current(m)) - p_max, 1e-12, 1e6, xtol=1e-15)
    np.testing.assert_allclose(res.currents[on], current(mu), atol=1e-5)
    assert float(ACT.loss_W(res.currents)) <= p_max * (1 + 1e-6)


@pytest.mark.parametrize("backend", ["clarabel", "cvxpy"])
@pytest.mark.parametrize("frac", [0.73, 0.8, 0.9])  # above the least power of Γi = w (0.72)
def test_binding_power_limit_with_the_demand_met(backend: str, frac: float) -> None:
    """The cone binds but Γi = w stays reachable: optimal, and equal to the certified KKT
    point of min Σ i²/d s.t. Γi = w, Σ R i² ≤ P (``power_kkt_oracle``: μ the bracketed
    root of a monotone scalar function, then every KKT condition checked here)."""
    pytest.importorskip(backend)
    w, px, n = POWER_WRENCH, 0.01, 6
    d = ACT.scheme(n).full_weights(px)
    gam = ACT.effectiveness(px, 2e-3)
    res, p_max = _power_limited(backend, frac, w, px, n)
    want, mu = power_kkt_oracle(gam, w, d, P.resistance, p_max)
    assert mu > 0.0  # the cone binds
    certify_power_kkt(
        gam, w, d, P.resistance, p_max, want, mu, eq_rtol=1e-12, power_rtol=1e-10, stat_rtol=1e-9
    )
    assert res.status == "optimal", res.message
    np.testing.assert_allclose(res.currents, want, atol=1e-5, rtol=0)
    assert float(ACT.loss_W(res.currents)) == pytest.approx(p_max, rel=1e-9)


@pytest.mark.parametrize("t", [1e-6, 0.01, 0.5, 0.99, 1.5])  # P between least and free power
def test_power_kkt_oracle_matches_the_bisection_oracle(t: float) -> None:
    """With d = 1 the brentq oracle and the bisection ``power_oracle`` agree, both answers
    pass the KKT certificate, and the certificate rejects a point at the wrong μ."""
    rng = np.random.default_rng(3)
    gam = rng.normal(size=(3, 6))
    w = np.array([1.0, -0.5, 0.8])
    r = rng.uniform(1.0, 4.0, size=6)
    ones = np.ones(6)
    free = gam.T @ np.linalg.solve(gam @ gam.T, w)
    p_free = float(np.sum(r * free**2))
    g_r = gam / r
    p_least = float(w @ np.linalg.solve(g_r @ gam.T, w))
    p_max = p_least + t * (p_free - p_least)
    i, mu = power_kkt_oracle(gam, w, ones, r, p_max)
    assert (mu > 0.0) == (t < 1.0)
    certify_power_kkt(gam, w, ones, r, p_max, i, mu)
    np.testing.assert_allclose(i, power_oracle(gam, w, r, p_max), atol=1e-12, rtol=1e-9)
    if mu > 0.0:
        wrong, _ = power_kkt_oracle(gam, w, ones, r, float(np.sum(r * i**2)) * 1.01)
        with pytest.raises(AssertionError):
            certify_power_kkt(gam, w, ones, r, p_max, wrong, mu)
    # weighted, with a coil switched off: still certified, off coil exactly 0
    d = rng.uniform(0.2, 1.0, size=6)
    d[2] = 0.0
    on = d > 0
    g_on = gam[:, on] / r[on]
    p_least_d = float(w @ np.linalg.solve(g_on @ gam[:, on].T, w))
    iw, muw = power_kkt_oracle(gam, w, d, r, 1.2 * p_least_d)
    assert iw[2] == 0.0 and muw > 0.0
    certify_power_kkt(gam, w, d, r, 1.2 * p_least_d, iw, muw)
    with pytest.raises(AssertionError, match="infeasible"):
        power_kkt_oracle(gam, w, d, r, 0.99 * p_least_d)


def test_oracles_are_certified() -> None:
    """Every answer of ``box_qp_oracle`` on ``constrained_cases()`` (at the demand, or at
    the stage-1 wrench when out of reach) passes the box KKT certificate, and the
    certificate rejects a feasible non-optimal point and a point with wrong signs."""
    for case in constrained_cases():
        p = case.problem
        gam, d, lo, hi = p.effectiveness, p.weights, p.lower, p.upper
        b = gam @ case.priority if case.limited else p.wrench
        i = box_qp_oracle(gam, b, d, lo, hi)
        assert i is not None, case.name
        certify_box_kkt(gam, b, d, lo, hi, i, tol=1e-9)
        np.testing.assert_allclose(i, case.priority, atol=1e-9, err_msg=case.name)
    gam, b, d = np.ones((1, 3)), np.array([1.0]), np.ones(3)
    lo, hi = np.full(3, -1.0), np.array([0.2, 1.0, 1.0])
    lam, nu = certify_box_kkt(gam, b, d, lo, hi, np.array([0.2, 0.4, 0.4]))
    assert lam == pytest.approx([0.8]) and nu == pytest.approx([-0.4, 0.0, 0.0])
    with pytest.raises(AssertionError, match="stationarity"):
        certify_box_kkt(gam, b, d, lo, hi, np.array([0.2, 0.5, 0.3]))  # feasible, not optimal
    with pytest.raises(AssertionError, match="sign"):
        certify_box_kkt(gam, b, d, lo, hi, np.array([-1.0, 1.0, 1.0]))  # every coil at a bound
    with pytest.raises(AssertionError, match="upper bound"):
        certify_box_kkt(gam, b, d, lo, hi, np.full(3, 1.0 / 3.0))  # the unbounded optimum
