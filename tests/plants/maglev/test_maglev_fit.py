"""The measurement protocol and the fitted commutation model (plants.maglev.measurement, .fit).

The truth is the true plant's own field, offsets and gains, which the fit never sees: a
noise-free fit must recover them (in the identifiable gauge), a noisy one must leave the
load cell's noise as its residual, and a plan on it must remove the ripple that section V
leaves, on a tolerance draw the report does not use.
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator.errors import ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.calibration import calibrate
from plants.maglev.control import simulate
from plants.maglev.fit import FitSettings, fit_profile
from plants.maglev.measurement import LoadCell, Measurements, SweepProtocol, measure
from plants.maglev.model import MaglevModel
from plants.maglev.true import TrueMaglevActuator
from plants.maglev.true_setpoints import move

ACT = LinearMaglevActuator()
STROKE = ACT.scheme(5).stroke
WRENCH = np.array([10.0, 10.0, 0.0])


@pytest.fixture(scope="module")
def plant() -> TrueMaglevActuator:
    return TrueMaglevActuator(seed=5)


@pytest.fixture(scope="module")
def noise_free(plant):
    m = measure(plant, STROKE, load_cell=LoadCell(0.0, 0.0))
    return m, fit_profile(m, ACT.params)


# ---- load cell and protocol ----------------------------------------------------------------
def test_load_cell_noise_has_its_sigma_per_component() -> None:
    cell = LoadCell()
    r = cell.read(np.zeros((40_000, 3)), np.random.default_rng(0))
    assert np.std(r, axis=0) == pytest.approx([0.02, 0.02, 2e-4], rel=0.03)
    assert np.abs(np.mean(r, axis=0)).max() < 4 * 0.02 / np.sqrt(40_000)
    forces = cell.read(np.ones((10, 2)), np.random.default_rng(0))  # forces only
    assert forces.shape == (10, 2)


@pytest.mark.parametrize("bad", [-0.01, float("nan"), True, "0.02"])
def test_load_cell_refuses_bad_noise(bad) -> None:
    with pytest.raises(ProblemError, match=r"LoadCell\.force_noise"):
        LoadCell(force_noise=bad)


def test_protocol_positions_cover_both_ends_and_count_readings() -> None:
    proto = SweepProtocol()
    x = proto.positions(STROKE)
    assert x[0] == STROKE[0] and x[-1] == STROKE[1]
    assert np.diff(x).max() <= proto.step + 1e-15
    assert proto.readings(10, STROKE) == 10 * 3 * 2 * x.size <= 30_000


def test_protocol_refuses_what_it_cannot_measure(plant) -> None:
    with pytest.raises(ProblemError, match="max_readings"):
        measure(plant, STROKE, SweepProtocol(step=0.25e-3))
    with pytest.raises(ProblemError, match="clearances"):
        SweepProtocol(clearances=(1e-3, 1.5e-3, 2.5e-3))
    with pytest.raises(ProblemError, match="currents"):
        SweepProtocol(currents=(2.0, 2.0))
    with pytest.raises(ProblemError, match="step"):
        SweepProtocol(step=float("inf"))
    with pytest.raises(ProblemError, match="stroke"):
        SweepProtocol().positions((0.01, -0.01))


def test_a_reading_is_the_enabled_coil_alone_through_its_amplifier(plant, noise_free) -> None:
    m, _ = noise_free
    tol = plant.tolerances
    for j in np.random.default_rng(1).choice(m.readings, 40, replace=False):
        k, c = int(m.coil[j]), float(m.command[j])
        gam = plant.effectiveness_many(m.px[j], m.pz[j], 0.0)[0, :, k]
        assert m.wrench[j] == pytest.approx(gam * (tol.amp_gains[k] * c + tol.amp_offsets[k]))
    zero = m.command == 0.0
    assert np.abs(m.wrench[zero, :2]).max() > 0.05  # the amplifier offsets show at 0 A


# ---- the fit --------------------------------------------------------------------------------
def test_noise_free_fit_recovers_offsets_scales_and_amplifier_offsets(plant, noise_free) -> None:
    _, fit = noise_free
    tol = plant.tolerances
    assert fit.converged
    # only relative quantities are identifiable: the gauge mean δ = 0, mean scale = 1
    assert abs(fit.model.coil_offsets.mean()) < 1e-15 and fit.gains.mean() == pytest.approx(1.0)
    delta = tol.coil_offsets - tol.coil_offsets.mean()
    assert np.abs(fit.model.coil_offsets - delta).max() < 1e-8  # 10 nm of 0.15 mm spreads
    assert np.abs(fit.gains - tol.amp_gains / tol.amp_gains.mean()).max() < 2e-6
    assert np.abs(fit.offsets - tol.amp_offsets / tol.amp_gains.mean()).max() < 1e-6
    assert fit.residual_rms.max() < 1e-3


def test_noisy_fit_leaves_the_load_cell_noise_as_residual(plant) -> None:
    m = measure(plant, STROKE, seed=4)
    fit = fit_profile(m, ACT.params)
    assert fit.residual_rms == pytest.approx([0.02, 0.02, 2e-4], rel=0.1)
    assert fit.predict(m).shape == m.wrench.shape
    assert np.sqrt(np.mean((fit.predict(m) - m.wrench) ** 2, axis=0)) == pytest.approx(
        fit.residual_rms
    )
    assert 1 < fit.condition < 1e8 and 1 < fit.coil_condition < 1e4


def test_held_out_clearance_and_positions_are_predicted_within_a_percent(plant, noise_free):
    """2 mm was not measured; neither were the positions halfway between the sweep's."""
    m, fit = noise_free
    grid = np.unique(m.px)
    x = 0.5 * (grid[1:] + grid[:-1])
    poses = np.stack([x, np.full_like(x, 2e-3), np.zeros_like(x)], axis=1)
    true = plant.effectiveness_many(x, 2e-3, 0.0)
    tol = plant.tolerances
    for k in range(10):
        pred = fit.model.effectiveness(poses, np.full((x.size, 1), k))[:, :, 0] * fit.gains[k]
        want = true[:, :, k] * tol.amp_gains[k]
        err = np.abs(pred[:, :2] - want[:, :2]).max() / np.abs(want[:, :2]).max()
        assert err < 2e-3, k


