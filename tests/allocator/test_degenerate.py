"""Degenerate and bad input, for every available backend: a typed error or an honest status.

Honest means: ``optimal`` meets the demand (‖Γi − w‖∞ ≤ 1e-6·max(‖w‖∞, 1e-12)) within
every bound (1e-6 of the current scale); ``wrench_limited`` respects every bound and
equals the certified reference (:mod:`tests.reference`) to 1e-6 of the current scale;
``limits_violated`` (closed form only) really breaks a bound; a constrained backend that
cannot answer says ``solver_failed``. These thresholds are fixed here, not read from the
library's judge.
"""

from __future__ import annotations

import numpy as np
import pytest

import allocator
from allocator import AllocationProblem, Allocator, Limits, ProblemError
from tests.reference import current_scale, reference

BACKENDS = allocator.available_backends()
CONSTRAINED = [b for b in BACKENDS if b != "closed-form"]
#: Backends whose answers must be right on every case here (exact active-set solvers and
#: the native backends with polishing); the others may say ``solver_failed``.
STRICT = {"daqp", "osqp", "clarabel", "cvxpy", "qpsolvers:daqp", "qpsolvers:quadprog"}

G = np.array([[1.0, 0.5, 0.2, 0.1], [0.0, 1.0, 0.3, -0.2], [0.3, 0.0, 1.0, 0.4]])
W = np.array([1.0, 1.0, 0.5])


def _check_honest(
    backend: str, problem: AllocationProblem, res: allocator.AllocationResult
) -> None:
    i = res.currents
    gam, w, lo, hi = problem.effectiveness, problem.wrench, problem.lower, problem.upper
    assert res.status in allocator.result.STATUSES
    if res.status == "solver_failed":
        assert backend not in STRICT, (backend, res.message)
        assert res.message
        return
    assert np.all(np.isfinite(i)), (backend, res.status, i)
    s = max(current_scale(lo, hi, i), 1e-300)
    viol = float(np.max(np.maximum(lo - i, i - hi)))
    err = float(np.max(np.abs(gam @ i - w)))
    # the threshold, plus the round-off of Γi where w is far below its terms
    # (w = 0 with a box that excludes 0)
    wscale = max(float(np.max(np.abs(w))), 1e-12, 1e-6 * float(np.max(np.abs(gam) @ np.abs(i))))
    if res.status == "limits_violated":
        assert backend == "closed-form"
        assert viol > 1e-9 * s
        return
    assert viol <= 1e-6 * s, (backend, res.status, viol, s)
    if res.status == "optimal":
        assert err <= 1e-6 * wscale, (backend, err, wscale, res.message)
    if backend != "closed-form":
        ref = reference(problem)
        np.testing.assert_allclose(i, ref, atol=1e-6 * s, rtol=0, err_msg=f"{backend} {res.status}")
        ref_err = float(np.max(np.abs(gam @ ref - w)))
        if res.status == "wrench_limited":
            assert ref_err > 1e-6 * wscale, (backend, "the demand is reachable", ref_err)


def _problem(gam: np.ndarray, w: np.ndarray, lo: object, hi: object) -> AllocationProblem:
    return AllocationProblem(gam, w, limits=Limits(lo, hi))


SCALES = [(a, b) for a in (1e-12, 1e-6, 1.0, 1e6, 1e12) for b in (1.0,)] + [
    (1.0, 1e-12),
    (1.0, 1e12),
    (1e-6, 1e-6),
    (1e6, 1e-12),
]


@pytest.mark.parametrize("backend", CONSTRAINED)
@pytest.mark.parametrize(("a", "b"), SCALES)
@pytest.mark.parametrize("box", [2.0, 0.6, 0.35])
def test_scaled_problems(backend: str, a: float, b: float, box: float) -> None:
    """Γ×a, w×b, bounds and currents ×b/a: the same answer scaled, from 1e-12 to 1e12."""
    prob = _problem(G * a, W * b, -box * b / a, box * b / a)
    _check_honest(backend, prob, Allocator(backend).solve(prob))


