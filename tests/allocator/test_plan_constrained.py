"""Constrained maglev plans, step by step, against the validated generic allocator.

A plan with an amplifier carries the previous currents from step to step (the slew
window). Each step must equal the full problem built and solved without the engine
(``tests/maglev_reference.py``: Γ, weights, d-scaled peak box, slew window and back-EMF
from the public pieces, a fresh :class:`allocator.Allocator`), given the same previous
currents; ``plan.run`` must equal the steps.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from allocator import (
    AllocationResult,
    Allocator,
    Limits,
    OutOfStroke,
    PathResult,
    ProblemError,
)
from allocator.limits import Amplifier
from plants.maglev.actuator import LinearMaglevActuator
from tests.maglev_reference import reference_commutate, reference_problem
from tests.reference import reference

pytest.importorskip("daqp")

ACT = LinearMaglevActuator()
P = ACT.params
PZ = 2e-3


def _amp(volt: float = 12.0, peak: float = 10.0) -> Amplifier:
    return Amplifier(peak, volt, P.resistance, P.inductance)


def _pose(x: float) -> np.ndarray:
    return np.array([x, PZ, 0.0])


def _poses(px: np.ndarray) -> np.ndarray:
    return np.stack([px, np.full(px.size, PZ), np.zeros(px.size)], axis=1)


def _trajectory(n_active: int, k: int, speed: float) -> tuple[np.ndarray, ...]:
    """Poses crossing two switches, a force step and a torque demand."""
    sch = ACT.scheme(n_active)
    x0 = sch.alpha_start(sch.alphas[1]) - 0.3 * sch.pitch
    px = np.linspace(x0, x0 + 1.6 * sch.pitch, k)
    wr = np.tile([25.0, 24.5, 0.1], (k, 1))
    wr[k // 2 :, 0] = -25.0
    vel = np.tile([speed, 0.0, 0.0], (k, 1))
    return px, wr, vel


def _same(got: AllocationResult, ref: AllocationResult, j: int, tol: float = 1e-9) -> None:
    assert got.status == ref.status, (j, got.message, ref.message)
    np.testing.assert_allclose(got.currents, ref.currents, atol=tol, rtol=0)
    gp, rp = got.problem, ref.problem
    np.testing.assert_allclose(gp.effectiveness, rp.effectiveness, atol=1e-12, rtol=1e-12)
    # the reference's weights are eqs. 14-15 restated per coil: equal to round-off
    np.testing.assert_allclose(gp.weights, rp.weights, atol=1e-15, rtol=1e-14)
    # the two chains carry their own previous currents (equal to tol): so do the windows
    np.testing.assert_allclose(gp.lower, rp.lower, atol=tol, rtol=0)
    np.testing.assert_allclose(gp.upper, rp.upper, atol=tol, rtol=0)
    np.testing.assert_array_equal(gp.priority_weights, rp.priority_weights)
    assert (gp.limits is None) == (rp.limits is None)
    for key in ("slew_overrides", "forced_coils"):
        assert got.extras.get(key) == ref.extras.get(key), (j, key)


def _reference(n_active: int, wr, px, vel, start, amp, **kw):  # type: ignore[no-untyped-def]
    prev = start
    out = []
    for j in range(len(px)):
        ref = reference_commutate(
            ACT,
            wr[j],
            float(px[j]),
            PZ,
            n_active=n_active,
            backend="daqp",
            amplifier=amp,
            previous_currents=prev,
            velocity=vel[j],
            **kw,
        )
        out.append(ref)
        prev = ref.currents
    return out


def _one(w: list[float], x: float, amp: Amplifier, prev: np.ndarray) -> AllocationResult:
    """The reference of one sample after ``prev`` (5 coils, DAQP)."""
    return reference_commutate(
        ACT, w, x, PZ, n_active=5, backend="daqp", amplifier=amp, previous_currents=prev
    )


def _same_path(path: PathResult, refs: list[AllocationResult], tol: float = 1e-9) -> None:
    assert len(path) == len(refs)
    for j, ref in enumerate(refs):
        assert path.status[j] == ref.status, j
        np.testing.assert_allclose(path.currents[j], ref.currents, atol=tol, rtol=0)
        np.testing.assert_allclose(path.wrench_error[j], ref.wrench_error, atol=100 * tol)
        assert path.ok[j] == ref.ok
        assert path.iterations[j] >= 0  # DAQP counts its iterations
        assert ("slew window overrides" in path.messages[j]) == (
            "slew window overrides" in ref.message
        )


@pytest.mark.parametrize(("n_active", "speed"), [(5, 1.0), (6, 0.5), (7, 0.0)])
def test_steps_equal_the_reference(n_active: int, speed: float) -> None:
    amp = _amp()
    px, wr, vel = _trajectory(n_active, 90, speed)
    start = ACT.commutate([0.0, 24.5, 0.0], px[0], PZ, n_active=n_active).currents
    refs = _reference(n_active, wr, px, vel, start, amp)
    plan = ACT.plan(n_active, "daqp", amplifier=amp)
    plan.reset(start)
    for j in range(len(px)):
        _same(plan.step(wr[j], _pose(px[j]), vel[j]), refs[j], j)
    statuses = {r.status for r in refs}
    assert "wrench_limited" in statuses and "optimal" in statuses
    # the stateless face: the same problems with the previous currents passed in
    prev = start
    for j in range(len(px)):
        one = ACT.commutate(
            wr[j],
            float(px[j]),
            PZ,
            n_active=n_active,
            backend="daqp",
            amplifier=amp,
            previous_currents=prev,
            velocity=vel[j],
        )
        _same(one, refs[j], j)
        prev = one.currents
    # the batched path: the same results, from the plan's previous currents
    plan.reset(start)
    path = plan.run(wr, _poses(px), vel)
    _same_path(path, refs)
    np.testing.assert_array_equal(plan.previous, path.currents[-1])
    assert path.commanded is None and path.all_ok


def test_fast_back_emf_equals_the_reference() -> None:
    # at 3 m/s the back-EMF bound of the coils outside the window exceeds the 12 V
    # supply: every coil's back-EMF enters the window (and still agrees)
    amp = _amp()
    px, wr, vel = _trajectory(5, 30, 3.0)
    refs = _reference(5, wr, px, vel, None, amp)
    plan = ACT.plan(5, "daqp", amplifier=amp)
    for j in range(len(px)):
        _same(plan.step(wr[j], _pose(px[j]), velocity=vel[j]), refs[j], j)
    plan.reset()
    _same_path(plan.run(wr, _poses(px), vel), refs)


def test_a_coil_that_cannot_reach_zero_is_forced() -> None:
    amp = _amp(volt=2.0)
    sch = ACT.scheme(5)
    x = sch.alpha_start(sch.alphas[2]) + 0.2 * sch.pitch
    d = sch.full_weights(x)
    outside = int(np.flatnonzero(d == 0.0)[-1])
    start = np.zeros(ACT.n_coils)
    start[outside] = 3.0  # 2 V cannot bring 3 A to 0 in one sample
    plan = ACT.plan(5, "daqp", amplifier=amp)
    plan.reset(start)
    got = plan.step([10.0, 24.5, 0.0], _pose(x))
    ref = _one([10.0, 24.5, 0.0], x, amp, start)
    _same(got, ref, 0)
    assert got.extras["forced_coils"] == [outside] and got.currents[outside] > 0.0
    # the next step starts from currents outside the window: checked, not assumed
    nxt = plan.step([10.0, 24.5, 0.0], _pose(x))
    ref2 = _one([10.0, 24.5, 0.0], x, amp, ref.currents)
    _same(nxt, ref2, 1)


def test_slew_overrides_on_the_active_coils() -> None:
    amp = _amp(volt=1.0, peak=2.0)
    sch = ACT.scheme(5)
    x = sch.alpha_start(sch.alphas[2]) + 0.03 * sch.pitch  # first coil's weight ≈ 0.998
    d = sch.full_weights(x)
    on = np.flatnonzero(d > 0.0)
    start = np.zeros(ACT.n_coils)
    start[on] = 1.9
    # the last coil fades (d ≈ 0.002, box ±0.004 A): 1 V cannot take 1.9 A there
    plan = ACT.plan(5, "daqp", amplifier=amp)
    plan.reset(start)
    got = plan.step([10.0, 24.5, 0.0], _pose(x))
    ref = _one([10.0, 24.5, 0.0], x, amp, start)
    _same(got, ref, 0)
    assert got.extras["slew_overrides"] == [int(on[-1])]
    assert "slew window overrides" in got.message


def test_box_without_zero_is_refused_and_power_limit_equals_the_reference() -> None:
    lo = np.full(ACT.n_coils, -5.0)
    lo[0] = 0.1  # coil 0 must carry current, but it is outside the window at x = 0
    with pytest.raises(ProblemError, match="coil 0"):
        ACT.plan(5, "daqp", limits=Limits(lo, 5.0))
    with pytest.raises(ProblemError, match="coil 0"):
        ACT.commutate([10.0, 24.5, 0.0], 0.0, PZ, backend="daqp", limits=Limits(lo, 5.0))
    pytest.importorskip("clarabel")
    x = 0.0
    lim = Limits(-10.0, 10.0, resistance=P.resistance, max_power=50.0)
    plan = ACT.plan(5, "clarabel", limits=lim, amplifier=_amp())
    got = plan.step([10.0, 24.5, 0.0], _pose(x))
    ref = reference_commutate(
        ACT, [10.0, 24.5, 0.0], x, PZ, n_active=5, backend="clarabel", limits=lim, amplifier=_amp()
    )
    assert got.status == ref.status
    np.testing.assert_allclose(got.currents, ref.currents, atol=1e-8)
    assert got.problem.limits is not None and got.problem.limits.max_power == 50.0


def test_deferred_problem_pickles_and_copies() -> None:
    plan = ACT.plan(5, "daqp", amplifier=_amp())
    res = plan.step([10.0, 24.5, 0.0], _pose(0.01))
    twin = copy.copy(res)
    back = pickle.loads(pickle.dumps(plan.step([10.0, 24.5, 0.0], _pose(0.011))))
    assert back.problem.weights.shape == (ACT.n_coils,)
    np.testing.assert_array_equal(twin.problem.lower, res.problem.lower)
    assert res.relative_wrench_error < 1e-9 and res.bound_violation == 0.0


def test_bad_input_is_rejected() -> None:
    plan = ACT.plan(5, "daqp", amplifier=_amp())
    with pytest.raises(ProblemError, match="wrench"):
        plan.step([np.nan, 1.0, 0.0], _pose(0.0))
    with pytest.raises(ProblemError, match="wrench"):
        plan.step([1.0, 0.0], _pose(0.0))
    with pytest.raises(ProblemError, match="velocity"):
        plan.step([1.0, 1.0, 0.0], _pose(0.0), velocity=[np.inf, 0.0, 0.0])
    with pytest.raises(OutOfStroke, match="px"):
        plan.step([1.0, 1.0, 0.0], _pose(1.0))
    with pytest.raises(ProblemError, match="pz"):
        plan.step([1.0, 1.0, 0.0], np.array([0.0, -1e-3, 0.0]))
    with pytest.raises(ProblemError, match="currents"):
        plan.reset(np.ones(3))
    with pytest.raises(ProblemError, match="dt"):
        ACT.plan(5, "daqp", amplifier=_amp(), dt=0.0)
    with pytest.raises(ProblemError, match="dt"):
        ACT.plan(5, "daqp", dt=1e-4)  # a slew window needs an amplifier
    assert plan.previous is None  # nothing was stored by the failed steps


def test_reset_drops_the_slew_window() -> None:
    amp = _amp(volt=1.0)
    plan = ACT.plan(5, "daqp", amplifier=amp)
    plan.step([0.0, 24.5, 0.0], _pose(0.0))
    slow = plan.step([40.0, 24.5, 0.0], _pose(0.0))  # 1 V: the slew window binds
    assert slow.status == "wrench_limited"
    plan.reset()
    free = plan.step([40.0, 24.5, 0.0], _pose(0.0))
    assert free.status == "optimal"


def test_previous_is_owned_by_the_plan() -> None:
    amp = _amp()
    plan = ACT.plan(5, "daqp", amplifier=amp)
    res = plan.step([10.0, 24.5, 0.0], _pose(0.0))
    res.currents[:] = 99.0  # the caller's copy
    prev = plan.previous
    assert prev is not None and np.abs(prev).max() < 5.0
    prev[:] = -99.0  # a copy too
    assert np.abs(plan.previous).max() < 5.0  # type: ignore[arg-type]
    with pytest.raises(AttributeError):
        plan.previous = np.zeros(ACT.n_coils)  # type: ignore[misc]


@settings(max_examples=40, deadline=None)
@given(
    n_active=st.integers(5, 8),
    start=st.floats(0.0, 1.0),
    speed=st.floats(-2.5, 2.5),
    volt=st.floats(1.0, 40.0),
    peak=st.floats(0.5, 5.0),
    fx=st.floats(-40.0, 40.0),
    seed=st.integers(0, 2**16),
)
def test_random_trajectories_equal_the_reference(
    n_active: int, start: float, speed: float, volt: float, peak: float, fx: float, seed: int
) -> None:
    """Random schemes, speeds, supplies, peaks and demands: every step solves the
    engine-free problem of its previous currents, as a fresh generic allocator does.

    The answer is compared on the plan's own problem (its Γ agrees with
    ``act.effectiveness`` to 1e-12, checked): near-degenerate stage-2 problems with
    forced coils answer differently for Γ that differ in the last bits (see
    :func:`test_stage_2_with_forced_coils_is_certified`)."""
    rng = np.random.default_rng(seed)
    amp = _amp(volt=volt, peak=peak)
    sch = ACT.scheme(n_active)
    lo, hi = sch.stroke
    x0 = lo + start * (hi - lo) * 0.8
    k = 12
    px = np.clip(x0 + np.arange(k) * speed / P.sample_rate * 20.0, lo, hi)
    wr = np.column_stack((np.full(k, fx), rng.uniform(0.0, 40.0, k), rng.uniform(-0.3, 0.3, k)))
    vel = np.tile([speed, rng.uniform(-0.1, 0.1), rng.uniform(-0.5, 0.5)], (k, 1))
    init = rng.uniform(-peak, peak, ACT.n_coils)  # currents anywhere, also outside
    plan = ACT.plan(n_active, "daqp", amplifier=amp)
    plan.reset(init)
    prev = init
    steps = []
    for j in range(k):
        got = plan.step(wr[j], _pose(px[j]), vel[j])
        want, overrides, forced = reference_problem(
            ACT,
            wr[j],
            float(px[j]),
            PZ,
            n_active=n_active,
            amplifier=amp,
            previous_currents=prev,
            velocity=vel[j],
        )
        gp = got.problem
        np.testing.assert_allclose(gp.effectiveness, want.effectiveness, atol=1e-12, rtol=1e-12)
        np.testing.assert_allclose(gp.weights, want.weights, atol=1e-15, rtol=1e-14)
        np.testing.assert_allclose(gp.lower, want.lower, atol=1e-12, rtol=0)
        np.testing.assert_allclose(gp.upper, want.upper, atol=1e-12, rtol=0)
        np.testing.assert_array_equal(gp.priority_weights, want.priority_weights)
        assert got.extras.get("slew_overrides", []) == overrides, j
        assert got.extras.get("forced_coils", []) == forced, j
        # a wrench-limited step is a two-stage solve, exact to about 1e-8 A (DAQP's
        # proximal iterations): a fresh allocator may differ by that much
        one = Allocator("daqp").solve(gp)
        assert got.status == one.status, (j, got.message, one.message)
        np.testing.assert_allclose(got.currents, one.currents, atol=1e-7, rtol=0)
        steps.append(got)
        prev = got.currents
    # run: exactly these steps, on a fresh plan of the same options
    again = ACT.plan(n_active, "daqp", amplifier=amp)
    again.reset(init)
    path = again.run(wr, _poses(px), vel)
    for j, got in enumerate(steps):
        assert path.status[j] == got.status
        np.testing.assert_allclose(path.currents[j], got.currents, atol=1e-12, rtol=0)


#: A sample found by the random test: 1 V, 1 A, 6 coils at the stroke's start, with
#: previous currents that leave four coils forced (weight floor 1e-6) by the window.
FORCED_INIT = [
    0.994419871578422,
    0.9616706775524602,
    0.3710839689613894,
    0.3009185525356326,
    0.37689346114188016,
    -0.22215715204179243,
    -0.7298069899551776,
    0.4429766803881634,
    0.050708644951451776,
    -0.3795162488820887,
]
FORCED_W = [0.0, 25.478467492858172, 0.21444256595254158]
FORCED_NU = [0.0, 0.023077022296250777, -0.11632244573811656]


def test_stage_2_with_forced_coils_is_certified() -> None:
    """The wrench-limited answer of a step with forced coils is the certified priority
    point of the step's own problem (``tests/reference.py``: BVLS + active-set
    enumeration, both stages' KKT conditions checked)."""
    amp = _amp(volt=1.0, peak=1.0)
    plan = ACT.plan(6, "daqp", amplifier=amp)
    plan.reset(FORCED_INIT)
    got = plan.step(FORCED_W, _pose(ACT.scheme(6).stroke[0]), FORCED_NU)
    assert got.status == "wrench_limited"
    assert got.extras["forced_coils"] == [5, 6, 7, 9]
    want = reference(got.problem)
    np.testing.assert_allclose(got.currents, want, atol=1e-6, rtol=0)
