"""The true maglev plant against independent truths: eq. 3-4, a direct field quadrature,
virtual work (flux linkage), the documented harmonic content, seeds and input checks."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from allocator.errors import ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.params import MaglevParameters
from plants.maglev.true import (
    MU0,
    TrueMaglevActuator,
    _harmonics,
    effective_force_depth,
    field_on_grid,
)
from plants.maglev.true_params import Tolerances, TrueMaglevParameters
from tests import REPO_ROOT

IDEAL = TrueMaglevParameters().ideal()


def _long(tp: TrueMaglevParameters) -> TrueMaglevParameters:
    """The same device with a 0.6 m array (edges far away) and a wider FFT window."""
    return replace(tp, base=replace(tp.base, array_length=0.6), grid_span=2.0**16 * tp.grid_step)


def _pair(tp: TrueMaglevParameters) -> tuple[TrueMaglevActuator, LinearMaglevActuator]:
    true = TrueMaglevActuator(tp, Tolerances.none(tp.base.n_coils))
    return true, LinearMaglevActuator(tp.base)


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Largest error per wrench row relative to that row's largest model value."""
    return np.max(np.abs(a - b), axis=(0, 2)) / np.max(np.abs(b), axis=(0, 2))


def test_first_harmonic_equals_the_model_far_from_the_edges():
    """Default 223 mm array, no harmonics or tolerances: coils within 25 mm of the centre."""
    tp = replace(IDEAL, base=replace(IDEAL.base, force_depth=effective_force_depth(IDEAL)))
    true, model = _pair(tp)
    x = np.linspace(-0.01, 0.01, 21)
    gt, gm = true.effectiveness_many(x, 2e-3), model.effectiveness_many(x, 2e-3)
    near = np.abs(model.coil_centres[None, :] - x[:, None]) <= 0.025
    err = np.abs(gt - gm) * near[:, None, :]
    assert np.all(np.max(err, axis=(0, 2)) / np.max(np.abs(gm), axis=(0, 2)) < 2e-3)


@pytest.mark.parametrize("theta", [0.0, 2e-3])
def test_long_array_converges_to_the_model(theta):
    tp = _long(replace(IDEAL, base=replace(IDEAL.base, force_depth=effective_force_depth(IDEAL))))
    true, model = _pair(tp)
    x = np.linspace(-0.05, 0.05, 31)
    for pz in (1e-3, 2e-3, 3e-3):
        gt = true.effectiveness_many(x, pz, theta)[:, :, 2:8]
        gm = model.effectiveness_many(x, pz, theta)[:, :, 2:8]
        assert np.all(_rel(gt, gm) < 5e-4)


def test_default_torque_arm_includes_the_bundle_couple():
    """The model's force depth is the true plant's first-harmonic torque point (centroid
    3.81 mm + bundle couple 1.45 mm), so Ty agrees with the defaults, not only after a fix."""
    tp = _long(IDEAL)
    shift = effective_force_depth(tp) - tp.base.force_depth
    assert abs(shift) < 1e-5
    tn = tp.base.tau_n
    couple = tn * (1 / np.pi - 0.25)  # 1/λ − (c_w/2)·cot(λ c_w/2) for c_w = τn/2
    assert couple == pytest.approx(1.449e-3, abs=1e-6)
    true, model = _pair(tp)
    x = np.linspace(-0.03, 0.03, 13)
    gt, gm = true.effectiveness_many(x, 2e-3), model.effectiveness_many(x, 2e-3)
    np.testing.assert_allclose(gt[:, 2, 3:7], gm[:, 2, 3:7], atol=2e-4)


def _direct_field(tp: TrueMaglevParameters, x: float, z: float) -> tuple[float, float]:
    """B at (x, z < 0) by quadrature of 2-D line dipoles over the magnetised slab."""
    k0 = math.pi / tp.base.tau_n
    half = tp.base.array_length / 2
    xs = np.linspace(-half, half, 22301)
    zg, wg = np.polynomial.legendre.leggauss(24)
    zs = 0.5 * tp.magnet_height * (zg + 1)
    mz = sum(a * np.cos(n * k0 * xs) for n, a in _harmonics(tp))
    mx = sum(a * np.sin(n * k0 * xs) for n, a in _harmonics(tp))
    wx = np.full(xs.size, xs[1] - xs[0])
    wx[[0, -1]] *= 0.5
    rx = x - xs[:, None]
    rz = z - zs[None, :]
    r2 = rx**2 + rz**2
    dot = mx[:, None] * rx + mz[:, None] * rz
    w = wx[:, None] * (0.5 * tp.magnet_height * wg)[None, :]
    bx = MU0 / (2 * math.pi) * np.sum(w * (2 * dot * rx / r2**2 - mx[:, None] / r2))
    bz = MU0 / (2 * math.pi) * np.sum(w * (2 * dot * rz / r2**2 - mz[:, None] / r2))
    return float(bx), float(bz)


def test_fft_field_matches_direct_dipole_quadrature():
    tp = TrueMaglevParameters()
    for z in (-2e-3, -7e-3):
        grid_x, bx, bz = field_on_grid(tp, z)
        scale = np.max(np.abs(bz))
        for x in (0.0, 0.0437, 0.1, 0.1115, 0.13):
            j = int(np.argmin(np.abs(grid_x - x)))
            dbx, dbz = _direct_field(tp, float(grid_x[j]), z)
            assert abs(bz[j] - dbz) < 2e-3 * scale, (z, x, bz[j], dbz)
            assert abs(bx[j] - dbx) < 2e-3 * scale, (z, x, bx[j], dbx)


