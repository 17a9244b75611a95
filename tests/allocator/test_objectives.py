"""Objectives beyond the least loss, and direction-preserving saturation.

Every optimum is checked against truth that does not come from the code under test:
scipy's HiGHS (``scipy.optimize.linprog``, a simplex/IPM LP solver the engine never
calls) for the LPs of peak, sparse and the direction scale; closed forms derived by hand
(one-row peak :math:`|w|/\\lVert\\gamma\\rVert_1`, a two-row sparse problem); eq. 16 with
:math:`D` scaled by :math:`1/R_k(T_k)` for thermal, evaluated here in numpy; the QCAT
direct-allocation scales ``amax`` of the ADMIRE cases; and DAQP (an exact active-set QP
solver) for the least-loss tie-breaks.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import linprog

import allocator
from allocator import (
    AllocationProblem,
    Allocator,
    AllocatorError,
    Limits,
    ProblemError,
    UnsupportedObjective,
    allocate,
)
from allocator.backends import backend_info
from allocator.backends._judge import BOUND_RTOL, current_scale
from tests import REPO_ROOT

pytest.importorskip("clarabel")
pytest.importorskip("cvxpy")

LP = ["clarabel", "cvxpy"]
#: the backends of peak and mode="direction" (DAQP solves their LPs as exact active-set QPs)
PEAK = ["clarabel", "cvxpy", "daqp"]
ADMIRE_FILE = REPO_ROOT / "benchmarks" / "data" / "dbb_admire7_cases.json"


def _random(seed: int, m: int = 3, n: int = 8, bound: float = 1.0, scale: float = 2.0):
    rng = np.random.default_rng(seed)
    g = rng.normal(size=(m, n))
    w = rng.normal(size=m) * scale
    d = rng.uniform(0.2, 1.0, n)
    return AllocationProblem(g, w, d, limits=Limits(-bound, bound))


def _peak_lp(p: AllocationProblem, z: np.ndarray) -> float:
    """min t s.t. Γ i = z, |i_k| <= t (d_k > 0), i_k = 0 (d_k = 0), box: HiGHS."""
    gam, d = p.effectiveness, p.weights
    m, n = gam.shape
    c = np.zeros(n + 1)
    c[n] = 1.0
    eye = np.eye(n)
    on = d > 0
    a_ub = np.vstack(
        (
            np.hstack((eye[on], -np.ones((on.sum(), 1)))),
            np.hstack((-eye[on], -np.ones((on.sum(), 1)))),
        )
    )
    bounds = [
        (0.0, 0.0) if not on[k] else (lo, hi)
        for k, (lo, hi) in enumerate(zip(_fin(p.lower), _fin(p.upper), strict=True))
    ]
    bounds.append((0.0, None))
    res = linprog(
        c,
        a_ub,
        np.zeros(a_ub.shape[0]),
        np.hstack((gam, np.zeros((m, 1)))),
        z,
        bounds=bounds,
        method="highs",
    )
    assert res.status == 0, res.message
    return float(res.fun)


def _sparse_lp(p: AllocationProblem, z: np.ndarray) -> float:
    """min Σ τ_k/d_k s.t. Γ i = z, -τ <= i <= τ: HiGHS."""
    gam, d = p.effectiveness, p.weights
    m, n = gam.shape
    on = d > 0
    c = np.concatenate((np.zeros(n), np.where(on, 1.0 / np.where(on, d, 1.0), 0.0)))
    eye = np.eye(n)
    a_ub = np.vstack((np.hstack((eye, -eye)), np.hstack((-eye, -eye))))
    bounds = [
        (0.0, 0.0) if not on[k] else (lo, hi)
        for k, (lo, hi) in enumerate(zip(_fin(p.lower), _fin(p.upper), strict=True))
    ]
    bounds += [(0.0, None)] * n
    res = linprog(
        c,
        a_ub,
        np.zeros(2 * n),
        np.hstack((gam, np.zeros((m, n)))),
        z,
        bounds=bounds,
        method="highs",
    )
    assert res.status == 0, res.message
    return float(res.fun)


def _direction_lp(p: AllocationProblem) -> float:
    """max λ in [0, 1] s.t. Γ i = λ w within the box: HiGHS."""
    gam, w, d = p.effectiveness, p.wrench, p.weights
    m, n = gam.shape
    c = np.zeros(n + 1)
    c[n] = -1.0
    bounds = [
        (0.0, 0.0) if d[k] == 0 else (lo, hi)
        for k, (lo, hi) in enumerate(zip(_fin(p.lower), _fin(p.upper), strict=True))
    ]
    bounds.append((0.0, 1.0))
    res = linprog(
        c, A_eq=np.hstack((gam, -w[:, None])), b_eq=np.zeros(m), bounds=bounds, method="highs"
    )
    assert res.status == 0, res.message
    return float(-res.fun)


def _fin(a: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in a]


def _honest(res: allocator.AllocationResult) -> None:
    """Limits held in the judge's terms; an ``optimal`` answer meets the demand."""
    p = res.problem
    s = current_scale(p.lower, p.upper, res.currents)
    assert res.bound_violation <= BOUND_RTOL * s
    assert np.all(np.abs(res.currents[p.weights == 0]) <= BOUND_RTOL * max(s, 1.0))
    if res.status == "optimal":
        assert res.relative_wrench_error <= 1e-7


