"""The priority and WLS drivers shared by the QP backends, on scaled data (internal).

``mode="priority"``: solve form E with :math:`b = w`; only when it is infeasible (or a
solver's "solved" answer misses the demand) solve L (stage 1: :math:`u_1`, projected onto
the box and polished onto its exact active face), then stage 2: the least loss on the
stage-1 optimal face. Every stage-1 minimiser has the same wrench :math:`z = G u_1`, hence
the same gradient :math:`g = G^\\top S^2 (G u_1 - w)`, and a coil with :math:`g_k \\ne 0`
sits at the bound that :math:`g_k` points into in every minimiser. Stage 2 fixes those
coils and solves E on the rest with :math:`b = z - G_A u_A`: deterministic, and far better
conditioned than E on all coils, whose feasible set is then nearly a point.
``mode="wls"``: solve W. Every call of the backend's kernel
(:meth:`~allocator.backends._qp.QpBackend._kernel`) goes through :func:`kernel_call`, so a
solver that raises gives a failed state instead of an exception, and every E through
:func:`~allocator.backends._scale.equality_rows` (zero and dependent rows).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple, Protocol

import numpy as np

from ..arrays import FloatArray
from ..errors import ProblemError, UnsupportedLimit
from ..result import Status
from ._polish import Power, refine_eq, refine_ls, refine_wls
from ._polish_ball import into_ball, refine_ball_eq, refine_ball_ls
from ._scale import equality_rows, near_singular


class QpBackend(Protocol):
    """What the driver needs of a backend (:class:`~allocator.backends._qp.QpBackend`
    meets it; declared here so that the driver does not import the class that imports it)."""

    name: str
    refine_wls: bool
    polish_eq: bool

    def _kernel(
        self,
        form: str,
        g: FloatArray,
        b: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
        gamma: float | None,
        pw: Power | None,
    ) -> RawSolve: ...

    def _ball_binds(
        self, sg: FloatArray, sw: FloatArray, lb: FloatArray, ub: FloatArray, u1: FloatArray
    ) -> bool: ...


__all__ = ["ALMOST", "FAILED", "INFEASIBLE", "SOLVED", "WRENCH_TOL", "RawSolve", "drive"]

#: Scaled data (‖w'‖∞ ≤ 1, max|G'| = 1): the demand counts as met inside the driver
#: when ‖G u − w‖∞ ≤ WRENCH_TOL·max(1, ‖w‖∞). The final status comes from the judge.
WRENCH_TOL = 1e-7

SOLVED, INFEASIBLE, FAILED, ALMOST = 0, 1, 2, 3

#: A tolerance-based solver's "solved" equality QP whose point no active face certifies
#: (HiGHS returned a feasible vertex with twice the least loss on a maglev sample).
_UNCERTIFIED = (
    "the solver's equality-QP point is feasible but not certified least-loss: no active "
    "face of it satisfies the KKT conditions"
)

Outcome = tuple[FloatArray, Status, "int | None", str, int]


class RawSolve(NamedTuple):
    """What a kernel returns: solution, state, iterations, message.

    ``state`` is SOLVED, INFEASIBLE (proven, or for qpsolvers "no solution found"),
    FAILED (iteration/time limits, numerical trouble) or ALMOST (a reduced-accuracy
    "almost solved"), each with the solver's own status in ``message``.
    """

    x: FloatArray | None
    state: int
    iterations: int | None
    message: str


def kernel_call(name: str, fn: Callable[..., RawSolve], *args: object) -> RawSolve:
    """``fn(*args)``, a solver exception turned into a FAILED state, non-finite into FAILED."""
    try:
        raw = fn(*args)
    except (ProblemError, UnsupportedLimit):
        raise
    except Exception as exc:  # solvers raise their own error types on degenerate data
        return RawSolve(None, FAILED, None, f"{name} raised {type(exc).__name__}: {exc}")
    if raw.state == SOLVED and raw.x is not None and not np.isfinite(raw.x).all():
        return RawSolve(raw.x, FAILED, raw.iterations, "solver returned non-finite values")
    return raw


def solve_eq(
    be: QpBackend, g: FloatArray, b: FloatArray, lb: FloatArray, ub: FloatArray, pw: Power | None
) -> tuple[RawSolve, FloatArray, FloatArray]:
    """Form E after :func:`~allocator.backends._scale.equality_rows`.

    Returns the kernel's answer and the rows it was solved with (full row rank,
    equilibrated; the polishes use them too). INFEASIBLE when ``b`` is outside the range
    of ``G`` (the rows returned are then ``G`` and ``b``); with no row left the answer is
    the point of the box nearest 0.
    """
    rows = equality_rows(g, b)
    if rows is None:
        return RawSolve(None, INFEASIBLE, 0, "demand outside the range of Γ√d"), g, b
    gr, br = rows
    if gr.shape[0] == 0:
        return RawSolve(np.clip(0.0, lb, ub), SOLVED, 0, ""), gr, br
    return kernel_call(be.name, be._kernel, "E", gr, br, lb, ub, None, pw), gr, br


def bvls_stage1(sg: FloatArray, sw: FloatArray, lb: FloatArray, ub: FloatArray) -> FloatArray:
    """Stage 1 by scipy's bounded-variable least squares (an exact active-set method).

    Coils pinned by a zero-width box are held there (BVLS needs lower < upper).
    """
    from scipy.optimize import lsq_linear

    pinned = lb >= ub
    u = np.where(pinned, lb, 0.0)
    move = ~pinned
    if move.any():
        rhs = sw - sg[:, pinned] @ u[pinned]
        res = lsq_linear(sg[:, move], rhs, bounds=(lb[move], ub[move]), method="bvls", tol=1e-15)
        u[move] = np.clip(res.x, lb[move], ub[move])
    return u


def _meets(g: FloatArray, b: FloatArray, x: FloatArray) -> bool:
    return float(np.max(np.abs(g @ x - b))) <= WRENCH_TOL * max(1.0, float(np.max(np.abs(b))))


def _add(a: int | None, b: int | None) -> int | None:
    if a is None or b is None:
        return a if b is None else b
    return a + b


def _failed(raw: RawSolve, nu: int, what: str) -> Outcome:
    """Currents are the solver's (not clipped), or NaN when it returned none."""
    if raw.x is not None and np.all(np.isfinite(raw.x[:nu])):
        u = np.asarray(raw.x[:nu], dtype=np.float64)
    else:
        u = np.full(nu, np.nan)
    return u, "solver_failed", raw.iterations, f"{what}: {raw.message}", 1


