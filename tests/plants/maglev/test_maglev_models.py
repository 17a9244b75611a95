"""The harmonic and tabulated maglev models against independent truths.

* :class:`~plants.maglev.harmonic.HarmonicModel`: its nominal form is the analytic
  :class:`~plants.maglev.model.MaglevModel`; with 3rd and 5th harmonics it is the
  docstring's formula, written out again here from the rigid-body geometry, and (for a
  conservative field) the gradient of a flux linkage by complex-step differentiation.
* :class:`~plants.maglev.tabulated.TabulatedModel`: a map of the analytic model reproduces
  it; a two-node gap grid is exactly linear in :math:`F e^{\\lambda g}`; the documented
  interpolation (not-a-knot spline in u, Catmull-Rom Hermite in g) rebuilt with scipy;
  C¹ continuity, with a kink detector that is shown to catch a C⁰ interpolant; the
  float path equals the array path; out-of-range handling; exact file round trips;
  the true plant's field as a map; and a :class:`allocator.Plan` on either model.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from allocator.errors import ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.harmonic import HarmonicModel
from plants.maglev.model import MaglevModel
from plants.maglev.params import MaglevParameters
from plants.maglev.tabulated import CSV_COLUMNS, TabulatedModel
from plants.maglev.true import TrueMaglevActuator

P = MaglevParameters()
N = P.n_coils
LAM = math.pi / P.tau_n
F_DEPTH, H_COM = P.force_depth, P.com_height
NOMINAL = (np.arange(N) - (N - 1) / 2) * P.coil_pitch
K = P.k_x

U_WIDE = np.linspace(-0.24, 0.24, 1921)  # 0.25 mm step: covers c_k - px for |px| <= 0.09
GAPS_FINE = np.linspace(0.5e-3, 3.5e-3, 31)  # 0.1 mm step


def _poses(rng: np.random.Generator, k: int, theta: float = 2e-3) -> np.ndarray:
    """k poses in the sane domain (px ±0.09 m, pz 1.2..2.8 mm, |θ| <= theta)."""
    return np.stack(
        [
            rng.uniform(-0.09, 0.09, k),
            rng.uniform(1.2e-3, 2.8e-3, k),
            rng.uniform(-theta, theta, k),
        ],
        axis=1,
    )


def _coil_sets(rng: np.random.Generator, k: int, a: int) -> np.ndarray:
    """k random subsets of ``a`` distinct coils, in random order."""
    return np.array([rng.permutation(N)[:a] for _ in range(k)])


def _peak_error(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Largest |got - want| per wrench row over the largest |want| of that row."""
    return np.max(np.abs(got - want), axis=(0, 2)) / np.max(np.abs(want), axis=(0, 2))


def _float_path(model, poses: np.ndarray, coils: np.ndarray) -> np.ndarray:
    """``effectiveness_at`` of every pose, stacked as (k, 3, a) like the array path."""
    out = []
    for pose, cs in zip(poses, coils, strict=True):
        cols = model.effectiveness_at(tuple(float(v) for v in pose), tuple(int(c) for c in cs))
        out.append(np.array(cols, dtype=np.float64).T)
    return np.array(out)


def _random_harmonic(rng: np.random.Generator, orders=(1, 3, 5), conservative=False):
    """A harmonic model with random per-coil amplitudes, phases and coil offsets."""
    scale = np.array([1.0, 0.2, 0.05, 0.02])[: len(orders)]
    amp = K * scale[None, :, None] * rng.uniform(0.7, 1.3, (N, len(orders), 2))
    ph = rng.uniform(-np.pi, np.pi, (N, len(orders), 2))
    ph[:, 0, :] *= 0.05  # a small first-harmonic phase error
    if conservative:  # A^x = A^z and φ^x = φ^z: the force derives from a flux linkage
        amp[..., 1] = amp[..., 0]
        ph[..., 1] = ph[..., 0]
    off = rng.normal(0.0, 0.2e-3, N)
    return HarmonicModel(P, tuple(orders), amp, ph, off), amp, ph, off


def _harmonic_ft(amp, ph, orders, k: int, u: float, g: float) -> tuple[float, float]:
    """Translator-frame (Fx, Fz) per ampere of coil k, the docstring's series."""
    fx = fz = 0.0
    for j, n in enumerate(orders):
        decay = math.exp(-n * LAM * g)
        fx -= amp[k, j, 0] * decay * math.sin(n * LAM * u + ph[k, j, 0])
        fz += amp[k, j, 1] * decay * math.cos(n * LAM * u + ph[k, j, 1])
    return fx, fz


