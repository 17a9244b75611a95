"""A certified reference for small allocation problems at any scale (tests only).

:func:`reference` returns the exact-priority answer of a problem with bounds (no cone):
the problem is first brought to unit scale (exact, by the invariance of both stages
under :math:`\\Gamma \\to a\\Gamma`, :math:`w \\to b w`, bounds and currents
:math:`\\to (b/a)\\cdot`), solved there by :func:`tests.constrained_problems.priority_oracle`
(BVLS, an active-set method, then the enumeration of every active set), and the answer
is certified by :func:`certify_priority`: every bound holds, the stage-1 KKT conditions
hold (the least weighted wrench error within the box), and the stage-2 KKT conditions
hold (least loss among the points with that wrench). No general optimiser is involved.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from allocator import AllocationProblem, Limits
from tests.constrained_problems import certify_box_kkt, priority_oracle

FloatArray = NDArray[np.float64]

__all__ = ["certify_priority", "current_scale", "reference"]


def current_scale(lo: FloatArray, hi: FloatArray, i: FloatArray) -> float:
    """Largest finite |bound|, or the largest |current| when no bound is finite."""
    b = np.concatenate((lo, hi))
    fin = b[np.isfinite(b)]
    return float(np.max(np.abs(fin))) if fin.size else float(np.max(np.abs(i), initial=0.0))


def _unit(problem: AllocationProblem) -> tuple[AllocationProblem, float]:
    gam, w = problem.effectiveness, problem.wrench
    lo, hi = problem.lower, problem.upper
    a = float(np.max(np.abs(gam)))
    if a == 0.0:
        a = 1.0
    forced = max(float(np.max(lo, initial=0.0)), float(-np.min(hi, initial=0.0)))
    sig = max(float(np.max(np.abs(w))) / a, forced)
    if sig == 0.0:
        sig = 1.0
    unit = AllocationProblem(
        gam / a,
        w / (a * sig),
        problem.weights,
        Limits(lo / sig, hi / sig),
        priority_weights=problem.priority_weights,
    )
    return unit, sig


def reference(problem: AllocationProblem) -> FloatArray:
    """The certified exact-priority currents of ``problem`` (bounds only)."""
    unit, sig = _unit(problem)
    gam, lo, hi, d = unit.effectiveness, unit.lower, unit.upper, unit.weights
    # coils pinned by a zero-width box are fixed; the rest is solved (BVLS needs lo < hi)
    pinned = (lo == hi) & (d > 0)
    i = np.where(pinned, lo, 0.0)
    rest = np.flatnonzero(~pinned)
    if rest.size and np.any(gam[:, rest] * (d[rest] > 0)):
        sub = AllocationProblem(
            gam[:, rest],
            unit.wrench - gam @ i,
            d[rest],
            Limits(lo[rest], hi[rest]),
            priority_weights=unit.priority_weights,
        )
        i[rest] = priority_oracle(sub)
    elif rest.size:
        # no free coil reaches any wrench component: least loss in the box
        i[rest] = np.clip(0.0, lo[rest], hi[rest]) * (d[rest] > 0)
    certify_priority(unit, i)
    return np.asarray(i * sig, dtype=np.float64)


def _faces(
    u: FloatArray, lo: FloatArray, hi: FloatArray, tol: float
) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_]]:
    at_lo = u <= lo + tol
    at_hi = u >= hi - tol
    pinned = at_lo & at_hi
    return at_lo & ~pinned, at_hi & ~pinned, ~(at_lo | at_hi)


def certify_priority(problem: AllocationProblem, i: FloatArray, rtol: float = 1e-7) -> None:
    """Assert the KKT conditions of both priority stages at ``i`` (unit-scale problem).

    Stage 1: :math:`g = \\Gamma^\\top S^2(\\Gamma i - w)` vanishes on free coils and points
    out of active bounds. Stage 2: with the coils where :math:`g \\ne 0` held at their
    bounds, the remaining coils solve :math:`\\min \\sum i^2/d` s.t. :math:`\\Gamma i = z`
    within their box, certified by :func:`tests.constrained_problems.certify_box_kkt`.
    """
    gam, w, d = problem.effectiveness, problem.wrench, problem.weights
    lo, hi, s = problem.lower, problem.upper, problem.priority_weights
    on = d > 0
    assert np.all(i[~on] == 0.0)
    scale = max(current_scale(lo, hi, i), 1e-300)
    assert np.all(i >= lo - 1e-9 * scale) and np.all(i <= hi + 1e-9 * scale)
    g, u, l_on, h_on = gam[:, on], i[on], lo[on], hi[on]
    res = g @ u - w
    grad = g.T @ (s * s * res)
    # the size of the gradient's terms, and the round-off of Γi − w (demand met)
    gres = float(np.max(np.abs(g.T) @ (s * s * np.abs(res))))
    gterms = float(np.max(np.abs(g.T) @ (s * s * (np.abs(w) + np.abs(g) @ np.abs(u)))))
    at_lo, at_hi, free = _faces(u, l_on, h_on, 1e-9 * scale)
    tol1 = rtol * gres + 1e-12 * gterms
    assert np.all(np.abs(grad[free]) <= tol1), ("stage 1 stationarity", grad[free])
    assert np.all(grad[at_lo] >= -tol1) and np.all(grad[at_hi] <= tol1), "stage 1 signs"
    # stage 2: the coils whose stage-1 gradient vanishes solve the least-loss problem
    # at the stage-1 wrench, the others held where they are (certified KKT, exact λ search)
    move = np.flatnonzero(on)[np.abs(grad) <= tol1]
    if move.size == 0:
        return
    held = np.setdiff1d(np.arange(gam.shape[1]), move)
    z = gam @ i - gam[:, held] @ i[held]
    certify_box_kkt(gam[:, move], z, d[move], lo[move], hi[move], i[move], tol=1e-7)