@pytest.mark.parametrize("backend", CONSTRAINED)
@pytest.mark.parametrize(
    ("name", "gam", "w", "lo", "hi"),
    [
        ("zero_row_inconsistent", [[1.0, 0.0], [0.0, 0.0]], [1.0, 1.0], -5.0, 5.0),
        ("zero_row_consistent", [[1.0, 0.0], [0.0, 0.0]], [1.0, 0.0], -5.0, 5.0),
        ("zero_gamma", [[0.0, 0.0], [0.0, 0.0]], [1.0, 1.0], -5.0, 5.0),
        ("zero_gamma_zero_w", [[0.0, 0.0], [0.0, 0.0]], [0.0, 0.0], -5.0, 5.0),
        ("zero_gamma_box_excludes_0", [[0.0, 0.0], [0.0, 0.0]], [1.0, 0.0], [1.0, -2.0], 5.0),
        ("duplicate_rows_consistent", [[1, 2, 3], [1, 2, 3], [0, 1, 1.0]], [1, 1, 0.5], -2, 2),
        ("duplicate_rows_inconsistent", [[1, 2, 3], [1, 2, 3], [0, 1, 1.0]], [1, 2, 0.5], -2, 2),
        ("zero_column", [[1.0, 0.0, 1.0], [0.0, 0.0, 1.0]], [1.0, 0.5], -5.0, 5.0),
        ("fewer_coils_than_rows", [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], [1.0, 1.0, 2.0], -5, 5),
        ("fewer_coils_inconsistent", [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], [1.0, 1.0, 0.0], -5, 5),
        ("zero_width_box", G, W, [0.2, -2, -2, 0.1], [0.2, 2, 2, 0.1]),
        ("all_pinned", G, W, [0.2, 0.3, 0.1, 0.1], [0.2, 0.3, 0.1, 0.1]),
        ("huge_box_1e15", G, W, -1e15, 1e15),
        ("huge_box_1e31", G, W, -1e31, 1e31),
        ("forcing_bound_1e31", G, W * 1e31, [1e31, -np.inf, -np.inf, -np.inf], np.inf),
        ("one_sided_infinite", G, W, [-0.5, -np.inf, -0.5, -np.inf], [np.inf, 0.4, np.inf, 0.4]),
        ("unbounded", G, W, -np.inf, np.inf),
        ("zero_demand_box_excludes_0", G, np.zeros(3), [0.1, -1, -1, -1], 1.0),
    ],
)
def test_degenerate_problems(
    backend: str, name: str, gam: object, w: object, lo: object, hi: object
) -> None:
    prob = _problem(np.asarray(gam, dtype=float), np.asarray(w, dtype=float), lo, hi)
    _check_honest(backend, prob, Allocator(backend).solve(prob))


@pytest.mark.parametrize(
    ("name", "gam", "w"),
    [
        ("tiny_weights", G, W),
        ("huge_gamma", G * 1e200, W),
        ("tiny_gamma", G * 1e-200, W),
    ],
)
def test_closed_form_scale_is_not_singularity(name: str, gam: np.ndarray, w: np.ndarray) -> None:
    """Eq. 16 is scale invariant: weights of 1e-200 or Γ of 1e±200 are not singular."""
    d = np.full(4, 1e-200) if name == "tiny_weights" else None
    res = allocator.allocate(AllocationProblem(gam, w, weights=d))
    assert res.status == "optimal", res.message
    assert np.max(np.abs(gam @ res.currents - w)) <= 1e-9 * np.max(np.abs(w))


@pytest.mark.parametrize(
    "gam", [[[1.0, 1.0], [1.0, 1.0]], [[1.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]]
)
def test_closed_form_singular_is_an_error(gam: list[list[float]]) -> None:
    with pytest.raises(allocator.SingularProblem):
        allocator.allocate(AllocationProblem(gam, [1.0, 1.0]))


@pytest.mark.parametrize("backend", CONSTRAINED)
def test_a_failed_setup_never_poisons_a_persistent_solver(backend: str) -> None:
    al = Allocator(backend)
    bad = _problem(np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]]), np.array([1.0, 1.0]), -2, 2)
    _check_honest(backend, bad, al.solve(bad))
    good = _problem(np.array([[1.0, 0.5, 0.2], [0.0, 1.0, 0.3]]), np.array([1.0, 1.0]), -2, 2)
    for _ in range(2):
        res = al.solve(good)
        _check_honest(backend, good, res)
        assert res.status == "optimal", (backend, res.message)


