"""docs/developing.md's recipes, followed in the test folder alone.

"Add an effectiveness model" and "Add a coil schedule": a rotary toy actuator of 8
coils on a ring (pose: the rotor angle φ; wrench: torque and radial force) and a window
of 4 coils that fades its outer coils in and out. "Add a backend": see
``tests/recipe_backend.py`` (registered here under a test-only name).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

import allocator
from allocator import AllocationProblem, Limits, Plan, ProblemError

N_COILS = 8
PITCH = 2 * math.pi / N_COILS  # [rad] between coil axes


# ---- recipe "Add an effectiveness model" ------------------------------------------------
def _entries(phi: Any, theta: Any, k_t: float, k_r: float, sin: Any, cos: Any) -> tuple[Any, Any]:
    """Torque [N·m/A] and radial force [N/A] of a coil at θ for rotor angle φ: the one formula.

    Elementwise only, so that numpy arrays and Python floats both run it (step 4).
    """
    return k_t * sin(phi - theta), k_r * cos(phi - theta)


class RingModel:
    """Γ of 8 coils on a ring: τ_k = K_t sin(φ − θ_k), F_r,k = K_r cos(φ − θ_k)."""

    n_coils, n_dof, pose_size = N_COILS, 2, 1

    def __init__(self, k_t: float = 0.05, k_r: float = 2.0) -> None:
        self.k_t, self.k_r = k_t, k_r  # [N·m/A], [N/A]: estimates for the test
        self.theta = np.arange(N_COILS) * PITCH  # coil axes [rad]

    def effectiveness(self, poses: np.ndarray, coils: np.ndarray) -> np.ndarray:
        phi = poses[:, 0]
        if not (np.abs(phi) <= 100.0).all():  # step 2: the model's own domain
            j = int(np.argmax(~(np.abs(phi) <= 100.0)))
            raise ProblemError(f"poses[{j}]: rotor angle {phi[j]} rad beyond ±100 rad")
        tq, fr = _entries(phi[:, None], self.theta[coils], self.k_t, self.k_r, np.sin, np.cos)
        return np.stack((tq, fr), axis=1)  # (k, 2, a)


# ---- recipe "Add a coil schedule" --------------------------------------------------------
class RingWindow:
    """4 adjacent coils around φ; the two outer ones fade with a raised cosine."""

    n_active = 4
    stroke = (-math.pi, math.pi)  # one pose coordinate: the pair itself

    def contains(self, poses: np.ndarray) -> np.ndarray:
        phi = poses[:, 0]
        return (phi >= -math.pi) & (phi <= math.pi)

    def active(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        phi = poses[:, 0]
        base = np.floor(phi / PITCH)  # the window [base, base + 1) pitches
        r = phi / PITCH - base  # in [0, 1)
        first = base.astype(np.intp) - 1
        coils = (first[:, None] + np.arange(4)) % N_COILS
        c = np.cos(np.pi * r)
        d = np.ones((phi.shape[0], 4))
        d[:, 0], d[:, 3] = 0.5 + 0.5 * c, 0.5 - 0.5 * c  # leaving / joining coil
        return coils, d


def _reference(model: RingModel, sched: RingWindow, w: np.ndarray, phi: float, **kw: Any) -> Any:
    """The same sample as one plain problem over all 8 coils."""
    pose = np.array([[phi]])
    coils, d_act = sched.active(pose)
    d = np.zeros(N_COILS)
    d[coils[0]] = d_act[0]
    gam = model.effectiveness(pose, np.arange(N_COILS)[None, :])[0]
    return allocator.allocate(AllocationProblem(gam, w, d, **kw))


def test_recipe_model_and_schedule_run_through_a_plan() -> None:
    model, sched = RingModel(), RingWindow()
    plan = Plan(model, sched)
    w = np.array([0.02, 1.0])  # 0.02 N·m, 1 N
    phis = np.linspace(-math.pi, math.pi, 721)
    path = plan.run(np.tile(w, (phis.size, 1)), phis[:, None])
    assert (path.status == "optimal").all()
    assert np.abs(path.wrench_error).max() < 1e-12
    for j in range(0, phis.size, 37):
        ref = _reference(model, sched, w, float(phis[j]))
        np.testing.assert_allclose(path.currents[j], ref.currents, atol=1e-12, rtol=0)
        np.testing.assert_allclose(plan.step(w, phis[j : j + 1]).currents, ref.currents, atol=1e-12)
    # the fading makes the currents continuous across every switch of the window
    assert np.abs(np.diff(path.currents, axis=0)).max() < 0.05 * np.abs(path.currents).max()


def test_recipe_model_refuses_its_out_of_domain_poses_and_the_schedule_its_stroke() -> None:
    plan = Plan(RingModel(), RingWindow())
    with pytest.raises(allocator.OutOfStroke, match="pose"):
        plan.step(np.array([0.0, 1.0]), np.array([4.0]))


def test_recipe_with_limits_on_a_constrained_backend() -> None:
    if "daqp" not in allocator.available_backends():
        pytest.skip("daqp is not installed")
    model, sched = RingModel(), RingWindow()
    box = Limits(-0.4, 0.4)
    plan = Plan(model, sched, "daqp", limits=box)
    w = np.array([0.02, 1.0])
    for phi in np.linspace(-3.0, 3.0, 25):
        res = plan.step(w, np.array([phi]))
        pose = np.array([[phi]])
        coils, d_act = sched.active(pose)
        d = np.zeros(N_COILS)
        d[coils[0]] = d_act[0]
        gam = model.effectiveness(pose, np.arange(N_COILS)[None, :])[0]
        ref = allocator.allocate(AllocationProblem(gam, w, d, limits=box), backend="daqp")
        assert res.status == ref.status
        np.testing.assert_allclose(res.currents, ref.currents, atol=1e-9, rtol=0)
