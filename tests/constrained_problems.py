"""Constrained reference problems and oracles independent of the allocator's backends.

* :func:`box_qp_oracle` solves :math:`\\min \\sum_k i_k^2/d_k` s.t. :math:`\\Gamma i = b`,
  :math:`i_{lo} \\le i \\le i_{hi}` by enumerating every active set (each coil free, at
  its lower or at its upper bound): each candidate is an equality-constrained least
  norm problem, the cheapest primal-feasible candidate is the optimum (exact, no
  tolerances, no solver).
* :func:`priority_oracle`: stage 1 by scipy's bounded-variable least squares (BVLS,
  an active-set method), stage 2 by :func:`box_qp_oracle` at the stage-1 wrench.
* :func:`wls_oracle`: the WLS problem as one BVLS on the stacked system
  :math:`[\\sqrt\\gamma S\\Gamma;\\ D^{-1/2}]\\, i \\approx [\\sqrt\\gamma S w;\\ 0]`.
* :func:`power_oracle`: the ohmic-power cone by bisection on its multiplier.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import lsq_linear

from allocator import AllocationProblem, Limits
from plants.maglev_linear import LinearMaglevActuator

FloatArray = NDArray[np.float64]

__all__ = [
    "ConstrainedCase",
    "box_qp_oracle",
    "constrained_cases",
    "power_oracle",
    "priority_oracle",
    "wls_oracle",
]


def box_qp_oracle(
    gam: FloatArray, b: FloatArray, d: FloatArray, lo: FloatArray, hi: FloatArray
) -> FloatArray | None:
    """Exact minimiser of Σ i²/d s.t. Γi = b, lo ≤ i ≤ hi (None if infeasible)."""
    on = np.flatnonzero(d > 0)
    n = gam.shape[1]
    best: FloatArray | None = None
    best_cost = np.inf
    for pattern in itertools.product((0, 1, 2), repeat=on.size):
        i = np.zeros(n)
        fixed = np.array(pattern)
        if np.any((fixed == 1) & ~np.isfinite(lo[on])) or np.any(
            (fixed == 2) & ~np.isfinite(hi[on])
        ):
            continue
        i[on[fixed == 1]] = lo[on[fixed == 1]]
        i[on[fixed == 2]] = hi[on[fixed == 2]]
        free = on[fixed == 0]
        rhs = b - gam @ i
        if free.size:
            gd = gam[:, free] * d[free]
            lam, *_ = np.linalg.lstsq(gd @ gam[:, free].T, rhs, rcond=None)
            i[free] = gd.T @ lam
        if np.max(np.abs(gam @ i - b)) > 1e-9 * max(1.0, float(np.max(np.abs(b)))):
            continue
        if np.any(i < lo - 1e-12) or np.any(i > hi + 1e-12):
            continue
        cost = float(np.sum(i[on] ** 2 / d[on]))
        if cost < best_cost - 1e-15:
            best, best_cost = i, cost
    return best


def priority_oracle(problem: AllocationProblem) -> FloatArray:
    """Exact two-stage priority solution (BVLS, then the enumerated stage 2)."""
    gam, w, d = problem.effectiveness, problem.wrench, problem.weights
    lo, hi, s = problem.lower, problem.upper, problem.priority_weights
    direct = box_qp_oracle(gam, w, d, lo, hi)
    if direct is not None:
        return direct
    on = np.flatnonzero(d > 0)
    res = lsq_linear(
        s[:, None] * gam[:, on],
        s * w,
        bounds=(lo[on], hi[on]),
        method="bvls",
        tol=1e-15,
        max_iter=10000,
    )
    i1 = np.zeros(gam.shape[1])
    i1[on] = np.clip(res.x, lo[on], hi[on])
    out = box_qp_oracle(gam, gam @ i1, d, lo, hi)
    if out is None:
        raise AssertionError("stage 2 of the oracle found no feasible point")
    return out


def wls_oracle(problem: AllocationProblem, gamma: float) -> FloatArray:
    """min γ‖S(Γi − w)‖² + Σ i²/d within the box, by one BVLS."""
    gam, w, d = problem.effectiveness, problem.wrench, problem.weights
    lo, hi, s = problem.lower, problem.upper, problem.priority_weights
    on = np.flatnonzero(d > 0)
    k = on.size
    a = np.vstack((np.sqrt(gamma) * s[:, None] * gam[:, on], np.diag(1.0 / np.sqrt(d[on]))))
    rhs = np.concatenate((np.sqrt(gamma) * s * w, np.zeros(k)))
    res = lsq_linear(a, rhs, bounds=(lo[on], hi[on]), method="bvls", tol=1e-15, max_iter=10000)
    i = np.zeros(gam.shape[1])
    i[on] = res.x
    return i


def power_oracle(
    gam: FloatArray, w: FloatArray, resistance: FloatArray, p_max: float
) -> FloatArray:
    """min Σ i² s.t. Γi = w, Σ R i² ≤ P_max (feasible case), by bisection on μ ≥ 0.

    For a multiplier μ the minimiser is eq. 16 with weights 1/(1 + μR); its power
    falls monotonically in μ.
    """

    def currents(mu: float) -> FloatArray:
        dd = 1.0 / (1.0 + mu * resistance)
        gd = gam * dd
        return np.asarray(gd.T @ np.linalg.solve(gd @ gam.T, w), dtype=np.float64)

    def power(mu: float) -> float:
        i = currents(mu)
        return float(np.sum(resistance * i**2))

    if power(0.0) <= p_max:
        return currents(0.0)
    lo_mu, hi_mu = 0.0, 1.0
    while power(hi_mu) > p_max:
        hi_mu *= 4.0
        if hi_mu > 1e12:
            raise AssertionError("power limit infeasible for this wrench")
    for _ in range(200):
        mid = 0.5 * (lo_mu + hi_mu)
        if power(mid) > p_max:
            lo_mu = mid
        else:
            hi_mu = mid
    return currents(hi_mu)


@dataclass(frozen=True)
class ConstrainedCase:
    """A named problem with bounds and its exact priority and WLS answers."""

    name: str
    problem: AllocationProblem
    priority: FloatArray
    limited: bool


def constrained_cases() -> list[ConstrainedCase]:
    """Maglev and random problems whose bounds bind: feasible and out of reach."""
    act = LinearMaglevActuator()
    out: list[ConstrainedCase] = []
    specs = [
        # (n_active, px, wrench, bound [A]); bound below the unconstrained peak
        (6, 0.0412, (10.0, 10.0, 0.0), 1.0),  # redistribution still meets the wrench
        (6, 0.0412, (10.0, 10.0, 0.0), 0.5),  # out of reach
        (5, -0.0903, (10.0, 10.0, 0.0), 0.9),
        (7, 0.0633, (15.0, -5.0, 0.3), 0.8),
        (7, -0.0211, (40.0, 40.0, 0.0), 1.5),  # out of reach
        (6, 0.0, (0.0, 20.0, -0.5), 1.2),
    ]
    for n_active, px, wrench, bound in specs:
        sch = act.scheme(n_active)
        d = sch.full_weights(px)
        gam = act.effectiveness(px, 2e-3)
        s = np.array([1.0, 1.0, 2.0 / act.params.array_length])
        prob = AllocationProblem(gam, wrench, d, Limits(-bound, bound), priority_weights=s)
        ref = priority_oracle(prob)
        limited = bool(np.max(np.abs(gam @ ref - prob.wrench)) > 1e-6)
        out.append(
            ConstrainedCase(f"maglev{n_active}_{px * 1e3:+.1f}mm_{bound}A", prob, ref, limited)
        )
    rng = np.random.default_rng(7)
    for j in range(3):
        gam = rng.normal(size=(3, 6))
        w = rng.normal(size=3) * (2.0 + 3.0 * j)
        d = rng.uniform(0.2, 1.0, size=6)
        lo = -rng.uniform(0.2, 1.0, size=6)
        hi = rng.uniform(0.2, 1.0, size=6)
        hi[j] = np.inf  # one unbounded side
        prob = AllocationProblem(gam, w, d, Limits(lo, hi))
        ref = priority_oracle(prob)
        limited = bool(np.max(np.abs(gam @ ref - w)) > 1e-6)
        out.append(ConstrainedCase(f"random_{j}", prob, ref, limited))
    return out