def _direct_wrench(amp, ph, orders, centres, pose, k: int) -> tuple[float, float, float]:
    """Γ column of coil k written out from the rigid-body picture (not plants.geometry).

    The translator's frame is the stator frame rotated by R_y(θ) about O = (px, pz):
    the force point P = (c_k, -f) lies at q = R_y(θ)ᵀ (P - O) = (u, -(g + f)) in it.
    The force F^t acts at P; F = R_y(θ) F^t; T_y = (r × F)_y with r = P - COM,
    COM = O + R_y(θ) (0, h).
    """
    px, pz, th = pose
    c, s = math.cos(th), math.sin(th)
    dx, dz = centres[k] - px, -F_DEPTH - pz  # P - O
    u = c * dx - s * dz  # R_y(θ)ᵀ = [[c, -s], [s, c]]
    qz = s * dx + c * dz
    g = -qz - F_DEPTH
    ftx, ftz = _harmonic_ft(amp, ph, orders, k, u, g)
    fx, fz = c * ftx + s * ftz, -s * ftx + c * ftz  # R_y(θ) = [[c, s], [-s, c]]
    rx = centres[k] - (px + s * H_COM)
    rz = -F_DEPTH - (pz + c * H_COM)
    return fx, fz, rz * fx - rx * fz


# ---- HarmonicModel -----------------------------------------------------------------------


@pytest.mark.parametrize("offsets", [False, True])
def test_nominal_harmonic_model_is_the_analytic_model(offsets: bool) -> None:
    rng = np.random.default_rng(11)
    off = rng.normal(0, 0.2e-3, N) if offsets else None
    analytic = MaglevModel(P, off)
    nominal = HarmonicModel.nominal(P)
    assert nominal.orders == (1,) and not nominal.phases.any() and not nominal.coil_offsets.any()
    np.testing.assert_array_equal(nominal.amplitudes[:, 0], np.tile([P.k_x, P.k_z], (N, 1)))
    # with offsets: the nominal harmonics at calibrated centres
    harm = HarmonicModel(P, (1,), nominal.amplitudes, nominal.phases, off) if offsets else nominal
    poses = _poses(rng, 80)
    poses[:20, 2] = 0.0  # θ = 0: MaglevModel's two-trig branch (nominal centres)
    for a in (1, 4, N):
        coils = _coil_sets(rng, 80, a)
        want = analytic.effectiveness(poses, coils)
        got = harm.effectiveness(poses, coils)
        assert got.shape == (80, 3, a)
        assert np.all(_peak_error(got, want) < 1e-13)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13 * np.abs(want).max())
        # the float path is the same formula
        one = _float_path(harm, poses, coils)
        np.testing.assert_allclose(one, got, rtol=1e-13, atol=1e-14 * np.abs(want).max())


@pytest.mark.parametrize("theta", [0.0, 2e-3])
def test_harmonic_model_is_the_documented_series(theta: float) -> None:
    rng = np.random.default_rng(12)
    orders = (1, 3, 5)
    model, amp, ph, off = _random_harmonic(rng, orders)
    centres = NOMINAL + off
    np.testing.assert_allclose(model.coil_centres, centres, rtol=0, atol=1e-15)
    poses = _poses(rng, 25, theta=0.0)
    poses[:, 2] = rng.uniform(-theta, theta, 25)
    coils = np.tile(np.arange(N), (25, 1))
    got = model.effectiveness(poses, coils)
    want = np.array(
        [
            np.array([_direct_wrench(amp, ph, orders, centres, pose, k) for k in range(N)]).T
            for pose in poses
        ]
    )
    assert np.all(_peak_error(got, want) < 1e-12)
    np.testing.assert_allclose(_float_path(model, poses, coils), got, rtol=1e-12, atol=1e-13)
    # the harmonics matter: dropping them changes Γ by far more than the tolerance
    first = HarmonicModel(P, (1,), amp[:, :1], ph[:, :1], off).effectiveness(poses, coils)
    assert np.all(_peak_error(first, want) > 1e-2)


def test_harmonic_model_is_the_gradient_of_its_flux_linkage() -> None:
    """A_x = A_z, φ_x = φ_z: Γ is ∂Λ/∂(px, pz) and ∂Λ/∂θ moved to the centre of mass.

    Λ_k = -Σ A/(nλ) e^{-nλ g_k} cos(nλ u_k + φ), with (u, g) of a rigid rotation about
    O; differentiated by complex step (exact to round-off), so θ ≠ 0 is checked
    without the model's own geometry.
    """
    rng = np.random.default_rng(13)
    orders = (1, 3, 5)
    model, amp, ph, off = _random_harmonic(rng, orders, conservative=True)
    centres = NOMINAL + off

    def flux(px, pz, th):
        c, s = np.cos(th), np.sin(th)
        dx, dz = centres - px, -F_DEPTH - pz
        u = c * dx - s * dz
        g = -(s * dx + c * dz) - F_DEPTH
        out = 0.0
        for j, n in enumerate(orders):
            a, phi = amp[:, j, 0], ph[:, j, 0]
            out = out - a / (n * LAM) * np.exp(-n * LAM * g) * np.cos(n * LAM * u + phi)
        return out

    step = 1e-20
    poses = _poses(rng, 12)
    got = model.effectiveness(poses, np.tile(np.arange(N), (12, 1)))
    for j, (px, pz, th) in enumerate(poses):
        d_px = np.imag(flux(px + 1j * step, pz, th)) / step
        d_pz = np.imag(flux(px, pz + 1j * step, th)) / step
        d_th = np.imag(flux(px, pz, th + 1j * step)) / step
        ty = d_th - H_COM * math.cos(th) * d_px + H_COM * math.sin(th) * d_pz
        want = np.array([d_px, d_pz, ty])
        np.testing.assert_allclose(got[j], want, rtol=1e-11, atol=1e-12 * np.abs(want).max())


