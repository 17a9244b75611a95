"""Named allocation scenarios of ``coilbench solvers`` and their references.

Every scenario is a fixed list of samples (plain arrays over the coils the commutation
layer hands to the allocator: the active set of the scheme), so that every backend
solves exactly the same problems. Trajectory scenarios whose bounds depend on the
previous currents (``fast_move``, ``f18_*``) are *replayed*: the boxes are built once,
around the reference trajectory, and every backend then solves that sequence in order
(its solver warm-started sample to sample).

Maglev scenarios use :class:`plants.maglev.actuator.LinearMaglevActuator` (6 active coils,
clearance 2 mm, θ = 0, parameters of :mod:`plants.maglev.params`); their reference is a
separate cvxpy + Clarabel model at gap/feasibility tolerance 1e-10, stage 1 by scipy's
BVLS, each answer made exact on its active face (:func:`reference_priority`). The aircraft scenarios use the QCAT / DBB
data shipped in ``benchmarks/data`` and their published references.
"""

from __future__ import annotations

import itertools

import numpy as np

from allocator.arrays import FloatArray
from allocator.limits import Amplifier
from plants.maglev.actuator import LinearMaglevActuator

from ..constants import CLEARANCE, FAST_ACCEL, FAST_FRACTION, GRAVITY, WRENCH
from ..constants import FAST_SPEED as FAST_TOP_SPEED
from .aircraft import DATA, admire7, f18, f18_data
from .samples import Sample, Scenario

__all__ = [
    "CLEARANCE",
    "DATA",
    "FAST_ACCEL",
    "FAST_SUPPLY",
    "FAST_TOP_SPEED",
    "N_ACTIVE",
    "WRENCH",
    "Sample",
    "Scenario",
    "admire7",
    "coil_failure",
    "f18",
    "f18_data",
    "fast_move",
    "maglev_scenarios",
    "peak_limit",
    "reference_priority",
    "sweep",
]

#: Active coils of the maglev scenarios (the 5-coil scheme is :data:`benchmarks.constants.N_ACTIVE`)
N_ACTIVE = 6
#: d-scaled peak currents [A]: binds but is feasible everywhere / cannot be met everywhere
PEAK_OK = 1.25
PEAK_SHORT = 0.9
#: fast_move: 12 V supply (back-EMF ≈ 8 V at top speed plus R·i leave little headroom)
FAST_SUPPLY = 12.0
FAILED_COIL = 4  # coil 5 of the paper


# ---- reference ---------------------------------------------------------------------------
def _exact_on_face(
    g: FloatArray, b: FloatArray, lb: FloatArray, ub: FloatArray, u: FloatArray, band: float = 1e-4
) -> FloatArray:
    """Exact minimiser of ‖u‖² s.t. g u = b, lb ≤ u ≤ ub near an approximate ``u``.

    Interior-point answers are accurate to about the square root of their gap where a
    bound is nearly active (5e-6 A seen here at tolerance 1e-10). Every coil within
    ``band`` of a bound is tried both free and at that bound; each candidate is a
    least-norm solve on its free coils; the cheapest candidate that meets the equality
    (1e-10) and the bounds (1e-12) is exact. Falls back to ``u``.
    """
    near_lo = u - lb < band
    near_hi = (ub - u < band) & ~near_lo
    unc = np.flatnonzero(near_lo | near_hi)
    if unc.size > 10:
        return u
    best, best_cost = u, np.inf
    scale = max(1.0, float(np.max(np.abs(b))))
    for combo in itertools.product((False, True), repeat=unc.size):
        at = np.zeros(u.shape[0], dtype=bool)
        at[unc[np.array(combo, dtype=bool)]] = True
        cand = np.where(at & near_lo, lb, np.where(at & near_hi, ub, 0.0))
        free = ~at
        gf = g[:, free]
        lam, *_ = np.linalg.lstsq(gf @ gf.T, b - g @ cand, rcond=None)
        cand[free] = gf.T @ lam
        if float(np.max(np.abs(g @ cand - b))) > 1e-10 * scale:
            continue
        if ((cand < lb - 1e-12) | (cand > ub + 1e-12)).any():
            continue
        cost = float(cand @ cand)
        if cost < best_cost:
            best, best_cost = cand, cost
    return np.asarray(best, dtype=np.float64)


