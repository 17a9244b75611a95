"""Objectives and direction mode through :class:`allocator.Plan` (step and run).

Each step must equal the generic :func:`allocator.allocate` on the step's full problem
with the same objective (itself certified in ``tests/allocator/test_objectives.py``), and the peak
of each step must be HiGHS's LP optimum; thermal on the closed form is eq. 16 with
:math:`D` scaled by :math:`1/R_k(T_k)`, evaluated here.
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator import Limits, Plan, ProblemError, UnsupportedObjective, allocate
from allocator.backends._objectives import ALPHA_CU
from plants.maglev.actuator import LinearMaglevActuator
from tests.allocator.test_objectives import _direction_lp, _peak_lp

pytest.importorskip("clarabel")

ACT = LinearMaglevActuator()
P = ACT.params
PZ = 2e-3


def _samples(k: int = 6, force: float = 25.0) -> tuple[np.ndarray, np.ndarray]:
    sch = ACT.scheme(5)
    x0 = sch.alpha_start(sch.alphas[1]) - 0.3 * sch.pitch
    px = np.linspace(x0, x0 + 1.2 * sch.pitch, k)
    poses = np.stack([px, np.full(k, PZ), np.zeros(k)], axis=1)
    wr = np.tile([force, 0.98 * force, 0.1], (k, 1))
    return wr, poses


def _plan(backend: str = "clarabel", peak: float = 6.0, **kw: object) -> Plan:
    lim = Limits(-peak, peak, resistance=P.resistance)
    return Plan(ACT.model, ACT.scheme(5), backend, limits=lim, **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("objective", ["peak", "sparse", "thermal"])
def test_plan_step_equals_generic_allocate(objective: str) -> None:
    plan = _plan(objective=objective)
    wr, poses = _samples()
    temps = np.linspace(20.0, 110.0, ACT.n_coils) if objective == "thermal" else None
    for w, p in zip(wr, poses, strict=True):
        res = plan.step(w, p, temperatures=temps)
        ref = allocate(res.problem, "clarabel", objective=objective, temperatures=temps)
        assert res.status == ref.status
        assert res.status in ("optimal", "wrench_limited")
        np.testing.assert_allclose(res.currents, ref.currents, atol=1e-6)
        assert res.extras["objective"] == objective
        if objective == "peak":
            z = res.problem.wrench
            if res.status == "wrench_limited":
                z = res.problem.effectiveness @ allocate(res.problem, "daqp").currents
            assert np.abs(res.currents).max() == pytest.approx(_peak_lp(res.problem, z), rel=1e-7)


def test_plan_run_equals_steps_and_per_call_objective() -> None:
    wr, poses = _samples()
    run = _plan().run(wr, poses, objective="peak")
    plan = _plan()
    for j in range(wr.shape[0]):
        res = plan.step(wr[j], poses[j], objective="peak")
        np.testing.assert_allclose(run.currents[j], res.currents, atol=1e-9)
        assert run.status[j] == res.status
    # the default objective of the same plan is still the least loss
    loss = _plan().run(wr, poses)
    assert np.all(np.abs(run.currents).max(axis=1) <= np.abs(loss.currents).max(axis=1) + 1e-9)


@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
def test_plan_direction_mode(backend: str) -> None:
    plan = _plan(backend, peak=2.0, mode="direction")
    wr, poses = _samples(force=60.0)
    for w, p in zip(wr, poses, strict=True):
        res = plan.step(w, p)
        lam = res.extras["direction_scale"]
        assert lam == pytest.approx(_direction_lp(res.problem), rel=1e-6, abs=1e-9)
        assert res.status == ("wrench_limited" if lam < 1 else "optimal")
        made = res.problem.effectiveness @ res.currents
        across = made - (made @ w) / (w @ w) * w
        assert np.linalg.norm(across) <= 1e-9 * np.linalg.norm(w)


def test_plan_thermal_closed_form_is_eq16() -> None:
    plan = Plan(
        ACT.model,
        ACT.scheme(5),
        "closed-form",
        limits=Limits(resistance=P.resistance),
        objective="thermal",
    )
    wr, poses = _samples()
    temps = np.linspace(20.0, 110.0, ACT.n_coils)
    out = plan.run(wr, poses, temperatures=temps)
    r_t = P.resistance * (1 + ALPHA_CU * (temps - 20.0))
    for j in range(wr.shape[0]):
        pr = plan.step(wr[j], poses[j], temperatures=temps).problem
        on = pr.weights > 0
        g, d = pr.effectiveness[:, on], pr.weights[on] / r_t[on]
        want = np.zeros(ACT.n_coils)
        want[on] = d * (g.T @ np.linalg.solve((g * d) @ g.T, wr[j]))
        np.testing.assert_allclose(out.currents[j], want, rtol=1e-9, atol=1e-12)
        assert out.status[j] == "optimal"


def test_plan_refuses_what_it_cannot_do() -> None:
    with pytest.raises(UnsupportedObjective, match="closed-form"):
        Plan(ACT.model, ACT.scheme(5), "closed-form", objective="peak")
    with pytest.raises(UnsupportedObjective, match="table"):
        _plan(objective="peak").table(_samples()[1])
    wr, poses = _samples()
    with pytest.raises(UnsupportedObjective, match="daqp"):
        _plan("daqp").step(wr[0], poses[0], objective="sparse")
    with pytest.raises(ProblemError, match=r"limits\.resistance"):
        Plan(ACT.model, ACT.scheme(5), "clarabel").step(wr[0], poses[0], objective="thermal")
    with pytest.raises(ProblemError, match="temperatures"):
        _plan().step(wr[0], poses[0], objective="thermal", temperatures=[20.0, 30.0])


@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
def test_plan_peak_with_slew_window_respects_it(backend: str) -> None:
    """With an amplifier and dt the slew window narrows each step's box: the peak answer
    stays inside the step's full problem (its box includes the window) and equals the
    generic allocate on it."""
    from allocator.limits import Amplifier

    amp = Amplifier(10.0, 12.0, P.resistance, P.inductance)
    plan = Plan(
        ACT.model, ACT.scheme(5), backend, amplifier=amp, dt=1.0 / P.sample_rate, objective="peak"
    )
    wr, poses = _samples(k=8)
    for w, p in zip(wr, poses, strict=True):
        res = plan.step(w, p)
        pr = res.problem
        assert res.status in ("optimal", "wrench_limited")
        assert np.all(res.currents >= pr.lower - 1e-6) and np.all(res.currents <= pr.upper + 1e-6)
        ref = allocate(pr, backend, objective="peak")
        np.testing.assert_allclose(res.currents, ref.currents, atol=1e-6)
