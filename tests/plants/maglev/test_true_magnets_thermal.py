"""Magnet-array errors, the thermal model and the warm amplifier trim (issue 24)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from allocator.errors import ProblemError
from plants.maglev.calibration import LabSettings, trim_amplifiers
from plants.maglev.true import (
    MU0,
    TrueMaglevActuator,
    magnet_error_source,
    underside_amplitude,
)
from plants.maglev.true_params import (
    ImperfectionDraw,
    Imperfections,
    ThermalModel,
    TrueMaglevParameters,
    magnet_segments,
)
from tests import REPO_ROOT

TP = TrueMaglevParameters()


def _block_field(x: np.ndarray, z: float, box: tuple[float, float, float], m: tuple[float, float]):
    """(Bx, Bz) [T] below a uniformly magnetised rectangle, by quadrature of its face charges.

    2-D magnetostatics: a line charge λ gives H = λ (r − r')/(2π|r − r'|²); the faces of
    [x1, x2] × [0, h] carry σ = M·n (bottom −Mz, top +Mz, left −Mx, right +Mx).
    """
    x1, x2, h = box
    mx, mz = m
    t, wq = np.polynomial.legendre.leggauss(400)
    hx = np.zeros_like(x)
    hz = np.zeros_like(x)

    def add(px: np.ndarray, pz: np.ndarray, ds: np.ndarray, sigma: float) -> None:
        nonlocal hx, hz
        dx = x[:, None] - px[None, :]
        dz = z - pz[None, :]
        r2 = dx**2 + dz**2
        hx = hx + sigma / (2 * math.pi) * np.sum(ds * dx / r2, axis=1)
        hz = hz + sigma / (2 * math.pi) * np.sum(ds * dz / r2, axis=1)

    xs = 0.5 * (x2 - x1) * t + 0.5 * (x1 + x2)
    dxs = 0.5 * (x2 - x1) * wq
    zs = 0.5 * h * (t + 1.0)
    dzs = 0.5 * h * wq
    add(xs, np.zeros_like(xs), dxs, -mz)
    add(xs, np.full_like(xs, h), dxs, mz)
    add(np.full_like(zs, x1), zs, dzs, -mx)
    add(np.full_like(zs, x2), zs, dzs, mx)
    return MU0 * hx, MU0 * hz


@pytest.mark.parametrize("kind", ["remanence", "angle"])
def test_magnet_error_field_is_the_segments_field(kind: str) -> None:
    """One segment's error through the spectrum against the direct quadrature of its charges."""
    s = magnet_segments(TP)
    j = s // 2 + 1
    rem, ang = np.zeros(s), np.zeros(s)
    (rem if kind == "remanence" else ang)[j] = 0.02
    src = magnet_error_source(TP, rem, ang)
    z = -3e-3
    n_fft = round(TP.grid_span / TP.grid_step)
    k = 2 * np.pi * np.fft.rfftfreq(n_fft, d=TP.grid_step)
    bz_hat = src * np.exp(k * z)
    bz = np.fft.fftshift(np.fft.irfft(bz_hat, n=n_fft)) / TP.grid_step
    bx = np.fft.fftshift(np.fft.irfft(1j * bz_hat, n=n_fft)) / TP.grid_step
    xg = (np.arange(n_fft) - n_fft // 2) * TP.grid_step
    # the segment: width L/S, centre x_j, nominal direction ψ = k0 x_j from z towards x,
    # magnitude M0 = a1/sinc(1/4) with a1 from the underside first harmonic
    p = TP.base
    k0 = math.pi / p.tau_n
    w = p.array_length / s
    xj = -0.5 * p.array_length + (j + 0.5) * w
    a1 = underside_amplitude(TP) / (MU0 * (1 - math.exp(-k0 * TP.magnet_height)))
    m0 = a1 / np.sinc(0.25)
    psi = k0 * xj
    if kind == "remanence":
        dm = (0.02 * m0 * math.sin(psi), 0.02 * m0 * math.cos(psi))
    else:
        dm = (0.02 * m0 * math.cos(psi), -0.02 * m0 * math.sin(psi))
    sel = np.abs(xg - xj) < 0.03
    want_x, want_z = _block_field(xg[sel], z, (xj - w / 2, xj + w / 2, TP.magnet_height), dm)
    peak = max(np.abs(want_x).max(), np.abs(want_z).max())
    assert peak > 1e-3  # a field worth comparing (mT)
    np.testing.assert_allclose(bz[sel], want_z, rtol=0, atol=2e-3 * peak)
    np.testing.assert_allclose(bx[sel], want_x, rtol=0, atol=2e-3 * peak)


def test_magnet_errors_move_every_coil_alike() -> None:
    """The array's errors move with the translator: every coil sees the same change in u."""
    plant = TrueMaglevActuator(seed=1, imperfections=Imperfections.only("magnet_array"))
    ref = TrueMaglevActuator(seed=1)
    assert plant.tables is not None
    u = np.linspace(-0.05, 0.05, 201)
    g = np.full_like(u, 2e-3)
    d0 = plant.tables[0].lookup(u, g) - ref.table.lookup(u, g)
    for t in plant.tables[1:]:
        np.testing.assert_array_equal(t.lookup(u, g) - ref.table.lookup(u, g), d0)
    rel = np.abs(d0[:2]).max() / np.abs(ref.table.lookup(u, g)[:2]).max()
    assert 1e-3 < rel < 0.1  # 1 % remanence and 1° angle errors: a percent-level change


def test_coil_rise_is_the_fixed_point_of_the_copper_loss() -> None:
    th = ThermalModel()
    dt = th.coil_rise()
    p = th.operating_current**2 * th.resistance * (1 + th.copper_coefficient * dt)
    assert dt == pytest.approx(th.thermal_resistance * p, rel=1e-12)
    assert th.magnet_rise() == pytest.approx(th.magnet_coupling * dt, rel=1e-15)
    assert th.coil_rise(0.0) == 0.0
    with pytest.raises(ProblemError, match="runaway"):
        ThermalModel(thermal_resistance=500.0).coil_rise()
    with pytest.raises(ProblemError, match="thermal_resistance"):
        ThermalModel(thermal_resistance=-1.0)
    for param in th.table():
        assert param.unit and param.source


def test_temperature_draw_and_level() -> None:
    """ΔT_m = heating + ambient; the level scales both, the switch removes both."""
    th = ThermalModel()
    d = ImperfectionDraw.draw(Imperfections.only("temperature"), 10, 5)
    amb = d.magnet_temperature - th.magnet_rise()
    d2 = ImperfectionDraw.draw(Imperfections.only("temperature").scaled(2.0), 10, 5)
    assert d2.magnet_temperature == pytest.approx(th.magnet_rise(2.0) + 2 * amb, rel=1e-12)
    off = ImperfectionDraw.draw(Imperfections.none(), 10, 5)
    assert off.magnet_temperature == 0.0 and off.remanence_scale == 1.0


def test_warm_trim_recovers_the_drift_exactly_without_its_errors() -> None:
    """With exact references the trimmed correction is the operating amplifier (profile units)."""
    plant = TrueMaglevActuator(seed=3, imperfections=Imperfections.only("amplifier_drift"))
    lab = plant.lab
    assert lab is not None
    exact = LabSettings(trim_gain_std=0.0, trim_offset_std=0.0, shunt_rel_std=0.0)
    trim = trim_amplifiers(plant, exact, seed=1)
    tol = plant.tolerances
    s = np.linspace(0.9, 1.1, plant.n_coils)  # any per-coil profile scale
    a, b = trim.apply(s * tol.amp_gains, s * tol.amp_offsets)
    np.testing.assert_allclose(a, s * (tol.amp_gains + lab.amp_gain_drift), rtol=1e-14)
    np.testing.assert_allclose(b, s * (tol.amp_offsets + lab.amp_offset_drift), rtol=0, atol=1e-15)
    noisy = trim_amplifiers(plant, LabSettings(), seed=1)
    err = noisy.offset_shift - lab.amp_offset_drift
    assert np.abs(err).max() < 5 * math.sqrt(2) * LabSettings().trim_offset_std
    assert np.any(err != 0)


def test_thermal_compensation_is_the_true_scale_without_its_errors() -> None:
    """Exact thermometer, κ and α: the lab's scale is the plant's Γ(operation)/Γ(sweeps)."""
    from plants.maglev.calibration import compensate_temperature

    plant = TrueMaglevActuator(seed=6, imperfections=Imperfections.only("temperature"))
    exact = LabSettings(
        thermometer_std=0.0, coupling_rel_std=0.0, remanence_coefficient_rel_std=0.0
    )
    assert plant.remanence_scale != 1.0
    assert compensate_temperature(plant, exact, seed=2) == pytest.approx(
        plant.remanence_scale, abs=1e-15
    )
    # with the lab's errors the estimate misses by about α·(0.2 K ⊕ 0.3 κΔT_c ⊕ 0.1 ΔT_m)
    th = ThermalModel()
    misses = [
        compensate_temperature(plant, LabSettings(), seed=s) - plant.remanence_scale
        for s in range(200)
    ]
    lab = plant.lab
    assert lab is not None
    bound = abs(th.remanence_coefficient) * math.sqrt(
        0.2**2 + (0.3 * th.magnet_rise()) ** 2 + (0.1 * lab.magnet_temperature) ** 2
    )
    assert 0.7 * bound < float(np.std(misses)) < 1.3 * bound
    none = TrueMaglevActuator(seed=6)
    assert compensate_temperature(none, exact, seed=2) == 1.0


def test_docs_tables_in_sync() -> None:
    """docs/true_plant.md carries the current Imperfections and ThermalModel tables."""

    from plants._params import markdown_table

    text = (REPO_ROOT / "docs" / "true_plant.md").read_text()
    for table in (Imperfections().table(), ThermalModel().table()):
        for row in markdown_table(table).splitlines()[2:]:
            assert row in text, f"docs/true_plant.md is stale: missing {row!r}"
