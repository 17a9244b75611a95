"""The HPPA-like planar model against independent truth.

* a filament Lorentz integral of the first-harmonic field, written here from the field
  of a 45°-rotated 2-D Halbach array (no project code): Γ to 1e-9 at zero rotation, and
  the pose-aware form's error at 1 mrad of tilt;
* §3.2's zero-rotation formulas written out;
* the exact equivariance of the two orientations under a 90° rotation of the array;
* the data sheet's derived numbers (§3.1), the layout, the schedule's weights and counts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from allocator.errors import OutOfDomain, OutOfStroke, ProblemError, SingularProblem
from plants import PlanarMaglevActuator, PlanarParameters
from plants.maglev.geometry import coil_frame
from plants.maglev.model import MaglevModel
from plants.maglev.params import MaglevParameters
from plants.maglev.planar.model import PlanarModel, rotation_entries
from plants.maglev.planar.schedule import PlanarSchedule
from tests import REPO_ROOT

P = PlanarParameters()
TN = P.tau_n
LAM = math.pi / TN
GL_X, GL_W = np.polynomial.legendre.leggauss(48)  # exact to ~1e-16 for these waves


def _rot(rx: float, ry: float, rz: float) -> np.ndarray:
    """R = Rz Ry Rx, written here."""
    cx, sx, cy, sy, cz, sz = (f(a) for a in (rx, ry, rz) for f in (math.cos, math.sin))
    rxm = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rym = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rzm = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rzm @ rym @ rxm


def _field_t(xi: np.ndarray) -> np.ndarray:
    """First-harmonic B (3, k) [T] at translator-frame points xi (3, k), below the face.

    The 45° quasi-Halbach's Bz·cos(π x_m/τ)cos(π y_m/τ) is, in coil axes, the sum of two
    waves of amplitude Bz/2 along x and y; each is div- and curl-free with decay
    e^{λζ} below the face (ζ < 0).
    """
    a = 0.5 * P.b_z * np.exp(LAM * xi[2])
    return np.array(
        [
            -a * np.sin(LAM * xi[0]),
            -a * np.sin(LAM * xi[1]),
            a * (np.cos(LAM * xi[0]) + np.cos(LAM * xi[1])),
        ]
    )


def _loop(c: tuple[float, float], orientation: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The coil as four filaments (start, end) [m], clockwise seen from above.

    Long sides τn apart and 4τn long between the end-bundle centres (§3.1).
    """
    hx, hy = (0.5 * TN, 2.0 * TN) if orientation == 0 else (2.0 * TN, 0.5 * TN)
    cx, cy = c
    corners = [
        np.array([cx - hx, cy + hy, 0.0]),
        np.array([cx + hx, cy + hy, 0.0]),
        np.array([cx + hx, cy - hy, 0.0]),
        np.array([cx - hx, cy - hy, 0.0]),
    ]
    return [(corners[k], corners[(k + 1) % 4]) for k in range(4)]


def _filament_wrench(c: tuple[float, float], orientation: int, pose: np.ndarray) -> np.ndarray:
    """[F; T] on the translator per ampere: −N ∮ dl × B, torque about the centre of mass."""
    rot = _rot(*pose[3:])
    p = pose[:3]
    p_cm = p + rot @ np.array([0.0, 0.0, P.com_height])
    force, torque = np.zeros(3), np.zeros(3)
    for a, b in _loop(c, orientation):
        pts = a[:, None] + (b - a)[:, None] * (0.5 + 0.5 * GL_X)[None, :]
        dl = (b - a) * 0.5  # d(point)/d(node) times the node weights below
        b_w = rot @ _field_t(rot.T @ (pts - p[:, None]))
        df = -P.turns * np.cross(np.broadcast_to(dl[:, None], pts.shape).T, b_w.T) * GL_W[:, None]
        force += df.sum(axis=0)
        torque += np.cross((pts - p_cm[:, None]).T, df).sum(axis=0)
    return np.concatenate((force, torque))


