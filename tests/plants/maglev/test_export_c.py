"""The generated C of the exact closed form (plants.maglev.codegen), compiled and compared.

The truth is :meth:`allocator.Plan.run`: over 10⁵ random samples that include every α
switch and both stroke ends, at θ = 0 (the two-trig path) and θ ≠ 0 (the general one),
for nominal and calibrated coil centres with an amplifier correction, the compiled
commands equal the plan's to 1e-12 of the peak current in double and 1e-5 in float.
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator.errors import BackendNotFound, OutOfStroke, ProblemError
from plants.maglev import compiled
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.codegen import generate

pytestmark = pytest.mark.skipif(
    compiled.compiler() is None, reason="no C compiler (cc, gcc, clang): the C is not compiled"
)
RNG = np.random.default_rng(12)
OFFSETS = RNG.normal(0.0, 1e-4, 10)
CORRECTION = (RNG.uniform(0.98, 1.02, 10), RNG.normal(0.0, 0.02, 10))


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("COILBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "cb-cache"))


def _samples(act: LinearMaglevActuator, n: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    sch = act.scheme(n)
    lo, hi = sch.stroke
    x = RNG.uniform(lo, hi, k)
    switches = np.array([sch.alpha_start(a) for a in sch.alphas[1:]])
    x[: switches.size] = switches  # every α switch, exactly
    x[switches.size : switches.size + 2] = lo, hi  # both stroke ends
    theta = np.where(np.arange(k) % 2 == 0, 0.0, RNG.uniform(-2e-3, 2e-3, k))
    poses = np.stack([x, RNG.uniform(1.2e-3, 2.8e-3, k), theta], axis=1)
    w = RNG.uniform([-20.0, -20.0, -0.3], [20.0, 20.0, 0.3], (k, 3))
    return w, poses


@pytest.mark.parametrize("real, tol", [("double", 1e-12), ("float", 1e-5)])
@pytest.mark.parametrize("calibrated", [False, True])
def test_compiled_commands_equal_plan_run(
    real: str, tol: float, calibrated: bool, monkeypatch
) -> None:
    act = LinearMaglevActuator(coil_offsets=OFFSETS) if calibrated else LinearMaglevActuator()
    corr = CORRECTION if calibrated else None
    src = generate(
        act.model, [act.scheme(n) for n in (5, 6, 7)], peak=10.0, correction=corr, real=real
    )
    for n in (5, 6, 7):
        w, poses = _samples(act, n, 100_000 if n == 5 else 20_000)
        ref = _numpy_plan(act, n, monkeypatch, correction=corr).run(w, poses)  # numpy path
        want = ref.currents if ref.commanded is None else ref.commanded
        cmd, status = compiled.CompiledCommutation(src, n).run(w, poses)
        assert (status == 0).all()
        peak = np.abs(ref.currents).max()
        assert np.abs(cmd - want).max() <= tol * peak, (n, real)


def test_return_codes_leave_the_output_untouched() -> None:
    act = LinearMaglevActuator()
    src = generate(act.model, [act.scheme(5)], peak=2.0)
    cc = compiled.CompiledCommutation(src, 5)
    out = np.full(10, 7.0)
    lo, hi = act.scheme(5).stroke
    cases = {
        1: [hi + 1e-9, 2e-3, 0.0, 10.0, 10.0, 0.0],  # outside the stroke
        2: [0.01, 2e-3, 0.0, 30.0, 30.0, 0.0],  # a current above the 2 A peak
        4: [0.01, np.nan, 0.0, 10.0, 10.0, 0.0],  # a non-finite clearance
    }
    for code, row in cases.items():
        assert cc.step_into(np.array(row), out) == code
        assert (out == 7.0).all()
    assert cc.step_into(np.array([0.01, 2e-3, 0.2, 1.0, 1.0, 0.0]), out) == 4  # |θ| too large
    assert cc.step_into(np.array([0.01, 2e-3, 0.0, np.inf, 1.0, 0.0]), out) == 4
    assert cc.step_into(np.array([lo, 2e-3, 0.0, 10.0, 10.0, 0.0]), out) == 0
    want = act.plan(5).step([10.0, 10.0, 0.0], (lo, 2e-3, 0.0)).currents
    assert np.abs(out - want).max() < 1e-13
    with pytest.raises(OutOfStroke, match="px"):
        compiled.raise_for(1, 5)
    with pytest.raises(ProblemError, match="CB_PEAK"):
        compiled.raise_for(2, 5)


def test_build_is_cached_by_the_hash_of_its_source(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("COILBENCH_CACHE", str(tmp_path))
    act = LinearMaglevActuator()
    src = generate(act.model, [act.scheme(5)], peak=10.0)
    first = compiled.build(src)
    stamp = first.stat().st_mtime_ns
    assert compiled.build(src) == first and first.stat().st_mtime_ns == stamp  # not rebuilt
    other = compiled.build(generate(act.model, [act.scheme(5)], peak=9.0))
    assert other != first and other.parent == tmp_path


def test_no_compiler_says_how_to_install_one(monkeypatch) -> None:
    monkeypatch.setattr(compiled, "compiler", lambda: None)
    act = LinearMaglevActuator()
    with pytest.raises(BackendNotFound, match="apt install gcc"):
        compiled.build(generate(act.model, [act.scheme(5)], peak=10.0))


def test_generator_refuses_bad_parameters() -> None:
    act = LinearMaglevActuator()
    with pytest.raises(ProblemError, match="peak"):
        generate(act.model, [act.scheme(5)], peak=-1.0)
    with pytest.raises(ProblemError, match="real"):
        generate(act.model, [act.scheme(5)], peak=1.0, real="half")
    with pytest.raises(ProblemError, match="correction"):
        generate(act.model, [act.scheme(5)], peak=1.0, correction=(np.zeros(10), np.zeros(10)))


def _numpy_plan(act: LinearMaglevActuator, n: int, monkeypatch, **options):
    """A plan whose run takes the numpy path (the compiled kernel switched off)."""
    monkeypatch.setenv("COILBENCH_NO_COMPILE", "1")
    plan = act.plan(n, **options)
    assert plan._compiled_kernel() is None
    monkeypatch.delenv("COILBENCH_NO_COMPILE")
    return plan


@pytest.mark.parametrize("calibrated", [False, True])
def test_plan_run_takes_the_compiled_kernel_and_agrees_with_numpy(calibrated, monkeypatch) -> None:
    act = LinearMaglevActuator(coil_offsets=OFFSETS) if calibrated else LinearMaglevActuator()
    opts = {"correction": CORRECTION} if calibrated else {}
    for n in (5, 8):
        w, poses = _samples(act, n, 50_000)
        fast = act.plan(n, **opts)
        fast.compiled = True  # build at the first run (the default waits for 2**17 samples)
        got = fast.run(w, poses)
        assert fast._kernel is not None and fast._run_compiled(w, poses, 0.0) is not None
        ref = _numpy_plan(act, n, monkeypatch, **opts).run(w, poses)
        peak = np.abs(ref.currents).max()
        assert np.abs(got.currents - ref.currents).max() <= 1e-12 * peak
        assert np.abs(got.wrench_error - ref.wrench_error).max() <= 1e-12 * np.abs(w).max()
        assert (got.status == ref.status).all() and (got.iterations == -1).all()
        if calibrated:
            assert np.abs(got.commanded - ref.commanded).max() <= 1e-12 * peak


def test_plan_run_falls_back_to_numpy_for_what_the_kernel_refuses(monkeypatch) -> None:
    act = LinearMaglevActuator()
    w, poses = _samples(act, 5, 4000)
    plan = act.plan(5)
    plan.compiled = True
    bad = poses.copy()
    bad[1234, 0] = 1.0  # outside the stroke: the numpy path words the error
    with pytest.raises(OutOfStroke, match=r"px\[1234\]"):
        plan.run(w, bad)
    bad = poses.copy()
    bad[7, 1] = -1e-3  # outside the model's domain
    with pytest.raises(ProblemError, match=r"pz\[7\]"):
        plan.run(w, bad)
    huge = w.copy()
    huge[3] = [1e200, 0.0, 0.0]  # the kernel's wrench test fails: numpy decides the status
    ref = _numpy_plan(act, 5, monkeypatch).run(huge, poses)
    got = plan.run(huge, poses)
    assert (got.status == ref.status).all()


def test_plan_run_builds_a_kernel_only_once_it_pays(monkeypatch, tmp_path) -> None:
    """A kernel in the cache is taken at once; one not built yet only after 2**17 samples
    (a plan used briefly, say one build of a tolerance sweep, never waits for cc)."""
    monkeypatch.setenv("COILBENCH_CACHE", str(tmp_path))
    act = LinearMaglevActuator(coil_offsets=OFFSETS * 0.37)  # a model no other test builds
    w, poses = _samples(act, 5, 4000)
    plan = act.plan(5)
    assert plan.compiled is None
    plan.run(w, poses)
    assert plan._kernel is None and not list(tmp_path.glob("*.so"))  # numpy, nothing built
    big_w, big_p = np.tile(w, (262, 1)), np.tile(poses, (262, 1))  # 1 048 000 samples
    plan.run(big_w, big_p)  # past the 2**17th sample: built, then taken
    assert plan._kernel is not None and len(list(tmp_path.glob("*.so"))) == 1
    again = act.plan(5)  # a new plan of the same model: the cached kernel from the start
    again.run(w, poses)
    assert again._kernel is not None
    never = act.plan(5)
    never.compiled = False
    never.run(big_w, big_p)
    assert never._kernel is None
    with pytest.raises(ProblemError, match="compiled"):
        never.compiled = "yes"  # type: ignore[assignment]
