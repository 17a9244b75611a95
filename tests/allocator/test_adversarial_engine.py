"""Adversarial input to the engine: foreign models, schedules and kernels, the correction,
and poses outside a model's domain (issue 20, items 2 and 3).

Every case must give a typed error (``ProblemError`` naming the member, or the foreign
member's own exception, unchanged) or an honest answer, checked here against a direct
:func:`allocator.allocate` of the same Γ and weights with fixed thresholds (1e-9 of the
current scale). A misbehaving member is never trusted, swallowed into a fallback, or
turned into a status.

A toy 3-DOF actuator (8 coils, pose = (x,)) runs through both of the plan's forms: the
vectorised members (``effectiveness``, ``contains``, ``active``) and the one-pose forms
(``effectiveness_at``, ``contains_at``, ``active_at``, with the float path of an
unbounded closed-form 3-DOF sample).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import allocator
from allocator import AllocationProblem, Limits, OutOfDomain, OutOfStroke, Plan, ProblemError
from allocator.limits import Amplifier
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.harmonic import HarmonicModel
from plants.maglev.model import GAMMA_FLOOR, MaglevModel
from plants.maglev.params import MaglevParameters
from plants.maglev.tabulated import TabulatedModel
from tests import REPO_ROOT

N, M, A = 8, 3, 5
W = np.array([1.5, -0.7, 0.4])
X = 1.3  # a pose inside the toy's stroke [0, 4]
POSES = np.linspace(0.1, 3.9, 9)[:, None]
WS = np.tile(W, (POSES.shape[0], 1)) * np.linspace(0.5, 1.5, POSES.shape[0])[:, None]


class Toy:
    """Γ(x) = A + 0.3 B sin x: 3 × 8, smooth, every 3 columns independent."""

    n_coils, n_dof, pose_size = N, M, 1

    def __init__(self, seed: int = 3) -> None:
        rng = np.random.default_rng(seed)
        self.a = rng.normal(size=(M, N)) + 2.0 * np.tile(np.eye(M), (1, 3))[:, :N]
        self.b = rng.normal(size=(M, N))

    def full(self, x: float) -> np.ndarray:
        return self.a + 0.3 * self.b * math.sin(x)

    def effectiveness(self, poses: np.ndarray, coils: np.ndarray) -> np.ndarray:
        g = self.a[None] + 0.3 * self.b[None] * np.sin(poses[:, :1, None])
        idx = np.broadcast_to(coils[:, None, :], (coils.shape[0], M, coils.shape[1]))
        return np.take_along_axis(g, idx, axis=2)


class ToyAt(Toy):
    """The toy with its one-pose form (Python floats)."""

    def effectiveness_at(self, pose: tuple[float, ...], coils: tuple[int, ...]) -> list[Any]:
        g = self.full(pose[0])
        return [tuple(float(v) for v in g[:, k]) for k in coils]


class Window:
    """Coils r..r+4, r = floor(x) in 0..3, raised-cosine weights on the outer two."""

    n_active = A
    stroke = (0.0, 4.0)

    def contains(self, poses: np.ndarray) -> np.ndarray:
        x = poses[:, 0]
        return (x >= 0.0) & (x <= 4.0)

    def active(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = poses[:, 0]
        r = np.clip(np.floor(x), 0, 3).astype(np.intp)
        coils = r[:, None] + np.arange(A)
        c = np.cos(np.pi * (x - r))
        d = np.ones((x.shape[0], A))
        d[:, 0], d[:, -1] = 0.5 + 0.5 * c, 0.5 - 0.5 * c
        return coils, d


class WindowAt(Window):
    """The window with its one-pose forms."""

    def contains_at(self, pose: tuple[float, ...]) -> bool:
        return bool(0.0 <= pose[0] <= 4.0)

    def active_at(self, pose: tuple[float, ...]) -> tuple[tuple[int, ...], list[float]]:
        c, d = self.active(np.array([pose]))
        return tuple(int(v) for v in c[0]), d[0].tolist()


def _mutant(base: type, **overrides: Callable[..., Any]) -> Any:
    """An instance of a subclass of ``base`` whose members are ``overrides`` (each gets
    the base's answer, or None where the base has no such member, and the arguments:
    ``f(answer, *args)``)."""
    attrs: dict[str, Any] = {}
    for name, fn in overrides.items():

        def member(self: Any, *args: Any, _name: str = name, _fn: Callable[..., Any] = fn) -> Any:
            inner = getattr(super(cls, self), _name, None)
            return _fn(None if inner is None else inner(*args), *args)

        attrs[name] = member
    cls = type(f"Mutant{base.__name__}", (base,), attrs)
    return cls()


def _direct(model: Toy, sched: Window, x: float, w: np.ndarray, **kw: Any) -> np.ndarray:
    """The same sample as a plain problem over all coils (no engine)."""
    coils, d_act = Window.active(sched, np.array([[x]]))
    d = np.zeros(N)
    d[coils[0]] = d_act[0]
    return allocator.allocate(AllocationProblem(model.full(x), w, d, **kw)).currents


def _close(got: np.ndarray, want: np.ndarray) -> None:
    scale = max(float(np.abs(want).max()), 1e-300)
    assert np.abs(got - want).max() <= 1e-9 * scale, (got, want)


def _all_paths(plan: Plan) -> list[Callable[[], object]]:
    return [
        lambda: plan.step(W, [X]),
        lambda: plan.run(WS, POSES),
        lambda: plan.table(POSES),
    ]


# ---- positive controls: the toy is right on every form -------------------------------------
@pytest.mark.parametrize("forms", ["vectorised", "one-pose"])
def test_the_toy_agrees_with_allocate_on_every_path(forms: str) -> None:
    model, sched = (Toy(), Window()) if forms == "vectorised" else (ToyAt(), WindowAt())
    plan = Plan(model, sched)
    _close(plan.step(W, [X]).currents, _direct(model, sched, X, W))
    path = plan.run(WS, POSES)
    tables = plan.table(POSES)
    for j, (w, x) in enumerate(zip(WS, POSES[:, 0], strict=True)):
        ref = _direct(model, sched, float(x), w)
        _close(path.currents[j], ref)
        _close(tables[j] @ w, ref)
    assert (path.status == "optimal").all()


def test_distinct_coils_in_any_order_and_weight_zero_padding_are_accepted() -> None:
    """Reversed coil order (the sort path of the distinct check) and padded weight-0
    coils (what a padded 2-D schedule sends) give the same currents as allocate."""

    def pad(ans: Any, *_: Any) -> Any:
        c, d = ans
        extra = np.array([[k for k in range(N) if k not in row][:2] for row in c])
        return np.hstack([c[:, ::-1], extra]), np.hstack([d[:, ::-1], np.zeros(extra.shape)])

    sched = _mutant(Window, active=pad)
    sched.n_active = A + 2
    plan = Plan(Toy(), sched, "daqp" if "daqp" in allocator.available_backends() else "closed-form")
    res = plan.step(W, [X])
    _close(res.currents, _direct(Toy(), Window(), X, W))
    assert res.status == "optimal"
    path = Plan(Toy(), sched).run(WS, POSES)
    for j, (w, x) in enumerate(zip(WS, POSES[:, 0], strict=True)):
        _close(path.currents[j], _direct(Toy(), Window(), float(x), w))


@pytest.mark.parametrize(
    ("member", "value"),
    [("n_coils", 10**12), ("n_coils", 8.0), ("n_dof", 0), ("pose_size", True), ("n_active", 9)],
)
def test_sizes_that_no_actuator_has_are_refused_at_construction(member: str, value: object) -> None:
    """A model claiming 10¹² coils is refused, not met with a MemoryError."""
    model, sched = Toy(), Window()
    setattr(sched if member == "n_active" else model, member, value)
    with pytest.raises(ProblemError, match=rf"^(model|schedule)\.{member}: "):
        Plan(model, sched)


# ---- schedules that misbehave --------------------------------------------------------------
def _twice(ans: Any, *_: Any) -> Any:
    c, d = ans
    c = c.copy()
    c[:, 1] = c[:, 0]
    return c, d


def _minus_one(ans: Any, *_: Any) -> Any:
    c, d = ans
    c = c.copy()
    c[:, -1] = -1
    return c, d


VECTOR_SCHEDULES: dict[str, tuple[Callable[..., Any], str]] = {
    "a coil twice": (_twice, "distinct"),
    "index -1": (_minus_one, r"0\.\.7"),
    "index n": (lambda a, *_: (a[0] + 3, a[1]), r"0\.\.7"),
    "float indices": (lambda a, *_: (a[0].astype(float), a[1]), "integers"),
    "too few coils": (lambda a, *_: (a[0][:, :-1], a[1][:, :-1]), "expected"),
    "weight 1.5": (lambda a, *_: (a[0], a[1] * 1.5 + 0.1), r"\[0, 1\]"),
    "negative weight": (lambda a, *_: (a[0], a[1] - 0.6), r"\[0, 1\]"),
    "NaN weight": (lambda a, *_: (a[0], np.where(np.arange(A) == 3, np.nan, a[1])), r"\[0, 1\]"),
    "integer weights": (lambda a, *_: (a[0], np.ones(a[1].shape, dtype=int)), "floats"),
}


@pytest.mark.parametrize("case", VECTOR_SCHEDULES)
def test_a_schedule_whose_active_misbehaves_is_named_on_every_path(case: str) -> None:
    fn, match = VECTOR_SCHEDULES[case]
    plan = Plan(Toy(), _mutant(Window, active=fn))
    for call in _all_paths(plan):
        with pytest.raises(ProblemError, match=rf"^schedule\.active: .*{match}"):
            call()


def _at(fn: Callable[[tuple[int, ...], list[float]], Any]) -> Callable[..., Any]:
    return lambda ans, *_: fn(*ans)


ONE_POSE_SCHEDULES: dict[str, tuple[Callable[..., Any], str]] = {
    "a coil twice": (_at(lambda c, d: ((c[0], c[0], *c[2:]), d)), "distinct"),
    "index -1": (_at(lambda c, d: ((*c[:-1], -1), d)), r"0\.\.7"),
    "index n": (_at(lambda c, d: ((*c[:-1], N), d)), r"0\.\.7"),
    "float index": (_at(lambda c, d: ((*c[:-1], float(c[-1]) + 0.5), d)), "integers"),
    "bool index": (_at(lambda c, d: ((True, *c[1:]), d)), "integers"),
    "too few coils": (_at(lambda c, d: (c[:-1], d[:-1])), "expected 5"),
    "NaN weight, not first": (_at(lambda c, d: (c, [*d[:3], math.nan, d[4]])), r"\[0, 1\]"),
    "weight 1.5": (_at(lambda c, d: (c, [1.5, *d[1:]])), r"\[0, 1\]"),
    "string weight": (_at(lambda c, d: (c, ["0.5", *d[1:]])), "real numbers"),
    "complex weight": (_at(lambda c, d: (c, [0.5 + 0j, *d[1:]])), "real numbers"),
    "not a pair": (lambda ans, *_: None, r"\(coils, weights\)"),
    "weights not a sequence": (_at(lambda c, d: (c, 0.5)), r"\(coils, weights\)"),
}


@pytest.mark.parametrize("case", ONE_POSE_SCHEDULES)
def test_a_schedule_whose_active_at_misbehaves_is_named(case: str) -> None:
    """The one-pose path: never an untyped error, never a current in the wrong coil."""
    fn, match = ONE_POSE_SCHEDULES[case]
    for backend in ("closed-form", *(["daqp"] if "daqp" in allocator.available_backends() else [])):
        only_at_x = _mutant(WindowAt, active_at=lambda ans, pose: fn(ans) if pose[0] == X else ans)
        plan = Plan(ToyAt(), only_at_x, backend)
        plan.step(W, [0.2])  # another coil set first: the check is not the first call only
        with pytest.raises(ProblemError, match=rf"^schedule\.active_at: .*{match}"):
            plan.step(W, [X])


def test_a_known_coil_set_with_bad_weights_is_still_refused() -> None:
    """The table of checked coil sets never lets a later answer's weights through."""
    bad = {"on": False}

    def fn(ans: Any, *_: Any) -> Any:
        c, d = ans
        return (c, [math.nan, *d[1:]]) if bad["on"] else (c, d)

    plan = Plan(ToyAt(), _mutant(WindowAt, active_at=fn))
    good = plan.step(W, [X]).currents
    _close(good, _direct(ToyAt(), WindowAt(), X, W))
    bad["on"] = True
    with pytest.raises(ProblemError, match=r"^schedule\.active_at: weights"):
        plan.step(W, [X])