BAD_VALUES = [np.nan, np.inf, -np.inf, 1.0 + 1.0j]


@pytest.mark.parametrize("bad", BAD_VALUES)
@pytest.mark.parametrize("field", ["effectiveness", "wrench", "weights", "priority_weights"])
def test_problem_refuses_bad_values(field: str, bad: complex) -> None:
    args: dict[str, object] = {
        "effectiveness": G.astype(complex),
        "wrench": W.astype(complex),
        "weights": np.ones(4, dtype=complex),
        "priority_weights": np.ones(3, dtype=complex),
    }
    for k in args:
        args[k] = np.real(args[k])  # type: ignore[arg-type]
    arr = np.array(args[field], dtype=complex)
    arr.flat[1] = bad
    args[field] = arr if np.iscomplexobj(bad) else np.real(arr)
    with pytest.raises(ProblemError, match=field):
        AllocationProblem(**args)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("lo", "hi", "match"),
    [
        (np.inf, 1.0, "lower"),
        (-1.0, -np.inf, "upper"),
        (np.nan, 1.0, "NaN"),
        (-1.0, 1.0 + 2j, "complex"),
        (2.0, 1.0, "lower 2.0 > upper 1.0"),
        ([[1.0]], 2.0, "1-D"),
        ("a", 1.0, "expected numbers, got strings"),
    ],
)
def test_limits_refuse_bad_bounds(lo: object, hi: object, match: str) -> None:
    with pytest.raises(ProblemError, match=match):
        Limits(lo, hi)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("effectiveness", np.full((3, 4), np.nan)),
        ("effectiveness", G + 0j),
        ("wrench", np.array([1.0, np.inf, 0.0])),
        ("wrench", np.array([1.0, 1.0, 0.5 + 1j])),
        ("weights", np.array([1.0, -0.5, 1.0, 1.0])),
        ("weights", np.array([1.0, np.nan, 1.0, 1.0])),
        ("weights", np.zeros(4)),
        ("lower", np.array([np.inf, -1.0, -1.0, -1.0])),
        ("upper", np.array([1.0, -np.inf, 1.0, 1.0])),
        ("lower", np.array([np.nan, -1.0, -1.0, -1.0])),
        ("upper", np.array([1.0, 1.0, 1.0, 1.0 + 1j])),
        ("priority_weights", np.array([1.0, -1.0, 1.0])),
        ("effectiveness", "Γ"),
        ("effectiveness", None),
    ],
)
def test_solve_arrays_refuses_bad_values(backend: str, field: str, value: object) -> None:
    args: dict[str, object] = {
        "effectiveness": G.copy(),
        "wrench": W.copy(),
        "weights": np.ones(4),
        "lower": np.full(4, -2.0),
        "upper": np.full(4, 2.0),
        "priority_weights": None,
    }
    args[field] = value
    al = Allocator(backend)
    with pytest.raises(ProblemError, match=field.split("_")[0]):
        al.solve_arrays(**args)  # type: ignore[arg-type]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(
    ("shapes", "field"),
    [
        (((3,), (3,), (4,)), "shape"),
        (((3, 4), (2,), (4,)), "shape"),
        (((3, 4), (3,), (3,)), "shape"),
        (((3, 4, 1), (3,), (4,)), "shape"),
    ],
)
def test_solve_arrays_refuses_wrong_shapes(
    backend: str, shapes: tuple[tuple[int, ...], ...], field: str
) -> None:
    gam, w, d = (np.ones(s) for s in shapes)
    with pytest.raises(ProblemError, match=field):
        Allocator(backend).solve_arrays(gam, w, d, np.full(d.shape, -1.0), np.full(d.shape, 1.0))


