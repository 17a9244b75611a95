"""DAQP backend (native ``daqp.Model``): a dual active-set QP solver.

DAQP (Arnström, Bemporad, Axehill, "A dual active-set solver for embedded quadratic
programming using recursive LDLᵀ updates", IEEE TAC 67(8), 2022) solves these small
dense QPs exactly (finite termination, no tolerance on optimality) and flags
infeasibility, which the priority driver uses to switch to its two stages. One
``daqp.Model`` is set up per structure (form, active coils) and then updated in place.
The working set is reset on every update (``sense`` passed explicitly): DAQP 0.11's
reuse of the previous working set after an update of A returned wrong answers flagged
optimal (0.3 A off, or NaN) on 127 of 400 solves of a random problem sequence here; on
these small problems a cold start costs about 1 µs more. Stage 1's
Hessian is singular in the currents; DAQP's proximal-point iterations (``eps_prox``
automatic, its default) handle it exactly.

Warm start: no (see above). Cones: no (the ohmic-power limit raises
:class:`~allocator.UnsupportedLimit`). Default settings: ``primal_tol=1e-10``.

Settings: the keys of ``daqp.Model().settings``; any other name is a :class:`TypeError`
at construction (:func:`~allocator.backends._settings.check_settings`; DAQP itself
would ignore it). A wrong value of a known setting is not checked at construction: the
first solve that sets up a workspace fails (DAQP raises, e.g. a ``TypeError`` for a
string), and the allocation ends ``"solver_failed"`` with DAQP's error in its message.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from .._compiled import NATIVE
from ..arrays import FloatArray, IntArray
from ..result import Status
from . import _settings
from ._judge import QP_WRENCH_RTOL
from ._qp import (
    FAILED,
    INFEASIBLE,
    SOLVED,
    Power,
    QpBackend,
    RawSolve,
    check_sample_values,
    settings_with,
)
from ._settings import check_settings
from ._spec import SettingsSpec

if TYPE_CHECKING:
    from .._native import Workspace

__all__ = ["DEFAULT_SETTINGS", "DaqpBackend"]

_sqrt = np.sqrt
_divide = np.divide
_multiply = np.multiply
_all = np.logical_and.reduce
_le = np.less_equal
_vdot = np.vdot
_INF = float("inf")
_RTOL2 = QP_WRENCH_RTOL**2

#: Settings that keep every answer within 1e-6 A of the reference.
DEFAULT_SETTINGS: dict[str, Any] = {"primal_tol": 1e-10}

_EXITFLAGS = {
    2: "soft optimal",
    1: "optimal",
    -1: "primal infeasible",
    -2: "cycling detected",
    -3: "unbounded",
    -4: "iteration limit reached",
    -5: "non-convex problem",
    -6: "initial working set overdetermined",
    -7: "time limit reached",
}


class _SetupFailed(RuntimeError):
    """DAQP's ``setup`` returned a negative exit flag (the workspace is discarded)."""


