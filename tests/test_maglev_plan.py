"""The fast paths compute exactly the validated model and eq. 16."""

from __future__ import annotations

import numpy as np
import pytest

from allocator import OutOfStroke, ProblemError
from plants.maglev.actuator import LinearMaglevActuator

ACT = LinearMaglevActuator()
RNG = np.random.default_rng(7)


def _reference(act, w, px, pz, theta, n):
    return act.commutate(w, px, pz, theta=theta, n_active=n).currents


@pytest.mark.parametrize("n", [5, 6, 7, 8, 9, 10])
@pytest.mark.parametrize("offsets", [False, True])
def test_sample_and_trajectory_equal_the_validated_path(n, offsets):
    act = LinearMaglevActuator(coil_offsets=RNG.normal(0, 0.2e-3, 10)) if offsets else ACT
    com = act.commutator(n)
    lo, hi = act.scheme(n).stroke
    k = 60
    x = np.concatenate([RNG.uniform(lo, hi, k - 2), [lo, hi]])
    z = RNG.uniform(0.5e-3, 3e-3, k)
    th = RNG.uniform(-5e-3, 5e-3, k)
    w = RNG.normal(0, 10, (k, 3))
    ref = np.array([_reference(act, w[j], x[j], z[j], th[j], n) for j in range(k)])
    fast = np.array([com.currents(w[j], x[j], z[j], th[j]) for j in range(k)])
    np.testing.assert_allclose(fast, ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(com.trajectory(w, x, z, th), ref, rtol=1e-10, atol=1e-12)
    ref0 = np.array([_reference(act, w[j], x[j], z[j], 0.0, n) for j in range(k)])
    np.testing.assert_allclose(com.trajectory(w, x, z), ref0, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(
        act.commutate_trajectory(w, x, z, n_active=n), ref0, rtol=1e-10, atol=1e-12
    )


def test_trajectory_spans_several_blocks():
    k = 10_001
    x = np.linspace(*ACT.scheme(5).stroke, k)
    w = np.tile([10.0, 10.0, 0.0], (k, 1))
    traj = ACT.commutate_trajectory(w, x, 2e-3)
    for j in (0, 4095, 4096, 8191, 8192, k - 1):
        np.testing.assert_allclose(traj[j], _reference(ACT, w[j], x[j], 2e-3, 0.0, 5), atol=1e-12)


@pytest.mark.parametrize("n", [5, 6, 7])
def test_commutation_table_is_periodic(n):
    """T(r) tabulated over one window gives the currents at every alpha."""
    com = ACT.commutator(n)
    sch = ACT.scheme(n)
    r, t = com.table(2e-3, samples=64)
    assert t.shape == (64, n, 3)
    w = np.array([10.0, 10.0, 0.0])
    for alpha in sch.alphas:
        for j in (0, 17, 40):
            px = r[j] + alpha * sch.pitch
            a, idx = sch.locate(px)
            assert a == alpha
            full = _reference(ACT, w, px, 2e-3, 0.0, n)
            np.testing.assert_allclose(t[j] @ w, full[list(idx)], atol=1e-12)


def test_fast_path_errors():
    com = ACT.commutator(5)
    w = (10.0, 10.0, 0.0)
    with pytest.raises(OutOfStroke, match="5-coil stroke"):
        com.currents(w, 0.2, 2e-3)
    with pytest.raises(ProblemError, match="wrench: must be finite"):
        com.currents((np.nan, 0.0, 0.0), 0.0, 2e-3)
    with pytest.raises(ProblemError, match="wrench: expected 3 numbers"):
        com.currents((1.0, 2.0), 0.0, 2e-3)
    with pytest.raises(ProblemError, match="pz"):
        com.currents(w, 0.0, 0.0)
    with pytest.raises(ProblemError, match="theta"):
        com.currents(w, 0.0, 2e-3, 0.3)
    with pytest.raises(OutOfStroke):
        com.currents(w, np.nan, 2e-3)
    with pytest.raises(ProblemError, match=r"pz\[1\]"):
        com.trajectory(np.ones((2, 3)), [0.0, 0.0], [1e-3, -1e-3])
    with pytest.raises(ProblemError, match="samples"):
        com.table(2e-3, samples=1)
    with pytest.raises(ProblemError, match="periodicity"):
        LinearMaglevActuator(coil_offsets=np.full(10, 1e-4)).commutator(5).table(2e-3)
