"""The planar actuator through the engine: every backend, the limits, continuity.

Oracles: Γ of the model (the wrench met, computed here from ``act.effectiveness``), the
closed form of eq. 16 where no bound binds, the R-L step of the slew window written out
here, and a second exact backend.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import allocator
from allocator import Limits
from allocator.limits import Amplifier
from plants import PlanarMaglevActuator

ACT = PlanarMaglevActuator()
PAR = ACT.params
G = 9.81
#: Backends whose answers are exact (active-set or closed form).
EXACT = ("closed-form", "daqp", "qpsolvers:daqp", "qpsolvers:quadprog")
AVAILABLE = allocator.available_backends()
SLOW = ("cvxpy", "qpsolvers:scs")  # seconds per 84-coil build: one sample


def _hover(ax: float = 0.0, ay: float = 0.0) -> np.ndarray:
    """Hover plus a horizontal acceleration [m/s²] of the 8.2 kg translator."""
    return np.array([PAR.mass * ax, PAR.mass * ay, PAR.mass * G, 0.0, 0.0, 0.0])


POSES = [
    np.array([0.03, -0.02, 1e-3, 2e-4, -1e-4, 3e-3]),
    np.array([-0.09, 0.05, 1.5e-3, 0.0, 0.0, -5e-3]),
    np.array([0.0, 0.0, 1e-3, 0.0, 0.0, 0.0]),
]
TWIST = np.array([1.0, -0.9, 0.01, 0.002, -0.003, 0.05])  # 1.35 m/s, slight tumble


def _model_error(cur: np.ndarray, w: np.ndarray, pose: np.ndarray) -> float:
    """‖Γ i − w‖∞ / ‖w‖∞ on the model, from Γ evaluated here."""
    return float(np.abs(ACT.effectiveness(pose) @ cur - w).max() / np.abs(w).max())


@pytest.mark.parametrize("backend", [b for b in EXACT if b in AVAILABLE])
def test_every_exact_backend_meets_the_wrench_on_the_model(backend: str) -> None:
    plan = ACT.plan(backend, amplifier=ACT.amplifier())
    rng = np.random.default_rng(1)
    for pose in POSES:
        a = rng.uniform(-14 / math.sqrt(2), 14 / math.sqrt(2), 2)
        w = _hover(*a) + np.array([0, 0, 0, 0.5, -0.4, 0.3])
        res = plan.step(w, pose, TWIST)
        assert res.status == "optimal", res.message
        assert _model_error(res.currents, w, pose) <= 1e-9
        assert np.abs(res.currents).max() <= PAR.peak_current


@pytest.mark.parametrize("backend", AVAILABLE)
def test_every_backend_agrees_with_the_closed_form_under_a_free_box(backend: str) -> None:
    """Peak box ±10 A and slew window at 4 kHz, neither binding: eq. 16 is the answer."""
    plan = ACT.plan(backend, amplifier=ACT.amplifier())
    ref = ACT.plan()
    poses = POSES[:1] if backend in SLOW else POSES
    w = _hover(9.0, -10.0)
    for pose in poses:
        i_cf = ref.step(w, pose).currents
        plan.reset(i_cf)  # a previous sample at the answer: the window is centred on it
        res = plan.step(w, pose, TWIST)
        assert res.status == "optimal", (backend, res.message)
        np.testing.assert_allclose(res.currents, i_cf, rtol=0, atol=1e-5)
        assert np.count_nonzero(res.currents) <= ACT.schedule().n_active


def _binding_backends() -> list[str]:
    return [b for b in AVAILABLE if b != "closed-form"]


@pytest.mark.parametrize("backend", _binding_backends())
def test_a_binding_peak_box_is_held_and_reported(backend: str) -> None:
    box = Limits(-2.0, 2.0)  # 14 m/s² needs 4.2 A peak
    pose = POSES[0]
    w = _hover(14.0, 0.0)
    res = ACT.commutate(w, pose, backend=backend, limits=box)
    assert res.status == "wrench_limited", res.message
    assert np.abs(res.currents).max() <= 2.0 + 1e-6
    err = ACT.effectiveness(pose) @ res.currents - w
    np.testing.assert_allclose(res.wrench_error, err, rtol=0, atol=1e-6)
    assert np.abs(err).max() > 1.0  # a real shortfall, reported, not hidden
    if backend in EXACT:  # both exact backends find the same least wrench error
        ref = ACT.commutate(w, pose, backend="daqp", limits=box)
        np.testing.assert_allclose(res.wrench_error, ref.wrench_error, rtol=0, atol=1e-6)


def test_the_closed_form_reports_a_binding_box_without_clipping() -> None:
    box = Limits(-2.0, 2.0)
    pose, w = POSES[0], _hover(14.0, 0.0)
    res = ACT.commutate(w, pose, limits=box)
    free = ACT.commutate(w, pose)
    assert res.status == "limits_violated"
    np.testing.assert_array_equal(res.currents, free.currents)
    assert np.abs(res.currents).max() > 2.0


def _window(prev: np.ndarray, dt: float, emf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The exact R-L step over dt, written out: a·i + (1 − a)(±V − e)/R."""
    a = math.exp(-PAR.resistance * dt / PAR.inductance)
    v = PAR.supply_voltage
    lo = a * prev + (1 - a) * (-v - emf) / PAR.resistance
    hi = a * prev + (1 - a) * (v - emf) / PAR.resistance
    return lo, hi


