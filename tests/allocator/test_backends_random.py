"""Property test: random bounded problems, DAQP and OSQP against the exact oracle."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from allocator import AllocationProblem, Allocator, Limits
from tests.constrained_problems import priority_oracle, wls_oracle

pytest.importorskip("daqp")
pytest.importorskip("osqp")

ALLOCATORS = {name: Allocator(name) for name in ("daqp", "osqp")}
WLS = {name: Allocator(name, mode="wls", gamma=1e6) for name in ("daqp", "osqp")}


@st.composite
def problems(draw: st.DrawFn) -> AllocationProblem:
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    m = draw(st.integers(1, 3))
    n = draw(st.integers(m + 1, 5))
    gam = rng.normal(size=(m, n))
    w = rng.normal(size=m) * draw(st.floats(0.1, 6.0))
    d = rng.uniform(0.05, 1.0, size=n)
    if draw(st.booleans()):
        d[rng.integers(n)] = 0.0
    lo = -rng.uniform(0.1, 1.5, size=n)
    hi = rng.uniform(0.1, 1.5, size=n)
    if draw(st.booleans()):
        hi[rng.integers(n)] = np.inf
    return AllocationProblem(gam, w, d, Limits(lo, hi))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems())
def test_random_priority_matches_oracle(problem: AllocationProblem) -> None:
    if not (problem.weights > 0).sum() >= problem.shape[0]:
        return  # fewer active coils than wrench components: rank-deficient, skip
    want = priority_oracle(problem)
    for name, al in ALLOCATORS.items():
        res = al.solve(problem)
        assert res.ok, (name, res.message)
        assert res.bound_violation <= 1e-6
        np.testing.assert_allclose(res.currents, want, atol=1e-6, rtol=0, err_msg=name)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems())
def test_random_wls_matches_oracle(problem: AllocationProblem) -> None:
    want = wls_oracle(problem, 1e6)
    for name, al in WLS.items():
        res = al.solve(problem)
        assert res.ok, (name, res.message)
        np.testing.assert_allclose(res.currents, want, atol=1e-6, rtol=0, err_msg=name)


def test_persistent_equals_fresh_on_a_random_sequence() -> None:
    """Warm start or reused state must never change the answer (random jumps)."""
    rng = np.random.default_rng(5)
    persistent = {n: Allocator(n) for n in ("daqp", "osqp")}
    for _ in range(150):
        m = int(rng.integers(1, 4))
        n = int(rng.integers(m + 1, 6))
        d = rng.uniform(0.05, 1.0, n)
        if rng.random() < 0.5:
            d[rng.integers(n)] = 0.0
        hi = rng.uniform(0.1, 1.5, n)
        if rng.random() < 0.5:
            hi[rng.integers(n)] = np.inf
        p = AllocationProblem(
            rng.normal(size=(m, n)),
            rng.normal(size=m) * rng.uniform(0.1, 6.0),
            d,
            Limits(-rng.uniform(0.1, 1.5, n), hi),
        )
        for name, al in persistent.items():
            a, b = al.solve(p), Allocator(name).solve(p)
            assert a.status == b.status, (name, a.message, b.message)
            np.testing.assert_allclose(a.currents, b.currents, atol=1e-6, rtol=0, err_msg=name)
