"""The closed form (eq. 16) is the optimum: KKT, the null-space method, batching."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import allocator
from allocator import AllocationProblem, allocate, allocate_batch
from tests.problems import reference_problems

REFS = reference_problems()


@pytest.mark.parametrize("ref", REFS, ids=[r.name for r in REFS])
def test_matches_kkt_reference(ref):
    res = allocate(ref.problem)
    assert res.status == "optimal"
    assert res.backend == "closed-form"
    np.testing.assert_allclose(res.currents, ref.expected, atol=1e-9, rtol=1e-9)
    assert np.all(res.currents[ref.problem.weights == 0] == 0.0)


@pytest.mark.parametrize("ref", REFS, ids=[r.name for r in REFS])
def test_matches_null_space_solution(ref):
    """Eq. 16 against the null-space method, a third computation (neither eq. 16 nor the
    KKT matrix behind ``ref.expected``): i = i_p + Z z with i_p = Γ⁺w, Z an orthonormal
    basis of null(Γ) (scipy.linalg.null_space) and Zᵀ D⁻¹ Z z = −Zᵀ D⁻¹ i_p, the
    stationarity of Σ i²/d along every feasible direction; both conditions are checked."""
    p = ref.problem
    on = p.weights > 0
    g = p.effectiveness[:, on]
    dinv = 1.0 / p.weights[on]
    ip = np.linalg.lstsq(g, p.wrench, rcond=None)[0]
    z = scipy.linalg.null_space(g)
    u = ip
    if z.shape[1]:
        u = ip + z @ np.linalg.solve(z.T @ (dinv[:, None] * z), -z.T @ (dinv * ip))
    scale = max(float(np.abs(p.wrench).max()), float((np.abs(g) @ np.abs(u)).max()))
    assert np.abs(g @ u - p.wrench).max() <= 1e-12 * scale  # Γi = w
    assert np.abs(z.T @ (dinv * u)).max() <= 1e-12 * np.abs(dinv * u).max()  # stationary
    res = allocate(p)
    assert res.status == "optimal"
    np.testing.assert_allclose(res.currents[on], u, atol=1e-9, rtol=1e-9)
    assert np.all(res.currents[~on] == 0.0)


def _well_posed(gam, d):
    m = gam.shape[0]
    gram = (gam * d) @ gam.T
    return np.linalg.cond(gram) < 1e8 and np.linalg.matrix_rank(gam[:, d > 0]) == m


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 3).flatmap(
        lambda m: st.tuples(
            arrays(np.float64, (m, m + 3), elements=st.floats(-10, 10)),
            arrays(np.float64, (m,), elements=st.floats(-100, 100)),
            arrays(np.float64, (m + 3,), elements=st.floats(0.01, 1.0)),
        )
    )
)
def test_kkt_conditions_random(data):
    gam, w, d = data
    if not _well_posed(gam, d):
        return
    res = allocate(AllocationProblem(gam, w, d))
    i = res.currents
    # primal feasibility
    scale = max(1.0, float(np.abs(w).max()))
    assert np.abs(gam @ i - w).max() <= 1e-7 * scale * max(1.0, float(np.abs(gam).max()))
    # stationarity: D^-1 i lies in the row space of Γ (i = D Γᵀ λ)
    lam, *_ = np.linalg.lstsq((gam * d).T, i, rcond=None)
    np.testing.assert_allclose((gam * d).T @ lam, i, atol=1e-7 * max(1.0, float(np.abs(i).max())))
    # no feasible direction (null space of Γ) lowers the objective
    ns = np.linalg.svd(gam)[2][gam.shape[0] :]
    for z in ns:
        for t in (1e-3, -1e-3, 0.1):
            j = i + t * z
            assert j @ (j / d) >= i @ (i / d) - 1e-9 * max(1.0, i @ (i / d))


def test_batch_equals_loop():
    rng = np.random.default_rng(1)
    k, m, n = 50, 3, 7
    gam = rng.normal(size=(k, m, n))
    w = rng.normal(size=(k, m))
    d = rng.uniform(0.1, 1.0, size=(k, n))
    d[::7, 2] = 0.0
    batch = allocate_batch(gam, w, d)
    loop = np.array([allocate(AllocationProblem(gam[j], w[j], d[j])).currents for j in range(k)])
    np.testing.assert_allclose(batch, loop, rtol=1e-12, atol=1e-12)
    shared = allocate_batch(gam[0], w, d[0])
    loop0 = np.array([allocate(AllocationProblem(gam[0], w[j], d[0])).currents for j in range(k)])
    np.testing.assert_allclose(shared, loop0, rtol=1e-12, atol=1e-12)
    assert allocate_batch(gam[0], w).shape == (k, n)


def test_result_residuals_come_from_the_problem():
    gam = np.array([[1.0, 2.0, 0.0], [0.0, 1.0, 1.0]])
    p = AllocationProblem(gam, [1.0, 2.0], [1.0, 0.5, 0.25])
    res = allocate(p)
    np.testing.assert_allclose(res.wrench_error, gam @ res.currents - p.wrench)
    assert res.loss == pytest.approx(float(np.sum(res.currents**2 / p.weights)))
    assert res.bound_violation == 0.0
    assert res.relative_wrench_error < 1e-12


def test_limits_are_checked_not_enforced():
    gam = np.array([[1.0, 1.0]])
    unlimited = allocate(AllocationProblem(gam, [4.0])).currents
    np.testing.assert_allclose(unlimited, [2.0, 2.0])
    res = allocate(AllocationProblem(gam, [4.0], limits=allocator.Limits(-1.5, 1.5)))
    assert res.status == "limits_violated"
    np.testing.assert_allclose(res.currents, [2.0, 2.0])  # never clipped
    assert res.bound_violation == pytest.approx(0.5)
    ok = allocate(AllocationProblem(gam, [2.0], limits=allocator.Limits(-1.5, 1.5)))
    assert ok.status == "optimal"
    power = allocator.Limits(resistance=[2.0, 2.0], max_power=10.0)
    res = allocate(AllocationProblem(gam, [4.0], limits=power))  # 2·2·4 = 16 W > 10 W
    assert res.status == "limits_violated"
    assert res.power_violation == pytest.approx(6.0)


def test_singular_gram_raises():
    gam = np.array([[1.0, 1.0, 0.0], [2.0, 2.0, 0.0]])  # rank 1
    with pytest.raises(allocator.SingularProblem, match="singular"):
        allocate(AllocationProblem(gam, [1.0, 2.0]))
    gam = np.array([[1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(allocator.SingularProblem):
        allocate(AllocationProblem(gam, [1.0, 1.0], [1.0, 0.0]))  # coil 2 switched off
    with pytest.raises(allocator.SingularProblem, match="sample 1"):
        allocate_batch(np.stack([np.eye(2), np.diag([1.0, 0.0])]), np.ones((2, 2)))
    assert issubclass(allocator.SingularProblem, allocator.ProblemError)


@pytest.mark.parametrize("call", ["step", "run", "allocate"])
@pytest.mark.parametrize("scale", [1.7e308, 1e308])
def test_overflowing_demand_is_one_typed_error_without_warnings(call: str, scale: float) -> None:
    """A demand beyond float64 is refused by name, and numpy's RuntimeWarnings do not
    repeat it (every warning is an error here)."""
    import warnings

    from plants.maglev.actuator import LinearMaglevActuator

    act = LinearMaglevActuator()
    w = np.array([scale, -scale, scale])
    pose = np.array([0.0, 1e-3, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(allocator.ProblemError, match="wrench"):
            if call == "step":
                act.plan(5).step(w, pose)
            elif call == "run":
                act.plan(5).run(np.tile(w, (3, 1)), np.tile(pose, (3, 1)))
            else:
                allocate(AllocationProblem(act.effectiveness(0.0, 1e-3)[:, :5], w))
