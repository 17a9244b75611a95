"""The one judge of every answer: the returned currents checked against the problem.

Whatever a solver reports, the status of a result comes from these checks on the
currents :math:`i` it returned, in the problem's own units (internal).

* **Finite**: every :math:`i_k` is finite.
* **Limits**: with the *current scale* :math:`s` (the largest finite
  :math:`|i_{lo,k}|, |i_{hi,k}|`; the largest :math:`|i_k|` when no bound is finite),
  every bound holds within :data:`BOUND_RTOL` :math:`\\cdot s`, every coil with
  :math:`d_k = 0` carries :math:`|i_k| \\le` :data:`BOUND_RTOL` :math:`\\cdot s`, and the
  ohmic cone holds within :math:`\\lVert \\sqrt{R}\\, i\\rVert \\le \\sqrt{P_{max}} +`
  :data:`BOUND_RTOL` :math:`\\cdot s \\sqrt{\\max R}`.
* **Demand met**: :math:`\\lVert\\Gamma i - w\\rVert_\\infty \\le \\epsilon\\, \\max(\\lVert
  w\\rVert_\\infty,\\ 10^{-5} \\max_r \\sum_k |\\Gamma_{rk}|\\,|i_k|)`, with
  :math:`\\epsilon` = :data:`QP_WRENCH_RTOL` for the constrained backends and
  :data:`CLOSED_FORM_WRENCH_RTOL` for eq. 16. The second term is the size of the
  products that make up :math:`\\Gamma i` (the round-off scale): it only matters when
  :math:`w` is far smaller than they are, e.g. :math:`w = 0` with bounds that exclude 0.

A failed wrench check is ``"wrench_limited"`` only when the limits hold, the KKT
conditions of stage 1 (least weighted wrench error within the limits) hold, checked by
:func:`stage1_certified`, and, in priority mode, the loss is certified least on the
stage-1 face by :func:`stage2_certificate` (a duality gap); otherwise it is
``"solver_failed"``, unless the certificate's own exact minimiser replaces the answer.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..arrays import FloatArray
from ._judge_stage2 import LOSS_RTOL, Stage2, stage2_certificate

BoolArray = NDArray[np.bool_]

__all__ = [
    "BOUND_RTOL",
    "CLOSED_FORM_WRENCH_RTOL",
    "KKT_RTOL",
    "LOSS_RTOL",
    "QP_WRENCH_RTOL",
    "Stage2",
    "Verdict",
    "current_scale",
    "judge",
    "stage1_certified",
    "stage2_certificate",
    "wls_certified",
    "wrench_met",
    "wrench_met_many",
]

#: Relative bound (and cone) tolerance: 1e-6 of the current scale, 1e-6 A at ampere scale.
BOUND_RTOL = 1e-6
#: Relative wrench tolerance of the constrained backends.
QP_WRENCH_RTOL = 1e-7
#: Relative wrench tolerance of the closed form (eq. 16 is exact up to round-off).
CLOSED_FORM_WRENCH_RTOL = 1e-9
#: Relative tolerance of the KKT certificates (gradient signs and stationarity): the
#: drivers meet Gu = z to 1e-7, which moves the gradient by about 1e-6 of its size.
KKT_RTOL = 1e-5

_max = np.maximum.reduce
_min = np.minimum.reduce
_abs = np.abs
_INF = float("inf")


class Verdict(NamedTuple):
    """What the judge found: limits held, demand met, and why not (message)."""

    limits_hold: bool
    met: bool
    message: str


def current_scale(lo: FloatArray, hi: FloatArray, i: FloatArray) -> float:
    """The problem's current scale :math:`s` [A] (see the module docstring)."""
    b = np.concatenate((lo, hi))
    fin = b[np.isfinite(b)]
    if fin.size:
        return float(_max(_abs(fin)))
    return float(_max(_abs(i), initial=0.0))


