"""The lab-grade calibration (issue 24): load cell, clearance reference, grown family."""

from __future__ import annotations

import numpy as np
import pytest

from allocator.errors import ProblemError
from benchmarks.commutation.models import Commutations
from benchmarks.commutation.true import ripple_metrics
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.calibration import LabSettings, calibrate_lab, calibrate_load_cell
from plants.maglev.fit import GrowthSettings, fit_profile, grow_per_coil
from plants.maglev.measurement import LoadCell, SweepProtocol, measure
from plants.maglev.true import TrueMaglevActuator
from plants.maglev.true_params import Imperfections

ACT = LinearMaglevActuator()
STROKE = ACT.scheme(5).stroke
WRENCH = np.array([10.0, 10.0, 0.0])
SIGMA = LoadCell().sigma
EXACT = LabSettings(mass_rel_std=0.0, alignment_std=0.0, arm_std=0.0, touchdown_std=0.0)


def _cell(gain: float, xtalk: float) -> np.ndarray:
    c = np.eye(3)
    c[0, 0] += gain
    c[0, 1] = xtalk  # Fz into Fx
    c[1, 0] = -xtalk
    c[2, 0] = 0.3 * xtalk * 0.01
    return c


def test_load_cell_calibration_is_exact_with_exact_references() -> None:
    """Noise-free references: least squares returns the cell's matrix (an exact oracle)."""
    c = _cell(0.005, 0.005)
    est = calibrate_load_cell(c, np.zeros(3), EXACT, seed=1)
    np.testing.assert_allclose(est, c, rtol=0, atol=1e-12)


def test_load_cell_calibration_recovers_gain_and_crosstalk() -> None:
    """With the lab's mass, alignment and arm errors and the cell's noise: a +0.5 % gain
    and 0.5 % crosstalk are recovered to 0.05 % (gain) and 0.1 % (crosstalk), i.e. to
    about 2σ of the alignment error averaged over the 18 loads."""
    c = _cell(0.005, 0.005)
    errs = []
    for seed in range(10):
        est = calibrate_load_cell(c, SIGMA, LabSettings(), seed=seed)
        errs.append(est - c)
        assert abs(est[0, 0] - c[0, 0]) < 5e-4
        assert abs(est[0, 1] - c[0, 1]) < 1e-3 and abs(est[1, 0] - c[1, 0]) < 1e-3
    # and the estimate is unbiased: the mean error over seeds is below the spread
    e = np.array(errs)
    assert abs(e[:, 0, 1].mean()) < 3 * e[:, 0, 1].std() / np.sqrt(len(e)) + 1e-6


def test_chain_correction_restores_the_ideal_lab() -> None:
    """Gain, crosstalk and clearance reference errors, calibrated away: the corrected
    readings equal the ideal lab's to the calibration's accuracy (noise-free cell)."""
    quiet = LoadCell(0.0, 0.0)
    proto = SweepProtocol(step=4e-3)
    imp = Imperfections.none()
    imp = Imperfections(
        **{
            **{k: 0.0 for k in imp.__dataclass_fields__},
            "cell_gain_std": 0.005,
            "cell_crosstalk_std": 0.005,
            "clearance_ref_std": 20e-6,
        }
    )
    plant = TrueMaglevActuator(seed=1, imperfections=imp)
    ideal = TrueMaglevActuator(seed=1)
    raw = measure(plant, STROKE, proto, quiet, seed=0).wrench
    fixed = measure(
        plant, STROKE, proto, quiet, seed=0, correction=calibrate_lab(plant, np.zeros(3), EXACT)
    ).wrench
    truth = measure(ideal, STROKE, proto, quiet, seed=0).wrench
    peak = np.abs(truth[:, :2]).max()
    assert np.abs(raw[:, :2] - truth[:, :2]).max() > 3e-3 * peak  # the chain's error is real
    np.testing.assert_allclose(fixed, truth, rtol=0, atol=1e-9 * peak)


