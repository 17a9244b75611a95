"""Property: a random foreign model and schedule through Plan equal a direct allocate.

hypothesis draws a model no module knows (m = 1..4 wrench components, n coils, Γ(x) a
random smooth m × n function of a 1-D pose) and a schedule over it: per unit interval of
the pose, ``a`` distinct coils in random order (some of them padded with weight 0),
weights that vary smoothly with the pose, with or without the one-pose forms
(``effectiveness_at``, ``contains_at``, ``active_at``). At each drawn pose,
:meth:`allocator.Plan.step`, :meth:`~allocator.Plan.run` and :meth:`~allocator.Plan.table`
must equal :func:`allocator.allocate` of the same sub-problem (Γ of the active coils,
their weights; built here from the model's full Γ, not through the engine), with every
other coil exactly 0; and with a box on DAQP, the same status and currents.

Fixed thresholds: 1e-8 of the current scale for the closed form, 1e-7 for DAQP, on
sub-problems whose weighted Gram matrix Γ_A D_A Γ_Aᵀ has a condition number below 1e6
(``assume``: a near-singular draw is not this property's subject; tests/allocator/test_degenerate.py
covers those).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

import allocator
from allocator import AllocationProblem, Limits, Plan


class RandomModel:
    """Γ(x) = G0 + 0.3 G1 sin x + 0.2 G2 cos 2x, each G an m × n normal draw."""

    pose_size = 1

    def __init__(self, rng: np.random.Generator, m: int, n: int) -> None:
        self.n_dof, self.n_coils = m, n
        self.g = rng.normal(size=(3, m, n)) * 10.0 ** rng.uniform(-2, 2, size=(1, m, 1))

    def full(self, x: float) -> np.ndarray:
        g0, g1, g2 = self.g
        return g0 + 0.3 * g1 * math.sin(x) + 0.2 * g2 * math.cos(2 * x)

    def effectiveness(self, poses: np.ndarray, coils: np.ndarray) -> np.ndarray:
        x = poses[:, 0, None, None]
        g0, g1, g2 = self.g
        g = g0 + 0.3 * g1 * np.sin(x) + 0.2 * g2 * np.cos(2 * x)  # (k, m, n)
        idx = np.broadcast_to(coils[:, None, :], (coils.shape[0], self.n_dof, coils.shape[1]))
        return np.take_along_axis(g, idx, axis=2)


class RandomModelAt(RandomModel):
    """With the one-pose form, on Python floats."""

    def effectiveness_at(self, pose: tuple[float, ...], coils: tuple[int, ...]) -> list[Any]:
        g = self.full(pose[0])
        return [tuple(float(v) for v in g[:, k]) for k in coils]


class RandomSchedule:
    """Interval j = floor(x) of [0, bins] energises its own a distinct coils."""

    def __init__(self, rng: np.random.Generator, n: int, m: int, a: int, bins: int) -> None:
        self.n_active, self.bins = a, bins
        self.stroke = (0.0, float(bins))
        self.sets = np.stack([rng.permutation(n)[:a] for _ in range(bins)])  # (bins, a)
        base = rng.uniform(0.2, 1.0, size=(bins, a))
        for j in range(bins):  # pad: weight 0 on up to a - m coils, at least m stay > 0
            base[j, rng.permutation(a)[: int(rng.integers(0, a - m + 1))]] = 0.0
        self.base = base

    def contains(self, poses: np.ndarray) -> np.ndarray:
        x = poses[:, 0]
        return (x >= 0.0) & (x <= self.bins)

    def active(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = poses[:, 0]
        j = np.clip(np.floor(x), 0, self.bins - 1).astype(np.intp)
        fade = 0.75 + 0.25 * np.cos(np.pi * (x - j))
        return self.sets[j], self.base[j] * fade[:, None]


class RandomScheduleAt(RandomSchedule):
    """With the one-pose forms."""

    def contains_at(self, pose: tuple[float, ...]) -> bool:
        return bool(0.0 <= pose[0] <= self.bins)

    def active_at(self, pose: tuple[float, ...]) -> tuple[tuple[int, ...], list[float]]:
        c, d = self.active(np.array([pose]))
        return tuple(int(v) for v in c[0]), d[0].tolist()


@dataclass
class Case:
    model: RandomModel
    sched: RandomSchedule
    poses: np.ndarray  # (k, 1)
    wrenches: np.ndarray  # (k, m)
    box: tuple[np.ndarray, np.ndarray]  # a box that admits 0 for every coil


@st.composite
def cases(draw: st.DrawFn) -> Case:
    seed = draw(st.integers(0, 2**32 - 1))
    m = draw(st.integers(1, 4))
    n = draw(st.integers(m + 1, 10))
    a = draw(st.integers(m, n))
    bins = draw(st.integers(1, 4))
    one_pose = draw(st.booleans())
    k = draw(st.integers(1, 6))
    rng = np.random.default_rng(seed)
    model = (RandomModelAt if one_pose else RandomModel)(rng, m, n)
    sched = (RandomScheduleAt if one_pose else RandomSchedule)(rng, n, m, a, bins)
    poses = rng.uniform(0.0, bins, size=(k, 1))
    poses[0, 0] = float(draw(st.integers(0, bins)))  # a bin edge (the stroke's ends too)
    wrenches = rng.normal(size=(k, m)) * 10.0 ** rng.uniform(-1, 2)
    lo = -rng.uniform(0.05, 3.0, size=n)
    hi = rng.uniform(0.05, 3.0, size=n)
    return Case(model, sched, poses, wrenches, (lo, hi))


def _sub_problem(case: Case, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Γ_A (m, a), d_A (a,) and the coils A of sample j, from the model's full Γ."""
    x = float(case.poses[j, 0])
    coils, d = RandomSchedule.active(case.sched, case.poses[j : j + 1])
    return case.model.full(x)[:, coils[0]], d[0], coils[0]