# ---- peak -------------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", PEAK)
@pytest.mark.parametrize("seed", range(12))
def test_peak_matches_highs_and_breaks_ties_by_least_loss(backend: str, seed: int) -> None:
    p = _random(seed)
    res = allocate(p, backend, objective="peak")
    _honest(res)
    assert res.status in ("optimal", "wrench_limited")
    # the attainable wrench is the least-loss engine's (unique), met exactly
    ref = allocate(p, "daqp")
    z = p.wrench if ref.status == "optimal" else p.effectiveness @ ref.currents
    assert res.status == ref.status
    assert np.max(np.abs(p.effectiveness @ res.currents - z)) <= 1e-7 * max(1.0, np.abs(z).max())
    t_star = _peak_lp(p, z)
    peak = float(np.max(np.abs(res.currents)))
    assert peak == pytest.approx(t_star, rel=1e-7, abs=1e-9)
    assert res.extras["objective_value"] == pytest.approx(t_star, rel=1e-7, abs=1e-9)
    # tie-break: the least loss on the box narrowed to |i| <= t*, by an exact active-set QP
    lo = np.maximum(p.lower, -t_star * (1 + 1e-9))
    hi = np.minimum(p.upper, t_star * (1 + 1e-9))
    tie = allocate(AllocationProblem(p.effectiveness, z, p.weights, Limits(lo, hi)), "daqp")
    assert tie.status == "optimal"
    assert res.loss == pytest.approx(tie.loss, rel=1e-6)


def test_peak_one_row_is_w_over_l1_norm() -> None:
    """One wrench row, no bounds: min ‖i‖∞ s.t. γᵀi = w is |w| / ‖γ‖₁, at i = t sign(γ)."""
    gamma = np.array([[0.5, -2.0, 1.5, 0.25]])
    w = np.array([3.0])
    for backend in PEAK:
        res = allocate(AllocationProblem(gamma, w), backend, objective="peak")
        t = 3.0 / np.abs(gamma).sum()
        assert res.status == "optimal"
        np.testing.assert_allclose(res.currents, t * np.sign(gamma[0]), rtol=1e-7)


def test_peak_bound_holds_for_every_row() -> None:
    """|w_r| = |Γ_r i| <= ‖Γ_r‖₁ ‖i‖∞: the peak is at least max_r |w_r| / ‖Γ_r‖₁."""
    for seed in range(6):
        p = _random(seed, bound=np.inf)
        res = allocate(p, "clarabel", objective="peak")
        lower = np.max(np.abs(p.wrench) / np.abs(p.effectiveness).sum(axis=1))
        assert res.status == "optimal"
        assert np.max(np.abs(res.currents)) >= lower * (1 - 1e-9)


def test_peak_zero_weight_coils_stay_zero() -> None:
    p0 = _random(3)
    d = p0.weights.copy()
    d[[1, 4]] = 0.0
    p = AllocationProblem(p0.effectiveness, p0.wrench * 0.3, d, limits=p0.limits)
    for backend in PEAK:
        res = allocate(p, backend, objective="peak")
        assert res.status == "optimal"
        assert res.currents[1] == 0.0 and res.currents[4] == 0.0
        assert np.max(np.abs(res.currents)) == pytest.approx(_peak_lp(p, p.wrench), rel=1e-7)


def test_peak_lowers_the_peak_below_the_loss_optimum() -> None:
    for seed in range(5):
        p = _random(seed, scale=0.5)
        loss = allocate(p, "clarabel")
        peak = allocate(p, "clarabel", objective="peak")
        assert np.abs(peak.currents).max() <= np.abs(loss.currents).max() * (1 + 1e-9)
        assert peak.loss >= loss.loss * (1 - 1e-9)


