"""Closed-form maglev plans compute exactly the validated model and eq. 16.

Every entry point of the closed form (``plan.step``, ``plan.run``, ``plan.table``,
``act.commutate``, ``act.commutate_trajectory``) must equal eq. 16 computed without the code under test (``tests/maglev_reference.py``:
Γ written out from eqs. 3-5, the raised-cosine weights of eqs. 14-15 restated per coil,
the minimum-norm solve by LAPACK; no model, schedule, closed form or plan involved).
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator import OutOfStroke, ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from tests.maglev_reference import reference_eq16, reference_gamma, reference_weights

ACT = LinearMaglevActuator()
RNG = np.random.default_rng(7)


def _reference(
    act: LinearMaglevActuator, w: np.ndarray, px: float, pz: float, theta: float, n: int
) -> np.ndarray:
    gam = reference_gamma(act, float(px), float(pz), float(theta))
    return reference_eq16(gam, reference_weights(act, float(px), n), w)


@pytest.mark.parametrize("n", [5, 6, 7, 8, 9, 10])
@pytest.mark.parametrize("offsets", [False, True])
def test_sample_and_trajectory_equal_the_validated_path(n: int, offsets: bool) -> None:
    act = LinearMaglevActuator(coil_offsets=RNG.normal(0, 0.2e-3, 10)) if offsets else ACT
    plan = act.plan(n)
    lo, hi = act.scheme(n).stroke
    k = 60
    x = np.concatenate([RNG.uniform(lo, hi, k - 2), [lo, hi]])
    z = RNG.uniform(0.5e-3, 3e-3, k)
    th = RNG.uniform(-5e-3, 5e-3, k)
    w = RNG.normal(0, 10, (k, 3))
    poses = np.stack([x, z, th], axis=1)
    ref = np.array([_reference(act, w[j], x[j], z[j], th[j], n) for j in range(k)])
    step = np.array([plan.step(w[j], poses[j]).currents for j in range(k)])
    np.testing.assert_allclose(step, ref, rtol=1e-10, atol=1e-12)
    one = np.array(
        [act.commutate(w[j], x[j], z[j], theta=th[j], n_active=n).currents for j in range(k)]
    )
    np.testing.assert_allclose(one, ref, rtol=1e-10, atol=1e-12)
    path = plan.run(w, poses)
    np.testing.assert_allclose(path.currents, ref, rtol=1e-10, atol=1e-12)
    assert path.all_ok and (path.status == "optimal").all()
    assert np.abs(path.wrench_error).max() < 1e-9 * np.abs(w).max()
    assert (path.iterations == -1).all() and path.commanded is None and len(path) == k
    np.testing.assert_allclose(
        act.commutate_trajectory(w, x, z, theta=th, n_active=n), ref, rtol=1e-10, atol=1e-12
    )
    ref0 = np.array([_reference(act, w[j], x[j], z[j], 0.0, n) for j in range(k)])
    poses0 = np.stack([x, z, np.zeros(k)], axis=1)
    np.testing.assert_allclose(plan.run(w, poses0).currents, ref0, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(
        act.commutate_trajectory(w, x, z, n_active=n), ref0, rtol=1e-10, atol=1e-12
    )


def test_trajectory_spans_several_blocks() -> None:
    k = 10_001
    x = np.linspace(*ACT.scheme(5).stroke, k)
    w = np.tile([10.0, 10.0, 0.0], (k, 1))
    traj = ACT.commutate_trajectory(w, x, 2e-3)
    path = ACT.plan(5).run(w, np.stack([x, np.full(k, 2e-3), np.zeros(k)], axis=1))
    # the oracle is eq. 16 written out, on every sample (the blocks' edges included)
    ref = np.array([_reference(ACT, w[j], x[j], 2e-3, 0.0, 5) for j in range(k)])
    np.testing.assert_allclose(path.currents, ref, rtol=1e-10, atol=1e-12)
    # and the trajectory call is the same run
    np.testing.assert_array_equal(traj, path.currents)


@pytest.mark.parametrize("n", [5, 6, 7])
def test_commutation_table_is_periodic(n: int) -> None:
    """T(p) gives the currents at every alpha, and moves by one coil per pitch."""
    plan = ACT.plan(n)
    sch = ACT.scheme(n)
    r = sch.r_min + sch.pitch * np.arange(64) / 64  # one window of the repeating coordinate
    w = np.array([10.0, 10.0, 0.0])
    tables = {}
    for alpha in sch.alphas:
        px = r + alpha * sch.pitch
        poses = np.stack([px, np.full(64, 2e-3), np.zeros(64)], axis=1)
        t = plan.table(poses)
        assert t.shape == (64, ACT.n_coils, 3)
        tables[alpha] = t
        for j in (0, 17, 40):
            a, idx = sch.locate(px[j])
            assert a == alpha
            full = _reference(ACT, w, px[j], 2e-3, 0.0, n)
            np.testing.assert_allclose(t[j] @ w, full, atol=1e-12)
            off = np.setdiff1d(np.arange(ACT.n_coils), idx)
            assert (t[j][off] == 0.0).all()  # inactive coils: exactly 0
    # nominal coils: T(px + pitch) is T(px) shifted by one coil
    for alpha in sch.alphas[:-1]:
        np.testing.assert_allclose(
            tables[alpha + 1][:, 1:], tables[alpha][:, :-1], rtol=1e-9, atol=1e-12
        )
        assert (tables[alpha + 1][:, 0] == 0.0).all()


def test_table_of_calibrated_coils_reproduces_the_currents() -> None:
    """Off-nominal coil centres have no periodic table, but T(p) w is still eq. 16."""
    act = LinearMaglevActuator(coil_offsets=np.full(10, 1e-4))
    plan = act.plan(5)
    lo, hi = act.scheme(5).stroke
    x = np.linspace(lo, hi, 25)
    poses = np.stack([x, np.full(25, 2e-3), np.full(25, 1e-3)], axis=1)
    t = plan.table(poses)
    w = np.array([3.0, 20.0, -0.2])
    for j in range(25):
        np.testing.assert_allclose(t[j] @ w, _reference(act, w, x[j], 2e-3, 1e-3, 5), atol=1e-12)


def test_plan_errors() -> None:
    plan = ACT.plan(5)
    w = (10.0, 10.0, 0.0)
    good = plan.step(w, (0.0, 2e-3, 0.0)).currents
    with pytest.raises(OutOfStroke, match="5-coil stroke"):
        plan.step(w, (0.2, 2e-3, 0.0))
    with pytest.raises(ProblemError, match="wrench: NaN"):
        plan.step((np.nan, 0.0, 0.0), (0.0, 2e-3, 0.0))
    with pytest.raises(ProblemError, match=r"wrench: expected shape \(3,\)"):
        plan.step((1.0, 2.0), (0.0, 2e-3, 0.0))
    with pytest.raises(ProblemError, match="pz"):
        plan.step(w, (0.0, 0.0, 0.0))
    with pytest.raises(ProblemError, match="theta"):
        plan.step(w, (0.0, 2e-3, 0.3))
    with pytest.raises(ProblemError, match="pose: NaN"):
        plan.step(w, (np.nan, 2e-3, 0.0))
    with pytest.raises(ProblemError, match=r"pz\[1\]"):
        plan.run(np.ones((2, 3)), [[0.0, 1e-3, 0.0], [0.0, -1e-3, 0.0]])
    with pytest.raises(ProblemError, match="poses"):
        plan.table(np.zeros((2, 2)))
    with pytest.raises(ProblemError, match="poses"):
        plan.table(np.zeros((0, 3)))
    with pytest.raises(OutOfStroke, match=r"px\[1\]"):
        plan.table([[0.0, 2e-3, 0.0], [0.2, 2e-3, 0.0]])
    with pytest.raises(ProblemError, match=r"theta\[0\]"):
        plan.table([[0.0, 2e-3, 0.3], [0.0, 2e-3, 0.0]])
    prev = plan.previous  # the last good step: no failed step replaced it
    assert prev is not None
    np.testing.assert_array_equal(prev, good)
