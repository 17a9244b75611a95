"""The imperfections of the true maglev plant (issue 24): switches, draws, regression."""

from __future__ import annotations

import numpy as np
import pytest

from allocator.errors import ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.calibration import CalibrationSettings, calibrate
from plants.maglev.measurement import SweepProtocol, measure
from plants.maglev.true import CoilTable, TrueMaglevActuator, shape_basis, shaped_tables
from plants.maglev.true_params import (
    IMPERFECTIONS,
    ImperfectionDraw,
    Imperfections,
    TrueMaglevParameters,
)

STROKE = LinearMaglevActuator().scheme(5).stroke
PROTO = SweepProtocol(step=2e-3)
POSES = (np.linspace(-0.05, 0.05, 41), 2e-3, 1e-3)


def _readings(plant: TrueMaglevActuator) -> np.ndarray:
    return measure(plant, STROKE, PROTO, seed=3).wrench


def test_switches_off_equal_todays_plant() -> None:
    """Every switch off: Γ, the amplifier, the readings and section V equal today's to 1e-12."""
    today = TrueMaglevActuator(seed=1)
    off = TrueMaglevActuator(seed=1, imperfections=Imperfections.none())
    assert off.tables is None
    np.testing.assert_allclose(
        off.effectiveness_many(*POSES), today.effectiveness_many(*POSES), rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(
        off.effectiveness_one(0.01, 2e-3, 1e-3),
        today.effectiveness_one(0.01, 2e-3, 1e-3),
        rtol=0,
        atol=1e-12,
    )
    cmd = np.linspace(-1, 1, 10)[None]
    np.testing.assert_allclose(off.amplifier(cmd), today.amplifier(cmd), rtol=0, atol=1e-15)
    np.testing.assert_allclose(_readings(off), _readings(today), rtol=0, atol=1e-12)
    a, b = calibrate(off, STROKE, seed=2), calibrate(today, STROKE, seed=2)
    np.testing.assert_allclose(a.coil_offsets, b.coil_offsets, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.offset_correction, b.offset_correction, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", list(IMPERFECTIONS))
def test_each_switch_changes_only_its_own_source(name: str) -> None:
    """One imperfection alone moves what it acts on and draws the same values as in 'all'."""
    all_draw = ImperfectionDraw.draw(Imperfections(), 10, 1)
    one = ImperfectionDraw.draw(Imperfections.only(name), 10, 1)
    fields = {
        "coil_shape": ("shape",),
        "load_cell_gain": ("cell_matrix",),
        "load_cell_crosstalk": ("cell_matrix",),
        "load_cell_drift": ("cell_drift",),
        "clearance_reference": ("clearance_error",),
        "sweep_position": ("position_scale",),
        "sweep_tilt": ("sweep_tilt",),
        "amplifier_drift": ("amp_gain_drift", "amp_offset_drift"),
        "magnet_array": ("magnet_remanence", "magnet_angle"),
        "temperature": ("magnet_temperature",),
    }[name]
    none = ImperfectionDraw.draw(Imperfections.none(), 10, 1)
    for f in (
        "shape",
        "cell_drift",
        "clearance_error",
        "position_scale",
        "sweep_tilt",
        "amp_gain_drift",
        "amp_offset_drift",
        "magnet_remanence",
        "magnet_angle",
        "magnet_temperature",
    ):
        v, ref = np.asarray(getattr(one, f)), np.asarray(getattr(none, f))
        if f in fields:
            assert np.any(v != ref), f
            np.testing.assert_array_equal(v, np.asarray(getattr(all_draw, f)))
        else:
            np.testing.assert_array_equal(v, ref)
    eye = np.eye(3)
    diag = np.diag(one.cell_matrix) - 1
    off = one.cell_matrix - np.diag(np.diag(one.cell_matrix))
    assert (np.any(diag != 0)) == (name == "load_cell_gain")
    assert (np.any(off != 0)) == (name == "load_cell_crosstalk")
    if name not in ("load_cell_gain", "load_cell_crosstalk"):
        np.testing.assert_array_equal(one.cell_matrix, eye)
    # what the actuator does: shapes, magnets, temperature and amplifier drift change the
    # operating wrench
    plant = TrueMaglevActuator(seed=1, imperfections=Imperfections.only(name))
    today = TrueMaglevActuator(seed=1)
    cmd = np.tile(np.linspace(-1, 1, 10), (41, 1))
    moved = not np.allclose(
        plant.wrench_many(cmd, *POSES), today.wrench_many(cmd, *POSES), rtol=0, atol=1e-12
    )
    assert moved == (name in ("coil_shape", "amplifier_drift", "magnet_array", "temperature"))
    # what the lab reads: every imperfection but the amplifier drift and the temperature
    # changes the readings; those two do not (they happen after the sweeps)
    reads_moved = not np.allclose(_readings(plant), _readings(today), rtol=0, atol=1e-12)
    assert reads_moved == (name not in ("amplifier_drift", "temperature"))


def test_shape_tables_are_the_exact_coil_to_first_order() -> None:
    """A coil 3 % wider and 3 % taller: the linear combination against a direct build."""
    tp = TrueMaglevParameters()
    p = tp.base
    eps = np.array([[0.03, -0.03, 0.01, 0.1e-3]])
    (t,) = shaped_tables(tp, eps)
    exact = CoilTable(
        tp,
        (tp.coil_height * 0.97, tp.bundle_width * 1.03, p.tau_n + 0.1e-3, tp.active_length * 1.01),
    )
    peak = np.abs(exact.flat).max(axis=1, keepdims=True)
    err = np.abs(t.flat - exact.flat) / peak
    nominal = np.abs(shape_basis(tp)[0] - exact.flat) / peak
    assert err.max() < 2e-3  # second order in 3 %: (0.03)² ≈ 1e-3
    assert nominal.max() > 10 * err.max()  # and the shape really changed the table


def test_shaped_plant_one_and_many_agree() -> None:
    plant = TrueMaglevActuator(seed=4, imperfections=Imperfections.only("coil_shape"))
    assert plant.tables is not None
    many = plant.effectiveness_many(0.013, 1.8e-3, 2e-4)[0]
    np.testing.assert_allclose(plant.effectiveness_one(0.013, 1.8e-3, 2e-4), many, atol=1e-12)


def test_drawn_magnitudes_follow_the_spreads() -> None:
    """Over many coils the drawn shape errors have the stated 1σ (3 %, 1 %, 0.1 mm)."""
    d = ImperfectionDraw.draw(Imperfections(), 4000, 7)
    np.testing.assert_allclose(d.shape.std(axis=0), [0.03, 0.03, 0.01, 0.1e-3], rtol=0.05)
    twice = ImperfectionDraw.draw(Imperfections().scaled(2.0), 4000, 7)
    np.testing.assert_allclose(twice.shape, 2 * d.shape, rtol=1e-12)


def test_bad_imperfections_are_refused() -> None:
    with pytest.raises(ProblemError, match="cell_gain_std"):
        Imperfections(cell_gain_std=-1.0)
    with pytest.raises(ProblemError, match="imperfection"):
        Imperfections.only("current_loop")
    with pytest.raises(ProblemError, match="imperfections"):
        TrueMaglevActuator(imperfections=0.5)  # type: ignore[arg-type]
    with pytest.raises(ProblemError, match="level"):
        Imperfections().scaled(-1.0)


def test_calibration_sees_the_lab() -> None:
    """Section V on a tilted, miscalibrated lab differs from the ideal lab's."""
    cfg = CalibrationSettings(noise=0.0)
    ideal = calibrate(TrueMaglevActuator(seed=1), STROKE, cfg)
    lab = calibrate(
        TrueMaglevActuator(seed=1, imperfections=Imperfections.only("sweep_position")), STROKE, cfg
    )
    assert np.abs(lab.coil_offsets - ideal.coil_offsets).max() > 1e-7
