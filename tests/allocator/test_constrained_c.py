"""The constrained commutation C (allocator.emit_limits) against the engine and physics.

Oracles: the Python :meth:`allocator.Plan.step` on DAQP sample by sample (the C must
reproduce its currents within 1e-9 A and its status), and independently of both the
demand and the box (optimal samples) and scipy's BVLS stage-1 optimum (wrench-limited
samples: the C's weighted wrench error must be the least the box allows).
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from allocator.emit_limits import (
    STATUS_OF,
    CompiledConstrained,
    DaqpSourcesMissing,
    count_allocations,
    daqp_sources,
    generate_constrained,
    write_sources,
)
from allocator.errors import BackendNotFound, ProblemError, UnsupportedLimit
from allocator.limits import Amplifier
from allocator.problem import Limits
from benchmarks.export.constrained import Move, constrained_plan, fast_move
from benchmarks.export.variants import variant
from plants.maglev.actuator import LinearMaglevActuator

pytestmark = pytest.mark.skipif(
    shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler"
)

#: Samples of the test move: 0.3 s at 10 kHz, the first leg's acceleration and braking
#: (233 samples whose demand the 12 V window cannot meet, measured).
K = 3000


@pytest.fixture(scope="module")
def act() -> LinearMaglevActuator:
    return LinearMaglevActuator()


@pytest.fixture(scope="module")
def move(act: LinearMaglevActuator) -> Move:
    return fast_move(act, K)


@pytest.fixture(scope="module")
def nominal(act: LinearMaglevActuator) -> CompiledConstrained:
    return CompiledConstrained(constrained_plan(act))


def _python(plan, move: Move) -> tuple[np.ndarray, list[str], list[int | None], list]:
    plan.reset(move.start)
    cur, status, iters, probs = [], [], [], []
    for j in range(len(move)):
        r = plan.step(move.wrenches[j], move.poses[j], move.velocities[j])
        cur.append(r.currents)
        status.append(r.status)
        iters.append(r.iterations)
        probs.append(r.problem)
    return np.array(cur), status, iters, probs


@pytest.fixture(scope="module")
def python_nominal(act: LinearMaglevActuator, move: Move):
    return _python(constrained_plan(act), move)


def test_equal_to_plan_step_on_the_fast_move(nominal, python_nominal, move) -> None:
    cur, _err, code, iters, _ = nominal.run(move.wrenches, move.poses, move.velocities, move.start)
    ref, status, py_iters, probs = python_nominal
    c_status = [STATUS_OF.get(int(c), str(c)) for c in code]
    assert c_status == status
    # the move has samples of both kinds, and bounds active on both
    assert status.count("wrench_limited") >= 50 and status.count("optimal") >= 1000
    on_bound = [
        bool(np.any(np.isclose(ref[j], p.lower, atol=1e-9, rtol=0) & (p.weights > 0)))
        or bool(np.any(np.isclose(ref[j], p.upper, atol=1e-9, rtol=0) & (p.weights > 0)))
        for j, p in enumerate(probs)
    ]
    assert sum(on_bound[j] for j in range(K) if status[j] == "optimal") >= 100
    assert np.abs(cur - ref).max() <= 1e-9
    # the same QPs: DAQP's iteration count of every sample is the engine's
    assert iters.tolist() == py_iters


def test_answers_against_the_problem_and_bvls(nominal, python_nominal, move) -> None:
    cur, err, code, _, _ = nominal.run(move.wrenches, move.poses, move.velocities, move.start)
    _ref, _status, _it, probs = python_nominal
    s = LinearMaglevActuator().priority_weights
    for j in range(0, K, 7):
        p = probs[j]
        i = cur[j]
        on = p.weights > 0
        assert np.all(i[~on] == 0.0)
        assert np.all(i >= p.lower - 1e-9) and np.all(i <= p.upper + 1e-9)
        assert np.allclose(err[j], p.effectiveness @ i - p.wrench, rtol=0, atol=1e-12)
        if code[j] == 0:
            assert np.abs(err[j]).max() <= 1e-7 * np.abs(p.wrench).max()
        else:
            assert code[j] == 5
            g = s[:, None] * p.effectiveness[:, on]
            best = lsq_linear(g, s * p.wrench, bounds=(p.lower[on], p.upper[on]), method="bvls")
            ours = np.linalg.norm(s * err[j])
            assert ours <= np.linalg.norm(g @ best.x - s * p.wrench) * (1 + 1e-9) + 1e-12
            assert ours > 1e-6  # a real shortfall, reported as such


def test_fitted_model_equal_to_plan_step(act, move, monkeypatch) -> None:
    """The fitted map along the move's first 14 300 samples: sample 14 235 is one where
    DAQP's stage-1 point lies on no optimal face and the Python driver falls back to
    scipy's BVLS (the C to its own bounded least squares): the branch is reached."""
    import allocator.backends._driver as driver

    var = variant(act, "fitted")
    k = 14_300
    long = fast_move(act, k)
    plan = constrained_plan(act, var)
    cc = CompiledConstrained(plan)
    cur, _err, code, _, _ = cc.run(long.wrenches, long.poses, long.velocities, long.start)
    calls = []
    real = driver.bvls_stage1
    monkeypatch.setattr(driver, "bvls_stage1", lambda *a: calls.append(1) or real(*a))
    ref, status, _it, _p = _python(constrained_plan(act, var), long)
    assert calls  # the fallback branch is on this move
    assert [STATUS_OF.get(int(c)) for c in code] == status
    assert np.abs(cur - ref).max() <= 1e-9
    # the commands carry the fitted model's amplifier correction
    plan.reset(long.start)
    r = plan.step(long.wrenches[0], long.poses[0], long.velocities[0])
    out = np.zeros(act.n_coils)
    assert (
        cc._lib.cbl_commands(
            np.ascontiguousarray(cur[0]).ctypes.data_as(_dp()), out.ctypes.data_as(_dp())
        )
        == 0
    )
    assert r.commanded is not None
    assert np.allclose(out, r.commanded, rtol=0, atol=1e-9)