CONTAINS: dict[str, Callable[..., Any]] = {
    "too short": lambda ans, poses: ans[:-1] if ans.shape[0] > 1 else np.zeros(0, dtype=bool),
    "integers": lambda ans, poses: ans.astype(int),
    "a scalar": lambda ans, poses: True,
    "floats": lambda ans, poses: ans.astype(float),
}


@pytest.mark.parametrize("case", CONTAINS)
def test_a_contains_of_the_wrong_length_or_kind_is_named(case: str) -> None:
    plan = Plan(Toy(), _mutant(Window, contains=CONTAINS[case]))
    for call in _all_paths(plan):
        with pytest.raises(ProblemError, match=r"^schedule\.contains: expected a boolean"):
            call()


@pytest.mark.parametrize("answer", [np.array([True]), "yes", None, 1])
def test_a_contains_at_that_is_not_a_bool_is_named(answer: object) -> None:
    plan = Plan(ToyAt(), _mutant(WindowAt, contains_at=lambda ans, pose: answer))
    with pytest.raises(ProblemError, match=r"^schedule\.contains_at: expected True or False"):
        plan.step(W, [X])


def test_contains_at_and_contains_that_disagree_are_named() -> None:
    plan = Plan(ToyAt(), _mutant(WindowAt, contains_at=lambda ans, pose: False))
    with pytest.raises(ProblemError, match=r"^schedule\.contains_at: .*schedule\.contains says"):
        plan.step(W, [X])


