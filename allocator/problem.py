"""The allocation problem and its limits, validated once at construction.

.. math::

    \\min_i \\; \\sum_k i_k^2 / d_k
    \\quad \\text{s.t.} \\quad \\Gamma i = w,\\quad i_{lo} \\le i \\le i_{hi},
    \\quad \\textstyle\\sum_k R_k i_k^2 \\le P_{max}

with :math:`d_k = 0` forcing :math:`i_k = 0`. Backends never re-validate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._compiled import NATIVE
from ._scalars import as_real
from .arrays import FloatArray, as_float_array, check_weights
from .errors import ProblemError

__all__ = ["PRIORITY_RATIO_MIN", "AllocationProblem", "Limits", "check_priority", "priority_fault"]

_min_reduce, _max_reduce = np.minimum.reduce, np.maximum.reduce
_NDARRAY, _F64 = np.ndarray, np.dtype(np.float64)
#: Vectors up to this length take the construction fast paths (checks on Python floats).
_SHORT = 64
_all = np.logical_and.reduce
_INF, _NINF = float("inf"), float("-inf")


def _value_key(*values: object) -> tuple[object, ...]:
    """A hashable key of arrays (shape and bytes) and scalars, for equality by value."""
    return tuple((v.shape, v.tobytes()) if isinstance(v, np.ndarray) else v for v in values)


@dataclass(frozen=True, init=False, eq=False)
class Limits:
    """Per-coil current bounds and an optional ohmic-dissipation limit.

    Parameters
    ----------
    lower, upper
        Current bounds [A], scalars or arrays of one entry per coil. ``-inf`` / ``+inf``
        (or ``None``) mean "no bound". NaN or ``lower > upper`` raise
        :class:`~allocator.ProblemError`.
    resistance
        Coil resistances :math:`R_k` [Ω], needed with ``max_power``.
    max_power
        Bound :math:`P_{max}` [W] on :math:`\\sum_k R_k i_k^2` (a second-order cone;
        only cone-capable backends accept it): a finite real number >= 0.

    Raises
    ------
    ProblemError
        Naming the field: bounds that are not real numbers (strings, booleans, complex
        numbers, ``None`` entries), NaN, an empty or 2-D array, ``lower > upper``, a
        lower bound of ``+inf`` or an upper bound of ``-inf``; a resistance that is not
        finite and > 0, or whose length differs from the bounds'; a ``max_power`` that
        is not a real scalar (``"3"``, ``True``, ``[3.0]`` are refused: see
        :mod:`allocator._scalars`), negative or not finite, or given without
        ``resistance``.

    Notes
    -----
    Immutable (read-only arrays), equal and hashable by value, so that a box can key a
    cache of :class:`allocator.Plan` objects.
    """

    lower: FloatArray | None
    upper: FloatArray | None
    resistance: FloatArray | None
    max_power: float | None

    def __init__(
        self,
        lower: object = None,
        upper: object = None,
        resistance: object = None,
        max_power: float | None = None,
    ) -> None:
        box = _common_box(lower, upper) if resistance is None and max_power is None else None
        if box is not None:
            self.__dict__.update(lower=box[0], upper=box[1], resistance=None, max_power=None)
            return
        lo = None if lower is None else as_float_array(lower, "limits.lower", allow_inf=True)
        hi = None if upper is None else as_float_array(upper, "limits.upper", allow_inf=True)
        for name, arr in (("lower", lo), ("upper", hi)):
            if arr is not None and (arr.ndim > 1 or arr.size == 0):
                raise ProblemError(
                    f"limits.{name}: expected a scalar or a 1-D array of one entry per coil, got shape "
                    f"{arr.shape}"
                )
        if not (
            lo is not None
            and hi is not None
            and lo.ndim == 1
            and lo.shape == hi.shape
            and lo.shape[0] <= 64
            and all(
                a <= b and a < _INF and b > _NINF
                for a, b in zip(lo.tolist(), hi.tolist(), strict=True)
            )
        ):  # not the common box (checked on Python floats): the detailed checks
            _check_box(lo, hi)
        res = None
        if resistance is not None:
            res = _check_resistance(resistance, lo, hi)
        pmax = None
        if max_power is not None:
            pmax = as_real(max_power, "limits.max_power")
            if not (math.isfinite(pmax) and pmax >= 0):
                raise ProblemError(f"limits.max_power: must be finite and >= 0, got {max_power!r}")
            if res is None:
                raise ProblemError("limits.max_power: needs limits.resistance (ohm per coil)")
        for arr in (lo, hi, res):
            if arr is not None:
                arr.setflags(write=False)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        object.__setattr__(self, "resistance", res)
        object.__setattr__(self, "max_power", pmax)

    def _key(self) -> tuple[object, ...]:
        return _value_key(self.lower, self.upper, self.resistance, self.max_power)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Limits):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def box(self, n: int) -> tuple[FloatArray, FloatArray]:
        """Lower and upper bounds broadcast to ``n`` coils (±inf where unbounded).

        Parameters
        ----------
        n : int
            Number of coils.

        Returns
        -------
        lower, upper : ndarray, shape (n,)
            The bounds [A]; a scalar bound is broadcast.

        Raises
        ------
        ProblemError
            A bound with one axis whose length is not ``n``.
        """
        lo = np.full(n, -np.inf) if self.lower is None else _sized(self.lower, n, "limits.lower")
        hi = np.full(n, np.inf) if self.upper is None else _sized(self.upper, n, "limits.upper")
        return lo, hi


def _common_box(lower: object, upper: object) -> tuple[FloatArray, FloatArray] | None:
    """The common box of :class:`Limits` (two float64 vectors of one short length, each
    ``lower <= upper``, no lower +inf, no upper -inf), read-only copies checked in one
    pass on Python floats (NaN fails ``a <= b``); ``None`` sends anything else to the
    detailed checks, which name the fault."""
    if type(lower) is not _NDARRAY or type(upper) is not _NDARRAY:
        return None
    if NATIVE is not None:  # the same checks in C
        return NATIVE.box_arrays(lower, upper)
    lo: FloatArray = lower.copy()
    hi: FloatArray = upper.copy()
    if not (
        lo.dtype is _F64
        and hi.dtype is _F64
        and lo.ndim == 1
        and lo.shape == hi.shape
        and 0 < lo.shape[0] <= _SHORT
    ):
        return None
    for a, b in zip(lo.tolist(), hi.tolist(), strict=True):
        if not (a <= b and a < _INF and b > _NINF):
            return None
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi


_ONES: dict[int, FloatArray] = {}
_UNBOUNDED: dict[int, tuple[FloatArray, FloatArray]] = {}


def _unbounded(n: int) -> tuple[FloatArray, FloatArray]:
    """Read-only (-inf, +inf) bounds of n coils, shared: views of read-only arrays, so
    that not even ``setflags(write=True)`` can make them writable."""
    box = _UNBOUNDED.get(n)
    if box is None:
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        lo.setflags(write=False)
        hi.setflags(write=False)
        box = _UNBOUNDED[n] = (lo[:], hi[:])
    return box


def _ones(m: int) -> FloatArray:
    """A read-only vector of m ones (shared: it cannot be changed)."""
    s = _ONES.get(m)
    if s is None:
        s = _ONES[m] = np.ones(m)
        s.setflags(write=False)
    return s


#: Least ratio min(s)/max(s) of the priority weights: in priority mode only the ratios
#: of the weights matter (the backends divide by max(s)), and below this one the square
#: of the smallest, which weighs the wrench error, underflows (1e-150² = 1e-300).
PRIORITY_RATIO_MIN = 1e-150


def priority_fault(s: FloatArray, m: int) -> str | None:
    """Why ``s`` cannot be priority weights for m wrench components, or ``None``.

    Shape (m,), every entry finite and > 0, and min/max >= :data:`PRIORITY_RATIO_MIN`
    (checked on Python floats: NaN fails every comparison).

    Parameters
    ----------
    s : ndarray
        Candidate priority weights.
    m : int
        Number of wrench components.

    Returns
    -------
    str or None
        The reason, naming the entry, or ``None`` when ``s`` is valid.
    """
    if s.shape != (m,):
        return f"expected shape ({m},), got {s.shape}"
    vals = s.tolist()
    if not vals:
        return None
    for k, v in enumerate(vals):
        if not 0.0 < v < _INF:  # NaN fails too
            return f"every entry must be finite and > 0, got {v} at index {k}"
    lo, hi = min(vals), max(vals)
    if lo >= PRIORITY_RATIO_MIN * hi:
        return None
    return (
        f"the smallest entry {lo:.3g} is below {PRIORITY_RATIO_MIN:g} x the largest "
        f"{hi:.3g}: its square, which weighs the wrench error, underflows"
    )


def check_priority(priority_weights: object, m: int) -> FloatArray:
    """:math:`s` (m,), every entry finite and > 0, read-only (``None``: shared ones).

    Raises :class:`ProblemError` naming ``priority_weights`` for a wrong shape, a NaN,
    an infinite, zero or negative entry, or a ratio min/max below
    :data:`PRIORITY_RATIO_MIN` (see :func:`priority_fault`).

    Parameters
    ----------
    priority_weights : array_like or None
        The priority weights :math:`s` of stage 1, :math:`\\min \\lVert S(\\Gamma i - w)\\rVert`
        with :math:`S = \\mathrm{diag}(s)`.
    m : int
        Number of wrench components.

    Returns
    -------
    ndarray, shape (m,)
        :math:`s`, read-only.

    Raises
    ------
    ProblemError
        See above.
    """
    if priority_weights is None:
        return _ones(m)
    s = as_float_array(priority_weights, "priority_weights", shape=(m,))
    fault = priority_fault(s, m)
    if fault is not None:
        raise ProblemError(f"priority_weights: {fault}")
    s.setflags(write=False)
    return s


def _check_resistance(value: object, lo: FloatArray | None, hi: FloatArray | None) -> FloatArray:
    """:math:`R` of :class:`Limits`: a scalar or one entry per coil (as many as the bounds
    have), each finite and > 0."""
    res = as_float_array(value, "limits.resistance")
    if res.ndim > 1 or res.size == 0:
        raise ProblemError(
            f"limits.resistance: expected a scalar or a 1-D array of one entry per coil, got shape {res.shape}"
        )
    if not min(res.ravel().tolist()) > 0.0:
        k = int(np.argmax(~(res.ravel() > 0.0)))
        raise ProblemError(f"limits.resistance: must be > 0, got {res.ravel()[k]} for coil {k}")
    if res.ndim == 1:
        for name, arr in (("lower", lo), ("upper", hi)):
            if arr is not None and arr.ndim == 1 and arr.shape != res.shape:
                raise ProblemError(
                    f"limits.resistance: {res.shape[0]} entries, but limits.{name} has "
                    f"{arr.shape[0]} (one per coil each)"
                )
    return res


def _check_box(lo: FloatArray | None, hi: FloatArray | None) -> None:
    """The bound checks of :class:`Limits`, naming the first offending coil."""
    if lo is not None and not _max_reduce(lo, initial=-np.inf) < np.inf:
        raise ProblemError("limits.lower: +inf admits no current")
    if hi is not None and not _min_reduce(hi, initial=np.inf) > -np.inf:
        raise ProblemError("limits.upper: -inf admits no current")
    if lo is not None and hi is not None:
        if lo.shape == hi.shape:
            crossed = not _all(lo <= hi)
        else:
            try:
                shape = np.broadcast_shapes(lo.shape, hi.shape)
            except ValueError as exc:
                raise ProblemError(
                    f"limits: lower shape {lo.shape} and upper shape {hi.shape} differ"
                ) from exc
            crossed = not _all(np.broadcast_to(lo <= hi, shape))
        if crossed:
            bad = np.broadcast_to(lo > hi, np.broadcast_shapes(lo.shape, hi.shape))
            k = int(np.argmax(bad.ravel()))
            lk = float(np.broadcast_to(lo, bad.shape).ravel()[k])
            hk = float(np.broadcast_to(hi, bad.shape).ravel()[k])
            raise ProblemError(f"limits: lower {lk} > upper {hk} for coil {k}")


def _sized(arr: FloatArray, n: int, name: str) -> FloatArray:
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ProblemError(f"{name}: expected {n} entries (one per coil), got shape {arr.shape}")
    return arr


@dataclass(frozen=True, init=False)
class AllocationProblem:
    """A weighted minimum-norm allocation problem, validated at construction.

    .. math::

        \\min_i \\; i^\\top D^{-1} i \\quad \\text{s.t.} \\quad \\Gamma i = w

    plus optional :class:`Limits`. When limits make :math:`\\Gamma i = w` unreachable,
    constrained backends minimise :math:`\\lVert S(\\Gamma i - w)\\rVert` first.

    Parameters
    ----------
    effectiveness
        :math:`\\Gamma`, shape (m, n): wrench per ampere of each coil (N/A, N·m/A).
    wrench
        Demanded wrench :math:`w`, shape (m,).
    weights
        :math:`d`, shape (n,), each in [0, 1]; ``None`` means all ones. :math:`d_k = 0`
        forces :math:`i_k = 0`.
    limits
        Optional :class:`Limits` for the n coils.
    priority_weights
        :math:`s > 0`, shape (m,), finite: :math:`S = \\mathrm{diag}(s)` weighs the
        wrench error when the demand cannot be met. ``None`` means :math:`S = I`. In
        priority mode only the ratios matter (:math:`S` and :math:`cS` give the same
        answer); the smallest must be at least :data:`PRIORITY_RATIO_MIN` times the
        largest.
    """

    effectiveness: FloatArray
    wrench: FloatArray
    weights: FloatArray
    limits: Limits | None
    priority_weights: FloatArray
    lower: FloatArray = field(repr=False)
    upper: FloatArray = field(repr=False)

    def __init__(
        self,
        effectiveness: object,
        wrench: object,
        weights: object = None,
        limits: Limits | None = None,
        priority_weights: object = None,
    ) -> None:
        if (
            type(effectiveness) is _NDARRAY
            and type(wrench) is _NDARRAY
            and type(weights) is _NDARRAY
            and priority_weights is None
            and (limits is None or type(limits) is Limits)
            and self._fast(effectiveness, wrench, weights, limits)
        ):
            return
        gam = as_float_array(effectiveness, "effectiveness", shape=(None, None))
        m, n = gam.shape
        if m == 0 or n == 0:
            raise ProblemError(f"effectiveness: needs at least one row and column, got {gam.shape}")
        w = as_float_array(wrench, "wrench", shape=(m,))
        if weights is None:
            d = np.ones(n)
        else:
            d = as_float_array(weights, "weights", shape=(n,))
            check_weights(d)
        s = check_priority(priority_weights, m)
        if limits is not None and not isinstance(limits, Limits):
            raise ProblemError(f"limits: expected allocator.Limits, got {type(limits).__name__}")
        if limits is None:
            lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        else:
            lo, hi = limits.box(n)
            if limits.max_power is not None or not min(d.tolist()) > 0.0:
                _check_feasible(limits, lo, hi, d, n)
        for arr in (gam, w, d, lo, hi):
            arr.setflags(write=False)
        object.__setattr__(self, "effectiveness", gam)
        object.__setattr__(self, "wrench", w)
        object.__setattr__(self, "weights", d)
        object.__setattr__(self, "limits", limits)
        object.__setattr__(self, "priority_weights", s)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    def _fast(self, gam: FloatArray, w: FloatArray, d: FloatArray, limits: Limits | None) -> bool:
        """The common problem (float64 arrays of fitting shapes, short vectors, every
        weight in (0, 1], a box of one entry per coil), with every check of the general
        path fused into one pass per array on Python floats; ``False`` (nothing set)
        sends anything else to the general path, which names the fault."""
        if not (
            gam.dtype is _F64
            and w.dtype is _F64
            and d.dtype is _F64
            and gam.ndim == 2
            and w.ndim == 1
            and d.ndim == 1
        ):
            return False
        m, n = gam.shape
        if not (0 < m <= _SHORT and 0 < n <= _SHORT and w.shape[0] == m and d.shape[0] == n):
            return False
        if NATIVE is not None:
            # the same checks in C, entry by entry: read-only copies, or None
            arrays = NATIVE.problem_arrays(gam, w, d)
            if arrays is None:
                return False
            gam, w, d = arrays
        else:
            gam, w, d = gam.copy(), w.copy(), d.copy()
            vals = d.tolist()
            # finite Γ, w and d: a sum is NaN or ±inf when an entry is (an overflowing
            # sum of finite entries only sends the problem to the general path); 0 < d <= 1
            total = sum(gam.ravel().tolist()) + sum(w.tolist()) + sum(vals)
            if not (total - total == 0.0 and min(vals) > 0.0 and max(vals) <= 1.0):
                return False
            gam.setflags(write=False)
            w.setflags(write=False)
            d.setflags(write=False)
        if limits is None:
            lo, hi = _unbounded(n)
        else:
            lo_l, hi_l = limits.lower, limits.upper
            if (
                lo_l is None
                or hi_l is None
                or lo_l.shape != (n,)
                or hi_l.shape != (n,)
                or limits.max_power is not None
            ):
                return False  # (a scalar box, or a power cone needs _check_feasible)
            lo, hi = lo_l, hi_l
        self.__dict__.update(
            effectiveness=gam,
            wrench=w,
            weights=d,
            limits=limits,
            priority_weights=_ones(m),
            lower=lo,
            upper=hi,
        )
        return True

    @property
    def shape(self) -> tuple[int, int]:
        """(m, n): wrench components and coils."""
        m, n = self.effectiveness.shape
        return int(m), int(n)


def _check_feasible(limits: Limits, lo: FloatArray, hi: FloatArray, d: FloatArray, n: int) -> None:
    forced = d == 0.0
    bad = forced & ((lo > 0.0) | (hi < 0.0))
    if bad.any():
        k = int(np.argmax(bad))
        raise ProblemError(
            f"limits: coil {k} has weight 0 (current forced to 0) but bounds "
            f"[{lo[k]}, {hi[k]}] exclude 0"
        )
    if limits.max_power is not None:
        r = _sized(np.asarray(limits.resistance), n, "limits.resistance")
        closest = np.clip(0.0, lo, hi)
        p_min = float(np.sum(r * closest**2))
        if p_min > limits.max_power:
            raise ProblemError(
                f"limits: no feasible point; the current bounds need at least {p_min:.6g} W "
                f"but max_power is {limits.max_power:.6g} W"
            )
