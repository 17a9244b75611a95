"""The per-sample path of ``Allocator.solve_arrays`` (DAQP's ``solve_sample``).

It runs only once the workspace of the sample's shape exists (from an earlier call),
so every test warms the allocator up first; then the checks fused into the solve must
still reject every bad value and shape, naming the field, and the result's lazily built
problem must behave like an eagerly built one.
"""

from __future__ import annotations

import copy
import dataclasses
import pickle

import numpy as np
import pytest

from allocator import AllocationResult, Allocator, ProblemError
from tests.constrained_problems import priority_oracle

pytest.importorskip("daqp")

GAM = np.array([[1.0, 2.0, 0.5, -0.3], [0.0, 1.0, -1.0, 0.7]])
W = np.array([1.0, 0.5])
D = np.array([0.3, 1.0, 1.0, 0.6])
LO, HI = np.full(4, -2.0), np.full(4, 2.0)


def _warm() -> Allocator:
    al = Allocator("daqp")
    al.solve_arrays(GAM, W, D, LO, HI)
    # the workspace exists: the next call of this shape takes the per-sample path
    assert al.backend.solve_sample(GAM, W, D, LO, HI) is not None
    return al


def _with(arr: np.ndarray, index: tuple[int, ...] | int, value: float) -> np.ndarray:
    out = arr.copy()
    out[index] = value
    return out


BAD_VALUES = [
    ("effectiveness NaN", dict(effectiveness=_with(GAM, (1, 2), np.nan)), "effectiveness"),
    ("effectiveness inf", dict(effectiveness=_with(GAM, (0, 0), -np.inf)), "effectiveness"),
    ("wrench NaN", dict(wrench=_with(W, 1, np.nan)), "wrench"),
    ("wrench inf", dict(wrench=_with(W, 0, np.inf)), "wrench"),
    ("weight NaN first", dict(weights=_with(D, 0, np.nan)), "weights"),
    ("weight NaN later", dict(weights=_with(D, 2, np.nan)), "weights"),
    ("weight < 0", dict(weights=_with(D, 1, -0.1)), "weights"),
    ("weight > 1", dict(weights=_with(D, 3, 1.5)), "weights"),
    ("weight inf", dict(weights=_with(D, 3, np.inf)), "weights"),
    ("lower NaN", dict(lower=_with(LO, 2, np.nan)), "coil 2"),
    ("upper NaN", dict(upper=_with(HI, 3, np.nan)), "coil 3"),
    ("crossed bounds", dict(upper=_with(HI, 1, -3.0)), "coil 1"),
    (
        "weight 0, bounds exclude 0",
        dict(weights=_with(D, 0, 0.0), lower=_with(LO, 0, 0.1)),
        "coil 0 has weight 0",
    ),
]


@pytest.mark.parametrize(("case", "change", "match"), BAD_VALUES, ids=[c[0] for c in BAD_VALUES])
def test_bad_values_are_rejected_on_the_sample_path(
    case: str, change: dict[str, np.ndarray], match: str
) -> None:
    al = _warm()
    args = dict(effectiveness=GAM, wrench=W, weights=D, lower=LO, upper=HI) | change
    with pytest.raises(ProblemError, match=match):
        al.solve_arrays(**args)


BAD_SHAPES = [
    ("effectiveness", GAM[:1]),  # (1, n) would broadcast into the workspace
    ("wrench", W[:1]),
    ("weights", D[:1]),
    ("lower", LO[:1]),
    ("upper", HI[:1]),
    ("upper", np.full((1, 4), 2.0)),
]


@pytest.mark.parametrize(
    ("field", "value"), BAD_SHAPES, ids=[f"{f}{v.shape}" for f, v in BAD_SHAPES]
)
def test_broadcastable_shapes_are_rejected_on_the_sample_path(
    field: str, value: np.ndarray
) -> None:
    al = _warm()
    args = dict(effectiveness=GAM, wrench=W, weights=D, lower=LO, upper=HI) | {field: value}
    with pytest.raises(ProblemError, match="shape"):
        al.solve_arrays(**args)


def test_installed_daqp_reads_the_lower_bounds_in_place() -> None:
    # the probe of daqp_._reads_lower_in_place on this DAQP (0.11 keeps our buffers);
    # when a DAQP copies them the probe says False and blower is passed every time
    al = _warm()
    assert al.backend._hot.lower_in_place


