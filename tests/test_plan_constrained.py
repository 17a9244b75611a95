"""The constrained real-time commutator against the validated ``commutate``, step by step."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from allocator import Limits, OutOfStroke, ProblemError
from allocator.limits import Amplifier
from plants.maglev import realtime as maglev_realtime
from plants.maglev.actuator import LinearMaglevActuator

pytest.importorskip("daqp")

ACT = LinearMaglevActuator()
P = ACT.params
PZ = 2e-3


def _amp(volt: float = 12.0, peak: float = 10.0) -> Amplifier:
    return Amplifier(peak, volt, P.resistance, P.inductance)


def _trajectory(n_active: int, k: int, speed: float) -> tuple[np.ndarray, ...]:
    """Poses crossing two switches, a force step and a torque demand."""
    sch = ACT.scheme(n_active)
    x0 = sch.alpha_start(sch.alphas[1]) - 0.3 * sch.pitch
    px = np.linspace(x0, x0 + 1.6 * sch.pitch, k)
    wr = np.tile([25.0, 24.5, 0.1], (k, 1))
    wr[k // 2 :, 0] = -25.0
    vel = np.tile([speed, 0.0, 0.0], (k, 1))
    return px, wr, vel


def _same(got: object, ref: object, j: int, tol: float = 1e-9) -> None:
    assert got.status == ref.status, j  # type: ignore[attr-defined]
    np.testing.assert_allclose(got.currents, ref.currents, atol=tol, rtol=0)  # type: ignore[attr-defined]
    gp, rp = got.problem, ref.problem  # type: ignore[attr-defined]
    np.testing.assert_allclose(gp.effectiveness, rp.effectiveness, atol=1e-12, rtol=1e-12)
    np.testing.assert_array_equal(gp.weights, rp.weights)
    # the two chains carry their own previous currents (equal to tol): so do the windows
    np.testing.assert_allclose(gp.lower, rp.lower, atol=tol, rtol=0)
    np.testing.assert_allclose(gp.upper, rp.upper, atol=tol, rtol=0)
    np.testing.assert_array_equal(gp.priority_weights, rp.priority_weights)
    assert (gp.limits is None) == (rp.limits is None)
    for key in ("slew_overrides", "forced_coils"):
        assert got.extras.get(key) == ref.extras.get(key), (j, key)  # type: ignore[attr-defined]


def _reference(n_active: int, wr, px, vel, start, amp, **kw):  # type: ignore[no-untyped-def]
    prev = start
    out = []
    for j in range(len(px)):
        ref = ACT.commutate(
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


def _one(w: list[float], x: float, amp: Amplifier, prev: np.ndarray) -> object:
    """``commutate`` of one sample after ``prev`` (5 coils, DAQP): the reference."""
    return ACT.commutate(
        w, x, PZ, n_active=5, backend="daqp", amplifier=amp, previous_currents=prev
    )


class _Counting:
    """Counts the steps that took the general path."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.calls = 0
        orig = maglev_realtime.ConstrainedCommutator._step_general

        def counted(com, *args):  # type: ignore[no-untyped-def]
            self.calls += 1
            return orig(com, *args)

        monkeypatch.setattr(maglev_realtime.ConstrainedCommutator, "_step_general", counted)