# ---- sparse -----------------------------------------------------------------------------------
def test_sparse_hand_solution() -> None:
    """Γ = [[1, 1, 0, 0], [0, 1, 1, 1]], w = (1, 2): Σ|i| >= |i0| + |i1 + i2 + i3| = |i0| + 2,
    so i0 = 0, i1 = 1, i2 + i3 = 1 with i2, i3 >= 0, and the least loss splits it: 0.5, 0.5."""
    p = AllocationProblem([[1.0, 1, 0, 0], [0, 1, 1, 1]], [1.0, 2.0], limits=Limits(-5, 5))
    for backend in LP:
        res = allocate(p, backend, objective="sparse")
        assert res.status == "optimal"
        np.testing.assert_allclose(res.currents, [0.0, 1.0, 0.5, 0.5], atol=1e-8)
        assert res.extras["objective_value"] == pytest.approx(2.0, rel=1e-9)


@pytest.mark.parametrize("backend", LP)
@pytest.mark.parametrize("seed", range(12))
def test_sparse_matches_highs(backend: str, seed: int) -> None:
    p = _random(seed)
    res = allocate(p, backend, objective="sparse")
    _honest(res)
    ref = allocate(p, "daqp")
    z = p.wrench if ref.status == "optimal" else p.effectiveness @ ref.currents
    assert res.status == ref.status
    l1 = float(np.sum(np.abs(res.currents) / p.weights))
    assert l1 == pytest.approx(_sparse_lp(p, z), rel=1e-7)
    # fewer coils than the least-loss answer, which uses all of them
    assert np.count_nonzero(np.abs(res.currents) > 1e-9) <= np.count_nonzero(ref.currents)


def test_sparse_weights_steer_away_from_low_weight_coils() -> None:
    g = np.array([[1.0, 1.0]])
    res = allocate(AllocationProblem(g, [1.0], [1.0, 0.5]), "clarabel", objective="sparse")
    np.testing.assert_allclose(res.currents, [1.0, 0.0], atol=1e-9)


# ---- thermal ----------------------------------------------------------------------------------
def _thermal_eq16(g: np.ndarray, w: np.ndarray, d: np.ndarray, r: np.ndarray) -> np.ndarray:
    dd = np.diag(d / r)
    return dd @ g.T @ np.linalg.solve(g @ dd @ g.T, w)


@pytest.mark.parametrize("backend", ["closed-form", "daqp", "osqp", "clarabel", "cvxpy"])
def test_thermal_is_eq16_with_d_over_r(backend: str) -> None:
    pytest.importorskip(backend.split(":")[0].replace("closed-form", "numpy"))
    rng = np.random.default_rng(7)
    g = rng.normal(size=(3, 6))
    w = rng.normal(size=3)
    d = rng.uniform(0.3, 1.0, 6)
    r20 = rng.uniform(1.0, 2.0, 6)
    temps = np.array([20.0, 80.0, 40.0, 120.0, 20.0, 60.0])
    r_t = r20 * (1 + allocator.backends._objectives.ALPHA_CU * (temps - 20.0))
    p = AllocationProblem(g, w, d, limits=Limits(resistance=r20))
    res = allocate(p, backend, objective="thermal", temperatures=temps)
    assert res.status == "optimal"
    np.testing.assert_allclose(res.currents, _thermal_eq16(g, w, d, r_t), rtol=1e-6, atol=1e-8)
    assert res.extras["objective_value"] == pytest.approx(float(np.sum(r_t * res.currents**2)))


def test_thermal_hot_coil_carries_less() -> None:
    """Two identical coils in parallel: the hotter one carries less, in the ratio of R."""
    p = AllocationProblem([[1.0, 1.0]], [2.0], limits=Limits(resistance=1.5))
    res = allocate(p, "closed-form", objective="thermal", temperatures=[20.0, 100.0])
    r1, r2 = 1.5, 1.5 * (1 + 3.93e-3 * 80.0)
    np.testing.assert_allclose(res.currents, [2.0 * r2 / (r1 + r2), 2.0 * r1 / (r1 + r2)])
    cold = allocate(p, "closed-form", objective="thermal")  # no temperatures: 20 °C
    np.testing.assert_allclose(cold.currents, [1.0, 1.0])


def test_thermal_with_bounds_agrees_across_backends() -> None:
    rng = np.random.default_rng(11)
    g = rng.normal(size=(3, 8))
    w = rng.normal(size=3) * 2
    r20 = rng.uniform(1, 2, 8)
    temps = rng.uniform(20, 120, 8)
    p = AllocationProblem(g, w, limits=Limits(-0.6, 0.6, resistance=r20))
    ref = allocate(p, "daqp", objective="thermal", temperatures=temps)
    assert ref.status in ("optimal", "wrench_limited")
    for backend in LP:
        res = allocate(p, backend, objective="thermal", temperatures=temps)
        assert res.status == ref.status
        np.testing.assert_allclose(res.currents, ref.currents, atol=1e-6)


