"""The recipe backend of docs/developing.md (tests/recipe_backend.py) on the shared problems.

Registered under a test-only name; every check is the one the real backends pass:
the shared reference problems against their exact answers, the constrained cases
against their certified priority answers, a plan over the maglev model against DAQP's
exact active set, and an unknown setting refused.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

import allocator
from allocator import AllocationProblem, allocate
from allocator.backends import REGISTRY, BackendInfo
from tests.constrained_problems import constrained_cases
from tests.problems import reference_problems

TOL = 1e-6  # [A], the documented tolerance of tolerance-based backends


@pytest.fixture(autouse=True)
def registered() -> Iterator[None]:
    pytest.importorskip("scipy")
    REGISTRY["recipe-slsqp"] = BackendInfo(
        "recipe-slsqp", "tests.recipe_backend", "SlsqpBackend", ("scipy",), None
    )
    try:
        yield
    finally:
        del REGISTRY["recipe-slsqp"]


def test_the_registry_reads_its_capabilities_from_the_class() -> None:
    caps = REGISTRY["recipe-slsqp"].capabilities()
    assert caps.bounds and not caps.cones and caps.polish_eq
    assert "recipe-slsqp" in allocator.available_backends()


def test_reference_problems() -> None:
    for ref in reference_problems():
        res = allocate(ref.problem, backend="recipe-slsqp")
        assert res.status == "optimal", (ref.name, res.message)
        np.testing.assert_allclose(res.currents, ref.expected, atol=TOL, rtol=0, err_msg=ref.name)


def test_constrained_cases_match_their_certified_priority_answers() -> None:
    for case in constrained_cases():
        res = allocate(case.problem, backend="recipe-slsqp")
        assert res.ok, (case.name, res.message)
        np.testing.assert_allclose(res.currents, case.priority, atol=TOL, rtol=0, err_msg=case.name)


def test_a_plan_over_the_maglev_model_equals_daqp() -> None:
    if "daqp" not in allocator.available_backends():
        pytest.skip("daqp is not installed")
    from plants import LinearMaglevActuator

    act = LinearMaglevActuator()
    box = allocator.Limits(-1.0, 1.0)
    ours = act.plan(6, "recipe-slsqp", limits=box)
    exact = act.plan(6, "daqp", limits=box)
    lo, hi = act.scheme(6).stroke
    for px in np.linspace(lo, hi, 15):
        pose = np.array([px, 2e-3, 0.0])
        a, b = ours.step([10.0, 10.0, 0.0], pose), exact.step([10.0, 10.0, 0.0], pose)
        assert a.status == b.status
        np.testing.assert_allclose(a.currents, b.currents, atol=TOL, rtol=0)


def test_an_unknown_setting_is_a_type_error() -> None:
    with pytest.raises(TypeError, match=r"recipe-slsqp.*ftoll"):
        allocator.Allocator("recipe-slsqp", ftoll=1e-9)
    p = AllocationProblem(np.ones((1, 2)), [1.0])
    assert allocate(p, backend="recipe-slsqp", maxiter=50).status == "optimal"