def _dp():
    import ctypes

    return ctypes.POINTER(ctypes.c_double)


def test_return_codes_for_bad_input(nominal, act, move) -> None:
    cur, _e, code, _i, _ = nominal.run(
        move.wrenches[:200], move.poses[:200], move.velocities[:200], move.start
    )
    j = int(np.flatnonzero(code[1:] == 0)[0]) + 1
    w, pose, nu, prev = move.wrenches[j], move.poses[j], move.velocities[j], cur[j - 1]
    assert nominal.step(w, pose, nu, prev)[0] == 0
    for bad in (np.nan, np.inf, -np.inf):
        for which in range(4):
            args = [w.copy(), pose.copy(), nu.copy(), prev.copy()]
            args[which][0] = bad
            code, cur, err, _ = nominal.step(*args)
            assert code == 4, (which, bad)
            assert np.isnan(cur).all() and np.isnan(err).all()  # nothing written
    outside = pose.copy()
    outside[0] = 1.0
    assert nominal.step(w, outside, nu, prev)[0] == 1
    # a previous current so large that the window's width is lost: the engine raises
    huge = prev.copy()
    huge[0] = 1e300
    assert nominal.step(w, pose, nu, huge)[0] == 4
    plan = constrained_plan(act)
    with pytest.raises(ProblemError, match="previous_currents"), np.errstate(over="ignore"):
        plan.reset(huge)
        plan.step(w, pose, nu)
    # a workspace that was never set up
    import ctypes

    blank = ctypes.create_string_buffer(len(nominal._ws))
    cur = np.zeros(act.n_coils)
    err = np.zeros(3)
    it = ctypes.c_long(0)
    d = _dp()
    code = nominal._lib.cbl_step(
        blank,
        np.ascontiguousarray(pose).ctypes.data_as(d),
        np.ascontiguousarray(w).ctypes.data_as(d),
        None,
        None,
        cur.ctypes.data_as(d),
        err.ctypes.data_as(d),
        ctypes.byref(it),
    )
    assert code == 8


def test_no_window_without_previous_currents(nominal, act, move) -> None:
    """prev NULL: the peak box only, as a plan without previous currents."""
    plan = constrained_plan(act)
    for j in (0, 400, 1200):
        plan.reset()
        r = plan.step(move.wrenches[j], move.poses[j], move.velocities[j])
        code, cur, _, _ = nominal.step(move.wrenches[j], move.poses[j], move.velocities[j])
        assert STATUS_OF[code] == r.status
        assert np.abs(cur - r.currents).max() <= 1e-9


def test_infeasible_demand_is_wrench_limited_not_clipped(nominal, act, move) -> None:
    """A demand beyond the peak box: the priority answer, never the clipped closed form."""
    w = np.array([0.0, 400.0, 0.0])  # far beyond 10 A on every coil
    code, cur, err, _ = nominal.step(w, move.poses[0])
    plan = constrained_plan(act)
    r = plan.step(w, move.poses[0])
    assert code == 5 and r.status == "wrench_limited"
    assert np.abs(cur - r.currents).max() <= 1e-9
    assert np.abs(cur).max() <= act.params.peak_current * (1 + 1e-12)
    assert err[1] < -100.0  # the shortfall in Fz


