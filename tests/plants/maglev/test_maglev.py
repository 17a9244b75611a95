"""The maglev actuator model against the paper's equations and physical invariants."""

from __future__ import annotations

import numpy as np
import pytest

from allocator import ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.params import MaglevParameters

ACT = LinearMaglevActuator()
PAR = ACT.params
WRENCH = np.array([10.0, 10.0, 0.0])


def eq3_4(px, pz, c, arm):
    """Eqs. 3-4 of seed 000 written out for one coil at θ = 0 (independent of the code)."""
    tn = PAR.tau / np.sqrt(2)
    lam = np.pi / tn
    fx = PAR.turns * 4 * PAR.b_z * tn * np.exp(-lam * pz) * np.sin(np.pi * (px - c) / tn)
    fz = (
        PAR.turns
        * 4
        * np.sqrt(2)
        * PAR.b_xy
        * tn
        * np.exp(-lam * pz)
        * np.cos(np.pi * (px - c) / tn)
    )
    ty = (px - c) * fz - arm * fx
    return np.array([fx, fz, ty])


def test_geometry():
    tn = 0.030 / np.sqrt(2)
    c = ACT.coil_centres
    np.testing.assert_allclose(np.diff(c), 1.5 * tn)
    assert (c[4] + c[5]) == pytest.approx(0.0, abs=1e-15)  # origin between coils 5 and 6
    assert PAR.k_x * np.exp(-PAR.lam * 1e-3) == pytest.approx(
        7.2, abs=0.05
    )  # plant-parameters §2.3


@pytest.mark.parametrize("px", [-0.09, -0.0123, 0.0, 0.031, 0.0877])
@pytest.mark.parametrize("pz", [0.5e-3, 2e-3])
def test_effectiveness_is_eq_3_4_at_zero_angle(px, pz):
    gam = ACT.effectiveness(px, pz)
    assert gam.shape == (3, 10)
    arm = PAR.force_depth + pz + PAR.com_height
    for k, c in enumerate(ACT.coil_centres):
        np.testing.assert_allclose(gam[:, k], eq3_4(px, pz, c, arm), rtol=1e-12, atol=1e-14)
    assert ACT.torque_arm(pz) == pytest.approx(arm)


def test_neighbours_are_270_degrees_apart():
    gam = ACT.effectiveness(0.0123, 2e-3)
    phase = np.arctan2(gam[0], gam[1])  # Fx ∝ sin φ, Fz ∝ cos φ, φ = π(px − c)/τn
    step = np.mod(-np.diff(phase), 2 * np.pi)
    np.testing.assert_allclose(step, 1.5 * np.pi, atol=1e-12)


@pytest.mark.parametrize("theta", [0.0, 2e-3, -5e-3])
@pytest.mark.parametrize("px", [-0.05, 0.0, 0.0317])
def test_wrench_is_the_gradient_of_the_flux_linkage(px, theta):
    """Virtual work: Γ = ∂Λ/∂(px, pz, θ) (torque about O, moved to the centre of mass)."""
    pz, h = 2e-3, 1e-7
    lam = ACT.flux_linkage_many

    def d(fun_plus, fun_minus):
        return (fun_plus - fun_minus)[0] / (2 * h)

    gx = d(lam(px + h, pz, theta), lam(px - h, pz, theta))
    gz = d(lam(px, pz + h, theta), lam(px, pz - h, theta))
    t_o = d(lam(px, pz, theta + h), lam(px, pz, theta - h))
    gam = ACT.effectiveness(px, pz, theta)
    scale = np.abs(gam[:2]).max()
    np.testing.assert_allclose(gam[0], gx, atol=1e-6 * scale)
    np.testing.assert_allclose(gam[1], gz, atol=1e-6 * scale)
    hc = PAR.com_height
    t_com = t_o - (np.cos(theta) * hc * gam[0] - np.sin(theta) * hc * gam[1])
    np.testing.assert_allclose(gam[2], t_com, atol=1e-6 * np.abs(gam[2]).max())


