"""No hangs (issue 10): every solver call stops at a time or iteration limit.

Each backend sets its solver's own limit in ``DEFAULT_SETTINGS`` (a user's setting of the
same name overrides it). A tiny limit set through the settings must end the kernel FAILED
with a message naming the limit, and an allocation that needs that solve
``"solver_failed"``. The inputs a user measured hanging (``qpsolvers:highs`` for 150 s and
more on Γ = 0, Γ×1e-12, Γ×1e6, a 1e15 box, w×1e12; ``qpsolvers:proxqp`` with ±inf
bounds) run in a child process with a timeout, so that a hang fails the test instead of
hanging CI; so do the raw kernel calls that hung before the limits (HiGHS's stage 1 on
Γ = 0, which never stops without ``time_limit``; ProxQP's stage 1 on Γ×1e-6, w×1e12 with
±inf bounds, which ran 10⁵ outer iterations of up to 1500 inner ones each).
"""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import numpy as np
import pytest

from allocator import AllocationProblem, Allocator, Limits
from tests import REPO_ROOT

ROOT = REPO_ROOT

G = [[1.0, 0.5, 0.2, 0.1], [0.0, 1.0, 0.3, -0.2], [0.3, 0.0, 1.0, 0.4]]
W = [1.0, 1.0, 0.5]
BOX = 2.0

#: (backend, a tiny limit set through its settings, the setting named in the message)
TINY_LIMITS: list[tuple[str, dict[str, Any], str]] = [
    ("osqp", {"max_iter": 1}, "max_iter"),
    ("osqp", {"time_limit": 1e-9}, "time_limit"),
    ("clarabel", {"max_iter": 1}, "max_iter"),
    ("clarabel", {"time_limit": 1e-9}, "time_limit"),
    ("cvxpy", {"max_iter": 1}, "max_iter"),
    ("cvxpy", {"time_limit": 1e-9}, "time_limit"),
    ("cvxpy:OSQP", {"max_iter": 1}, "max_iter"),
    ("cvxpy:OSQP", {"time_limit": 1e-9}, "time_limit"),
    ("cvxpy:SCS", {"max_iters": 1}, "max_iters"),
    ("cvxpy:SCS", {"time_limit_secs": 1e-9}, "time_limit_secs"),
    ("cvxpy:PIQP", {"max_iter": 1}, "max_iter"),
    ("cvxpy:PROXQP", {"max_iter": 1}, "max_iter"),
    ("cvxpy:HIGHS", {"time_limit": 1e-9}, "time_limit"),
    ("cvxpy:DAQP", {"iter_limit": 1}, "iter_limit"),
    ("qpsolvers:highs", {"time_limit": 1e-9}, "time_limit"),
    ("qpsolvers:osqp", {"max_iter": 1}, "max_iter"),
    ("qpsolvers:osqp", {"time_limit": 1e-9}, "time_limit"),
    ("qpsolvers:clarabel", {"max_iter": 1}, "max_iter"),
    ("qpsolvers:clarabel", {"time_limit": 1e-9}, "time_limit"),
    ("qpsolvers:scs", {"max_iters": 1}, "max_iters"),
    ("qpsolvers:scs", {"time_limit_secs": 1e-9}, "time_limit_secs"),
    ("qpsolvers:proxqp", {"max_iter": 1}, "max_iter"),
    ("qpsolvers:piqp", {"max_iter": 1}, "max_iter"),
]

#: the setting that bounds each backend by default, and its documented value
DEFAULT_LIMITS: list[tuple[str, str, float]] = [
    ("osqp", "max_iter", 20000),
    ("osqp", "time_limit", 1.0),
    ("clarabel", "max_iter", 200),
    ("clarabel", "time_limit", 1.0),
    ("cvxpy", "max_iter", 200),
    ("cvxpy", "time_limit", 1.0),
    ("cvxpy:OSQP", "time_limit", 1.0),
    ("cvxpy:SCS", "time_limit_secs", 1.0),
    ("cvxpy:PIQP", "max_iter", 250),
    ("cvxpy:PROXQP", "max_iter", 1000),
    ("cvxpy:HIGHS", "time_limit", 1.0),
    ("cvxpy:DAQP", "iter_limit", 1000),
    ("qpsolvers:highs", "time_limit", 1.0),
    ("qpsolvers:osqp", "time_limit", 1.0),
    ("qpsolvers:clarabel", "time_limit", 1.0),
    ("qpsolvers:scs", "time_limit_secs", 1.0),
    ("qpsolvers:proxqp", "max_iter", 1000),
    ("qpsolvers:piqp", "max_iter", 250),
    ("qpsolvers:daqp", "iter_limit", 1000),
]


