"""The compiled one-sample step of the 6-DOF planar plan (issue 27).

Oracle: the same plan on the numpy path (``compiled = False``), whose Γ, schedule and
eq. 16 are checked against independent truth elsewhere (test_planar.py,
test_planar_one_pose.py). Every case counts the kernel's ``step_into`` calls, so that a
pass means the compiled call was taken; the answer, the status, the previous currents,
the lazy problem and every typed error must be the numpy path's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import allocator
from allocator import Plan
from plants.maglev.compiled import cache_dir, compiler
from plants.maglev.planar.actuator import PlanarMaglevActuator
from tests.kernel_checks import CountedStep, errors_match

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")

ACT = PlanarMaglevActuator()
P = ACT.params
W = np.array([0.0, 0.0, P.mass * 9.81, 0.0, 0.0, 0.0])
(X0, X1), (Y0, Y1) = ACT.schedule().stroke


def _pose(fx: float, fy: float, gap: float | None = None, rot: tuple[float, ...] = (0, 0, 0)):
    return np.array(
        [X0 + (X1 - X0) * fx, Y0 + (Y1 - Y0) * fy, float(P.gap if gap is None else gap), *rot]
    )


def _pair() -> tuple[Plan, Plan, CountedStep]:
    fast = ACT.plan()
    fast.compiled = True  # built at the first step (explicitly asked for)
    fast.step(W, _pose(0.5, 0.5))
    assert fast._k1 is not None, "the compiled one-sample call was not set up"
    spy = CountedStep(fast._k1)
    fast._k1 = spy
    slow = ACT.plan()
    slow.compiled = False
    return fast, slow, spy


def test_random_poses_agree_with_the_numpy_step() -> None:
    fast, slow, spy = _pair()
    rng = np.random.default_rng(21)
    for _ in range(150):
        rot = tuple(rng.uniform(-2e-3, 2e-3, 3)) if rng.random() < 0.5 else (0.0, 0.0, 0.0)
        pose = _pose(
            rng.uniform(0.02, 0.98), rng.uniform(0.02, 0.98), rng.uniform(0.6e-3, 2e-3), rot
        )
        w = W + rng.normal(0, 5, 6) * np.array([1, 1, 1, 0.01, 0.01, 0.01])
        a, b = fast.step(w, pose), slow.step(w, pose)
        assert a.status == b.status == "optimal"
        scale = max(1.0, float(np.abs(b.currents).max()))
        np.testing.assert_allclose(a.currents, b.currents, rtol=0, atol=1e-12 * scale)
        assert a.backend == b.backend and a.iterations == b.iterations and a.extras == b.extras
        np.testing.assert_allclose(fast.previous, slow.previous, rtol=0, atol=1e-12 * scale)
        # the lazy problem is the numpy step's, and the demand is met on it
        for field in ("effectiveness", "wrench", "weights", "lower", "upper"):
            np.testing.assert_array_equal(getattr(a.problem, field), getattr(b.problem, field))
        pa = a.problem
        assert np.abs(pa.effectiveness @ a.currents - w).max() <= 1e-9 * np.abs(w).max()
    assert len(spy.codes) == 150 and set(spy.codes) == {0}


def test_outside_the_stroke_and_non_finite_inputs_are_the_same_typed_errors() -> None:
    fast, slow, spy = _pair()
    for pose in (_pose(-0.1, 0.5), _pose(0.5, 1.2), _pose(2.0, 2.0)):
        assert issubclass(errors_match(fast, slow, W, pose), allocator.OutOfStroke)
    for k in range(6):
        bad = _pose(0.5, 0.5)
        bad[k] = np.nan
        errors_match(fast, slow, W, bad)
        w = W.copy()
        w[k] = np.inf
        errors_match(fast, slow, w, _pose(0.5, 0.5))
    assert spy.codes and 0 not in spy.codes  # the kernel refused each; numpy worded it


def test_a_bounded_or_constrained_plan_never_takes_the_kernel() -> None:
    for plan in (
        ACT.plan(limits=allocator.Limits(-5.0, 5.0)),
        ACT.plan("daqp", amplifier=ACT.amplifier()),
    ):
        plan.compiled = True
        plan.step(W, _pose(0.4, 0.6))
        assert plan._k1 is None


def test_the_default_policy_never_compiles_on_a_step(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Any
) -> None:
    """compiled=None: a step takes a kernel the cache has (after _COMPILED_MIN steps),
    never builds one."""
    from allocator._plan_kernel import _COMPILED_MIN
    from plants.maglev import compiled

    monkeypatch.setenv("COILBENCH_CACHE", str(tmp_path / "empty-cache"))
    monkeypatch.setattr(compiled, "_KERNELS", {})
    built: list[object] = []
    real_build = compiled.build
    monkeypatch.setattr(compiled, "_build", lambda src: built.append(src) or real_build(src))
    pose = _pose(0.5, 0.5)
    plan = ACT.plan()
    for _ in range(_COMPILED_MIN + 3):
        plan.step(W, pose)
    assert plan._k1 is None and built == [] and not list(cache_dir().glob("*.so"))
    warm = ACT.plan()
    warm.compiled = True
    warm.step(W, pose)
    assert len(built) == 1 and warm._k1 is not None
    other = ACT.plan()
    for j in range(_COMPILED_MIN + 2):
        other.step(W, pose)
        if j < _COMPILED_MIN - 2:
            assert other._k1 is None
    assert other._k1 is not None and len(built) == 1