def _nan_phases() -> np.ndarray:
    ph = np.zeros((N, 2, 2))
    ph[6, 1, 0] = np.nan
    return ph


def _harmonic_args(orders=(1, 3)):
    n_o = len(orders)
    return np.full((N, n_o, 2), K), np.zeros((N, n_o, 2))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"orders": (1, 2)}, "orders"),
        ({"orders": (1, 1)}, "orders"),
        ({"orders": (0, 3)}, "orders"),
        ({"orders": ()}, "orders"),
        ({"orders": (1.0, 3)}, "orders"),
        ({"amplitudes": np.full((N, 3, 2), K)}, "amplitudes"),
        ({"amplitudes": np.full((N - 1, 2, 2), K)}, "amplitudes"),
        ({"phases": _nan_phases()}, "phases"),
        ({"phases": np.zeros((N, 2))}, "phases"),
        ({"coil_offsets": np.zeros(N + 1)}, "coil_offsets"),
        ({"coil_offsets": np.zeros((N, 1))}, "coil_offsets"),
        ({"coil_offsets": np.full(N, np.inf)}, "coil_offsets"),
    ],
)
def test_harmonic_model_rejects_bad_input(kwargs: dict, field: str) -> None:
    amp, ph = _harmonic_args()
    args = {"orders": (1, 3), "amplitudes": amp, "phases": ph, "coil_offsets": None}
    HarmonicModel(P, **args)  # the base case is valid
    args.update(kwargs)
    with pytest.raises(ProblemError, match=rf"^{field}:"):
        HarmonicModel(P, **args)


def test_harmonic_model_rejects_bad_params_and_poses() -> None:
    amp, ph = _harmonic_args()
    with pytest.raises(ProblemError, match=r"^params:"):
        HarmonicModel(object(), (1, 3), amp, ph)  # type: ignore[arg-type]
    model = HarmonicModel(P, (1, 3), amp, ph)
    with pytest.raises(ProblemError, match=r"^pz"):
        model.effectiveness(np.array([[0.0, -1e-3, 0.0]]), np.array([[0]]))
    with pytest.raises(ProblemError, match=r"^pz"):
        model.effectiveness_at((0.0, 0.0, 0.0), (0,))
    with pytest.raises(ProblemError, match=r"^theta"):
        model.effectiveness_at((0.0, 2e-3, 0.5), (0,))


# ---- TabulatedModel: reproducing the source ----------------------------------------------


@pytest.fixture(scope="module")
def analytic() -> MaglevModel:
    return MaglevModel(P, np.random.default_rng(21).normal(0, 0.2e-3, N))


@pytest.fixture(scope="module")
def fine_maps(analytic: MaglevModel) -> dict[str, TabulatedModel]:
    return {
        "per-coil": TabulatedModel.from_model(analytic, U_WIDE, GAPS_FINE),
        "shared": TabulatedModel.from_model(analytic, U_WIDE, GAPS_FINE, coil=0),
    }


@pytest.mark.parametrize("kind", ["per-coil", "shared"])
def test_map_of_the_analytic_model_reproduces_it(kind, analytic, fine_maps) -> None:
    tab = fine_maps[kind]
    assert tab.shared == (kind == "shared")
    assert tab.values.shape == ((1 if tab.shared else N), 3, GAPS_FINE.size, U_WIDE.size)
    np.testing.assert_array_equal(tab.coil_offsets, analytic.coil_offsets)
    np.testing.assert_array_equal(tab.coil_centres, analytic.coil_centres)
    rng = np.random.default_rng(22)
    poses = _poses(rng, 300)
    coils = _coil_sets(rng, 300, N)
    want = analytic.effectiveness(poses, coils)
    got = tab.effectiveness(poses, coils)
    assert np.all(_peak_error(got, want) < 1e-6)
    # at the nodes of u (px = c_k - u_i, θ = 0) the spline interpolates the source exactly
    k = 5
    x = analytic.coil_centres[k] - U_WIDE[600:1300:7]
    nodes = np.stack([x, np.full_like(x, GAPS_FINE[13]), np.zeros_like(x)], axis=1)
    col = np.full((x.size, 1), k)
    np.testing.assert_allclose(
        tab.effectiveness(nodes, col), analytic.effectiveness(nodes, col), rtol=0, atol=1e-12
    )


def _two_node_source() -> HarmonicModel:
    """A source whose F·e^{λg} varies with g (a 3rd harmonic), so linear in g is a claim."""
    model, *_ = _random_harmonic(np.random.default_rng(23), (1, 3))
    return model