class _Slot:
    r"""One DAQP workspace and the buffers of its structure.

    ``lo_ext``/``hi_ext`` hold ``[bounds (nb) | equality rows (m) | check (nb)]``: DAQP
    gets views of the first ``nb + m`` entries, and the fast path writes :math:`\sqrt d`
    into the check part of ``lo_ext`` against ones in ``hi_ext``, so that one comparison
    ``lo_ext <= hi_ext`` checks the bounds (NaN, crossed), w (NaN) and :math:`d \le 1`.
    ``gbuf`` holds ``[Γ√d (m·nb) | w (m)]`` for one finiteness test (a dot product).
    """

    __slots__ = (
        "bl",
        "bl_head",
        "bl_tail",
        "bu",
        "bu_head",
        "bu_tail",
        "g",
        "gbuf",
        "gbuf_w",
        "gshape",
        "hi_ext",
        "lo_ext",
        "lower_in_place",
        "model",
        "native",
        "nb",
        "sense",
        "sq",
        "sq_rows",
        "vshape",
        "wshape",
    )

    def __init__(self, model: Any, nb: int, m: int, sense: Any) -> None:
        self.model = model
        # form E's compiled twin (allocator._native.Workspace), set by DaqpBackend._slot
        self.native: Workspace | None = None
        self.lower_in_place = False  # see _reads_lower_in_place
        self.sense = sense
        self.nb = nb
        self.lo_ext = np.full(2 * nb + m, -np.inf)
        self.hi_ext = np.full(2 * nb + m, np.inf)
        self.hi_ext[nb + m :] = 1.0
        self.bl = self.lo_ext[: nb + m]
        self.bu = self.hi_ext[: nb + m]
        self.sq = self.lo_ext[nb + m :]
        self.sq[:] = 0.0
        # √d repeated on every row of Γ: a broadcasting assignment and a product of equal
        # shapes cost half of one broadcasting product (numpy 2's ufunc set-up)
        self.sq_rows = np.zeros((m, nb))
        # views made once: the bound part and the equality part of each vector
        self.bl_head, self.bl_tail = self.bl[:nb], self.bl[nb:]
        self.bu_head, self.bu_tail = self.bu[:nb], self.bu[nb:]
        self.gbuf = np.zeros(m * nb + m)
        self.g = self.gbuf[: m * nb].reshape(m, nb)
        self.gbuf_w = self.gbuf[m * nb :]
        # the shapes of the sample arrays this slot takes (form E: nb = n)
        self.gshape, self.wshape, self.vshape = (m, nb), (m,), (nb,)


def _reads_lower_in_place(slot: _Slot, a: FloatArray) -> bool:
    """True when the slot's DAQP model reads ``slot.bl`` in place (form E only).

    DAQP 0.11's ``setup`` keeps the contiguous float64 buffers it is given (no copy),
    so an ``update`` that passes only ``bupper`` still sees new lower bounds: the
    per-sample path then skips passing ``blower`` (0.3 µs of about 10). Probed once per
    workspace, so that a DAQP that copies is detected and gets ``blower`` every time:
    minimise ½‖u‖² over u ≥ 1 (constraint rows free), then write u ≥ 2 into the
    buffer and update with ``bupper`` only.
    """
    model, nb = slot.model, slot.nb
    probe = np.zeros_like(slot.sense)  # every row an inequality (the probe's rows are free)
    saved = slot.lo_ext.copy(), slot.hi_ext.copy()
    slot.bl[:] = -np.inf
    slot.bu[:] = np.inf
    slot.bl[:nb] = 1.0
    model.update(A=a, bupper=slot.bu, blower=slot.bl, sense=probe)
    model.solve()
    slot.bl[:nb] = 2.0
    model.update(A=a, bupper=slot.bu, sense=probe)
    x, _fval, flag, _info = model.solve()
    slot.lo_ext[:], slot.hi_ext[:] = saved
    return bool(flag == 1 and np.allclose(x, 2.0, rtol=0.0, atol=1e-9))


