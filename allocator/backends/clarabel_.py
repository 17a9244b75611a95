"""Clarabel backend (native ``clarabel.DefaultSolver``): interior-point conic solver.

Clarabel (Goulart, Chen, "Clarabel: an interior-point solver for conic programs with
quadratic objectives", arXiv:2405.12762, 2024). The only native backend that takes the
ohmic-power limit :math:`\\sum_k R_k i_k^2 \\le P_{max}`, a second-order cone
:math:`(\\sqrt{P_{max}},\\ \\mathrm{diag}(\\sqrt{R_k d_k})\\,u) \\in \\mathcal{Q}`. One solver
is set up per structure (form, active coils, which bounds are finite, cone present) with
presolve off, so that each sample updates the values of A and b in place. An
interior-point method has no warm start: every solve starts from its own initial point.
The defaults tighten the gap and feasibility tolerances to 1e-10: at Clarabel's 1e-8
the currents are up to 7.7e-5 A off on the ``fast_move`` scenario here, at 1e-10 still
7.4e-6 A where a bound is nearly active, which the near-bound active-set polish
(:func:`~allocator.backends._polish.polish_near`) brings to 1.6e-7 A. "Almost solved"
and iteration, time or numerical failures count as ``"solver_failed"``; (almost) primal
infeasible switches the priority driver to its two stages.

Limits (no hangs): ``max_iter = 200`` interior-point iterations (Clarabel's own
default; solves that succeed on the test suite need at most 15) and ``time_limit = 1.0``
s per solve (Clarabel's own default is none). A solve that runs out of either ends
FAILED with a message naming the limit (``"Clarabel status MaxIterations: iteration
limit reached (max_iter = 200)"``, ``... MaxTime: time limit reached (time_limit = 1.0
s)"``).

Warm start: no. Cones: the second-order cone (ohmic power).

Settings: the attributes of ``clarabel.DefaultSettings``; any other name is a
:class:`TypeError` at construction (:func:`~allocator.backends._settings.check_settings`).
A wrong value of a known setting (``max_iter=-1``, ``tol_feas="x"``) is not checked at
construction: Clarabel refuses it when the first solver of a structure is set up, and
that allocation ends ``"solver_failed"`` with Clarabel's error in its message.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..errors import SolverError
from . import _settings
from ._qp import ALMOST, FAILED, INFEASIBLE, SOLVED, Power, QpBackend, RawSolve, settings_with
from ._settings import check_settings
from ._spec import SettingsSpec

__all__ = ["DEFAULT_SETTINGS", "ClarabelBackend"]

#: Settings that keep every answer within 1e-6 A of the reference; every solve stops at
#: ``max_iter`` iterations or ``time_limit`` seconds (see the module docstring).
DEFAULT_SETTINGS: dict[str, Any] = {
    "verbose": False,
    "presolve_enable": False,
    "tol_gap_abs": 1e-10,
    "tol_gap_rel": 1e-10,
    "tol_feas": 1e-10,
    "tol_ktratio": 1e-8,
    "max_iter": 200,
    "time_limit": 1.0,
}


class _Slot:
    """One Clarabel solver and its constraint matrix's fixed sparsity pattern.

    ``dense`` holds the constraint matrix in the cone order (zero, nonnegative, SOC)
    with its constant blocks filled in once; ``take`` lists, in CSC (column-major)
    order, the flat positions of its structural nonzeros, so that each update only
    writes Γ√d (and the cone's diagonal) into ``dense`` and gathers ``data``.
    """

    __slots__ = ("data", "dense", "soc", "solver", "take")

    def __init__(self, dense: FloatArray, take: Any, soc: Any) -> None:
        self.dense = dense
        self.take = take
        self.soc = soc
        self.data = np.asarray(dense.ravel()[take])
        self.solver: Any = None


class ClarabelBackend(QpBackend):
    """Registry backend ``"clarabel"``.

    Parameters
    ----------
    **settings
        Clarabel settings (attributes of ``clarabel.DefaultSettings``), applied over
        :data:`DEFAULT_SETTINGS`. ``presolve_enable`` must stay off for updates.

    Raises
    ------
    TypeError
        A setting Clarabel does not have (see the module docstring).
    """

    name = "clarabel"
    bounds = True
    cones = True
    warm_start = False
    updatable = True
    refine_wls = True
    detects_infeasibility = True
    polish_eq = True
    objectives: tuple[str, ...] = ("loss", "peak", "sparse", "thermal")
    direction = True

    @classmethod
    def settings_spec(cls, solver: str | None, settings: Mapping[str, object]) -> SettingsSpec:
        """The public data attributes of ``clarabel.DefaultSettings()`` (imports clarabel).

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
        return SettingsSpec(_settings.clarabel_names())

    def __init__(self, **settings: object) -> None:
        import clarabel
        import scipy.sparse as sp

        # checked here, not as a solver_failed on every later sample
        check_settings(self.name, settings, spec=self.settings_spec(None, settings))
        self._cl = clarabel
        self._sp = sp
        self.settings = settings_with(DEFAULT_SETTINGS, settings)
        self._slots: dict[tuple[Any, ...], _Slot] = {}

    @staticmethod
    def _pattern(g: FloatArray, fin_lo: Any, fin_hi: Any, lifted: bool, pw: Power | None) -> _Slot:
        """The constraint matrix of one structure, dense, with its structural pattern.

        Every entry of Γ√d keeps its slot even when it happens to be exactly 0, so that
        ``update(A=data)`` stays aligned with the pattern Clarabel was set up with.
        """
        m, nu = g.shape
        nx = nu + (m if lifted else 0)
        eye = np.eye(nu, nx)
        blocks = [np.hstack((g, -np.eye(m))) if lifted else g, eye[fin_hi], -eye[fin_lo]]
        n_rows = sum(blk.shape[0] for blk in blocks)
        soc = None
        if pw is not None:
            soc_block = np.zeros((nu + 1, nx))
            soc_block[1:, :nu] = -np.diag(pw.coef)
            blocks.append(soc_block)
            k = np.arange(nu)
            soc = (n_rows + 1 + k) * nx + k  # flat positions of the cone's diagonal
        dense = np.vstack(blocks)
        pattern = np.zeros(dense.shape, dtype=bool)
        pattern[:m, :] = True
        pattern[m:] = dense[m:] != 0  # identity blocks: their nonzeros are structural
        if soc is not None:
            pattern.ravel()[soc] = True
        rows, cols = np.nonzero(pattern.T)  # column-major order: (col, row) pairs
        return _Slot(dense, cols * nx + rows, soc)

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
        """One Clarabel solver per structure, its values (A, b) updated in place.

        Form E: :math:`P = I`; the lifted forms: :math:`P = \\mathrm{diag}(h_u I, h_r I)`
        with :math:`(h_u, h_r) = (0, 1)` (L) or :math:`(1, \\gamma)` (W). Cones: the
        zero cone (equality rows), the nonnegative cone (finite bounds) and, with ``pw``,
        the second-order cone :math:`(\\rho, c \\circ u)`. Stage 1 (L) accepts "almost
        solved": it only fixes the attainable wrench.
        """
        cl = self._cl
        m, nu = g.shape
        hu: float = 0.0 if form == "L" else 1.0
        hr: float | None = None if form == "E" else (1.0 if form == "L" else gamma)
        lifted = hr is not None
        fin_lo = np.isfinite(lb)
        fin_hi = np.isfinite(ub)
        key = (form, m, nu, hr, fin_lo.tobytes(), fin_hi.tobytes(), pw is not None)
        rhs = [b, ub[fin_hi], -lb[fin_lo]]
        if pw is not None:
            rhs.append(np.concatenate(([pw.root_max], np.zeros(nu))))
        bvec = np.concatenate(rhs)
        slot = self._slots.get(key)
        if slot is None:
            slot = self._pattern(g, fin_lo, fin_hi, lifted, pw)
            nx = slot.dense.shape[1]
            rows, cols = np.divmod(slot.take, nx)
            a = self._sp.csc_matrix((slot.data, (rows, cols)), shape=slot.dense.shape)
            diag = np.full(nx, hu)
            if lifted:
                diag[nu:] = hr
            on = np.flatnonzero(diag)
            p = self._sp.csc_matrix((diag[on], (on, on)), shape=(nx, nx))
            cones = [cl.ZeroConeT(m)]
            nb = int(fin_lo.sum() + fin_hi.sum())
            if nb:
                cones.append(cl.NonnegativeConeT(nb))
            if pw is not None:
                cones.append(cl.SecondOrderConeT(nu + 1))
            st = cl.DefaultSettings()
            for k, v in self.settings.items():
                if not hasattr(st, k):
                    raise SolverError(f"clarabel: unknown setting {k!r}")
                setattr(st, k, v)
            try:
                slot.solver = cl.DefaultSolver(p, np.zeros(nx), a, bvec, cones, st)
            except Exception as exc:  # clarabel raises plain exceptions on bad data
                raise SolverError(f"clarabel: setup failed: {exc}") from exc
            self._slots[key] = slot
        else:
            dense = slot.dense
            dense[:m, :nu] = g
            if pw is not None:
                dense.ravel()[slot.soc] = -pw.coef
            np.take(dense.ravel(), slot.take, out=slot.data)
            slot.solver.update(A=slot.data, b=bvec)
        sol = slot.solver.solve()
        status = sol.status
        iters = int(sol.iterations)
        name = str(status)
        if status == cl.SolverStatus.Solved or (
            form == "L" and status == cl.SolverStatus.AlmostSolved
        ):
            # stage 1 only fixes the attainable wrench; stage 2 must be fully solved
            return RawSolve(np.asarray(sol.x, dtype=np.float64), SOLVED, iters, "")
        msg = f"Clarabel status {name}"
        if status == cl.SolverStatus.MaxIterations:
            msg += f": iteration limit reached (max_iter = {self.settings.get('max_iter')})"
        elif status == cl.SolverStatus.MaxTime:
            msg += f": time limit reached (time_limit = {self.settings.get('time_limit')} s)"
        if status in (cl.SolverStatus.PrimalInfeasible, cl.SolverStatus.AlmostPrimalInfeasible):
            return RawSolve(None, INFEASIBLE, iters, msg)
        if status == cl.SolverStatus.AlmostSolved:
            return RawSolve(np.asarray(sol.x, dtype=np.float64), ALMOST, iters, msg)
        return RawSolve(np.asarray(sol.x, dtype=np.float64), FAILED, iters, msg)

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
        """One LP/QP of the objectives (:mod:`allocator.backends._objectives`), set up anew.

        .. math:: \\min_x \\tfrac12 \\sum_j h_j x_j^2 + c^\\top x \\quad \\text{s.t.} \\quad
                  A_{eq} x = b_{eq},\\ A_{le} x \\le b_{le},\\
                  \\lVert c_{pw} \\circ x_{1..n} \\rVert_2 \\le \\rho

        (zero, nonnegative and, with ``pw``, second-order cones; no structure cache: these
        objectives are not the per-sample loss path).
        """
        cl, sp = self._cl, self._sp
        nx = c.shape[0]
        blocks = [a_eq, a_le]
        rhs = [b_eq, b_le]
        cones = [cl.ZeroConeT(a_eq.shape[0]), cl.NonnegativeConeT(a_le.shape[0])]
        if pw is not None:
            nc = pw.coef.shape[0]
            soc = np.zeros((nc + 1, nx))
            soc[1:, :nc] = -np.diag(pw.coef)
            blocks.append(soc)
            rhs.append(np.concatenate(([pw.root_max], np.zeros(nc))))
            cones.append(cl.SecondOrderConeT(nc + 1))
        a = sp.csc_matrix(np.vstack(blocks))
        on = np.flatnonzero(h)
        p = sp.csc_matrix((h[on], (on, on)), shape=(nx, nx))
        st = cl.DefaultSettings()
        for k, v in self.settings.items():
            setattr(st, k, v)
        solver = cl.DefaultSolver(p, c, a, np.concatenate(rhs), cones, st)
        sol = solver.solve()
        iters = int(sol.iterations)
        if sol.status == cl.SolverStatus.Solved:
            return RawSolve(np.asarray(sol.x, dtype=np.float64), SOLVED, iters, "")
        msg = f"Clarabel status {sol.status}"
        if sol.status in (cl.SolverStatus.PrimalInfeasible, cl.SolverStatus.AlmostPrimalInfeasible):
            return RawSolve(None, INFEASIBLE, iters, msg)
        return RawSolve(np.asarray(sol.x, dtype=np.float64), FAILED, iters, msg)