def test_a_describe_miss_that_is_not_a_message_is_named() -> None:
    sched = _mutant(Window, describe_miss=lambda ans, poses, j: 42)
    with pytest.raises(ProblemError, match=r"^schedule\.describe_miss"):
        Plan(Toy(), sched).step(W, [9.0])
    good = _mutant(Window, describe_miss=lambda ans, poses, j: "x: off the toy")
    with pytest.raises(OutOfStroke, match="off the toy"):
        Plan(Toy(), good).step(W, [9.0])


# ---- models that misbehave -----------------------------------------------------------------
VECTOR_MODELS: dict[str, tuple[Callable[..., Any], str]] = {
    "complex Γ": (lambda g, *_: g + 1e-3j, "real numbers"),
    "Γ of strings": (lambda g, *_: g.astype(str), "real numbers"),
    "Γ of objects": (lambda g, *_: g.astype(object), "real numbers"),
    "NaN Γ": (lambda g, *_: np.where(np.arange(A) == 2, np.nan, g), "non-finite"),
    "inf Γ": (lambda g, *_: g * np.inf, "non-finite"),
    "transposed": (lambda g, *_: g.transpose(0, 2, 1), "shape"),
    "one coil short": (lambda g, *_: g[:, :, :-1], "shape"),
    "ragged": (lambda g, *_: [[[1.0, 2.0], [3.0]]], "not an array of numbers"),
}


