"""Aircraft control-allocation references (QCAT F-18 3x8, DBB ADMIRE 3x7).

The F-18 sequence is run closed-loop, as QCAT's ``qp_sim``: each step's box is built
around the allocator's own previous solution (the first around the position-limited
WLS solution of v(:, 1)), and must reproduce the published trajectories: exact priority
against ``_sls``, WLS (γ = 1e6) against ``_wls``.
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator import AllocationProblem, Allocator, Limits
from benchmarks.solvers.scenarios import admire7, f18_data
from tests.allocator.test_backends import _available

TOL = 1e-6
BACKENDS = [
    "daqp",
    "osqp",
    "clarabel",
    "qpsolvers:quadprog",
    "qpsolvers:proxqp",
    "qpsolvers:piqp",
    "cvxpy",
]


def _f18_closed_loop(backend: str, mode: str, steps: int | None = None) -> np.ndarray:
    data = f18_data()
    b, plim, rlim, v, t_step = data["B"], data["plim"], data["rlim"], data["v"], data["T"]
    first = Allocator(backend, mode="wls", gamma=1e6).solve(
        AllocationProblem(b, v[:, 0], limits=Limits(plim[:, 0], plim[:, 1]))
    )
    prev = first.currents
    al = Allocator(backend, mode=mode, gamma=1e6)
    out = []
    for t in range(v.shape[1] if steps is None else steps):
        lo = np.maximum(plim[:, 0], prev + rlim[:, 0] * t_step)
        hi = np.minimum(plim[:, 1], prev + rlim[:, 1] * t_step)
        res = al.solve(AllocationProblem(b, v[:, t], limits=Limits(lo, hi)))
        assert res.ok, (t, res.message)
        assert res.bound_violation <= TOL
        out.append(res.currents)
        prev = res.currents
    return np.array(out)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("mode", ["priority", "wls"])
def test_f18_rate_limited_sequence(backend: str, mode: str) -> None:
    if not _available(backend):
        pytest.skip(f"{backend} is not installed")
    steps = 30 if backend == "cvxpy" else None  # ~1 ms a solve: a shorter sequence
    got = _f18_closed_loop(backend, mode, steps)
    ref = f18_data()["sls" if mode == "priority" else "wls"][: got.shape[0]]
    np.testing.assert_allclose(got, ref, atol=TOL, rtol=0)


def test_f18_wls_and_sls_references_differ() -> None:
    """The README's caveat: gamma = 1e6 is not exact priority on these data."""
    data = f18_data()
    assert float(np.max(np.abs(data["sls"] - data["wls"]))) > 1e-3


@pytest.mark.parametrize("backend", BACKENDS)
def test_admire7_cases(backend: str) -> None:
    if not _available(backend):
        pytest.skip(f"{backend} is not installed")
    al = Allocator(backend)
    scen = admire7()
    for j, s in enumerate(scen.samples):
        res = al.solve(scen.problem(j))
        assert res.ok, (j, res.message)
        assert res.bound_violation <= TOL
        assert s.reference is not None
        np.testing.assert_allclose(res.currents, s.reference, atol=TOL, rtol=0, err_msg=str(j))
        reachable = float(np.max(np.abs(s.effectiveness @ s.reference - s.wrench))) < 1e-9
        assert res.status == ("optimal" if reachable else "wrench_limited")