def test_fit_refuses_incomplete_readings(noise_free) -> None:
    m, _ = noise_free
    with pytest.raises(ProblemError, match=r"measurements\.coil"):
        fit_profile(m.select(m.coil != 3), ACT.params)
    with pytest.raises(ProblemError, match=r"measurements\.pz"):
        fit_profile(m.select(m.pz == m.pz[0]), ACT.params)
    with pytest.raises(ProblemError, match=r"measurements\.command"):
        fit_profile(m.select(~((m.coil == 2) & (m.command != 2.0))), ACT.params)
    bad = Measurements(m.coil, m.command, m.px, m.pz, m.wrench * np.nan, m.sigma)
    with pytest.raises(ProblemError, match="wrench"):
        fit_profile(bad, ACT.params)
    with pytest.raises(ProblemError, match=r"FitSettings\.knot"):
        FitSettings(knot=0.0)


def test_reduced_data_fit_on_another_draw_beats_section_v_threefold() -> None:
    """Draw 7, a third of the readings: fitted ripple >= 3x below section V (5 and 8 coils)."""
    plant = TrueMaglevActuator(seed=7)
    cal = calibrate(plant, STROKE, seed=2)
    m = measure(plant, STROKE, SweepProtocol(step=2e-3), seed=8)
    assert m.readings < 6000
    fit = fit_profile(m, ACT.params)
    section_v = MaglevModel(ACT.params, cal.coil_offsets)
    for n in (5, 8):
        x = np.linspace(*ACT.scheme(n).stroke, 1501)
        poses = np.stack([x, np.full_like(x, 2e-3), np.zeros_like(x)], axis=1)
        w = np.broadcast_to(WRENCH, (x.size, 3))
        rms = {}
        for name, plan in (
            ("section_v", ACT.plan(n, model=section_v, correction=(1.0, cal.offset_correction))),
            ("fitted", ACT.plan(n, model=fit.model, correction=fit.correction)),
        ):
            err = plant.wrench_many(plan.run(w, poses).commanded, x, 2e-3) - WRENCH
            rms[name] = np.sqrt(np.mean(err[:, :2] ** 2, axis=0)).max()
        assert rms["fitted"] * 3 <= rms["section_v"], (n, rms)


# ---- the closed loop takes any plan -------------------------------------------------------
def test_simulate_runs_a_fitted_plan_and_refuses_mixed_corrections(plant, noise_free) -> None:
    _, fit = noise_free
    sp = move(-0.01, 0.02, v_max=0.5, accel=10.0, jerk_time=5e-3, dt=2.5e-4, pz=2e-3)
    plan = ACT.plan(10, model=fit.model, correction=fit.correction)
    run = simulate(plant, ACT, sp, 10, plan=plan, settle=0.02)
    assert np.abs(run.error[:, 2]).max() < 1e-4  # θ within 100 µrad on 10 coils
    with pytest.raises(ProblemError, match="offset_correction"):
        simulate(plant, ACT, sp, 10, plan=plan, offset_correction=np.zeros(10))
    with pytest.raises(ProblemError, match="plan"):
        simulate(plant, ACT, sp, 9, plan=plan)


def test_coil_condition_is_the_largest_over_coils_and_iterations(
    plant, monkeypatch: pytest.MonkeyPatch
) -> None:
    """coil_condition is the maximum of every per-coil Jacobian's condition number the
    fit computed (a spy on the per-coil step records them all, and makes the first
    iteration's first coil the worst: the maximum must not be its last coil's)."""
    import plants.maglev.fit as fit_mod

    seen: list[float] = []
    real = fit_mod.coil_steps

    def spy(*args: object, **kwargs: object) -> object:
        step, short, conds = real(*args, **kwargs)  # type: ignore[arg-type]
        if not seen:
            conds = [1e6, *conds[1:]]  # (the conditions only feed the report)
        seen.extend(conds)
        return step, short, conds

    monkeypatch.setattr(fit_mod, "coil_steps", spy)
    fit = fit_profile(measure(plant, STROKE, seed=4), ACT.params)
    assert len(seen) > ACT.params.n_coils and fit.coil_condition == max(seen)