def _solve_slot(
    slot: _Slot,
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    check: bool,
) -> tuple[FloatArray, int | None] | None:
    r"""Form E on ``slot`` (arrays of its shapes, every :math:`d_k > 0`), or ``None``.

    With ``check`` the value checks are fused into the arrays built anyway:
    ``lower/√d ≤ upper/√d`` and ``w ≤ w`` (fails on NaN in a bound or in w and on
    crossed bounds), :math:`\sqrt d \le 1`, and one dot product over ``[Γ√d | w]``
    (non-finite Γ, w or d). When a fused check fails,
    :func:`~allocator.backends._polish.check_sample_values` names the field (or passes,
    when the dot product only overflowed on huge finite values). Without ``check`` a
    non-finite answer is rejected instead.
    """
    sq = _sqrt(d, out=slot.sq)
    _divide(lo, sq, out=slot.bl_head)
    bu = slot.bu
    _divide(hi, sq, out=slot.bu_head)
    slot.bl_tail[:] = w
    slot.bu_tail[:] = w
    rows = slot.sq_rows
    rows[...] = sq
    g = _multiply(gam, rows, out=slot.g)
    if check:
        slot.gbuf_w[:] = w
        gb = slot.gbuf
        if not (_le(slot.lo_ext, slot.hi_ext).all() and gb.dot(gb) < _INF):
            check_sample_values(gam, w, d, lo, hi)
    model = slot.model
    if slot.lower_in_place:
        up = model.update(A=g, bupper=bu, sense=slot.sense)
    else:
        up = model.update(A=g, bupper=bu, blower=slot.bl, sense=slot.sense)
    if up < 0:  # DAQP refused the data (e.g. dependent equality rows): generic driver
        return None
    x, _fval, flag, info = model.solve()
    if flag != 1:
        return None
    # the judge, fused (see allocator.backends._judge): every bound holds in the scaled
    # variables within 1e-9·‖x‖ (round-off of an active bound), and ‖G x − w‖₂ ≤
    # ε‖w‖₂/√m, which implies ‖Γi − w‖∞ ≤ ε‖w‖∞; anything else (NaN included) takes the
    # generic, scaled driver and the full judge
    r = g.dot(x)
    r -= w
    if not r.dot(r) <= _RTOL2 * w.dot(w) / w.shape[0]:
        return None
    # on these short vectors a Python loop costs less than numpy's reductions
    bl, bu = slot.bl_head, slot.bu_head
    for a, b, c in zip(bl.tolist(), x.tolist(), bu.tolist(), strict=True):
        if not a <= b <= c:
            t = 1e-9 * _sqrt(x.dot(x))  # an active bound met only to round-off
            if not ((bl <= x + t).all() and (x - t <= bu).all()):
                return None
            break
    return x * sq, info["iterations"]


#: The codes of ``allocator._native.Workspace.solve`` (allocator/_c/native.c).
_CHECK_FAILED, _NOT_MET = -1, -2


def _solve_either(
    slot: _Slot,
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    on: IntArray,
) -> tuple[FloatArray, int | None] | None:
    """:func:`_solve_slot` of checked values (``check=False``) on the coils ``on`` (those
    with d > 0, the slot's), the others carrying 0: in C when the slot has its compiled
    workspace (which gathers the columns itself), else, or on any other code than an
    answer or a refusal, in Python."""
    ws = slot.native
    if ws is not None:
        out = ws.solve(gam, w, d, lo, hi, False)
        if out.__class__ is tuple:
            return out
        if out == _NOT_MET:
            return None
    n = d.shape[0]
    if on.shape[0] == n:
        return _solve_slot(slot, gam, w, d, lo, hi, False)
    got = _solve_slot(slot, gam[:, on], w, d[on], lo[on], hi[on], False)
    if got is None:
        return None
    i = np.zeros(n)
    i[on] = got[0]
    return i, got[1]


def _native_workspace(m: int, nb: int, settings: Mapping[str, float]) -> Workspace | None:
    """Form E's compiled workspace with DAQP's settings, or ``None`` (not built, or a
    shape or setting it does not take: the Python steps then run)."""
    if NATIVE is None or m > nb:
        return None
    try:
        return NATIVE.Workspace(m, nb, dict(settings), QP_WRENCH_RTOL)
    except (ValueError, TypeError, OverflowError):
        return None


