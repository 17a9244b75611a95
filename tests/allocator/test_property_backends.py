"""Every backend against the certified reference on random bounded problems.

m = 3 wrench components, n = 4..10 coils, about 80 % of the problems with a bound active
at the answer. The reference is certified, never a general optimiser's convergence: the
first candidate (the test's own BVLS + enumeration oracle for n ≤ 7; otherwise each
backend's answer in turn) that passes :func:`tests.reference.certify_priority`, the KKT
conditions of both priority stages, which for these convex problems prove optimality.
Fixed thresholds decide, not the library's judge:

* a silent wrong answer: ``optimal`` with ‖Γi − w‖∞ > 1e-6·max(‖w‖∞, 1e-12), a bound
  violated by more than 1e-6·s (s the current scale), or currents more than 1e-6·s from
  the reference under ``optimal``/``wrench_limited``;
* a wrong status: ``solver_failed`` whose currents are the reference answer, or a status
  that contradicts the reference (``optimal`` for an unreachable demand and vice versa);
* any exception.

200 problems in the default run, 2,000 with ``pytest -m slow``.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

import allocator
from allocator import AllocationProblem, Allocator, Limits
from tests.constrained_problems import priority_oracle
from tests.reference import _unit, certify_priority, current_scale

BACKENDS = [b for b in allocator.available_backends() if b != "closed-form"]


def random_problem(seed: int) -> AllocationProblem:
    """A random 3 × n problem whose box binds at the answer in about 80 % of draws."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 11))
    gam = rng.normal(size=(3, n))
    w = rng.normal(size=3) * rng.uniform(0.5, 5.0)
    d = rng.uniform(0.05, 1.0, size=n)
    if rng.random() < 0.2:
        d[rng.integers(n)] = 0.0
    free = allocator.allocate(AllocationProblem(gam, w, d)).currents
    peak = float(np.max(np.abs(free)))
    frac = rng.uniform(0.25, 0.95) if rng.random() < 0.85 else rng.uniform(1.05, 2.0)
    lo = -peak * frac * rng.uniform(0.7, 1.3, size=n)
    hi = peak * frac * rng.uniform(0.7, 1.3, size=n)
    if rng.random() < 0.2:
        hi[rng.integers(n)] = np.inf
    return AllocationProblem(gam, w, d, Limits(lo, hi))


def certified_reference(problem: AllocationProblem, answers: dict[str, np.ndarray]) -> np.ndarray:
    """The first candidate that passes the two-stage KKT certificate."""
    unit, sig = _unit(problem)
    cands: list[np.ndarray] = []
    if problem.shape[1] <= 7:
        cands.append(priority_oracle(unit) * sig)
    cands.extend(a for a in answers.values() if np.all(np.isfinite(a)))
    for c in cands:
        try:
            certify_priority(unit, c / sig)
        except AssertionError:
            continue
        return c
    return priority_oracle(unit) * sig  # the exact enumeration (slow for n = 10, rare)


def check_seed(seed: int, tally: Counter[str]) -> list[str]:
    """Solve one random problem with every backend; return the faults found."""
    prob = random_problem(seed)
    results = {}
    faults: list[str] = []
    for b in BACKENDS:
        try:
            results[b] = Allocator(b).solve(prob)
        except Exception as exc:  # an untyped (or any) exception is a fault
            faults.append(f"seed {seed} {b}: raised {type(exc).__name__}: {exc}")
    ref = certified_reference(prob, {b: r.currents for b, r in results.items()})
    gam, w, lo, hi = prob.effectiveness, prob.wrench, prob.lower, prob.upper
    s = max(current_scale(lo, hi, ref), 1e-300)
    wtol = 1e-6 * max(float(np.max(np.abs(w))), 1e-12)
    reachable = float(np.max(np.abs(gam @ ref - w))) <= wtol
    active = bool(
        np.any(np.isclose(ref, lo, rtol=0, atol=1e-9 * s))
        or np.any(np.isclose(ref, hi, rtol=0, atol=1e-9 * s))
    )
    tally["bound_active"] += active
    tally["problems"] += 1
    for b, res in results.items():
        i = res.currents
        tally[f"{b}:{res.status}"] += 1
        near = bool(np.all(np.isfinite(i))) and float(np.max(np.abs(i - ref))) <= 1e-6 * s
        if res.status == "solver_failed":
            if near:
                faults.append(f"seed {seed} {b}: solver_failed with the reference currents")
            continue
        viol = float(np.max(np.maximum(lo - i, i - hi))) if np.all(np.isfinite(i)) else np.inf
        err = float(np.max(np.abs(gam @ i - w))) if np.all(np.isfinite(i)) else np.inf
        if viol > 1e-6 * s:
            faults.append(f"seed {seed} {b}: {res.status} breaks a bound by {viol:.3g}")
        if res.status == "optimal" and err > wtol:
            faults.append(f"seed {seed} {b}: optimal with wrench error {err:.3g}")
        if not near:
            faults.append(f"seed {seed} {b}: {res.status} {np.max(np.abs(i - ref)):.3g} A off")
        if res.status == "wrench_limited" and reachable:
            faults.append(f"seed {seed} {b}: wrench_limited on a reachable demand")
    return faults


def _run(seeds: range) -> None:
    tally: Counter[str] = Counter()
    faults: list[str] = []
    for seed in seeds:
        faults.extend(check_seed(seed, tally))
    assert not faults, "\n".join(faults[:40])
    # the problem set is what it claims: most problems have a bound active (81.5 % of the
    # 200 CI problems, 82.7 % of the 2,000 slow ones; a chunk of 50 varies about that)
    assert tally["bound_active"] >= 0.6 * tally["problems"], tally


@pytest.mark.parametrize("chunk", range(4))
def test_every_backend_matches_the_certified_reference(chunk: int) -> None:
    _run(range(chunk * 50, chunk * 50 + 50))


@pytest.mark.slow
@pytest.mark.parametrize("chunk", range(40))
def test_every_backend_matches_the_certified_reference_slow(chunk: int) -> None:
    _run(range(10_000 + chunk * 50, 10_000 + chunk * 50 + 50))
