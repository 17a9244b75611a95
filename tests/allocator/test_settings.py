"""Solver settings: every backend declares the names it accepts (issue: settings).

An unknown keyword is a ``TypeError`` at construction, for every installed backend and
through every entry point that builds one (:func:`allocator.allocate`,
:class:`allocator.Allocator`, :class:`allocator.Plan`), worded the same way: the
backend's name, the unknown names, the accepted ones. A valid setting is accepted and
passed on: a tiny iteration or time limit (``TINY_LIMITS`` of
``tests/allocator/test_solver_limits.py``) makes an allocation that needs that solve end
``"solver_failed"`` with the limit named in the message.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest

import allocator
from allocator import AllocationProblem, Allocator, Limits, Plan
from allocator.backends import _settings
from allocator.backends._settings import accepted_settings, check_settings
from tests.allocator.test_solver_limits import TINY_LIMITS

G = [[1.0, 0.5, 0.2, 0.1], [0.0, 1.0, 0.3, -0.2], [0.3, 0.0, 1.0, 0.4]]
W = [1.0, 1.0, 0.5]
BOX = 2.0


def _cvxpy_solvers() -> list[str]:
    try:
        import cvxpy as cp
    except ImportError:
        return []
    wanted = ("OSQP", "SCS", "PIQP", "PROXQP", "HIGHS", "DAQP")
    return [f"cvxpy:{s}" for s in wanted if s in cp.installed_solvers()]


#: every installed backend, and cvxpy with each installed solver it has a table for
BACKENDS = allocator.available_backends() + _cvxpy_solvers()

#: a valid setting per backend and how it shows: a limit named in the message, or (for
#: a solver that does not report its limit) the status alone; None: not observable
_OBSERVED: dict[str, tuple[dict[str, Any], str | None]] = {
    name: (settings, key) for name, settings, key in reversed(TINY_LIMITS)
}
_OBSERVED.update(
    {
        "daqp": ({"iter_limit": 1}, "iteration limit"),
        "qpsolvers:daqp": ({"iter_limit": 1}, ""),  # qpsolvers: "no solution found"
        "qpsolvers:quadprog": ({"verbose": False}, None),  # quadprog has no settings
    }
)


def _unknown(name: str, *keys: str) -> str:
    return rf"^backend '{re.escape(name)}': unknown setting\(s\) {re.escape(repr(list(keys)))}"


class _FixedModel:
    """Γ = G for every pose: 4 coils, 3 DOF, a 1-D pose."""

    n_coils, n_dof, pose_size = 4, 3, 1

    def effectiveness(self, poses: np.ndarray, coils: np.ndarray) -> np.ndarray:
        g = np.asarray(G)
        return np.stack([g[:, c] for c in coils])


class _AllCoils:
    """Every coil active with weight 1, on a stroke of [-1, 1]."""

    n_active = 4
    stroke = ((-1.0, 1.0),)

    def contains(self, poses: np.ndarray) -> np.ndarray:
        return np.ones(poses.shape[0], dtype=bool)

    def active(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = poses.shape[0]
        return np.tile(np.arange(4), (k, 1)), np.ones((k, 4))


def _plan(name: str, settings: dict[str, Any]) -> Plan:
    return Plan(_FixedModel(), _AllCoils(), name, limits=Limits(-BOX, BOX), settings=settings)


# ---- an unknown setting: TypeError at construction, through every entry point ---------


@pytest.mark.parametrize("name", BACKENDS)
def test_allocate_rejects_an_unknown_setting(name: str) -> None:
    prob = AllocationProblem(G, W, limits=Limits(-BOX, BOX))
    with pytest.raises(TypeError, match=_unknown(name, "bogus_setting")):
        allocator.allocate(prob, backend=name, bogus_setting=1)


@pytest.mark.parametrize("name", BACKENDS)
def test_allocator_rejects_an_unknown_setting(name: str) -> None:
    with pytest.raises(TypeError, match=_unknown(name, "bogus_setting")) as err:
        Allocator(name, bogus_setting=1)
    assert isinstance(err.value, allocator.AllocatorError)
    # the accepted names are listed, each of them
    message = str(err.value)
    accepted = accepted_settings(name)
    if accepted:
        assert "; accepted" in message
        for key in accepted:
            assert repr(key) in message, key
    else:
        assert message.endswith("; accepted: none")


@pytest.mark.parametrize("name", BACKENDS)
def test_plan_rejects_an_unknown_setting(name: str) -> None:
    with pytest.raises(TypeError, match=_unknown(name, "bogus_setting", "other")):
        _plan(name, {"other": 2, "bogus_setting": 1})


def test_the_message_suggests_a_close_name_and_wraps_long_lists() -> None:
    with pytest.raises(TypeError, match=r"did you mean 'iter_limit' for 'iter_limt'\?") as err:
        Allocator("daqp", iter_limt=1)
    lines = str(err.value).splitlines()
    assert len(lines) > 1 and all(len(ln) <= 100 for ln in lines[1:])
    with pytest.raises(TypeError, match=r"accepted: none$"):
        Allocator("closed-form", max_iter=1)


# ---- a valid setting: accepted and passed on ------------------------------------------


@pytest.mark.parametrize("name", BACKENDS)
def test_a_valid_setting_is_accepted_and_takes_effect(name: str) -> None:
    if name == "closed-form":
        assert accepted_settings(name) == frozenset()
        assert Allocator(name).solve(AllocationProblem(G, W)).status == "optimal"
        return
    settings, shown = _OBSERVED[name]
    # the allocator passes it on unchanged (over the backend's defaults) ...
    for be in (Allocator(name, **settings).backend, _plan(name, settings).allocator.backend):
        for key, value in settings.items():
            assert be.settings[key] == value  # type: ignore[attr-defined]
    if shown is None:
        return
    # ... and the solver uses it: a demand the box cannot meet, whose stage 1 runs out
    prob = AllocationProblem(G, [10.0, 10.0, 5.0], limits=Limits(-BOX, BOX))
    res = allocator.allocate(prob, backend=name, **settings)
    assert res.status == "solver_failed", (res.status, res.message)
    assert shown in res.message, res.message
    out = _plan(name, settings).step([10.0, 10.0, 5.0], [0.0])
    assert out.status == "solver_failed", (out.status, out.message)
    assert shown in out.message, out.message


@pytest.mark.parametrize("name", BACKENDS)
def test_the_defaults_are_accepted_settings(name: str) -> None:
    be: Any = Allocator(name).backend
    assert set(getattr(be, "settings", {})) <= accepted_settings(name)


def test_an_advanced_highs_option_no_list_shows_is_accepted() -> None:
    qpsolvers = pytest.importorskip("qpsolvers")
    if "highs" not in qpsolvers.available_solvers:
        pytest.skip("highspy is not installed")
    assert "presolve_rule_off" not in accepted_settings("qpsolvers:highs")
    be: Any = Allocator("qpsolvers:highs", presolve_rule_off=0).backend
    assert be.settings["presolve_rule_off"] == 0


def test_a_wrong_value_of_a_known_osqp_setting_stays_a_solver_error() -> None:
    pytest.importorskip("osqp")
    with pytest.raises(allocator.SolverError, match="osqp: setup failed"):
        Allocator("osqp", eps_abs=-1.0)


# ---- solvers that list no settings: the probe -----------------------------------------


def test_qpsolvers_probe_for_a_solver_that_lists_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    qpsolvers = pytest.importorskip("qpsolvers")
    if "quadprog" not in qpsolvers.available_solvers:
        pytest.skip("quadprog is not installed")
    # pretend quadprog lists no settings: a 1-variable QP decides, and quadprog's own
    # "unexpected keyword" becomes the uniform TypeError
    probe = _settings._qpsolvers_probe("quadprog")
    monkeypatch.setattr(
        _settings,
        "_qpsolvers_spec",
        lambda solver, settings: _settings._Spec(_settings.QPSOLVERS_OWN, probe=probe),
    )
    with pytest.raises(TypeError, match=_unknown("qpsolvers:quadprog", "bogus")) as err:
        Allocator("qpsolvers:quadprog", bogus=1)
    assert "rejected these on a 1-variable problem" in str(err.value)
    # a keyword quadprog takes passes the probe (here: solve_qp's ``factorized``)
    check_settings("qpsolvers:quadprog", {"factorized": False})


def test_cvxpy_probe_for_a_solver_that_lists_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    cp = pytest.importorskip("cvxpy")
    if "CLARABEL" not in cp.installed_solvers():
        pytest.skip("cvxpy has no Clarabel")
    probe = _settings._cvxpy_probe("CLARABEL")
    monkeypatch.setattr(
        _settings, "_cvxpy_spec", lambda solver: _settings._Spec(frozenset(), probe=probe)
    )
    with pytest.raises(TypeError, match=_unknown("cvxpy", "bogus")):
        Allocator("cvxpy", bogus=1)
    check_settings("cvxpy", {"max_iter": 50})


def test_a_backend_outside_the_table_passes_its_names() -> None:
    # a new backend's class declares the names it accepts
    check_settings("my-backend", {"tol": 1.0}, accepted=frozenset({"tol", "max_iter"}))
    with pytest.raises(TypeError, match=_unknown("my-backend", "tl")):
        check_settings("my-backend", {"tl": 1.0}, accepted=frozenset({"tol", "max_iter"}))
    # without them, the class registered under the name is asked: none is
    with pytest.raises(allocator.BackendNotFound, match="'my-backend' is unknown"):
        check_settings("my-backend", {"tol": 1.0})