@pytest.mark.parametrize("in_place", [True, False])
def test_sample_path_matches_the_oracle_when_bounds_bind(in_place: bool) -> None:
    from allocator import AllocationProblem, Limits

    al = _warm()
    al.backend._hot.lower_in_place = in_place  # both update calls
    rng = np.random.default_rng(3)
    binding = lower_binding = 0
    for _ in range(40):
        gam = rng.normal(size=(2, 4))
        w = rng.normal(size=2) * 2.0
        d = rng.uniform(0.05, 1.0, size=4)
        lo, hi = -rng.uniform(0.3, 1.0, size=4), rng.uniform(0.3, 1.0, size=4)
        prob = AllocationProblem(gam, w, d, Limits(lo, hi))
        want = priority_oracle(prob)
        res = al.solve_arrays(gam, w, d, lo, hi)
        assert res.ok
        np.testing.assert_allclose(res.currents, want, atol=1e-6, rtol=0)
        binding += bool(np.any(np.isclose(want, lo) | np.isclose(want, hi)))
        lower_binding += bool(np.any(np.isclose(want, lo)))
    # the bounds did bind on a fair share of the samples, lower bounds among them
    assert binding >= 10 and lower_binding >= 5, (binding, lower_binding)


def test_lazy_problem_of_a_sample_result() -> None:
    al = _warm()
    gam, w, d, lo, hi = GAM.copy(), W.copy(), D.copy(), LO.copy(), HI.copy()
    res = al.solve_arrays(gam, w, d, lo, hi)
    assert isinstance(res, AllocationResult) and res.status == "optimal"
    twin = copy.copy(res)
    p = res.problem
    assert res.problem is p  # built once, validated (allocator.result.problem_of)
    for got, want in ((p.effectiveness, gam), (p.wrench, w), (p.weights, d)):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(p.lower, lo)
    np.testing.assert_array_equal(p.upper, hi)
    assert p.limits is not None  # the bounds solved are the problem's limits
    np.testing.assert_array_equal(p.limits.box(4)[0], lo)
    np.testing.assert_array_equal(p.priority_weights, np.ones(2))
    assert res.relative_wrench_error < 1e-9
    assert res.loss == pytest.approx(float(np.sum(res.currents**2 / d)))
    assert res.bound_violation == 0.0
    # copies, pickles, replace, equality and repr see the same problem
    np.testing.assert_array_equal(twin.problem.effectiveness, gam)
    back = pickle.loads(pickle.dumps(al.solve_arrays(gam, w, d, lo, hi)))
    np.testing.assert_array_equal(back.problem.upper, hi)
    np.testing.assert_array_equal(back.currents, res.currents)
    moved = dataclasses.replace(res, status="wrench_limited")
    assert moved.problem is p
    assert "problem" not in repr(res) and "optimal" in repr(res)
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        _ = res.nonsense  # type: ignore[attr-defined]


def test_unchecked_sample_path_rejects_a_non_finite_answer() -> None:
    al = _warm()
    res = al.solve_arrays(GAM, W, D, LO, HI, check=False)
    assert res.status == "optimal"
    bad = _with(GAM, (0, 1), np.nan)
    out = al.backend.solve_sample(bad, W, D, LO, HI, False)
    assert out is None  # a NaN answer never leaves the per-sample path as "optimal"


# ---- the closed form's per-sample entry (3 wrench components) ---------------------------
GAM3 = np.array([[1.0, 2.0, 0.5, -0.3], [0.0, 1.0, -1.0, 0.7], [0.4, -0.2, 0.3, 1.1]])
W3 = np.array([1.0, 0.5, -0.2])
CF_BAD = [
    ("effectiveness NaN", dict(effectiveness=_with(GAM3, (1, 2), np.nan)), "effectiveness"),
    ("effectiveness inf", dict(effectiveness=_with(GAM3, (2, 0), np.inf)), "effectiveness"),
    ("wrench NaN", dict(wrench=_with(W3, 1, np.nan)), "wrench"),
    ("wrench inf", dict(wrench=_with(W3, 2, -np.inf)), "wrench"),
    ("weight NaN later", dict(weights=_with(D, 2, np.nan)), "weights"),
    ("weight < 0", dict(weights=_with(D, 1, -0.1)), "weights"),
    ("weight > 1", dict(weights=_with(D, 3, 1.5)), "weights"),
    ("all weights 0", dict(weights=np.zeros(4)), "all weights are zero"),
    ("lower NaN", dict(lower=_with(LO, 2, np.nan)), "coil 2"),
    ("crossed bounds", dict(upper=_with(HI, 1, -3.0)), "coil 1"),
    ("shape", dict(wrench=W3[:2]), "shape"),
]


@pytest.mark.parametrize(("case", "change", "match"), CF_BAD, ids=[c[0] for c in CF_BAD])
def test_closed_form_sample_path_rejects_bad_values(
    case: str, change: dict[str, np.ndarray], match: str
) -> None:
    al = Allocator("closed-form")
    args = dict(effectiveness=GAM3, wrench=W3, weights=D, lower=LO, upper=HI) | change
    with pytest.raises(ProblemError, match=match):
        al.solve_arrays(**args)