@pytest.mark.parametrize("case", VECTOR_MODELS)
def test_a_model_whose_effectiveness_misbehaves_is_named_on_every_path(case: str) -> None:
    fn, match = VECTOR_MODELS[case]
    plan = Plan(_mutant(Toy, effectiveness=fn), Window())
    for call in _all_paths(plan):
        with pytest.raises(ProblemError, match=rf"^model\.effectiveness: .*{match}"):
            call()


def _cols(fn: Callable[[list[Any]], Any]) -> Callable[..., Any]:
    return lambda cols, *_: fn(cols)


ONE_POSE_MODELS: dict[str, tuple[Callable[..., Any], str]] = {
    "complex columns": (_cols(lambda c: [tuple(v + 1e-3j for v in col) for col in c]), "real"),
    "string columns": (_cols(lambda c: [tuple(str(v) for v in col) for col in c]), "real"),
    "NaN column": (_cols(lambda c: [*c[:2], (math.nan, 0.0, 1.0), *c[3:]]), "non-finite"),
    "inf column": (_cols(lambda c: [(math.inf, 0.0, 1.0), *c[1:]]), "non-finite"),
    "a column short": (_cols(lambda c: c[:-1]), "shape"),
    "columns of 2": (_cols(lambda c: [col[:2] for col in c]), "shape"),
    "columns of 4": (_cols(lambda c: [(*col, 0.0) for col in c]), "shape"),
    "None": (_cols(lambda c: None), "shape|real"),
}


@pytest.mark.parametrize("backend", ["closed-form", "daqp"])
@pytest.mark.parametrize("case", ONE_POSE_MODELS)
def test_a_model_whose_effectiveness_at_misbehaves_is_named(case: str, backend: str) -> None:
    """The issue's 'NaN columns from effectiveness_at give wrench_limited', and the float
    path of the closed form (complex columns would give complex currents there)."""
    if backend not in allocator.available_backends():
        pytest.skip(f"{backend} is not installed")
    fn, match = ONE_POSE_MODELS[case]
    plan = Plan(_mutant(ToyAt, effectiveness_at=fn), WindowAt(), backend)
    with pytest.raises(ProblemError, match=rf"^model\.effectiveness_at: .*({match})"):
        plan.step(W, [X])


def test_a_model_answering_lists_is_read_as_numbers() -> None:
    """Γ as nested lists of floats is an array of numbers: the same answer."""
    model = _mutant(Toy, effectiveness=lambda g, *_: g.tolist())
    path = Plan(model, Window()).run(WS, POSES)
    for j, (w, x) in enumerate(zip(WS, POSES[:, 0], strict=True)):
        _close(path.currents[j], _direct(Toy(), Window(), float(x), w))


# ---- foreign exceptions propagate unchanged ------------------------------------------------
class Boom(Exception):
    """Raised by a foreign member: it must reach the caller as itself."""


BOOM = Boom("the member's own failure")


def _raise(*_: Any) -> Any:
    raise BOOM


