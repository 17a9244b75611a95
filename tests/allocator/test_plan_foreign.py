"""A model no module of the project knows, through the engine (issue: one commutation engine).

A toy 6-DOF actuator: Γ (6 × 12) fixed but random, smooth in a 2-D pose (x, y); its
12 coils form a 4 × 3 grid and a 2-D window schedule energises the two grid rows
nearest to y (8 coils) with weights that fade in y and vary smoothly in x. Every
installed backend runs it through :meth:`allocator.Plan.step` and
:meth:`allocator.Plan.run` with a box, the amplifier's peak box and a slew window, and
each sample must equal a direct :func:`allocator.allocate` of the same Γ, weights and
box (built here from the public limit functions), with the same backend.
"""

from __future__ import annotations

import numpy as np
import pytest

import allocator
from allocator import AllocationProblem, Limits, Plan
from allocator.limits import Amplifier, slew_window

#: Backends whose answers are exact (active-set or closed form): to 1e-9 A.
EXACT = ("closed-form", "daqp", "qpsolvers:daqp", "qpsolvers:quadprog")
#: The documented tolerance of the others [A] (docs/constrained.md).
TOL = 1e-6

COLS, ROWS = 4, 3
PEAK, SUPPLY, R, L, DT = 1.5, 40.0, 1.0, 2e-3, 1e-4


class ToyModel:
    """Γ(x, y) = A + B sin(x) + C cos(0.7 y) + E sin(x + y): 6 × 12, smooth."""

    n_coils, n_dof, pose_size = 12, 6, 2

    def __init__(self, seed: int = 7) -> None:
        rng = np.random.default_rng(seed)
        self.a, self.b, self.c, self.e = (rng.normal(size=(6, 12)) for _ in range(4))
        self.a += 3.0 * np.eye(6, 12)  # keep every window well conditioned

    def full(self, pose: np.ndarray) -> np.ndarray:
        x, y = float(pose[0]), float(pose[1])
        return (
            self.a
            + 0.3 * self.b * np.sin(x)
            + 0.3 * self.c * np.cos(0.7 * y)
            + (0.2 * self.e * np.sin(x + y))
        )

    def effectiveness(self, poses: np.ndarray, coils: np.ndarray) -> np.ndarray:
        x, y = poses[:, 0, None, None], poses[:, 1, None, None]
        g = self.a + 0.3 * self.b * np.sin(x) + 0.3 * self.c * np.cos(0.7 * y)
        g = g + 0.2 * self.e * np.sin(x + y)
        idx = np.broadcast_to(coils[:, None, :], (coils.shape[0], 6, coils.shape[1]))
        return np.take_along_axis(g, idx, axis=2)


