"""An engine-free reference of one maglev commutation sample (tests only).

:func:`reference_problem` builds, for all ten coils, the problem a commutation plan of
:class:`~plants.maglev.actuator.LinearMaglevActuator` solves at one sample, from the
public pieces alone: Γ of :meth:`LinearMaglevActuator.effectiveness`, the weights of
:meth:`allocator.CommutationScheme.full_weights`, a ready :class:`allocator.Limits` box,
the amplifier's d-scaled peak box (:meth:`Amplifier.peak_box`) and, with previous
currents, its voltage-slew window (:meth:`Amplifier.slew_box`, back-EMF Γᵀν) met with the
other bounds as ``docs/constrained.md`` states it (an independent copy of that rule, not
:func:`allocator.limits.slew_bounds`). :func:`reference_commutate` hands it to a fresh
:class:`allocator.Allocator` (the generic, validated path: :meth:`Allocator.solve` of an
:class:`allocator.AllocationProblem`) and records the overridden and forced coils as the
plan does. No :class:`allocator.Plan` is involved.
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

__all__ = ["reference_commutate", "reference_problem"]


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
    d = act.scheme(n_active).full_weights(px)
    gam = act.effectiveness(px, pz, theta)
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