@pytest.mark.parametrize("backend", _binding_backends())
def test_a_binding_slew_window_is_held(backend: str) -> None:
    """From hover, a 14 m/s² step within 10 µs: out of reach, so the currents sit in the
    window (back-EMF Γᵀν included) and the status says the wrench is limited."""
    dt = 1e-5
    pose = POSES[0]
    prev = ACT.commutate(_hover(), pose).currents
    w = _hover(14.0, -3.0)
    res = ACT.commutate(
        w,
        pose,
        backend=backend,
        amplifier=ACT.amplifier(),
        dt=dt,
        previous_currents=prev,
        velocity=TWIST,
    )
    lo, hi = _window(prev, dt, ACT.effectiveness(pose).T @ TWIST)
    tol = 1e-6
    assert res.status == "wrench_limited", res.message
    on = res.currents != 0.0
    assert (res.currents[on] >= lo[on] - tol).all() and (res.currents[on] <= hi[on] + tol).all()
    assert np.abs(res.currents).max() <= PAR.peak_current + tol


def test_run_equals_steps_and_table_equals_run() -> None:
    rng = np.random.default_rng(4)
    k = 40
    t = np.linspace(0, 1, k)
    poses = np.column_stack(
        [0.05 * t - 0.02, -0.03 * t, np.full(k, 1e-3), 1e-4 * t, -1e-4 * t, 4e-3 * t]
    )
    w = np.array([_hover(*rng.uniform(-10, 10, 2)) for _ in range(k)])
    plan = ACT.plan()
    path = plan.run(w, poses)
    assert path.ok.all()
    for j in (0, 17, k - 1):
        np.testing.assert_allclose(path.currents[j], plan.step(w[j], poses[j]).currents, atol=1e-12)
    tab = plan.table(poses)
    assert tab.shape == (k, 84, 6)
    np.testing.assert_allclose(np.einsum("kni,ki->kn", tab, w), path.currents, atol=1e-12)
    # the constrained run is exactly the steps, slew window carried
    dq = ACT.plan("daqp", amplifier=ACT.amplifier())
    runs = dq.run(w[:8], poses[:8], np.tile(TWIST, (8, 1)))
    dq2 = ACT.plan("daqp", amplifier=ACT.amplifier())
    for j in range(8):
        one = dq2.step(w[j], poses[j], TWIST)
        np.testing.assert_allclose(runs.currents[j], one.currents, atol=1e-9)