def _model_column(c: tuple[float, float], orientation: int, pose: np.ndarray) -> np.ndarray:
    model = PlanarModel(P, layout=(np.array([c] * 6), np.array([orientation] * 6)))
    return model.effectiveness(pose[None, :], np.zeros((1, 1), dtype=np.intp))[0, :, 0]


def _section_32(c: tuple[float, float], orientation: int, pose: np.ndarray) -> np.ndarray:
    """§3.2 at zero rotation, written out."""
    px, py, pz = pose[:3]
    dx, dy = px - c[0], py - c[1]
    k = 4 * P.turns * P.b_z * TN * math.exp(-LAM * pz)
    kz = 4 * math.sqrt(2) * P.turns * P.b_xy * TN * math.exp(-LAM * pz)
    kt = 2 * math.sqrt(2) * P.turns * P.b_xy * TN**2 * math.exp(-LAM * pz)
    phx, phy = math.pi * dx / TN, math.pi * dy / TN
    if orientation == 0:
        f = np.array([k * math.sin(phx), 0.0, kz * math.cos(phx)])
        t_int = np.array([-kt * math.sin(phy), 0.0, 0.0])
    else:
        f = np.array([0.0, k * math.sin(phy), kz * math.cos(phy)])
        t_int = np.array([0.0, kt * math.sin(phx), 0.0])
    r = np.array([c[0] - px, c[1] - py, -pz - P.com_height])
    return np.concatenate((f, t_int + np.cross(r, f)))


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


CASES = [
    ((0.0, 0.0), 0, (0.004, -0.011, 1e-3)),
    ((0.0265, -0.04), 1, (0.013, 0.002, 0.5e-3)),
    ((-0.05, 0.03), 0, (-0.031, 0.047, 2e-3)),
    ((0.06, 0.01), 1, (0.071, -0.007, 1.3e-3)),
]


@pytest.mark.parametrize(("c", "o", "pos"), CASES)
def test_gamma_equals_a_filament_lorentz_integral_at_zero_rotation(
    c: tuple[float, float], o: int, pos: tuple[float, float, float]
) -> None:
    pose = np.array([*pos, 0.0, 0.0, 0.0])
    truth = _filament_wrench(c, o, pose)
    assert _rel(_model_column(c, o, pose), truth) <= 1e-9
    assert _rel(_section_32(c, o, pose), truth) <= 1e-9


