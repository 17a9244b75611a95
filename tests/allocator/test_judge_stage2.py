"""The judge's stage-2 certificate, and OSQP on near-singular rows (issue 20, item 8).

* :func:`allocator.backends._judge.stage2_certificate` accepts the certified reference
  (:mod:`tests.reference`) of random ``wrench_limited`` problems, refuses points of the
  same stage-1 face with more loss (its bound is never below the true excess, weak
  duality), and offers the face's exact minimiser as a polish.
* A backend whose stage-2 answers carry a wrong loss never gets ``wrench_limited`` with
  that loss: the answer is polished to the reference or called ``solver_failed``.
* Near-singular rows (a singular value of Γ of 1e-7 of the largest): every backend's
  ``optimal`` answer is within 1e-6 A of the exact minimiser, known in closed form.

Thresholds are fixed here, not read from the library.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.linalg import null_space

import allocator
from allocator import AllocationProblem, Allocator, Limits
from allocator.backends import _judge
from allocator.backends._driver import RawSolve
from allocator.backends._judge import LOSS_RTOL, stage2_certificate
from allocator.backends._qp import SOLVED
from allocator.backends.daqp_ import DaqpBackend
from tests.reference import current_scale, reference

BACKENDS = allocator.available_backends()
CONSTRAINED = [b for b in BACKENDS if b != "closed-form"]
#: Backends that must answer every near-singular case here (not say solver_failed).
STRICT = {"daqp", "osqp", "clarabel", "cvxpy", "qpsolvers:daqp", "qpsolvers:quadprog"}


@functools.cache
def _limited(seed: int) -> AllocationProblem:
    """A random problem whose demand the box cannot meet (3 rows, 5-7 coils: the
    reference enumerates 3^n active sets)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 8))
    gam = rng.normal(size=(3, n))
    d = rng.uniform(0.05, 1.0, n) if seed % 4 == 0 else None
    box = rng.uniform(0.2, 1.0, n)
    kind = seed % 3
    if kind == 0:  # far out of reach: most coils saturate
        w = 10.0 * rng.normal(size=3) * float(np.sum(np.abs(gam))) / n
    elif kind == 1:  # a row no coil reaches: the face keeps the others' freedom
        gam[2] = 0.0
        w = np.array([0.1 * rng.normal(), 0.1 * rng.normal(), 1.0])
    else:  # two equal rows asked for different wrenches
        gam[1] = gam[0]
        w = np.array([0.1, 0.3, 0.1 * rng.normal()])
    s = rng.uniform(0.2, 3.0, 3) if seed % 2 else None
    return AllocationProblem(gam, w, d, Limits(-box, box), priority_weights=s)


@functools.cache
def _reference(seed: int) -> np.ndarray:
    return reference(_limited(seed))


def _certify(prob: AllocationProblem, i: np.ndarray) -> _judge.Stage2:
    return stage2_certificate(
        prob.effectiveness,
        prob.wrench,
        prob.weights,
        prob.lower,
        prob.upper,
        prob.priority_weights,
        i,
        None,
    )


def _loss(prob: AllocationProblem, i: np.ndarray) -> float:
    on = prob.weights > 0
    return float(np.sum(i[on] ** 2 / prob.weights[on]))


@pytest.mark.parametrize("seed", range(40))
@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_certificate_accepts_the_reference(seed: int, scale: float) -> None:
    """No false alarm on the certified reference, at any scale of Γ."""
    base = _limited(seed)
    ref1 = _reference(seed)
    assert np.max(np.abs(base.effectiveness @ ref1 - base.wrench)) > 1e-3 * np.max(
        np.abs(base.wrench)
    ), "the demand must be out of reach"
    prob = AllocationProblem(
        base.effectiveness * scale,
        base.wrench,
        base.weights,
        Limits(base.lower / scale, base.upper / scale),
        priority_weights=base.priority_weights,
    )
    ref = ref1 / scale  # exact: both stages are invariant under Γ → aΓ, i → i/a
    cert = _certify(prob, ref)
    assert cert.ok, (cert.excess, cert.tol)
    assert cert.excess <= LOSS_RTOL * _loss(prob, ref) + 1e-300


def _face_direction(prob: AllocationProblem, i: np.ndarray) -> np.ndarray | None:
    """A direction that keeps Γi and moves only coils strictly inside their box."""
    s = current_scale(prob.lower, prob.upper, i)
    inside = (i > prob.lower + 1e-6 * s) & (i < prob.upper - 1e-6 * s) & (prob.weights > 0)
    idx = np.flatnonzero(inside)
    if idx.size <= np.linalg.matrix_rank(prob.effectiveness[:, idx]):
        return None
    nb = null_space(prob.effectiveness[:, idx])
    out = np.zeros(i.shape[0])
    out[idx] = nb[:, 0]
    return out


