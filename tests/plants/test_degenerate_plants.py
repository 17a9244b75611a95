"""Degenerate input to the plants' public entry points (project issue 10).

Every refusal is a typed :class:`allocator.ProblemError` (or a subclass such as
:class:`allocator.OutOfStroke`) whose message names the offending field, never a
``TypeError``, ``AttributeError``, ``ValueError``, ``LinAlgError`` or a numpy warning
(complex values are cast to real with a ``ComplexWarning``: warnings are errors here).
The maglev actuator's faces (``act.commutate``, ``act.commutate_trajectory``,
``act.plan``) and the plans they build (``plan.step``, ``plan.run``, ``plan.table``,
``plan.reset``) are covered; a misspelt keyword argument is Python's ``TypeError``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from allocator import AllocatorError, OutOfStroke, Plan, ProblemError
from allocator.limits import Amplifier
from plants.dual_coil.control import (
    ControllerGains,
    check_stable,
    closed_loop_poles,
    plant_polynomials,
)
from plants.dual_coil.params import StageParameters, flexure_stiffness
from plants.dual_coil.sim import simulate as stage_simulate
from plants.dual_coil.stage import DualCoilStage, SampleRateError, UnstableLoop
from plants.maglev import control as maglev_control
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.control import ControllerSettings
from plants.maglev.params import MaglevParameters
from plants.maglev.true import TrueMaglevActuator
from plants.maglev.true_setpoints import move

pytestmark = pytest.mark.filterwarnings("error")

ACT = LinearMaglevActuator()
P = ACT.params
N = ACT.n_coils
PZ = 2e-3
PX = 0.01
W = (10.0, 24.5, 0.0)
K = 4
PXS = np.linspace(0.0, 0.02, K)
WS = np.tile(W, (K, 1))
POSES = np.stack([PXS, np.full(K, PZ), np.zeros(K)], axis=1)
AMP = Amplifier(10.0, 50.0, P.resistance, P.inductance)
STAGE = DualCoilStage()

HAS_DAQP = True
try:
    import daqp  # noqa: F401
except ImportError:  # pragma: no cover - the dev environment has it
    HAS_DAQP = False
needs_daqp = pytest.mark.skipif(not HAS_DAQP, reason="daqp not installed")


def _refused(call: Callable[[], Any], field: str, cls: type[Exception] = ProblemError) -> str:
    """``call()`` raises ``cls`` (a ProblemError) naming ``field``; returns the message."""
    with pytest.raises(cls) as info:
        call()
    assert isinstance(info.value, ProblemError), type(info.value)
    assert isinstance(info.value, AllocatorError)
    msg = str(info.value)
    assert field in msg, msg
    return msg


def _constrained(**kw: Any) -> Plan:
    return ACT.plan(5, "daqp", amplifier=AMP, **kw)


# ---- scalar pose arguments ------------------------------------------------------------
def _scalar_calls() -> dict[str, Callable[[str, Any], Any]]:
    """Entry points taking one pose as scalars: ``call(field, value)``."""

    def pose(field: str, value: Any) -> dict[str, Any]:
        p: dict[str, Any] = {"px": PX, "pz": PZ, "theta": 0.0}
        p[field] = value
        return p

    calls: dict[str, Callable[[str, Any], Any]] = {
        "effectiveness": lambda f, v: ACT.effectiveness(**pose(f, v)),
        "commutate": lambda f, v: (lambda p: ACT.commutate(W, p["px"], p["pz"], theta=p["theta"]))(
            pose(f, v)
        ),
    }
    if HAS_DAQP:
        calls["commutate(daqp)"] = lambda f, v: (
            lambda p: ACT.commutate(
                W, p["px"], p["pz"], theta=p["theta"], backend="daqp", amplifier=AMP
            )
        )(pose(f, v))
    return calls


SCALAR_CALLS = _scalar_calls()
BAD_SCALARS = {
    "nan": float("nan"),
    "inf": float("inf"),
    "-inf": float("-inf"),
    "np.nan": np.float64("nan"),
    "complex": 0.001 + 1e-3j,
    "np.complex": np.complex128(0.001),
    "1-element array": np.array([0.001]),
    "1-element list": [0.001],
    "string": "0.001",
    "None": None,
    "bool": True,
}


NON_FINITE = ("nan", "inf", "-inf", "np.nan")


@pytest.mark.parametrize("entry", sorted(SCALAR_CALLS))
@pytest.mark.parametrize("field", ["px", "pz", "theta"])
@pytest.mark.parametrize("family", sorted(BAD_SCALARS))
def test_bad_pose_scalar(entry: str, field: str, family: str) -> None:
    call = lambda: SCALAR_CALLS[entry](field, BAD_SCALARS[family])  # noqa: E731
    if family in NON_FINITE:
        _refused(call, f"{field}: must be finite")
        return
    msg = _refused(call, field)
    if "array" in family or "list" in family:
        assert "float" in msg, msg  # "pass a float"


@pytest.mark.parametrize("entry", sorted(SCALAR_CALLS))
@pytest.mark.parametrize("px", [0.2, -0.2])
def test_px_outside_the_stroke(entry: str, px: float) -> None:
    if entry == "effectiveness":
        pytest.skip("the model has no stroke")
    _refused(lambda: SCALAR_CALLS[entry]("px", px), "px", OutOfStroke)


@pytest.mark.parametrize("entry", sorted(SCALAR_CALLS))
def test_good_pose_types_are_accepted(entry: str) -> None:
    """numpy scalars and ints are real numbers: the same answer as Python floats."""
    ref = SCALAR_CALLS[entry]("px", PX)
    for value in (np.float64(PX), np.float32(0.0), 0, np.array(PX)):
        got = SCALAR_CALLS[entry]("px", value)
        assert type(got) is type(ref)


# ---- one pose as a vector: plan.step --------------------------------------------------
def _pose_calls() -> dict[str, Callable[[Any], Any]]:
    calls: dict[str, Callable[[Any], Any]] = {"plan.step": lambda v: ACT.plan(5).step(W, v)}
    if HAS_DAQP:
        calls["plan.step(daqp)"] = lambda v: _constrained().step(W, v)
    return calls


POSE_CALLS = _pose_calls()
BAD_POSE_DOMAIN = {
    "pz = 0": ("pz", ProblemError, (PX, 0.0, 0.0)),
    "pz < 0": ("pz", ProblemError, (PX, -1e-3, 0.0)),
    "theta too large": ("theta", ProblemError, (PX, PZ, 0.2)),
    "theta too small": ("theta", ProblemError, (PX, PZ, -0.2)),
    "px beyond the stroke": ("px", OutOfStroke, (0.2, PZ, 0.0)),
    "px before the stroke": ("px", OutOfStroke, (-0.2, PZ, 0.0)),
}


@pytest.mark.parametrize("entry", sorted(POSE_CALLS))
@pytest.mark.parametrize("case", sorted(BAD_POSE_DOMAIN))
def test_pose_outside_the_domain(entry: str, case: str) -> None:
    field, cls, pose = BAD_POSE_DOMAIN[case]
    _refused(lambda: POSE_CALLS[entry](pose), field, cls)
    _refused(lambda: POSE_CALLS[entry](np.array(pose)), field, cls)


@pytest.mark.parametrize("entry", sorted(POSE_CALLS))
def test_good_pose_vectors_are_accepted(entry: str) -> None:
    """Tuples, lists, ints and other real dtypes: the same answer as float64 arrays."""
    ref = POSE_CALLS[entry](np.array([0.0, PZ, 0.0]))
    for value in ((0, PZ, 0), [0.0, PZ, 0.0], np.array([0.0, PZ, 0.0], dtype=np.float32)):
        got = POSE_CALLS[entry](value)
        assert got.status == ref.status
        np.testing.assert_allclose(got.currents, ref.currents, rtol=1e-6, atol=1e-9)


def test_table_refuses_bad_poses() -> None:
    plan = ACT.plan(5)
    # (text that reads as a number is converted, as AllocationProblem does)
    for bad in (None, 2e-3 + 0j, float("nan"), "pz"):
        _refused(lambda bad=bad: plan.table([[PX, bad, 0.0]]), "poses")
        _refused(lambda bad=bad: plan.table([[PX, PZ, bad]]), "poses")
    _refused(lambda: plan.table([[PX, -1e-3, 0.0]]), "pz")
    _refused(lambda: plan.table([[PX, PZ, 0.2], [PX, PZ, 0.0]]), "theta[0]")
    _refused(lambda: plan.table([[0.2, PZ, 0.0]]), "px", OutOfStroke)
    _refused(lambda: plan.table(np.zeros(3)), "poses")  # one pose needs shape (1, 3)
    _refused(lambda: plan.table(np.zeros((0, 3))), "poses")
    np.testing.assert_array_equal(plan.table(POSES), plan.table(POSES.tolist()))
    np.testing.assert_array_equal(plan.table([[0, PZ, 0]]), plan.table([[0.0, PZ, 0.0]]))


def test_scalar_helpers_of_other_entry_points() -> None:
    for bad in ("2e-3", None, np.array([2e-3]), 2e-3 + 0j, float("nan")):
        _refused(lambda bad=bad: ACT.torque_arm(bad), "pz")


# ---- options of commutate and of plans ------------------------------------------------
BAD_OPTION = {
    "amplifier={}": ("amplifier", {}),
    "amplifier=str": ("amplifier", "amp"),
    "backend=None": ("backend", None),
    "backend=3": ("backend", 3),
    "limits={}": ("limits", {}),
    "gamma=None": ("gamma", None),
    "gamma=str": ("gamma", "1e6"),
    "gamma=nan": ("gamma", float("nan")),
    "gamma=complex": ("gamma", 1e6 + 0j),
    "gamma=array": ("gamma", np.array([1e6])),
    "gamma=0": ("gamma", 0.0),
    "mode=None": ("mode", None),
    "dt=str": ("dt", "1e-4"),
    "dt=nan": ("dt", float("nan")),
    "dt=complex": ("dt", 1e-4 + 0j),
    "dt=array": ("dt", np.array([1e-4])),
    "dt=0": ("dt", 0.0),
    "priority_weights=complex": ("priority_weights", [1.0, 1.0, 1j]),
    "priority_weights=shape": ("priority_weights", [1.0, 1.0]),
    "priority_weights=str": ("priority_weights", ["1", "1", "1"]),
    "settings=list": ("settings", [("primal_tol", 1e-10)]),
    "settings=str": ("settings", "primal_tol=1e-10"),
}


def _refused_option(call: Callable[[], Any], field: str) -> None:
    """A bad option is refused naming it: a ProblemError, or for a backend that is not
    a registry name, :class:`allocator.BackendNotFound` (an AllocatorError)."""
    if field == "backend":
        with pytest.raises(AllocatorError, match="backend"):
            call()
        return
    _refused(call, field)


@pytest.mark.parametrize("case", sorted(BAD_OPTION))
def test_bad_option_commutate(case: str) -> None:
    field, value = BAD_OPTION[case]
    kw: dict[str, Any] = {"amplifier": AMP, "previous_currents": np.zeros(N)}
    ACT.commutate(W, PX, PZ, **kw)  # a valid call first: its plan is cached
    kw[field] = value
    _refused_option(lambda: ACT.commutate(W, PX, PZ, **kw), field)


@needs_daqp
@pytest.mark.parametrize("case", sorted(BAD_OPTION))
def test_bad_option_actuator_plan(case: str) -> None:
    field, value = BAD_OPTION[case]
    kw: dict[str, Any] = {"backend": "daqp", "amplifier": AMP}
    kw[field] = value
    _refused_option(lambda: ACT.plan(5, **kw), field)


@needs_daqp
@pytest.mark.parametrize("case", sorted(BAD_OPTION))
def test_bad_option_plan(case: str) -> None:
    field, value = BAD_OPTION[case]
    kw: dict[str, Any] = {"backend": "daqp", "amplifier": AMP, "dt": 1.0 / P.sample_rate}
    kw[field] = value
    _refused_option(lambda: Plan(ACT.model, ACT.scheme(5), **kw), field)


def test_misspelt_and_removed_keywords_and_unknown_backend() -> None:
    with pytest.raises(TypeError, match="n_activ"):
        ACT.commutate(W, PX, PZ, n_activ=6)  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="solver"):
        ACT.commutate(W, PX, PZ, solver="daqp")  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="max_iter"):
        ACT.commutate(W, PX, PZ, backend="osqp", max_iter=5)  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="initial_currents"):
        ACT.plan(5, "daqp", amplifier=AMP, initial_currents=np.zeros(N))  # type: ignore[call-arg]
    with pytest.raises(AllocatorError, match="nope"):  # BackendNotFound names it
        ACT.commutate(W, PX, PZ, backend="nope")
    with pytest.raises(AllocatorError, match="nope"):
        ACT.plan(5, "nope")


@pytest.mark.parametrize("backend", ["closed-form", "daqp", "osqp", "clarabel"])
def test_unknown_settings_key(backend: str) -> None:
    """Settings go to the backend's constructor: an unknown key is a TypeError naming it
    (allocator.Plan's contract), through every face that builds a plan."""
    if backend != "closed-form":
        pytest.importorskip(backend)
    with pytest.raises(TypeError, match="nope"):
        ACT.commutate(W, PX, PZ, backend=backend, settings={"nope": 1})
    with pytest.raises(TypeError, match="nope"):
        ACT.plan(5, backend, settings={"nope": 1})
    with pytest.raises(TypeError, match="nope"):
        Plan(ACT.model, ACT.scheme(5), backend, settings={"nope": 1})


def test_settings_reach_the_solver() -> None:
    pytest.importorskip("osqp")
    amp = Amplifier(1.0, 50.0, P.resistance, P.inductance)
    far = (80.0, 80.0, 0.0)  # out of reach of 1 A: a wrench-limited, iterative solve
    capped = ACT.commutate(far, PX, PZ, backend="osqp", amplifier=amp, settings={"max_iter": 5})
    assert capped.status == "solver_failed" and "max_iter = 5" in capped.message
    # the plan cache keys the settings: the same call without them is a different plan
    free = ACT.commutate(far, PX, PZ, backend="osqp", amplifier=amp)
    assert free.status == "wrench_limited"
    plan = ACT.plan(5, "osqp", amplifier=amp, settings={"max_iter": 5})
    assert plan.step(far, (PX, PZ, 0.0)).status == "solver_failed"


# ---- vectors: wrench, velocity, pose, currents ----------------------------------------------
BAD_VECTORS = {
    "nan": [np.nan, 0.0, 0.0],
    "inf": np.array([0.0, np.inf, 0.0]),
    "complex list": [1.0 + 1j, 0.0, 0.0],
    "complex array": np.array([1.0, 0.0, 0.0], dtype=complex),
    "np.complex entries": [np.complex128(1.0), 0.0, 0.0],
    "strings": ["1", "2", "3"],
    "string": "123",
    "None": None,
    "None entry": [1.0, None, 0.0],
    "shape (2,)": [1.0, 2.0],
    "shape (4,)": np.zeros(4),
    "shape (3, 1)": np.zeros((3, 1)),
    "shape (1, 3)": np.zeros((1, 3)),
    "1-element": np.array([1.0]),
    "scalar": 1.0,
    "booleans": [True, False, True],
}


def _vector_calls() -> dict[str, Callable[[Any], Any]]:
    calls: dict[str, Callable[[Any], Any]] = {
        "wrench:commutate": lambda v: ACT.commutate(v, PX, PZ),
        "wrench:plan.step": lambda v: ACT.plan(5).step(v, (PX, PZ, 0.0)),
        "velocity:commutate": lambda v: ACT.commutate(
            W, PX, PZ, amplifier=AMP, previous_currents=np.zeros(N), velocity=v
        ),
        "velocity:plan.step": lambda v: ACT.plan(5).step(W, (PX, PZ, 0.0), v),
        "pose:plan.step": lambda v: ACT.plan(5).step(W, v),
    }
    if HAS_DAQP:
        calls["wrench:plan.step(daqp)"] = lambda v: _constrained().step(v, (PX, PZ, 0.0))
        calls["velocity:plan.step(daqp)"] = lambda v: _constrained().step(W, (PX, PZ, 0.0), v)
        calls["pose:plan.step(daqp)"] = lambda v: _constrained().step(W, v)
    return calls


VECTOR_CALLS = _vector_calls()


@pytest.mark.parametrize("entry", sorted(VECTOR_CALLS))
@pytest.mark.parametrize("family", sorted(BAD_VECTORS))
def test_bad_vector(entry: str, family: str) -> None:
    field = entry.split(":")[0]
    if field == "velocity" and family == "None":
        pytest.skip("velocity=None means zero")
    _refused(lambda: VECTOR_CALLS[entry](BAD_VECTORS[family]), field)


BAD_CURRENTS = {
    "nan": np.full(N, np.nan),
    "complex": np.zeros(N, dtype=complex),
    "strings": ["0"] * N,
    "short": np.zeros(3),
    "2-D": np.zeros((2, N)),
    "1-element": np.array([0.0]),
    "scalar": 0.0,
}


def _currents_calls() -> dict[str, Callable[[Any], Any]]:
    calls: dict[str, Callable[[Any], Any]] = {
        "previous_currents:commutate": lambda v: ACT.commutate(
            W, PX, PZ, amplifier=AMP, previous_currents=v
        ),
        "currents:plan.reset": lambda v: ACT.plan(5).reset(v),
    }
    if HAS_DAQP:
        calls["currents:plan.reset(daqp)"] = lambda v: _constrained().reset(v)
    return calls


CURRENTS_CALLS = _currents_calls()


@pytest.mark.parametrize("entry", sorted(CURRENTS_CALLS))
@pytest.mark.parametrize("family", sorted(BAD_CURRENTS))
def test_bad_currents(entry: str, family: str) -> None:
    # commutate hands previous_currents to plan.reset, whose check names "currents"
    _refused(lambda: CURRENTS_CALLS[entry](BAD_CURRENTS[family]), "currents")


@pytest.mark.parametrize(
    "value",
    [np.full(N, np.nan), np.zeros(N, dtype=complex), ["0"] * N, None, np.zeros(3), 0.0],
    ids=["nan", "complex", "strings", "None", "short", "scalar"],
)
def test_bad_loss_currents(value: Any) -> None:
    _refused(lambda: ACT.loss_W(value), "currents")


def test_loss_accepts_batches() -> None:
    i = np.ones((2, N))
    np.testing.assert_allclose(ACT.loss_W(i), [N * P.resistance] * 2)


# ---- trajectories and paths ---------------------------------------------------------------
PATH_CALLS: dict[str, Callable[..., Any]] = {
    "commutate_trajectory": lambda w, x, z, th: ACT.commutate_trajectory(w, x, z, theta=th),
}
BAD_PATH = {
    "px nan": ("px", {"x": np.array([0.0, np.nan, 0.0, 0.0])}),
    "px inf": ("px", {"x": np.array([0.0, np.inf, 0.0, 0.0])}),
    "px complex": ("px", {"x": PXS.astype(complex)}),
    "px strings": ("px", {"x": [str(v) for v in PXS]}),
    "px string": ("px", {"x": "0.0"}),
    "px None": ("px", {"x": None}),
    "px scalar": ("px", {"x": 0.0}),
    "px 2-D": ("px", {"x": PXS[:, None]}),
    "px out of stroke": ("px", {"x": np.array([0.0, 0.3, 0.0, 0.0])}),
    "pz nan": ("pz", {"z": np.array([PZ, np.nan, PZ, PZ])}),
    "pz complex": ("pz", {"z": PZ + 0j}),
    "pz string": ("pz", {"z": "2e-3"}),
    "pz None": ("pz", {"z": None}),
    "pz wrong length": ("pz", {"z": np.full(K + 1, PZ)}),
    "pz <= 0": ("pz", {"z": np.array([PZ, 0.0, PZ, PZ])}),
    "theta inf": ("theta", {"th": np.array([0.0, np.inf, 0.0, 0.0])}),
    "theta complex": ("theta", {"th": np.zeros(K, dtype=complex)}),
    "theta string": ("theta", {"th": "0"}),
    "theta wrong length": ("theta", {"th": np.zeros(2)}),
    "theta too large": ("theta", {"th": 0.2}),
    "wrenches nan": ("wrenches", {"w": np.where(np.eye(K, 3) > 0, np.nan, WS)}),
    "wrenches complex": ("wrenches", {"w": WS.astype(complex)}),
    "wrenches strings": ("wrenches", {"w": WS.astype(str)}),
    "wrenches None": ("wrenches", {"w": None}),
    "wrenches (k,)": ("wrenches", {"w": WS[:, 0]}),
    "wrenches (k, 2)": ("wrenches", {"w": WS[:, :2]}),
    "wrenches (k+1, 3)": ("wrenches", {"w": np.tile(W, (K + 1, 1))}),
    "wrenches (3,)": ("wrenches", {"w": np.array(W)}),
}


@pytest.mark.parametrize("entry", sorted(PATH_CALLS))
@pytest.mark.parametrize("case", sorted(BAD_PATH))
def test_bad_path(entry: str, case: str) -> None:
    field, change = BAD_PATH[case]
    args: dict[str, Any] = {"w": WS, "x": PXS, "z": PZ, "th": None}
    args.update(change)
    cls = OutOfStroke if case == "px out of stroke" else ProblemError
    _refused(lambda: PATH_CALLS[entry](args["w"], args["x"], args["z"], args["th"]), field, cls)


def _run_calls() -> dict[str, Callable[..., Any]]:
    calls: dict[str, Callable[..., Any]] = {
        "plan.run": lambda w, p, v: ACT.plan(5).run(w, p, v),
    }
    if HAS_DAQP:
        calls["plan.run(daqp)"] = lambda w, p, v: _constrained().run(w, p, v)
    return calls


RUN_CALLS = _run_calls()


def _with(arr: np.ndarray, index: tuple[int, int], value: Any) -> np.ndarray:
    out = arr.astype(type(value)) if isinstance(value, complex) else arr.copy()
    out[index] = value
    return out


BAD_RUN = {
    "poses nan": ("poses", {"p": _with(POSES, (1, 0), np.nan)}),
    "poses inf": ("poses", {"p": _with(POSES, (2, 2), np.inf)}),
    "poses complex": ("poses", {"p": POSES.astype(complex)}),
    "poses strings": ("poses", {"p": POSES.astype(str)}),
    "poses None": ("poses", {"p": None}),
    "poses (k,)": ("poses", {"p": PXS}),
    "poses (k, 2)": ("poses", {"p": POSES[:, :2]}),
    "poses (k+1, 3)": ("poses", {"p": np.vstack([POSES, POSES[:1]])}),
    "poses (3,)": ("poses", {"p": POSES[0]}),
    "px out of stroke": ("px[1]", {"p": _with(POSES, (1, 0), 0.3)}),
    "pz <= 0": ("pz[1]", {"p": _with(POSES, (1, 1), 0.0)}),
    "theta too large": ("theta[2]", {"p": _with(POSES, (2, 2), 0.2)}),
    "wrenches nan": ("wrenches", {"w": np.where(np.eye(K, 3) > 0, np.nan, WS)}),
    "wrenches complex": ("wrenches", {"w": WS.astype(complex)}),
    "wrenches strings": ("wrenches", {"w": WS.astype(str)}),
    "wrenches None": ("wrenches", {"w": None}),
    "wrenches (k,)": ("wrenches", {"w": WS[:, 0]}),
    "wrenches (k, 2)": ("wrenches", {"w": WS[:, :2]}),
    "wrenches (0, 3)": ("wrenches", {"w": np.zeros((0, 3))}),
    "wrenches (3,)": ("wrenches", {"w": np.array(W)}),
    "velocities (k, 2)": ("velocities", {"v": np.zeros((K, 2))}),
    "velocities (3,)": ("velocities", {"v": np.zeros(3)}),
    "velocities complex": ("velocities", {"v": np.zeros((K, 3), dtype=complex)}),
    "velocities nan": ("velocities", {"v": np.full((K, 3), np.nan)}),
}


@pytest.mark.parametrize("entry", sorted(RUN_CALLS))
@pytest.mark.parametrize("case", sorted(BAD_RUN))
def test_bad_run(entry: str, case: str) -> None:
    field, change = BAD_RUN[case]
    args: dict[str, Any] = {"w": WS, "p": POSES, "v": None}
    args.update(change)
    cls = OutOfStroke if case == "px out of stroke" else ProblemError
    _refused(lambda: RUN_CALLS[entry](args["w"], args["p"], args["v"]), field, cls)


@pytest.mark.parametrize(
    "value",
    [np.array([0.0, np.nan]), np.zeros(2, dtype=complex), ["0", "0"], None],
    ids=["nan", "complex", "strings", "None"],
)
@pytest.mark.parametrize("field", ["px", "pz", "theta"])
def test_bad_effectiveness_many(value: Any, field: str) -> None:
    args: dict[str, Any] = {"px": np.zeros(2), "pz": PZ, "theta": 0.0}
    args[field] = value
    _refused(lambda: ACT.effectiveness_many(**args), field)
    _refused(lambda: ACT.flux_linkage_many(**args), field)
    _refused(lambda: ACT.poses(**args), field)


def test_effectiveness_many_shapes_must_broadcast() -> None:
    _refused(lambda: ACT.effectiveness_many(np.zeros(2), np.full(3, PZ)), "pz")


# ---- n_active ------------------------------------------------------------------------------
N_ACTIVE_CALLS: dict[str, Callable[[Any], Any]] = {
    "scheme": lambda n: ACT.scheme(n),
    "plan": lambda n: ACT.plan(n),
    "commutate": lambda n: ACT.commutate(W, PX, PZ, n_active=n),
    "commutate_trajectory": lambda n: ACT.commutate_trajectory(WS, PXS, PZ, n_active=n),
}
if HAS_DAQP:
    N_ACTIVE_CALLS["plan(daqp)"] = lambda n: ACT.plan(n, "daqp", amplifier=AMP)
    N_ACTIVE_CALLS["plan(daqp).run"] = lambda n: ACT.plan(n, "daqp", amplifier=AMP).run(WS, POSES)
BAD_N_ACTIVE = {
    "5.5": 5.5,
    "'5'": "5",
    "True": True,
    "np.True_": np.True_,
    "4": 4,
    "11": 11,
    "11.0": 11.0,
    "None": None,
    "nan": float("nan"),
    "inf": float("inf"),
    "complex": 5 + 0j,
    "1-element": np.array([5]),
}


@pytest.mark.parametrize("entry", sorted(N_ACTIVE_CALLS))
@pytest.mark.parametrize("family", sorted(BAD_N_ACTIVE))
def test_bad_n_active(entry: str, family: str) -> None:
    N_ACTIVE_CALLS[entry](5)  # a valid call first (commutate caches its plan)
    _refused(lambda: N_ACTIVE_CALLS[entry](BAD_N_ACTIVE[family]), "n_active")


def _same(a: Any, b: Any) -> None:
    if hasattr(a, "currents") and not callable(a.currents):  # AllocationResult, PathResult
        np.testing.assert_array_equal(a.status, b.status)
        np.testing.assert_array_equal(a.currents, b.currents)
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
    elif hasattr(a, "n_active"):  # a scheme or a plan
        assert a.n_active == b.n_active == 5 and type(a.n_active) is int


@pytest.mark.parametrize("entry", sorted(N_ACTIVE_CALLS))
@pytest.mark.parametrize(
    "value", [5.0, np.float64(5.0), np.int64(5), np.float32(5.0), np.array(5)], ids=repr
)
def test_n_active_integral_float_is_five(entry: str, value: Any) -> None:
    ref = N_ACTIVE_CALLS[entry](5)
    got = N_ACTIVE_CALLS[entry](value)
    _same(got, ref)
    if entry == "scheme":
        assert got is ref  # cached under the int
    if entry.startswith("plan") and not entry.endswith("run"):
        assert got.schedule is ref.schedule  # the actuator's cached scheme


def test_n_active_float_before_int_builds_the_int_cache() -> None:
    act = LinearMaglevActuator()
    plan = act.plan(6.0)
    assert plan.n_active == 6 and plan.schedule is act.scheme(6)
    assert act.scheme(6.0) is act.scheme(6)
    np.testing.assert_array_equal(
        act.commutate(W, PX, PZ, n_active=6.0).currents,
        act.commutate(W, PX, PZ, n_active=6).currents,
    )


# ---- constructors --------------------------------------------------------------------------
def test_bad_actuator_construction() -> None:
    _refused(lambda: LinearMaglevActuator(params={}), "params")  # type: ignore[arg-type]
    _refused(lambda: LinearMaglevActuator(coil_offsets=np.zeros(N, dtype=complex)), "coil_offsets")
    _refused(lambda: LinearMaglevActuator(coil_offsets=["0"] * N), "coil_offsets")


def test_bad_plan_correction() -> None:
    ones = np.ones(N)
    _refused(lambda: ACT.plan(5, correction=(ones, np.zeros(3))), "correction.offset")
    _refused(
        lambda: ACT.plan(5, correction=(ones, np.zeros(N, dtype=complex))), "correction.offset"
    )
    _refused(lambda: ACT.plan(5, correction=(np.zeros(N), np.zeros(N))), "correction.gain")
    _refused(lambda: ACT.plan(5, correction=(ones, np.full(N, np.nan))), "correction.offset")
    _refused(lambda: ACT.plan(5, correction=np.zeros(N)), "correction")


def test_bad_closed_loop_model_and_offsets() -> None:
    """The closed loop's model and its amplifier-offset correction (the plan's offset)."""
    plant = TrueMaglevActuator(seed=1)
    sp = move(0.0, 1e-3, v_max=0.1, accel=1.0, jerk_time=0.0, dt=1.0 / P.sample_rate)
    _refused(lambda: maglev_control.simulate(plant, {}, sp, 5), "model")  # type: ignore[arg-type]
    _refused(
        lambda: maglev_control.simulate(plant, ACT, sp, 5, offset_correction=np.zeros(3)),
        "offset_correction",
    )
    _refused(
        lambda: maglev_control.simulate(
            plant, ACT, sp, 5, offset_correction=np.zeros(N, dtype=complex)
        ),
        "offset_correction",
    )


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"mass": None}, "MaglevParameters.mass"),
        ({"mass": "2.5"}, "MaglevParameters.mass"),
        ({"mass": 2.5 + 0j}, "MaglevParameters.mass"),
        ({"mass": np.array([2.5])}, "MaglevParameters.mass"),
        ({"n_coils": 10.5}, "MaglevParameters.n_coils"),
        ({"n_coils": "10"}, "MaglevParameters.n_coils"),
        ({"n_coils": True}, "MaglevParameters.n_coils"),
    ],
)
def test_bad_maglev_parameters(kwargs: dict[str, Any], field: str) -> None:
    _refused(lambda: MaglevParameters(**kwargs), field)