def _status(g: FloatArray, w: FloatArray, u: FloatArray) -> Status:
    return "optimal" if _meets(g, w, u) else "wrench_limited"


def drive_wls(
    be: QpBackend,
    g: FloatArray,
    w: FloatArray,
    s: FloatArray | None,
    lb: FloatArray,
    ub: FloatArray,
    pw: Power | None,
    gamma: float,
) -> Outcome:
    """Form W, polished onto its exact active set where the backend needs it."""
    nu = g.shape[1]
    sg, sw = (g, w) if s is None else (g * s[:, None], s * w)
    raw = kernel_call(be.name, be._kernel, "W", sg, sw, lb, ub, gamma, pw)
    if raw.state in (FAILED, ALMOST) and raw.x is not None and pw is None:
        # a solver limit: the answer is still accepted if the polish proves it optimal
        ur = refine_wls(sg, sw, lb, ub, gamma, np.clip(raw.x[:nu], lb, ub))
        if ur is not None:
            msg = f"{raw.message}; active-set polish accepted (KKT verified)"
            return ur, _status(g, w, ur), raw.iterations, msg, 1
    if raw.state != SOLVED or raw.x is None:
        return _failed(raw, nu, "WLS")
    u = raw.x[:nu]
    msg = raw.message
    if be.refine_wls and pw is None:
        ur = refine_wls(sg, sw, lb, ub, gamma, u)
        if ur is not None:
            u = ur
        else:
            msg = (msg + "; " if msg else "") + "active-set polish rejected"
    return u, _status(g, w, u), raw.iterations, msg, 1


