"""The error budget of ``coilbench commutation`` (issue 24) and the in-family regression."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.commutation.budget import BUDGET_MODELS, budget_rows, error_budget
from benchmarks.commutation.models import Commutations
from benchmarks.commutation.true import SEEDS, ripple_metrics
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.true import TrueMaglevActuator
from plants.maglev.true_params import IMPERFECTIONS, Imperfections

ACT = LinearMaglevActuator()
WRENCH = np.array([10.0, 10.0, 0.0])


def test_in_family_row_regression() -> None:
    """Every switch off: the whole commutation chain (section V, sweeps, fit, plans)
    gives today's ripple to 1e-12 N."""
    today = TrueMaglevActuator(seed=1)
    off = TrueMaglevActuator(seed=1, imperfections=Imperfections.none())
    a = Commutations.build(ACT, today, calibration_seed=2, fit_seed=3, oracle=False)
    b = Commutations.build(ACT, off, calibration_seed=2, fit_seed=3, oracle=False)
    x = np.linspace(*ACT.scheme(5).stroke, 301)
    for name in ("nominal", "section_v", "fitted"):
        wa = a.true_wrench(name, 5, x, 2e-3, WRENCH)
        wb = b.true_wrench(name, 5, x, 2e-3, WRENCH)
        np.testing.assert_allclose(wb, wa, rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def budget() -> tuple[dict, dict]:
    return error_budget(
        ACT, schemes=[5], clearance=2e-3, wrench=WRENCH, seeds=dict(SEEDS), samples=301
    )


def _force(r: dict[str, float]) -> float:
    return max(r["fx_rms_N"], r["fz_rms_N"])


def test_budget_keys(budget: tuple[dict, dict]) -> None:
    b, detection = budget
    rows = b["5"]
    assert set(rows) == {"none", "all", *IMPERFECTIONS} and len(rows) >= 10
    assert list(rows) == list(budget_rows())
    for row in rows.values():
        assert set(row) == set(BUDGET_MODELS)
        for m in row.values():
            assert set(m) == {"fx_rms_N", "fz_rms_N", "ty_rms_Nm"}
    assert set(detection) == set(rows)


def test_budget_none_row_is_the_in_family_plant(budget: tuple[dict, dict]) -> None:
    """The ``none`` row's section V and raw-lab fit are today's plant's, to 1e-12."""
    b, _ = budget
    com = Commutations.build(
        ACT, TrueMaglevActuator(seed=1), calibration_seed=2, fit_seed=3, oracle=False
    )
    x = np.linspace(*ACT.scheme(5).stroke, 301)
    for key, name in (("section_v", "section_v"), ("fitted_raw_lab", "fitted")):
        m = ripple_metrics(com.true_wrench(name, 5, x, 2e-3, WRENCH) - WRENCH)
        assert b["5"]["none"][key]["fx_rms_N"] == pytest.approx(m["fx_rms_N"], abs=1e-12)


def test_budget_physics(budget: tuple[dict, dict]) -> None:
    """A load-cell gain error: invisible in the residual, removed by the reference masses.
    The coil shapes: visible in the residual (Ty), reduced by the grown family. The
    amplifier drift: invisible in the readings (it happens after the sweeps), removed
    only by the warm trim. The magnet array: absorbed by the shared profile, not by
    section V's first harmonic. The temperature: invisible in the readings."""
    b, det = budget
    rows = b["5"]
    gain = rows["load_cell_gain"]
    assert _force(gain["fitted_raw_lab"]) > 5 * _force(gain["fitted"])
    assert det["load_cell_gain"]["residual_over_noise"][0] < 1.05
    shape = rows["coil_shape"]
    assert det["coil_shape"]["worst_coil_residual_over_noise"][2] > 3.0
    assert det["coil_shape"]["per_coil_rank"] > 0
    assert _force(shape["fitted"]) < 0.7 * _force(shape["fitted_raw_lab"])
    drift = rows["amplifier_drift"]
    assert _force(drift["fitted_no_trim"]) > 3 * _force(rows["none"]["fitted_no_trim"])
    assert _force(drift["fitted"]) < 0.5 * _force(drift["fitted_no_trim"])
    assert det["amplifier_drift"]["residual_over_noise"][2] < 1.05
    magnets = rows["magnet_array"]
    assert _force(magnets["section_v"]) > 1.05 * _force(rows["none"]["section_v"])
    assert _force(magnets["fitted"]) < 1.1 * _force(rows["none"]["fitted"])
    assert det["temperature"]["residual_over_noise"] == det["none"]["residual_over_noise"]
    # all together is worse than none for every model
    for m in ("nominal", "section_v", "fitted"):
        assert _force(rows["all"][m]) > _force(rows["none"][m])


def test_temperature_scales_the_operating_wrench_exactly() -> None:
    """The magnets' temperature is not in the sweeps: the same readings, the same fit and
    commands, and the true wrench in operation is (1 + α_Br ΔT_m) times the cold one."""
    cold = TrueMaglevActuator(seed=1, imperfections=Imperfections.none())
    warm = TrueMaglevActuator(seed=1, imperfections=Imperfections.only("temperature"))
    lab = warm.lab
    assert lab is not None and lab.magnet_temperature != 0.0
    scale = 1.0 + lab.thermal.remanence_coefficient * lab.magnet_temperature
    assert warm.remanence_scale == pytest.approx(scale, abs=1e-15)
    a = Commutations.build(ACT, cold, calibration_seed=2, fit_seed=3, oracle=False)
    b = Commutations.build(ACT, warm, calibration_seed=2, fit_seed=3, oracle=False)
    np.testing.assert_array_equal(a.measurements.wrench, b.measurements.wrench)
    x = np.linspace(*ACT.scheme(5).stroke, 101)
    for name in ("section_v", "fitted"):
        wa = a.true_wrench(name, 5, x, 2e-3, WRENCH)
        wb = b.true_wrench(name, 5, x, 2e-3, WRENCH)
        np.testing.assert_allclose(wb, scale * wa, rtol=1e-12, atol=1e-15)
