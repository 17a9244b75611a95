"""The bounds of :class:`allocator.Plan`: its limits box and its amplifier.

Checked once at construction: the :class:`~allocator.Limits` box (it must admit 0 for
every coil), its ohmic-power cone, and the :class:`~allocator.limits.Amplifier` (peak
current; with ``dt`` the R-L voltage-slew window of :func:`allocator.limits.rl_step`).
Per sample: the limits box met with the weighted peak box :math:`|i_k| \\le d_k i_{peak,k}`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .errors import ProblemError, UnsupportedLimit
from .limits import WINDOW_RTOL, Amplifier, check_window, rl_step, slew_bounds, window_of
from .problem import Limits

if TYPE_CHECKING:
    from collections.abc import Callable

    from .arrays import FloatArray, IntArray
    from .backends._qp import QpBackend


class _Bounds:
    """The limits and amplifier part of :class:`allocator.Plan` (a mixin of it)."""

    # set by Plan.__init__ (declared here for the type checker)
    backend: str
    dt: float | None
    _qp: QpBackend | None
    _lo: FloatArray | None
    _hi: FloatArray | None
    _peak: FloatArray | None
    n_coils: int
    _gamma1: Callable[[FloatArray, IntArray], FloatArray]

    def _check_limits(
        self, limits: Limits | None, n: int
    ) -> tuple[FloatArray | None, FloatArray | None, tuple[FloatArray, float] | None]:
        """The checked box ``(lo, hi)`` of all ``n`` coils and the power cone ``(R, P_max)``
        of ``limits`` (each ``None`` where absent)."""
        if limits is None:
            return None, None, None
        if not isinstance(limits, Limits):
            raise ProblemError(f"limits: expected allocator.Limits, got {type(limits).__name__}")
        lo, hi = limits.box(n)
        bad = (lo > 0.0) | (hi < 0.0)
        if bad.any():
            k = int(np.argmax(bad))
            raise ProblemError(
                f"limits: coil {k} has bounds [{lo[k]}, {hi[k]}] that exclude 0, but a coil "
                "outside the active set carries 0"
            )
        power = None
        if limits.max_power is not None:
            if self._qp is None or not self._qp.cones:
                raise UnsupportedLimit(
                    f"limits.max_power: backend {self.backend!r} cannot take the ohmic-power "
                    "cone Σ R_k i_k² ≤ P_max; use 'clarabel' or 'cvxpy'"
                )
            r = np.broadcast_to(np.asarray(limits.resistance, dtype=np.float64), (n,))
            power = (np.array(r), float(limits.max_power))
        return lo, hi, power

    def _check_amplifier(self, amp: Amplifier, n: int, dt: float | None) -> None:
        """Check ``amp`` (each entry a scalar or ``n``) and ``dt``; keep the peak currents
        and, with ``dt``, the R-L step :math:`(a, g)` and the window's width :math:`2gV`."""
        if not isinstance(amp, Amplifier):
            raise ProblemError(f"amplifier: expected allocator.limits.Amplifier, got {amp!r}")
        vals = {}
        for name, arr in (
            ("peak_current", amp.peak_current),
            ("supply_voltage", amp.supply_voltage),
            ("resistance", amp.resistance),
            ("inductance", amp.inductance),
        ):
            if arr.ndim == 1 and arr.shape != (n,):
                raise ProblemError(
                    f"amplifier.{name}: expected a scalar or {n} entries, got shape {arr.shape}"
                )
            vals[name] = np.broadcast_to(arr, (n,)).astype(np.float64)
        self._peak = vals["peak_current"]
        # every peak finite: d·peak is 0 at d = 0 without the inf·0 guard of _box
        self._peak_finite = bool(np.isfinite(self._peak).all())
        if dt is None:
            return
        if isinstance(dt, bool) or not isinstance(dt, int | float | np.floating | np.integer):
            raise ProblemError(f"dt: expected a sample time in s, got {dt!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ProblemError(f"dt: must be finite and > 0, got {dt}")
        self.dt = float(dt)
        self._a, self._g = rl_step(vals["resistance"], vals["inductance"], self.dt)
        self._gv = self._g * vals["supply_voltage"]
        # the window's width 2gV and the round-off it may lose (limits.check_window)
        self._gv2 = 2.0 * self._gv
        self._gv_tol = WINDOW_RTOL * self._gv2

    def _box(
        self, coils: IntArray | slice, d: FloatArray
    ) -> tuple[FloatArray | None, FloatArray | None]:
        """The limits box met with the weighted peak box, of ``coils`` (the one copy)."""
        lo = None if self._lo is None else self._lo[coils]
        hi = None if self._hi is None else self._hi[coils]
        if self._peak is None:
            return lo, hi
        if self._peak_finite:
            cap = d * self._peak[coils]
        else:
            with np.errstate(invalid="ignore"):  # inf·0 at d = 0 is 0, as peak_limits has it
                cap = np.where(d == 0.0, 0.0, d * self._peak[coils])
        if lo is None or hi is None:
            return -cap, cap
        return np.maximum(lo, -cap), np.minimum(hi, cap)

    def _slew_box(
        self,
        prev: FloatArray,
        pv: FloatArray,
        nu: FloatArray | None,
        coils: IntArray,
        d: FloatArray,
        gam: FloatArray,
        g_all: FloatArray | None,
    ) -> tuple[
        IntArray,
        FloatArray,
        FloatArray,
        FloatArray,
        FloatArray,
        tuple[FloatArray, FloatArray, FloatArray],
        list[int],
        list[int],
    ]:
        """The bounds of one step under the slew window from the previous currents.

        The box of all coils (:meth:`_box`) met with the R-L window
        :func:`allocator.limits.window_of` (back-EMF :math:`e = \\Gamma^\\top \\nu` from
        ``g_all``, Γ of every coil, when the plan moves) by
        :func:`allocator.limits.slew_bounds`. Returns the coils of the problem (the active
        ones and any the window forces in), their Γ, weights and bounds, the full box
        ``(lo, hi, d)`` of all coils, and the overridden and forced coils.
        """
        n = self.n_coils
        d_full = np.zeros(n)
        d_full[coils] = d
        lo_f, hi_f = self._box(slice(None), d_full)
        assert lo_f is not None and hi_f is not None
        emf = 0.0 if g_all is None or nu is None else nu @ g_all
        slo, shi = window_of(self._a, self._g, self._gv, prev, emf)
        if not (np.abs(shi - slo - self._gv2) <= self._gv_tol).all():
            check_window(slo, shi, self._gv, prev, np.broadcast_to(emf, prev.shape))
        lo_f, hi_f, d_full, overrides, forced = slew_bounds(lo_f, hi_f, slo, shi, d_full)
        if forced:
            coils = np.union1d(coils, forced)
            gam = g_all[:, coils] if g_all is not None else self._gamma1(pv, coils)
        return (
            coils,
            gam,
            d_full[coils],
            lo_f[coils],
            hi_f[coils],
            (lo_f, hi_f, d_full),
            overrides,
            forced,
        )