@pytest.mark.parametrize("coil", [None, 0])
def test_two_node_gap_grid_is_linear_in_scaled_force(coil) -> None:
    src = _two_node_source()
    u = np.linspace(-0.24, 0.24, 1921)
    g0, g1 = 1.0e-3, 3.0e-3
    tab = TabulatedModel.from_model(src, u, [g0, g1], coil=coil)
    # at the two nodes: the source, to spline accuracy
    rng = np.random.default_rng(24)
    x = rng.uniform(-0.09, 0.09, 200)
    # a shared map is coil 0's profile, set at every coil's centre: compare coil 0 there
    coils = np.tile(np.arange(N), (200, 1)) if coil is None else np.zeros((200, 1), dtype=int)
    for g in (g0, g1):
        poses = np.stack([x, np.full_like(x, g), np.zeros_like(x)], axis=1)
        got, want = tab.effectiveness(poses, coils), src.effectiveness(poses, coils)
        assert np.all(_peak_error(got, want) < 1e-6)
    # in between: exactly linear in g of F·e^{λ g}
    uu = rng.uniform(-0.2, 0.2, 500)
    kk = rng.integers(0, N, 500)
    e0 = tab.lookup(uu, np.full(500, g0), kk) * np.exp(LAM * g0)
    e1 = tab.lookup(uu, np.full(500, g1), kk) * np.exp(LAM * g1)
    scale = np.abs(e0).max()
    for s in (0.5, 0.25, 0.9):
        g = g0 + s * (g1 - g0)
        mid = tab.lookup(uu, np.full(500, g), kk) * np.exp(LAM * g)
        np.testing.assert_allclose(mid, (1 - s) * e0 + s * e1, rtol=0, atol=1e-13 * scale)
    # and that is not the source in between (the 3rd harmonic decays faster): not vacuous
    gm = 0.5 * (g0 + g1)
    poses = np.stack([x, np.full_like(x, gm), np.zeros_like(x)], axis=1)
    mid_error = _peak_error(tab.effectiveness(poses, coils), src.effectiveness(poses, coils))
    assert np.all(mid_error[:2] > 1e-3)


def test_multi_node_gap_grid_is_the_documented_hermite() -> None:
    """Spline in u per gap node (scipy, not-a-knot) and a Catmull-Rom Hermite in g."""
    src, *_ = _random_harmonic(np.random.default_rng(25), (1, 3, 5))
    u = np.linspace(-0.06, 0.06, 241)
    gaps = np.linspace(1.0e-3, 3.0e-3, 5)
    tab = TabulatedModel.from_model(src, u, gaps)
    k = 4
    scaled = tab.values[k] * np.exp(LAM * gaps)[None, :, None]  # (3, gaps, u)
    splines = [CubicSpline(u, scaled[:, j, :], axis=1) for j in range(gaps.size)]
    rng = np.random.default_rng(26)
    uu = rng.uniform(u[0], u[-1], 400)
    gg = np.concatenate([rng.uniform(gaps[0], gaps[-1], 396), gaps[[0, 1, 3, 4]]])
    dg = gaps[1] - gaps[0]
    node_vals = np.array([sp(uu) for sp in splines])  # (gaps, 3, k)
    ng = gaps.size
    slopes = np.empty_like(node_vals)  # finite-difference slopes per unit index
    slopes[0] = node_vals[1] - node_vals[0]
    slopes[-1] = node_vals[-1] - node_vals[-2]
    slopes[1:-1] = 0.5 * (node_vals[2:] - node_vals[:-2])
    fg = (gg - gaps[0]) / dg
    jg = np.minimum(np.floor(fg), ng - 2).astype(int)
    s = fg - jg
    cols = np.arange(400)
    v0, v1 = node_vals[jg, :, cols], node_vals[jg + 1, :, cols]  # (k, 3)
    m0, m1 = slopes[jg, :, cols], slopes[jg + 1, :, cols]
    s = s[:, None]
    herm = (
        (2 * s**3 - 3 * s**2 + 1) * v0
        + (s**3 - 2 * s**2 + s) * m0
        + (-2 * s**3 + 3 * s**2) * v1
        + (s**3 - s**2) * m1
    )
    want = herm.T * np.exp(-LAM * gg)
    got = tab.lookup(uu, gg, np.full(400, k))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    # and the map is close to the source in between the 0.5 mm gap nodes
    poses = np.stack([src.coil_centres[k] - uu, gg, np.zeros(400)], axis=1)
    ref = src.effectiveness(poses, np.full((400, 1), k))
    assert np.all(_peak_error(tab.effectiveness(poses, np.full((400, 1), k)), ref) < 2e-3)


# ---- C¹ continuity -----------------------------------------------------------------------

H = 1e-9  # [m] the one-sided step of the kink detector


def _kink(fn, x0: float, h: float = H) -> tuple[float, float, float]:
    """(value jump, slope jump, |slope|) of fn (3 rows) at x0, the largest over the rows.

    From x0 + h·(-2, -1, 0, 1, 2): each side's two points lie in one piece, so the left
    and right limits (linear extrapolation to x0) and one-sided slopes come from
    different pieces; for a C² function the jumps are O(h² f'') and O(h f'').
    """
    l2, l1, mid, r1, r2 = fn(x0 + h * np.arange(-2.0, 3.0)).T
    s_left, s_right = (l1 - l2) / h, (r2 - r1) / h
    value_jump = np.maximum(np.abs(2 * l1 - l2 - mid), np.abs(2 * r1 - r2 - mid))
    return (
        float(np.max(value_jump)),
        float(np.max(np.abs(s_right - s_left))),
        float(np.max(np.abs(s_left))),
    )


