"""The compiled common path (allocator._native) against the same steps in Python.

Every case runs twice: with :mod:`allocator._native` and with it switched off (the
modules' ``NATIVE`` set to ``None``, as ``COILBENCH_NATIVE=0`` or a failed build leaves
it). The two must agree exactly: the same error and message, or arrays equal bit for
bit, and for the DAQP solve the same status and currents within round-off. The Python
side is the independent reference here only in the sense of a second implementation;
the answers of both are also held to the KKT conditions of the QP (an oracle that calls
neither).
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator

import numpy as np
import pytest

import allocator
import allocator.backends.daqp_ as daqp_mod
import allocator.problem as problem_mod
from allocator import AllocationProblem, Limits, ProblemError
from tests import REPO_ROOT
from tests.kernel_checks import count_workspaces

pytest.importorskip("daqp")

NATIVE = allocator._compiled.NATIVE


def test_native_is_built() -> None:
    """The install builds the extension (a compiler and Python's headers are on CI's
    machine); a silent fallback would hide a broken build."""
    if os.environ.get("COILBENCH_NATIVE", "1").strip() == "0":
        assert not allocator.native_available()
        pytest.skip("COILBENCH_NATIVE=0: switched off on purpose")
    assert allocator.native_available(), (
        "allocator._native was not built: pip install -e . needs a C compiler and "
        "Python's headers (setup.py)"
    )


needs_native = pytest.mark.skipif(NATIVE is None, reason="allocator._native not built")


def _outcome(fn: object, *args: object) -> object:
    try:
        return ("ok", fn(*args))  # type: ignore[operator]
    except ProblemError as exc:
        return ("error", str(exc))


def _same(a: object, b: object) -> None:
    assert a[0] == b[0], (a, b)  # type: ignore[index]
    if a[0] == "error":  # type: ignore[index]
        assert a == b
        return
    pa, pb = a[1], b[1]  # type: ignore[index]
    for name in ("effectiveness", "wrench", "weights", "lower", "upper"):
        if not hasattr(pa, name):
            continue
        x, y = getattr(pa, name), getattr(pb, name)
        if x is None or y is None:
            assert x is None and y is None
            continue
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes(), name
        assert not x.flags.writeable and not y.flags.writeable, name
        assert x.flags.c_contiguous and y.flags.c_contiguous, name


def _vectors(rng: np.random.Generator, count: int) -> Iterator[tuple[np.ndarray, ...]]:
    """Problems of every kind of fault the fused checks must catch, and good ones."""
    specials = [np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, -0.0, 5e-324, 1.0, 2.0, -1.0]
    for k in range(count):
        m, n = int(rng.integers(1, 5)), int(rng.integers(1, 9))
        if k % 17 == 0:
            n = 70  # beyond the fast path's length
        g = rng.normal(size=(m, n))
        w = rng.normal(size=m)
        d = rng.uniform(0.01, 1.0, size=n)
        for arr in (g, w, d):
            if rng.random() < 0.3:
                arr.flat[int(rng.integers(arr.size))] = specials[int(rng.integers(len(specials)))]
        if k % 13 == 0:
            g = np.asfortranarray(g)
        if k % 11 == 0:
            d = np.repeat(d, 2)[::2]  # a strided view
        if k % 19 == 0:
            with np.errstate(over="ignore"):  # (1e308 becomes inf: still a fault)
                w = w.astype(np.float32)
        yield g, w, d


@needs_native
def test_problem_construction_same_with_and_without_native(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(27)
    for g, w, d in _vectors(rng, 600):
        with_native = _outcome(AllocationProblem, g, w, d)
        monkeypatch.setattr(problem_mod, "NATIVE", None)
        without = _outcome(AllocationProblem, g, w, d)
        monkeypatch.setattr(problem_mod, "NATIVE", NATIVE)
        _same(with_native, without)


@needs_native
def test_limits_construction_same_with_and_without_native(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(2027)
    specials = [np.nan, np.inf, -np.inf, 1e308, 0.0, -0.0]
    for k in range(600):
        n = 70 if k % 23 == 0 else int(rng.integers(1, 9))
        lo = -rng.uniform(0, 2, size=n)
        hi = rng.uniform(0, 2, size=n)
        if k % 5 == 0:
            lo, hi = hi, lo  # crossed
        for arr in (lo, hi):
            if rng.random() < 0.3:
                arr[int(rng.integers(n))] = specials[int(rng.integers(len(specials)))]
        if k % 29 == 0:
            hi = hi[:-1] if n > 1 else hi
        with_native = _outcome(Limits, lo, hi)
        monkeypatch.setattr(problem_mod, "NATIVE", None)
        without = _outcome(Limits, lo, hi)
        monkeypatch.setattr(problem_mod, "NATIVE", NATIVE)
        _same(with_native, without)
        if with_native[0] == "ok":  # type: ignore[index]
            # the caller's arrays stay theirs: copies, not views
            lim = with_native[1]  # type: ignore[index]
            assert not np.shares_memory(lim.lower, lo) and not np.shares_memory(lim.upper, hi)


def _kkt_ok(p: AllocationProblem, i: np.ndarray) -> bool:
    """Independent check of an optimal answer of min Σ i²/d s.t. Γi = w, lo <= i <= hi:
    feasibility, and multipliers that certify it. Stationarity on the live coils (weight
    > 0) is ``2 i/d = Γᵀλ - μ_hi + μ_lo`` with μ >= 0 only on the bounds that hold; the
    multipliers come from a non-negative least-squares fit (λ split into two
    non-negative parts), and its residual must vanish."""
    from scipy.optimize import nnls

    g, w, d, lo, hi = p.effectiveness, p.wrench, p.weights, p.lower, p.upper
    scale = max(1.0, float(np.max(np.abs(i))))
    if np.max(np.abs(g @ i - w)) > 1e-7 * max(1.0, float(np.max(np.abs(w)))):
        return False
    if np.any(i < lo - 1e-9 * scale) or np.any(i > hi + 1e-9 * scale):
        return False
    live = d > 0  # a coil of weight 0 is held at 0: no stationarity of its own
    if np.any(i[~live] != 0.0):
        return False
    grad = 2.0 * i[live] / d[live]
    tol = 1e-7 * scale
    gl = g[:, live]
    cols = [gl.T, -gl.T]
    at_hi = np.flatnonzero(i[live] >= hi[live] - tol)
    at_lo = np.flatnonzero(i[live] <= lo[live] + tol)
    eye = np.eye(grad.shape[0])
    cols += [-eye[:, at_hi], eye[:, at_lo]]
    _, res = nnls(np.hstack(cols), grad, maxiter=5000)
    return bool(res <= 1e-6 * max(1.0, float(np.max(np.abs(grad)))))


def _problems(rng: np.random.Generator, count: int) -> Iterator[AllocationProblem]:
    for k in range(count):
        m = int(rng.integers(1, 4))
        n = int(rng.integers(m, 9))
        g = rng.normal(size=(m, n))
        w = rng.normal(size=m) * 3
        d = rng.uniform(0.05, 1.0, size=n)
        free = np.linalg.lstsq(g, w, rcond=None)[0]
        cap = float(np.max(np.abs(free))) * rng.uniform(0.3, 1.5)
        lo, hi = np.full(n, -cap), np.full(n, cap)
        if k % 7 == 0:
            lo[0] = hi[0] = 0.25 * cap  # a pinned coil
        if k % 9 == 0 and n > m:
            d[-1] = 0.0  # a coil faded out (the pinned one is coil 0)
        yield AllocationProblem(g, w, d, limits=Limits(lo, hi))


@needs_native
def test_daqp_solve_same_with_and_without_native(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(7)
    on = allocator.Allocator("daqp")
    monkeypatch.setattr(daqp_mod, "NATIVE", None)
    off = allocator.Allocator("daqp")
    monkeypatch.setattr(daqp_mod, "NATIVE", NATIVE)
    statuses: dict[str, int] = {}
    for p in _problems(rng, 800):
        a, b = on.solve(p), off.solve(p)
        assert a.status == b.status
        statuses[a.status] = statuses.get(a.status, 0) + 1
        scale = max(1.0, float(np.max(np.abs(b.currents))))
        assert np.max(np.abs(a.currents - b.currents)) <= 1e-12 * scale
        if a.status == "optimal":
            assert _kkt_ok(p, a.currents)
    # the set covers both outcomes: the demand met within the box, and not
    assert statuses.get("optimal", 0) > 100 and len(statuses) > 1, statuses


@needs_native
def test_daqp_native_path_is_taken() -> None:
    """The compiled workspace answers the common problem (not the Python steps)."""
    rng = np.random.default_rng(1)
    typed = allocator.Allocator("daqp")
    # a problem of the common kind: every weight > 0, the demand met within the box
    p = next(q for q in _problems(rng, 50) if typed.solve(q).status == "optimal")
    assert p.weights.min() > 0
    typed.solve(p)  # (its workspace is the one used last)
    slot = typed._backend._hot  # type: ignore[attr-defined]
    assert slot is not None and slot.native is not None
    out = slot.native.solve(p.effectiveness, p.wrench, p.weights, p.lower, p.upper, True)
    assert isinstance(out, tuple)
    assert np.array_equal(out[0], typed.solve(p).currents)


@needs_native
def test_native_sample_checks_name_the_field() -> None:
    """The fused checks of the per-sample path (Plan's check=True) fail over to the
    Python check, which names the field; the Python path gives the same error."""
    typed = allocator.Allocator("daqp")
    rng = np.random.default_rng(3)
    p = next(q for q in _problems(rng, 50) if typed.solve(q).status == "optimal")
    typed.solve(p)
    assert typed._backend._hot.native is not None  # type: ignore[attr-defined]
    backend = typed._backend  # type: ignore[attr-defined]
    g, w, d = p.effectiveness.copy(), p.wrench.copy(), p.weights.copy()
    lo, hi = p.lower.copy(), p.upper.copy()
    compiled = backend._hot.native
    for field, arr, idx in (("effectiveness", g, (0, 0)), ("wrench", w, 0), ("lower", lo, 0)):
        saved = arr[idx]
        arr[idx] = np.nan
        messages = []
        for native in (compiled, None):
            backend._hot.native = native
            with pytest.raises(ProblemError) as err:
                backend.solve_sample(g, w, d, lo, hi, True)
            messages.append(str(err.value))
        backend._hot.native = compiled
        assert messages[0] == messages[1]
        assert field in messages[0], messages[0]
        arr[idx] = saved


@needs_native
def test_workspace_refuses_bad_arguments() -> None:
    with pytest.raises(ValueError, match="m <= n"):
        NATIVE.Workspace(4, 3, {}, 1e-7)
    with pytest.raises(ValueError, match="no setting"):
        NATIVE.Workspace(2, 3, {"primal_toll": 1e-9}, 1e-7)
    with pytest.raises(ValueError, match="rtol"):
        NATIVE.Workspace(2, 3, {}, 0.0)
    ws = NATIVE.Workspace(2, 3, {}, 1e-7)
    assert ws.shape == (2, 3)
    g, w, d, b = np.eye(2, 3), np.ones(2), np.ones(3), np.ones(3)
    x, iters = ws.solve(g, w, d, -b, b, True)  # type: ignore[misc]
    assert np.array_equal(x, [1.0, 1.0, 0.0]) and iters >= 0
    assert ws.solve(g, 3 * w, d, -b, b, True) == -2  # the box cannot meet the demand
    assert ws.solve(g, w, d, -b, b.copy() * np.nan, True) == -1  # a NaN bound
    assert ws.solve(g[:, :2], w, d, -b, b, True) == -3  # another shape
    # any strides are read in place: a transposed Γ gives the same answer
    xt, _ = ws.solve(np.ascontiguousarray(g.T).T, w, d, -b, b, True)  # type: ignore[misc]
    assert np.array_equal(xt, x)
    assert ws.solve(g.astype(np.float32), w, d, -b, b, True) == -3  # another dtype
    assert ws.solve(g, w, np.zeros(3), -b, b, True) == -3  # weights 0: reduced form
    with pytest.raises(TypeError):
        ws.solve(g, w, d, -b, b)
    blank = NATIVE.Workspace.__new__(NATIVE.Workspace)  # never set up: refused, no crash
    with pytest.raises(RuntimeError, match="not set up"):
        blank.solve(g, w, d, -b, b, True)
    with pytest.raises(RuntimeError, match="already set up"):
        ws.__init__(2, 3, {}, 1e-7)  # type: ignore[misc]


def test_python_steps_pass_the_construction_and_sample_tests() -> None:
    """The fallback (no compiled path) passes the validation, limits, sample-path,
    adversarial and planar one-pose tests: the same files, run with COILBENCH_NATIVE=0."""
    if NATIVE is None:
        pytest.skip("this run is the fallback already")
    env = dict(os.environ, COILBENCH_NATIVE="0")
    files = [
        "tests/allocator/test_validation.py",
        "tests/allocator/test_sample_path.py",
        "tests/allocator/test_limits.py",
        "tests/allocator/test_adversarial_core.py",
        "tests/plants/maglev/planar/test_planar_one_pose.py",
        "tests/allocator/test_native.py",
    ]
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *files],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
        check=False,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]


@needs_native
def test_daqp_plan_same_with_and_without_native(monkeypatch: pytest.MonkeyPatch) -> None:
    """A constrained plan along the stroke (Γ a strided view, coils fading in and out,
    the peak box and the slew window binding): the same statuses and currents."""
    from allocator.limits import Amplifier
    from plants.maglev.actuator import LinearMaglevActuator

    act = LinearMaglevActuator()
    p = act.params
    amp = Amplifier(p.peak_current, p.supply_voltage, p.resistance, p.inductance)

    def plan() -> allocator.Plan:
        return allocator.Plan(act.model, act.scheme(5), "daqp", amplifier=amp, dt=1e-4)

    on = plan()
    monkeypatch.setattr(daqp_mod, "NATIVE", None)
    off = plan()
    monkeypatch.setattr(daqp_mod, "NATIVE", NATIVE)
    lo, hi = act.scheme(5).stroke
    xs = np.linspace(lo, hi, 402)[1:-1]
    rng = np.random.default_rng(5)
    statuses = set()
    for k, x in enumerate(xs):
        # the demand grows along the stroke until the box binds and then misses
        w = np.array([20.0, 60.0, 0.5]) * (1 + 4 * k / xs.size) * rng.uniform(0.9, 1.1, 3)
        pose = np.array([x, 1e-3, 0.0])
        a, b = on.step(w, pose), off.step(w, pose)
        assert a.status == b.status
        statuses.add(a.status)
        assert np.max(np.abs(a.currents - b.currents)) <= 1e-12 * max(
            1.0, float(np.max(np.abs(b.currents)))
        )
    assert "optimal" in statuses and len(statuses) > 1, statuses
    # the compiled workspaces answered (a second pass, each workspace behind a counter)
    counters = count_workspaces(on)
    for x in xs:
        on.step(np.array([20.0, 60.0, 0.5]), np.array([x, 1e-3, 0.0]))
    assert sum(c.answers for c in counters) > xs.size // 2


@needs_native
def test_solve3_equals_solve_one_to_the_last_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    """closed_form.solve_one in C against its Python floats: the same currents bit for
    bit (float.hex), or None for both, on random, near-singular and faulty samples."""
    from allocator.backends import closed_form

    rng = np.random.default_rng(16)
    specials = [np.nan, np.inf, -np.inf, 1e308, -1e300, 1e-300, 0.0, -0.0, 5e-324]
    cases = 0
    nones = 0
    for k in range(3000):
        a = int(rng.integers(0, 9))
        g = rng.normal(size=(a, 3)) * 10.0 ** rng.integers(-3, 4)
        if k % 5 == 0 and a > 1:
            g[:, 2] = g[:, 0] * 2.0 + rng.normal(size=a) * 1e-9  # near-singular
        d = rng.uniform(0.0, 1.0, size=a)
        w = rng.normal(size=3) * 10.0 ** rng.integers(-3, 4)
        for arr in (g, d, w):
            if arr.size and rng.random() < 0.15:
                arr.flat[int(rng.integers(arr.size))] = specials[int(rng.integers(len(specials)))]
        cols = [tuple(c) for c in g.tolist()]
        dl, wl = d.tolist(), w.tolist()
        got = closed_form.solve_one(cols, dl, wl)
        monkeypatch.setattr(closed_form, "_NATIVE", None)
        want = closed_form.solve_one(cols, dl, wl)
        monkeypatch.setattr(closed_form, "_NATIVE", NATIVE)
        cases += 1
        if want is None:
            nones += 1
            assert got is None
        else:
            assert got is not None
            assert [v.hex() for v in got] == [v.hex() for v in want]
    assert 0 < nones < cases  # both outcomes were exercised
    # anything but lists or tuples of floats is the Python function's (ints, numpy floats)
    g3 = [(1, 0, 0), (0, 1, 0), (0, 0, 1)]
    assert NATIVE.solve3(g3, [1.0] * 3, [1.0, 2.0, 3.0], 1e-12, 1e-7) is NotImplemented
    assert closed_form.solve_one(g3, [1.0] * 3, [1.0, 2.0, 3.0]) == [1.0, 2.0, 3.0]
    with pytest.raises(ValueError):  # (zip strict: one weight per column)
        closed_form.solve_one([(1.0, 0.0, 0.0)], [1.0, 1.0], [1.0, 0.0, 0.0])


@needs_native
def test_floor_clear_only_where_the_floor_holds() -> None:
    """floor_clear says True only where σ_min(S Γ D^½) >= floor (numpy's eigenvalues, an
    independent computation) and LAPACK's Cholesky of S Γ D Γᵀ S − f² I succeeds; near
    the floor it leaves the decision to the caller."""
    from allocator.backends.closed_form import floor_clear

    rng = np.random.default_rng(6)
    clear = undecided = 0
    for k in range(3000):
        m, a = int(rng.integers(1, 9)), int(rng.integers(1, 49))
        g = rng.normal(size=(m, a)) * 10.0 ** rng.integers(-2, 3)
        if k % 3 == 0 and a > 1:
            g[-1] = g[0] * 0.5 + rng.normal(size=a) * 10.0 ** rng.integers(-12, -1)
        if k % 4 == 0:
            g = np.asfortranarray(g)
        scale = rng.uniform(0.1, 2.0, m)
        d = rng.uniform(0.0, 1.0, a)
        gs = g * scale[:, None] * np.sqrt(d)[None, :]
        sig = float(np.sqrt(max(np.linalg.eigvalsh(gs @ gs.T)[0], 0.0)))
        # floors around σ_min, the borderline cases included
        floor = sig * float(rng.choice([0.0, 0.5, 0.999999, 1.0, 1.000001, 2.0]))
        got = floor_clear(g, scale, d, floor)
        if got:
            clear += 1
            assert sig >= floor
            np.linalg.cholesky(gs @ gs.T - floor**2 * np.eye(m))  # succeeds
        else:
            undecided += 1
    assert clear > 500 and undecided > 500
    nan = np.ones((2, 3))
    nan[0, 0] = np.nan
    assert floor_clear(nan, np.ones(2), np.ones(3), 0.0) is False
    assert floor_clear(np.ones((9, 3)), np.ones(9), np.ones(3), 0.0) is False  # m > 8


@needs_native
def test_planar_daqp_plan_same_with_and_without_native(monkeypatch: pytest.MonkeyPatch) -> None:
    """The planar plan on DAQP (48 coils padded with weight-0 ones: the reduced form,
    whose columns the compiled workspace gathers itself), peak box and slew window: the
    same statuses and currents with and without the compiled path."""
    from plants.maglev.planar.actuator import PlanarMaglevActuator

    act = PlanarMaglevActuator()
    on = act.plan("daqp", amplifier=act.amplifier())
    monkeypatch.setattr(daqp_mod, "NATIVE", None)
    off = act.plan("daqp", amplifier=act.amplifier())
    monkeypatch.setattr(daqp_mod, "NATIVE", NATIVE)
    (x0, x1), (y0, y1) = act.schedule().stroke
    t = np.linspace(0.05, 0.95, 120)
    p = act.params
    rng = np.random.default_rng(9)
    statuses = set()
    for k, f in enumerate(t):
        pose = np.array([x0 + (x1 - x0) * f, y0 + (y1 - y0) * f, float(p.gap), 0.0, 0.0, 0.0])
        # hover, then a demand that grows until the slew window binds
        w = np.array([0.0, 0.0, p.mass * 9.81, 0.0, 0.0, 0.0])
        w[:3] += rng.normal(0, 1, 3) * (1 + 60 * k / t.size)
        a, b = on.step(w, pose), off.step(w, pose)
        assert a.status == b.status
        statuses.add(a.status)
        scale = max(1.0, float(np.abs(b.currents).max()))
        assert np.max(np.abs(a.currents - b.currents)) <= 1e-12 * scale
    assert "optimal" in statuses, statuses
    # the compiled workspaces answered the reduced form (a second pass behind counters)
    on.reset()
    counters = count_workspaces(on)
    hover = np.array([0.0, 0.0, p.mass * 9.81, 0.0, 0.0, 0.0])
    for f in t:
        on.step(hover, np.array([x0 + (x1 - x0) * f, y0 + (y1 - y0) * f, float(p.gap), 0, 0, 0]))
    assert sum(c.reduced for c in counters) > t.size // 2
