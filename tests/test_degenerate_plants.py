"""Degenerate input to the plants' public entry points (project issue 10).

Every refusal is a typed :class:`allocator.ProblemError` (or a subclass such as
:class:`allocator.OutOfStroke`) whose message names the offending field, never a
``TypeError``, ``AttributeError``, ``ValueError``, ``LinAlgError`` or a numpy warning
(complex values are cast to real with a ``ComplexWarning``: warnings are errors here).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from allocator import AllocatorError, OutOfStroke, ProblemError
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
from plants.maglev.control import Commutator, ControllerSettings
from plants.maglev.params import MaglevParameters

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


def _constrained(**kw: Any) -> Any:
    return ACT.constrained_commutator(5, "daqp", amplifier=AMP, **kw)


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
        "commutator.currents": lambda f, v: ACT.commutator(5).currents(W, **pose(f, v)),
        "commutator.currents(ndarray)": lambda f, v: ACT.commutator(5).currents(
            np.array(W), **pose(f, v)
        ),
        "commutator.window": lambda f, v: ACT.commutator(5).window(**pose(f, v)),
    }
    if HAS_DAQP:
        calls["constrained.step"] = lambda f, v: _constrained().step(W, **pose(f, v))
        calls["constrained.step(general)"] = lambda f, v: ACT.constrained_commutator(
            5, "closed-form"
        ).step(W, **pose(f, v))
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


@pytest.mark.parametrize("entry", sorted(SCALAR_CALLS))
@pytest.mark.parametrize("field", ["px", "pz", "theta"])
@pytest.mark.parametrize("family", sorted(BAD_SCALARS))
def test_bad_pose_scalar(entry: str, field: str, family: str) -> None:
    msg = _refused(lambda: SCALAR_CALLS[entry](field, BAD_SCALARS[family]), field)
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


def test_scalar_helpers_of_other_entry_points() -> None:
    for bad in ("2e-3", None, np.array([2e-3]), 2e-3 + 0j, float("nan")):
        _refused(lambda bad=bad: ACT.torque_arm(bad), "pz")
        _refused(lambda bad=bad: ACT.commutator(5).table(bad), "pz")
        _refused(lambda bad=bad: ACT.commutator(5).table(PZ, theta=bad), "theta")
    _refused(lambda: ACT.commutator(5).table(PZ, samples="8"), "samples")
    _refused(lambda: ACT.commutator(5).table(PZ, samples=8.5), "samples")
    _refused(lambda: ACT.commutator(5).table(PZ, samples=True), "samples")
    _, t8 = ACT.commutator(5).table(PZ, samples=8)
    _, t8f = ACT.commutator(5).table(PZ, samples=8.0)
    np.testing.assert_array_equal(t8, t8f)


# ---- options of commutate / constrained commutators -------------------------------------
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
}


@pytest.mark.parametrize("case", sorted(BAD_OPTION))
def test_bad_option_commutate(case: str) -> None:
    field, value = BAD_OPTION[case]
    kw: dict[str, Any] = {"amplifier": AMP, "previous_currents": np.zeros(N)}
    kw[field] = value
    _refused(lambda: ACT.commutate(W, PX, PZ, **kw), field)


@needs_daqp
@pytest.mark.parametrize("case", sorted(BAD_OPTION))
def test_bad_option_constrained_commutator(case: str) -> None:
    field, value = BAD_OPTION[case]
    kw: dict[str, Any] = {"backend": "daqp", "amplifier": AMP}
    kw[field] = value
    _refused(lambda: ACT.constrained_commutator(5, **kw), field)


@needs_daqp
@pytest.mark.parametrize("case", sorted(BAD_OPTION))
def test_bad_option_commutate_path(case: str) -> None:
    field, value = BAD_OPTION[case]
    kw: dict[str, Any] = {"amplifier": AMP}
    kw[field] = value
    _refused(lambda: ACT.commutate_path(WS, PXS, PZ, **kw), field)


def test_bad_solver_and_unknown_backend() -> None:
    _refused(lambda: ACT.commutate(W, PX, PZ, solver="daqp"), "solver")
    with pytest.raises(AllocatorError, match="nope"):  # BackendNotFound names it
        ACT.commutate(W, PX, PZ, backend="nope")


# ---- vectors: wrench, velocity, currents ----------------------------------------------------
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
        "wrench:commutator.currents": lambda v: ACT.commutator(5).currents(v, PX, PZ),
        "velocity:commutate": lambda v: ACT.commutate(
            W, PX, PZ, amplifier=AMP, previous_currents=np.zeros(N), velocity=v
        ),
    }
    if HAS_DAQP:
        calls["wrench:constrained.step"] = lambda v: _constrained().step(v, PX, PZ)
        calls["velocity:constrained.step"] = lambda v: _constrained().step(W, PX, PZ, velocity=v)
        calls["wrench:constrained.step(general)"] = lambda v: ACT.constrained_commutator(
            5, "closed-form"
        ).step(v, PX, PZ)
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
    }
    if HAS_DAQP:
        calls["initial_currents:constrained_commutator"] = lambda v: _constrained(
            initial_currents=v
        )
        calls["initial_currents:reset"] = lambda v: _constrained().reset(v)
        calls["initial_currents:commutate_path"] = lambda v: ACT.commutate_path(
            WS, PXS, PZ, amplifier=AMP, initial_currents=v
        )
    return calls


CURRENTS_CALLS = _currents_calls()


@pytest.mark.parametrize("entry", sorted(CURRENTS_CALLS))
@pytest.mark.parametrize("family", sorted(BAD_CURRENTS))
def test_bad_currents(entry: str, family: str) -> None:
    _refused(lambda: CURRENTS_CALLS[entry](BAD_CURRENTS[family]), entry.split(":")[0])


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
def _path_calls() -> dict[str, Callable[..., Any]]:
    calls: dict[str, Callable[..., Any]] = {
        "commutate_trajectory": lambda w, x, z, th: ACT.commutate_trajectory(w, x, z, theta=th),
        "commutator.trajectory": lambda w, x, z, th: ACT.commutator(5).trajectory(w, x, z, th),
    }
    if HAS_DAQP:
        calls["commutate_path"] = lambda w, x, z, th: ACT.commutate_path(
            w, x, z, theta=th, amplifier=AMP
        )
        calls["constrained.path"] = lambda w, x, z, th: _constrained().path(w, x, z, th)
        calls["constrained.path(general)"] = lambda w, x, z, th: ACT.constrained_commutator(
            5, "closed-form"
        ).path(w, x, z, th)
    return calls


PATH_CALLS = _path_calls()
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


@needs_daqp
@pytest.mark.parametrize(
    "value",
    [np.zeros((K, 2)), np.zeros(3), np.zeros((K, 3), dtype=complex), np.full((K, 3), np.nan)],
    ids=["(k, 2)", "(3,)", "complex", "nan"],
)
def test_bad_path_velocity(value: Any) -> None:
    _refused(lambda: ACT.commutate_path(WS, PXS, PZ, amplifier=AMP, velocity=value), "velocity")
    _refused(lambda: _constrained().path(WS, PXS, PZ, None, value), "velocity")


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


def test_effectiveness_many_shapes_must_broadcast() -> None:
    _refused(lambda: ACT.effectiveness_many(np.zeros(2), np.full(3, PZ)), "pz")


# ---- n_active ------------------------------------------------------------------------------
N_ACTIVE_CALLS: dict[str, Callable[[Any], Any]] = {
    "scheme": lambda n: ACT.scheme(n),
    "commutator": lambda n: ACT.commutator(n),
    "commutate": lambda n: ACT.commutate(W, PX, PZ, n_active=n),
    "commutate_trajectory": lambda n: ACT.commutate_trajectory(WS, PXS, PZ, n_active=n),
    "Commutator(control)": lambda n: Commutator(ACT, n),
}
if HAS_DAQP:
    N_ACTIVE_CALLS["constrained_commutator"] = lambda n: ACT.constrained_commutator(n, "daqp")
    N_ACTIVE_CALLS["commutate_path"] = lambda n: ACT.commutate_path(
        WS, PXS, PZ, n_active=n, amplifier=AMP
    )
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
    _refused(lambda: N_ACTIVE_CALLS[entry](BAD_N_ACTIVE[family]), "n_active")


def _same(a: Any, b: Any) -> None:
    if isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    elif hasattr(a, "currents") and not callable(a.currents):  # AllocationResult
        assert a.status == b.status
        np.testing.assert_array_equal(a.currents, b.currents)
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
    elif hasattr(a, "n_active"):
        assert a.n_active == b.n_active == 5 and type(a.n_active) is int


@pytest.mark.parametrize("entry", sorted(N_ACTIVE_CALLS))
@pytest.mark.parametrize(
    "value", [5.0, np.float64(5.0), np.int64(5), np.float32(5.0), np.array(5)], ids=repr
)
def test_n_active_integral_float_is_five(entry: str, value: Any) -> None:
    ref = N_ACTIVE_CALLS[entry](5)
    got = N_ACTIVE_CALLS[entry](value)
    _same(got, ref)
    if entry in ("scheme", "commutator"):
        assert got is ref  # cached under the int


def test_n_active_float_before_int_builds_the_int_cache() -> None:
    act = LinearMaglevActuator()
    com = act.commutator(6.0)
    assert com.n_active == 6 and act.commutator(6) is com
    assert act.scheme(6.0) is act.scheme(6)


# ---- constructors --------------------------------------------------------------------------
def test_bad_actuator_construction() -> None:
    _refused(lambda: LinearMaglevActuator(params={}), "params")  # type: ignore[arg-type]
    _refused(lambda: LinearMaglevActuator(coil_offsets=np.zeros(N, dtype=complex)), "coil_offsets")
    _refused(lambda: LinearMaglevActuator(coil_offsets=["0"] * N), "coil_offsets")
    _refused(lambda: Commutator({}, 5), "model")  # type: ignore[arg-type]
    _refused(lambda: Commutator(ACT, 5, np.zeros(3)), "offset_correction")
    _refused(lambda: Commutator(ACT, 5, np.zeros(N, dtype=complex)), "offset_correction")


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
