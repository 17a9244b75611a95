"""The compiled one-sample step of an unbounded closed-form plan (issue 27, round 2).

Oracle: the same plan on the numpy path (``compiled = False``), whose one-pose forms and
eq. 16 are checked against independent truth elsewhere (test_closed_form, test_maglev_plan).
Every case asserts that the compiled call was actually taken (a counting wrapper around the
kernel's ``step_into``), and that the answer, the status, the previous currents, the lazy
problem and every typed error are the numpy path's.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

import allocator
from allocator import Plan, ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.compiled import cache_dir, compiler
from tests.kernel_checks import CountedStep, errors_match

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")

W = np.array([10.0, 10.0, 0.0])
PZ = 2e-3


Counted = CountedStep


def _pair(n_active: int = 5, **options: Any) -> tuple[Plan, Plan, Counted]:
    act = LinearMaglevActuator()
    fast = act.plan(n_active, **options)
    fast.compiled = True  # built at the first step (explicitly asked for)
    fast.step(W, (float(np.mean(fast.stroke)), PZ, 0.0))
    assert fast._k1 is not None, "the compiled one-sample call was not set up"
    spy = Counted(fast._k1)
    fast._k1 = spy
    slow = act.plan(n_active, **options)
    slow.compiled = False
    return fast, slow, spy


def _same(a: allocator.AllocationResult, b: allocator.AllocationResult) -> None:
    assert a.status == b.status == "optimal"
    np.testing.assert_allclose(a.currents, b.currents, rtol=0, atol=1e-12)
    assert a.currents.shape == b.currents.shape and a.currents.dtype == np.float64
    assert a.backend == b.backend and a.iterations == b.iterations and a.message == b.message
    assert a.extras == b.extras == {}


@pytest.mark.parametrize("n_active", [5, 7])
def test_random_poses_agree_with_the_numpy_step(n_active: int) -> None:
    fast, slow, spy = _pair(n_active)
    rng = np.random.default_rng(27)
    lo, hi = fast.stroke
    for _ in range(200):
        pose = np.array([rng.uniform(lo, hi), rng.uniform(0.5e-3, 4e-3), rng.uniform(-2e-3, 2e-3)])
        w = rng.normal(0, 20, 3)
        a, b = fast.step(w, pose), slow.step(w, pose)
        _same(a, b)
        assert fast.previous is not None and slow.previous is not None
        np.testing.assert_allclose(fast.previous, slow.previous, rtol=0, atol=1e-12)
        assert fast.previous is not a.currents  # its own array
        # the inactive coils exactly 0, and the demand met (independent of either path)
        pa = a.problem
        assert (a.currents[pa.weights == 0] == 0).all()
        assert np.abs(pa.effectiveness @ a.currents - w).max() <= 1e-9 * np.abs(w).max()
    assert spy.calls == 200 and set(spy.codes) == {0}


def test_the_lazy_problem_is_the_numpy_steps() -> None:
    fast, slow, _ = _pair()
    pose = (0.3 * fast.stroke[0] + 0.7 * fast.stroke[1], PZ, 1e-3)
    a, b = fast.step(W, pose), slow.step(W, pose)
    for field in ("effectiveness", "wrench", "weights", "lower", "upper"):
        np.testing.assert_array_equal(getattr(a.problem, field), getattr(b.problem, field))
    np.testing.assert_allclose(a.wrench_error, b.wrench_error, rtol=0, atol=1e-12)


def test_switches_and_stroke_ends_agree() -> None:
    fast, slow, spy = _pair()
    sch = LinearMaglevActuator().scheme(5)
    lo, hi = fast.stroke
    pitch = sch.pitch
    xs = [lo, hi, math.nextafter(hi, -1.0), math.nextafter(lo, 2.0)]
    # every window edge of the stroke, and its neighbours one ulp away
    x = lo
    while x <= hi:
        xs += [x, math.nextafter(x, -1.0), math.nextafter(x, 2.0), x + pitch / 2]
        x += pitch / 2
    xs = [v for v in xs if lo <= v <= hi]
    for px in xs:
        _same(fast.step(W, (px, PZ, 0.0)), slow.step(W, (px, PZ, 0.0)))
    assert spy.calls == len(xs)


_errors_match = errors_match


def test_outside_the_stroke_is_the_same_typed_error() -> None:
    fast, slow, spy = _pair()
    lo, hi = fast.stroke
    for px in (math.nextafter(lo, -1.0), math.nextafter(hi, 2.0), lo - 0.1, hi + 1.0):
        kind = _errors_match(fast, slow, W, (px, PZ, 0.0))
        assert issubclass(kind, allocator.OutOfStroke)
    assert spy.codes == [1, 1, 1, 1]  # the kernel said CB_OUTSIDE; the numpy path worded it


@pytest.mark.parametrize("pz, theta", [(0.0, 0.0), (-1e-3, 0.0), (1.0, 0.0), (PZ, 0.5), (PZ, -0.5)])
def test_outside_the_domain_is_the_same_typed_error(pz: float, theta: float) -> None:
    fast, slow, spy = _pair()
    px = float(np.mean(fast.stroke))
    _errors_match(fast, slow, W, (px, pz, theta))
    assert spy.calls == 1 and spy.codes[0] != 0


@pytest.mark.parametrize(
    "w, pose",
    [
        ([np.nan, 0.0, 0.0], None),
        ([0.0, np.inf, 0.0], None),
        ([0.0, 0.0, -np.inf], None),
        (None, [np.nan, PZ, 0.0]),
        (None, [0.0, np.nan, 0.0]),
        (None, [0.0, PZ, np.inf]),
    ],
)
@pytest.mark.parametrize("as_array", [True, False])
def test_non_finite_inputs_are_the_same_typed_error(w: Any, pose: Any, as_array: bool) -> None:
    fast, slow, spy = _pair()
    px = float(np.mean(fast.stroke))
    wv = W.tolist() if w is None else w
    pv = [px, PZ, 0.0] if pose is None else [px if v == 0.0 else v for v in pose]
    if as_array:
        wv, pv = np.array(wv), np.array(pv)
    else:
        pv = tuple(pv)
    kind = _errors_match(fast, slow, wv, pv)
    assert issubclass(kind, ProblemError)
    assert spy.calls == 1 and spy.codes == [4]  # CB_DOMAIN: a non-finite input


@pytest.mark.parametrize(
    "w, pose",
    [
        (np.array([10, 10, 0]), None),  # integers: the full check (then numpy)
        (W.astype(np.float32), None),
        (W[:2], None),
        (np.append(W, 0.0), None),
        ("abc", None),
        ([10.0, 10.0, 1j], None),
        (None, np.array([1, 0, 0])),
        (None, (0.1, PZ)),
        (None, [0.1, "2e-3", 0.0]),
    ],
)
def test_other_inputs_take_the_full_check(w: Any, pose: Any) -> None:
    fast, slow, spy = _pair()
    wv = W if w is None else w
    pv = (float(np.mean(fast.stroke)), PZ, 0.0) if pose is None else pose
    try:
        b = slow.step(wv, pv)
    except allocator.AllocatorError as exc:
        with pytest.raises(type(exc)) as info:
            fast.step(wv, pv)
        assert str(info.value) == str(exc)
    else:
        _same(fast.step(wv, pv), b)
    assert spy.calls == 0


def test_a_zero_demand_and_lists_agree() -> None:
    fast, slow, spy = _pair()
    px = float(np.mean(fast.stroke))
    a, b = fast.step([0.0, 0.0, 0.0], [px, PZ, 0.0]), slow.step([0.0, 0.0, 0.0], [px, PZ, 0.0])
    _same(a, b)
    assert (a.currents == 0).all()
    _same(fast.step(W.tolist(), (px, PZ, 0.0)), slow.step(W, np.array([px, PZ, 0.0])))
    assert spy.calls == 2


def test_velocity_is_still_checked() -> None:
    fast, slow, _ = _pair()
    pose = (float(np.mean(fast.stroke)), PZ, 0.0)
    _same(fast.step(W, pose, [0.1, 0.0, 0.0]), slow.step(W, pose, [0.1, 0.0, 0.0]))
    with pytest.raises(ProblemError, match=r"^velocity"):
        fast.step(W, pose, [np.nan, 0.0, 0.0])


def test_the_correction_gives_the_same_commands() -> None:
    gain, offset = np.linspace(0.9, 1.1, 10), np.linspace(-0.01, 0.01, 10)
    fast, slow, spy = _pair(correction=(gain, offset))
    pose = (float(np.mean(fast.stroke)), PZ, 0.0)
    a, b = fast.step(W, pose), slow.step(W, pose)
    _same(a, b)
    assert a.commanded is not None and b.commanded is not None
    np.testing.assert_allclose(a.commanded, (a.currents - offset) / gain, rtol=1e-15, atol=0)
    np.testing.assert_allclose(a.commanded, b.commanded, rtol=0, atol=1e-12)
    assert spy.calls == 1


def test_a_kernel_that_gives_non_finite_currents_is_named() -> None:
    fast, _, _ = _pair()
    real = fast._k1

    def spoiled(inputs: Any, cur: Any, err: Any) -> int:
        code = int(real(inputs, cur, err))
        cur[3] = np.inf
        return code

    fast._k1 = spoiled
    with pytest.raises(
        ProblemError, match=r"^model\.closed_form_kernel: step_into gave non-finite"
    ):
        fast.step(W, (float(np.mean(fast.stroke)), PZ, 0.0))


def test_a_missed_judge_takes_the_numpy_path() -> None:
    fast, slow, _ = _pair()

    def wrong(inputs: Any, cur: Any, err: Any) -> int:
        cur[:] = 0.0
        err[:] = 1.0  # says it missed the demand
        return 0

    fast._k1 = wrong
    pose = (float(np.mean(fast.stroke)), PZ, 0.0)
    _same(fast.step(W, pose), slow.step(W, pose))  # the numpy path's answer, not zeros


def test_the_default_policy_never_compiles_on_a_step(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Any
) -> None:
    """compiled=None: a step takes a kernel the plan holds or the cache has, never builds."""
    from allocator.plan import _COMPILED_MIN
    from plants.maglev import compiled

    monkeypatch.setenv("COILBENCH_CACHE", str(tmp_path / "empty-cache"))
    monkeypatch.setattr(compiled, "_KERNELS", {})
    built: list[object] = []
    real_build = compiled.build
    monkeypatch.setattr(compiled, "_build", lambda src: built.append(src) or real_build(src))
    act = LinearMaglevActuator()
    plan = act.plan(6)
    pose = (float(np.mean(plan.stroke)), PZ, 0.0)
    for _ in range(_COMPILED_MIN + 5):
        plan.step(W, pose)
    assert plan._k1 is None and built == [] and not list(cache_dir().glob("*.so"))
    # a plan that built it (explicitly) puts it in the cache: a fresh plan finds it after
    # _COMPILED_MIN steps, without building
    warm = act.plan(6)
    warm.compiled = True
    warm.step(W, pose)
    assert len(built) == 1 and warm._k1 is not None
    other = act.plan(6)
    for j in range(_COMPILED_MIN + 2):
        other.step(W, pose)
        if j < _COMPILED_MIN - 2:
            assert other._k1 is None
    assert other._k1 is not None and len(built) == 1
    off = act.plan(6)
    off.compiled = False
    for _ in range(_COMPILED_MIN + 2):
        off.step(W, pose)
    assert off._k1 is None


def test_commutate_on_a_warmed_plan_agrees() -> None:
    act = LinearMaglevActuator()
    ref = LinearMaglevActuator().plan(5)
    ref.compiled = False
    lo, hi = ref.stroke
    xs = np.linspace(lo, hi, 1200).tolist()
    warm = act.plan(5)
    warm.compiled = True  # builds it (or finds it built): then in the process and the cache
    warm.run(np.tile(W, (1024, 1)), np.array([[x, PZ, 0.0] for x in xs[:1024]]))
    for x in xs:  # the cached plan looks the kernel up after allocator.plan._COMPILED_MIN
        a = act.commutate(W, x, PZ)
        b = ref.step(W, (x, PZ, 0.0))
        np.testing.assert_allclose(a.currents, b.currents, rtol=0, atol=1e-12)
        assert a.status == b.status
    (plan,) = act._plans.values()
    assert plan._k1 is not None


def test_step_into_checks_its_buffers() -> None:
    fast, _, _ = _pair()
    kern = fast._kernel
    assert kern is not None and hasattr(kern, "step_into")
    good = (np.zeros(6), np.zeros(10), np.zeros(3))
    assert kern.step_into(*good) == 4  # a zero pose: pz = 0 is outside the domain
    for j, bad in enumerate(
        [np.zeros(5), np.zeros(10, dtype=np.float32), np.zeros(6)[::2], np.zeros((1, 3))]
    ):
        args = list(good)
        args[min(j, 2)] = bad
        with pytest.raises(ProblemError, match=r"^step_into: "):
            kern.step_into(*args)


# ---- the light result of the per-sample paths ------------------------------------------------
@pytest.mark.parametrize("compiled", [True, False])
def test_a_sample_result_behaves_as_the_dataclass(compiled: bool) -> None:
    """The per-sample constructor sets fewer entries: every field still reads, compares,
    copies and pickles as a result made by the dataclass's own ``__init__``."""
    import copy
    import dataclasses
    import pickle

    fast, slow, _ = _pair()
    plan = fast if compiled else slow
    pose = (float(np.mean(plan.stroke)), PZ, 0.0)
    a, b = plan.step(W, pose), plan.step(W, pose)
    assert a.extras == {} and a.extras is not b.extras  # each its own dict
    a.extras["note"] = 1
    assert a.extras == {"note": 1} and b.extras == {}
    ref = allocator.AllocationResult(
        a.problem, a.currents, a.status, a.backend, a.solve_time_s, None, "", {"note": 1}, None
    )
    assert a.iterations is None and a.message == "" and a.commanded is None
    assert dataclasses.asdict(a).keys() == dataclasses.asdict(ref).keys()
    assert repr(a) == repr(ref)
    for other in (copy.copy(b), copy.deepcopy(b), pickle.loads(pickle.dumps(b))):
        np.testing.assert_array_equal(other.currents, b.currents)
        assert other.status == b.status and other.extras == {} and other.iterations is None
        np.testing.assert_array_equal(other.problem.effectiveness, b.problem.effectiveness)
    c = dataclasses.replace(b, message="changed")
    assert c.message == "changed" and c.iterations is None and c.extras == {}
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        _ = a.nonsense  # type: ignore[attr-defined]