@pytest.mark.parametrize(("n_active", "speed"), [(5, 1.0), (6, 0.5), (7, 0.0)])
def test_steps_equal_commutate(
    n_active: int, speed: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    count = _Counting(monkeypatch)
    amp = _amp()
    px, wr, vel = _trajectory(n_active, 90, speed)
    start = ACT.commutate([0.0, 24.5, 0.0], px[0], PZ, n_active=n_active).currents
    refs = _reference(n_active, wr, px, vel, start, amp)
    com = ACT.constrained_commutator(n_active, "daqp", amplifier=amp, initial_currents=start)
    for j in range(len(px)):
        _same(com.step(wr[j], px[j], PZ, 0.0, vel[j]), refs[j], j)
    assert count.calls == 0  # every step on the active coils only
    statuses = {r.status for r in refs}
    assert "wrench_limited" in statuses and "optimal" in statuses
    # the batched path: the same results
    path = ACT.commutate_path(
        wr,
        px,
        PZ,
        n_active=n_active,
        backend="daqp",
        amplifier=amp,
        velocity=vel,
        initial_currents=start,
    )
    for j, (got, ref) in enumerate(zip(path, refs, strict=True)):
        _same(got, ref, j)


def test_fast_back_emf_takes_the_general_path(monkeypatch: pytest.MonkeyPatch) -> None:
    # at 3 m/s the back-EMF bound of the coils outside the window exceeds the 12 V
    # supply: those steps go through commutate (and still agree with it)
    count = _Counting(monkeypatch)
    amp = _amp()
    px, wr, vel = _trajectory(5, 30, 3.0)
    refs = _reference(5, wr, px, vel, None, amp)
    com = ACT.constrained_commutator(5, "daqp", amplifier=amp)
    for j in range(len(px)):
        _same(com.step(wr[j], px[j], PZ, velocity=vel[j]), refs[j], j)
    assert count.calls == len(px) - 1  # the first step has no previous currents


def test_a_coil_that_cannot_reach_zero_is_forced(monkeypatch: pytest.MonkeyPatch) -> None:
    count = _Counting(monkeypatch)
    amp = _amp(volt=2.0)
    sch = ACT.scheme(5)
    x = sch.alpha_start(sch.alphas[2]) + 0.2 * sch.pitch
    d = sch.full_weights(x)
    outside = int(np.flatnonzero(d == 0.0)[-1])
    start = np.zeros(ACT.n_coils)
    start[outside] = 3.0  # 2 V cannot bring 3 A to 0 in one sample
    com = ACT.constrained_commutator(5, "daqp", amplifier=amp, initial_currents=start)
    got = com.step([10.0, 24.5, 0.0], x, PZ)
    ref = _one([10.0, 24.5, 0.0], x, amp, start)
    _same(got, ref, 0)
    assert got.extras["forced_coils"] == [outside] and got.currents[outside] > 0.0
    assert count.calls == 1
    # the next step starts from currents outside the window: checked, not assumed
    nxt = com.step([10.0, 24.5, 0.0], x, PZ)
    ref2 = _one([10.0, 24.5, 0.0], x, amp, ref.currents)
    _same(nxt, ref2, 1)


def test_slew_overrides_on_the_active_coils(monkeypatch: pytest.MonkeyPatch) -> None:
    count = _Counting(monkeypatch)
    amp = _amp(volt=1.0, peak=2.0)
    sch = ACT.scheme(5)
    x = sch.alpha_start(sch.alphas[2]) + 0.03 * sch.pitch  # first coil's weight ≈ 0.998
    d = sch.full_weights(x)
    on = np.flatnonzero(d > 0.0)
    start = np.zeros(ACT.n_coils)
    start[on] = 1.9
    # the last coil fades (d ≈ 0.002, box ±0.004 A): 1 V cannot take 1.9 A there
    com = ACT.constrained_commutator(5, "daqp", amplifier=amp, initial_currents=start)
    got = com.step([10.0, 24.5, 0.0], x, PZ)
    ref = _one([10.0, 24.5, 0.0], x, amp, start)
    _same(got, ref, 0)
    assert got.extras["slew_overrides"] == [int(on[-1])]
    assert "slew window overrides" in got.message
    assert count.calls == 0


def test_box_without_zero_and_power_limit_take_the_general_path() -> None:
    lo = np.full(ACT.n_coils, -5.0)
    lo[0] = 0.1  # coil 0 must carry current: coils outside the window matter
    com = ACT.constrained_commutator(5, "daqp", limits=Limits(lo, 5.0))
    assert com._general
    x = 0.0
    with pytest.raises(ProblemError, match="coil 0"):
        com.step([10.0, 24.5, 0.0], x, PZ)  # commutate's own check, unchanged
    if pytest.importorskip("clarabel"):
        lim = Limits(-10.0, 10.0, resistance=P.resistance, max_power=50.0)
        com = ACT.constrained_commutator(5, "clarabel", limits=lim, amplifier=_amp())
        got = com.step([10.0, 24.5, 0.0], x, PZ)
        ref = ACT.commutate(
            [10.0, 24.5, 0.0],
            x,
            PZ,
            n_active=5,
            backend="clarabel",
            limits=lim,
            amplifier=_amp(),
        )
        np.testing.assert_allclose(got.currents, ref.currents, atol=1e-8)


def test_deferred_problem_pickles_and_copies() -> None:
    com = ACT.constrained_commutator(5, "daqp", amplifier=_amp())
    res = com.step([10.0, 24.5, 0.0], 0.01, PZ)
    twin = copy.copy(res)
    back = pickle.loads(pickle.dumps(com.step([10.0, 24.5, 0.0], 0.011, PZ)))
    assert back.problem.weights.shape == (ACT.n_coils,)
    np.testing.assert_array_equal(twin.problem.lower, res.problem.lower)
    assert res.relative_wrench_error < 1e-9 and res.bound_violation == 0.0


def test_bad_input_is_rejected() -> None:
    com = ACT.constrained_commutator(5, "daqp", amplifier=_amp())
    with pytest.raises(ProblemError, match="wrench"):
        com.step([np.nan, 1.0, 0.0], 0.0, PZ)
    with pytest.raises(ProblemError, match="wrench"):
        com.step([1.0, 0.0], 0.0, PZ)
    with pytest.raises(ProblemError, match="velocity"):
        com.step([1.0, 1.0, 0.0], 0.0, PZ, velocity=[np.inf, 0.0, 0.0])
    with pytest.raises(OutOfStroke, match="px"):
        com.step([1.0, 1.0, 0.0], 1.0, PZ)
    with pytest.raises(ProblemError, match="pz"):
        com.step([1.0, 1.0, 0.0], 0.0, -1e-3)
    with pytest.raises(ProblemError, match="initial_currents"):
        com.reset(np.ones(3))
    with pytest.raises(ProblemError, match="dt"):
        ACT.constrained_commutator(5, "daqp", amplifier=_amp(), dt=0.0)
    assert com.previous is None  # nothing was stored by the failed steps


def test_reset_drops_the_slew_window() -> None:
    amp = _amp(volt=1.0)
    com = ACT.constrained_commutator(5, "daqp", amplifier=amp)
    com.step([0.0, 24.5, 0.0], 0.0, PZ)
    slow = com.step([40.0, 24.5, 0.0], 0.0, PZ)  # 1 V: the slew window binds
    assert slow.status == "wrench_limited"
    com.reset()
    free = com.step([40.0, 24.5, 0.0], 0.0, PZ)
    assert free.status == "optimal"


def test_previous_is_owned_by_the_commutator() -> None:
    amp = _amp()
    com = ACT.constrained_commutator(5, "daqp", amplifier=amp)
    res = com.step([10.0, 24.5, 0.0], 0.0, PZ)
    res.currents[:] = 99.0  # the caller's copy
    assert com.previous is not None and np.abs(com.previous).max() < 5.0
    with pytest.raises(AttributeError):
        com.previous = np.zeros(ACT.n_coils)  # type: ignore[misc]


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
def test_random_trajectories_equal_commutate(
    n_active: int, start: float, speed: float, volt: float, peak: float, fx: float, seed: int
) -> None:
    """Random schemes, speeds, supplies, peaks and demands: every step as commutate."""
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
    refs = _reference(n_active, wr, px, vel, init, amp)
    com = ACT.constrained_commutator(n_active, "daqp", amplifier=amp, initial_currents=init)
    for j in range(k):
        # a wrench-limited step is a two-stage solve, exact to about 1e-8 A (DAQP's
        # proximal iterations): the two chains may differ by that much
        _same(com.step(wr[j], px[j], PZ, 0.0, vel[j]), refs[j], j, tol=1e-7)
