"""An independent reference of one maglev commutation sample (tests only).

Nothing here calls the model, the schedule or the closed form under test:

- Γ is seed 000's single-coil force (eqs. 3-5) written out again from the parameters, for
  any θ (:func:`reference_gamma`): the force point of coil ``k`` in the translator frame,
  the first-harmonic wave force there, rotated back, and the torque about the centre of
  mass as ``r × F``. At θ = 0 it is eqs. 3-4 with the arm ``force_depth + pz + com_height``.
- The weights are the raised-cosine window of eqs. 14-15 restated as a function of each
  coil's distance from the translator (:func:`reference_weights`): 1 within
  ``(n - 2) p / 2``, 0 beyond ``n p / 2``, and ``(1 + cos(π (|d| - (n - 2) p / 2) / p)) / 2``
  between. It equals the paper's per-window law (first coil ``(1 + cos π r / p) / 2``,
  last ``(1 - cos π r / p) / 2``) without its window counter.
- The unconstrained answer is eq. 16, ``i = D Γᵀ (Γ D Γᵀ)⁻¹ w``, computed as the
  minimum-norm least-squares solution of ``(Γ D^½) y = w`` by LAPACK (``numpy.linalg.lstsq``),
  ``i = D^½ y``: no allocator code.

With limits, :func:`reference_problem` builds the full problem (all coils) from these
pieces, a ready :class:`allocator.Limits` box, the amplifier's d-scaled peak box and, with
previous currents, its voltage-slew window (back-EMF Γᵀν) met with the other bounds as
``docs/constrained.md`` states it (an independent copy of that rule, not
:func:`allocator.limits.slew_bounds`); :func:`reference_commutate` hands it to a fresh
:class:`allocator.Allocator` (the generic one-shot path, not :class:`allocator.Plan`) and
records the overridden and forced coils as the plan does. The constrained answers are
thus a second path through the solvers with an independent Γ and independent weights,
which the tests certify further by KKT conditions where they state them.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocator import AllocationProblem, AllocationResult, Allocator, Limits
from allocator.limits import Amplifier
from plants.maglev.actuator import LinearMaglevActuator

FloatArray = NDArray[np.float64]

__all__ = [
    "reference_commutate",
    "reference_eq16",
    "reference_gamma",
    "reference_problem",
    "reference_weights",
]


def reference_gamma(act: LinearMaglevActuator, px: float, pz: float, theta: float) -> FloatArray:
    """Γ (3, N) of every coil, written out from the parameters (eqs. 3-5, any θ).

    The translator frame is rotated by θ about y: a world offset ``d`` from the reference
    point O (the magnet underside, at ``(px, pz)``) has translator coordinates
    ``M d`` with ``M = [[cos θ, -sin θ], [sin θ, cos θ]]``. Coil ``k``'s force point lies
    ``force_depth`` below its top (the tops at z = 0), at ``(c_k, -f)``.
    """
    par = act.params
    tn = par.tau / np.sqrt(2.0)
    lam = np.pi / tn
    kx = par.turns * 4.0 * par.b_z * tn
    kz = par.turns * 4.0 * np.sqrt(2.0) * par.b_xy * tn
    f, h = par.force_depth, par.com_height
    ct, st = np.cos(theta), np.sin(theta)
    out = np.empty((3, act.n_coils))
    for k, c in enumerate(np.asarray(act.coil_centres, dtype=np.float64)):
        dx, dz = c - px, -f - pz  # force point minus O, world frame
        u = ct * dx - st * dz  # along the array, translator frame
        gap = -(st * dx + ct * dz) - f  # the point's depth below the magnets, less f
        decay = np.exp(-lam * gap)
        ftx = -kx * decay * np.sin(np.pi * u / tn)
        ftz = kz * decay * np.cos(np.pi * u / tn)
        fx, fz = ct * ftx + st * ftz, -st * ftx + ct * ftz  # Mᵀ Fᵗ
        rx, rz = c - (px + h * st), -f - (pz + h * ct)  # from the centre of mass
        out[:, k] = fx, fz, rz * fx - rx * fz
    return out


def reference_weights(act: LinearMaglevActuator, px: float, n_active: int) -> FloatArray:
    """Weights d (N,) of eqs. 14-15 as a function of each coil's distance from ``px``."""
    p = 1.5 * act.params.tau / np.sqrt(2.0)  # the coil pitch, 3/2 τ_n
    nominal = (np.arange(act.n_coils) - (act.n_coils - 1) / 2.0) * p
    flat = 0.5 * (n_active - 2) * p
    dist = np.abs(nominal - px)
    taper = 0.5 + 0.5 * np.cos(np.pi * (dist - flat) / p)
    return np.where(dist <= flat, 1.0, np.where(dist >= flat + p, 0.0, taper))


