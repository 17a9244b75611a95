"""The true planar plant and the 6-DOF rigid body against independent truth.

* the first harmonic of the infinite array over thin coils is the model's Γ (the model is
  itself checked against a filament Lorentz integral in tests/plants/maglev/planar/test_planar.py);
* the finite array equals its infinite-array limit far from the edges;
* reciprocity: the rate of the flux linkage N∮A·dl (Stokes, no Lorentz force) along each
  rigid twist of the translator is Γ's column (so the back-EMF is Γᵀν), with every
  imperfection in;
* the field is divergence-free (the edge zone included) and B = ∇×A;
* Newton-Euler: free fall, impulse = momentum change, a torque-free spin conserves the
  angular momentum exactly and the energy to the integrator's order.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from allocator.errors import ProblemError
from plants import PlanarMaglevActuator, PlanarParameters
from plants.maglev.planar.dynamics import RigidBody6, angles, expm_so3
from plants.maglev.planar.true import (
    PlanarTolerances,
    TruePlanarActuator,
    TruePlanarParameters,
    rotation,
)

P = PlanarParameters()
MODEL = PlanarMaglevActuator()


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """max |a − b| per row over max |b| of that row."""
    return np.abs(a - b).max(axis=1) / np.abs(b).max(axis=1)


@pytest.mark.parametrize(
    "pose",
    [
        [0.01, -0.02, 1e-3, 0.0, 0.0, 0.0],
        [-0.043, 0.031, 1.7e-3, 0.0, 0.0, 0.0],
    ],
)
def test_thin_coils_first_harmonic_infinite_array_is_the_model(pose):
    base = replace(P, bundle_width=1e-7, coil_height=1e-7)
    plant = TruePlanarActuator(TruePlanarParameters(base=base).ideal())
    model = PlanarMaglevActuator(base)
    q = np.array(pose)
    assert (_rel(plant.effectiveness(q), model.effectiveness(q)) < 1e-6).all()


def test_real_bundles_give_the_model_long_side_force_and_their_own_end_effects():
    """Over the nominal bundles the first harmonic gives the model's force of the long
    sides exactly (Fx of orientation 0, Fy of orientation 1); the end bundles' outer turns
    are longer and off the wave's node, which gives the other coils a small force along
    their long sides that the model lacks, and the torques differ (the force acts inside
    the bundle): measured here to stay at the per-cent level."""
    plant = TruePlanarActuator(TruePlanarParameters().ideal())
    q = np.array([0.013, -0.021, 1e-3, 0.0, 0.0, 0.0])
    g_true, g_model = plant.effectiveness(q), MODEL.effectiveness(q)
    o = MODEL.coil_orientations
    scale = np.abs(g_model).max(axis=1)
    assert np.abs(g_true[0, o == 0] - g_model[0, o == 0]).max() < 1e-12 * scale[0]
    assert np.abs(g_true[1, o == 1] - g_model[1, o == 1]).max() < 1e-12 * scale[1]
    end_fx = np.abs(g_true[0, o == 1]).max() / scale[0]
    assert 1e-4 < end_fx < 0.1
    rel = _rel(g_true, g_model)
    assert 1e-3 < rel[3:5].max() < 0.2


def test_finite_array_equals_its_infinite_limit_far_from_the_edges():
    tp = replace(TruePlanarParameters().ideal(), infinite_array=False)
    finite = TruePlanarActuator(tp)
    infinite = TruePlanarActuator(TruePlanarParameters().ideal())
    q = np.array([0.02, 0.01, 1e-3, 0.0, 0.0, 0.0])
    gf, gi = finite.effectiveness(q), infinite.effectiveness(q)
    # coils whose whole footprint is 10 edge widths inside the array's edge
    inner = (np.abs(finite.coil_positions - q[:2]) + finite._ext).max(axis=1) < (
        0.5 * P.array_side - 10 * tp.edge_width
    )
    assert inner.sum() >= 10
    scale = np.abs(gi).max(axis=1, keepdims=True)
    assert (np.abs(gf - gi)[:, inner] / scale).max() < 1e-12
    # and near the edge the finite array differs
    assert (np.abs(gf - gi)[:, ~inner] / scale).max() > 1e-2


def _moved(pose: np.ndarray, dq: np.ndarray, h: float) -> np.ndarray:
    """The pose after a rigid motion dq = (δp_cm, δθ) about the centre of mass, world axes."""
    rot = rotation(*pose[3:])
    p_cm = pose[:3] + rot[:, 2] * h
    r2 = expm_so3(dq[3:]) @ rot
    p2 = p_cm + dq[:3] - r2[:, 2] * h
    return np.array([*p2, *angles(r2)])


@pytest.mark.parametrize("seed", [3, 11])
def test_reciprocity_flux_rate_is_gamma(seed):
    plant = TruePlanarActuator(seed=seed)  # harmonics, edges, tolerances
    rng = np.random.default_rng(seed)
    pose = np.array([*rng.uniform(-0.05, 0.05, 2), 1.2e-3, *rng.uniform(-1e-3, 1e-3, 2), 4e-3])
    g = plant.effectiveness(pose)
    eps = 1e-6
    jac = np.empty((6, plant.n_coils))
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps
        hi = plant.flux_linkage(_moved(pose, d, P.com_height))
        lo = plant.flux_linkage(_moved(pose, -d, P.com_height))
        jac[k] = (hi - lo) / (2 * eps)
    assert (_rel(jac, g) < 1e-4).all()


def test_field_is_divergence_free_and_the_curl_of_a():
    plant = TruePlanarActuator()
    rng = np.random.default_rng(0)
    half = 0.5 * P.array_side
    # points in the edge zone and inside
    pts = np.column_stack(
        [
            rng.uniform(-half - 0.01, half + 0.01, 50),
            rng.uniform(half - 0.01, half + 0.01, 50) * rng.choice([-1, 1], 50),
            rng.uniform(-8e-3, -1e-3, 50),
        ]
    )
    h = 1e-6
    div = np.zeros(50)
    curl_a = np.zeros((50, 3))
    grads_a = []
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        div += (plant.field(pts + d)[:, k] - plant.field(pts - d)[:, k]) / (2 * h)
        grads_a.append(
            (plant.vector_potential(pts + d) - plant.vector_potential(pts - d)) / (2 * h)
        )
    # curl A = (∂y Az − ∂z Ay, ∂z Ax − ∂x Az, ∂x Ay − ∂y Ax)
    ga = grads_a  # ga[k][:, c] = ∂_k A_c
    curl_a[:, 0] = ga[1][:, 2] - ga[2][:, 1]
    curl_a[:, 1] = ga[2][:, 0] - ga[0][:, 2]
    curl_a[:, 2] = ga[0][:, 1] - ga[1][:, 0]
    b = plant.field(pts)
    scale = np.abs(b).max()
    assert np.abs(div).max() * 1e-3 < 1e-6 * scale  # |div B|·(1 mm) against |B|
    assert np.abs(curl_a - b).max() < 1e-6 * scale


def test_tolerances_are_seeded_and_change_gamma():
    a, b = (
        PlanarTolerances.draw(TruePlanarParameters(), 5),
        PlanarTolerances.draw(TruePlanarParameters(), 5),
    )
    assert np.array_equal(a.dy, b.dy) and np.array_equal(
        a.amplifiers.amp_gains, b.amplifiers.amp_gains
    )
    q = np.array([0.0, 0.0, 1e-3, 0.0, 0.0, 0.0])
    tp = replace(TruePlanarParameters(), harmonic_3=0.0, harmonic_5=0.0)
    g0 = TruePlanarActuator(tp, PlanarTolerances.none(84)).effectiveness(q)
    g1 = TruePlanarActuator(tp, a).effectiveness(q)
    assert 1e-4 < np.abs(g1 - g0).max() / np.abs(g0).max() < 0.2
    plant = TruePlanarActuator(tp, a)
    cmd = np.linspace(-1, 1, 84)
    np.testing.assert_allclose(
        plant.amplifier(cmd), a.amplifiers.amp_gains * cmd + a.amplifiers.amp_offsets
    )


def test_bad_parameters_are_typed_errors():
    with pytest.raises(ProblemError, match="harmonic_3"):
        TruePlanarParameters(harmonic_3=1.5)
    with pytest.raises(ProblemError, match="n_along"):
        TruePlanarParameters(n_along=0)
    with pytest.raises(ProblemError, match="pose"):
        TruePlanarActuator().effectiveness([0.0, 0.0, -1e-3, 0.0, 0.0, 0.0])


# ---- Newton-Euler -------------------------------------------------------------------------


def test_free_fall_is_exact():
    body = RigidBody6(P, gravity=9.81)
    body.set_pose(np.array([0.0, 0.0, 1e-3, 0.0, 0.0, 0.0]))
    z0 = body.p[2]
    dt = 2.5e-4
    for _ in range(400):
        body.step(np.zeros(6), np.zeros(3), dt)
    t = 400 * dt
    assert body.p[2] == pytest.approx(z0 - 0.5 * 9.81 * t * t, rel=1e-12, abs=1e-15)
    assert body.v[2] == pytest.approx(-9.81 * t, rel=1e-12)


def test_impulse_is_the_momentum_change():
    body = RigidBody6(P, gravity=0.0)
    body.set_pose(np.array([0.01, 0.0, 1e-3, 1e-3, 0.0, 2e-3]))
    q1 = np.array([0.3, -0.2, 0.1, 1e-3, -2e-3, 5e-4])
    l0 = body.L.copy()
    body.step(q1, 0.5 * q1[:3] * 2.5e-4, 2.5e-4)
    np.testing.assert_allclose(body.mass * body.v, q1[:3], rtol=1e-14)
    np.testing.assert_allclose(body.L - l0, q1[3:], rtol=1e-14)


def test_torque_free_spin_conserves_momentum_and_energy():
    body = RigidBody6(P, gravity=0.0)
    body.set_pose(np.array([0.0, 0.0, 1e-3, 0.0, 0.0, 0.0]))
    body.L = np.array([0.002, -0.001, 0.01])  # a tumbling spin about all axes
    l0, e0 = body.L.copy(), body.kinetic_energy()
    for _ in range(4000):
        body.step(np.zeros(6), np.zeros(3), 2.5e-4)
    np.testing.assert_array_equal(body.L, l0)
    assert abs(body.kinetic_energy() - e0) < 1e-6 * e0
    np.testing.assert_allclose(body.R @ body.R.T, np.eye(3), atol=1e-12)
    # and it did rotate
    assert abs(angles(body.R)[2]) > 0.05


def test_pose_round_trip():
    body = RigidBody6(P)
    q = np.array([0.01, -0.02, 1.1e-3, 1e-3, -2e-3, 3e-3])
    body.set_pose(q)
    np.testing.assert_allclose(body.pose(), q, atol=1e-15)