@pytest.mark.parametrize(
    ("model", "sched", "paths"),
    [
        (lambda: _mutant(Toy, effectiveness=_raise), Window, 3),
        (Toy, lambda: _mutant(Window, active=_raise), 3),
        (Toy, lambda: _mutant(Window, contains=_raise), 3),
        (lambda: _mutant(ToyAt, effectiveness_at=_raise), WindowAt, 1),
        (ToyAt, lambda: _mutant(WindowAt, active_at=_raise), 1),
        (ToyAt, lambda: _mutant(WindowAt, contains_at=_raise), 1),
    ],
    ids=["effectiveness", "active", "contains", "effectiveness_at", "active_at", "contains_at"],
)
def test_an_exception_inside_a_foreign_member_propagates_unchanged(
    model: Any, sched: Any, paths: int
) -> None:
    """step, run and table (the one-pose forms serve step alone): the same object."""
    for call in _all_paths(Plan(model(), sched()))[:paths]:
        with pytest.raises(Boom) as info:
            call()
        assert info.value is BOOM


# ---- compiled kernels that misbehave -------------------------------------------------------
class KernelToy(Toy):
    """The toy with a ``closed_form_kernel`` whose answer ``spoil`` changes."""

    def __init__(self, spoil: Callable[[Any], Any] | None = None, factory: Any = None) -> None:
        super().__init__()
        self.spoil, self.factory, self.calls = spoil, factory, 0

    def closed_form_kernel(self, schedule: Any, *, build: bool = True) -> Any:
        if self.factory is not None:
            return self.factory()
        numpy_plan = Plan(Toy(), schedule)
        numpy_plan.compiled = False

        def kernel(w: np.ndarray, poses: np.ndarray) -> Any:
            self.calls += 1
            path = numpy_plan.run(w, poses)
            out = (path.currents.copy(), path.wrench_error.copy(), np.zeros(len(w), np.intc))
            return out if self.spoil is None else self.spoil(out)

        return kernel


K = 1024  # a run that takes the kernel (allocator.plan._COMPILED_MIN)
KW = np.tile(W, (K, 1))
KP = np.linspace(0.05, 3.95, K)[:, None]


def test_a_good_kernel_is_taken_and_agrees() -> None:
    model = KernelToy()
    plan = Plan(model, Window())
    plan.compiled = True
    path = plan.run(KW, KP)
    assert model.calls == 1 and (path.status == "optimal").all()
    ref = Plan(Toy(), Window()).run(KW, KP)
    np.testing.assert_allclose(path.currents, ref.currents, rtol=0, atol=1e-12)


def _nan_row(out: Any) -> Any:
    cur = out[0].copy()
    cur[17, 3] = np.nan
    return cur, out[1], out[2]


KERNELS: dict[str, tuple[Callable[[Any], Any], str]] = {
    "NaN currents, code 0": (_nan_row, "non-finite currents at sample 17"),
    "currents transposed": (lambda o: (o[0].T, o[1], o[2]), r"currents must be an array"),
    "too few samples": (lambda o: (o[0][:-1], o[1][:-1], o[2][:-1]), "must be an array"),
    "float codes": (lambda o: (o[0], o[1], o[2].astype(float)), "codes must be an array"),
    "bool codes": (lambda o: (o[0], o[1], o[2].astype(bool)), "codes must be an array"),
    "float32 currents": (lambda o: (o[0].astype(np.float32), o[1], o[2]), "currents must be"),
    "a list": (lambda o: list(o), "expected \\(currents"),
    "two arrays": (lambda o: o[:2], "expected \\(currents"),
    "currents as lists": (lambda o: (o[0].tolist(), o[1], o[2]), "currents must be an array"),
}


@pytest.mark.parametrize("case", KERNELS)
def test_a_kernel_that_answers_nonsense_is_named(case: str) -> None:
    spoil, match = KERNELS[case]
    plan = Plan(KernelToy(spoil), Window())
    plan.compiled = True
    with pytest.raises(ProblemError, match=rf"^model\.closed_form_kernel: .*{match}"):
        plan.run(KW, KP)


def test_a_kernel_factory_is_checked_and_its_errors_propagate() -> None:
    plan = Plan(KernelToy(factory=lambda: "not callable"), Window())
    plan.compiled = True
    with pytest.raises(ProblemError, match=r"^model\.closed_form_kernel: expected a callable"):
        plan.run(KW, KP)
    err = allocator.BackendNotFound("the factory's own error")

    def fails() -> Any:
        raise err

    plan = Plan(KernelToy(factory=fails), Window())  # was swallowed into the numpy path
    plan.compiled = True
    with pytest.raises(allocator.BackendNotFound) as info:
        plan.run(KW, KP)
    assert info.value is err
    plan = Plan(KernelToy(spoil=_raise), Window())
    plan.compiled = True
    with pytest.raises(Boom):
        plan.run(KW, KP)