def _move_inside(prob: AllocationProblem, i: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """``i`` moved along ``direction`` to half the distance to the nearest bound."""
    t = np.inf
    for k in np.flatnonzero(direction):
        room = (prob.upper[k] - i[k]) if direction[k] > 0 else (i[k] - prob.lower[k])
        t = min(t, room / abs(direction[k]))
    return np.asarray(i + 0.5 * t * direction, dtype=np.float64)


@pytest.mark.parametrize("seed", range(60))
def test_certificate_refuses_more_loss_on_the_face_and_polishes_it(seed: int) -> None:
    prob = _limited(seed)
    ref = _reference(seed)
    direction = _face_direction(prob, ref)
    if direction is None:
        pytest.skip("no coil of the reference is free to move along the face")
    bad = _move_inside(prob, ref, direction)
    true_excess = _loss(prob, bad) - _loss(prob, ref)
    assert true_excess > 1e-3 * _loss(prob, ref)
    np.testing.assert_allclose(prob.effectiveness @ bad, prob.effectiveness @ ref, atol=1e-12)
    cert = _certify(prob, bad)
    assert not cert.ok
    # weak duality: the certified bound is never below the true excess
    assert cert.excess >= true_excess * (1 - 1e-9)
    assert cert.polished is not None
    s = current_scale(prob.lower, prob.upper, ref)
    np.testing.assert_allclose(cert.polished, ref, atol=1e-9 * s, rtol=0)


class _WrongLossDaqp(DaqpBackend):
    """DAQP whose equality-QP answers are moved along the face (same wrench, in the box,
    more loss): the kind of answer a tolerance-based solver can give near a face."""

    def _kernel(self, form, g, b, lb, ub, gamma, pw):  # type: ignore[no-untyped-def]
        raw = super()._kernel(form, g, b, lb, ub, gamma, pw)
        if form != "E" or raw.state != SOLVED or raw.x is None:
            return raw
        x = raw.x
        inside = (x > lb + 1e-3) & (x < ub - 1e-3)
        idx = np.flatnonzero(inside)
        if idx.size <= np.linalg.matrix_rank(g[:, idx]):
            return raw
        nb = null_space(g[:, idx])[:, 0]
        room = min(
            float(np.min(np.where(nb > 0, ub[idx] - x[idx], x[idx] - lb[idx]) / np.abs(nb))),
            1e3,
        )
        y = x.copy()
        y[idx] += 0.5 * room * nb
        return RawSolve(y, raw.state, raw.iterations, raw.message)


@pytest.mark.parametrize("seed", range(40))
def test_a_wrong_stage2_loss_is_polished_never_reported(seed: int) -> None:
    prob, ref = _limited(seed), _reference(seed)
    res = _WrongLossDaqp().solve(prob)
    s = current_scale(prob.lower, prob.upper, ref)
    assert res.status in ("wrench_limited", "solver_failed"), res.message
    if res.status == "wrench_limited":
        np.testing.assert_allclose(res.currents, ref, atol=1e-6 * s, rtol=0, err_msg=res.message)
        assert _loss(prob, res.currents) <= _loss(prob, ref) * (1 + 1e-6) + 1e-300


@pytest.mark.parametrize("seed", range(20))
def test_a_wrong_stage2_loss_without_a_polish_is_solver_failed(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    from allocator.backends import _qp

    def no_polish(*args: object) -> _judge.Stage2:
        c = stage2_certificate(*args)  # type: ignore[arg-type]
        return c._replace(polished=None)

    monkeypatch.setattr(_qp, "stage2_certificate", no_polish)
    prob, ref = _limited(seed), _reference(seed)
    res = _WrongLossDaqp().solve(prob)
    s = current_scale(prob.lower, prob.upper, ref)
    if res.status == "wrench_limited":  # the face solve happened to be exact
        np.testing.assert_allclose(res.currents, ref, atol=1e-6 * s, rtol=0)
    else:
        assert res.status == "solver_failed"
        assert "not certified least on the stage-1 face" in res.message


@pytest.mark.parametrize("backend", CONSTRAINED)
@pytest.mark.parametrize("seed", range(12))
def test_every_backend_wrench_limited_is_stage2_certified(backend: str, seed: int) -> None:
    """Every backend's ``wrench_limited`` answer has the reference's loss (1e-6)."""
    prob = _limited(seed)
    res = Allocator(backend).solve(prob)
    if res.status == "solver_failed":
        assert backend not in STRICT, res.message
        return
    assert res.status == "wrench_limited", res.message
    ref = _reference(seed)
    assert abs(_loss(prob, res.currents) - _loss(prob, ref)) <= 1e-6 * _loss(prob, ref)


# ---- near-singular rows -----------------------------------------------------------------
def _near_singular(sigma: float, seed: int) -> tuple[AllocationProblem, np.ndarray]:
    """Γ = U diag(3, 2, σ) Vᵀ (3 × 6) and w = Γ i* with i* in the row space and inside
    the ±1 A box: the exact minimiser is i* (the least-norm solution of Γ i = w; no
    bound active), known to about 1e-16·3/σ A from the rounding of w."""
    rng = np.random.default_rng(seed)
    u, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    v, _ = np.linalg.qr(rng.normal(size=(6, 3)))
    gam = u @ np.diag([3.0, 2.0, sigma]) @ v.T
    istar = v @ np.array([0.2, -0.15, 0.3])
    assert np.max(np.abs(istar)) < 0.9
    return AllocationProblem(gam, gam @ istar, limits=Limits(-1.0, 1.0)), istar


@pytest.mark.parametrize("backend", CONSTRAINED)
@pytest.mark.parametrize("sigma", [1e-5, 1e-7])
@pytest.mark.parametrize("seed", range(3))
def test_near_singular_rows_against_the_exact_minimiser(
    backend: str, sigma: float, seed: int
) -> None:
    """OSQP answered ``optimal`` 0.16-0.24 A from i* here before its answers were
    polished; every backend must now be within 1e-6 A of i* or say solver_failed."""
    prob, istar = _near_singular(sigma, seed)
    res = Allocator(backend).solve(prob)
    if res.status == "solver_failed":
        assert backend not in STRICT, res.message
        return
    assert res.status == "optimal", (res.status, res.message)
    np.testing.assert_allclose(res.currents, istar, atol=1e-6, rtol=0, err_msg=res.message)


@pytest.mark.parametrize("backend", ["daqp", "osqp", "clarabel"])
def test_near_singular_answers_persist_along_a_sequence(backend: str) -> None:
    """The persistent solver (warm start, reused workspace) gives the same answers."""
    al = Allocator(backend)
    for seed in range(6):
        prob, istar = _near_singular(1e-7, seed)
        res = al.solve(prob)
        assert res.status == "optimal", res.message
        np.testing.assert_allclose(res.currents, istar, atol=1e-6, rtol=0)


@pytest.mark.parametrize("backend", CONSTRAINED)
@pytest.mark.parametrize(("seed", "box"), [(2, 1.0)])
def test_near_singular_rows_with_a_box_against_the_reference(
    backend: str, seed: int, box: float
) -> None:
    """Two rows 1e-7 apart and a box that binds: the answer is the certified two-stage
    reference (its wrench error is 5e-8 of ‖w‖). OSQP answered ``optimal`` 0.98 A from
    it before its answers were polished. (On such rows the reference's own KKT
    tolerance can hide 0.1 A: at seed 29, box 0.5, every backend agrees with the others
    and not with it; hence the exact constructions below.)"""
    rng = np.random.default_rng(seed)
    gam = rng.normal(size=(3, 6))
    gam[1] = gam[0] + 1e-7 * rng.normal(size=6)
    w = rng.normal(size=3)
    w[1] = w[0] + 1e-7 * rng.normal()
    prob = AllocationProblem(gam, w, limits=Limits(-box, box))
    ref = reference(prob)
    res = Allocator(backend).solve(prob)
    if res.status == "solver_failed":
        # honest: a solver point that no face certifies at b = w, whose two-stage
        # re-solve meets the demand only to within the tolerance (OSQP here)
        assert backend in {"osqp"} or backend not in STRICT, res.message
        return
    s = current_scale(prob.lower, prob.upper, ref)
    np.testing.assert_allclose(res.currents, ref, atol=1e-6 * s, rtol=0, err_msg=res.message)


def _near_singular_at_bounds(sigma: float, seed: int) -> tuple[AllocationProblem, np.ndarray]:
    """An exact minimiser with bounds active, built from its multiplier.

    Γ = U diag(3, 2, σ) Vᵀ (3 × 6); λ* = U Σ⁻¹ c gives t = Γᵀλ* = V c, and
    i* = clip(t, −b, b) with b below the two largest |t_k|. Then w = Γ i* makes
    i* = clip(Γᵀλ*) with Γ i* = w: exactly the KKT conditions of the least-norm problem
    in the box, so i* is the minimiser (to about 1e-16·3/σ A from the rounding of w).
    """
    rng = np.random.default_rng(seed)
    u, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    v, _ = np.linalg.qr(rng.normal(size=(6, 3)))
    gam = u @ np.diag([3.0, 2.0, sigma]) @ v.T
    t = v @ np.array([0.3, -0.2, 0.4])
    box = float(np.sort(np.abs(t))[-3])  # the two largest |t_k| are clipped
    istar = np.clip(t, -box, box)
    assert int(np.sum(np.abs(istar) == box)) >= 2
    return AllocationProblem(gam, gam @ istar, limits=Limits(-box, box)), istar


@pytest.mark.parametrize("backend", CONSTRAINED)
@pytest.mark.parametrize("sigma", [1e-5, 1e-7])
@pytest.mark.parametrize("seed", range(3))
def test_near_singular_rows_with_active_bounds_against_the_exact_minimiser(
    backend: str, sigma: float, seed: int
) -> None:
    """At σ = 1e-7 with bounds active no face polish is accurate enough to certify the
    answer (the Gram solve squares the condition number, the SVD's multipliers are 1e7):
    ``solver_failed`` is then the honest answer, for every backend; a current answer
    must still be the exact one."""
    prob, istar = _near_singular_at_bounds(sigma, seed)
    res = Allocator(backend).solve(prob)
    if res.status == "solver_failed":
        # (quadprog needs a positive-definite stage-1 Hessian: its proximal iterations
        # do not converge on these rows)
        assert backend not in STRICT - {"qpsolvers:quadprog"} or sigma < 1e-5, res.message
        return
    assert res.status == "optimal", (res.status, res.message)
    np.testing.assert_allclose(res.currents, istar, atol=1e-6, rtol=0, err_msg=res.message)


# ---- faces the certificate must not make up ------------------------------------------
def _alternating_face() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Four free coils whose Fx and Ty columns are parallel and whose Fz is round-off
    (the linear actuator's coils at a zero of their vertical force): the face
    {Γ i = z} is a 3-plane in exact arithmetic, Fz imposes nothing."""
    fx = np.array([6.18383208, -6.18383208, 6.18383208, -6.18383208])
    fz = np.array([-1.86e-14, -1.14e-15, -1.14e-15, 3.41e-15])
    gam = np.vstack([fx, fz, -0.0155599 * fx])
    best = np.array([-0.0169, 0.0169, -0.0169, 0.0169])  # least norm with fx·i fixed
    return gam, best, best + 0.008 * np.array([1.0, 1.0, 0.0, 0.0])  # same fx·i


def test_a_round_off_row_is_no_constraint_of_the_face() -> None:
    """Found on a 1 V, 1 A, 8-coil trajectory: the one-shot DAQP answer, 0.008 A from the
    face's least-loss point with 9e-5 A² more loss, was certified by a multiplier on the
    round-off Fz row. The certificate is on the row space of the free columns."""
    gam, best, worse = _alternating_face()
    w = gam @ best + np.array([30.0, -30.0, 0.3])  # not met: stage 1 stops on the face
    d, lo, hi = np.ones(4), np.full(4, -1.0), np.full(4, 1.0)
    # the least-norm point of the face made up by taking Fz·i = round-off as a row
    rows = gam[[0, 1]]
    made_up = rows.T @ np.linalg.solve(rows @ rows.T, rows @ worse)
    # the independent truth: all three make the same Fx and Ty, best has the least loss
    for point in (worse, made_up):
        np.testing.assert_allclose((gam @ point)[[0, 2]], (gam @ best)[[0, 2]], rtol=1e-14)
        assert point @ point - best @ best > 1e-5
    assert stage2_certificate(gam, w, d, lo, hi, None, best, None).ok
    assert not stage2_certificate(gam, w, d, lo, hi, None, worse, None).ok
    assert not stage2_certificate(gam, w, d, lo, hi, None, made_up, None).ok


def test_a_forced_coil_does_not_swell_the_tolerance() -> None:
    """A coil the slew window fixes (box of one point, d = 1e-6) carries 10⁶ A² of loss;
    the tolerance is a fraction of the loss of the coils free to move, so an answer
    with twice their least loss is not certified."""
    rng = np.random.default_rng(3)
    gam = np.hstack([rng.normal(size=(2, 4)), rng.normal(size=(2, 1))])
    d = np.array([1.0, 1.0, 1.0, 1.0, 1e-6])
    lo = np.array([-5.0, -5.0, -5.0, -5.0, 1.0])
    hi = np.array([5.0, 5.0, 5.0, 5.0, 1.0])
    free = gam[:, :4]
    z = np.array([0.3, -0.2])
    best = np.append(np.linalg.pinv(free) @ (z - gam[:, 4]), 1.0)
    step = null_space(free)[:, 0]
    worse = best + np.append(0.5 * np.linalg.norm(best[:4]) * step, 0.0)
    # not met, with a residual the forced coil's column does not see (no stage-1 force
    # holds it at its bound, as on the trajectory where this was found)
    w = z - 100.0 * np.array([-gam[1, 4], gam[0, 4]])
    np.testing.assert_allclose(gam @ worse, gam @ best, atol=1e-12)
    assert stage2_certificate(gam, w, d, lo, hi, None, best, None).ok
    bad = stage2_certificate(gam, w, d, lo, hi, None, worse, None)
    assert not bad.ok