@pytest.mark.parametrize(("c", "o", "pos"), CASES)
def test_gamma_is_section_32_exactly_at_zero_rotation(
    c: tuple[float, float], o: int, pos: tuple[float, float, float]
) -> None:
    pose = np.array([*pos, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(
        _model_column(c, o, pose), _section_32(c, o, pose), rtol=1e-13, atol=1e-15
    )


def _tilt_errors(angle: float) -> tuple[float, float]:
    """Worst relative error of the pose-aware form and of the zero-rotation formula
    against the filament integral, over the cases and four rotations of ``angle``."""
    pose_aware = flat = 0.0
    for c, o, pos in CASES:
        for rot in ((angle, 0, 0), (0, angle, 0), (0, 0, angle), (angle, -angle, angle)):
            pose = np.array([*pos, *rot])
            truth = _filament_wrench(c, o, pose)
            pose_aware = max(pose_aware, _rel(_model_column(c, o, pose), truth))
            flat = max(flat, _rel(_section_32(c, o, np.array([*pos, 0, 0, 0])), truth))
    return pose_aware, flat


def test_the_pose_aware_form_at_1_mrad() -> None:
    """§3.2: about 0.25 % at 1 mrad (measured 0.19 %); ignoring the rotation 0.71 %."""
    pose_aware, flat = _tilt_errors(1e-3)
    assert 1e-5 < pose_aware < 2.5e-3
    assert flat > 3 * pose_aware


def test_the_general_branch_equals_the_zero_rotation_basis_form() -> None:
    """At R = I the basis form (angle-difference identity, one product; blocks of
    poses, and Python floats for one pose) equals the general branch to rounding."""
    import plants.maglev.planar.model as pm

    model = PlanarModel(P)
    rng = np.random.default_rng(3)
    k = pm._FLAT_BLOCK + 5  # two blocks
    poses = np.column_stack(
        [rng.uniform(-0.09, 0.09, (k, 2)), rng.uniform(5e-4, 3e-3, k), np.zeros((k, 3))]
    )
    coils = np.stack([rng.permutation(84)[:40] for _ in range(k)])
    tiny = poses.copy()
    tiny[:, 5] = 1e-300  # the general branch with cos = 1, sin = 1e-300: R = I
    general = model._gamma(tiny, coils)
    scale = np.abs(general).max()
    np.testing.assert_allclose(model._gamma(poses, coils), general, rtol=0, atol=1e-13 * scale)
    for j in range(3):  # and on floats, one pose
        one = model._gamma(poses[j : j + 1], coils[j : j + 1])
        np.testing.assert_allclose(one[0], general[j], rtol=0, atol=1e-13 * scale)


def _q90() -> np.ndarray:
    return np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def _angles(m: np.ndarray) -> tuple[float, float, float]:
    """(rx, ry, rz) of R = Rz Ry Rx."""
    return math.atan2(m[2, 1], m[2, 2]), -math.asin(m[2, 0]), math.atan2(m[1, 0], m[0, 0])


@pytest.mark.parametrize("o", [0, 1])
def test_the_orientations_are_one_coil_turned_by_90_degrees(o: int) -> None:
    """Turning stator and translator by Q = Rz(90°): an orientation-o coil at c becomes an
    orientation-(1 − o) coil at Qc, the pose (Qp, Q R Qᵀ) (the field is invariant under
    the translator's own 90° turn), and Γ turns as blkdiag(Q, Q)."""
    q = _q90()
    rng = np.random.default_rng(11 + o)
    for _ in range(5):
        c = rng.uniform(-0.1, 0.1, 2)
        p = np.array([*rng.uniform(-0.1, 0.1, 2), rng.uniform(1.5e-3, 3e-3)])
        rot = rng.uniform(-2e-3, 2e-3, 3)
        g = _model_column(tuple(c), o, np.array([*p, *rot]))
        qc = (q @ np.array([*c, 0.0]))[:2]
        r2 = q @ _rot(*rot) @ q.T
        pose2 = np.array([*(q @ p), *_angles(r2)])
        g2 = _model_column(tuple(qc), 1 - o, pose2)
        np.testing.assert_allclose(g2[:3], q @ g[:3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(g2[3:], q @ g[3:], rtol=0, atol=1e-13)


def test_the_model_rotation_is_rz_ry_rx() -> None:
    angles = [(1e-3, 0, 0), (0, -2e-3, 0), (0, 0, 5e-3), (2e-3, -1e-3, 4e-3)]
    poses = np.array([[0.0, 0.0, 1e-3, *a] for a in angles])
    many = np.stack([np.broadcast_to(e, (4, 1))[:, 0] for e in rotation_entries(poses)], axis=1)
    for j, a in enumerate(angles):
        np.testing.assert_allclose(many[j].reshape(3, 3), _rot(*a), rtol=0, atol=1e-16)
        one = np.array(rotation_entries(poses[j : j + 1])).reshape(3, 3)  # the float form
        np.testing.assert_allclose(one, _rot(*a), rtol=0, atol=1e-16)


def test_the_planar_frame_restricted_to_one_row_is_the_linear_frame() -> None:
    """The linear actuator's coil frame is the planar q = Rᵀ(c − p) at rx = rz = 0 for a
    coil at depth f, and both models evaluate the one shared wave force."""
    rng = np.random.default_rng(5)
    f = 5.26e-3
    for _ in range(10):
        x, z, th, c = (
            rng.uniform(-0.05, 0.05),
            rng.uniform(1e-3, 3e-3),
            rng.uniform(-0.05, 0.05),
            rng.uniform(-0.1, 0.1),
        )
        q = _rot(0.0, th, 0.0).T @ np.array([c - x, 0.0, -f - z])
        u, gap = coil_frame(x, z, math.cos(th), math.sin(th), c, f)
        assert u == pytest.approx(q[0], abs=1e-15)
        assert gap == pytest.approx(-q[2] - f, abs=1e-15)
    import plants.maglev.model as linear_model
    import plants.maglev.planar.model as planar_model

    assert linear_model.wave_force is planar_model.wave_force
    # and the linear actuator still meets seed 000's eq. 3 (θ = 0)
    mp = MaglevParameters()
    lin = MaglevModel(mp)
    pose = np.array([[0.004, 2e-3, 0.0]])
    g = lin.effectiveness(pose, np.arange(10)[None, :])[0]
    phi = np.pi * (0.004 - lin.coil_centres) / mp.tau_n
    np.testing.assert_allclose(g[0], mp.k_x * np.exp(-mp.lam * 2e-3) * np.sin(phi), rtol=1e-12)


# ---- the data sheet and the layout ---------------------------------------------------------


def test_the_data_sheet_numbers() -> None:
    assert P.b_xy == P.b_z / math.sqrt(2.0)
    assert round(P.b_xy, 3) == 0.304
    assert P.k == pytest.approx(6.08, abs=0.005)
    assert P.k_t == pytest.approx(0.054, abs=0.0005)
    g1 = math.exp(-P.lam * 1e-3)
    assert P.k * g1 == pytest.approx(5.09, abs=0.005)
    assert P.k_t * g1 == pytest.approx(0.045, abs=0.0005)
    assert P.k_z == pytest.approx(P.k, rel=1e-15)  # one amplitude for all components
    assert P.stator_size[0] == pytest.approx(0.477, abs=5e-4)
    assert P.stator_size[1] == pytest.approx(0.398, abs=5e-4)
    assert P.array_side == pytest.approx(0.283, abs=5e-4)
    for row in P.table():
        assert row.source.startswith(("[PAPER]", "[RECOLLECTION]", "[ESTIMATE]", "[DERIVED]"))


def test_the_layout() -> None:
    act = PlanarMaglevActuator()
    c, o = act.coil_positions, act.coil_orientations
    assert c.shape == (84, 2) and o.shape == (84,) and o.dtype.kind == "i"
    assert set(o.tolist()) == {0, 1} and (o == 0).sum() == 42
    assert len({tuple(x) for x in np.round(c, 9).tolist()}) == 84
    # the outlines (4.5τn × 1.5τn) do not overlap and fill the stator but two corners
    hx = np.where(o == 0, 0.75 * TN, 2.25 * TN)
    hy = np.where(o == 0, 2.25 * TN, 0.75 * TN)
    sx, sy = P.stator_size
    assert np.all(np.abs(c[:, 0]) + hx <= sx / 2 + 1e-12)
    assert np.all(np.abs(c[:, 1]) + hy <= sy / 2 + 1e-12)
    area = (4 * hx * hy).sum()
    assert area == pytest.approx(sx * sy - 2 * P.block_size**2, rel=1e-12)
    with pytest.raises(ProblemError, match=r"layout\.orientations"):
        PlanarModel(P, layout=(c, np.full(84, 2)))


def test_effectiveness_shapes_and_domain() -> None:
    act = PlanarMaglevActuator()
    g = act.effectiveness([0.01, 0.0, 1e-3, 0.0, 0.0, 0.0])
    assert g.shape == (6, 84)
    assert act.effectiveness_many(np.tile([0, 0, 1e-3, 0, 0, 0], (3, 1))).shape == (3, 6, 84)
    with pytest.raises(ProblemError, match="pz"):
        act.effectiveness([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ProblemError, match="ry"):
        act.effectiveness([0.0, 0.0, 1e-3, 0.0, 0.05, 0.0])
    with pytest.raises(ProblemError, match="lowest corner"):
        act.effectiveness([0.0, 0.0, 1e-3, 0.0, 0.015, 0.0])  # 2.1 mm drop at the corner
    with pytest.raises(ProblemError, match="pose"):
        act.effectiveness([0.0, 0.0, 1e-3])


# ---- the schedule ---------------------------------------------------------------------------


def _weights_by_hand(pose: np.ndarray, c: np.ndarray, o: np.ndarray) -> np.ndarray:
    """§3.3 written out, in translator axes."""
    rot = _rot(*pose[3:])
    out = []
    for cj, oj in zip(c, o, strict=True):
        q = rot.T @ (np.array([*cj, 0.0]) - pose[:3])
        hx, hy = (0.75 * TN, 2.25 * TN) if oj == 0 else (2.25 * TN, 0.75 * TN)
        s = max(abs(q[0]) + hx, abs(q[1]) + hy) - (P.array_side / 2 - P.edge_margin)
        ramp = 1.5 * TN
        out.append(1.0 if s <= 0 else 0.5 + 0.5 * math.cos(math.pi * s / ramp) if s < ramp else 0.0)
    return np.array(out)


def test_the_weights_are_section_33_and_the_counts_the_data_sheet() -> None:
    act = PlanarMaglevActuator()
    sch = act.schedule()
    rng = np.random.default_rng(2)
    (x0, x1), (y0, y1) = sch.stroke
    assert x1 - x0 == pytest.approx(0.194, abs=1e-3) and y1 - y0 == pytest.approx(0.115, abs=1e-3)
    for _ in range(6):
        pose = np.array(
            [rng.uniform(x0, x1), rng.uniform(y0, y1), 1e-3, *rng.uniform(-2e-3, 2e-3, 3)]
        )
        np.testing.assert_allclose(
            sch.weights(pose[None])[0],
            _weights_by_hand(pose, act.coil_positions, act.coil_orientations),
            atol=1e-12,
        )
    poses = np.zeros((3000, 6))
    poses[:, 0], poses[:, 1], poses[:, 2] = (
        rng.uniform(x0, x1, 3000),
        rng.uniform(y0, y1, 3000),
        1e-3,
    )
    d = sch.weights(poses)
    on, full = (d > 0).sum(axis=1), (d == 1).sum(axis=1)
    assert 26 <= on.min() and on.max() <= 33  # §3.1: 26-33 with weight > 0
    assert 18 <= full.min() and full.max() <= 27  # ... 18-27 at full weight
    coils, dw = sch.active(poses[:50])
    assert coils.shape == (50, sch.n_active) and dw.shape == (50, sch.n_active)
    for j in range(50):
        assert len(set(coils[j].tolist())) == sch.n_active  # distinct, padded with weight 0
        np.testing.assert_array_equal(np.sort(coils[j][dw[j] > 0]), np.flatnonzero(d[j] > 0))
    one_c, one_d = sch.active_at(poses[7])
    assert one_c == tuple(coils[7].tolist()) and one_d == dw[7].tolist()
    assert sch.contains_at(poses[7]) and not sch.contains_at([x1 + 1e-6, 0, 1e-3, 0, 0, 0])


def test_the_capacity_bounds_every_pose_of_the_domain() -> None:
    sch = PlanarMaglevActuator().schedule()
    rng = np.random.default_rng(9)
    (x0, x1), (y0, y1) = sch.stroke
    n = 20000
    lim = P.max_rotation
    poses = np.column_stack(
        [
            rng.uniform(x0, x1, n),
            rng.uniform(y0, y1, n),
            rng.uniform(1e-4, 1e-2, n),
            rng.uniform(-lim, lim, (n, 3)),
        ]
    )
    assert (sch.weights(poses) > 0).sum(axis=1).max() <= sch.n_active


def test_out_of_stroke_and_uncontrollable_poses_are_typed_errors() -> None:
    act = PlanarMaglevActuator()
    w = np.array([0.0, 0.0, 80.0, 0.0, 0.0, 0.0])
    (_, x1), _ = act.schedule().stroke
    with pytest.raises(OutOfStroke, match="px in"):
        act.commutate(w, [x1 + 1e-4, 0.0, 1e-3, 0.0, 0.0, 0.0])
    with pytest.raises(OutOfStroke, match="mrad"):
        act.commutate(w, [0.0, 0.0, 1e-3, 0.0, 0.0, 0.03])
    # a stator of orientation-0 coils only: nothing pushes along y, σ_min = 0
    keep = act.coil_orientations == 0
    model = PlanarModel(P, layout=(act.coil_positions[keep], act.coil_orientations[keep]))
    sch = PlanarSchedule(model)
    from allocator import Plan

    with pytest.raises(SingularProblem, match="σ_min"):
        Plan(model, sch).step(w, np.array([0.0, 0.0, 1e-3, 0.0, 0.0, 0.0]))
    # the floor is a parameter: above every in-stroke σ_min it refuses the nominal stator
    strict = PlanarMaglevActuator(PlanarParameters(sigma_floor=20.0))
    with pytest.raises(SingularProblem, match="below the floor 20"):
        strict.commutate(w, [0.0, 0.0, 1e-3, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("pz", [5.0, 0.0, -1e-3])
def test_a_pose_outside_the_domain_is_a_typed_error_on_every_path(pz: float) -> None:
    """pz = 5 m (a field 10^-380 of the coils' own) is not a commutation problem. The
    schedule's stroke (pz in (0, 10] mm) is inside the model's domain, so every engine
    path (commutate, step, run, table, a constrained backend) says OutOfStroke with the
    stroke, and the model itself says OutOfDomain; the domain's bound is where
    max(K, Kz)·e^(−λ pz) reaches the floor (worked by hand)."""
    act = PlanarMaglevActuator()
    plan = act.plan()
    model = plan.model
    k_max = max(P.k, P.k_z)
    assert model.pz_max == pytest.approx(math.log(k_max / 1e-6) / P.lam, rel=1e-12)
    assert act.schedule().contains(np.array([[0.0, 0.0, 1e-2, 0.0, 0.0, 0.0]])).all()
    assert 1e-2 < model.pz_max
    w = np.array([0.0, 0.0, 80.0, 0.0, 0.0, 0.0])
    pose = np.array([0.0, 0.0, pz, 0.0, 0.0, 0.0])
    for call in (
        lambda: act.commutate(w, pose),
        lambda: act.commutate(w, pose, backend="daqp"),
        lambda: plan.step(w, pose),
        lambda: plan.run(np.tile(w, (3, 1)), np.tile(pose, (3, 1))),
        lambda: plan.table(pose[None, :]),
    ):
        with pytest.raises(OutOfStroke, match=r"pz in \(0, 10\] mm"):
            call()
    with pytest.raises(OutOfDomain, match="gap above the coils"):
        act.effectiveness(pose)
    for bad in (np.nan, np.inf):  # not a pose at all: the input check names it
        with pytest.raises(ProblemError, match=r"pose: (NaN|inf)"):
            plan.step(w, np.array([0.0, 0.0, bad, 0.0, 0.0, 0.0]))
    # just inside the bound the model answers
    gamma = act.effectiveness(np.array([0.0, 0.0, 0.999 * model.pz_max, 0.0, 0.0, 0.0]))
    assert np.isfinite(gamma).all() and np.abs(gamma).max() > 0


def _flux_linkage(c: tuple[float, float], orientation: int, pose: np.ndarray) -> float:
    """N ∬ B·n dA over the filament loop (z = 0; clockwise from above, so n = −z)."""
    hx, hy = (0.5 * TN, 2.0 * TN) if orientation == 0 else (2.0 * TN, 0.5 * TN)
    xs, ys = c[0] + hx * GL_X, c[1] + hy * GL_X
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    rot = _rot(*pose[3:])
    bz = (rot @ _field_t(rot.T @ (pts - pose[:3, None])))[2].reshape(gx.shape)
    return float(-P.turns * hx * hy * (GL_W[:, None] * GL_W[None, :] * bz).sum())


@pytest.mark.parametrize(("c", "o", "pos"), CASES[:2])
def test_back_emf_by_reciprocity_is_gamma_transpose_twist(
    c: tuple[float, float], o: int, pos: tuple[float, float, float]
) -> None:
    """e = dΛ/dt = Γᵀν with ν the twist of the centre of mass in world axes: the flux
    linkage (a surface integral of the same field, no Lorentz force) moved along each
    twist direction, differenced, equals the model's column at zero rotation."""
    pose0 = np.array([*pos, 0.0, 0.0, 0.0])
    col = _model_column(c, o, pose0)
    cm0 = pose0[:3] + np.array([0.0, 0.0, P.com_height])
    h = 1e-6
    rate = np.zeros(6)
    for k in range(6):
        poses = []
        for sgn in (1.0, -1.0):
            nu = np.zeros(6)
            nu[k] = sgn * h
            rot = _rot(*nu[3:]) if k >= 3 else np.eye(3)
            cm = cm0 + nu[:3]
            p = cm - rot @ np.array([0.0, 0.0, P.com_height])
            poses.append(np.array([*p, *_angles(rot)]))
        rate[k] = (_flux_linkage(c, o, poses[0]) - _flux_linkage(c, o, poses[1])) / (2 * h)
    np.testing.assert_allclose(rate, col, rtol=0, atol=1e-6 * np.abs(col).max())


def test_the_parameter_table_and_the_example_of_the_docs() -> None:
    import re

    from plants._params import markdown_table

    docs = REPO_ROOT / "docs"
    text = (docs / "parameters.md").read_text()
    for row in markdown_table(PlanarParameters().table()).splitlines()[2:]:
        assert row in text, f"docs/parameters.md is stale: missing {row!r}"
    (code,) = re.findall(r"```python\n(.*?)```", (docs / "planar.md").read_text(), flags=re.S)
    scope: dict[str, object] = {}
    exec(compile(code.replace("print(", "_shown = ("), "planar.md", "exec"), scope)
    res = scope["res"]
    assert res.status == "optimal"  # type: ignore[attr-defined]


def test_the_one_pose_memo_never_returns_a_stale_gamma() -> None:
    model = PlanarModel(P)
    a = np.array([[0.01, 0.02, 1e-3, 0.0, 0.0, 0.0]])
    b = np.array([[0.01, 0.02, 1e-3, 0.0, 0.0, 1e-3]])
    coils = np.arange(40)[None, :]
    ga = np.array(model.effectiveness(a, coils))
    gb = np.array(model.effectiveness(b, coils))
    assert np.abs(ga - gb).max() > 1e-3
    np.testing.assert_array_equal(model.effectiveness(a, coils), ga)
    np.testing.assert_array_equal(model.effectiveness(a, coils[:, ::-1]), ga[:, :, ::-1])
    g = PlanarMaglevActuator().effectiveness(a[0])
    g[0, 0] = 0.0  # the face returns the caller's own copy


def test_contains_is_the_same_for_one_pose_and_many() -> None:
    sch = PlanarMaglevActuator().schedule()
    (x0, x1), (y0, y1) = sch.stroke
    lim = P.max_rotation
    poses = np.array(
        [
            [x0, y1, 1e-3, lim, -lim, lim],  # the closed edges
            [x1 + 1e-12, 0.0, 1e-3, 0.0, 0.0, 0.0],
            [0.0, y0 - 1e-12, 1e-3, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # no gap
            [0.0, 0.0, 0.011, 0.0, 0.0, 0.0],  # beyond MAX_GAP
            [0.0, 0.0, 1e-3, 0.0, lim * 1.001, 0.0],
            [np.nan, 0.0, 1e-3, 0.0, 0.0, 0.0],
            [0.0, 0.0, 1e-3, 0.0, 0.0, np.nan],
        ]
    )
    many = sch.contains(poses)
    assert many.tolist() == [True] + [False] * 7
    for j in range(poses.shape[0]):
        assert sch.contains(poses[j : j + 1]).tolist() == [many[j]]
