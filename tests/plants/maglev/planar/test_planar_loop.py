"""The 6-DOF planar loop: its delay and sensor noise are present, and it holds a short
move on the true plant within the seed's bounds (physical checks, not its own figures)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from allocator.errors import ProblemError
from plants import PlanarMaglevActuator
from plants.maglev.planar.loop import (
    CoilFailure,
    LoopSettings,
    planar_move,
    simulate_planar,
)
from plants.maglev.planar.true import TruePlanarActuator, TruePlanarParameters

MODEL = PlanarMaglevActuator()
DT = 1.0 / MODEL.params.sample_rate
COARSE = replace(TruePlanarParameters(), n_along=16, n_end=6)  # fast, for the loop tests


@pytest.fixture(scope="module")
def plant() -> TruePlanarActuator:
    return TruePlanarActuator(COARSE, seed=1)


def _short_move(distance: float = 4e-3) -> object:
    return planar_move(
        np.array([-distance / 2, 0.0, 1e-3, 0.0, 0.0, 0.0]),
        np.array([1.0, 0, 0, 0, 0, 0]),
        distance,
        v_max=0.5,
        accel=14.0,
        jerk_time=5e-3,
        dt=DT,
        dwell_after=0.02,
    )


@pytest.fixture(scope="module")
def run(plant):
    return simulate_planar(plant, MODEL, _short_move(), settle=0.1)


def test_one_sample_delay_is_present(run, plant):
    # the currents applied at sample k are those the plan computed at k − 1
    np.testing.assert_array_equal(run.commanded[1:], run.computed[:-1])
    assert np.abs(run.commanded[1:] - run.computed[1:]).max() > 1e-3
    nodelay = simulate_planar(
        plant, MODEL, _short_move(), settle=0.03, settings=LoopSettings(delay_samples=0)
    )
    np.testing.assert_array_equal(nodelay.commanded, nodelay.computed)


def test_sensor_noise_and_quantisation_are_present(run):
    cfg = LoopSettings()
    noise = run.measured - run.pose
    # the measured pose is on the quantisation grid
    q = np.array([cfg.quant_position] * 3 + [cfg.quant_angle] * 3)
    steps = run.measured / q
    assert np.abs(steps - np.round(steps)).max() < 1e-6
    std = noise.std(axis=0)
    want = np.array([cfg.noise_position] * 3 + [cfg.noise_angle] * 3)
    assert ((std > 0.8 * want) & (std < 1.25 * want)).all()


@pytest.fixture(scope="module")
def calibrated_run():
    """A short move with the calibrated commutation (the bench's one-parameter
    calibration of the force depth, from open-loop sweeps of the true plant)."""
    from benchmarks.planar.experiments import Bench

    bench = Bench(quick=True, verbose=False)
    _, traces = bench.ripple()
    depth = bench.calibrate(traces)
    assert 1e-3 < depth < bench.params.coil_height  # the force acts inside the bundles
    return simulate_planar(bench.plant, bench.calibrated, _short_move(), settle=0.1)


def test_short_move_stays_within_the_seeds_bounds(calibrated_run):
    run = calibrated_run
    m = run.metrics()
    for k in ("x", "y", "z"):
        assert m[f"{k}_peak_um"] < 30.0
    for k in ("rx", "ry", "rz"):
        assert m[f"{k}_peak_urad"] < 100.0
    # the current loops follow the supply: |v| <= 50 V, currents within the ±10 A box
    assert m["peak_voltage_V"] <= MODEL.params.supply_voltage + 1e-9
    assert m["peak_current_A"] < MODEL.params.peak_current
    # the translator hovers: the true mean Fz carries the weight (8.2 kg · g)
    assert run.wrench_true[:, 2].mean() == pytest.approx(MODEL.params.mass * 9.81, rel=0.02)


def test_a_failed_amplifier_carries_no_current(plant):
    ref = _short_move()
    probe = simulate_planar(plant, MODEL, ref, settle=0.03)
    k = ref.t.size // 2
    coil = int(np.argmax(np.abs(probe.currents[k])))
    run = simulate_planar(
        plant, MODEL, ref, settle=0.03, failure=CoilFailure(coil, float(ref.t[k]))
    )
    # the open coil carries no current from the sample of the failure on
    assert np.abs(run.currents[k:, coil]).max() == 0.0
    assert np.abs(run.currents[k - 1, coil]) > 0.1
    assert np.abs(run.computed[k:, coil]).max() == 0.0  # weight 0: eq. 16 gives it nothing
    assert run.metrics()["z_peak_um"] < 100.0


def test_bad_settings_are_typed_errors():
    with pytest.raises(ProblemError, match="delay_samples"):
        LoopSettings(delay_samples=2)
    with pytest.raises(ProblemError, match="noise_position"):
        LoopSettings(noise_position=-1.0)
