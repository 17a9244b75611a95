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
* :func:`power_kkt_oracle`: the weighted problem :math:`\\min \\sum i^2/d` under the
  cone, its multiplier as the bracketed root of a monotone scalar function (brentq).

No oracle relies on a general NLP optimiser converging. The certificates
:func:`certify_box_kkt` and :func:`certify_power_kkt` check the KKT conditions of an
answer; the problems are convex, so a point that passes them is the optimum.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import null_space
from scipy.optimize import brentq, lsq_linear

from allocator import AllocationProblem, Limits
from plants.maglev.actuator import LinearMaglevActuator

FloatArray = NDArray[np.float64]

__all__ = [
    "ConstrainedCase",
    "box_qp_oracle",
    "certify_box_kkt",
    "certify_power_kkt",
    "constrained_cases",
    "power_kkt_oracle",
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


def _rel_scale(*values: object) -> float:
    """The largest finite magnitude among ``values`` (at least 1e-300, never 0)."""
    out = 1e-300
    for v in values:
        a = np.abs(np.asarray(v, dtype=np.float64))
        a = a[np.isfinite(a)]
        if a.size:
            out = max(out, float(np.max(a)))
    return out


def _sign_feasible_multiplier(
    lam0: FloatArray,
    nb: FloatArray,
    g_act: FloatArray,
    sign: FloatArray,
    grad_act: FloatArray,
    tau: float,
) -> FloatArray:
    """λ = λ₀ + N z with sign·(grad − Γ_actᵀλ) ≥ −τ on the active coils, if there is one.

    The constraints c_j(z) = sign_j (ν₀_j − a_jᵀ z) ≥ −τ/2, a_j = Nᵀ g_j, restricted to
    the span of the a_j (rank r; other directions of z change nothing) form a pointed
    polyhedron, which if nonempty has a vertex where r independent constraints hold with
    equality: every r-subset is tried and the vertex with the largest least slack
    returned. Returns λ₀ if it already has the signs or nothing does better (the caller's
    assertions then fail with the violation).
    """
    nu0 = grad_act - g_act.T @ lam0
    if np.all(sign * nu0 >= -tau) or nb.shape[1] == 0:
        return lam0
    a = g_act.T @ nb  # (active, k)
    _, sv, vt = np.linalg.svd(a, full_matrices=False)
    r = int(np.sum(sv > 1e-12 * max(float(sv[0]), 1e-300))) if sv.size else 0
    if r == 0:
        return lam0
    q = vt[:r].T  # (k, r) basis of the row space of a
    bq = a @ q
    best, best_slack = lam0, float(np.min(sign * nu0))
    for subset in itertools.combinations(range(a.shape[0]), r):
        rows = list(subset)
        bs = bq[rows]
        if np.linalg.cond(bs) > 1e12:
            continue
        y = np.linalg.solve(bs, nu0[rows] + sign[rows] * 0.5 * tau)
        lam = lam0 + nb @ (q @ y)
        slack = float(np.min(sign * (grad_act - g_act.T @ lam)))
        if slack > best_slack:
            best, best_slack = lam, slack
    return np.asarray(best, dtype=np.float64)


def certify_box_kkt(
    gam: FloatArray,
    b: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    i: FloatArray,
    tol: float = 1e-9,
) -> tuple[FloatArray, FloatArray]:
    """Assert that ``i`` solves min Σ i²/d s.t. Γi = b, lo ≤ i ≤ hi; return (λ, ν).

    With the Lagrangian :math:`\\sum i^2/d - \\lambda^\\top(\\Gamma i - b)
    - \\nu_{lo}^\\top(i - lo) + \\nu_{hi}^\\top(i - hi)` the KKT conditions are
    feasibility, and :math:`\\nu = 2 i/d - \\Gamma^\\top\\lambda = \\nu_{lo} - \\nu_{hi}`
    with :math:`\\nu = 0` on free coils, :math:`\\nu \\ge 0` at a lower and
    :math:`\\nu \\le 0` at an upper bound (no sign on a coil pinned by lo = hi). λ comes
    from least squares on the free coils; where those do not determine it (rank of
    :math:`\\Gamma_{free}` below the number of rows, e.g. few free coils) λ + N z over
    the null space N of :math:`\\Gamma_{free}^\\top` is searched for z with the right
    signs by :func:`_sign_feasible_multiplier` (an exact vertex enumeration, no solver).
    Coils with d = 0 must carry exactly 0 (they are fixed there, no condition on their
    ν). Every tolerance is ``tol`` relative to the scale of the quantity checked. The
    problem is convex, so a point that passes is the optimum, whatever produced λ.
    """
    gam, b, d = (np.asarray(x, dtype=np.float64) for x in (gam, b, d))
    lo, hi, i = (np.asarray(x, dtype=np.float64) for x in (lo, hi, i))
    on = d > 0
    assert np.all(i[~on] == 0.0), ("a coil with d = 0 carries current", i[~on])
    wscale = _rel_scale(b, np.abs(gam) @ np.abs(i))
    resid = float(np.max(np.abs(gam @ i - b), initial=0.0))
    assert resid <= tol * wscale, ("Γi ≠ b", resid, wscale)
    cscale = _rel_scale(i, lo, hi)
    assert np.all(i >= lo - tol * cscale), ("below a lower bound", i - lo)
    assert np.all(i <= hi + tol * cscale), ("above an upper bound", hi - i)
    g, u, l_on, h_on = gam[:, on], i[on], lo[on], hi[on]
    at_lo = u <= l_on + tol * cscale
    at_hi = u >= h_on - tol * cscale
    pinned = at_lo & at_hi
    at_lo, at_hi, free = at_lo & ~pinned, at_hi & ~pinned, ~(at_lo | at_hi)
    grad = 2.0 * u / d[on]
    lam = np.zeros(gam.shape[0])
    if free.any():
        lam = np.linalg.lstsq(g[:, free].T, grad[free], rcond=None)[0]
    nscale = _rel_scale(grad, g.T @ lam)
    active = at_lo | at_hi
    if active.any():
        # λ + N z, N a basis of null(Γ_freeᵀ), leaves ν on the free coils unchanged
        nb = null_space(g[:, free].T) if free.any() else np.eye(gam.shape[0])
        lam = _sign_feasible_multiplier(
            lam, nb, g[:, active], np.where(at_lo[active], 1.0, -1.0), grad[active], tol * nscale
        )
    nu_on = grad - g.T @ lam
    assert np.all(np.abs(nu_on[free]) <= tol * nscale), ("stationarity", nu_on[free], nscale)
    assert np.all(nu_on[at_lo] >= -tol * nscale), ("sign at a lower bound", nu_on[at_lo])
    assert np.all(nu_on[at_hi] <= tol * nscale), ("sign at an upper bound", nu_on[at_hi])
    nu = np.zeros(gam.shape[1])
    nu[on] = nu_on
    return lam, nu


def _power_currents(
    g: FloatArray, w: FloatArray, d: FloatArray, r: FloatArray, mu: float
) -> FloatArray:
    """i(μ) = D' Γᵀ (Γ D' Γᵀ)⁻¹ w, D' = diag(d/(1 + μRd)), with one refinement step."""
    dd = d / (1.0 + mu * r * d)
    gd = g * dd
    gram = gd @ g.T
    i = gd.T @ np.linalg.solve(gram, w)
    i = i + gd.T @ np.linalg.solve(gram, w - g @ i)  # iterative refinement of Γi = w
    return np.asarray(i, dtype=np.float64)


def power_kkt_oracle(
    gam: FloatArray, w: FloatArray, d: FloatArray, resistance: object, p_max: float
) -> tuple[FloatArray, float]:
    """min Σ i²/d s.t. Γi = w, Σ R i² ≤ P (feasible case): the currents and the cone's μ.

    Derivation. Over the coils with d > 0 (those with d = 0 carry nothing) the Lagrangian
    is :math:`L = \\sum_k i_k^2/d_k + \\mu(\\sum_k R_k i_k^2 - P) - \\lambda^\\top
    (\\Gamma i - w)`, μ ≥ 0. Stationarity, :math:`2 i_k/d_k + 2\\mu R_k i_k =
    (\\Gamma^\\top\\lambda)_k`, gives :math:`i = \\tfrac12 D'\\Gamma^\\top\\lambda` with
    :math:`D' = \\mathrm{diag}(d_k/(1 + \\mu R_k d_k))`; Γi = w fixes
    :math:`\\lambda = 2(\\Gamma D'\\Gamma^\\top)^{-1} w`, so

    .. math::  i(\\mu) = D'\\Gamma^\\top(\\Gamma D'\\Gamma^\\top)^{-1} w,

    eq. 16 with the weights D' (for d = 1: weights 1/(1 + μR), :func:`power_oracle`).
    i(μ) minimises f + μg on Γi = w (f = Σ i²/d, g = Σ R i²); for μ₁ < μ₂ adding the two
    optimality inequalities f(i₁) + μ₁g(i₁) ≤ f(i₂) + μ₁g(i₂) and
    f(i₂) + μ₂g(i₂) ≤ f(i₁) + μ₂g(i₁) gives (μ₂ − μ₁)(g(i₂) − g(i₁)) ≤ 0: the power
    g(i(μ)) − P is continuous and non-increasing, and equal powers at μ₁ ≠ μ₂ force
    i₁ = i₂ (strict convexity), so every root gives the same currents. If g(i(0)) ≤ P the
    cone is slack: μ = 0, eq. 16. Otherwise μ > 0 is the root of g(i(μ)) − P, found by
    brentq on a bracket [0, μ_hi] with a sign change (certified by the bracket, not by an
    optimiser's convergence test); no bracket means Γi = w has no point with g ≤ P.
    Check the answer with :func:`certify_power_kkt`.
    """
    gam, w, d = (np.asarray(x, dtype=np.float64) for x in (gam, w, d))
    r_full = np.broadcast_to(np.asarray(resistance, dtype=np.float64), d.shape)
    on = d > 0
    g, d_on, r_on = gam[:, on], d[on], r_full[on]

    def excess(mu: float) -> float:
        i = _power_currents(g, w, d_on, r_on, mu)
        return float(np.sum(r_on * i**2)) - p_max

    def full(mu: float) -> FloatArray:
        i = np.zeros(gam.shape[1])
        i[on] = _power_currents(g, w, d_on, r_on, mu)
        return i

    if excess(0.0) <= 0.0:
        return full(0.0), 0.0
    hi_mu = 1.0 / max(float(np.max(r_on * d_on)), 1e-300)  # where μRd ~ 1
    for _ in range(400):
        if excess(hi_mu) < 0.0:
            break
        hi_mu *= 4.0
    else:
        raise AssertionError("power limit infeasible for this wrench (no bracket)")
    mu, info = brentq(excess, 0.0, hi_mu, xtol=1e-300, maxiter=1000, full_output=True)
    assert info.converged, info.flag
    return full(float(mu)), float(mu)


def certify_power_kkt(
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    resistance: object,
    p_max: float,
    i: FloatArray,
    mu: float,
    *,
    eq_rtol: float = 1e-12,
    power_rtol: float = 1e-10,
    stat_rtol: float = 1e-9,
) -> FloatArray:
    """Assert the KKT conditions of min Σ i²/d s.t. Γi = w, Σ R i² ≤ P at (i, μ); return λ.

    Coils with d = 0 carry exactly 0; Γi = w to ``eq_rtol`` (relative to max(|w|, |Γ||i|));
    μ ≥ 0 finite; Σ R i² ≤ P, and = P to ``power_rtol`` if μ > 0 (complementary
    slackness); stationarity :math:`2 D^{-1} i + 2\\mu R i - \\Gamma^\\top\\lambda = 0`
    on the coils with d > 0, λ by least squares, to ``stat_rtol`` relative to the larger
    of the two gradient terms. The problem is convex, so these make (i, μ) optimal.
    """
    gam, w, d, i = (np.asarray(x, dtype=np.float64) for x in (gam, w, d, i))
    r_full = np.broadcast_to(np.asarray(resistance, dtype=np.float64), d.shape)
    on = d > 0
    assert np.all(i[~on] == 0.0), ("a coil with d = 0 carries current", i[~on])
    resid = float(np.max(np.abs(gam @ i - w)))
    wscale = _rel_scale(w, np.abs(gam) @ np.abs(i))
    assert resid <= eq_rtol * wscale, ("Γi ≠ w", resid, wscale)
    assert np.isfinite(mu) and mu >= 0.0, ("multiplier", mu)
    power = float(np.sum(r_full * i**2))
    assert power <= p_max * (1.0 + power_rtol), ("power above the limit", power, p_max)
    if mu > 0.0:
        assert abs(power - p_max) <= power_rtol * p_max, ("cone not active", power, p_max)
    g, u, d_on, r_on = gam[:, on], i[on], d[on], r_full[on]
    t_obj, t_cone = 2.0 * u / d_on, 2.0 * mu * r_on * u
    lam = np.linalg.lstsq(g.T, t_obj + t_cone, rcond=None)[0]
    stat = t_obj + t_cone - g.T @ lam
    sscale = _rel_scale(t_obj, t_cone)
    assert float(np.max(np.abs(stat))) <= stat_rtol * sscale, ("stationarity", stat, sscale)
    return np.asarray(lam, dtype=np.float64)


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
