"""Objectives beyond the least loss, and direction-preserving saturation (internal).

With :math:`A = \\{k : d_k > 0\\}` (the other coils carry 0), :math:`z` the wrench to
make and the limits :math:`i_{lo} \\le i \\le i_{hi}` (and the ohmic cone, if any):

* ``"loss"``: :math:`\\min \\sum_{k \\in A} i_k^2 / d_k` (eq. 16 and the QP engine, unchanged).
* ``"thermal"``: :math:`\\min \\sum_{k \\in A} R_k(T_k)\\, i_k^2 / d_k` with
  :math:`R_k(T) = R_{k,20}\\,(1 + \\alpha (T_k - 20\\,^\\circ\\mathrm{C}))`: the loss with
  :math:`d_k` scaled by :math:`1/R_k(T_k)` (normalised to a largest weight of 1, which
  leaves the minimiser unchanged), so eq. 16 solves it exactly and every QP backend too.
* ``"peak"``: the LP :math:`\\min t` s.t. :math:`\\Gamma i = z`, :math:`|i_k| \\le t`
  (:math:`k \\in A`), then the least loss among its minimisers: the loss QP with the box
  narrowed to :math:`|i_k| \\le t^*(1 + 10^{-9})`.
* ``"sparse"``: the LP :math:`\\min \\sum_{k \\in A} \\tau_k / d_k` s.t.
  :math:`\\Gamma i = z`, :math:`-\\tau \\le i \\le \\tau`, then the least loss with
  :math:`\\sum_k \\tau_k / d_k \\le L^*(1 + 10^{-9})` (a QP with linear constraints).

In ``mode="priority"`` :math:`z = w` when the limits admit it; otherwise :math:`z` is the
attainable wrench of the priority mode's stage 1 (least :math:`\\lVert S(\\Gamma i - w)\\rVert`,
unique however many currents make it). ``mode="direction"`` (QCAT's ``dir_alloc``)
first solves the LP :math:`\\max \\lambda` s.t. :math:`\\Gamma i = \\lambda w`,
:math:`0 \\le \\lambda \\le 1`, within the limits, then the objective at
:math:`z = \\lambda w`.

The LPs and the sparse objective's QP go to the backend's ``_program`` (Clarabel and
cvxpy, capability ``objectives``); peak's, thermal's and direction's least-loss stage goes
through the backend's own certified loss engine. Every answer is judged by
:func:`~allocator.backends._judge.judge` against the wrench it was asked to make.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from ..arrays import FloatArray, as_float_array
from ..errors import ProblemError, UnsupportedObjective
from ..problem import AllocationProblem
from ..result import AllocationResult, Status
from ._judge import QP_WRENCH_RTOL, judge
from ._objective_lps import (
    SHRINK,
    Power3,
    _current_scale,
    _loss,
    _peak_lp,
    _peak_qp,
    _Scaled,
    _sparse_face,
    _sparse_lp,
    direction_scale,
)

if TYPE_CHECKING:
    from . import Backend

__all__ = [
    "ALPHA_CU",
    "OBJECTIVES",
    "T_REF",
    "check_objective",
    "check_support",
    "solve_arrays",
    "solve_problem",
    "thermal_resistance",
    "thermal_weights",
]

#: The objectives of ``objective=...`` (design.md).
OBJECTIVES = ("loss", "peak", "sparse", "thermal")
#: Temperature coefficient of copper's resistance at 20 °C [1/K]: 0.00393 /K, the
#: International Annealed Copper Standard (IEC 60028:1925).
ALPHA_CU = 3.93e-3
#: Reference temperature of :math:`R_{k,20}` [°C].
T_REF = 20.0
#: Relative slack of the second stage's constraint on the first stage's optimum.
TIE_RTOL = 1e-9

Outcome = tuple[FloatArray, Status, int | None, str, dict[str, Any]]


def check_objective(objective: object) -> str:
    """``objective`` if it is one of :data:`OBJECTIVES`, else :class:`ProblemError`."""
    if not isinstance(objective, str) or objective not in OBJECTIVES:
        raise ProblemError(f"objective: expected one of {OBJECTIVES}, got {objective!r}")
    return objective


def check_support(backend: Backend, objective: str, mode: str) -> None:
    """Raise :class:`UnsupportedObjective` unless ``backend`` solves ``objective`` in ``mode``.

    The backend class declares ``objectives`` (a tuple of names) and ``direction``
    (``mode="direction"``); peak and sparse have no weighted-least-squares form.
    """
    name = backend.name
    have = tuple(backend.objectives)
    if objective not in have:
        raise UnsupportedObjective(
            f"objective={objective!r}: backend {name!r} cannot solve it (it solves {have}); "
            "use 'clarabel' or 'cvxpy'"
        )
    if mode == "direction" and not backend.direction:
        raise UnsupportedObjective(
            f"mode='direction': backend {name!r} has no LP for the direction scale; "
            "use 'clarabel' or 'cvxpy'"
        )
    if mode == "wls" and objective in ("peak", "sparse"):
        raise UnsupportedObjective(
            f"objective={objective!r} with mode='wls': the WLS blend is a loss objective; "
            "use mode='priority' or mode='direction'"
        )


def thermal_resistance(resistance: object, temperatures: object, n: int) -> FloatArray:
    """:math:`R_k(T_k) = R_{k,20}(1 + \\alpha (T_k - 20))` [Ω] for n coils.

    Parameters
    ----------
    resistance
        :math:`R_{k,20}` [Ω] at 20 °C (``limits.resistance``): a scalar or (n,).
    temperatures
        :math:`T_k` [°C], a scalar or (n,); ``None`` = 20 °C for every coil.

    Raises
    ------
    ProblemError
        No resistance, a temperature that is not finite, of the wrong shape, or at which
        the linear model gives :math:`R \\le 0` (below :math:`20 - 1/\\alpha \\approx`
        -234.5 °C).
    """
    if resistance is None:
        raise ProblemError(
            "objective='thermal': needs limits.resistance (R_k at 20 °C [ohm], a scalar or one per coil)"
        )
    r20 = np.broadcast_to(np.asarray(resistance, dtype=np.float64), (n,))
    if temperatures is None:
        return np.array(r20)
    t = as_float_array(temperatures, "temperatures")
    if t.ndim == 0:
        t = np.full(n, float(t))
    if t.shape != (n,):
        raise ProblemError(
            f"temperatures: expected a scalar or {n} entries (°C per coil), got shape {t.shape}"
        )
    factor = 1.0 + ALPHA_CU * (t - T_REF)
    bad = ~(factor > 0.0)
    if bad.any():
        k = int(np.argmax(bad))
        raise ProblemError(
            f"temperatures: {t[k]} °C for coil {k} is below {T_REF - 1.0 / ALPHA_CU:.1f} °C, where "
            "R(T) = R_20 (1 + alpha (T - 20)) is not positive"
        )
    return np.asarray(r20 * factor)


def thermal_weights(d: FloatArray, r: FloatArray) -> FloatArray:
    """:math:`d_k / R_k`, scaled to a largest entry of 1 (0 where :math:`d_k = 0`)."""
    q = d / r
    top = float(np.max(q, initial=0.0))
    if top == 0.0:
        return np.array(d)
    out = q / top
    if bool(((out == 0.0) & (d > 0.0)).any()):
        raise ProblemError("temperatures/limits.resistance: the thermal weights d/R underflow to 0")
    return np.asarray(out)


# ---- the objectives on either kind of backend ----------------------------------------------
def _at(
    be: Any,
    gam: FloatArray,
    z: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    s: FloatArray | None,
    power: Power3,
    gamma: float,
    objective: str,
    i_loss: FloatArray | None = None,
) -> tuple[FloatArray, Status, int | None, str, dict[str, Any]]:
    """The objective's optimum with :math:`\\Gamma i = z` (z attainable), judged against z.

    ``i_loss``: the certified least-loss currents that make z, if known (priority mode):
    when they are within the peak LP's :math:`t^*`, they are peak's tie-break too (the
    least loss over a larger set, and inside the smaller one).
    """
    extras: dict[str, Any] = {}
    if objective in ("loss", "thermal"):
        i, st, it, msg, stages = _loss(be, gam, z, d, lo, hi, s, power, "priority", gamma)
        if stages != 1:
            extras["stages"] = stages
        return i, st, it, msg, extras
    n = d.shape[0]
    sigma = _current_scale(gam, z, d, lo, hi)
    sc = _Scaled(gam, z, d, lo, hi, power, sigma)
    if sc.n == 0:
        i = np.zeros(n)
        v = judge(gam, z, d, lo, hi, i, power, QP_WRENCH_RTOL)
        return i, ("optimal" if v.limits_hold and v.met else "solver_failed"), 0, v.message, extras
    if objective == "peak":
        t, it, msg = _peak_lp(be, sc)
        if t is None:
            return np.full(n, np.nan), "solver_failed", it, msg, extras
        cap = t * (1.0 + TIE_RTOL) + 1e-300
        extras["objective_value"] = t
        if i_loss is not None and float(np.max(np.abs(i_loss), initial=0.0)) <= cap:
            return (
                i_loss,
                "optimal",
                it,
                "the least-loss currents are within the least peak",
                extras,
            )
        on = d > 0.0
        lo2 = np.where(on, np.maximum(lo, -cap), lo)
        hi2 = np.where(on, np.minimum(hi, cap), hi)
        i, st, it2, msg2, _ = _loss(be, gam, z, d, lo2, hi2, None, power, "priority", gamma)
        it = None if it is None or it2 is None else it + it2
        if st != "optimal":
            # the narrowed box leaves the equality QP nearly one point: the interior-point
            # QP directly, accepted when the judge passes it against z
            ip = _peak_qp(be, sc, d, t / sc.sigma * (1.0 + TIE_RTOL))
            if ip is not None:
                v = judge(gam, z, d, lo2, hi2, ip, power, QP_WRENCH_RTOL)
                if v.limits_hold and v.met:
                    return (
                        ip,
                        "optimal",
                        it,
                        "peak stage 2: interior-point QP on the narrowed box",
                        extras,
                    )
            why = f"peak stage 2 (least loss with |i_k| <= {t:.6g} A): {st}"
            return i, "solver_failed", it, f"{why}; {msg2}" if msg2 else why, extras
        return i, "optimal", it, msg2, extras
    u, it, msg = _sparse_lp(be, sc, d)
    if u is None:
        return np.full(n, np.nan), "solver_failed", it, msg, extras
    i_s, st, it2, msg, l1 = _sparse_face(be, gam, z, d, lo, hi, power, gamma, sc, u)
    extras["objective_value"] = l1
    it = None if it is None or it2 is None else it + it2
    v = judge(gam, z, d, lo, hi, i_s, power, QP_WRENCH_RTOL)
    if st != "optimal" or not (v.limits_hold and v.met):
        why = v.message or f"the least loss on the L1-optimal face ended {st}"
        return i_s, "solver_failed", it, f"sparse stage 2: {why}; {msg}", extras
    return i_s, "optimal", it, msg, extras


def solve_arrays(
    be: Any,
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    s: FloatArray | None,
    power: Power3,
    mode: str,
    gamma: float,
    objective: str,
    r_t: FloatArray | None,
) -> Outcome:
    """Currents, status, iterations, message and extras of ``objective`` in ``mode``.

    ``r_t`` is :math:`R_k(T_k)` [Ω] of the coils (``"thermal"`` only). The caller has run
    :func:`check_support`. Statuses: ``"optimal"`` (the demand met, the objective's
    optimum); ``"wrench_limited"`` (priority: stage 1's certified least wrench error,
    then the objective; direction: :math:`\\lambda < 1`, ``extras["direction_scale"]``);
    ``"limits_violated"`` (the closed form only); ``"solver_failed"``.
    """
    if objective == "thermal":
        assert r_t is not None
        d = thermal_weights(d, r_t)
    if mode == "direction":
        lam_lp, it1, msg1 = direction_scale(be, gam, w, d, lo, hi, power)
        if lam_lp is None:
            return np.full(d.shape[0], np.nan), "solver_failed", it1, msg1, {}
        # at the LP's λ* the feasible set of Γi = λ* w is (nearly) one point: stage 2 at
        # λ* (1 - f), the least f of SHRINK whose stage 2 meets the scaled demand
        tries = [1.0] if lam_lp == 1.0 else []
        tries += [lam_lp * (1.0 - f) for f in SHRINK]
        for lam in tries:
            i, st, it2, msg, extras = _at(be, gam, lam * w, d, lo, hi, s, power, gamma, objective)
            if st == "optimal":
                break
        extras["direction_scale"] = lam
        it = None if it1 is None or it2 is None else it1 + it2
        if st == "optimal" and lam < 1.0:
            st = "wrench_limited"
        elif st == "wrench_limited":
            st = "solver_failed"
            msg = f"stage 2 missed the scaled demand {lam:.9g} w; {msg}"
        return i, st, it, msg, extras
    if objective in ("loss", "thermal"):
        i, st, it, msg, stages = _loss(be, gam, w, d, lo, hi, s, power, mode, gamma)
        return i, st, it, msg, ({"stages": stages} if stages != 1 else {})
    # peak or sparse, priority: the attainable wrench first (the priority mode's stage 1)
    i0, st0, it0, msg0, _ = _loss(be, gam, w, d, lo, hi, s, power, "priority", gamma)
    if st0 == "solver_failed":
        return i0, st0, it0, f"attainable wrench (least-loss engine): {msg0}", {}
    z = w if st0 == "optimal" else gam @ i0
    i, st, it, msg, extras = _at(be, gam, z, d, lo, hi, s, power, gamma, objective, i0)
    if st == "solver_failed" and st0 == "optimal":
        # the demand was met within tolerance, not exactly: the LP on its attained wrench
        z = gam @ i0
        i, st, it, msg, extras = _at(be, gam, z, d, lo, hi, s, power, gamma, objective, i0)
    it = None if it0 is None or it is None else it0 + it
    if st == "optimal" and st0 == "wrench_limited":
        st = "wrench_limited"
    return i, st, it, msg, extras


def solve_problem(
    be: Any,
    problem: AllocationProblem,
    objective: str,
    temperatures: object,
    mode: str,
    gamma: float,
) -> AllocationResult:
    """:func:`solve_arrays` on a validated problem, as an :class:`AllocationResult`.

    ``extras``: ``"objective"``; ``"objective_value"`` (peak: :math:`t^*` [A]; sparse:
    :math:`\\sum_k |i_k|/d_k` [A]; thermal: :math:`\\sum_k R_k(T_k) i_k^2` [W]);
    ``"direction_scale"`` (direction mode).
    """
    t0 = time.perf_counter()
    check_support(be, objective, mode)
    lim = problem.limits
    n = problem.weights.shape[0]
    power: Power3 = None
    if lim is not None and lim.max_power is not None:
        if not be.cones and be.bounds:
            from ..errors import UnsupportedLimit

            raise UnsupportedLimit(
                f"limits.max_power: backend {be.name!r} cannot take the ohmic-power "
                "cone Σ R_k i_k² ≤ P_max; use 'clarabel' or 'cvxpy'"
            )
        r = np.broadcast_to(np.asarray(lim.resistance, dtype=np.float64), (n,))
        power = (np.asarray(r), float(lim.max_power))
    r_t = None
    if objective == "thermal":
        r_t = thermal_resistance(None if lim is None else lim.resistance, temperatures, n)
    elif temperatures is not None:
        raise ProblemError(
            f"temperatures: only objective='thermal' uses them (objective={objective!r})"
        )
    i, st, it, msg, extras = solve_arrays(
        be,
        problem.effectiveness,
        problem.wrench,
        problem.weights,
        problem.lower,
        problem.upper,
        problem.priority_weights,
        power,
        mode,
        gamma,
        objective,
        r_t,
    )
    extras["objective"] = objective
    if r_t is not None:
        extras["objective_value"] = float(np.sum(r_t * i * i))
    return AllocationResult(
        problem,
        i,
        st,
        be.name,
        solve_time_s=time.perf_counter() - t0,
        iterations=it,
        message=msg,
        extras=extras,
    )