def test_angle_is_limited_to_small_values():
    with pytest.raises(ProblemError, match="theta"):
        ACT.effectiveness(0.0, 2e-3, 0.5)


def test_clearance_decay_is_exp_minus_lambda_pz():
    g1 = ACT.effectiveness(0.01, 1e-3)
    g2 = ACT.effectiveness(0.01, 2e-3)
    np.testing.assert_allclose(g2[:2] / g1[:2], np.exp(-PAR.lam * 1e-3), rtol=1e-12)


@pytest.mark.parametrize("n", [5, 6, 7, 8, 9, 10])
def test_wrench_reproduced_over_the_stroke(n):
    sch = ACT.scheme(n)
    x = np.linspace(*sch.stroke, 1501)
    i = ACT.commutate_trajectory(np.broadcast_to(WRENCH, (x.size, 3)), x, 2e-3, n_active=n)
    gam = ACT.effectiveness_many(x, 2e-3)
    achieved = np.einsum("kmn,kn->km", gam, i)
    rel = np.abs(achieved - WRENCH).max() / np.abs(WRENCH).max()
    assert rel < 1e-9
    # inactive coils carry nothing
    d = sch.full_weights_many(x)
    assert np.all(i[d == 0] == 0.0)


def test_commutate_matches_trajectory_and_covers_all_coils():
    for n, px in ((5, 0.0413), (6, -0.07), (7, 0.0)):
        res = ACT.commutate(WRENCH, px, 2e-3, n_active=n)
        assert res.currents.shape == (10,)
        assert res.status == "optimal"
        traj = ACT.commutate_trajectory(WRENCH[None, :], [px], [2e-3], n_active=n)[0]
        np.testing.assert_allclose(res.currents, traj, rtol=1e-12, atol=1e-13)
        _, idx = ACT.scheme(n).locate(px)
        inactive = np.setdiff1d(np.arange(10), idx)
        assert np.all(res.currents[inactive] == 0.0)
        assert np.abs(res.wrench_error).max() < 1e-9 * 10


def test_mean_loss_falls_as_coils_are_added():
    means = {}
    for n in (5, 6, 7):
        x = np.linspace(*ACT.scheme(n).stroke, 3001)
        i = ACT.commutate_trajectory(np.broadcast_to(WRENCH, (x.size, 3)), x, 2e-3, n_active=n)
        means[n] = ACT.loss_W(i).mean()
    assert means[7] < means[6] < means[5]


def test_loss_is_sum_r_i_squared():
    i = np.array([1.0, -2.0] + [0.0] * 8)
    assert ACT.loss_W(i) == pytest.approx(PAR.resistance * 5.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mass": -1.0}, "mass"),
        ({"inductance": 0.0}, "inductance"),
        ({"b_z": float("nan")}, "b_z"),
        ({"n_coils": 9}, "n_coils"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ProblemError, match=f"MaglevParameters.{match}"):
        MaglevParameters(**kwargs)


def test_bad_pose_and_inputs():
    with pytest.raises(ProblemError, match="pz"):
        ACT.commutate(WRENCH, 0.0, -1e-3)
    with pytest.raises(ProblemError, match="px: must be finite"):
        ACT.commutate(WRENCH, float("nan"), 2e-3)
    with pytest.raises(ProblemError, match=r"wrench: expected shape \(3,\)"):
        ACT.commutate([1.0, 2.0], 0.0, 2e-3)
    with pytest.raises(ProblemError, match=r"wrenches: expected shape \(2, 3\)"):
        ACT.commutate_trajectory(np.ones((3, 3)), [0.0, 0.01], 2e-3)
    with pytest.raises(ProblemError, match="coil_offsets"):
        LinearMaglevActuator(coil_offsets=np.zeros(3))


def test_parameter_table_has_units_and_sources():
    for p in PAR.table():
        assert p.unit and p.source
        assert p.source.startswith(("[PAPER]", "[DERIVED]", "[SOURCE]", "estimate:"))
