"""Answers independent of history: the persistent plan step equals the one-shot call.

A constrained :class:`allocator.Plan` carries its solver objects (DAQP workspaces,
OSQP's warm start) from sample to sample; the one-shot reference
(``tests/maglev_reference.py``) builds the sample's full problem without the engine and
a fresh :class:`allocator.Allocator` for it.
Given the same previous currents both must give the same answer, to 1e-6 A, on every
sample: here 20 random sequences of 300 samples under a 12 V supply with 30 N wrench
steps, so that the slew window makes many samples wrench-limited (exact priority, two
stages, where a stage-2 fallback that depends on the solver's state would show).
"""

from __future__ import annotations

import numpy as np
import pytest

import allocator
from allocator.limits import Amplifier
from plants.maglev.actuator import LinearMaglevActuator
from tests.maglev_reference import reference_commutate

ACT = LinearMaglevActuator()
P = ACT.params
PZ = 2e-3
AMP = Amplifier(P.peak_current, 12.0, P.resistance, P.inductance)
K = 300
BACKENDS = [b for b in ("daqp", "osqp", "clarabel") if b in allocator.available_backends()]


def _sequence(seed: int) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """A scheme, poses, 30 N wrench steps and velocities of one random sequence."""
    rng = np.random.default_rng(seed)
    n_active = int(rng.integers(5, 8))
    lo, hi = ACT.scheme(n_active).stroke
    speed = rng.uniform(-1.0, 1.0)
    x0 = rng.uniform(lo + 0.3 * (hi - lo), hi - 0.3 * (hi - lo))
    px = np.clip(x0 + speed * np.arange(K) / P.sample_rate, lo, hi)
    steps = rng.choice([-30.0, 0.0, 30.0], size=(K // 20, 2))
    base = np.cumsum(steps, axis=0).clip(-45.0, 45.0) + np.array([0.0, 24.5])
    fxz = np.repeat(base, 20, axis=0)[:K]
    wr = np.column_stack((fxz, rng.uniform(-0.2, 0.2, K)))
    vel = np.tile([speed, 0.0, 0.0], (K, 1))
    return n_active, px, wr, vel


@pytest.mark.parametrize("backend", BACKENDS)
def test_persistent_step_equals_one_shot(backend: str) -> None:
    limited = 0
    worst = 0.0
    for seed in range(20):
        n_active, px, wr, vel = _sequence(seed)
        plan = ACT.plan(n_active, backend, amplifier=AMP)
        prev = None
        for j in range(K):
            got = plan.step(wr[j], np.array([px[j], PZ, 0.0]), vel[j])
            ref = reference_commutate(
                ACT,
                wr[j],
                float(px[j]),
                PZ,
                n_active=n_active,
                backend=backend,
                amplifier=AMP,
                previous_currents=prev,
                velocity=vel[j],
            )
            assert got.status == ref.status, (seed, j, got.message, ref.message)
            assert got.ok, (seed, j, got.message)
            diff = float(np.max(np.abs(got.currents - ref.currents)))
            worst = max(worst, diff)
            assert diff <= 1e-6, (seed, j, diff, got.message, ref.message)
            limited += got.status == "wrench_limited"
            prev = got.currents
    # the sequences exercise the two-stage priority solve, not only the easy samples
    assert limited >= 100, limited
    assert worst <= 1e-6
