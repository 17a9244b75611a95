"""The linear programs of the objectives, and the loss stage they share (internal).

:mod:`allocator.backends._objectives` states the objectives. Here: :func:`_loss`, the
least-loss solve on either kind of backend (the closed form's eq. 16 or a QP backend's
certified loss driver); the LPs of ``"peak"`` (:math:`\\min t`, :math:`|i_k| \\le t`) and
``"sparse"`` (:math:`\\min \\sum_k \tau_k / d_k`, :math:`|i_k| \\le \tau_k`), their
second stages (:func:`_peak_qp`, :func:`_sparse_face`), and the direction LP of
``mode="direction"`` (:func:`direction_scale`: :math:`\\max \\lambda` s.t.
:math:`\\Gamma i = \\lambda w`), all posed on data scaled to unit size (:class:`_Scaled`)
and handed to the backend's ``_program``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..arrays import FloatArray
from ..result import Status
from ._driver import SOLVED, RawSolve
from ._polish import Power
from ._qp import QpBackend

__all__ = ["SHRINK", "direction_scale"]

#: Relative shrinks of the direction LP's scale λ* tried in turn for stage 2 (the
#: interior-point λ* is accurate to about 1e-9 relative; at λ* itself the feasible set
#: of Γ i = λ w is a point).
SHRINK = (1e-9, 1e-8, 1e-7)

Power3 = tuple[FloatArray, float] | None


# ---- the loss engine of either kind of backend --------------------------------------------
def _loss(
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
) -> tuple[FloatArray, Status, int | None, str, int]:
    """The backend's own least-loss answer (QP engine, or eq. 16 with the limits checked)."""
    if isinstance(be, QpBackend):
        out: tuple[FloatArray, Status, int | None, str, int] = be.solve_core(
            gam, w, d, lo, hi, s, power, mode, gamma
        )
        return out
    from .closed_form import closed_form_currents, verdict

    i = closed_form_currents(gam, w, d)
    status, msg = verdict(gam, w, d, lo, hi, i, power)
    return i, status, None, msg, 1


