"""The load-cell calibration of section V recovers injected tolerances and cuts ripple."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from allocator.errors import ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.calibration import CalibrationSettings, calibrate
from plants.maglev.true import TrueMaglevActuator
from plants.maglev.true_params import Tolerances, TrueMaglevParameters

MODEL = LinearMaglevActuator()
STROKE = MODEL.scheme(5).stroke
W = np.array([10.0, 10.0, 0.0])


def _injected(seed: int = 4) -> Tolerances:
    rng = np.random.default_rng(seed)
    return Tolerances(
        coil_offsets=rng.normal(0, 0.2e-3, 10),
        amp_offsets=rng.normal(0, 0.03, 10),
        amp_gains=1 + rng.normal(0, 0.02, 10),
    )


def test_recovers_injected_offsets_without_noise_on_a_long_ideal_array():
    tp = TrueMaglevParameters().ideal()
    tp = replace(tp, base=replace(tp.base, array_length=0.6), grid_span=2.0**16 * tp.grid_step)
    tol = _injected()
    cal = calibrate(TrueMaglevActuator(tp, tol), STROKE, CalibrationSettings(noise=0.0))
    np.testing.assert_allclose(cal.coil_offsets, tol.coil_offsets, atol=1e-6)
    np.testing.assert_allclose(cal.offset_correction, tol.amp_offsets / tol.amp_gains, atol=1e-5)
    assert cal.orders[0] == 3 and cal.orders[-1] == -3 and cal.orders[4] == 0


def test_recovers_central_coils_on_the_true_plant_with_noise():
    tol = _injected()
    cal = calibrate(TrueMaglevActuator(TrueMaglevParameters(), tol), STROKE, seed=5)
    central = slice(1, 9)  # the end coils are calibrated 64 mm off centre, in the edge zone
    assert np.max(np.abs(cal.coil_offsets - tol.coil_offsets)[central]) < 10e-6
    assert np.max(np.abs(cal.offset_correction - tol.amp_offsets / tol.amp_gains)) < 2e-3
    again = calibrate(TrueMaglevActuator(TrueMaglevParameters(), tol), STROKE, seed=5)
    np.testing.assert_array_equal(cal.coil_offsets, again.coil_offsets)


def _ripple(plant: TrueMaglevActuator, model: LinearMaglevActuator, n: int, corr=None) -> float:
    lo, hi = model.scheme(n).stroke
    x = np.linspace(lo, hi, 1201)
    i = model.commutate_trajectory(np.broadcast_to(W, (x.size, 3)), x, 2e-3, n_active=n)
    if corr is not None:
        i = i - corr
    err = plant.wrench_many(i, x, 2e-3) - W
    return float(np.sqrt(np.mean(err[:, :2] ** 2)))


@pytest.mark.parametrize("n", [5, 6, 7])
def test_calibration_reduces_ripple_from_coil_positions(n):
    tp = TrueMaglevParameters()
    tol = replace(Tolerances.none(), coil_offsets=_injected().coil_offsets)
    plant = TrueMaglevActuator(tp, tol)
    reference = _ripple(TrueMaglevActuator(tp, Tolerances.none()), MODEL, n)  # no offsets
    cal = calibrate(plant, STROKE, seed=1)
    raw, fixed = _ripple(plant, MODEL, n), _ripple(plant, cal.model(), n)
    assert raw - reference > 0.05  # the offsets add ripple ...
    assert fixed - reference < 0.3 * (raw - reference)  # ... and the calibration removes most


def test_calibration_reduces_ripple_of_the_seeded_plant():
    plant = TrueMaglevActuator(seed=1)
    cal = calibrate(plant, STROKE, seed=2)
    for n, factor in ((5, 0.9), (6, 0.9), (7, 1.0)):  # at 7 the array edge dominates
        raw = _ripple(plant, MODEL, n)
        assert _ripple(plant, cal.model(), n, cal.offset_correction) < factor * raw


def test_bad_settings_and_strokes_are_clear_errors():
    plant = TrueMaglevActuator(seed=0)
    with pytest.raises(ProblemError, match="holds no crossing"):
        calibrate(plant, (0.001, 0.006))
    with pytest.raises(ProblemError, match="current"):
        CalibrationSettings(current=0.0)
    with pytest.raises(ProblemError, match="fit_half_width"):
        CalibrationSettings(fit_half_width=5e-3)
    with pytest.raises(ProblemError, match="noise"):
        CalibrationSettings(noise=-1.0)