@pytest.fixture(scope="module")
def smooth_map() -> TabulatedModel:
    src, *_ = _random_harmonic(np.random.default_rng(31), (1, 3))
    return TabulatedModel.from_model(
        src, np.linspace(-0.05, 0.05, 401), np.linspace(1.0e-3, 3.0e-3, 5)
    )


@pytest.mark.parametrize("gap", [1.37e-3, 2.0e-3, 2.81e-3])
def test_tabulated_lookup_is_c1_in_u(smooth_map: TabulatedModel, gap: float) -> None:
    tab = smooth_map
    k = 6
    u = tab.u

    def model_fn(x):
        return tab.lookup(x, np.full(x.shape, gap), np.full(x.shape, k))

    def linear_fn(x):  # a C⁰ interpolant of the same nodes: slope jumps at every node
        nodes = tab.lookup(u, np.full(u.shape, gap), np.full(u.shape, k))
        return np.array([np.interp(x, u, row) for row in nodes])

    for i in (37, 150, 201, 333):
        value_jump, slope_jump, slope = _kink(model_fn, float(u[i]))
        assert value_jump < 1e-5 * H * slope
        assert slope_jump < 1e-5 * slope
        # the detector catches a kink: the C⁰ interpolant fails it by orders of magnitude
        _, lin_jump, _ = _kink(linear_fn, float(u[i]))
        assert lin_jump > 1e2 * 1e-5 * slope


@pytest.mark.parametrize("uu", [-0.0317, 0.004, 0.0219])
def test_tabulated_lookup_is_c1_in_gap(smooth_map: TabulatedModel, uu: float) -> None:
    tab = smooth_map
    k = 3
    gaps = tab.gaps

    def model_fn(g):
        return tab.lookup(np.full(g.shape, uu), g, np.full(g.shape, k))

    def linear_fn(g):  # linear in g of F·e^{λg} between the same nodes: C⁰ only
        nodes = tab.lookup(np.full(gaps.shape, uu), gaps, np.full(gaps.shape, k))
        nodes = nodes * np.exp(LAM * gaps)
        return np.array([np.interp(g, gaps, row) for row in nodes]) * np.exp(-LAM * g)

    for j in (1, 2, 3):
        value_jump, slope_jump, slope = _kink(model_fn, float(gaps[j]))
        assert value_jump < 1e-5 * H * slope
        assert slope_jump < 1e-5 * slope
        _, lin_jump, _ = _kink(linear_fn, float(gaps[j]))
        assert lin_jump > 1e2 * 1e-5 * slope


# ---- the float path ----------------------------------------------------------------------


def _maps_for_paths() -> list[TabulatedModel]:
    """Per-coil and shared maps, 2-node and 7-node gap grids, with a non-zero moment."""
    src, *_ = _random_harmonic(np.random.default_rng(41), (1, 3, 5))
    u = np.linspace(-0.24, 0.24, 961)
    out = []
    for gaps in (np.array([0.5e-3, 3.5e-3]), np.linspace(0.5e-3, 3.5e-3, 7)):
        for coil in (None, 2):
            base = TabulatedModel.from_model(src, u, gaps, coil=coil)
            values = base.values.copy()
            values[:, 2] = 4e-3 * values[:, 1] - 1e-3 * values[:, 0]  # a couple [N·m/A]
            out.append(base)
            out.append(TabulatedModel(P, u, gaps, values, base.coil_offsets, "zero"))
    return out


def test_float_path_equals_the_array_path() -> None:
    rng = np.random.default_rng(42)
    for tab in _maps_for_paths():
        poses = _poses(rng, 60)
        # poses on the grid's edges: a gap node at each end, a u node of a coil
        poses[0] = (0.01, tab.gaps[0], 0.0)
        poses[1] = (-0.02, tab.gaps[-1], 0.0)
        poses[2] = (tab.coil_centres[4] - tab.u[500], 2e-3, 0.0)
        poses[3] = (tab.coil_centres[9] - tab.u[-1], 2e-3, 0.0)  # coil 9 at the last u node
        poses[4] = (tab.coil_centres[0] - tab.u[0], 2e-3, 0.0)  # coil 0 at the first u node
        for a in (1, 5, N):
            coils = _coil_sets(rng, 60, a)
            coils[3, 0], coils[4, 0] = 9, 0
            arr = tab.effectiveness(poses, coils)
            one = _float_path(tab, poses, coils)
            np.testing.assert_allclose(one, arr, rtol=1e-12, atol=1e-13 * np.abs(arr).max())