class GridWindow:
    """Rows ``r, r+1`` (r = floor(y)) of a 4 × 3 coil grid: 8 coils, 2-D weights."""

    n_active = 8
    stroke = ((0.0, 3.0), (0.0, 2.0))

    def contains(self, poses: np.ndarray) -> np.ndarray:
        x, y = poses[:, 0], poses[:, 1]
        return (x >= 0.0) & (x <= 3.0) & (y >= 0.0) & (y <= 2.0)

    def active(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, y = poses[:, 0], poses[:, 1]
        r = np.minimum(np.floor(y), ROWS - 2).astype(np.intp)
        cw = np.cos(np.pi * (y - r))
        row_w = np.stack((0.6 + 0.4 * cw, 0.6 - 0.4 * cw), axis=1)  # (k, 2), in [0.2, 1]
        col_w = 0.8 + 0.2 * np.cos(x[:, None] - np.arange(COLS))  # (k, 4), in [0.6, 1]
        coils = (r[:, None, None] + np.arange(2)[None, :, None]) * COLS + np.arange(COLS)
        d = row_w[:, :, None] * col_w[:, None, :]
        return coils.reshape(-1, 8), d.reshape(-1, 8)


def _path(k: int = 24) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 1.0, k)
    poses = np.stack((0.3 + 2.4 * t, 0.2 + 1.6 * t), axis=1)  # crosses y = 1 (a switch)
    w = np.stack(
        [np.array([2.0, -1.0, 1.5, 0.5, -0.3, 0.8]) * (1 + 0.5 * np.sin(6 * s)) for s in t]
    )
    w[k // 2 :] *= 1.6  # a demand jump the slew window limits
    vel = 0.05 * np.stack([np.ones(6) * np.cos(3 * s) for s in t])
    return w, poses, vel


def _direct(
    model: ToyModel,
    sched: GridWindow,
    backend: str,
    w: np.ndarray,
    pose: np.ndarray,
    nu: np.ndarray,
    prev: np.ndarray | None,
) -> allocator.AllocationResult:
    """The same sample as a plain problem over all 12 coils (no engine involved)."""
    gam = model.full(pose)
    coils, d_act = sched.active(pose[None])
    d = np.zeros(12)
    d[coils[0]] = d_act[0]
    lo, hi = np.full(12, -1.2), np.full(12, 1.2)  # the box
    cap = d * PEAK  # the amplifier's peak box, scaled by the weight
    lo, hi = np.maximum(lo, -cap), np.minimum(hi, cap)
    if prev is not None:
        slo, shi = slew_window(prev, DT, SUPPLY, R, L, gam.T @ nu)
        assert (np.maximum(lo, slo) <= np.minimum(hi, shi)).all(), "the test path must not override"
        lo, hi = np.maximum(lo, slo), np.minimum(hi, shi)
    prob = AllocationProblem(gam, w, d, limits=Limits(lo, hi))
    return allocator.allocate(prob, backend=backend)


@pytest.mark.parametrize("backend", allocator.available_backends())
def test_a_foreign_6dof_model_runs_through_plan_step_and_run(backend: str) -> None:
    model, sched = ToyModel(), GridWindow()
    amp = Amplifier(PEAK, SUPPLY, R, L)
    box = Limits(-1.2, 1.2)
    tol = 1e-9 if backend in EXACT else TOL
    w, poses, vel = _path()
    plan = Plan(model, sched, backend, limits=box, amplifier=amp, dt=DT)
    prev = None
    statuses = []
    for j in range(w.shape[0]):
        res = plan.step(w[j], poses[j], vel[j])
        ref = _direct(model, sched, backend, w[j], poses[j], vel[j], prev)
        assert res.status == ref.status, (j, res.message, ref.message)
        np.testing.assert_allclose(res.currents, ref.currents, atol=tol, rtol=0, err_msg=str(j))
        np.testing.assert_allclose(res.wrench_error, ref.wrench_error, atol=50 * tol, rtol=0)
        statuses.append(res.status)
        prev = res.currents
    assert "optimal" in statuses
    if backend != "closed-form":
        assert "wrench_limited" in statuses  # the jump is out of reach within one sample
    # run: exactly the steps, from a reset plan
    plan.reset()
    path = plan.run(w, poses, vel)
    plan2 = Plan(model, sched, backend, limits=box, amplifier=amp, dt=DT)
    for j in range(w.shape[0]):
        one = plan2.step(w[j], poses[j], vel[j])
        np.testing.assert_allclose(path.currents[j], one.currents, atol=tol, rtol=0)
        assert path.status[j] == one.status
        np.testing.assert_allclose(path.wrench_error[j], one.wrench_error, atol=50 * tol)
    assert path.ok.tolist() == [s in ("optimal", "wrench_limited") for s in path.status]


def test_the_unbounded_closed_form_run_and_table_equal_allocate() -> None:
    model, sched = ToyModel(), GridWindow()
    plan = Plan(model, sched)
    w, poses, _ = _path()
    path = plan.run(w, poses)
    tables = plan.table(poses)
    for j in range(w.shape[0]):
        coils, d_act = sched.active(poses[j][None])
        d = np.zeros(12)
        d[coils[0]] = d_act[0]
        ref = allocator.allocate(AllocationProblem(model.full(poses[j]), w[j], d))
        np.testing.assert_allclose(path.currents[j], ref.currents, atol=1e-9, rtol=0)
        np.testing.assert_allclose(tables[j] @ w[j], ref.currents, atol=1e-9, rtol=0)
        step = plan.step(w[j], poses[j])
        np.testing.assert_allclose(step.currents, ref.currents, atol=1e-9, rtol=0)
    assert (path.status == "optimal").all()
    assert np.abs(path.wrench_error).max() < 1e-9


def test_a_pose_outside_the_schedule_is_refused() -> None:
    plan = Plan(ToyModel(), GridWindow())
    with pytest.raises(allocator.OutOfStroke, match="pose"):
        plan.step(np.ones(6), np.array([3.5, 1.0]))
    with pytest.raises(allocator.OutOfStroke, match=r"poses\[1\]"):
        plan.run(np.ones((2, 6)), np.array([[1.0, 1.0], [1.0, 2.5]]))
    with pytest.raises(allocator.ProblemError, match="poses"):
        plan.run(np.ones((2, 6)), np.array([[1.0, 1.0], [1.0, np.nan]]))


class _Broken:
    """Wraps the toy model or schedule and breaks one answer."""

    def __init__(self, inner: object, how: str) -> None:
        self.inner, self.how = inner, how
        for name in ("n_coils", "n_dof", "pose_size", "n_active", "stroke"):
            if hasattr(inner, name):
                setattr(self, name, getattr(inner, name))

    def effectiveness(self, poses: np.ndarray, coils: np.ndarray) -> np.ndarray:
        g = self.inner.effectiveness(poses, coils)  # type: ignore[attr-defined]
        if self.how == "shape":
            return g.transpose(0, 2, 1)
        g = g.copy()
        g[0, 0, 0] = np.nan
        return g

    def contains(self, poses: np.ndarray) -> np.ndarray:
        return self.inner.contains(poses)  # type: ignore[attr-defined]

    def active(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        coils, d = self.inner.active(poses)  # type: ignore[attr-defined]
        coils, d = coils.copy(), d.copy()
        if self.how == "index":
            coils[:, -1] = 12
        elif self.how == "weight":
            d[:, 0] = 1.5
        else:
            coils = coils[:, :-1]
        return coils, d


@pytest.mark.parametrize("how", ["shape", "nan"])
def test_a_model_that_answers_nonsense_is_named(how: str) -> None:
    plan = Plan(_Broken(ToyModel(), how), GridWindow())
    w, poses, _ = _path(4)
    with pytest.raises(allocator.ProblemError, match=r"model\.effectiveness"):
        plan.step(w[0], poses[0])
    with pytest.raises(allocator.ProblemError, match=r"model\.effectiveness"):
        plan.run(w, poses)


@pytest.mark.parametrize("how", ["index", "weight", "count"])
def test_a_schedule_that_answers_nonsense_is_named(how: str) -> None:
    plan = Plan(ToyModel(), _Broken(GridWindow(), how))
    w, poses, _ = _path(4)
    with pytest.raises(allocator.ProblemError, match=r"schedule\.active"):
        plan.step(w[0], poses[0])
    with pytest.raises(allocator.ProblemError, match=r"schedule\.active"):
        plan.table(poses)