# ---- the correction ------------------------------------------------------------------------
@pytest.mark.parametrize("gain", [1e-320, 0.0, -1.0, 5e-7, np.nan, np.inf])
def test_a_correction_gain_below_the_floor_is_refused(gain: float) -> None:
    """The issue's 1e-320 gave ±inf commands with status optimal."""
    with pytest.raises(ProblemError, match=r"^correction\.gain"):
        Plan(Toy(), Window(), correction=(np.full(N, gain), np.zeros(N)))
    act = LinearMaglevActuator()
    with pytest.raises(ProblemError, match=r"^correction\.gain"):
        act.plan(5, correction=(np.full(10, gain), np.zeros(10)))


def test_a_gain_at_the_floor_gives_finite_exact_commands() -> None:
    gain = np.full(N, 1e-6)
    offset = np.linspace(-0.1, 0.1, N)
    plan = Plan(ToyAt(), WindowAt(), correction=(gain, offset))
    res = plan.step(W, [X])
    want = (_direct(Toy(), Window(), X, W) - offset) / gain
    assert res.status == "optimal"
    np.testing.assert_allclose(res.commanded, want, rtol=1e-12, atol=0)


@pytest.mark.parametrize("forms", ["vectorised", "one-pose"])
def test_commands_that_overflow_are_refused(forms: str) -> None:
    """(i − offset)/gain overflows for every current when offset = −1e303 A, gain = 1e-6."""
    model, sched = (Toy(), Window()) if forms == "vectorised" else (ToyAt(), WindowAt())
    plan = Plan(model, sched, correction=(np.full(N, 1e-6), np.full(N, -1e303)))
    with pytest.raises(ProblemError, match=r"^correction: the command of coil \d+ is inf"):
        plan.step(W, [X])
    with pytest.raises(ProblemError, match=r"^correction: the command"):
        plan.run(WS, POSES)


# ---- one domain rule per model -------------------------------------------------------------
ACT = LinearMaglevActuator()
P = ACT.params
WRENCH = np.array([0.5, 24.5, 0.01])


def test_the_analytic_domain_is_where_the_field_reaches_the_floor() -> None:
    """pz_max from eq. 3 by hand: K e^{-λ pz_max} = 1e-6 N/A, K = 4 N B_z τn."""
    tau_n = P.tau / math.sqrt(2.0)
    k = 4.0 * P.turns * P.b_z * tau_n
    lam = math.pi / tau_n
    want = math.log(k / 1e-6) / lam
    dom = ACT.model.domain
    assert GAMMA_FLOOR == 1e-6
    assert abs(dom.pz[1] - want) <= 1e-12 * want and dom.pz[0] == 0.0
    assert dom.theta_max == 0.1 and dom.px == (-math.inf, math.inf)
    # the model's own Γ there: coil 4's peak |Fx| over one electrical period is the floor
    x = np.linspace(-tau_n, tau_n, 4001)
    poses = np.stack([x, np.full_like(x, dom.pz[1]), np.zeros_like(x)], axis=1)
    peak = np.abs(ACT.model.effectiveness(poses, np.full((x.size, 1), 4))[:, 0, 0]).max()
    assert abs(peak / 1e-6 - 1.0) < 1e-5


def _maglev_paths(pz: float, backend: str = "closed-form", **kw: Any) -> list[Callable[[], Any]]:
    plan = ACT.plan(5, backend, **kw)
    numpy_plan = ACT.plan(5, backend, **kw)
    numpy_plan.compiled = False
    pose = (0.01, pz, 0.0)
    poses = np.array([[0.0, 2e-3, 0.0], [0.01, pz, 0.0]])
    ws = np.tile(WRENCH, (2, 1))
    out = [
        lambda: plan.step(WRENCH, pose),
        lambda: numpy_plan.run(ws, poses),
        lambda: plan.table(poses),
    ]
    if backend == "closed-form" and not kw:
        out += [
            lambda: ACT.commutate(WRENCH, 0.01, pz),
            lambda: ACT.commutate_trajectory(ws, poses[:, 0], poses[:, 1]),
            lambda: ACT.effectiveness(0.01, pz),
        ]
    return out


@pytest.mark.parametrize("pz", [5.0, 1.0, 0.2, 0.1076])
def test_a_pose_beyond_the_clearance_bound_is_out_of_domain_on_every_path(pz: float) -> None:
    """The issue: pz = 5 m gave NaN currents (commutate_trajectory), limits_violated
    (step) and solver_failed (run); now the one typed error, whatever the backend."""
    assert pz > ACT.model.domain.pz[1]
    for call in _maglev_paths(pz):
        with pytest.raises(OutOfDomain, match=r"^pz(\[1\])?: the mechanical clearance"):
            call()
    amp = Amplifier(P.peak_current, P.supply_voltage, P.resistance, P.inductance)
    for backend in [b for b in ("daqp", "osqp") if b in allocator.available_backends()]:
        for call in _maglev_paths(pz, backend, amplifier=amp):
            with pytest.raises(OutOfDomain, match=r"^pz"):
                call()