def test_thermal_input_errors() -> None:
    p = AllocationProblem([[1.0, 1.0]], [2.0])
    with pytest.raises(ProblemError, match=r"limits\.resistance"):
        allocate(p, "closed-form", objective="thermal")
    q = AllocationProblem([[1.0, 1.0]], [2.0], limits=Limits(resistance=1.0))
    with pytest.raises(ProblemError, match="temperatures"):
        allocate(q, "closed-form", objective="thermal", temperatures=[20.0, np.nan])
    with pytest.raises(ProblemError, match="temperatures"):
        allocate(q, "closed-form", objective="thermal", temperatures=[20.0, -300.0])
    with pytest.raises(ProblemError, match="temperatures"):
        allocate(q, "closed-form", objective="thermal", temperatures=[20.0, 30.0, 40.0])
    with pytest.raises(ProblemError, match="only objective='thermal'"):
        allocate(q, "closed-form", temperatures=[20.0, 30.0])


# ---- direction --------------------------------------------------------------------------------
def _admire() -> dict:
    return json.loads(ADMIRE_FILE.read_text())


@pytest.mark.parametrize(
    ("backend", "objective"),
    [(b, o) for b in PEAK for o in ("loss", "peak", "sparse") if (b, o) != ("daqp", "sparse")],
)
def test_direction_matches_qcat_amax(backend: str, objective: str) -> None:
    """ADMIRE 3x7: v = scale · amax · dir, so λ = min(1, 1/scale), Γi = λ v."""
    data = _admire()
    b = np.array(data["B"])
    lim = Limits(np.array(data["umin"]), np.array(data["umax"]))
    for case in data["cases"]:
        v = np.array(case["v"])
        res = allocate(
            AllocationProblem(b, v, limits=lim), backend, mode="direction", objective=objective
        )
        lam = res.extras["direction_scale"]
        assert lam == pytest.approx(min(1.0, 1.0 / case["scale"]), rel=1e-6)
        assert res.status == ("optimal" if case["scale"] < 1 else "wrench_limited")
        _honest(res)
        made = b @ res.currents
        # the direction is kept to 1e-9: the component of Γi across w
        across = made - (made @ v) / (v @ v) * v
        assert np.linalg.norm(across) <= 1e-9 * np.linalg.norm(v)
        assert np.linalg.norm(made - lam * v) <= 1e-7 * np.linalg.norm(v)


@pytest.mark.parametrize("backend", PEAK)
def test_direction_scale_matches_highs(backend: str) -> None:
    for seed in range(10):
        p = _random(seed, scale=4.0)
        res = allocate(p, backend, mode="direction")
        lam = _direction_lp(p)
        assert res.extras["direction_scale"] == pytest.approx(lam, rel=1e-6, abs=1e-9)
        _honest(res)
        # stage 2: the least loss at λ w, by an exact active-set QP
        at = allocate(
            AllocationProblem(
                p.effectiveness, res.extras["direction_scale"] * p.wrench, p.weights, p.limits
            ),
            "daqp",
        )
        assert at.status == "optimal"
        assert res.loss == pytest.approx(at.loss, rel=1e-6)


def test_direction_zero_demand() -> None:
    p = AllocationProblem(np.eye(2, 3), [0.0, 0.0], limits=Limits(-1, 1))
    for backend in PEAK:
        res = allocate(p, backend, mode="direction")
        assert res.status == "optimal"
        assert res.extras["direction_scale"] == 1.0
        np.testing.assert_allclose(res.currents, 0.0, atol=1e-12)


def test_direction_differs_from_priority_when_saturated() -> None:
    """Priority trades one axis for another; direction keeps the ratio of the components."""
    data = _admire()
    b = np.array(data["B"])
    lim = Limits(np.array(data["umin"]), np.array(data["umax"]))
    v = np.array(data["cases"][11]["v"])  # d4 at 1.5 x amax
    pri = allocate(AllocationProblem(b, v, limits=lim), "clarabel")
    dirn = allocate(AllocationProblem(b, v, limits=lim), "clarabel", mode="direction")
    assert pri.status == dirn.status == "wrench_limited"
    assert np.linalg.norm(pri.wrench_error) <= np.linalg.norm(dirn.wrench_error)