class DaqpBackend(QpBackend):
    """Registry backend ``"daqp"``.

    Parameters
    ----------
    **settings
        DAQP settings (``primal_tol``, ``iter_limit``, ...), applied over
        :data:`DEFAULT_SETTINGS` and passed through unchanged.

    Raises
    ------
    TypeError
        A setting DAQP does not have (see the module docstring).
    """

    name = "daqp"
    bounds = True
    cones = False
    warm_start = False
    updatable = True
    refine_wls = False
    detects_infeasibility = True
    polish_eq = False
    # peak and the direction scale are LPs, solved exactly by DAQP's proximal-point
    # iterations (:meth:`_program`); sparse's tie-break needs the relative-interior point
    # of an interior-point LP, which an active-set vertex is not
    objectives: tuple[str, ...] = ("loss", "peak", "thermal")
    direction = True

    @classmethod
    def settings_spec(cls, solver: str | None, settings: Mapping[str, object]) -> SettingsSpec:
        """The keys of ``daqp.Model().settings`` (imports daqp).

        Parameters
        ----------
        solver : str or None
            The solver: the part of the registry name after ``":"`` (None for a bare
            name). Only the backends over several solvers (cvxpy, qpsolvers) read it.
        settings : Mapping[str, object]
            The settings given. Only qpsolvers reads them (a solver's table may depend
            on one, as proxqp's on ``backend``).

        Returns
        -------
        SettingsSpec
            Those names.
        """
        return SettingsSpec(_settings.daqp_model())

    def __init__(self, **settings: object) -> None:
        import daqp

        check_settings(
            self.name, settings, spec=self.settings_spec(None, settings)
        )  # DAQP itself ignores unknown keys silently
        self._daqp = daqp
        self.settings = settings_with(DEFAULT_SETTINGS, settings)
        self._slots: dict[tuple[Any, ...], _Slot] = {}
        self._hot: _Slot | None = None  # the form-E slot used last (solve_sample)

    def _slot(self, key: tuple[Any, ...], h: FloatArray, a: FloatArray, nb: int, m: int) -> _Slot:
        slot = self._slots.get(key)
        if slot is None:
            nx = h.shape[0]
            sense = np.zeros(nb + m, dtype=np.int32)
            sense[nb:] = 5  # equality rows
            model = self._daqp.Model()
            slot = _Slot(model, nb, m, sense)
            flag = model.setup(h, np.zeros(nx), a, slot.bu, slot.bl, sense)[0]
            if flag < 0:
                # not kept: a failed set-up must not poison later problems of the shape
                raise _SetupFailed(f"DAQP setup exitflag {flag} ({_EXITFLAGS.get(flag, '?')})")
            model.settings = self.settings
            self._slots[key] = slot
            if key[0] == "E":
                slot.lower_in_place = _reads_lower_in_place(slot, a)
                slot.native = _native_workspace(m, nb, model.settings)
                self._hot = slot
        return slot

    def solve_sample(
        self,
        gam: FloatArray,
        w: FloatArray,
        d: FloatArray,
        lo: FloatArray | None,
        hi: FloatArray | None,
        check: bool = True,
    ) -> tuple[FloatArray, int | None] | None:
        r"""Form E in one DAQP call, or ``None`` (take the generic driver).

        The common sample runs on the workspace used last: same shapes, every
        :math:`d_k > 0` (see :func:`_solve_slot` for its fused checks). Weights 0 (a
        dead coil, a coil faded out) or another shape go through
        :meth:`_sample_reduced`. ``None`` when a bound is missing, no workspace of the
        shape exists yet, or the equality QP was not solved (infeasible demand).

        Parameters
        ----------
        gam : ndarray, shape (m, n)
            :math:`\Gamma`.
        w : ndarray, shape (m,)
            The wrench.
        d : ndarray, shape (n,)
            The weights :math:`d`.
        lo, hi : ndarray or None
            Current bounds (n,) [A]; ``None``: unbounded.
        check : bool, optional
            Run the value checks (finite Γ and w, :math:`0 \le d \le 1`).

        Returns
        -------
        tuple of (ndarray, int or None), or None
            The currents (n,) [A] and the iterations, or ``None`` to take the generic path.
        """
        if lo is None or hi is None:
            return None
        slot = self._hot
        if slot is not None and slot.native is not None:
            # _solve_slot's steps in C (allocator/_c/native.c): an answer, or a code
            out = slot.native.solve(gam, w, d, lo, hi, check)
            if out.__class__ is tuple:
                return out
            if out == _NOT_MET:
                return None
            if out == _CHECK_FAILED:
                check_sample_values(gam, w, d, lo, hi)  # names the field
            # (_NOT_THIS_PATH, or values that only a fused test refused: the steps below)
        if (
            slot is not None
            and gam.shape == slot.gshape
            and w.shape == slot.wshape
            and d.shape == slot.vshape
            and lo.shape == slot.vshape
            and hi.shape == slot.vshape
            and min(d.tolist()) > 0.0
        ):
            return _solve_slot(slot, gam, w, d, lo, hi, check)
        return self._sample_reduced(gam, w, d, lo, hi, check)

    def _sample_reduced(
        self,
        gam: FloatArray,
        w: FloatArray,
        d: FloatArray,
        lo: FloatArray,
        hi: FloatArray,
        check: bool,
    ) -> tuple[FloatArray, int | None] | None:
        """The sample on its coils with :math:`d_k > 0` (the others carry 0).

        With ``check`` every value is checked first on the full arrays, fused (one
        ``vdot`` for Γ and w, one comparison for the bounds, and a coil with weight 0
        must admit 0); on a failure
        :func:`~allocator.backends._polish.check_sample_values` names the field.
        """
        shape = gam.shape
        if (
            len(shape) != 2
            or w.shape != shape[:1]
            or d.shape != shape[1:]
            or lo.shape != d.shape
            or hi.shape != d.shape
        ):
            return None
        dl = d.tolist()
        if not (min(dl, default=-1.0) >= 0.0 and max(dl) <= 1.0):
            return None  # (the generic driver says which weight is wrong)
        on = np.flatnonzero(d)
        if check:
            off = d == 0.0
            if not (
                _vdot(gam, gam) + w.dot(w) < _INF  # finite Γ (every coil) and w
                and _all(_le(lo, hi))  # no NaN bound, none crossed
                and _all(_le(lo[off], 0.0))  # coils with weight 0 admit 0
                and _all(_le(0.0, hi[off]))
            ):
                check_sample_values(gam, w, d, lo, hi)
        m = shape[0]
        slot = self._slots.get(("E", m, on.shape[0]))
        if slot is None:
            return None
        self._hot = slot  # (the next sample's first try: often as many coils)
        return _solve_either(slot, gam, w, d, lo, hi, on)

    def solve_core(
        self,
        gam: FloatArray,
        w: FloatArray,
        d: FloatArray,
        lo: FloatArray,
        hi: FloatArray,
        s: FloatArray | None,
        power: tuple[FloatArray, float] | None,
        mode: str,
        gamma: float,
        *,
        check: bool = False,
    ) -> tuple[FloatArray, Status, int | None, str, int]:
        """The common sample inlined (all coils active, demand met): :meth:`solve_sample`.

        Anything else (a coil with weight 0, WLS, an infeasible demand) goes through
        the generic driver of :class:`~allocator.backends._qp.QpBackend`.

        Parameters
        ----------
        gam : ndarray, shape (m, n)
            :math:`\\Gamma`.
        w : ndarray, shape (m,)
            The wrench.
        d : ndarray, shape (n,)
            The weights :math:`d`.
        lo, hi : ndarray, shape (n,)
            Current bounds [A] (±inf where unbounded).
        s : ndarray or None
            Priority weights (m,); ``None``: :math:`S = I`.
        power : tuple of (ndarray, float) or None
            The ohmic cone :math:`(R, P_{max})`, or ``None``.
        mode : {"priority", "wls"}
            Priority (wrench, then loss) or the weighted sum of the two.
        gamma : float
            The wrench weight :math:`\\gamma` of ``"wls"``.
        check : bool, optional
            Run :func:`~allocator.backends._polish.check_sample_values` first.

        Returns
        -------
        currents : ndarray, shape (n,)
        status : str
            The judge's.
        iterations : int or None
        message : str
        qps : int
            The number of QPs solved.
        """
        if mode == "priority" and power is None:
            slot = self._slots.get(("E", w.shape[0], d.shape[0]))
            if slot is not None:
                self._hot = slot
                out = self.solve_sample(gam, w, d, lo, hi, check)
                if out is not None:
                    return out[0], "optimal", out[1], "", 1
        return super().solve_core(gam, w, d, lo, hi, s, power, mode, gamma, check=check)

    def _run(
        self, slot: _Slot, a: FloatArray, b: FloatArray, lb: FloatArray, ub: FloatArray
    ) -> RawSolve:
        nu = lb.shape[0]
        slot.bl[:nu] = lb
        slot.bu[:nu] = ub
        slot.bl[slot.nb :] = b
        slot.bu[slot.nb :] = b
        up = slot.model.update(A=a, bupper=slot.bu, blower=slot.bl, sense=slot.sense)
        if up < 0:
            # DAQP refuses the data (dependent equality rows) but would still report
            # "optimal" for its old model: never solve after a failed update
            return RawSolve(None, FAILED, 0, f"DAQP update exitflag {up} (degenerate data)")
        x, _fval, flag, info = slot.model.solve()
        iters = int(info["iterations"])
        if flag == 1:
            return RawSolve(np.asarray(x, dtype=np.float64), SOLVED, iters, "")
        msg = f"DAQP exitflag {flag} ({_EXITFLAGS.get(flag, 'unknown')})"
        state = INFEASIBLE if flag == -1 else FAILED
        return RawSolve(np.asarray(x, dtype=np.float64), state, iters, msg)

    def _kernel(
        self,
        form: str,
        g: FloatArray,
        b: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
        gamma: float | None,
        pw: Power | None,
    ) -> RawSolve:
        """One DAQP workspace per (form, rows, coils[, γ]), updated in place.

        Form E: Hessian :math:`I`; the lifted forms: :math:`\\mathrm{diag}(h_u I, h_r I)`
        over :math:`(u, r)` with :math:`(h_u, h_r) = (0, 1)` (L) or :math:`(1, \\gamma)` (W),
        and :math:`A = [G, -I]`. ``pw`` is never given (no cones).
        """
        m, nu = g.shape
        if form == "E":
            key: tuple[Any, ...] = ("E", m, nu)
            slot = self._slots.get(key)
            if slot is None:
                slot = self._slot(key, np.eye(nu), g, nu, m)
            return self._run(slot, g, b, lb, ub)
        hu, hr = (0.0, 1.0) if form == "L" else (1.0, gamma)
        key = (form, m, nu, hr)
        a = np.hstack((g, -np.eye(m)))
        slot = self._slots.get(key)
        if slot is None:
            h = np.diag(np.concatenate((np.full(nu, hu), np.full(m, hr))))
            slot = self._slot(key, h, a, nu + m, m)
        return self._run(slot, a, b, lb, ub)

    def _program(
        self,
        h: FloatArray,
        c: FloatArray,
        a_eq: FloatArray,
        b_eq: FloatArray,
        a_le: FloatArray,
        b_le: FloatArray,
        pw: Power | None,
    ) -> RawSolve:
        """One LP/QP of the objectives (:mod:`allocator.backends._objectives`) by ``daqp.solve``.

        .. math:: \\min_x \\tfrac12 \\sum_j h_j x_j^2 + c^\\top x \\quad \\text{s.t.} \\quad
                  A_{eq} x = b_{eq},\\ A_{le} x \\le b_{le}

        A singular Hessian (an LP) runs DAQP's proximal-point iterations (``eps_prox =
        1e-2`` unless given; each outer iteration is an exact active-set QP, and the last
        one's active set is the LP's optimal vertex). No cone (``cones`` is False).
        """
        if pw is not None:  # never reached: the driver refuses the cone first
            return RawSolve(None, FAILED, None, "daqp: no second-order cone")
        nx = c.shape[0]
        a = np.vstack((a_eq, a_le))
        m_eq = a_eq.shape[0]
        bu = np.concatenate((b_eq, b_le))
        bl = np.concatenate((b_eq, np.full(a_le.shape[0], -_INF)))
        sense = np.zeros(a.shape[0], dtype=np.int32)
        sense[:m_eq] = 5
        opts = dict(self.settings)
        if not np.all(h > 0.0):
            opts.setdefault("eps_prox", 1e-2)
        opts.setdefault("iter_limit", 5000)
        x, _fval, flag, info = self._daqp.solve(np.diag(h), c, a, bu, bl, sense, **opts)
        iters = int(info.get("iterations", 0)) if isinstance(info, dict) else None
        if flag in (1, 2):
            return RawSolve(np.asarray(x, dtype=np.float64), SOLVED, iters, "")
        msg = f"DAQP exitflag {flag} ({_EXITFLAGS.get(flag, '?')})"
        if flag == -1:
            return RawSolve(None, INFEASIBLE, iters, msg)
        return RawSolve(np.asarray(x, dtype=np.float64)[:nx], FAILED, iters, msg)