def test_maglev_parameters_normalised() -> None:
    p = MaglevParameters(n_coils=10.0, mass=np.float64(2.5))  # type: ignore[arg-type]
    assert type(p.n_coils) is int and p.n_coils == 10
    assert type(p.mass) is float and p == MaglevParameters()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"bandwidth_hz": None}, "ControllerSettings.bandwidth_hz"),
        ({"bandwidth_hz": "100"}, "ControllerSettings.bandwidth_hz"),
        ({"delay_samples": True}, "ControllerSettings.delay_samples"),
        ({"delay_samples": 0.5}, "ControllerSettings.delay_samples"),
        ({"delay_samples": 2}, "ControllerSettings.delay_samples"),
        ({"delay_compensation": "yes"}, "ControllerSettings.delay_compensation"),
        ({"gravity": None}, "ControllerSettings.gravity"),
        ({"gravity": float("nan")}, "ControllerSettings.gravity"),
    ],
)
def test_bad_controller_settings(kwargs: dict[str, Any], field: str) -> None:
    _refused(lambda: ControllerSettings(**kwargs), field)


def test_closed_loop_simulate_types() -> None:
    _refused(lambda: maglev_control.simulate({}, ACT, None, 5), "plant")  # type: ignore[arg-type]


# ---- the dual-coil stage -------------------------------------------------------------------
REF = np.zeros(20)
BAD_SIM = {
    "reference nan": ("reference", {"reference": np.array([0.0, np.nan])}),
    "reference complex": ("reference", {"reference": np.zeros(3, dtype=complex)}),
    "reference strings": ("reference", {"reference": ["0", "0"]}),
    "reference None": ("reference", {"reference": None}),
    "reference 2-D": ("reference", {"reference": np.zeros((2, 2))}),
    "reference empty": ("reference", {"reference": np.zeros(0)}),
    "reference scalar": ("reference", {"reference": 0.0}),
    "stage {}": ("stage", {"stage": {}}),
    "mode None": ("mode", {"mode": None}),
    "mode 3": ("mode", {"mode": 3}),
    "mode unknown": ("mode", {"mode": "fast"}),
    "gains {}": ("gains", {"gains": {}}),
    "seed 1.5": ("seed", {"seed": 1.5}),
    "seed '1'": ("seed", {"seed": "1"}),
    "seed None": ("seed", {"seed": None}),
    "seed -1": ("seed", {"seed": -1}),
    "substeps 0": ("substeps", {"substeps": 0}),
    "substeps 1.5": ("substeps", {"substeps": 1.5}),
    "substeps '5'": ("substeps", {"substeps": "5"}),
    "substeps None": ("substeps", {"substeps": None}),
    "micro_limit str": ("micro_limit", {"mode": "allocation", "micro_limit": "1"}),
    "micro_limit complex": ("micro_limit", {"mode": "allocation", "micro_limit": 1 + 0j}),
    "micro_limit nan": ("micro_limit", {"mode": "allocation", "micro_limit": float("nan")}),
    "micro_limit array": ("micro_limit", {"mode": "allocation", "micro_limit": np.array([1.0])}),
    "backend 3": ("backend", {"mode": "allocation", "backend": 3}),
    "force_compensation str": ("force_compensation", {"force_compensation": "yes"}),
    "check_gains None": ("check_gains", {"check_gains": None}),
    "force_input missing": ("force_input", {"mode": "open_loop"}),
    "force_input complex": (
        "force_input",
        {"mode": "open_loop", "force_input": np.zeros(20, dtype=complex)},
    ),
    "force_input nan": ("force_input", {"mode": "open_loop", "force_input": np.full(20, np.nan)}),
    "force_input shape": ("force_input", {"mode": "open_loop", "force_input": np.zeros(3)}),
    "open_loop_coil None": (
        "open_loop_coil",
        {"mode": "open_loop", "force_input": np.zeros(20), "open_loop_coil": None},
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_SIM))
def test_bad_stage_simulation(case: str) -> None:
    field, change = BAD_SIM[case]
    kw: dict[str, Any] = {"stage": STAGE, "reference": REF, "mode": "macro"}
    kw.update(change)
    _refused(lambda: stage_simulate(kw.pop("stage"), kw.pop("reference"), **kw), field)