def reference_priority(s: Sample, *, tol: float = 1e-10) -> tuple[FloatArray, str]:
    """Exact-priority reference by cvxpy + Clarabel, then exact.

    A separate model of the same problem: coils with d = 0 are fixed to 0; the others
    are modelled in :math:`u_k = i_k/\\sqrt{d_k}` (loss :math:`\\lVert u\\rVert^2`).
    First :math:`\\Gamma i = w` within the box by cvxpy + Clarabel (tolerance 1e-10);
    when that is infeasible, stage 1 :math:`\\min \\lVert S(\\Gamma i - w)\\rVert^2`
    by scipy's bounded-variable least squares (an exact active-set method), then the
    least loss at the stage-1 wrench by cvxpy + Clarabel. Each Clarabel answer is then
    made exact on its active face (:func:`_exact_on_face`).
    """
    import cvxpy as cp
    from scipy.optimize import lsq_linear

    gam, w, d = s.effectiveness, s.wrench, s.weights
    lo, hi, sw = s.lower, s.upper, s.priority_weights
    on = np.flatnonzero(d > 0)
    sq = np.sqrt(d[on])
    g = gam[:, on] * sq
    lb, ub = lo[on] / sq, hi[on] / sq
    u = cp.Variable(on.size)
    box = []
    fl, fh = np.isfinite(lb), np.isfinite(ub)
    if fl.any():
        box.append(u[np.flatnonzero(fl)] >= lb[fl])
    if fh.any():
        box.append(u[np.flatnonzero(fh)] <= ub[fh])
    loss = cp.sum_squares(u)
    opts = {"tol_gap_abs": tol, "tol_gap_rel": tol, "tol_feas": tol}
    target = w
    prob = cp.Problem(cp.Minimize(loss), [*box, g @ u == w])
    prob.solve(solver="CLARABEL", **opts)
    status = "optimal"
    if prob.status != cp.OPTIMAL:
        res = lsq_linear(sw[:, None] * g, sw * w, bounds=(lb, ub), method="bvls", tol=1e-15)
        target = g @ np.clip(res.x, lb, ub)
        prob = cp.Problem(cp.Minimize(loss), [*box, g @ u == target])
        prob.solve(solver="CLARABEL", **opts)
        status = "wrench_limited"
        if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            raise RuntimeError(f"reference stage 2 failed: {prob.status}")
    uu = _exact_on_face(g, target, lb, ub, np.asarray(u.value, dtype=np.float64))
    out = np.zeros(d.shape[0])
    out[on] = sq * uu
    return out, status


def _with_reference(samples: list[Sample]) -> list[Sample]:
    for s in samples:
        s.reference, s.reference_status = reference_priority(s)
    return samples


# ---- maglev ------------------------------------------------------------------------------
def _priority(act: LinearMaglevActuator) -> FloatArray:
    return np.array([1.0, 1.0, 2.0 / act.params.array_length])


def _active_sample(
    act: LinearMaglevActuator,
    px: float,
    wrench: FloatArray,
    lo_full: FloatArray,
    hi_full: FloatArray,
    d_full: FloatArray | None = None,
) -> Sample:
    sch = act.scheme(N_ACTIVE)
    _, active = sch.locate(px)
    idx = np.asarray(active)
    d = sch.full_weights(px) if d_full is None else d_full
    gam = act.effectiveness(px, CLEARANCE)
    return Sample(
        np.ascontiguousarray(gam[:, idx]),
        np.array(wrench, dtype=np.float64),
        np.ascontiguousarray(d[idx]),
        lo_full[idx].copy(),
        hi_full[idx].copy(),
        _priority(act),
        coils=idx,
    )


def _positions(act: LinearMaglevActuator, k: int) -> FloatArray:
    x0, x1 = act.scheme(N_ACTIVE).stroke
    return np.linspace(x0, x1, k)


def sweep(act: LinearMaglevActuator, k: int) -> Scenario:
    """The paper's sweep (Fx = Fz = 10 N, Ty = 0), no limits."""
    inf = np.full(act.n_coils, np.inf)
    samples = [_active_sample(act, x, WRENCH, -inf, inf) for x in _positions(act, k)]
    return Scenario("sweep", "paper's sweep, Fx = Fz = 10 N, no limits", _with_reference(samples))


def peak_limit(act: LinearMaglevActuator, k: int, peak: float, name: str) -> Scenario:
    """The sweep with a d-scaled peak box.

    :math:`|i_k| \\le d_k\\, i_{peak}`."""
    samples = []
    for x in _positions(act, k):
        d = act.scheme(N_ACTIVE).full_weights(x)
        samples.append(_active_sample(act, x, WRENCH, -d * peak, d * peak))
    desc = f"sweep with abs(i_k) <= d_k·{peak} A (unconstrained max of abs(i_k)/d_k: 1.51 A)"
    return Scenario(name, desc, _with_reference(samples), info={"peak_current_A": peak})


def coil_failure(act: LinearMaglevActuator, k: int) -> Scenario:
    """The sweep with coil 5 dead and a 10 A d-scaled peak box.

    Coil 5 (index 4) has its weight forced to 0."""
    samples = []
    conds = []
    peak = act.params.peak_current
    for x in _positions(act, k):
        d = act.scheme(N_ACTIVE).full_weights(x).copy()
        d[FAILED_COIL] = 0.0
        s = _active_sample(act, x, WRENCH, -d * peak, d * peak, d_full=d)
        gram = (s.effectiveness * s.weights) @ s.effectiveness.T
        conds.append(float(np.linalg.cond(gram)))
        samples.append(s)
    return Scenario(
        "coil_failure",
        f"coil {FAILED_COIL + 1} dead (d = 0), 10 A d-scaled peak box",
        _with_reference(samples),
        info={"failed_coil": FAILED_COIL, "cond_gram": conds},
    )