@pytest.mark.parametrize("pz", [5.0, 0.2])
def test_the_compiled_run_beyond_the_bound_is_out_of_domain(pz: float) -> None:
    """The issue's commutate_trajectory case through a plan that takes the kernel: at
    5 m the C finds Γ D Γᵀ singular, at 0.2 m it could solve; both are outside."""
    plan = ACT.plan(5)
    plan.compiled = True
    k = 2048
    poses = np.column_stack([np.linspace(-0.04, 0.04, k), np.full(k, 2e-3), np.zeros(k)])
    ws = np.tile(WRENCH, (k, 1))
    assert plan.run(ws, poses).all_ok  # in the domain: the kernel's answer
    poses[1000, 1] = pz
    with pytest.raises(OutOfDomain, match=r"^pz\[1000\]"):
        plan.run(ws, poses)


@pytest.mark.parametrize("pz", [-1e-3, 0.0, -1e300])
def test_a_clearance_at_or_below_zero_is_out_of_domain(pz: float) -> None:
    for call in _maglev_paths(pz)[:3]:
        with pytest.raises(OutOfDomain, match=r"^pz(\[1\])?: .*> 0"):
            call()


def test_just_inside_the_bound_is_a_commutation_problem_with_an_honest_status() -> None:
    """At 0.99 pz_max the field is ~1.1e-6 N/A: the closed form meets the demand with
    megaamperes (optimal), and a 10 A box says wrench_limited within its bounds."""
    pz = 0.99 * ACT.model.domain.pz[1]
    res = ACT.commutate(WRENCH, 0.01, pz)
    gam = ACT.effectiveness(0.01, pz)
    assert res.status == "optimal" and np.all(np.isfinite(res.currents))
    assert np.abs(gam @ res.currents - WRENCH).max() <= 1e-9 * np.abs(WRENCH).max()
    assert np.abs(res.currents).max() > 1e6
    if "daqp" in allocator.available_backends():
        box = ACT.commutate(WRENCH, 0.01, pz, backend="daqp", limits=Limits(-10.0, 10.0))
        assert box.status == "wrench_limited"
        assert np.abs(box.currents).max() <= 10.0 + 1e-9


def test_an_angle_beyond_the_small_angle_range_is_out_of_domain() -> None:
    plan = ACT.plan(5)
    with pytest.raises(OutOfDomain, match=r"^theta: "):
        plan.step(WRENCH, (0.0, 2e-3, 0.2))
    with pytest.raises(OutOfDomain, match=r"^theta\[1\]"):
        plan.run(np.tile(WRENCH, (2, 1)), [[0.0, 2e-3, 0.0], [0.0, 2e-3, -0.2]])


def _harmonic(scale: float = 1.0) -> HarmonicModel:
    nom = HarmonicModel.nominal(P)
    amp = np.concatenate([nom.amplitudes, 0.2 * nom.amplitudes], axis=1) * scale
    return HarmonicModel(P, (1, 3), amp, np.zeros_like(amp))


def test_the_harmonic_domain_ends_where_its_slowest_term_reaches_the_floor() -> None:
    model = _harmonic()
    lam = math.pi / (P.tau / math.sqrt(2.0))
    want = math.log(P.k_x / 1e-6) / lam  # the first harmonic decays slowest
    assert abs(model.domain.pz[1] - want) <= 1e-12 * want
    plan = ACT.plan(5, model=model)
    with pytest.raises(OutOfDomain, match=r"^pz: .*beyond"):
        plan.step(WRENCH, (0.0, 1.01 * want, 0.0))
    with pytest.raises(OutOfDomain, match=r"^pz\[1\]: .*beyond"):
        plan.run(np.tile(WRENCH, (2, 1)), [[0.0, 2e-3, 0.0], [0.0, 1.01 * want, 0.0]])
    # inside, the harmonic model of order 1 is the analytic one
    nominal = ACT.plan(5, model=HarmonicModel.nominal(P)).step(WRENCH, (0.01, 0.05, 0.0))
    _close(nominal.currents, ACT.plan(5).step(WRENCH, (0.01, 0.05, 0.0)).currents)


def test_a_harmonic_model_without_a_field_is_refused() -> None:
    nom = HarmonicModel.nominal(P)
    with pytest.raises(ProblemError, match=r"^amplitudes: .*no field"):
        HarmonicModel(P, (1,), nom.amplitudes * 1e-7, nom.phases)