@pytest.mark.parametrize("backend", BACKENDS)
def test_solve_arrays_refuses_bound_shapes(backend: str) -> None:
    with pytest.raises(ProblemError, match="lower/upper"):
        Allocator(backend).solve_arrays(G, W, np.ones(4), np.array([-1.0]), np.full(4, 1.0))


@pytest.mark.parametrize("backend", BACKENDS)
def test_unchecked_nan_is_never_verified(backend: str) -> None:
    """``check=False`` is garbage in, garbage out, but never an "optimal" NaN."""
    al = Allocator(backend)
    w = np.array([np.nan, 1.0, 0.5])
    try:
        res = al.solve_arrays(G, w, np.ones(4), np.full(4, -2.0), np.full(4, 2.0), check=False)
    except ProblemError:
        return
    assert not (res.status == "optimal" and not np.isfinite(res.currents).all())
    assert "verified" not in res.message


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"backend": None}, allocator.BackendNotFound),
        ({"backend": 5}, allocator.BackendNotFound),
        ({"backend": "nope"}, allocator.BackendNotFound),
        ({"mode": "fast"}, ProblemError),
        ({"gamma": None}, ProblemError),
        ({"gamma": "1e6"}, ProblemError),
        ({"gamma": -1.0}, ProblemError),
        ({"gamma": np.inf}, ProblemError),
    ],
)
def test_allocator_options_are_checked(kwargs: dict[str, object], error: type) -> None:
    prob = _problem(G, W, -2.0, 2.0)
    args = {"backend": "closed-form", **kwargs}
    with pytest.raises(error):
        allocator.allocate(prob, **args)  # type: ignore[arg-type]


def test_problem_refuses_a_non_limits_object() -> None:
    with pytest.raises(ProblemError, match="limits"):
        AllocationProblem(G, W, limits={"lower": -1})  # type: ignore[arg-type]


CONES = [b for b in CONSTRAINED if b in ("clarabel", "cvxpy") or b.startswith("cvxpy:")]


@pytest.mark.parametrize("backend", CONES)
@pytest.mark.parametrize(
    ("name", "gam", "w", "p_max"),
    [
        ("duplicate_rows_generous", [[1.0, 1.0, 0.5], [1.0, 1.0, 0.5]], [1.0, 1.0], 10.0),
        ("duplicate_rows_binding", [[1.0, 1.0, 0.5], [1.0, 1.0, 0.5]], [1.0, 1.0], 0.5),
        ("zero_row_inconsistent", [[1.0, 0.5, 0.0], [0.0, 0.0, 0.0]], [1.0, 1.0], 10.0),
        ("zero_gamma", [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [1.0, 1.0], 10.0),
    ],
)
def test_power_limit_with_rank_deficient_gamma(
    backend: str, name: str, gam: list[list[float]], w: list[float], p_max: float
) -> None:
    """Once a LinAlgError (clarabel, cvxpy): the cone with a rank-deficient Γ."""
    g, ww = np.array(gam), np.array(w)
    r = np.ones(3)
    prob = AllocationProblem(g, ww, limits=Limits(-5.0, 5.0, resistance=r, max_power=p_max))
    res = Allocator(backend).solve(prob)
    assert res.status in ("optimal", "wrench_limited"), (backend, res.message)
    i = res.currents
    assert float(r @ i**2) <= p_max * (1 + 1e-6)
    if name == "duplicate_rows_generous":
        # Γi = w is one equation: the least-norm solution, inside the cone
        np.testing.assert_allclose(i, np.linalg.pinv(g) @ ww, atol=1e-6)
        assert res.status == "optimal"
    if name == "duplicate_rows_binding":
        # 1 = (1, 1, 0.5)·i needs Σ i² ≥ 1/2.25 = 0.444 < 0.5: reachable, cone inactive
        np.testing.assert_allclose(i, np.linalg.pinv(g) @ ww, atol=1e-6)
    if name == "zero_gamma":
        np.testing.assert_allclose(i, 0.0, atol=1e-9)
        assert res.status == "wrench_limited"