def _need(name: str) -> None:
    """Skip unless the backend's packages (and its solver) are installed."""
    base, _, sub = name.partition(":")
    if base == "osqp":
        pytest.importorskip("osqp")
    elif base == "clarabel":
        pytest.importorskip("clarabel")
    elif base == "cvxpy":
        cp = pytest.importorskip("cvxpy")
        solver = (sub or "CLARABEL").upper()
        if solver not in cp.installed_solvers():
            pytest.skip(f"cvxpy solver {solver} is not installed")
    elif base == "qpsolvers":
        qpsolvers = pytest.importorskip("qpsolvers")
        if sub not in qpsolvers.available_solvers:
            pytest.skip(f"qpsolvers solver {sub} is not installed")


def _ids(cases: list[tuple[Any, ...]]) -> list[str]:
    return [f"{c[0]}-{c[1] if isinstance(c[1], str) else next(iter(c[1]))}" for c in cases]


@pytest.mark.parametrize(("name", "key", "value"), DEFAULT_LIMITS, ids=_ids(DEFAULT_LIMITS))
def test_default_limit_and_user_override(name: str, key: str, value: float) -> None:
    _need(name)
    be: Any = Allocator(name).backend
    assert be.settings[key] == value
    # the user's setting replaces the default, unchanged
    override: dict[str, Any] = {key: 3}
    be = Allocator(name, **override).backend
    assert be.settings[key] == 3


@pytest.mark.parametrize(("name", "settings", "key"), TINY_LIMITS, ids=_ids(TINY_LIMITS))
def test_kernel_out_of_its_limit_is_failed(name: str, settings: dict[str, Any], key: str) -> None:
    _need(name)
    from allocator.backends._qp import FAILED

    be: Any = Allocator(name, **settings).backend
    g = np.array(G)
    w = np.array(W)
    lb = np.full(4, -BOX)
    ub = np.full(4, BOX)
    # the least-squares forms on a demand the box cannot meet, so that bounds are active
    # and no solver is done in one iteration
    for form, raw in (
        ("E", be._eq(g, w, lb, ub, None)),
        ("L", be._ls(g, 10 * w, lb, ub, None)),
        ("W", be._wls(g, 10 * w, lb, ub, 1e6, None)),
    ):
        assert raw.state == FAILED, (form, raw.state, raw.message)
        assert key in raw.message, (form, raw.message)


@pytest.mark.parametrize(("name", "settings", "key"), TINY_LIMITS, ids=_ids(TINY_LIMITS))
def test_allocation_out_of_its_limit_is_solver_failed(
    name: str, settings: dict[str, Any], key: str
) -> None:
    _need(name)
    # a demand the box cannot meet: no active-set polish can certify a feasible point
    prob = AllocationProblem(G, [10.0, 10.0, 5.0], limits=Limits(-BOX, BOX))
    res = Allocator(name, **settings).solve(prob)
    assert res.status == "solver_failed", (res.status, res.message)
    assert key in res.message, res.message


# ---- the measured hangs, in a child process with a timeout -----------------------------

#: hang inputs: name -> (Γ factor, w factor, lower, upper)
HANG_CASES: dict[str, tuple[float, float, float, float]] = {
    "gamma_zero": (0.0, 1.0, -BOX, BOX),
    "gamma_1e-12": (1e-12, 1.0, -BOX, BOX),
    "gamma_1e6": (1e6, 1.0, -BOX, BOX),
    "box_1e15": (1.0, 1.0, -1e15, 1e15),
    "w_1e12": (1.0, 1e12, -BOX, BOX),
    "inf_bounds": (1.0, 1.0, -np.inf, np.inf),
}
HANG_BACKENDS = ("qpsolvers:highs", "qpsolvers:proxqp")
#: [s] the bound on the whole child: a hang guard, far above any machine's run (about 2 s here)
HANG_GUARD_S = 300