def test_closed_form_sample_path_matches_solve() -> None:
    from allocator import AllocationProblem, Limits

    al = Allocator("closed-form")
    assert al.backend.solve_sample(GAM3, W3, D, None, None) is not None  # the fast path
    for lo, hi in ((None, None), (LO, HI), (None, HI)):
        res = al.solve_arrays(GAM3, W3, D, lo, hi)
        lim = None if lo is None is hi else Limits(lo, hi)
        ref = al.solve(AllocationProblem(GAM3, W3, D, lim))
        assert res.status == ref.status == "optimal"
        np.testing.assert_allclose(res.currents, ref.currents, rtol=0, atol=1e-15)
        assert (res.problem.limits is None) == (lim is None)
        np.testing.assert_array_equal(res.problem.lower, ref.problem.lower)
        np.testing.assert_array_equal(res.problem.upper, ref.problem.upper)
    # bounds eq. 16 breaks: the generic path says so (never clipped)
    tight = np.full(4, 0.05)
    res = al.solve_arrays(GAM3, W3, D, -tight, tight)
    assert res.status == "limits_violated" and res.bound_violation > 0.05
    # a coil with weight 0 carries nothing on the fast path too
    d0 = _with(D, 1, 0.0)
    res = al.solve_arrays(GAM3, W3, d0)
    assert res.status == "optimal" and res.currents[1] == 0.0
    np.testing.assert_allclose(GAM3 @ res.currents, W3, atol=1e-12)


@pytest.mark.parametrize(
    "s", [np.array([1.0, -1.0]), np.array([1.0, np.nan]), np.ones(3)], ids=["neg", "nan", "shape"]
)
@pytest.mark.parametrize("check", [True, False])
def test_bad_priority_weights_are_rejected_on_the_sample_path(s: np.ndarray, check: bool) -> None:
    al = _warm()
    with pytest.raises(ProblemError, match="priority_weights"):
        al.solve_arrays(GAM, W, D, LO, HI, s, check=check)


def test_priority_weights_on_the_sample_path() -> None:
    from allocator import AllocationProblem, Limits

    al = _warm()
    s = np.array([1.0, 5.0])
    met = al.solve_arrays(GAM, W, D, LO, HI, s)
    assert met.status == "optimal"
    np.testing.assert_array_equal(met.currents, al.solve_arrays(GAM, W, D, LO, HI).currents)
    np.testing.assert_array_equal(met.problem.priority_weights, s)
    # out of reach: the generic two-stage driver weighs the error by S
    far = 40.0 * W
    res = al.solve_arrays(GAM, far, D, LO, HI, s)
    want = priority_oracle(AllocationProblem(GAM, far, D, Limits(LO, HI), priority_weights=s))
    assert res.status == "wrench_limited"
    np.testing.assert_allclose(res.currents, want, atol=1e-6, rtol=0)


def test_coils_with_weight_zero_on_the_sample_path() -> None:
    from allocator import AllocationProblem, Limits

    al = Allocator("daqp")
    rng = np.random.default_rng(5)
    dead = 2
    for j in range(20):
        gam = rng.normal(size=(2, 5))
        w = rng.normal(size=2)
        d = rng.uniform(0.2, 1.0, size=5)
        d[dead] = 0.0  # a dead coil
        lo, hi = -rng.uniform(0.4, 1.0, size=5), rng.uniform(0.4, 1.0, size=5)
        res = al.solve_arrays(gam, w, d, lo, hi)
        want = priority_oracle(AllocationProblem(gam, w, d, Limits(lo, hi)))
        np.testing.assert_allclose(res.currents, want, atol=1e-6, rtol=0)
        assert res.currents[dead] == 0.0
        if j and res.status == "optimal":
            # the workspace of the 4 live coils exists: no generic driver needed
            assert al.backend.solve_sample(gam, w, d, lo, hi) is not None
    # a weight-0 coil still has its values checked (the full arrays)
    bad = rng.normal(size=(2, 5))
    bad[0, dead] = np.nan
    with pytest.raises(ProblemError, match="effectiveness"):
        al.solve_arrays(bad, w, d, lo, hi)
    with pytest.raises(ProblemError, match=f"coil {dead} has weight 0"):
        al.solve_arrays(gam, w, d, _with(lo, dead, 0.1), hi)
    for k, value, match in ((4, np.nan, "weights"), (1, 1.5, "weights")):
        with pytest.raises(ProblemError, match=match):
            al.solve_arrays(gam, w, _with(d, k, value), lo, hi)
    with pytest.raises(ProblemError, match="coil 3"):
        al.solve_arrays(gam, w, d, lo, _with(hi, 3, np.nan))
    with pytest.raises(ProblemError, match="wrench"):
        al.solve_arrays(gam, _with(w, 1, np.inf), d, lo, hi)


@pytest.mark.parametrize("backend", ["closed-form", "daqp"])
def test_no_coils_is_an_error(backend: str) -> None:
    al = Allocator(backend)
    with pytest.raises(ProblemError, match="no coils"):
        al.solve_arrays(np.zeros((3, 0)), np.ones(3), np.zeros(0), np.zeros(0), np.zeros(0))