# ---- the maglev model's one-pose Γ --------------------------------------------------------------
def test_effectiveness_at_is_the_one_formula_bit_for_bit() -> None:
    """The written-out float form equals ``_columns`` (the formula that ``effectiveness``
    evaluates on arrays) to the last bit, and ``effectiveness`` to round-off."""
    from plants.maglev.model import MaglevModel

    act = LinearMaglevActuator()
    models = [act.model, MaglevModel(act.params, np.linspace(-1e-4, 1e-4, act.n_coils))]
    rng = np.random.default_rng(5)
    coils = tuple(range(act.n_coils))
    for model in models:
        for _ in range(100):
            pose = (
                float(rng.uniform(-0.1, 0.1)),
                float(rng.uniform(0.2e-3, 4e-3)),
                float(rng.uniform(-0.05, 0.05)),
            )
            got = model.effectiveness_at(pose, coils)
            ct, st = math.cos(pose[2]), math.sin(pose[2])
            ref = [
                model._columns(
                    *pose[:2], ct, st, model._centre_list[k], math.sin, math.cos, math.exp
                )
                for k in coils
            ]
            hexes = [[v.hex() for v in col] for col in got]
            assert hexes == [[v.hex() for v in col] for col in ref]  # exact (the sign of 0 too)
            assert all(type(v) is float for col in got for v in col)
            arr = model.effectiveness(np.array([pose]), np.array([coils]))[0]
            np.testing.assert_allclose(
                np.array(got).T, arr, rtol=1e-13, atol=1e-13 * np.abs(arr).max()
            )


def test_threads_sharing_a_plan_get_their_own_samples() -> None:
    """The C call releases the GIL: steps of one plan on several threads must not mix
    their samples in the plan's buffers (a busy buffer sends a step to the numpy path)."""
    from concurrent.futures import ThreadPoolExecutor

    fast, slow, spy = _pair()
    lo, hi = fast.stroke
    xs = np.linspace(lo, hi, 400).tolist()
    ref = [slow.step(W, (x, PZ, 0.0)).currents for x in xs]

    def work(offset: int) -> float:
        worst = 0.0
        for _ in range(5):
            for j in range(offset, len(xs), 4):
                got = fast.step(W, (xs[j], PZ, 0.0)).currents
                worst = max(worst, float(np.abs(got - ref[j]).max()))
        return worst

    with ThreadPoolExecutor(4) as pool:
        worst = max(pool.map(work, range(4)))
    assert worst <= 1e-12
    assert spy.calls > 0