def _path(rng: np.random.Generator, step: float, n: int) -> np.ndarray:
    """A random smooth 2-D path with rotation, samples ``step`` [m] apart."""
    sch = ACT.schedule()
    (x0, x1), (y0, y1) = sch.stroke
    heading = rng.uniform(0, 2 * np.pi) + np.cumsum(rng.normal(0, 0.004, n))
    xy = np.cumsum(step * np.column_stack([np.cos(heading), np.sin(heading)]), axis=0)
    xy += rng.uniform([x0 * 0.3, y0 * 0.3], [x1 * 0.3, y1 * 0.3])
    # fold the path back into the stroke (a triangle wave keeps the spacing)
    for ax, (lo, hi) in enumerate(((x0, x1), (y0, y1))):
        span = hi - lo
        u = np.mod(xy[:, ax] - lo, 2 * span)
        xy[:, ax] = lo + np.where(u > span, 2 * span - u, u)
    s = np.linspace(0, 1, n)
    ph = rng.uniform(0, 2 * np.pi, 4)
    return np.column_stack(
        [
            xy,
            1e-3 + 2e-4 * np.sin(3 * s + ph[0]),
            5e-4 * np.sin(2 * s + ph[1]),
            5e-4 * np.sin(2.5 * s + ph[2]),
            1e-2 * np.sin(1.5 * s + ph[3]),
        ]
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_currents_are_continuous_along_random_paths_with_rotation(seed: int) -> None:
    """No current changes by more than 0.1 A between samples 60 µm apart, at hover plus
    14 m/s² (the direction turning with the path), and the weights are continuous."""
    rng = np.random.default_rng(seed)
    n = 4000  # 240 mm of travel: many coil switches in x and y
    poses = _path(rng, 60e-6, n)
    ang = np.linspace(0, 2 * np.pi, n) + rng.uniform(0, 2 * np.pi)
    w = np.column_stack(
        [
            PAR.mass * 14 * np.cos(ang),
            PAR.mass * 14 * np.sin(ang),
            np.full(n, PAR.mass * G),
            np.zeros((n, 3)),
        ]
    )
    path = ACT.plan().run(w, poses)
    assert path.ok.all()
    jump = np.abs(np.diff(path.currents, axis=0)).max()
    assert jump <= 0.1, jump
    d = ACT.schedule().weights(poses)
    assert np.abs(np.diff(d, axis=0)).max() <= 0.01
    switched = (np.diff((d > 0).astype(int), axis=0) != 0).sum()
    assert switched >= 10  # the path really switches coils
    # §3.1 says ≤ 5.7 A at 14 m/s² plus hover; over the whole stroke it is ≤ 5.78 A (measured)
    assert np.abs(path.currents).max() <= 5.8


def test_commutate_caches_plans_and_checks_its_options() -> None:
    act = PlanarMaglevActuator()
    w, pose = _hover(), POSES[2]
    a = act.commutate(w, pose)
    b = act.commutate(w, pose)
    np.testing.assert_array_equal(a.currents, b.currents)
    assert len(act._plans) == 1
    with pytest.raises(allocator.ProblemError, match="previous_currents"):
        act.commutate(w, pose, previous_currents=np.zeros(84))
    with pytest.raises(allocator.ProblemError, match="wrench"):
        act.commutate(w[:3], pose)
    with pytest.raises(TypeError):
        act.commutate(w, pose, n_active=5)  # type: ignore[call-arg]
    amp = Amplifier(PAR.peak_current, PAR.supply_voltage, PAR.resistance, PAR.inductance)
    res = act.commutate(
        w, pose, backend="daqp" if "daqp" in AVAILABLE else "closed-form", amplifier=amp
    )
    assert res.status == "optimal"
    hover = act.loss_W(res.currents)
    assert 0 < float(hover) < 65.0 and np.abs(res.currents).max() <= 1.9  # §3.1 hover, centre


def test_a_corrected_plan_commands_the_physical_currents() -> None:
    rng = np.random.default_rng(8)
    gain, offset = rng.uniform(0.97, 1.03, 84), rng.normal(0.0, 0.01, 84)
    w, pose = _hover(3.0, -2.0), POSES[0]
    res = ACT.commutate(w, pose, correction=(gain, offset))
    free = ACT.commutate(w, pose)
    np.testing.assert_array_equal(res.currents, free.currents)  # physical, unchanged
    np.testing.assert_allclose(res.commanded, (free.currents - offset) / gain, rtol=1e-15)
    again = ACT.commutate(w, pose, correction=(gain, offset))  # the cached plan
    np.testing.assert_array_equal(again.commanded, res.commanded)
