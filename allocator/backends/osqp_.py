"""OSQP backend (native ``osqp.OSQP``): operator-splitting (ADMM) QP solver.

OSQP (Stellato, Banjac, Goulart, Bemporad, Boyd, "OSQP: an operator splitting solver
for quadratic programs", Math. Prog. Comp. 12, 2020). One solver object is set up per
structure (form, active coils): the sparsity of the constraint matrix is fixed, so each
sample only updates its values (``Ax``) and the bound vectors and re-solves,
warm-started from the previous primal-dual pair. At OSQP's default
``eps_abs = eps_rel = 1e-3`` (no polishing) the currents are up to 0.017 A off on the
maglev scenarios here; the defaults here (tolerances 1e-6, solution polishing, and a
warm-started re-solve at 1e-10 whenever polishing fails) keep them within 1e-6 A of the
reference on well-conditioned rows. On near-singular rows (a singular value of Γ√d of
1e-7 of the largest) OSQP's polish still reports success 0.2-1.9 A from the minimiser,
its wrench within tolerance; so every equality-QP answer also gets the driver's exact
active-set polish (``polish_eq``, :func:`~allocator.backends._polish.refine_eq`), and one
that no face certifies is solved again in the two priority stages. A solve that hits the iteration limit (a warm start, or a step size adapted
on earlier samples, far from this one) is repeated once on a freshly set-up solver.
"Solved inaccurate", iteration or time limits count as ``"solver_failed"``; "primal
infeasible" (also inaccurate) switches the priority driver to its two stages.

Limits (no hangs): ``max_iter = 20000`` ADMM iterations (OSQP's own default is 4000;
solves that succeed on the test suite need up to 12300) and ``time_limit = 1.0`` s per
solve (OSQP's own default, 1e10 s, is off in effect). A 20000-iteration solve of these
3 × 5..10 problems takes 10-15 ms, so the time limit only stops a solver slowed by
something else. A solve that runs out of either ends FAILED with a message naming
the limit (``"OSQP status 'maximum iterations reached': iteration limit reached
(max_iter = 20000)"``). One QP costs at most four solves (the tight re-solve after an
unsuccessful polish, and the fresh solver after an iteration limit).

Warm start: yes. Cones: no (the ohmic-power limit raises
:class:`~allocator.UnsupportedLimit`).

Settings: the names ``OSQP.setup`` takes (the fields of OSQP's ``OSQPSettings`` and the
few ``update_settings`` handles itself); any other name is a :class:`TypeError` at
construction (:func:`~allocator.backends._settings.check_settings`). A wrong value of a
known setting (``eps_abs=-1``, ``max_iter="x"``) is a :class:`~allocator.SolverError` at
construction too: the settings are tried once there, on a 1-variable set-up.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..errors import SolverError
from . import _settings
from ._qp import FAILED, INFEASIBLE, SOLVED, Power, QpBackend, RawSolve, settings_with
from ._settings import check_settings
from ._spec import SettingsSpec

__all__ = ["DEFAULT_SETTINGS", "OsqpBackend"]

#: Settings that keep every answer within 1e-6 A of the reference: ADMM to 1e-6, then
#: solution polishing (an exact solve on the identified active set). When polishing
#: fails, the same sample is re-solved, warm-started, at :data:`TIGHT_EPS`. Every solve
#: stops at ``max_iter`` iterations or ``time_limit`` seconds (see the module docstring).
DEFAULT_SETTINGS: dict[str, Any] = {
    "eps_abs": 1e-6,
    "eps_rel": 1e-6,
    "polishing": True,
    "polish_refine_iter": 10,
    "max_iter": 20000,
    "time_limit": 1.0,
    "verbose": False,
    "warm_starting": True,
}


#: Tolerance of the re-solve after an unsuccessful polish.
TIGHT_EPS = 1e-10


class _Slot:
    """One OSQP solver and the value buffers of its structure."""

    __slots__ = ("axbuf", "lower", "solver", "tail", "upper")

    def __init__(
        self, solver: Any, axbuf: FloatArray, tail: FloatArray, lower: FloatArray, upper: FloatArray
    ) -> None:
        self.solver = solver
        self.axbuf = axbuf
        self.tail = tail
        self.lower = lower
        self.upper = upper


def _pattern(m: int, nu: int, lifted: bool) -> tuple[FloatArray, Any, Any]:
    """CSC index arrays of A = [G; I] (E) or [[SG, -I]; [I, 0]] (lifted)."""
    rows: list[int] = []
    for j in range(nu):
        rows.extend(range(m))
        rows.append(m + j)
    counts = [m + 1] * nu
    if lifted:
        rows.extend(range(m))
        counts += [1] * m
    indptr = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    indices = np.asarray(rows, dtype=np.int64)
    return np.zeros(indices.shape[0]), indices, indptr


class OsqpBackend(QpBackend):
    """Registry backend ``"osqp"``.

    Parameters
    ----------
    **settings
        OSQP settings, applied over :data:`DEFAULT_SETTINGS` and passed through
        unchanged (e.g. ``warm_starting=False`` to measure cold starts).

    Raises
    ------
    TypeError
        A setting OSQP does not have.
    SolverError
        OSQP refuses a value (see the module docstring).
    """

    name = "osqp"
    bounds = True
    cones = False
    warm_start = True
    updatable = True
    refine_wls = True
    detects_infeasibility = True
    polish_eq = True

    @classmethod
    def settings_spec(cls, solver: str | None, settings: Mapping[str, object]) -> SettingsSpec:
        """The fields of OSQP's ``OSQPSettings`` and the names ``update_settings`` handles.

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
            Those names (imports osqp).
        """
        return SettingsSpec(_settings.osqp_names())

    def __init__(self, **settings: object) -> None:
        import osqp
        import scipy.sparse as sp

        check_settings(self.name, settings, spec=self.settings_spec(None, settings))
        self._osqp = osqp
        self._sp = sp
        self.settings = settings_with(DEFAULT_SETTINGS, settings)
        self._eps = (float(self.settings["eps_abs"]), float(self.settings["eps_rel"]))
        self._retry = bool(self.settings.get("polishing")) and min(self._eps) > TIGHT_EPS
        self._slots: dict[tuple[Any, ...], _Slot] = {}
        # values are checked once, here, by a 1-variable set-up: a wrong one must be an
        # error at construction, not a solver_failed on every later sample
        one = sp.csc_matrix(np.ones((1, 1)))
        try:
            osqp.OSQP().setup(one, np.zeros(1), one, -np.ones(1), np.ones(1), **self.settings)
        except Exception as exc:  # osqp raises its own error types on bad settings
            raise SolverError(f"osqp: setup failed: {exc}") from exc

    def _make(self, key: tuple[Any, ...], m: int, nu: int, hu: float, hr: float | None) -> _Slot:
        sp = self._sp
        lifted = hr is not None
        data, indices, indptr = _pattern(m, nu, lifted)
        nx = nu + (m if lifted else 0)
        rows_a = m + nu
        axbuf = np.ones((nu, m + 1))
        tail = -np.ones(m) if lifted else np.zeros(0)
        data[:] = np.concatenate((axbuf.ravel(), tail))
        a = sp.csc_matrix((data, indices, indptr), shape=(rows_a, nx))
        diag = np.full(nx, hu)
        if lifted:
            diag[nu:] = hr
        on = np.flatnonzero(diag)
        p = sp.csc_matrix((diag[on], (on, on)), shape=(nx, nx))
        lower = np.zeros(rows_a)
        upper = np.zeros(rows_a)
        solver = self._osqp.OSQP()
        try:
            solver.setup(p, np.zeros(nx), a, lower, upper, **self.settings)
        except Exception as exc:  # osqp raises its own error types on bad settings
            raise SolverError(f"osqp: setup failed: {exc}") from exc
        slot = _Slot(solver, axbuf, tail, lower, upper)
        self._slots[key] = slot
        return slot

    def _run(
        self, slot: _Slot, g: FloatArray, b: FloatArray, lb: FloatArray, ub: FloatArray
    ) -> RawSolve:
        m = b.shape[0]
        slot.axbuf[:, :m] = g.T
        slot.lower[:m] = b
        slot.upper[:m] = b
        slot.lower[m:] = lb
        slot.upper[m:] = ub
        ax = (
            slot.axbuf.ravel()
            if slot.tail.shape[0] == 0
            else np.concatenate((slot.axbuf.ravel(), slot.tail))
        )
        solver = slot.solver
        solver.update(Ax=ax, l=slot.lower, u=slot.upper)
        res = solver.solve(raise_error=False)
        info = res.info
        iters = int(info.iter)
        val = int(info.status_val)
        if val in (1, 2) and int(info.status_polish) != 1 and self._retry:
            # polishing failed: finish this sample at a tight tolerance, warm-started
            solver.update_settings(eps_abs=TIGHT_EPS, eps_rel=TIGHT_EPS)
            res = solver.solve(raise_error=False)
            solver.update_settings(eps_abs=self._eps[0], eps_rel=self._eps[1])
            info = res.info
            iters += int(info.iter)
            val = int(info.status_val)
        if val == 1:
            return RawSolve(np.array(res.x, dtype=np.float64), SOLVED, iters, "")
        msg = f"OSQP status {info.status!r}"
        text = str(info.status)
        if "iterations" in text:
            msg += f": iteration limit reached (max_iter = {self.settings.get('max_iter')})"
        elif "time limit" in text:
            msg += f": time limit reached (time_limit = {self.settings.get('time_limit')} s)"
        state = INFEASIBLE if val in (3, 4) else FAILED
        x = None if res.x is None else np.array(res.x, dtype=np.float64)
        return RawSolve(x, state, iters, msg)

    def _solve_fresh_on_limit(
        self,
        key: tuple[Any, ...],
        m: int,
        nu: int,
        hu: float,
        hr: float | None,
        g: FloatArray,
        b: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
    ) -> RawSolve:
        slot = self._slots.get(key) or self._make(key, m, nu, hu, hr)
        raw = self._run(slot, g, b, lb, ub)
        if raw.state == FAILED and "'maximum iterations reached'" in raw.message:
            fresh = self._make(key, m, nu, hu, hr)  # replaces the slot
            again = self._run(fresh, g, b, lb, ub)
            iters = (raw.iterations or 0) + (again.iterations or 0)
            return RawSolve(again.x, again.state, iters, again.message)
        return raw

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
        """One OSQP solver per (form, rows, coils[, γ]), its values updated in place.

        Form E: :math:`P = I`, :math:`A = [G; I]`; the lifted forms:
        :math:`P = \\mathrm{diag}(h_u I, h_r I)` with :math:`(h_u, h_r) = (0, 1)` (L) or
        :math:`(1, \\gamma)` (W), :math:`A = [[G, -I]; [I, 0]]`. ``pw`` is never given.
        """
        m, nu = g.shape
        if form == "E":
            return self._solve_fresh_on_limit(("E", m, nu), m, nu, 1.0, None, g, b, lb, ub)
        if form == "L":
            return self._solve_fresh_on_limit(("L", m, nu), m, nu, 0.0, 1.0, g, b, lb, ub)
        key = ("W", m, nu, gamma)
        return self._solve_fresh_on_limit(key, m, nu, 1.0, gamma, g, b, lb, ub)