def test_stage_simulation_integral_counts() -> None:
    a = stage_simulate(STAGE, REF, mode="macro", seed=3, substeps=5)
    b = stage_simulate(STAGE, REF, mode="macro", seed=3.0, substeps=5.0)
    np.testing.assert_array_equal(a.position, b.position)


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda: STAGE.k_model("nano", 0.0, 1.0), "coil"),
        (lambda: STAGE.k_model(None, 0.0, 1.0), "coil"),
        (lambda: STAGE.k_model("macro", None, 1.0), "x"),
        (lambda: STAGE.k_model("macro", "0", 1.0), "x"),
        (lambda: STAGE.k_model("macro", np.array([0.0]), 1.0), "x"),
        (lambda: STAGE.k_model("macro", 0.0 + 0j, 1.0), "x"),
        (lambda: STAGE.k_model("macro", float("nan"), 1.0), "x"),
        (lambda: STAGE.k_model("macro", 0.0, None), "current"),
        (lambda: STAGE.k_model("macro", 0.0, np.ones(2)), "current"),
        (lambda: STAGE.k_true("nano", 0.0, 1.0), "coil"),
        (lambda: STAGE.k_true("macro", float("inf"), 1.0), "x"),
        (lambda: STAGE.mismatch("nano"), "coil"),
        (lambda: STAGE.k_curve("macro", np.zeros(2, dtype=complex), True), "x"),
        (lambda: STAGE.k_curve("macro", ["0"], True), "x"),
        (lambda: STAGE.k_curve("macro", np.zeros(2), "push"), "push"),
        (lambda: STAGE.dac(None), "volts"),
        (lambda: STAGE.dac(float("nan")), "volts"),
        (lambda: STAGE.dac("1"), "volts"),
        (lambda: STAGE.encoder(float("nan")), "x"),
        (lambda: STAGE.encoder(np.array([1e-6])), "x"),
        (lambda: STAGE.check_reference(np.zeros(2, dtype=complex)), "reference"),
        (lambda: STAGE.check_sample_rate("1000"), "sample_rate"),
        (lambda: STAGE.check_sample_rate(float("nan")), "sample_rate"),
        (lambda: STAGE.drive("nano"), "coil"),
        (lambda: DualCoilStage(seed=1.5), "seed"),
        (lambda: DualCoilStage(seed="0"), "seed"),
        (lambda: DualCoilStage(params={}), "params"),
        (lambda: StageParameters(mass=None), "StageParameters.mass"),
        (lambda: StageParameters(mass="0.09"), "StageParameters.mass"),
        (lambda: StageParameters(mass=0.09 + 0j), "StageParameters.mass"),
        (lambda: StageParameters(dac_bits="16"), "StageParameters.dac_bits"),
        (lambda: StageParameters(dac_bits=True), "StageParameters.dac_bits"),
        (lambda: flexure_stiffness(young=None), "flexure_stiffness.young"),
        (lambda: flexure_stiffness(count=1.5), "flexure_stiffness.count"),
        (lambda: flexure_stiffness(count="3"), "flexure_stiffness.count"),
        (lambda: ControllerGains(kp=None), "ControllerGains.kp"),
        (lambda: ControllerGains(kp="15"), "ControllerGains.kp"),
        (lambda: ControllerGains(kp=15 + 0j), "ControllerGains.kp"),
        (lambda: closed_loop_poles(STAGE, ControllerGains(), None), "mode"),
        (lambda: closed_loop_poles(STAGE, {}, "macro"), "gains"),
        (lambda: closed_loop_poles({}, ControllerGains(), "macro"), "stage"),
        (lambda: check_stable(STAGE, None, "macro"), "gains"),
        (lambda: plant_polynomials(None), "stage"),
    ],
)
def test_bad_stage_inputs(call: Callable[[], Any], field: str) -> None:
    _refused(call, field)


def test_stage_errors_are_problem_errors() -> None:
    assert issubclass(SampleRateError, ProblemError) and issubclass(UnstableLoop, ProblemError)
    assert issubclass(SampleRateError, ValueError) and issubclass(UnstableLoop, ValueError)
    assert StageParameters(dac_bits=16.0).dac_bits == 16  # type: ignore[arg-type]
    assert DualCoilStage(seed=np.int64(3)).mismatch("macro") == DualCoilStage(seed=3).mismatch(
        "macro"
    )
    assert flexure_stiffness(count=3.0) == flexure_stiffness(count=3)