def test_a_map_whose_field_ends_in_zeros_is_out_of_domain_where_it_has() -> None:
    """A map that says zero beyond its ±0.04 m (outside='zero'): a coil 0.143 m away has
    no field there, below the floor; a map of zeros has no field anywhere."""
    u = np.linspace(-0.04, 0.04, 161)
    gaps = np.linspace(1e-3, 3e-3, 3)
    tab = TabulatedModel.from_model(MaglevModel(P), u, gaps, coil=0, outside="zero")
    poses = np.array([[0.01, 2e-3, 0.0]])
    assert np.isfinite(tab.effectiveness(poses, np.arange(10)[None])).all()
    far = np.array([[0.0, 2e-3, 0.0]])
    coils = np.array([[0]])  # coil 0 sits 0.143 m from px = 0: off the map, zero force
    with pytest.raises(OutOfDomain, match=r"^pose: .*fallen away.*below the floor"):
        tab.effectiveness(far, coils)
    with pytest.raises(OutOfDomain, match=r"^pose: .*fallen away"):
        tab.effectiveness_at((0.0, 2e-3, 0.0), (0,))
    # through a plan: a zeroed map (every value below the floor) at every pose
    zero = TabulatedModel(P, u, gaps, np.zeros((1, 3, 3, u.size)), outside="zero")
    plan = ACT.plan(5, model=zero)
    with pytest.raises(OutOfDomain, match=r"^pose: .*fallen away"):
        plan.step(WRENCH, (0.01, 2e-3, 0.0))
    with pytest.raises(OutOfDomain, match=r"^pose\[0\]: .*fallen away"):
        plan.run(np.tile(WRENCH, (2, 1)), [[0.01, 2e-3, 0.0], [0.0, 2e-3, 0.0]])
    with pytest.raises(OutOfDomain, match=r"^pose\[0\]: "):
        plan.table([[0.01, 2e-3, 0.0], [0.0, 2e-3, 0.0]])


def test_the_domain_is_exposed_in_one_place_for_every_model() -> None:
    """``model.domain``: what the generated C and the compiled kernel read."""
    harm = _harmonic()
    for model in (ACT.model, MaglevModel(P, np.linspace(-1e-4, 1e-4, 10)), harm):
        dom = model.domain
        inside = np.array([[0.0, 2e-3, 0.0], [0.05, dom.pz[1], 0.1]])
        outside = np.array([[0.0, 0.0, 0.0], [0.0, dom.pz[1] * 1.001, 0.0], [0.0, 2e-3, 0.11]])
        assert dom.contains(inside).all() and not dom.contains(outside).any()
        assert not dom.contains(np.array([[np.nan, 2e-3, 0.0]])).any()
        for pose in outside:
            with pytest.raises(OutOfDomain):
                model.effectiveness(pose[None], np.arange(10)[None])
            with pytest.raises(OutOfDomain):
                model.effectiveness_at(tuple(pose.tolist()), tuple(range(10)))
    assert MaglevParameters().clearance < ACT.model.domain.pz[1]  # the paper's 2 mm is inside


def test_the_domain_example_of_the_docs_runs_as_written(capsys: pytest.CaptureFixture[str]) -> None:
    text = (REPO_ROOT / "docs" / "constrained.md").read_text()
    (code,) = [
        b for b in re.findall(r"```python\n(.*?)```", text, flags=re.S) if "OutOfDomain" in b
    ]
    exec(compile(code, "docs/constrained.md", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert out[1].startswith("pz: the mechanical clearance 5.0 m is beyond the model's domain")
    assert out[2] == "optimal"
    if "daqp" in allocator.available_backends():
        assert out[3] == "wrench_limited"


@pytest.mark.parametrize("backend", ["closed-form", "daqp"])
@pytest.mark.parametrize("case", ["velocity", "previous"])
def test_an_absurd_velocity_or_previous_current_is_named_by_plan_step(
    backend: str, case: str
) -> None:
    """A velocity of 1e200 m/s or previous currents of 1e300 A put the slew window so far
    out that its width is lost to round-off: plan.step names the field (it returned
    wrench_limited with 3.5e199 A before), and an ordinary step still answers."""
    act = LinearMaglevActuator()
    p = act.params
    plan = act.plan(
        5, backend, amplifier=Amplifier(p.peak_current, 12.0, p.resistance, p.inductance)
    )
    pose = np.array([0.012, 2e-3, 0.0])
    w = np.array([10.0, 10.0, 0.0])
    assert plan.step(w, pose).status == "optimal"
    if case == "velocity":
        with pytest.raises(ProblemError, match=r"^emf: .* lost to round-off"):
            plan.step(w, pose, np.array([1e200, 0.0, 0.0]))
    else:
        plan.reset(np.full(10, 1e300))
        with pytest.raises(ProblemError, match=r"^previous_currents: 1e\+300 A .* round-off"):
            plan.step(w, pose)
    plan.reset()
    assert plan.step(w, pose, np.array([0.5, 0.0, 0.0])).status == "optimal"