def wrench_met(gam: FloatArray, w: FloatArray, i: FloatArray, rtol: float) -> tuple[bool, float]:
    """``(met, relative error)`` of the demand test of the module docstring."""
    err = float(_max(_abs(gam @ i - w), initial=0.0))
    wmax = float(_max(_abs(w), initial=0.0))
    if err <= rtol * wmax:  # the common case: no need for the round-off term
        return True, (err / wmax if wmax > 0.0 else 0.0)
    scale = max(wmax, 1e-5 * float(_max(_abs(gam) @ _abs(i), initial=0.0)))
    rel = err / scale if scale > 0.0 else (0.0 if err == 0.0 else _INF)
    return bool(err <= rtol * scale), rel


def wrench_met_many(
    gam: FloatArray, w: FloatArray, i: FloatArray, err: FloatArray, rtol: float
) -> BoolArray:
    """:func:`wrench_met` for k samples: Γ (k, m, a), w (k, m), i (k, a), err = Γi − w."""
    e = _max(_abs(err.T), axis=0)  # reductions over the long axis are the fast ones
    wmax = _max(_abs(w.T), axis=0)
    met = e <= rtol * wmax  # the common case: no need for the round-off term
    if not met.all():
        rest = ~met
        products = _max(np.einsum("kma,ka->km", _abs(gam[rest]), _abs(i[rest])), axis=1)
        met[rest] = e[rest] <= rtol * np.maximum(wmax[rest], 1e-5 * products)
    return np.asarray(met)


def judge(
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    i: FloatArray,
    power: tuple[FloatArray, float] | None,
    rtol: float,
) -> Verdict:
    """Check currents ``i`` against the problem (Γ, w, d, bounds, cone).

    ``power`` is ``(R (n,), P_max)`` or ``None``; ``rtol`` the wrench tolerance. The
    common answer (every bound exactly held, the demand met) costs a handful of array
    operations; the current scale is computed only when a bound is touched.
    """
    if not bool(np.isfinite(i).all()):
        return Verdict(False, False, "the currents are not finite")
    viol = max(float(_max(lo - i)), float(_max(i - hi))) if i.shape[0] else 0.0
    dead = 0.0
    if float(_min(d, initial=1.0)) == 0.0:
        dead = float(_max(_abs(i[d == 0.0]), initial=0.0))
    s = -1.0
    if viol > 0.0 or dead > 0.0 or power is not None:
        s = current_scale(lo, hi, i)
        tol = BOUND_RTOL * s
        if viol > tol or dead > tol:
            return Verdict(
                False,
                False,
                f"the currents break the bounds by {max(viol, dead):.3g} A "
                f"(tolerance {tol:.3g} A = {BOUND_RTOL:g} x current scale {s:.3g} A)",
            )
    if power is not None:
        r, p_max = power
        norm = float(np.sqrt(np.sum(r * i * i)))
        ctol = BOUND_RTOL * s * float(np.sqrt(_max(r)))
        if norm > np.sqrt(p_max) + ctol:
            return Verdict(
                False,
                False,
                f"the currents dissipate {norm * norm:.6g} W, above max_power {p_max:.6g} W",
            )
    met, rel = wrench_met(gam, w, i, rtol)
    if met:
        return Verdict(True, True, "")
    return Verdict(True, False, f"relative wrench error {rel:.3g} (tolerance {rtol:g})")


