"""The solve of one sample's problem by :class:`allocator.Plan`.

The least-loss problem of the active coils goes to the backend's kernel (eq. 16 for the
closed form, which checks limits but never enforces them; a QP backend's one-sample call
or its priority driver); another objective, or ``mode="direction"``, to the objectives'
engine (:func:`allocator.backends._objectives.solve_arrays`). Statuses are the judge's.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .backends._objectives import check_objective, check_support, thermal_resistance
from .backends._objectives import solve_arrays as solve_objective_arrays
from .backends.closed_form import met_unbounded, min_norm, verdict
from .errors import ProblemError

if TYPE_CHECKING:
    from .api import Allocator
    from .arrays import FloatArray, IntArray
    from .backends._qp import QpBackend
    from .problem import Limits
    from .result import Status


class _Solve:
    """The one-sample solve part of :class:`allocator.Plan` (a mixin of it)."""

    # set by Plan.__init__ (declared here for the type checker)
    allocator: Allocator
    objective: str
    mode: str
    gamma: float
    limits: Limits | None
    n_coils: int
    _qp: QpBackend | None
    _sample: Any
    _s_arg: FloatArray | None
    _power: tuple[FloatArray, float] | None
    _inf: tuple[FloatArray, FloatArray]

    def _objective_of(
        self, objective: str | None, temperatures: object
    ) -> tuple[str, FloatArray | None] | None:
        """``None`` for the default least-loss path, else the objective and
        :math:`R_k(T_k)` [Ω] of all coils (``"thermal"``)."""
        obj = self.objective if objective is None else check_objective(objective)
        if obj == "loss" and self.mode != "direction" and temperatures is None:
            return None
        check_support(self.allocator.backend, obj, self.mode)
        if obj != "thermal":
            if temperatures is not None:
                raise ProblemError(
                    f"temperatures: only objective='thermal' uses them (objective={obj!r})"
                )
            return obj, None
        res = None if self.limits is None else self.limits.resistance
        return obj, thermal_resistance(res, temperatures, self.n_coils)

    def _solve(
        self,
        gam: FloatArray,
        w: FloatArray,
        d: FloatArray,
        lo: FloatArray | None,
        hi: FloatArray | None,
        coils: IntArray,
    ) -> tuple[FloatArray, Status, int | None, str, dict[str, Any]]:
        """The backend's kernel on the active coils' problem (statuses by the judge)."""
        qp = self._qp
        power = None if self._power is None else (self._power[0][coils], self._power[1])
        if qp is None:  # eq. 16; limits checked, not enforced
            i = min_norm(gam[None], d[None], w[None, :, None])[0, :, 0]
            if lo is None and hi is None and power is None and met_unbounded(gam, w, d, i):
                return i, "optimal", None, "", {}
            a = d.shape[0]
            lo_c = self._inf[0][:a] if lo is None else lo
            hi_c = self._inf[1][:a] if hi is None else hi
            status, msg = verdict(gam, w, d, lo_c, hi_c, i, power)
            return i, status, None, msg, {}
        a = d.shape[0]
        lo = self._inf[0][:a] if lo is None else lo
        hi = self._inf[1][:a] if hi is None else hi
        sample = self._sample
        if sample is not None and power is None and self.mode == "priority":
            out = sample(gam, w, d, lo, hi, False)
            if out is not None:
                return out[0], "optimal", out[1], "", {}
        i, status, iters, msg, stages = qp.solve_core(
            gam, w, d, lo, hi, self._s_arg, power, self.mode, self.gamma
        )
        return i, status, iters, msg, ({"stages": stages} if stages != 1 else {})

    def _solve_objective(
        self,
        gam: FloatArray,
        w: FloatArray,
        d: FloatArray,
        lo: FloatArray | None,
        hi: FloatArray | None,
        coils: IntArray,
        spec: tuple[str, FloatArray | None],
    ) -> tuple[FloatArray, Status, int | None, str, dict[str, Any]]:
        """The objectives' engine on the active coils' problem (statuses by the judge)."""
        obj, r_all = spec
        power = None if self._power is None else (self._power[0][coils], self._power[1])
        a = d.shape[0]
        lo = self._inf[0][:a] if lo is None else lo
        hi = self._inf[1][:a] if hi is None else hi
        r_t = None if r_all is None else r_all[coils]
        out = solve_objective_arrays(
            self.allocator.backend,
            gam,
            w,
            d,
            lo,
            hi,
            self._s_arg,
            power,
            self.mode,
            self.gamma,
            obj,
            r_t,
        )
        out[4]["objective"] = obj
        return out