def fast_move(act: LinearMaglevActuator, k_max: int | None = None) -> Scenario:
    """Long-stroke move at 14 m/s² with a 12 V slew window.

    Wrench = [m·a, m·g, 0]; velocity twist [v, 0, 0] for the back-EMF; the move
    starts from the hover currents; 4 kHz. The sequence of boxes is generated once
    (DAQP along the move, peak and slew windows carried by the steps of one
    :meth:`~plants.maglev.actuator.LinearMaglevActuator.plan`) and replayed.
    """
    p = act.params
    sch = act.scheme(N_ACTIVE)
    x0, x1 = sch.stroke
    length = FAST_FRACTION * (x1 - x0)
    vmax = min(FAST_TOP_SPEED, float(np.sqrt(FAST_ACCEL * length)))
    ta = vmax / FAST_ACCEL
    tc = (length - vmax**2 / FAST_ACCEL) / vmax
    total = 2 * ta + tc
    t = np.arange(0.0, total, 1.0 / p.sample_rate)
    if k_max is not None:
        t = t[:k_max]
    a = FAST_ACCEL
    acc = np.where(t < ta, a, np.where(t < ta + tc, 0.0, -a))
    vel = np.where(t < ta, a * t, np.where(t < ta + tc, vmax, vmax - a * (t - ta - tc)))
    pos = np.where(
        t < ta,
        0.5 * a * t**2,
        np.where(
            t < ta + tc, 0.5 * a * ta**2 + vmax * (t - ta), length - 0.5 * a * (total - t) ** 2
        ),
    )
    px = x0 + 0.1 * (x1 - x0) + pos
    wr = np.stack([p.mass * acc, np.full_like(t, p.mass * GRAVITY), np.zeros_like(t)], axis=1)
    twist = np.stack([vel, np.zeros_like(t), np.zeros_like(t)], axis=1)
    amp = Amplifier(p.peak_current, FAST_SUPPLY, p.resistance, p.inductance)
    hover = act.commutate([0.0, p.mass * GRAVITY, 0.0], float(px[0]), CLEARANCE, n_active=N_ACTIVE)
    plan = act.plan(N_ACTIVE, "daqp", amplifier=amp)
    plan.reset(hover.currents)
    poses = np.stack([px, np.full_like(px, CLEARANCE), np.zeros_like(px)], axis=1)
    path = [plan.step(wr[j], poses[j], twist[j]) for j in range(px.shape[0])]
    samples = []
    slew_bind = 0
    prev = hover.currents
    for j, res in enumerate(path):
        prob = res.problem
        _, active = sch.locate(float(px[j]))
        idx = np.asarray(active)
        samples.append(
            Sample(
                np.ascontiguousarray(prob.effectiveness[:, idx]),
                prob.wrench.copy(),
                np.ascontiguousarray(prob.weights[idx]),
                prob.lower[idx].copy(),
                prob.upper[idx].copy(),
                prob.priority_weights.copy(),
                coils=idx,
            )
        )
        slo, shi = amp.slew_box(prev, 1.0 / p.sample_rate, prob.effectiveness.T @ twist[j])
        i = res.currents
        if np.any((np.abs(i - slo) < 1e-7) | (np.abs(i - shi) < 1e-7)):
            slew_bind += 1
        prev = i
    info = {
        "supply_V": FAST_SUPPLY,
        "sample_rate_Hz": p.sample_rate,
        "accel_m_per_s2": FAST_ACCEL,
        "top_speed_m_per_s": vmax,
        "move_m": length,
        "slew_binding_fraction": slew_bind / max(len(path), 1),
        "t": t,
        "px": px,
        "currents_daqp": np.array([r.currents for r in path]),
    }
    desc = (
        f"{length * 1e3:.0f} mm move at {FAST_ACCEL} m/s² up to {vmax:.2f} m/s, "
        f"{FAST_SUPPLY:g} V supply, {p.sample_rate:g} Hz, slew window replayed"
    )
    return Scenario("fast_move", desc, _with_reference(samples), info=info)


def maglev_scenarios(k: int, quick: bool) -> list[Scenario]:
    """The five maglev scenarios with ``k`` samples each.

    ``fast_move`` is the whole move (``k`` samples with ``quick``)."""
    act = LinearMaglevActuator()
    return [
        sweep(act, k),
        peak_limit(act, k, PEAK_OK, "peak_limit_ok"),
        peak_limit(act, k, PEAK_SHORT, "peak_limit_short"),
        fast_move(act, k_max=k if quick else None),
        coil_failure(act, k),
    ]