def test_touchdown_reference_is_within_its_stated_error() -> None:
    plant = TrueMaglevActuator(seed=5, imperfections=Imperfections())
    assert plant.lab is not None
    lab = calibrate_lab(plant, SIGMA, LabSettings(), seed=3)
    assert abs(lab.clearance_error - plant.lab.clearance_error) < 4 * LabSettings().touchdown_std


def _build(imp: Imperfections | None) -> Commutations:
    plant = TrueMaglevActuator(seed=1, imperfections=imp)
    return Commutations.build(
        ACT, plant, calibration_seed=2, fit_seed=3, oracle=False, lab=LabSettings()
    )


def test_order_selection_keeps_the_shared_profile_when_coils_are_alike() -> None:
    """No per-coil differences: held-out error is least at rank 0 (noise is not fitted)."""
    com = _build(None)
    assert com.growth is not None
    assert com.growth.rank == 0
    assert com.growth.cv_error[0] == min(com.growth.cv_error)
    assert com.growth.cv_error[0] == pytest.approx(1.0, abs=0.05)  # the residual is noise


def test_order_selection_grows_where_coils_differ_and_the_growth_pays() -> None:
    """Per-coil shapes (3 %): held-out error falls with rank, the chosen rank is > 0,
    and the grown model's true ripple falls (the truth judges, it did not choose)."""
    com = _build(Imperfections.only("coil_shape"))
    assert com.growth is not None
    cv = com.growth.cv_error
    assert com.growth.rank > 0 and cv[com.growth.rank] < 0.8 * cv[0]
    base = fit_profile(com.measurements, ACT.params)
    shared = Commutations(ACT, com.plant, com.calibration, com.measurements, base, None)
    for n in (5, 8):
        x = np.linspace(*ACT.scheme(n).stroke, 801)
        grown = ripple_metrics(com.true_wrench("fitted", n, x, 2e-3, WRENCH) - WRENCH)
        flat = ripple_metrics(shared.true_wrench("fitted", n, x, 2e-3, WRENCH) - WRENCH)
        assert max(grown["fx_rms_N"], grown["fz_rms_N"]) < 0.7 * max(
            flat["fx_rms_N"], flat["fz_rms_N"]
        )
        assert grown["ty_rms_Nm"] < 0.5 * flat["ty_rms_Nm"]


def test_outside_the_family_the_fit_still_beats_section_v_by_8() -> None:
    """Every imperfection at its default: the lab-grade, grown fit stays >= 8x below
    section V's ripple for 5 and 8 coils (measured: about 13x and 30x, see the budget)."""
    com = _build(Imperfections())
    for n in (5, 8):
        x = np.linspace(*ACT.scheme(n).stroke, 801)
        fit = ripple_metrics(com.true_wrench("fitted", n, x, 2e-3, WRENCH) - WRENCH)
        sec = ripple_metrics(com.true_wrench("section_v", n, x, 2e-3, WRENCH) - WRENCH)
        assert 8 * max(fit["fx_rms_N"], fit["fz_rms_N"]) <= max(sec["fx_rms_N"], sec["fz_rms_N"])


def test_bad_lab_settings_are_refused() -> None:
    with pytest.raises(ProblemError, match="masses"):
        LabSettings(masses=())
    with pytest.raises(ProblemError, match="touchdown_std"):
        LabSettings(touchdown_std=-1.0)
    with pytest.raises(ProblemError, match="cell_matrix"):
        calibrate_load_cell(np.eye(2), SIGMA)
    with pytest.raises(ProblemError, match="folds"):
        GrowthSettings(folds=1)
    with pytest.raises(ProblemError, match="max_rank"):
        GrowthSettings(max_rank=-1)


def test_max_rank_limits_the_growth() -> None:
    com = _build(Imperfections.only("coil_shape"))
    base = fit_profile(com.measurements, ACT.params)
    g = grow_per_coil(base, com.measurements, ACT.params, GrowthSettings(max_rank=2))
    assert len(g.cv_error) == 3 and g.rank <= 2