def reference_eq16(gam: FloatArray, d: FloatArray, wrench: object) -> FloatArray:
    """Eq. 16 by LAPACK's minimum-norm least squares: ``i = D^½ y``, ``(Γ D^½) y = w``."""
    root = np.sqrt(d)
    y = np.linalg.lstsq(gam * root, np.asarray(wrench, dtype=np.float64), rcond=None)[0]
    return root * y


def _slew(
    lo: FloatArray, hi: FloatArray, slo: FloatArray, shi: FloatArray, d: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, list[int], list[int]]:
    """The box met with the slew window; where they miss, the window's edge nearest to
    the other bounds (overrides); a weight-0 coil that cannot reach 0 gets d = 1e-6."""
    new_lo = np.minimum(np.maximum(lo, slo), shi)
    new_hi = np.maximum(np.minimum(hi, shi), slo)
    overrides = [k for k in range(lo.size) if shi[k] < lo[k] or slo[k] > hi[k]]
    stuck = (d == 0.0) & ((new_lo > 0.0) | (new_hi < 0.0))
    forced = np.flatnonzero(stuck).tolist()
    d = d.copy()
    d[stuck] = 1e-6
    return new_lo, new_hi, d, overrides, forced


def reference_problem(
    act: LinearMaglevActuator,
    wrench: object,
    px: float,
    pz: float,
    theta: float = 0.0,
    *,
    n_active: int = 5,
    limits: Limits | None = None,
    amplifier: Amplifier | None = None,
    previous_currents: object = None,
    velocity: object = None,
    dt: float | None = None,
    priority_weights: object = None,
) -> tuple[AllocationProblem, list[int], list[int]]:
    """The full problem (all coils) of one sample, its overridden and its forced coils."""
    n = act.n_coils
    d = reference_weights(act, px, n_active)
    gam = reference_gamma(act, px, pz, theta)
    lo, hi = (np.full(n, -np.inf), np.full(n, np.inf)) if limits is None else limits.box(n)
    overrides: list[int] = []
    forced: list[int] = []
    if amplifier is not None:
        plo, phi = amplifier.peak_box(n, weights=d)
        lo, hi = np.maximum(lo, plo), np.minimum(hi, phi)
        if previous_currents is not None:
            step = 1.0 / act.params.sample_rate if dt is None else dt
            nu = np.zeros(3) if velocity is None else np.asarray(velocity, dtype=np.float64)
            slo, shi = amplifier.slew_box(previous_currents, step, gam.T @ nu)
            lo, hi, d, overrides, forced = _slew(lo, hi, slo, shi, d)
    if limits is not None and limits.max_power is not None:
        box: Limits | None = Limits(lo, hi, limits.resistance, limits.max_power)
    elif np.isfinite(lo).any() or np.isfinite(hi).any():
        box = Limits(lo, hi)
    else:
        box = None
    s = act.priority_weights if priority_weights is None else priority_weights
    return AllocationProblem(gam, wrench, d, limits=box, priority_weights=s), overrides, forced


def reference_commutate(
    act: LinearMaglevActuator,
    wrench: object,
    px: float,
    pz: float,
    *,
    theta: float = 0.0,
    n_active: int = 5,
    backend: str = "closed-form",
    limits: Limits | None = None,
    amplifier: Amplifier | None = None,
    previous_currents: object = None,
    velocity: object = None,
    dt: float | None = None,
    mode: str = "priority",
    gamma: float = 1e6,
    priority_weights: object = None,
    settings: Mapping[str, Any] | None = None,
    solver: Allocator | None = None,
) -> AllocationResult:
    """One sample through the generic allocator (a fresh one unless ``solver`` is given)."""
    prob, overrides, forced = reference_problem(
        act,
        wrench,
        px,
        pz,
        theta,
        n_active=n_active,
        limits=limits,
        amplifier=amplifier,
        previous_currents=previous_currents,
        velocity=velocity,
        dt=dt,
        priority_weights=priority_weights,
    )
    if solver is None:
        solver = Allocator(backend, mode=mode, gamma=gamma, **dict(settings or {}))
    res = solver.solve(prob)
    if overrides:
        res.extras["slew_overrides"] = overrides
        note = f"slew window overrides the other bounds of coils {overrides}"
        res.message = f"{res.message}; {note}" if res.message else note
    if forced:
        res.extras["forced_coils"] = forced
    return res
