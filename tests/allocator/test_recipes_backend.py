"""docs/developing.md's "Add a backend", run as the page writes it: scipy's SLSQP from its own package.

Importing the recipe's package registers ``"slsqp"`` (:func:`allocator.register_backend`);
every check is one the built-in backends pass: the shared reference problems against their
exact answers, the constrained cases against their certified priority answers, a plan over
the maglev model against DAQP's exact active set, an unknown setting refused, and the
backend listed and run by ``coilbench solvers`` (its backend list and runner).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator

import numpy as np
import pytest

import allocator
from allocator import AllocationProblem, allocate
from allocator.backends import REGISTRY
from tests.constrained_problems import constrained_cases
from tests.problems import reference_problems
from tests.recipes_md import installed

TOL = 1e-6  # [A], the documented tolerance of tolerance-based backends


@pytest.fixture(scope="module", autouse=True)
def registered(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    pytest.importorskip("scipy")
    with installed(tmp_path_factory.mktemp("recipes")):
        assert "slsqp" not in REGISTRY
        importlib.import_module("slsqp_backend")
        yield
    assert "slsqp" not in REGISTRY


def test_importing_the_package_registers_it_with_its_declarations() -> None:
    assert "slsqp" in allocator.available_backends()
    info = REGISTRY["slsqp"]
    assert info.backend_class().__module__ == "slsqp_backend"
    caps = info.capabilities()
    assert caps.bounds and not caps.cones and caps.polish_eq and not caps.detects_infeasibility
    assert caps.objectives == ("loss", "thermal")
    assert allocator.Allocator("slsqp").backend_name == "slsqp"


def test_the_registry_refuses_what_is_no_backend_or_taken() -> None:
    cls = REGISTRY["slsqp"].backend_class()
    with pytest.raises(allocator.ProblemError, match="already a built-in backend"):
        allocator.register_backend("daqp", cls)
    with pytest.raises(allocator.ProblemError, match=r"without ':'"):
        allocator.register_backend("slsqp:x", cls)
    with pytest.raises(allocator.ProblemError, match=r"lacks \['bounds'.*'solve'\]"):
        allocator.register_backend("nothing", type("Nothing", (), {}))  # type: ignore[arg-type]
    with pytest.raises(allocator.ProblemError, match="name is 'slsqp'"):
        allocator.register_backend("other", cls)
    assert "nothing" not in REGISTRY and "other" not in REGISTRY


def test_a_missing_solver_package_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    cls = REGISTRY["slsqp"].backend_class()
    allocator.register_backend("slsqp", cls, packages=("no_such_solver_pkg",), install="pip x")
    try:
        assert "slsqp" not in allocator.available_backends()
        with pytest.raises(allocator.BackendNotFound, match=r"no_such_solver_pkg.*pip x"):
            allocator.Allocator("slsqp")
    finally:
        allocator.register_backend("slsqp", cls, packages=("scipy",), replace=True)


def test_an_installed_package_offers_it_by_entry_point(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.metadata
    import sys

    from allocator import backends

    # a fresh process: the package not imported, its entry point installed
    monkeypatch.delitem(REGISTRY, "slsqp")
    monkeypatch.delitem(sys.modules, "slsqp_backend")
    monkeypatch.setattr(backends, "_plugins_loaded", False)
    eps = [
        importlib.metadata.EntryPoint("slsqp", "slsqp_backend", backends.ENTRY_POINTS),
        importlib.metadata.EntryPoint("broken", "no_such_module_26", backends.ENTRY_POINTS),
    ]
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: eps)
    with pytest.warns(RuntimeWarning, match=r"'broken' \(no_such_module_26\) failed to import"):
        names = allocator.available_backends()
    assert "slsqp" in names and "slsqp_backend" in sys.modules
    assert allocator.Allocator("slsqp").backend_name == "slsqp"


def test_reference_problems() -> None:
    for ref in reference_problems():
        res = allocate(ref.problem, backend="slsqp")
        assert res.status == "optimal", (ref.name, res.message)
        np.testing.assert_allclose(res.currents, ref.expected, atol=TOL, rtol=0, err_msg=ref.name)


def test_constrained_cases_match_their_certified_priority_answers() -> None:
    for case in constrained_cases():
        res = allocate(case.problem, backend="slsqp")
        assert res.ok, (case.name, res.message)
        np.testing.assert_allclose(res.currents, case.priority, atol=TOL, rtol=0, err_msg=case.name)


def test_a_plan_over_the_maglev_model_equals_daqp() -> None:
    if "daqp" not in allocator.available_backends():
        pytest.skip("daqp is not installed")
    from plants import LinearMaglevActuator

    act = LinearMaglevActuator()
    box = allocator.Limits(-1.0, 1.0)
    ours = act.plan(6, "slsqp", limits=box)
    exact = act.plan(6, "daqp", limits=box)
    lo, hi = act.scheme(6).stroke
    for px in np.linspace(lo, hi, 15):
        pose = np.array([px, 2e-3, 0.0])
        a, b = ours.step([10.0, 10.0, 0.0], pose), exact.step([10.0, 10.0, 0.0], pose)
        assert a.status == b.status
        np.testing.assert_allclose(a.currents, b.currents, atol=TOL, rtol=0)


def test_an_unknown_setting_is_a_type_error() -> None:
    with pytest.raises(TypeError, match=r"'slsqp'.*ftoll.*did you mean 'ftol'"):
        allocator.Allocator("slsqp", ftoll=1e-9)
    p = AllocationProblem(np.ones((1, 2)), [1.0])
    assert allocate(p, backend="slsqp", maxiter=50).status == "optimal"
    from allocator.backends._settings import accepted_settings

    assert accepted_settings("slsqp") == frozenset({"ftol", "maxiter"})


def test_coilbench_solvers_lists_and_runs_it() -> None:
    pytest.importorskip("cvxpy")  # the scenarios' references
    from benchmarks.solvers import scenarios
    from benchmarks.solvers.metrics import run_backend

    solvers = importlib.import_module("benchmarks.solvers.run")  # the package re-exports run()
    assert "slsqp" in solvers.backends()
    scen = {s.name: s for s in scenarios.maglev_scenarios(12, True)}
    for name in ("sweep", "peak_limit_short"):
        row = run_backend("slsqp", scen[name], None)
        assert row["success_rate"] == 1.0, (name, row)
        assert row["max_deviation_from_reference"] <= TOL, (name, row)
