"""Every constrained backend against independent truth.

Parametrised over the registry (``qpsolvers:<solver>`` expanded, plus ``cvxpy`` with
Clarabel and OSQP); backends whose package is missing are skipped. Oracles:
the KKT solution of ``tests/problems.py`` (no limit binds) and the exact active-set
enumeration / BVLS of ``tests/constrained_problems.py`` (limits bind).
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import numpy as np
import pytest

import allocator
from allocator import (
    AllocationProblem,
    Allocator,
    BackendNotFound,
    Limits,
    ProblemError,
    UnsupportedLimit,
    allocate,
)
from allocator.backends import REGISTRY, backend_info
from tests.constrained_problems import constrained_cases, power_oracle, wls_oracle
from tests.problems import reference_problems

TOL = 1e-6  # [A]

CANDIDATES = [
    "daqp",
    "osqp",
    "clarabel",
    "qpsolvers:quadprog",
    "qpsolvers:proxqp",
    "qpsolvers:piqp",
    "qpsolvers:osqp",
    "qpsolvers:clarabel",
    "qpsolvers:highs",
    "qpsolvers:daqp",
    "cvxpy",
    "cvxpy:OSQP",
]
#: iterative solvers whose fallback paths are slow: fewer cases for them
SLOW = {"qpsolvers:highs", "cvxpy:OSQP"}
#: rebuilt-every-call OSQP (no tight re-solve) and quadprog: stage 2 of the priority
#: fallback, whose feasible set can shrink to nearly one point, may end "inaccurate"
FRAGILE_STAGE2 = {"qpsolvers:osqp", "qpsolvers:quadprog"}


def _available(name: str) -> bool:
    info = backend_info(name)
    if not info.installed():
        return False
    base, _, sub = name.partition(":")
    if base == "qpsolvers" and sub:
        import qpsolvers

        return sub in qpsolvers.available_solvers
    if base == "cvxpy" and sub:
        import cvxpy

        return sub.upper() in cvxpy.installed_solvers()
    return True


@pytest.fixture(params=CANDIDATES)
def backend(request: pytest.FixtureRequest) -> str:
    name = str(request.param)
    if not _available(name):
        pytest.skip(f"{name} is not installed")
    return name


UNCONSTRAINED = reference_problems()
CASES = constrained_cases()


def test_import_allocator_imports_no_solver() -> None:
    import subprocess
    import sys

    code = (
        "import sys, allocator; bad = [m for m in ('osqp', 'clarabel', 'daqp', 'qpsolvers', "
        "'cvxpy', 'quadprog', 'piqp', 'proxsuite', 'highspy', 'scs') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_no_limit_binds_equals_closed_form(backend: str) -> None:
    al = Allocator(backend)
    for ref in UNCONSTRAINED:
        res = al.solve(ref.problem)
        assert res.status == "optimal", (ref.name, res.message)
        np.testing.assert_allclose(res.currents, ref.expected, atol=TOL, rtol=0, err_msg=ref.name)
        # loose bounds that do not bind: same answer
        peak = float(np.max(np.abs(ref.expected)))
        p = ref.problem
        boxed = AllocationProblem(
            p.effectiveness, p.wrench, p.weights, Limits(-2 * peak - 1, 2 * peak + 1)
        )
        res = al.solve(boxed)
        assert res.status == "optimal"
        np.testing.assert_allclose(res.currents, ref.expected, atol=TOL, rtol=0, err_msg=ref.name)


def test_binding_limits_priority(backend: str) -> None:
    cases = CASES[:4] if backend in SLOW else CASES
    al = Allocator(backend)
    for case in cases:
        res = al.solve(case.problem)
        want = "wrench_limited" if case.limited else "optimal"
        if res.status == "solver_failed" and case.limited and backend in FRAGILE_STAGE2:
            # the stage-1 currents come back: within the limits, flagged, with a message
            assert "stage 2" in res.message
            assert res.bound_violation <= TOL
            continue
        assert res.status == want, (case.name, res.status, res.message)
        assert res.bound_violation <= TOL, case.name
        np.testing.assert_allclose(res.currents, case.priority, atol=TOL, rtol=0, err_msg=case.name)
        np.testing.assert_allclose(
            res.wrench_error,
            case.problem.effectiveness @ case.priority - case.problem.wrench,
            atol=1e-5,
            err_msg=case.name,
        )
        if case.limited:
            assert res.extras.get("stages") == 3


def test_binding_limits_wls(backend: str) -> None:
    cases = CASES[:3] if backend in SLOW else CASES
    al = Allocator(backend, mode="wls", gamma=1e6)
    for case in cases:
        res = al.solve(case.problem)
        assert res.ok, (case.name, res.message)
        assert res.bound_violation <= TOL
        want = wls_oracle(case.problem, 1e6)
        np.testing.assert_allclose(res.currents, want, atol=TOL, rtol=0, err_msg=case.name)


def test_priority_weights_change_the_tradeoff() -> None:
    pytest.importorskip("daqp")
    case = CASES[1]  # out of reach
    p = case.problem
    heavy = AllocationProblem(
        p.effectiveness, p.wrench, p.weights, p.limits, priority_weights=[1.0, 1e3, 1.0]
    )
    a = allocate(p, backend="daqp")
    b = allocate(heavy, backend="daqp")
    assert abs(b.wrench_error[1]) < abs(a.wrench_error[1])


@pytest.mark.parametrize("name", ["clarabel", "cvxpy"])
def test_power_cone(name: str) -> None:
    if not _available(name):
        pytest.skip(f"{name} is not installed")
    rng = np.random.default_rng(3)
    gam = rng.normal(size=(3, 6))
    w = np.array([1.0, -0.5, 0.8])
    r = rng.uniform(1.0, 4.0, size=6)
    free = gam.T @ np.linalg.solve(gam @ gam.T, w)
    p_free = float(np.sum(r * free**2))
    g_r = gam / r  # least-power currents: eq. 16 with weights 1/R
    p_least = float(w @ np.linalg.solve(g_r @ gam.T, w))
    assert p_least < p_free
    p_max = 0.5 * (p_least + p_free)  # binds, still feasible
    want = power_oracle(gam, w, r, p_max)
    prob = AllocationProblem(gam, w, limits=Limits(resistance=r, max_power=p_max))
    res = allocate(prob, backend=name)
    assert res.status == "optimal", res.message
    assert res.power_violation <= 1e-7
    # optimality by the objective (an interior-point solution on a curved cone is
    # accurate to ~gap in the loss, ~sqrt(gap) in the currents)
    loss_ref = float(np.sum(want**2))
    assert res.loss <= loss_ref * (1 + 1e-9)
    np.testing.assert_allclose(res.currents, want, atol=1e-5, rtol=0)
    # out of reach: the cone limits the wrench
    tight = AllocationProblem(gam, w, limits=Limits(resistance=r, max_power=0.5 * p_least))
    res = allocate(tight, backend=name)
    assert res.status == "wrench_limited", res.message
    assert res.power_violation <= 1e-6


@pytest.mark.parametrize("name", ["daqp", "osqp", "qpsolvers:quadprog"])
def test_power_cone_unsupported(name: str) -> None:
    if not _available(name):
        pytest.skip(f"{name} is not installed")
    prob = AllocationProblem(np.eye(2), [1.0, 1.0], limits=Limits(resistance=1.0, max_power=1.0))
    with pytest.raises(UnsupportedLimit, match="max_power"):
        allocate(prob, backend=name)
    assert issubclass(UnsupportedLimit, allocator.AllocatorError)


def test_missing_solver_raises_with_install_command(monkeypatch: pytest.MonkeyPatch) -> None:
    real = importlib.util.find_spec

    def fake(name: str, *args: object, **kwargs: object) -> object:
        if name == "osqp":
            return None
        return real(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(importlib.util, "find_spec", fake)
    with pytest.raises(BackendNotFound, match=r"pip install 'coilbench\[osqp\]'"):
        Allocator("osqp")
    assert "osqp" not in allocator.available_backends()
    with pytest.raises(BackendNotFound, match="unknown"):
        Allocator("gurobi-ish")


def test_unknown_qpsolvers_solver() -> None:
    pytest.importorskip("qpsolvers")
    with pytest.raises(BackendNotFound, match="pip install"):
        Allocator("qpsolvers:not_a_solver")
    with pytest.raises(BackendNotFound, match="qpsolvers:<solver>"):
        Allocator("qpsolvers")


def test_solver_failure_is_reported() -> None:
    pytest.importorskip("osqp")
    case = CASES[0]
    res = Allocator("osqp", max_iter=3, polishing=False).solve(case.problem)
    assert res.status == "solver_failed"
    assert "maximum iterations" in res.message.lower() or "max" in res.message.lower()
    assert not res.ok


def test_solver_failure_daqp_iteration_limit() -> None:
    pytest.importorskip("daqp")
    res = Allocator("daqp", iter_limit=1).solve(CASES[4].problem)
    assert res.status == "solver_failed"
    assert "DAQP exitflag" in res.message


def test_closed_form_reports_violated_limits() -> None:
    case = CASES[0]
    res = allocate(case.problem)
    assert res.status == "limits_violated"
    assert res.bound_violation > 0.1
    # eq. 16 is returned unchanged, never clipped
    p = case.problem
    loose = AllocationProblem(p.effectiveness, p.wrench, p.weights)
    np.testing.assert_array_equal(res.currents, allocate(loose).currents)


def test_warm_start_cuts_osqp_iterations() -> None:
    pytest.importorskip("osqp")
    act = __import__(
        "plants.maglev.actuator", fromlist=["LinearMaglevActuator"]
    ).LinearMaglevActuator()
    sch = act.scheme(6)
    x0, _ = sch.stroke
    # the paper's sweep sampled at 4 kHz: 0.02 m/s -> 5 µm between samples
    xs = x0 + 1e-3 + 5e-6 * np.arange(200)
    counts = {}
    for warm in (True, False):
        # check_termination=1: iterations counted exactly (not in steps of 25)
        al = Allocator("osqp", warm_starting=warm, check_termination=1)
        total = 0
        for x in xs:
            d = sch.full_weights(x)
            prob = AllocationProblem(
                act.effectiveness(x, 2e-3), [10.0, 10.0, 0.0], d, Limits(-1.0, 1.0)
            )
            res = al.solve(prob)
            assert res.status == "optimal"
            total += int(res.iterations or 0)
        counts[warm] = total
    assert counts[True] < 0.7 * counts[False], counts


def test_solve_arrays_matches_solve(backend: str) -> None:
    al = Allocator(backend)
    for case in CASES[:3]:
        p = case.problem
        a = al.solve(p)
        if a.status == "solver_failed" and backend in FRAGILE_STAGE2:
            continue
        b = al.solve_arrays(
            np.array(p.effectiveness),
            np.array(p.wrench),
            np.array(p.weights),
            np.array(p.lower),
            np.array(p.upper),
            np.array(p.priority_weights),
        )
        assert a.status == b.status
        np.testing.assert_allclose(a.currents, b.currents, atol=TOL, rtol=0)
        assert b.bound_violation <= TOL


def test_solve_arrays_checks_values() -> None:
    pytest.importorskip("daqp")
    al = Allocator("daqp")
    gam = np.array([[1.0, 2.0, 0.5], [0.0, 1.0, -1.0]])
    w = np.array([1.0, 0.5])
    d = np.ones(3)
    lo, hi = np.full(3, -2.0), np.full(3, 2.0)
    assert al.solve_arrays(gam, w, d, lo, hi).status == "optimal"
    bad = gam.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ProblemError, match="effectiveness"):
        al.solve_arrays(bad, w, d, lo, hi)
    with pytest.raises(ProblemError, match="wrench"):
        al.solve_arrays(gam, np.array([np.inf, 0.0]), d, lo, hi)
    with pytest.raises(ProblemError, match="weights"):
        al.solve_arrays(gam, w, np.array([1.0, -0.1, 1.0]), lo, hi)
    with pytest.raises(ProblemError, match="coil 1"):
        al.solve_arrays(gam, w, d, lo, np.array([2.0, -3.0, 2.0]))
    with pytest.raises(ProblemError, match="coil 0 has weight 0"):
        al.solve_arrays(gam, w, np.array([0.0, 1.0, 1.0]), np.array([0.1, -2, -2]), hi)
    with pytest.raises(ProblemError, match="shapes"):
        al.solve_arrays(gam, w, np.ones(4), lo, hi)


def test_unknown_mode_and_keywords() -> None:
    with pytest.raises(ProblemError, match="mode"):
        Allocator("closed-form", mode="lexicographic")
    with pytest.raises(ProblemError, match="gamma"):
        Allocator("closed-form", gamma=-1.0)


def test_registry_capabilities() -> None:
    caps = {name: info.capabilities() for name, info in REGISTRY.items()}
    assert caps["clarabel"].cones and caps["cvxpy"].cones
    assert not caps["daqp"].cones and not caps["osqp"].cones
    assert caps["osqp"].warm_start and not caps["daqp"].warm_start
    assert not caps["closed-form"].bounds and not caps["closed-form"].cones
    assert all(caps[n].updatable for n in ("daqp", "osqp", "clarabel"))
    assert not caps["qpsolvers"].updatable and not caps["cvxpy"].updatable
    assert not caps["qpsolvers"].detects_infeasibility and caps["daqp"].detects_infeasibility
    assert not caps["daqp"].refine_wls and caps["osqp"].refine_wls
    # OSQP too: its own solution polish "succeeds" 0.2-1.9 A from the minimiser on
    # near-singular rows (tests/allocator/test_judge_stage2.py), so its E answers get ours
    assert caps["clarabel"].polish_eq and caps["cvxpy"].polish_eq and caps["osqp"].polish_eq
    # a qpsolvers solver's differences from its class: exact active-set solvers
    exact = REGISTRY["qpsolvers"].capabilities("quadprog")
    assert not exact.refine_wls and not exact.polish_eq
    assert REGISTRY["qpsolvers"].capabilities("osqp") == caps["qpsolvers"]


def test_capabilities_are_the_backend_class_attributes() -> None:
    # declared once, on the class: the registry entry reads them, and a constructed
    # backend has the same values
    from dataclasses import fields

    from allocator.backends import Capabilities

    for name in allocator.available_backends():
        base, _, sub = name.partition(":")
        info = REGISTRY[base]
        caps = info.capabilities(sub or None)
        be = Allocator(name).backend
        for f in fields(Capabilities):
            assert getattr(be, f.name) == getattr(caps, f.name), (name, f.name)


def test_reading_capabilities_imports_no_solver() -> None:
    code = (
        "import sys\n"
        "from allocator.backends import REGISTRY\n"
        "caps = [info.capabilities() for info in REGISTRY.values()]\n"
        "caps.append(REGISTRY['qpsolvers'].capabilities('quadprog'))\n"
        "heavy = [m for m in ('daqp', 'osqp', 'clarabel', 'qpsolvers', 'cvxpy', 'scs', 'piqp', "
        "'highspy', 'proxsuite', 'quadprog') if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


@pytest.mark.parametrize("name", ["daqp", "osqp", "clarabel"])
def test_unknown_solver_setting_is_an_error(name: str) -> None:
    # at construction, before any solve (tests/allocator/test_settings.py covers every backend)
    if not _available(name):
        pytest.skip(f"{name} is not installed")
    with pytest.raises(TypeError, match=rf"backend '{name}': unknown setting\(s\) \['foo'\]"):
        Allocator(name, foo=1)


@pytest.mark.parametrize("name", ["daqp", "osqp", "clarabel"])
def test_exact_zeros_in_gamma_keep_the_persistent_pattern_aligned(name: str) -> None:
    # a persistent solver updates its matrix values in place: an entry of Γ that is
    # exactly 0 on one sample and not on the next must not shift the others
    if not _available(name):
        pytest.skip(f"{name} is not installed")
    from tests.constrained_problems import priority_oracle

    rng = np.random.default_rng(11)
    al = Allocator(name)
    for k in range(12):
        gam = rng.normal(size=(2, 4))
        if k % 2:
            gam[rng.integers(2), rng.integers(4)] = 0.0
        w = rng.normal(size=2)
        d = rng.uniform(0.3, 1.0, size=4)
        prob = AllocationProblem(gam, w, d, Limits(-0.6, 0.6))
        res = al.solve(prob)
        assert res.ok, res.message
        np.testing.assert_allclose(res.currents, priority_oracle(prob), atol=TOL, rtol=0)


def test_exact_zeros_in_gamma_with_the_power_cone() -> None:
    if not _available("clarabel"):
        pytest.skip("clarabel is not installed")
    rng = np.random.default_rng(12)
    al = Allocator("clarabel")
    r = np.array([1.0, 2.0, 3.0, 4.0])
    for k in range(8):
        gam = rng.normal(size=(2, 4))
        if k % 2:
            gam[0, rng.integers(4)] = 0.0
        w = rng.normal(size=2)
        free = np.asarray(np.linalg.pinv(gam) @ w)  # least Σ i²
        gr = gam / r
        least = gr.T @ np.linalg.solve(gr @ gam.T, w)  # least Σ R i²
        p_free, p_least = float(np.sum(r * free**2)), float(np.sum(r * least**2))
        p_max = 0.5 * (p_free + p_least)  # the cone binds, the demand stays reachable
        prob = AllocationProblem(gam, w, None, Limits(resistance=r, max_power=p_max))
        res = al.solve(prob)
        assert res.ok, res.message
        # the cone polish makes the answer exact, not just within the solver tolerance
        np.testing.assert_allclose(res.currents, power_oracle(gam, w, r, p_max), atol=1e-9)


def test_highs_prints_no_banner() -> None:
    # HiGHS writes its banner to fd 1 at the first Highs() of a process: run a fresh one
    if not _available("qpsolvers:highs"):
        pytest.skip("highspy is not installed")
    import subprocess
    import sys

    code = (
        "import numpy as np, allocator\n"
        "al = allocator.Allocator('qpsolvers:highs')\n"
        "p = allocator.AllocationProblem(np.eye(2), [1.0, 1.0], limits=allocator.Limits(-2.0, 2.0))\n"
        "print(al.solve(p).status)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "optimal", out.stdout