def drive(
    be: QpBackend,
    g: FloatArray,
    w: FloatArray,
    s: FloatArray | None,
    lb: FloatArray,
    ub: FloatArray,
    pw: Power | None,
    mode: str,
    gamma: float,
) -> Outcome:
    """Currents (scaled), status, iterations, message and number of QPs."""
    if mode == "wls":
        return drive_wls(be, g, w, s, lb, ub, pw, gamma)
    nu = g.shape[1]
    raw, ge, we = solve_eq(be, g, w, lb, ub, pw)
    if raw.state == SOLVED and raw.x is not None and _meets(g, w, raw.x):
        u = raw.x
        if pw is None and (be.polish_eq or near_singular(g)):
            ur = refine_eq(ge, we, lb, ub, u)
            if ur is None:
                # no active face certifies the solver's point (HiGHS returned a feasible
                # vertex with twice the least loss; OSQP a point 0.2 A from the minimiser
                # on near-singular rows, its wrench within tolerance): exact priority in
                # two stages instead, whose active-set polishes do not depend on it
                out = _stages(be, g, w, s, lb, ub, pw, raw)
                msg = f"{_UNCERTIFIED}; solved in two stages: " + (out[3] or "stage 2 solved")
                if out[1] == "optimal":
                    # the stages met the demand: their point must be form E's certified
                    # minimiser too (on near-singular rows a stage-1 wrench 1e-9 off w
                    # moves stage 2 by 0.1 A)
                    ur = refine_eq(ge, we, lb, ub, np.clip(out[0][:nu], lb, ub))
                    if ur is None:
                        return out[0], "solver_failed", out[2], f"{msg}; not certified", out[4]
                    return ur, "optimal", out[2], msg, out[4]
                return out[0], out[1], out[2], msg, out[4]
            u = ur
        elif pw is not None:
            # an interior point on the cone is accurate to about 1e-6 A here; the
            # exact minimiser on its face, where the KKT check accepts it
            ur = refine_ball_eq(ge, we, lb, ub, pw, np.clip(u[:nu], lb, ub))
            if ur is not None:
                u = ur
        return u, "optimal", raw.iterations, raw.message, 1
    if raw.state in (FAILED, ALMOST) and raw.x is not None:
        cand = np.clip(raw.x[:nu], lb, ub)
        ur = refine_eq(ge, we, lb, ub, cand) if pw is None else None
        if ur is None and pw is not None:
            ur = refine_ball_eq(ge, we, lb, ub, pw, cand)
        if ur is not None:
            msg = f"{raw.message}; active-set polish accepted (KKT verified)"
            return ur, "optimal", raw.iterations, msg, 1
    # the equality QP is infeasible (or not solved): exact priority in two stages
    return _stages(be, g, w, s, lb, ub, pw, raw)


def _stages(
    be: QpBackend,
    g: FloatArray,
    w: FloatArray,
    s: FloatArray | None,
    lb: FloatArray,
    ub: FloatArray,
    pw: Power | None,
    raw: RawSolve,
) -> Outcome:
    nu = g.shape[1]
    sg, sw = (g, w) if s is None else (g * s[:, None], s * w)
    raw1 = kernel_call(be.name, be._kernel, "L", sg, sw, lb, ub, None, pw)
    if raw1.state != SOLVED or raw1.x is None:
        return _failed(raw1, nu, "stage 1 (least wrench error)")
    iters = _add(raw.iterations, raw1.iterations)
    u1 = np.clip(raw1.x[:nu], lb, ub)
    if pw is None:
        # only the wrench of stage 1 matters: make it exact on its active face
        ur1 = refine_ls(sg, sw, lb, ub, u1)
        if ur1 is None:
            # the solver's point is on no optimal face (DAQP's proximal iterations stop
            # early on some problems, depending on the workspace's history): an exact
            # active-set least squares from scratch, so that the answer does not depend
            # on what the solver solved before
            ur1 = refine_ls(sg, sw, lb, ub, bvls_stage1(sg, sw, lb, ub))
        if ur1 is not None:
            u1 = ur1
    else:
        p1 = float(np.linalg.norm(pw.coef * u1))
        if p1 > pw.root_max:
            u1 = u1 * (pw.root_max / p1)
        ub1 = refine_ball_ls(sg, sw, lb, ub, pw, u1)
        if ub1 is not None:
            # the cone binds: the stage-1 minimiser is unique (two would put their
            # midpoint strictly inside the ball with the same error), so it is also
            # the stage-2 answer; no second solve
            msg1 = "the power limit binds: stage 1's unique minimiser (trust-region polish)"
            return ub1, _status(g, w, ub1), iters, msg1, 3
    z = g @ u1
    if pw is None:
        out = _stage2_on_face(be, g, z, sg, sw, lb, ub, u1)
        if out is not None:
            u, it2, msg2 = out
            return u, _status(g, w, u), _add(iters, it2), msg2, 3
    return _stage2_full(be, g, w, z, sg, sw, lb, ub, pw, u1, iters)