@pytest.mark.parametrize("coil", [None, 0])
def test_coordinate_within_the_slack_below_the_first_u_node(coil) -> None:
    src = MaglevModel(P)
    u = np.linspace(-0.05, 0.05, 401)
    tab = TabulatedModel.from_model(src, u, np.linspace(1e-3, 3e-3, 3), coil=coil)
    k = 3
    px = float(tab.coil_centres[k] - u[0]) + 1e-13  # u_k = u[0] - 1e-13 m: in the slack
    pose = np.array([[px, 2e-3, 0.0]])
    want = src.effectiveness(pose, np.array([[k]]))[0, :, 0]
    one = np.array(tab.effectiveness_at((px, 2e-3, 0.0), (k,))[0])
    np.testing.assert_allclose(one, want, rtol=0, atol=1e-9)  # the float path is right
    arr = tab.effectiveness(pose, np.array([[k]]))[0, :, 0]
    np.testing.assert_allclose(arr, want, rtol=0, atol=1e-9)  # Fx comes out sign-flipped


# ---- outside the map ---------------------------------------------------------------------


def test_clearance_outside_the_map_names_pz() -> None:
    tab = TabulatedModel.from_model(MaglevModel(P), U_WIDE[::4], np.linspace(1.5e-3, 2.5e-3, 3))
    tab2 = TabulatedModel.from_model(MaglevModel(P), U_WIDE[::4], [1.5e-3, 2.5e-3])
    for m in (tab, tab2):
        for pz in (1.0e-3, 3.0e-3):
            with pytest.raises(ProblemError, match=r"^pz:"):
                m.effectiveness(np.array([[0.0, 2e-3, 0.0], [0.0, pz, 0.0]]), np.array([[4], [4]]))
            with pytest.raises(ProblemError, match=r"^pz:"):
                m.effectiveness_at((0.0, pz, 0.0), (4,))
        # θ moves a far coil's clearance out of the map at a pz inside it
        with pytest.raises(ProblemError, match=r"^pz:"):
            m.effectiveness(np.array([[0.0, 2e-3, 8e-3]]), np.array([[0, 9]]))
        with pytest.raises(ProblemError, match=r"^pz:"):
            m.effectiveness_at((0.0, 2e-3, 8e-3), (0, 9))
        m.effectiveness(np.array([[0.0, 2.5e-3, 0.0], [0.0, 1.5e-3, 0.0]]), np.array([[4], [4]]))


def test_coordinate_outside_the_u_grid() -> None:
    src = MaglevModel(P)
    u = np.linspace(-0.05, 0.05, 201)
    gaps = np.linspace(1e-3, 3e-3, 3)
    err = TabulatedModel.from_model(src, u, gaps, outside="error")
    zero = TabulatedModel.from_model(src, u, gaps, outside="zero")
    assert err.outside == "error" and zero.outside == "zero"
    px = 0.01  # coil 4 (c = -0.0159) inside, coil 9 (c = 0.143) outside
    pose = np.array([[px, 2e-3, 1e-3]])
    with pytest.raises(ProblemError, match=r"^px: coil 9's") as info:
        err.effectiveness(pose, np.array([[4, 9]]))
    assert "outside='error'" in str(info.value)
    with pytest.raises(ProblemError, match=r"^px: coil 0's"):
        err.effectiveness(pose, np.array([[4, 0]]))
    with pytest.raises(ProblemError, match=r"^px: coil 9's"):
        err.effectiveness_at((px, 2e-3, 1e-3), (4, 9))
    gz = zero.effectiveness(pose, np.array([[4, 9, 5]]))
    assert (gz[0, :, 1] == 0.0).all()
    inside = err.effectiveness(pose, np.array([[4, 5]]))[0]
    np.testing.assert_array_equal(gz[0][:, [0, 2]], inside)
    assert np.abs(inside).min() > 1e-3  # the coils inside carry force
    one = np.array(zero.effectiveness_at((px, 2e-3, 1e-3), (4, 9, 5))).T
    assert (one[:, 1] == 0.0).all()
    np.testing.assert_allclose(one, gz[0], rtol=1e-12, atol=1e-14)


# ---- files -------------------------------------------------------------------------------


def _file_maps() -> list[TabulatedModel]:
    src, *_ = _random_harmonic(np.random.default_rng(51), (1, 3))
    u = np.linspace(-0.24, 0.24, 97)
    gaps = np.linspace(0.5e-3, 3.5e-3, 4)
    return [
        TabulatedModel.from_model(src, u, gaps, outside="error"),
        TabulatedModel.from_model(src, u, gaps, coil=3, outside="zero"),
    ]


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_save_and_load_round_trip_exactly(tmp_path, suffix: str) -> None:
    rng = np.random.default_rng(52)
    poses = _poses(rng, 40)
    coils = np.tile(np.arange(N), (40, 1))
    for j, tab in enumerate(_file_maps()):
        path = tab.save(tmp_path / f"map{j}{suffix}")
        assert path.exists() and path.suffix == suffix
        assert sorted(p.name for p in tmp_path.iterdir() if f"map{j}" in p.name) == [path.name]
        back = TabulatedModel.load(path, P)
        for name in ("u", "gaps", "values", "coil_offsets"):
            assert np.array_equal(getattr(back, name), getattr(tab, name)), name
        assert np.array_equal(np.array(back.outside), np.array(tab.outside))
        assert back.outside == tab.outside and back.shared == tab.shared
        np.testing.assert_array_equal(
            back.effectiveness(poses, coils), tab.effectiveness(poses, coils)
        )
        assert _float_path(back, poses[:3], coils[:3]).tolist() == (
            _float_path(tab, poses[:3], coils[:3]).tolist()
        )