def stage1_certified(
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    s: FloatArray | None,
    i: FloatArray,
    power: tuple[FloatArray, float] | None,
) -> bool:
    """True when ``i`` satisfies the KKT conditions of stage 1 (within the limits).

    Stage 1 minimises :math:`\\tfrac12\\lVert S(\\Gamma i - w)\\rVert^2` over the box (and
    the cone). With :math:`g = \\Gamma^\\top S^2 (\\Gamma i - w)` on the coils with
    :math:`d_k > 0`, and :math:`\\mu \\ge 0` the cone multiplier (0 when the cone is
    absent or slack, else the least-squares fit on the free coils), the gradient
    :math:`g + \\mu\\, 2 R i` must vanish on free coils and point out of every active
    bound, all within :data:`KKT_RTOL` of :math:`\\max_k \\sum_r |\\Gamma_{rk}| s_r^2
    |(\\Gamma i - w)_r|`. The convex problem's KKT conditions are sufficient, so a
    certified ``i`` is a least-error point.
    """
    on = d > 0.0
    g_on = gam[:, on]
    u = i[on]
    s2 = np.ones(w.shape[0]) if s is None else s * s
    res = g_on @ u - w
    grad = g_on.T @ (s2 * res)
    # the gradient's scale: each coil's column size times the largest weighted residual
    # (not the residual of the rows it reaches: with a zero or unreachable row those can be
    # round-off alone), floored by the round-off of Γi − w
    colsum = float(_max(_abs(g_on).T @ s2, initial=0.0))
    gscale = max(
        colsum * float(_max(_abs(res), initial=0.0)),
        1e-9 * float(_max(_abs(g_on.T) @ (s2 * (_abs(w) + _abs(g_on) @ _abs(u))), initial=0.0)),
    )
    if gscale == 0.0:
        return True  # the wrench error has no gradient: every feasible point is optimal
    sc = current_scale(lo, hi, i)
    atol = 1e-7 * max(sc, 1e-300)
    at_lo, at_hi, free = _faces(u, lo[on], hi[on], atol)
    if power is not None:
        r, p_max = power
        ri = 2.0 * r[on] * u
        norm = float(np.sqrt(np.sum(r[on] * u * u)))
        if norm >= np.sqrt(p_max) * (1 - 1e-6) and free.any():
            denom = float(ri[free] @ ri[free])
            mu = max(0.0, -float(grad[free] @ ri[free]) / denom) if denom > 0.0 else 0.0
            grad = grad + mu * ri
    return _box_kkt(grad, at_lo, at_hi, free, KKT_RTOL * gscale)


def _faces(
    u: FloatArray, lb: FloatArray, ub: FloatArray, atol: float
) -> tuple[BoolArray, BoolArray, BoolArray]:
    """Coils at their lower bound only, at their upper bound only, and free.

    A coil at both (a box narrower than ``atol``, e.g. a slew window that pins it) is
    in none of them: its multiplier may have either sign.
    """
    lo_on = u <= lb + atol
    hi_on = u >= ub - atol
    return lo_on & ~hi_on, hi_on & ~lo_on, ~(lo_on | hi_on)


def _box_kkt(
    grad: FloatArray, at_lo: BoolArray, at_hi: BoolArray, free: BoolArray, gtol: float
) -> bool:
    """Gradient 0 on free coils, pointing out of every active bound (within ``gtol``)."""
    if (_abs(grad[free]) > gtol).any():
        return False
    return not bool((grad[at_lo] < -gtol).any() or (grad[at_hi] > gtol).any())


def wls_certified(
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    s: FloatArray | None,
    i: FloatArray,
    gamma: float,
) -> bool:
    """True when ``i`` satisfies the KKT conditions of the WLS problem.

    In :math:`u = D^{-1/2} i`, :math:`G = \\Gamma D^{1/2}` (coils with :math:`d_k > 0`) the
    gradient of :math:`\\tfrac12(u^\\top u + \\gamma \\lVert S(Gu - w)\\rVert^2)` is
    :math:`u + \\gamma G^\\top S^2 (G u - w)`; it must vanish on free coils and point out
    of every active bound, within :data:`KKT_RTOL` of the size of its terms.
    """
    on = d > 0.0
    sq = np.sqrt(d[on])
    g = gam[:, on] * sq
    u = i[on] / sq
    s2 = np.ones(w.shape[0]) if s is None else s * s
    res = g @ u - w
    grad = u + gamma * (g.T @ (s2 * res))
    gscale = max(
        float(_max(_abs(u), initial=0.0)),
        gamma * float(_max(_abs(g.T) @ (s2 * _abs(res)), initial=0.0)),
    )
    if gscale == 0.0:
        return True
    lb, ub = lo[on] / sq, hi[on] / sq
    atol = 1e-7 * max(float(_max(_abs(u), initial=0.0)), 1e-300)
    at_lo, at_hi, free = _faces(u, lb, ub, atol)
    return _box_kkt(grad, at_lo, at_hi, free, KKT_RTOL * gscale)