_CHILD = """
import json, sys, time
import numpy as np
import allocator
from allocator.backends._qp import FAILED, SOLVED

G = np.array({G!r}); W = np.array({W!r})
CASES = json.loads({cases!r})
def emit(**kw):
    print(json.dumps(kw), flush=True)

for be_name in {backends!r}:
    for mode in ("priority", "wls"):
        al = allocator.Allocator(be_name, mode=mode)
        for case, (gs, ws, lo, hi) in CASES.items():
            p = allocator.AllocationProblem(gs * G, ws * W, limits=allocator.Limits(lo, hi))
            t = time.perf_counter()
            try:
                r = al.solve(p)
                out = dict(status=r.status, message=r.message)
            except Exception as exc:  # reported, and the test fails
                out = dict(status="raised", message=f"{{type(exc).__name__}}: {{exc}}")
            emit(kind="case", backend=be_name, mode=mode, case=case,
                 seconds=time.perf_counter() - t, **out)

# raw kernel calls (no scaling, no pre-screen) that hung before the limits
lb, ub = np.full(4, -2.0), np.full(4, 2.0)
free = np.full(4, np.inf)
for be_name, label, call in (
    ("qpsolvers:highs", "highs_stage1_gamma_zero", lambda be: be._ls(0 * G, W, lb, ub, None)),
    ("qpsolvers:proxqp", "proxqp_stage1_inf_bounds",
     lambda be: be._ls(1e-6 * G, 1e12 * W, -free, free, None)),
    ("qpsolvers:proxqp", "proxqp_eq_inf_bounds", lambda be: be._eq(G, W, -free, free, None)),
):
    if be_name not in {backends!r}:
        continue
    be = allocator.Allocator(be_name).backend
    t = time.perf_counter()
    raw = call(be)
    x = None if raw.x is None else [float(v) for v in raw.x]
    emit(kind="kernel", label=label, seconds=time.perf_counter() - t,
         failed=raw.state == FAILED, solved=raw.state == SOLVED, message=raw.message, x=x)
"""


@pytest.fixture(scope="module")
def hang_runs() -> dict[str, Any]:
    """Run every hang input once in a child process, results by key.

    A hang never returns, so the child's bound (:data:`HANG_GUARD_S`) is generous: it
    catches a hang on any machine and no slow machine trips it. The per-case checks are
    on what the solver reports (its status, HiGHS's time-limit stop), not on seconds."""
    backends = []
    for name in HANG_BACKENDS:
        qpsolvers = pytest.importorskip("qpsolvers")
        if name.partition(":")[2] in qpsolvers.available_solvers:
            backends.append(name)
    if not backends:
        pytest.skip("neither HiGHS nor ProxQP is installed")
    code = _CHILD.format(G=G, W=W, backends=tuple(backends), cases=json.dumps(HANG_CASES))
    try:
        out = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=HANG_GUARD_S,
        )
    except subprocess.TimeoutExpired as exc:
        done = (exc.stdout or b"").decode() if isinstance(exc.stdout, bytes) else exc.stdout
        pytest.fail(f"hang: the child ran out of its {HANG_GUARD_S} s; finished so far:\n{done}")
    assert out.returncode == 0, out.stderr[-3000:]
    runs: dict[str, Any] = {"_backends": backends}
    for line in out.stdout.splitlines():
        if not line.startswith("{"):
            continue
        rec = json.loads(line)
        if rec["kind"] == "case":
            runs[f"{rec['backend']}/{rec['mode']}/{rec['case']}"] = rec
        else:
            runs[rec["label"]] = rec
    return runs


@pytest.mark.parametrize("backend", HANG_BACKENDS)
@pytest.mark.parametrize("mode", ["priority", "wls"])
@pytest.mark.parametrize("case", list(HANG_CASES))
def test_hang_inputs_return_promptly(
    hang_runs: dict[str, Any], backend: str, mode: str, case: str
) -> None:
    if backend not in hang_runs["_backends"]:
        pytest.skip(f"{backend} is not installed")
    rec = hang_runs[f"{backend}/{mode}/{case}"]
    assert rec["status"] in ("optimal", "wrench_limited", "solver_failed"), rec


def test_highs_stage1_on_zero_gamma_stops_at_its_time_limit(hang_runs: dict[str, Any]) -> None:
    # without time_limit HiGHS's QP solver never returns on this stage 1
    if "qpsolvers:highs" not in hang_runs["_backends"]:
        pytest.skip("highspy is not installed")
    rec = hang_runs["highs_stage1_gamma_zero"]
    assert rec["failed"] and "time_limit" in rec["message"], rec


def test_proxqp_with_infinite_bounds_solves_promptly(hang_runs: dict[str, Any]) -> None:
    # the ±inf bounds are dropped (not passed as rows): solved in a few iterations
    if "qpsolvers:proxqp" not in hang_runs["_backends"]:
        pytest.skip("proxsuite is not installed")
    rec = hang_runs["proxqp_stage1_inf_bounds"]
    assert rec["solved"], rec
    x = np.array(rec["x"])
    u, r = x[:4], x[4:]
    w = 1e12 * np.array(W)
    np.testing.assert_allclose(1e-6 * np.array(G) @ u - r, w, rtol=1e-9)
    assert np.max(np.abs(r)) <= 1e-6 * np.max(np.abs(w))  # Γ has full row rank: r = 0
    rec = hang_runs["proxqp_eq_inf_bounds"]
    assert rec["solved"], rec
    u = np.array(rec["x"])
    np.testing.assert_allclose(np.array(G) @ u, W, atol=1e-9)
    np.testing.assert_allclose(u, np.linalg.pinv(np.array(G)) @ np.array(W), atol=1e-8)