# ---- the LPs on scaled data -----------------------------------------------------------------
class _Scaled:
    """The active coils' data in scaled units: :math:`u = i_A/\\sigma`, rows over their size."""

    def __init__(
        self,
        gam: FloatArray,
        rhs: FloatArray,
        d: FloatArray,
        lo: FloatArray,
        hi: FloatArray,
        power: Power3,
        sigma: float,
    ) -> None:
        on = np.flatnonzero(d > 0.0)
        self.on, self.sigma, self.n = on, sigma, int(on.shape[0])
        g = gam[:, on] * sigma
        rho = np.maximum(np.max(np.abs(g), axis=1, initial=0.0), np.abs(rhs))
        keep = rho > 0.0
        self.g = g[keep] / rho[keep, None]
        self.rhs = rhs[keep] / rho[keep]
        self.lb, self.ub = lo[on] / sigma, hi[on] / sigma
        self.pw: Power | None = None
        if power is not None:
            r, p_max = power
            root = float(np.sqrt(p_max))
            coef = np.sqrt(r[on]) * sigma
            self.pw = Power(coef / root, 1.0) if root > 0.0 else Power(coef, 0.0)

    def box_rows(self, nx: int) -> tuple[FloatArray, FloatArray]:
        """Rows ``A x <= b`` of the finite bounds on the first n variables."""
        eye = np.eye(self.n, nx)
        fh, fl = np.isfinite(self.ub), np.isfinite(self.lb)
        return np.vstack((eye[fh], -eye[fl])), np.concatenate((self.ub[fh], -self.lb[fl]))

    def abs_rows(self, nx: int, t_col: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        """Rows of :math:`\\pm u_k \\le t_k` (``t_col``: the column of each coil's bound)."""
        n = self.n
        a = np.zeros((2 * n, nx))
        k = np.arange(n)
        a[k, k] = 1.0
        a[n + k, k] = -1.0
        a[k, t_col] = -1.0
        a[n + k, t_col] = -1.0
        return a, np.zeros(2 * n)


def _current_scale(
    gam: FloatArray, rhs: FloatArray, d: FloatArray, lo: FloatArray, hi: FloatArray
) -> float:
    """A current scale [A]: the largest finite bound of an active coil, else the size of
    the least-norm currents."""
    on = d > 0.0
    b = np.concatenate((lo[on], hi[on]))
    fin = np.abs(b[np.isfinite(b)])
    if fin.size and float(fin.max()) > 0.0:
        return float(fin.max())
    x = np.linalg.lstsq(gam[:, on], rhs, rcond=None)[0]
    top = float(np.max(np.abs(x), initial=0.0))
    return top if top > 0.0 and np.isfinite(top) else 1.0


def _program(
    be: Any,
    h: FloatArray,
    c: FloatArray,
    a_eq: FloatArray,
    b_eq: FloatArray,
    a_le: FloatArray,
    b_le: FloatArray,
    pw: Power | None,
) -> RawSolve:
    """The backend's program solve; a solver exception becomes a failed state."""
    try:
        raw: RawSolve = be._program(h, c, a_eq, b_eq, a_le, b_le, pw)
    except Exception as exc:  # the solver's own exception types: a status, not a crash
        return RawSolve(None, 2, None, f"{be.name}: {type(exc).__name__}: {exc}")
    return raw


def _peak_lp(be: Any, sc: _Scaled) -> tuple[float | None, int | None, str]:
    """:math:`t^*` [A] of the peak LP, or ``None`` with the solver's message."""
    n = sc.n
    nx = n + 1
    c = np.zeros(nx)
    c[n] = 1.0
    a_eq = np.hstack((sc.g, np.zeros((sc.g.shape[0], 1))))
    a1, b1 = sc.abs_rows(nx, np.full(n, n, dtype=np.intp))
    a2, b2 = sc.box_rows(nx)
    raw = _program(
        be, np.zeros(nx), c, a_eq, sc.rhs, np.vstack((a1, a2)), np.concatenate((b1, b2)), sc.pw
    )
    if raw.state != SOLVED or raw.x is None:
        return None, raw.iterations, f"peak LP: {raw.message}"
    t = max(float(raw.x[n]), float(np.max(np.abs(raw.x[:n]), initial=0.0)))
    return t * sc.sigma, raw.iterations, ""


def _peak_qp(be: Any, sc: _Scaled, d: FloatArray, cap: float) -> FloatArray | None:
    """Least loss with :math:`|u_k| \\le` ``cap`` (scaled) by the backend's program."""
    n = sc.n
    dn = d[sc.on]
    h = float(dn.max()) / dn
    eye = np.eye(n)
    a2, b2 = sc.box_rows(n)
    a_le = np.vstack((eye, -eye, a2))
    b_le = np.concatenate((np.full(2 * n, cap), b2))
    raw = _program(be, h, np.zeros(n), sc.g, sc.rhs, a_le, b_le, sc.pw)
    if raw.state != SOLVED or raw.x is None:
        return None
    i = np.zeros(d.shape[0])
    i[sc.on] = raw.x * sc.sigma
    return i


def _sparse_lp(be: Any, sc: _Scaled, d: FloatArray) -> tuple[FloatArray | None, int | None, str]:
    """The sparse LP's currents :math:`u` (scaled, active coils), or ``None``.

    An interior-point LP solution lies in the relative interior of the optimal face (its
    analytic centre), so its support is the largest of any minimiser: stage 2 keeps it.
    """
    n = sc.n
    nx = 2 * n
    dn = d[sc.on]
    cw = float(dn.max()) / dn  # 1/d_k over 1/max d (>= 1)
    c = np.concatenate((np.zeros(n), cw))
    a_eq = np.hstack((sc.g, np.zeros((sc.g.shape[0], n))))
    a1, b1 = sc.abs_rows(nx, n + np.arange(n, dtype=np.intp))
    a2, b2 = sc.box_rows(nx)
    raw = _program(
        be, np.zeros(nx), c, a_eq, sc.rhs, np.vstack((a1, a2)), np.concatenate((b1, b2)), sc.pw
    )
    if raw.state != SOLVED or raw.x is None:
        return None, raw.iterations, f"sparse LP: {raw.message}"
    return np.asarray(raw.x[:n]), raw.iterations, ""


def _sparse_face(
    be: Any,
    gam: FloatArray,
    z: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    power: Power3,
    gamma: float,
    sc: _Scaled,
    u: FloatArray,
) -> tuple[FloatArray, Status, int | None, str, float]:
    """Stage 2 of sparse: the least loss on the LP's optimal face, by the loss engine.

    On the face the signs :math:`\varsigma_k` of the LP point are fixed (0 where it is 0:
    those coils get :math:`d_k = 0`; the others' box is cut at 0), and the L1 objective is
    the linear row :math:`\\sum_k \\varsigma_k i_k / d_k = L^*`, appended to Γ.
    """
    n = d.shape[0]
    i_lp = np.zeros(n)
    i_lp[sc.on] = u * sc.sigma
    tol = 1e-6 * float(np.max(np.abs(i_lp), initial=0.0))
    sign = np.where(i_lp > tol, 1.0, np.where(i_lp < -tol, -1.0, 0.0))
    sign[d == 0.0] = 0.0
    d2 = np.where(sign != 0.0, d, 0.0)
    lo2 = np.where(sign > 0.0, np.maximum(lo, 0.0), np.where(sign < 0.0, lo, np.maximum(lo, 0.0)))
    hi2 = np.where(sign < 0.0, np.minimum(hi, 0.0), np.where(sign > 0.0, hi, np.minimum(hi, 0.0)))
    with np.errstate(divide="ignore"):
        row = np.where(sign != 0.0, sign / np.where(d > 0.0, d, 1.0), 0.0)
    l1 = float(row @ i_lp)
    if not d2.any():
        return np.zeros(n), "optimal", 0, "", 0.0
    # a bound active at the analytic centre is active on the whole face: pinned there
    btol = 1e-6 * sc.sigma
    at_hi = (sign != 0.0) & np.isfinite(hi) & (i_lp >= hi - btol)
    at_lo = (sign != 0.0) & np.isfinite(lo) & (i_lp <= lo + btol) & ~at_hi
    pin = at_hi | at_lo
    i_pin = np.where(at_hi, hi, np.where(at_lo, lo, 0.0))
    free = (sign != 0.0) & ~pin
    lo2 = np.where(pin, i_pin, lo2)
    hi2 = np.where(pin, i_pin, hi2)
    g_s = gam[:, free]
    rank = int(np.linalg.matrix_rank(g_s)) if free.any() else 0
    if rank == int(free.sum()):
        # independent columns: the face is one point, the exact solution on the support
        i = i_pin.copy()
        if free.any():
            i[free] = np.linalg.lstsq(g_s, z - gam @ i_pin, rcond=None)[0]
        return i, "optimal", 0, "", float(row @ i)
    if int(np.linalg.matrix_rank(np.vstack((g_s, row[free])))) == rank:
        g2, z2 = gam, z  # the L1 row is implied by Γ i = z on the support
    else:
        g2, z2 = np.vstack((gam, row)), np.append(z, l1)
    i, st, it, msg, _ = _loss(be, g2, z2, d2, lo2, hi2, None, power, "priority", gamma)
    return i, st, it, msg, float(row @ i)


def direction_scale(
    be: Any,
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    power: Power3,
) -> tuple[float | None, int | None, str]:
    """The largest :math:`\\lambda \\in [0, 1]` with :math:`\\Gamma i = \\lambda w` within the
    limits (an LP), or ``None`` with the solver's message.

    A scale within :math:`10^{-9}` of 1 is 1 (the caller shrinks a smaller one, see
    :data:`SHRINK`).
    """
    if not bool(np.any(w != 0.0)):
        return 1.0, 0, ""
    sigma = _current_scale(gam, w, d, lo, hi)
    sc = _Scaled(gam, w, d, lo, hi, power, sigma)
    on = d > 0.0
    g = gam[:, on] * sigma
    rho = np.maximum(np.max(np.abs(g), axis=1, initial=0.0), np.abs(w))
    keep = rho > 0.0
    n = sc.n
    nx = n + 1
    c = np.zeros(nx)
    c[n] = -1.0
    a_eq = np.hstack((g[keep] / rho[keep, None], -(w[keep] / rho[keep])[:, None]))
    a2, b2 = sc.box_rows(nx)
    lam_rows = np.zeros((2, nx))
    lam_rows[0, n] = 1.0
    lam_rows[1, n] = -1.0
    a_le = np.vstack((a2, lam_rows))
    b_le = np.concatenate((b2, [1.0, 0.0]))
    raw = _program(be, np.zeros(nx), c, a_eq, np.zeros(a_eq.shape[0]), a_le, b_le, sc.pw)
    if raw.state != SOLVED or raw.x is None:
        return None, raw.iterations, f"direction LP (largest scale of w): {raw.message}"
    lam = min(1.0, max(0.0, float(raw.x[n])))
    if lam >= 1.0 - 1e-9:
        return 1.0, raw.iterations, ""
    return lam, raw.iterations, ""