def _conditioned(case: Case) -> bool:
    for j in range(case.poses.shape[0]):
        g, d, _ = _sub_problem(case, j)
        if np.linalg.cond((g * d) @ g.T) > 1e6:
            return False
    return True


def _scatter(n: int, coils: np.ndarray, i_a: np.ndarray) -> np.ndarray:
    out = np.zeros(n)
    out[coils] = i_a
    return out


def _assert_close(got: np.ndarray, want: np.ndarray, rel: float, what: str) -> None:
    scale = max(float(np.abs(want).max()), 1e-12)
    assert np.abs(got - want).max() <= rel * scale, (what, got, want)


@settings(max_examples=80, suppress_health_check=[HealthCheck.too_slow])
@given(cases())
def test_a_random_foreign_model_and_schedule_equal_a_direct_allocate(case: Case) -> None:
    assume(_conditioned(case))
    n = case.model.n_coils
    plan = Plan(case.model, case.sched)
    path = plan.run(case.wrenches, case.poses)
    tables = plan.table(case.poses)
    for j, w in enumerate(case.wrenches):
        g, d, coils = _sub_problem(case, j)
        ref = allocator.allocate(AllocationProblem(g, w, d))
        assert ref.status == "optimal"
        want = _scatter(n, coils, ref.currents)
        step = plan.step(w, case.poses[j])
        assert step.status == "optimal" and path.status[j] == "optimal"
        for got, what in (
            (step.currents, "step"),
            (path.currents[j], "run"),
            (tables[j] @ w, "table"),
        ):
            _assert_close(got, want, 1e-8, what)
            assert np.all(got[np.setdiff1d(np.arange(n), coils)] == 0.0), what


@pytest.mark.skipif("daqp" not in allocator.available_backends(), reason="daqp not installed")
@settings(max_examples=50, suppress_health_check=[HealthCheck.too_slow])
@given(cases())
def test_a_random_foreign_model_and_schedule_with_a_box_equal_a_direct_allocate(
    case: Case,
) -> None:
    assume(_conditioned(case))
    n = case.model.n_coils
    lo, hi = case.box
    plan = Plan(case.model, case.sched, "daqp", limits=Limits(lo, hi))
    path = plan.run(case.wrenches, case.poses)
    for j, w in enumerate(case.wrenches):
        g, d, coils = _sub_problem(case, j)
        ref = allocator.allocate(
            AllocationProblem(g, w, d, limits=Limits(lo[coils], hi[coils])), backend="daqp"
        )
        want = _scatter(n, coils, ref.currents)
        step = plan.step(w, case.poses[j])
        assert step.status == ref.status == path.status[j], (step.message, ref.message)
        event(f"status {step.status}")
        assert np.all(want >= lo - 1e-9) and np.all(want <= hi + 1e-9)
        _assert_close(step.currents, want, 1e-7, "step")
        _assert_close(path.currents[j], want, 1e-7, "run")