def test_csv_header_names_the_units(tmp_path) -> None:
    tab = _file_maps()[1]
    text = tab.save(tmp_path / "m.csv").read_text(encoding="utf-8")
    header = [line for line in text.splitlines() if line.startswith("#")]
    head = "\n".join(header)
    assert "[m]" in head and "[N/A]" in head and "[N*m/A]" in head
    lines = text.splitlines()
    assert lines[len(header)] == ",".join(CSV_COLUMNS)
    rows = lines[len(header) + 1 :]
    assert len(rows) == tab.gaps.size * tab.u.size
    assert all(r.startswith("-1,") for r in rows)  # a shared map


def test_bad_files_raise(tmp_path) -> None:
    tab = _file_maps()[0]
    for bad in ("m.txt", "m", "m.npz.bak"):
        with pytest.raises(ProblemError, match=r"^path:"):
            tab.save(tmp_path / bad)
    (tmp_path / "m.txt").write_text("x\n")
    with pytest.raises(ProblemError, match=r"^path:"):
        TabulatedModel.load(tmp_path / "m.txt", P)
    lines = tab.save(tmp_path / "good.csv").read_text(encoding="utf-8").splitlines()
    n_head = sum(line.startswith("#") for line in lines)
    # a missing row
    missing = lines[: n_head + 5] + lines[n_head + 6 :]
    (tmp_path / "missing.csv").write_text("\n".join(missing) + "\n", encoding="utf-8")
    with pytest.raises(ProblemError, match=r"^missing\.csv: .*rows"):
        TabulatedModel.load(tmp_path / "missing.csv", P)
    # a wrong column header
    wrong = list(lines)
    wrong[n_head] = wrong[n_head].replace("fz_N_per_A", "fy_N_per_A")
    (tmp_path / "wrong.csv").write_text("\n".join(wrong) + "\n", encoding="utf-8")
    with pytest.raises(ProblemError, match=r"^wrong\.csv: expected the column header"):
        TabulatedModel.load(tmp_path / "wrong.csv", P)
    # the intact file loads
    TabulatedModel.load(tmp_path / "good.csv", P)


def _csv_lines(tmp_path) -> tuple[list[str], int]:
    lines = _file_maps()[1].save(tmp_path / "good.csv").read_text(encoding="utf-8").splitlines()
    return lines, sum(line.startswith("#") for line in lines) + 1  # + the column header


def test_csv_with_a_duplicated_row_raises(tmp_path) -> None:
    lines, first = _csv_lines(tmp_path)
    bad = [*lines[: first + 5], lines[first + 6], *lines[first + 6 :]]  # 5 gone, 6 twice
    assert len(bad) == len(lines)
    (tmp_path / "dup.csv").write_text("\n".join(bad) + "\n", encoding="utf-8")
    with pytest.raises(ProblemError, match=r"^dup\.csv: "):
        TabulatedModel.load(tmp_path / "dup.csv", P)


@pytest.mark.parametrize("defect", ["short", "text"])
def test_csv_with_a_malformed_row_raises_problem_error(tmp_path, defect: str) -> None:
    lines, first = _csv_lines(tmp_path)
    row = lines[first + 3]
    lines[first + 3] = row.rsplit(",", 1)[0] if defect == "short" else row + "x"
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(ProblemError, match=r"^bad\.csv: "):
        TabulatedModel.load(tmp_path / "bad.csv", P)


# ---- constructor validation --------------------------------------------------------------


def _ctor_args() -> dict:
    u = np.linspace(-0.05, 0.05, 11)
    gaps = np.array([1e-3, 2e-3, 3e-3])
    return {"u": u, "gaps": gaps, "values": np.ones((1, 3, 3, 11))}


def _nan_values() -> np.ndarray:
    v = np.ones((N, 3, 3, 11))
    v[7, 1, 2, 4] = np.nan
    return v


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        ({"u": np.r_[np.linspace(-0.05, 0.04, 10), 0.0501]}, r"^u: .*uniform"),
        ({"u": np.linspace(-0.05, 0.05, 11)[::-1]}, r"^u: .*increasing"),
        ({"u": [0.0, 1e-3, 2e-3], "values": np.ones((1, 3, 3, 3))}, r"^u: expected >= 4"),
        ({"gaps": [2e-3], "values": np.ones((1, 3, 1, 11))}, r"^gaps: expected >= 2"),
        ({"gaps": [0.0, 1e-3, 2e-3]}, r"^gaps: clearances must be > 0"),
        ({"gaps": [-1e-3, 0.0, 1e-3]}, r"^gaps: clearances must be > 0"),
        ({"gaps": [1e-3, 2e-3, 4e-3]}, r"^gaps: .*uniform"),
        ({"values": _nan_values()}, re.escape("values[7, 1, 2, 4]: must be finite")),
        ({"values": np.ones((2, 3, 3, 11))}, r"^values: expected shape"),
        ({"values": np.ones((1, 3, 11, 3))}, r"^values: expected shape"),
        ({"values": np.ones((3, 3, 11))}, r"^values: expected shape"),
        ({"values": "ones"}, r"^values: expected shape"),
        ({"outside": "bogus"}, r"^outside: "),
        ({"coil_offsets": np.zeros(N - 1)}, r"^coil_offsets: "),
    ],
)
def test_tabulated_constructor_rejects_bad_input(change: dict, pattern: str) -> None:
    args = _ctor_args()
    TabulatedModel(P, **args)  # the base case is valid
    args.update(change)
    with pytest.raises(ProblemError, match=pattern):
        TabulatedModel(P, **args)