def _stage2_on_face(
    be: QpBackend,
    g: FloatArray,
    z: FloatArray,
    sg: FloatArray,
    sw: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    u1: FloatArray,
) -> tuple[FloatArray, int | None, str] | None:
    """Least loss on the stage-1 optimal face (coils with a nonzero gradient fixed)."""
    res = sg @ u1 - sw
    grad = sg.T @ res
    tau = 1e-9 * float(np.max(np.abs(sg.T) @ np.abs(res), initial=0.0))
    atol = 1e-9 * max(1.0, float(np.max(np.abs(u1))))
    at_lo = (grad > tau) & (u1 <= lb + atol)
    at_hi = (grad < -tau) & (u1 >= ub - atol) & ~at_lo
    fixed = at_lo | at_hi
    free = ~fixed
    u = np.where(at_lo, lb, np.where(at_hi, ub, u1))
    if not free.any():
        return u, 0, "stage 2: every coil on the stage-1 face is at a bound"
    gf = g[:, free]
    r = z - g[:, fixed] @ u[fixed]
    lbf, ubf = lb[free], ub[free]
    raw2, ge, re_ = solve_eq(be, gf, r, lbf, ubf, None)
    if raw2.state == SOLVED and raw2.x is not None and _meets(gf, r, raw2.x):
        uf: FloatArray | None = raw2.x
        if be.polish_eq:
            uf = refine_eq(ge, re_, lbf, ubf, raw2.x)
        elif near_singular(gf):
            # an exact solver's answer on near-singular rows: polished where a face
            # certifies it, else kept (the judge's stage-2 certificate still decides)
            uf = refine_eq(ge, re_, lbf, ubf, raw2.x)
            if uf is None:
                uf = raw2.x
        if uf is not None:
            u[free] = uf
            return u, raw2.iterations, raw2.message
    cands = [raw2.x, u1[free]] if raw2.x is not None else [u1[free]]
    for cand in cands:
        ur = refine_eq(ge, re_, lbf, ubf, np.clip(np.asarray(cand), lbf, ubf))
        if ur is not None:
            u[free] = ur
            return u, raw2.iterations, f"stage 2: {raw2.message}; active-set polish accepted"
    return None


def _stage2_full(
    be: QpBackend,
    g: FloatArray,
    w: FloatArray,
    z: FloatArray,
    sg: FloatArray,
    sw: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    pw: Power | None,
    u1: FloatArray,
    iters: int | None,
) -> Outcome:
    """Stage 2 on every coil (the cone case, or when the face solve failed)."""
    raw2, ge, ze = solve_eq(be, g, z, lb, ub, pw)
    iters = _add(iters, raw2.iterations)
    if raw2.state == SOLVED and raw2.x is not None and _meets(g, z, raw2.x):
        u = raw2.x
        if pw is None and (be.polish_eq or near_singular(g)):
            ur = refine_eq(ge, ze, lb, ub, u)
            if ur is None:
                return u, "solver_failed", iters, _UNCERTIFIED, 3
            u = ur
        return u, _status(g, w, u), iters, raw2.message, 3
    if raw2.state == ALMOST and raw2.x is not None:
        near = into_ball(raw2.x, lb, ub, pw)
        if near is not None and _meets(g, z, near):
            # with the cone active the stage-2 feasible set is (nearly) one point; the
            # answer, pulled onto the ball where it is 1e-7 outside, is within all limits
            msg = f"stage 2: {raw2.message}, accepted: feasible set is nearly one point"
            return near, _status(g, w, near), iters, msg, 3
    if pw is None:
        for cand in (raw2.x, u1):
            if cand is not None and np.all(np.isfinite(cand)):
                ur = refine_eq(ge, ze, lb, ub, np.clip(np.asarray(cand[: g.shape[1]]), lb, ub))
                if ur is not None:
                    msg = f"stage 2: {raw2.message}; active-set polish accepted"
                    return ur, _status(g, w, ur), iters, msg, 3
    elif be._ball_binds(sg, sw, lb, ub, u1):
        # The power limit binds at the stage-1 optimum (dropping it lowers the wrench
        # error), so the stage-1 minimiser is unique: two minimisers would put their
        # midpoint strictly inside the ball with the same error. Stage 2's feasible set
        # is that single point.
        msg = (
            f"stage 2: {raw2.message}; the power limit binds at the stage-1 optimum, "
            "whose minimiser is then unique: returned it"
        )
        return u1, _status(g, w, u1), iters, msg, 3
    # stage 1's point respects every limit and minimises the wrench error; its loss is
    # not shown to be minimal, so the status stays "solver_failed"
    return (
        u1,
        "solver_failed",
        iters,
        f"stage 2 (least loss): {raw2.message}; returned the stage-1 currents "
        "(within the limits, least wrench error, loss not shown minimal)",
        3,
    )