def test_iteration_bound_and_no_allocation_per_step(nominal, move) -> None:
    """cbl_init allocates (DAQP's workspaces), cbl_step never; iterations are bounded.

    The bound: at most four DAQP solves a sample (fast path, equality QP, stage 1, stage 2),
    each within DAQP's iteration limit (10 000; stage 1's proximal loop within twice it):
    5·10⁴ (docs/export.md); on the move far fewer."""
    _cur, _e, _c, iters, _ = nominal.run(move.wrenches, move.poses, move.velocities, move.start)
    assert iters.max() <= 5 * 10_000
    assert iters.min() >= 1
    counts = count_allocations(
        nominal.source, move.wrenches, move.poses, move.velocities, move.start
    )
    if counts is None:
        pytest.skip("the linker has no --wrap (not GNU ld)")
    assert counts["init"] > 0  # the counter sees DAQP's allocations
    assert counts["run"] == 0
    assert counts["max_iterations"] == iters.max()


def test_deterministic(nominal, move) -> None:
    a = nominal.run(move.wrenches[:500], move.poses[:500], move.velocities[:500], move.start)
    b = nominal.run(move.wrenches[:500], move.poses[:500], move.velocities[:500], move.start)
    assert np.array_equal(a[0], b[0], equal_nan=True) and np.array_equal(a[2], b[2])


def test_compiles_strict_at_o2_with_only_its_folders(act, tmp_path: Path) -> None:
    src = generate_constrained(constrained_plan(act))
    write_sources(src, tmp_path)
    inc = daqp_sources() / "include"
    cc = shutil.which("cc") or "gcc"
    for opt in ("-O2", "-O3"):
        done = subprocess.run(
            [
                cc,
                "-std=c99",
                opt,
                "-Wall",
                "-Wextra",
                "-Werror",
                "-pedantic",
                f"-I{inc}",
                "-c",
                str(tmp_path / "constrained.c"),
                "-o",
                str(tmp_path / "c.o"),
            ],
            capture_output=True,
            text=True,
            cwd=tmp_path,
        )
        assert done.returncode == 0, done.stderr


def test_missing_daqp_sources_is_a_typed_error(act, tmp_path: Path) -> None:
    (tmp_path / "include").mkdir()
    with pytest.raises(DaqpSourcesMissing, match=r"DAQP 0\.11\.0 C sources"):
        daqp_sources(tmp_path)
    assert issubclass(DaqpSourcesMissing, BackendNotFound)
    plan = constrained_plan(act)
    with pytest.raises(DaqpSourcesMissing, match=re.escape(str(tmp_path))):
        CompiledConstrained(plan, daqp_dir=tmp_path)
    # the C is still generated (writing it needs no DAQP)
    assert "cbl_step" in generate_constrained(plan).source


def test_refuses_what_it_does_not_carry(act) -> None:
    p = act.params
    amp = Amplifier(p.peak_current, 12.0, p.resistance, p.inductance)
    with pytest.raises(ProblemError, match="daqp"):
        generate_constrained(act.plan(6, "closed-form", amplifier=amp))
    with pytest.raises(UnsupportedLimit, match="limits"):
        generate_constrained(act.plan(6, "daqp", limits=Limits(-5.0, 5.0), amplifier=amp))
    with pytest.raises(ProblemError, match="amplifier"):
        generate_constrained(act.plan(6, "daqp"))
    with pytest.raises(ProblemError, match="mode"):
        generate_constrained(act.plan(6, "daqp", amplifier=amp, mode="wls"))
    with pytest.raises(ProblemError, match="settings"):
        generate_constrained(act.plan(6, "daqp", amplifier=amp, settings={"primal_tol": 1e-8}))
    with pytest.raises(ProblemError, match="Plan"):
        generate_constrained(object())


def test_peak_current_inf_is_emitted(act) -> None:
    p = act.params
    amp = Amplifier(math.inf, 12.0, p.resistance, p.inductance)
    src = generate_constrained(act.plan(6, "daqp", amplifier=amp, dt=1e-4))
    assert "HUGE_VAL" in src.source


@pytest.mark.parametrize("level", [0.5, 3.0, 9.0])
def test_forced_and_overridden_coils_as_the_engine(nominal, act, move, level) -> None:
    """Previous currents the window cannot bring to 0 (or into the box) within a sample:
    coils forced into the problem with weight 1e-6, windows overriding the peak box
    (pinned coils), as :func:`allocator.limits.slew_bounds` has it."""
    rng = np.random.default_rng(int(level * 10))
    plan = constrained_plan(act)
    seen_forced = seen_override = False
    for j in (0, 900, 2100):
        prev = level * rng.choice([-1.0, 1.0], act.n_coils)
        plan.reset(prev)
        r = plan.step(move.wrenches[j], move.poses[j], move.velocities[j])
        seen_forced |= bool(r.extras.get("forced_coils"))
        seen_override |= bool(r.extras.get("slew_overrides"))
        code, cur, _err, _ = nominal.step(move.wrenches[j], move.poses[j], move.velocities[j], prev)
        assert STATUS_OF.get(code) == r.status, (j, code, r.status, r.message)
        assert np.abs(cur - r.currents).max() <= 1e-9
    assert seen_forced and seen_override