def test_from_field_rejects_a_non_plant() -> None:
    with pytest.raises(ProblemError, match=r"^plant:"):
        TabulatedModel.from_field(MaglevModel(P), U_WIDE, GAPS_FINE)  # type: ignore[arg-type]
    with pytest.raises(ProblemError, match=r"^params:"):
        TabulatedModel(object(), **_ctor_args())  # type: ignore[arg-type]


# ---- the true plant's field --------------------------------------------------------------


def test_map_of_the_true_field_matches_the_true_plant() -> None:
    plant = TrueMaglevActuator(seed=1)
    u = np.linspace(-0.3, 0.3, 2401)
    gaps = np.linspace(1e-3, 3e-3, 21)
    tab = TabulatedModel.from_field(plant, u, gaps)
    assert tab.shared and tab.outside == "zero"
    np.testing.assert_array_equal(tab.coil_centres, plant.coil_centres)
    rng = np.random.default_rng(61)
    k = 200
    px = rng.uniform(-0.09, 0.09, k)
    pz = rng.uniform(1.6e-3, 2.4e-3, k)
    th = rng.uniform(-3e-4, 3e-4, k)
    want = plant.effectiveness_many(px, pz, th)
    got = tab.effectiveness(np.stack([px, pz, th], axis=1), np.tile(np.arange(N), (k, 1)))
    err = np.max(np.abs(got - want)) / np.max(np.abs(want))
    assert err < 2e-5
    # the map is of the true field, not of the first-harmonic model (not vacuous)
    analytic = MaglevModel(P, plant.tolerances.coil_offsets).effectiveness(
        np.stack([px, pz, th], axis=1), np.tile(np.arange(N), (k, 1))
    )
    assert np.max(np.abs(analytic - want)) / np.max(np.abs(want)) > 1e3 * err


# ---- a Plan on the new models ------------------------------------------------------------


def _plan_models() -> list:
    harm, *_ = _random_harmonic(np.random.default_rng(71), (1, 3, 5))
    analytic = MaglevModel(P, np.random.default_rng(72).normal(0, 0.2e-3, N))
    return [
        harm,
        TabulatedModel.from_model(analytic, U_WIDE, np.linspace(1.5e-3, 2.5e-3, 5), coil=0),
        TabulatedModel.from_model(harm, U_WIDE, [1.5e-3, 2.5e-3]),
    ]


@pytest.mark.parametrize("which", [0, 1, 2])
def test_plan_on_harmonic_and_tabulated_models(which: int) -> None:
    model = _plan_models()[which]
    act = LinearMaglevActuator()
    plan = act.plan(5, model=model)
    lo, hi = act.scheme(5).stroke
    k = 161
    x = np.linspace(lo, hi, k)
    poses = np.stack([x, np.full(k, 2e-3), np.linspace(-1e-3, 1e-3, k)], axis=1)
    w = np.tile([10.0, 10.0, 0.0], (k, 1))
    path = plan.run(w, poses)
    assert path.all_ok and path.currents.shape == (k, N)
    cur = path.currents
    # Γ i = w with the model's own Γ of all coils
    gam = model.effectiveness(poses, np.tile(np.arange(N), (k, 1)))
    np.testing.assert_allclose(np.einsum("kmn,kn->km", gam, cur), w, rtol=0, atol=1e-9)
    # KKT of min Σ i²/d s.t. Γ_A i = w: i_A = D Γ_Aᵀ λ, λ = (Γ_A D Γ_Aᵀ)⁻¹ w; others 0
    coils, d = act.scheme(5).active(poses)
    gam_a = model.effectiveness(poses, coils)
    for j in range(k):
        ga, dj = gam_a[j], d[j]
        lam = np.linalg.solve((ga * dj) @ ga.T, w[j])
        i_a = dj * (ga.T @ lam)
        np.testing.assert_allclose(cur[j, coils[j]], i_a, rtol=1e-9, atol=1e-10)
        off = np.setdiff1d(np.arange(N), coils[j])
        assert (cur[j, off] == 0.0).all()
    # one sample at a time (the float path) is the same
    fresh = act.plan(5, model=model)
    step = np.array([fresh.step(w[j], poses[j]).currents for j in range(k)])
    np.testing.assert_allclose(step, cur, rtol=1e-12, atol=1e-12)
    # the model is what the plan used: the analytic model's currents differ
    other = act.plan(5).run(w, poses).currents
    assert np.abs(other - cur).max() > 1e-3