def test_force_is_minus_the_gradient_of_the_flux_linkage():
    """Virtual work: F = −i ∇_p Ψ, Ψ = N ℓ ⟨φ, B_z⟩ over the coil (φ = turns enclosing x).

    Hence also the back-EMF −dΨ/dt = Γᵀ·velocity used by the dynamics (reciprocity).
    """
    tp = TrueMaglevParameters()
    true = TrueMaglevActuator(tp, Tolerances.none())
    hc, cw, b = tp.coil_height, tp.bundle_width, tp.base.tau_n
    zg, wg = np.polynomial.legendre.leggauss(12)

    def psi(u: float, g: float) -> float:
        total = 0.0
        for zn, wn in zip(zg, wg, strict=True):
            x, _, bz = field_on_grid(tp, -g - 0.5 * hc * (zn + 1))
            y = np.abs(x - u)
            phi = np.clip((b / 2 + cw / 2 - y) / cw, 0.0, 1.0)
            total += 0.5 * wn * float(np.sum(phi * bz) * tp.grid_step)
        return tp.base.turns * tp.active_length * total

    k = 5
    c = float(true.coil_centres[k])
    h = 0.05e-3
    for px in (0.0, 0.006, 0.06, 0.09):
        u = c - px
        gam = true.effectiveness_many(px, 2e-3)[0, :, k]
        dpsi_dpx = -(psi(u + h, 2e-3) - psi(u - h, 2e-3)) / (2 * h)
        dpsi_dpz = (psi(u, 2e-3 + h) - psi(u, 2e-3 - h)) / (2 * h)
        scale = np.max(np.abs(gam[:2]))
        assert abs(gam[0] + dpsi_dpx) < 2e-3 * scale, (px, gam[0], -dpsi_dpx)
        assert abs(gam[1] + dpsi_dpz) < 2e-3 * scale, (px, gam[1], -dpsi_dpz)


def test_harmonic_content_is_as_documented():
    """Per-coil Fx over one period: n-th harmonic = h_n · winding · bundle · height · decay."""
    tp = _long(replace(TrueMaglevParameters(), coil_offset_std=0.0))
    true = TrueMaglevActuator(tp, Tolerances.none())
    k0, g = math.pi / tp.base.tau_n, 2e-3
    k = 4
    u = np.linspace(0, 2 * tp.base.tau_n, 256, endpoint=False)
    fx = true.effectiveness_many(true.coil_centres[k] - u, g)[:, 0, k]
    spec = np.fft.rfft(fx) / u.size * 2

    def factor(n: int) -> float:
        a = n * k0
        bundle = math.sin(a * tp.bundle_width / 2) / (a * tp.bundle_width / 2)
        height = (1 - math.exp(-a * tp.coil_height)) / (a * tp.coil_height)
        winding = math.sin(n * math.pi / 2)  # two bundles τn apart, opposite currents
        return winding * bundle * height * math.exp(-a * g)

    for n, h in ((3, tp.harmonic_3), (5, tp.harmonic_5)):
        expected = h * factor(n) / factor(1)
        measured = spec[n].imag / spec[1].imag  # Fx ∝ sin(n k0 u) terms
        assert measured == pytest.approx(expected, rel=2e-2, abs=3e-4)
    assert abs(spec[3].imag / spec[1].imag) > 0.01  # a few % of the fundamental


def test_tolerances_are_deterministic_for_a_seed():
    tp = TrueMaglevParameters()
    a, b, c = (Tolerances.draw(tp, s) for s in (7, 7, 8))
    np.testing.assert_array_equal(a.coil_offsets, b.coil_offsets)
    np.testing.assert_array_equal(a.amp_gains, b.amp_gains)
    assert not np.array_equal(a.coil_offsets, c.coil_offsets)
    i = np.full((3, 10), 0.7)
    w1 = TrueMaglevActuator(seed=7).wrench_many(i, [0.0, 0.01, 0.02], 2e-3)
    w2 = TrueMaglevActuator(seed=7).wrench_many(i, [0.0, 0.01, 0.02], 2e-3)
    np.testing.assert_array_equal(w1, w2)
    assert np.std(a.coil_offsets) == pytest.approx(tp.coil_offset_std, rel=0.7)


@pytest.mark.parametrize(
    ("kwargs", "text"),
    [
        ({"coil_height": 0.0}, "coil_height"),
        ({"magnet_height": -1e-3}, "magnet_height"),
        ({"harmonic_3": 1.5}, "harmonic_3"),
        ({"amp_gain_std": -0.1}, "amp_gain_std"),
        ({"gap_min": 5e-3}, "gap_min"),
        ({"bundle_width": 0.03}, "bundle_width"),
    ],
)
def test_bad_true_parameters_name_the_field(kwargs, text):
    with pytest.raises(ProblemError, match=text):
        TrueMaglevParameters(**kwargs)


@pytest.mark.parametrize(("field", "value"), [("mass", -2.5), ("inductance", 0.0)])
def test_bad_device_parameters_name_the_field(field, value):
    with pytest.raises(ProblemError, match=f"{field}.*{value}"):
        MaglevParameters(**{field: value})


def test_gap_outside_the_table_is_a_clear_error():
    true = TrueMaglevActuator(seed=0)
    with pytest.raises(ProblemError, match="gap: 9 mm is outside"):
        true.effectiveness_many(0.0, 9e-3)
    with pytest.raises(ProblemError, match="tolerances: expected 10 coils"):
        TrueMaglevActuator(tolerances=Tolerances.none(4))


def test_docs_parameter_table_in_sync():

    from plants._params import markdown_table

    text = (REPO_ROOT / "docs" / "true_plant.md").read_text()
    for row in markdown_table(TrueMaglevParameters().table()).splitlines()[2:]:
        assert row in text, f"docs/true_plant.md is stale: missing {row!r}"