def test_direction_with_power_cone_agrees() -> None:
    rng = np.random.default_rng(5)
    g = rng.normal(size=(3, 6))
    p = AllocationProblem(
        g, rng.normal(size=3) * 3, limits=Limits(-1, 1, resistance=2.0, max_power=3.0)
    )
    a = allocate(p, "clarabel", mode="direction")
    b = allocate(p, "cvxpy", mode="direction")
    assert a.power_violation <= 1e-6 and b.power_violation <= 1e-6
    assert a.extras["direction_scale"] == pytest.approx(b.extras["direction_scale"], rel=1e-6)
    np.testing.assert_allclose(a.currents, b.currents, atol=1e-5)


# ---- support and errors -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("backend", "objective"),
    [
        ("closed-form", "peak"),
        ("closed-form", "sparse"),
        ("daqp", "sparse"),
        ("osqp", "peak"),
        ("osqp", "sparse"),
        ("qpsolvers:quadprog", "peak"),
        ("qpsolvers:quadprog", "sparse"),
    ],
)
def test_unsupported_objective_names_backend_and_objective(backend: str, objective: str) -> None:
    try:
        alloc_cls = backend_info(backend).backend_class()
        Allocator(backend)
    except AllocatorError:
        pytest.skip(f"{backend} not installed")
    assert objective not in alloc_cls.objectives
    p = _random(0)
    with pytest.raises(UnsupportedObjective, match=rf"{objective}.*{backend.split(':')[0]}"):
        allocate(p, backend, objective=objective)


@pytest.mark.parametrize("backend", ["closed-form", "osqp", "qpsolvers:quadprog"])
def test_unsupported_direction(backend: str) -> None:
    try:
        Allocator(backend)
    except AllocatorError:
        pytest.skip(f"{backend} not installed")
    with pytest.raises(UnsupportedObjective, match=rf"direction.*{backend.split(':')[0]}"):
        Allocator(backend, mode="direction")


def test_errors_are_typed() -> None:
    assert issubclass(UnsupportedObjective, AllocatorError)
    with pytest.raises(ProblemError, match="objective"):
        Allocator("clarabel", objective="fastest")
    with pytest.raises(UnsupportedObjective, match="wls"):
        Allocator("clarabel", objective="peak", mode="wls")
    caps = backend_info("clarabel").capabilities()
    assert set(caps.objectives) == {"loss", "peak", "sparse", "thermal"} and caps.direction
    cf = backend_info("closed-form").capabilities()
    assert cf.objectives == ("loss", "thermal") and not cf.direction


def test_per_call_objective_and_solve_arrays() -> None:
    p = _random(2, scale=0.5)
    al = Allocator("clarabel")
    a = al.solve(p, objective="peak")
    b = Allocator("clarabel", objective="peak").solve_arrays(
        p.effectiveness, p.wrench, p.weights, p.lower, p.upper
    )
    np.testing.assert_allclose(a.currents, b.currents, atol=1e-9)
    # the default path is untouched: the same answer as before the objective keyword
    np.testing.assert_allclose(al.solve(p).currents, allocate(p, "daqp").currents, atol=1e-6)


def test_peak_with_power_cone_agrees() -> None:
    rng = np.random.default_rng(9)
    g = rng.normal(size=(3, 6))
    p = AllocationProblem(
        g, rng.normal(size=3), limits=Limits(-1, 1, resistance=2.0, max_power=2.0)
    )
    a = allocate(p, "clarabel", objective="peak")
    b = allocate(p, "cvxpy", objective="peak")
    assert a.status == b.status
    assert a.power_violation <= 1e-6
    assert np.abs(a.currents).max() == pytest.approx(np.abs(b.currents).max(), rel=1e-6)


def test_thermal_wls_is_wls_with_d_over_r() -> None:
    """mode="wls" with thermal: the WLS blend with d_k/R_k(T_k) (scaled to max 1), by DAQP."""
    rng = np.random.default_rng(4)
    g = rng.normal(size=(3, 6))
    w = rng.normal(size=3) * 3
    r20 = rng.uniform(1, 2, 6)
    temps = rng.uniform(20, 120, 6)
    r_t = r20 * (1 + allocator.backends._objectives.ALPHA_CU * (temps - 20.0))
    p = AllocationProblem(g, w, limits=Limits(-0.5, 0.5, resistance=r20))
    q = AllocationProblem(g, w, (1 / r_t) / (1 / r_t).max(), limits=Limits(-0.5, 0.5))
    ref = allocate(q, "daqp", mode="wls")
    for backend in ["daqp", "clarabel"]:
        res = allocate(p, backend, mode="wls", objective="thermal", temperatures=temps)
        assert res.status == ref.status
        np.testing.assert_allclose(res.currents, ref.currents, atol=1e-6)
