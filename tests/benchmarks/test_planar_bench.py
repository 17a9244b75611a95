"""The planar speed benchmark measures what it says (its figures are never asserted)."""

from __future__ import annotations

import numpy as np

from benchmarks.solvers.planar_targets import (
    PLANAR_GOALS,
    _Sheet,
    planar_numpy_batch,
    planar_numpy_sample,
    planar_targets,
    planar_targets_section,
)
from plants import PlanarMaglevActuator


def test_the_numpy_baselines_compute_the_plans_currents() -> None:
    """The baselines are §3.2-3.3 written anew: they must agree with the plan."""
    act = PlanarMaglevActuator()
    sheet = _Sheet(act)
    w = np.array([3.0, -2.0, 80.0, 0.1, -0.2, 0.3])
    xs, ys = np.array([0.01, -0.09, 0.05]), np.array([0.02, 0.05, -0.05])
    poses = np.column_stack([xs, ys, np.full(3, 1e-3), np.zeros((3, 3))])
    ref = act.plan().run(np.tile(w, (3, 1)), poses).currents
    for j in range(3):
        coils, gam, _d, i = planar_numpy_sample(sheet, w, xs[j], ys[j], 1e-3)
        full = np.zeros(84)
        full[coils] = i
        np.testing.assert_allclose(full, ref[j], rtol=0, atol=1e-12)
        np.testing.assert_allclose(gam, act.effectiveness(poses[j])[:, coils], atol=1e-12)
    batch = planar_numpy_batch(sheet, np.tile(w, (3, 1)), xs, ys, 1e-3)
    np.testing.assert_allclose(batch, ref, rtol=0, atol=1e-12)


def test_the_planar_targets_report_their_keys() -> None:
    out = planar_targets(quick=True)
    for key in PLANAR_GOALS:
        assert key in out and out[key] > 0.0
        assert key in out["met"]
    assert "planar_plan_step" in out["timings"]
    text = planar_targets_section({"planar_targets": out})
    assert "planar_step_ratio" in text and "250 µs" in text
