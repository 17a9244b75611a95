"""Bad input gets a typed error that names the field, never a silent wrong answer."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

import allocator
from allocator import AllocationProblem, Limits, ProblemError, allocate_batch

G = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"effectiveness": [[1.0, math.nan, 0.0], [0, 1, 1]], "wrench": [1, 1]},
            r"effectiveness: NaN at index \(0, 1\)",
        ),
        (
            {"effectiveness": [[1.0, math.inf, 0.0], [0, 1, 1]], "wrench": [1, 1]},
            "effectiveness: infinite",
        ),
        (
            {"effectiveness": [1.0, 2.0], "wrench": [1]},
            r"effectiveness: expected shape \(any, any\), got \(2,\)",
        ),
        (
            {"effectiveness": G, "wrench": [1.0, 2.0, 3.0]},
            r"wrench: expected shape \(2,\), got \(3,\)",
        ),
        ({"effectiveness": G, "wrench": [1.0, math.nan]}, "wrench: NaN"),
        (
            {"effectiveness": G, "wrench": [1, 1], "weights": [1.0, -0.1, 1.0]},
            r"weights: .*\[0, 1\].*-0.1",
        ),
        ({"effectiveness": G, "wrench": [1, 1], "weights": [1.0, 1.5, 1.0]}, r"weights: .*1.5"),
        (
            {"effectiveness": G, "wrench": [1, 1], "weights": [0.0, 0.0, 0.0]},
            "weights: all weights are zero",
        ),
        (
            {"effectiveness": G, "wrench": [1, 1], "weights": [1.0, 1.0]},
            r"weights: expected shape \(3,\)",
        ),
        (
            {"effectiveness": G, "wrench": [1, 1], "priority_weights": [1.0, 0.0]},
            "priority_weights: .*> 0",
        ),
        (
            {"effectiveness": G, "wrench": [1, 1], "limits": (0, 1)},
            "limits: expected allocator.Limits",
        ),
        (
            {"effectiveness": G, "wrench": [1, 1], "limits": Limits([0, 0], [1, 1])},
            r"limits.lower: expected 3 entries",
        ),
        (
            {"effectiveness": np.zeros((0, 3)), "wrench": []},
            "effectiveness: needs at least one row",
        ),
        ({"effectiveness": G, "wrench": "abc"}, "wrench: expected numbers, got strings"),
    ],
)
def test_problem_errors_name_the_field(kwargs, match):
    with pytest.raises(ProblemError, match=match):
        AllocationProblem(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"lower": [0.0, math.nan]}, "limits.lower: NaN"),
        ({"lower": [1.0, 0.0], "upper": [0.5, 1.0]}, "lower 1.0 > upper 0.5 for coil 0"),
        ({"lower": [math.inf]}, r"limits.lower: \+inf"),
        ({"upper": [-math.inf]}, "limits.upper: -inf"),
        ({"max_power": 10.0}, "needs limits.resistance"),
        ({"resistance": [1.0, -1.0], "max_power": 1.0}, "limits.resistance: must be > 0"),
        ({"resistance": [1.0], "max_power": -1.0}, "limits.max_power"),
    ],
)
def test_limits_errors(kwargs, match):
    with pytest.raises(ProblemError, match=match):
        Limits(**kwargs)


def test_infinite_bounds_mean_no_bound():
    p = AllocationProblem(G, [1, 1], limits=Limits([-np.inf] * 3, [np.inf, 2.0, np.inf]))
    assert p.upper[1] == 2.0 and np.isneginf(p.lower).all()


def test_forced_zero_coil_bounds_must_admit_zero():
    with pytest.raises(ProblemError, match="coil 1 has weight 0"):
        AllocationProblem(G, [1, 1], [1.0, 0.0, 1.0], limits=Limits([-1, 0.5, -1], [1, 1, 1]))


def test_infeasible_power_limit_raises():
    lim = Limits([1.0, 1.0, 1.0], [2.0, 2.0, 2.0], resistance=[1.0, 1.0, 1.0], max_power=2.0)
    with pytest.raises(ProblemError, match="no feasible point"):
        AllocationProblem(G, [1, 1], limits=lim)


def test_problem_is_immutable_and_copies_input():
    g = G.copy()
    p = AllocationProblem(g, [1, 1])
    g[0, 0] = 99.0
    assert p.effectiveness[0, 0] == 1.0
    with pytest.raises(ValueError):
        p.effectiveness[0, 0] = 2.0


def test_batch_shape_errors():
    with pytest.raises(ProblemError, match=r"effectiveness: expected shape \(4, 2, n\)"):
        allocate_batch(np.ones((3, 2, 5)), np.ones((4, 2)))
    with pytest.raises(ProblemError, match=r"weights: expected shape"):
        allocate_batch(np.ones((2, 5)), np.ones((4, 2)), np.ones(4))
    with pytest.raises(ProblemError, match="weights: all weights of sample 0"):
        allocate_batch(np.ones((2, 5)), np.ones((4, 2)), np.zeros((4, 5)))
    with pytest.raises(ProblemError, match="wrench: NaN"):
        allocate_batch(np.ones((2, 5)), np.full((4, 2), np.nan))


def test_unknown_backend_and_mode():
    p = AllocationProblem(G, [1, 1])
    with pytest.raises(allocator.BackendNotFound, match="unknown"):
        allocator.allocate(p, backend="nope")
    with pytest.raises(ProblemError, match="mode"):
        allocator.allocate(p, mode="fastest")
    with pytest.raises(ProblemError, match="gamma"):
        allocator.allocate(p, gamma=-1.0)


def test_error_hierarchy():
    for cls in (
        allocator.ProblemError,
        allocator.BackendNotFound,
        allocator.UnsupportedLimit,
        allocator.SingularProblem,
        allocator.OutOfStroke,
        allocator.SolverError,
    ):
        assert issubclass(cls, allocator.AllocatorError)
    assert issubclass(allocator.ProblemError, ValueError)
    assert issubclass(allocator.BackendNotFound, ImportError)


def test_import_allocator_is_light():
    code = (
        "import sys, allocator, allocator.commutation\n"
        "heavy = [m for m in ('scipy', 'osqp', 'clarabel', 'daqp', 'cvxpy', 'qpsolvers', "
        "'matplotlib', 'plants') if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
