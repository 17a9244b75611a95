"""Adversarial readings and settings for the fit: a typed error, or an honest ``converged``.

Every class of bad input to :class:`~plants.maglev.measurement.Measurements` and
:func:`~plants.maglev.fit.fit_profile` (mismatched or mistyped arrays, non-finite values,
too few clearances, positions or commands for the basis, readings with no signal,
settings whose basis or map would be absurdly large) must raise
:class:`~allocator.ProblemError` naming the field; a fit that does not settle must say
``converged=False`` with the reason, never return a model as if it had. The oracle of each
case is the broken input itself, fixed here; the good fit's truth (the plant's own coil
offsets, which the fit never sees) is checked against fixed thresholds.
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator.errors import ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.fit import MAX_BASIS, MAX_ITERATIONS, MAX_MAP_POINTS, FitSettings, fit_profile
from plants.maglev.measurement import LoadCell, Measurements, SweepProtocol, measure
from plants.maglev.true import TrueMaglevActuator

ACT = LinearMaglevActuator()
STROKE = ACT.scheme(5).stroke
PROTOCOL = SweepProtocol(step=1.5e-3)  # half the default positions: enough for every case


@pytest.fixture(scope="module")
def plant() -> TrueMaglevActuator:
    return TrueMaglevActuator(seed=5)


@pytest.fixture(scope="module")
def readings(plant) -> Measurements:
    return measure(plant, STROKE, PROTOCOL)


def _with(m: Measurements, **change) -> Measurements:
    args = {
        "coil": m.coil,
        "command": m.command,
        "px": m.px,
        "pz": m.pz,
        "wrench": m.wrench,
        "sigma": m.sigma,
    }
    args.update(change)
    return Measurements(**args)


def _raises(fn, *words: str) -> None:
    with pytest.raises(ProblemError) as info:
        fn()
    for w in words:
        assert w in str(info.value), (w, str(info.value))


# ---- the readings' arrays -------------------------------------------------------------------
@pytest.mark.parametrize(
    "field, edit, words",
    [
        ("px", lambda a: a[:-1], ("Measurements.px", "shape")),
        ("pz", lambda a: a[:, None], ("Measurements.pz", "shape")),
        ("command", lambda a: np.r_[a, 0.0], ("Measurements.command", "shape")),
        ("wrench", lambda a: a[:, :2], ("Measurements.wrench", "shape")),
        ("wrench", lambda a: a[:-3], ("Measurements.wrench", "shape")),
        ("wrench", lambda a: a + 1j, ("Measurements.wrench", "real numbers")),
        ("px", lambda a: a.astype(str), ("Measurements.px", "real numbers")),
        ("coil", lambda a: a + 0.5, ("Measurements.coil", "integer")),
        ("coil", lambda a: a[:, None], ("Measurements.coil", "shape")),
        ("coil", lambda a: np.full(a.shape, None), ("Measurements.coil", "real numbers")),
        ("sigma", lambda a: -a, ("Measurements.sigma",)),
        ("sigma", lambda a: a[:2], ("Measurements.sigma",)),
        ("sigma", lambda a: a * np.nan, ("Measurements.sigma",)),
    ],
)
def test_measurements_refuse_mismatched_or_mistyped_arrays(readings, field, edit, words) -> None:
    _raises(lambda: _with(readings, **{field: edit(getattr(readings, field))}), *words)


def test_measurements_take_lists_and_integral_floats(readings) -> None:
    m = _with(readings, coil=readings.coil.astype(float).tolist(), px=readings.px.tolist())
    assert m.coil.dtype.kind == "i" and np.array_equal(m.coil, readings.coil)
    assert np.array_equal(m.px, readings.px)


# ---- readings the fit cannot use ------------------------------------------------------------
@pytest.mark.parametrize("field", ["command", "px", "pz", "wrench"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf], ids=["nan", "+inf", "-inf"])
def test_non_finite_readings(readings, field, bad) -> None:
    v = getattr(readings, field).copy()
    v[7] = bad
    _raises(lambda: fit_profile(_with(readings, **{field: v}), ACT.params), f"measurements.{field}")


def test_no_readings(readings) -> None:
    empty = readings.select(np.zeros(readings.readings, dtype=bool))
    _raises(lambda: fit_profile(empty, ACT.params), "measurements: no readings")


def test_coverage_of_coils_commands_clearances_and_positions(readings) -> None:
    m = readings
    _raises(lambda: fit_profile(m.select(m.coil != 9), ACT.params), "measurements.coil")
    bad_coil = _with(m, coil=np.where(m.coil == 9, 10, m.coil))
    _raises(lambda: fit_profile(bad_coil, ACT.params), "measurements.coil")
    _raises(lambda: fit_profile(m.select(m.pz == m.pz.min()), ACT.params), "measurements.pz")
    _raises(
        lambda: fit_profile(_with(m, pz=m.pz - m.pz.min()), ACT.params), "measurements.pz", "> 0"
    )
    _raises(
        lambda: fit_profile(_with(m, command=np.full(m.readings, 2.0)), ACT.params),
        "measurements.command",
    )
    few = np.isin(m.px, np.unique(m.px)[:3])  # three positions: a cubic is not determined
    _raises(lambda: fit_profile(m.select(few), ACT.params), "measurements.px", ">= 4")
    one = ~((m.coil == 6) & (m.px != m.px[0]))  # coil 6 at one position only
    _raises(lambda: fit_profile(m.select(one), ACT.params), "measurements.px", "coil 6")


def test_unevenly_spaced_clearances(plant) -> None:
    m = measure(plant, STROKE, SweepProtocol(clearances=(1.5e-3, 2e-3, 2.5e-3), step=3e-3))
    uneven = _with(m, pz=np.where(m.pz == m.pz.max(), 3.1e-3, m.pz))
    _raises(lambda: fit_profile(uneven, ACT.params), "measurements.pz", "uniformly")


@pytest.mark.parametrize("kind", ["zero", "noise", "dead-coil", "constant"])
def test_readings_without_signal_are_refused(readings, kind) -> None:
    """All-zero readings used to 'converge' to a zero map; noise alone, one dead amplifier
    or readings that do not change with the command are as degenerate."""
    m = readings
    rng = np.random.default_rng(1)
    w = m.wrench.copy()
    if kind == "zero":
        w[:] = 0.0
    elif kind == "noise":
        w = rng.normal(0.0, 1.0, w.shape) * m.sigma
    elif kind == "dead-coil":
        dead = m.coil == 4
        w[dead] = rng.normal(0.0, 1.0, (int(dead.sum()), 3)) * m.sigma
    else:  # every command reads what the 0 A command read: the offset alone
        w[:] = 1.5
    coil = "coil 4" if kind == "dead-coil" else "coil 0"
    _raises(lambda: fit_profile(_with(m, wrench=w), ACT.params), "measurements.wrench", coil)


def test_wrong_argument_types(readings) -> None:
    _raises(lambda: fit_profile("readings", ACT.params), "measurements")
    _raises(lambda: fit_profile(readings, "params"), "params")


# ---- the settings ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "settings, field",
    [
        ({"grid": 1e-9}, "FitSettings.grid"),  # used to run for over a minute
        ({"knot": 1e-9}, "FitSettings.knot"),
        ({"grid": 1.0}, "FitSettings.grid"),  # fewer than 4 map points
        ({"knot": 10.0}, "FitSettings.knot"),  # coarser than the readings' span
    ],
)
def test_settings_sizes_are_checked_before_allocating(readings, settings, field) -> None:
    with pytest.raises(ProblemError, match=field) as info:
        fit_profile(readings, ACT.params, FitSettings(**settings))
    msg = str(info.value)
    assert "m" in msg and any(c.isdigit() for c in msg)  # the size it would need
    if "grid" in settings and settings["grid"] < 1e-6:
        assert str(MAX_MAP_POINTS) in msg
    if "knot" in settings and settings["knot"] < 1e-6:
        assert str(MAX_BASIS) in msg


@pytest.mark.parametrize(
    "settings, field",
    [
        ({"knot": 0.0}, "knot"),
        ({"grid": -1e-3}, "grid"),
        ({"regularisation": float("nan")}, "regularisation"),
        ({"tolerance": float("inf")}, "tolerance"),
        ({"knot": "2e-3"}, "knot"),
        ({"knot": True}, "knot"),
        ({"iterations": 0}, "iterations"),
        ({"iterations": 2.5}, "iterations"),
        ({"iterations": True}, "iterations"),
        ({"iterations": MAX_ITERATIONS + 1}, "iterations"),
    ],
)
def test_settings_values_are_checked(settings, field) -> None:
    _raises(lambda: FitSettings(**settings), f"FitSettings.{field}")


def test_settings_take_numpy_numbers() -> None:
    s = FitSettings(knot=np.float32(2e-3), iterations=np.int64(20))
    assert isinstance(s.knot, float) and s.iterations == 20


# ---- convergence ----------------------------------------------------------------------------
def test_a_fit_out_of_iterations_says_so(readings) -> None:
    fit = fit_profile(readings, ACT.params, FitSettings(iterations=1))
    assert fit.converged is False and fit.iterations == 1
    assert "1 iterations" in fit.reason and "moved" in fit.reason


def test_a_fit_whose_offsets_run_away_says_so(readings) -> None:
    """A knot far coarser than the profile's harmonics: the coil offsets leave half a
    pitch at once; the fit stops there, not identified, instead of crashing in the basis."""
    fit = fit_profile(readings, ACT.params, FitSettings(knot=0.05))
    assert fit.converged is False
    assert "not identified" in fit.reason


def test_a_good_fit_converges_with_no_reason(plant) -> None:
    m = measure(plant, STROKE, PROTOCOL, load_cell=LoadCell(0.0, 0.0))
    fit = fit_profile(m, ACT.params)
    assert fit.converged is True and fit.reason == ""
    true = plant.tolerances.coil_offsets - plant.tolerances.coil_offsets.mean()  # the gauge
    assert np.abs(fit.model.coil_offsets - true).max() < 1e-7  # [m]: 100 nm of 0.15 mm spreads


def test_readings_in_any_units_fit_without_overflow(plant) -> None:
    """Readings scaled by 1e100 (or 1e-100) are the same fit in other units: no overflow
    warning, the gains unchanged to 1e-9."""
    m = measure(plant, STROKE, PROTOCOL, load_cell=LoadCell(0.0, 0.0))
    ref = fit_profile(m, ACT.params)
    for scale in (1e100, 1e-100):
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            fit = fit_profile(_with(m, wrench=m.wrench * scale), ACT.params)
        assert fit.converged, fit.reason
        np.testing.assert_allclose(fit.gains, ref.gains, rtol=0, atol=1e-9)
        assert np.isfinite(fit.residual_rms).all()


# ---- the protocol and the measurement's arguments -------------------------------------------
@pytest.mark.parametrize(
    "change, field",
    [
        ({"step": "1e-3"}, "SweepProtocol.step"),
        ({"step": True}, "SweepProtocol.step"),
        ({"clearances": (1.5e-3 + 1j, 2.5e-3)}, "SweepProtocol.clearances"),
        ({"clearances": ("1.5e-3", "2.5e-3")}, "SweepProtocol.clearances"),
        ({"currents": (1.0, 1.0)}, "SweepProtocol.currents"),
        ({"max_readings": 0}, "SweepProtocol.max_readings"),
        ({"max_readings": 1e4}, "SweepProtocol.max_readings"),
    ],
)
def test_protocol_refuses(change, field) -> None:
    _raises(lambda: SweepProtocol(**change), field)


def test_protocol_takes_arrays() -> None:
    p = SweepProtocol(currents=np.array([-1.0, 1.0]), clearances=np.array([1e-3, 2e-3]))
    assert p.currents == (-1.0, 1.0) and p.clearances == (1e-3, 2e-3)


def test_measure_refuses_bad_arguments(plant) -> None:
    _raises(lambda: measure(plant, "ab"), "stroke")
    _raises(lambda: measure(plant, (0.0, 1.0, 2.0)), "stroke")
    _raises(lambda: measure(plant, (np.nan, 0.01)), "stroke")
    _raises(lambda: measure(plant, STROKE, protocol="fine"), "protocol")
    _raises(lambda: measure(plant, STROKE, load_cell="cell"), "load_cell")
    _raises(lambda: measure(plant, STROKE, seed="x"), "seed")
    _raises(lambda: measure("plant", STROKE), "plant")


def test_fit_refuses_settings_of_another_type(readings) -> None:
    _raises(lambda: fit_profile(readings, ACT.params, {"knot": 2e-3}), "settings")


def test_prediction_is_the_models_effectiveness(readings) -> None:
    """The fit's residuals use the fitted model's own Γ: equal to ``effectiveness`` at every
    reading to 1e-12 of the largest reading."""
    fit = fit_profile(readings, ACT.params)
    poses = np.stack([readings.px, readings.pz, np.zeros(readings.readings)], axis=1)
    gam = fit.model.effectiveness(poses, readings.coil[:, None])[:, :, 0]
    want = gam * (fit.gains[readings.coil] * readings.command + fit.offsets[readings.coil])[:, None]
    got = fit.predict(readings)
    assert np.abs(got - want).max() <= 1e-12 * np.abs(readings.wrench).max()
