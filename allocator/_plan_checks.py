"""Checks of :class:`allocator.Plan`: structure once at construction, values per sample."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from ._scalars import show
from .arrays import FloatArray, as_float_array
from .errors import ProblemError

if TYPE_CHECKING:
    from .commutation import CoilSchedule, EffectivenessModel

__all__ = [
    "GAIN_FLOOR",
    "MAX_SIZE",
    "check_active",
    "check_active_one",
    "check_commands",
    "check_contains",
    "check_correction",
    "check_flag",
    "check_gamma",
    "check_model",
    "check_overflow",
    "check_schedule",
    "check_stroke",
    "float_list",
    "float_pose",
    "gamma_columns",
    "pose_error",
    "samples",
    "vector",
]

_NDARRAY, _F64 = np.ndarray, np.dtype(np.float64)
_INF = float("inf")
_isfinite = math.isfinite


#: Largest coil count, wrench size or pose size a plan takes: far beyond any actuator
#: (the planar one has 84 coils), and small enough that the per-coil arrays a plan
#: allocates at construction fit in memory (a model that claims 10¹² coils is refused,
#: not met with a MemoryError).
MAX_SIZE = 100_000


def _count(value: object, field: str, low: int) -> int:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | np.integer)
        or not low <= value <= MAX_SIZE
    ):
        raise ProblemError(f"{field}: expected an integer in {low}..{MAX_SIZE}, got {value!r}")
    return int(value)


def check_model(model: EffectivenessModel) -> tuple[int, int, int]:
    """``(n_coils, n_dof, pose_size)`` of an effectiveness model, or a ProblemError."""
    for name in ("n_coils", "n_dof", "pose_size", "effectiveness"):
        if not hasattr(model, name):
            raise ProblemError(
                f"model: {type(model).__name__} has no {name!r}; an effectiveness model has "
                "n_coils, n_dof, pose_size and effectiveness(poses, coils)"
            )
    if not callable(model.effectiveness):
        raise ProblemError("model.effectiveness: must be callable (poses, coils) -> Γ")
    return (
        _count(model.n_coils, "model.n_coils", 1),
        _count(model.n_dof, "model.n_dof", 1),
        _count(model.pose_size, "model.pose_size", 1),
    )


def check_schedule(schedule: CoilSchedule, n_coils: int) -> int:
    """``n_active`` of a coil schedule over ``n_coils`` coils, or a ProblemError."""
    for name in ("n_active", "stroke", "contains", "active"):
        if not hasattr(schedule, name):
            raise ProblemError(
                f"schedule: {type(schedule).__name__} has no {name!r}; a coil schedule has "
                "n_active, stroke, contains(poses) and active(poses)"
            )
    a = _count(schedule.n_active, "schedule.n_active", 1)
    if a > n_coils:
        raise ProblemError(f"schedule.n_active: {a} exceeds the model's {n_coils} coils")
    check_stroke(schedule.stroke)
    return a


def check_stroke(stroke: object) -> None:
    """A schedule's stroke: ``(lo, hi)`` or one such pair per coordinate, of real numbers
    (±inf = unbounded) with lo <= hi; a ProblemError naming ``schedule.stroke`` otherwise."""
    bad = ProblemError(
        f"schedule.stroke: expected (lo, hi) or pairs (lo, hi) of real numbers with "
        f"lo <= hi, got {show(stroke)}"
    )
    if isinstance(stroke, str | bytes):
        raise bad
    try:
        s = np.asarray(stroke)
    except (TypeError, ValueError):  # ragged nesting
        raise bad from None
    if s.dtype.kind not in "iuf" or s.size == 0 or s.ndim not in (1, 2) or s.shape[-1] != 2:
        raise bad
    s = s.astype(np.float64).reshape(-1, 2)
    if not (s[:, 0] <= s[:, 1]).all():  # NaN fails too
        raise bad


#: Smallest amplifier gain of a correction (actual current per unit of command). A
#: calibrated gain is near 1 (the maglev amplifiers' errors are a few per cent); one below
#: 1e-6 is a unit error, and its commands (i - offset) / gain overflow to ±inf long before
#: the gain itself underflows (a gain of 1e-320 is a subnormal number).
GAIN_FLOOR = 1e-6


def check_correction(correction: object, n: int) -> tuple[FloatArray, FloatArray] | None:
    """``(gain, offset)``, each (n,) finite, gain >= :data:`GAIN_FLOOR`; or ``None``."""
    if correction is None:
        return None
    if not isinstance(correction, tuple | list) or len(correction) != 2:
        raise ProblemError(
            f"correction: expected (gain, offset), one entry per coil each, got {correction!r}"
        )
    gain = as_float_array(correction[0], "correction.gain")
    offset = as_float_array(correction[1], "correction.offset")
    gain = np.broadcast_to(gain, (n,)).copy() if gain.ndim == 0 else gain
    offset = np.broadcast_to(offset, (n,)).copy() if offset.ndim == 0 else offset
    for name, arr in (("gain", gain), ("offset", offset)):
        if arr.shape != (n,):
            raise ProblemError(f"correction.{name}: expected {n} entries, got shape {arr.shape}")
    if not (gain >= GAIN_FLOOR).all():
        k = int(np.argmax(~(gain >= GAIN_FLOOR)))
        raise ProblemError(
            f"correction.gain: must be >= {GAIN_FLOOR:g} (actual current per unit of "
            f"command), got {float(gain[k])!r} for coil {k}"
        )
    gain.setflags(write=False)
    offset.setflags(write=False)
    return gain, offset


def check_commands(cmd: FloatArray, cur: FloatArray) -> FloatArray:
    """The commands ``(i - offset) / gain``, or a ProblemError where finite currents
    give a command that is not finite (a current beyond what the gain can command)."""
    total = float(cmd.sum())
    if total - total == 0.0:
        return cmd
    bad = ~np.isfinite(cmd) & np.isfinite(cur)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ProblemError(
            f"correction: the command of coil {idx[-1]} is {cmd[idx]} for the current "
            f"{cur[idx]!r} A: (i - offset) / gain overflows"
        )
    return cmd


def check_overflow(cur: FloatArray, err: FloatArray, w: FloatArray) -> None:
    """A ProblemError naming the first sample whose eq. 16 currents (k, n) or wrench
    error (k, m) are not finite for the finite demand ``w`` (k, m): a demand beyond any
    representable current (or wrench), which :meth:`Plan.step` refuses alike. Called
    only where a sample missed its demand (off the hot path)."""
    bad = ~(np.isfinite(cur).all(axis=1) & np.isfinite(err).all(axis=1))
    if bad.any():
        j = int(np.argmax(bad))
        what = "currents" if not np.isfinite(cur[j]).all() else "wrench Γ i"
        raise ProblemError(
            f"wrenches[{j}]: eq. 16's {what} overflow float64 (wrench {w[j].tolist()}): "
            "the demand is beyond any representable current"
        )


def vector(value: object, field: str, size: int) -> FloatArray:
    """A finite float64 vector of ``size`` entries, a private copy.

    A fitting float64 array takes one type test and one finiteness sum; anything else
    goes through :func:`~allocator.arrays.as_float_array` (complex, text, NaN, shape).
    """
    tp = type(value)
    if tp is _NDARRAY:
        arr: FloatArray = value  # type: ignore[assignment]
        if arr.dtype is _F64 and arr.shape == (size,) and arr.dot(arr) < _INF:
            return arr.copy()  # a result's lazy problem refers to it
    elif (tp is tuple or tp is list) and len(value) == size:  # type: ignore[arg-type]
        if all(type(v) is float for v in value):  # type: ignore[attr-defined]
            arr = np.array(value)
            if arr.dot(arr) < _INF:
                return arr
    return as_float_array(value, field, shape=(size,))


def samples(value: object, field: str, k: int | None, size: int) -> FloatArray:
    """A finite float64 array (k, size) (``k`` ``None``: any k >= 1)."""
    arr = as_float_array(value, field, shape=(k, size))
    if arr.shape[0] == 0:
        raise ProblemError(f"{field}: needs at least one sample, got shape {arr.shape}")
    return arr


def pose_error(poses: FloatArray, j: int, stroke: object) -> str:
    """The message of an uncovered pose ``j``."""
    where = "pose" if poses.shape[0] == 1 else f"poses[{j}]"
    what = "is not finite, so" if not np.isfinite(poses[j]).all() else "is"
    return f"{where}: {poses[j].tolist()} {what} outside the schedule's stroke {stroke}"


def check_contains(inside: Any, k: int, member: str = "schedule.contains") -> Any:
    """The schedule's coverage, checked: a boolean array (k,)."""
    c = np.asarray(inside) if not isinstance(inside, np.ndarray) else inside
    if c.shape != (k,) or c.dtype != np.bool_:
        raise ProblemError(
            f"{member}: expected a boolean array of shape ({k},), got {c.dtype} of shape {c.shape}"
        )
    return c


def check_flag(value: Any, member: str) -> bool:
    """A bool (Python or numpy) answered by a foreign member, or a ProblemError."""
    if value is True or value is False or isinstance(value, np.bool_):
        return bool(value)
    raise ProblemError(f"{member}: expected True or False, got {show(value)}")


def check_active(answer: Any, k: int, a: int, n: int) -> tuple[Any, Any]:
    """The schedule's answer ``(coils, weights)``, checked: coils (k, a) distinct integers
    in 0..n-1 per pose, weights (k, a) finite in [0, 1]; a ProblemError naming
    ``schedule.active`` otherwise.

    Distinct coils in increasing order (every raised-cosine window) take one difference
    and one comparison; any other order is sorted first.
    """
    if not isinstance(answer, tuple | list) or len(answer) != 2:
        raise ProblemError(
            f"schedule.active: expected (coils, weights), two arrays ({k}, {a}), got {show(answer)}"
        )
    coils, d = answer
    if k == 1 and type(coils) is _NDARRAY and type(d) is _NDARRAY and _one_ok(coils, d, a, n):
        return coils, d
    c = np.asarray(coils)
    w = np.asarray(d)
    if c.shape != (k, a) or w.shape != (k, a):
        raise ProblemError(
            f"schedule.active: returned coils {c.shape} and weights {w.shape}, expected "
            f"({k}, {a}) each"
        )
    if c.dtype.kind not in "iu":
        raise ProblemError(
            f"schedule.active: coil indices must be integers in 0..{n - 1}, got dtype {c.dtype}"
        )
    if k and not (c.min() >= 0 and c.max() < n):
        j = int(np.argmax(((c < 0) | (c >= n)).any(axis=1)))
        raise ProblemError(
            f"schedule.active: coil indices must be integers in 0..{n - 1}, got "
            f"{c[j].tolist()} at pose {j}"
        )
    if a > 1 and k:
        step = c[:, 1:] - c[:, :-1]
        if not (step > 0).all():
            s = np.sort(c, axis=1)
            same = (s[:, 1:] == s[:, :-1]).any(axis=1)
            if same.any():
                j = int(np.argmax(same))
                raise ProblemError(
                    f"schedule.active: coil indices must be distinct, got {c[j].tolist()} at "
                    f"pose {j}"
                )
    if w.dtype.kind != "f" or (k and not (w.min() >= 0.0 and w.max() <= 1.0)):
        what = f"{w.dtype}" if w.dtype.kind != "f" else f"{w.min()}..{w.max()}"
        raise ProblemError(f"schedule.active: weights must be floats in [0, 1], got {what}")
    return c, w


def _one_ok(c: Any, w: Any, a: int, n: int) -> bool:
    """:func:`check_active`'s checks of one pose's arrays (1, a), on Python values:
    integer coils in 0..n-1, distinct, float weights in [0, 1] (NaN fails the sum)."""
    if not (
        c.shape == (1, a) and w.shape == (1, a) and c.dtype.kind in "iu" and w.dtype.kind == "f"
    ):
        return False
    cl = c[0].tolist()
    wl = w[0].tolist()
    tot = sum(wl)
    return (
        min(cl) >= 0
        and max(cl) < n
        and len(set(cl)) == a
        and tot == tot
        and min(wl) >= 0.0
        and max(wl) <= 1.0
    )


def check_active_one(coils: Any, d: Any, a: int, n: int) -> tuple[tuple[int, ...], list[float]]:
    """One pose's ``schedule.active_at`` answer, checked: ``a`` distinct integer coils in
    0..n-1 (a tuple) and ``a`` finite weights in [0, 1] (a list of floats)."""
    member = "schedule.active_at"
    try:
        c_t = tuple(coils)
        d_l = list(d)
    except TypeError:
        raise ProblemError(
            f"{member}: expected (coils, weights), two sequences of {a}, got {show((coils, d))}"
        ) from None
    if len(c_t) != a or len(d_l) != a:
        raise ProblemError(
            f"{member}: returned {len(c_t)} coils and {len(d_l)} weights, expected {a} each"
        )
    for v in c_t:
        if isinstance(v, bool | np.bool_) or not isinstance(v, int | np.integer):
            raise ProblemError(f"{member}: coil indices must be integers, got {show(coils)}")
    idx = tuple(int(v) for v in c_t)
    if not all(0 <= v < n for v in idx):
        raise ProblemError(f"{member}: coil indices must be in 0..{n - 1}, got {list(idx)}")
    if len(set(idx)) != a:
        raise ProblemError(f"{member}: coil indices must be distinct, got {list(idx)}")
    for v in d_l:
        if isinstance(v, bool | np.bool_) or not isinstance(
            v, float | int | np.floating | np.integer
        ):
            raise ProblemError(f"{member}: weights must be real numbers, got {show(d)}")
    w = [float(v) for v in d_l]
    if not all(0.0 <= v <= 1.0 for v in w):
        raise ProblemError(f"{member}: weights must be finite and in [0, 1], got {w}")
    return idx, w


def check_gamma(
    gam: Any, shape: tuple[int, int, int], member: str = "model.effectiveness"
) -> FloatArray:
    """The model's Γ, checked: real numbers of ``shape`` (k, m, a), finite; float64."""
    g = gam if isinstance(gam, np.ndarray) else _as_array(gam, member)
    if g.dtype.kind not in "fiu":
        raise ProblemError(f"{member}: expected real numbers, got dtype {g.dtype}")
    if g.shape != shape:
        raise ProblemError(f"{member}: returned shape {g.shape}, expected (k, m, a) = {shape}")
    if g.dtype != np.float64:
        g = g.astype(np.float64)
    if shape[0] == 1:  # one pose: a dot product, exact checks only where it overflows
        flat = g.reshape(-1)
        if flat.dot(flat) < _INF:
            return g
    if not np.isfinite(g).all():
        j = int(np.argmax(~np.isfinite(g).reshape(shape[0], -1).all(axis=1)))
        raise ProblemError(f"{member}: non-finite Γ at pose {j}")
    return g


def _as_array(value: Any, member: str) -> Any:
    try:
        return np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged: numpy's own message is the reason
        raise ProblemError(f"{member}: not an array of numbers ({exc})") from None


def gamma_columns(cols: Any, a: int, m: int) -> FloatArray:
    """``model.effectiveness_at``'s ``a`` columns of ``m`` numbers, checked: Γ (m, a)."""
    member = "model.effectiveness_at"
    g = _as_array(cols, member)
    if g.shape != (a, m):
        raise ProblemError(
            f"{member}: returned shape {g.shape}, expected one column of {m} per coil: ({a}, {m})"
        )
    return check_gamma(g.T[None], (1, m, a), member)[0]


def float_list(value: object, m: int) -> list[float] | None:
    """``value`` as a list of ``m`` finite floats when it is a float64 array (m,) or a
    tuple/list of Python floats, else ``None`` (then the full check runs)."""
    tp = type(value)
    if tp is np.ndarray:
        arr: Any = value
        if arr.dtype != np.float64 or arr.shape != (m,):
            return None
        vals: list[float] = arr.tolist()
    elif (tp is tuple or tp is list) and len(value) == m:  # type: ignore[arg-type]
        vals = list(value)  # type: ignore[call-overload]
        for v in vals:
            if type(v) is not float:
                return None
    else:
        return None
    total = sum(vals)  # NaN or ±inf when an entry is; an overflow sends it to the loop
    if total - total == 0.0:
        return vals
    for v in vals:
        if not _isfinite(v):
            return None
    return vals


def float_pose(pose: object, p: int) -> tuple[float, ...] | None:
    """``pose`` as a tuple of ``p`` finite floats (see :func:`float_list`), or ``None``."""
    if type(pose) is tuple and len(pose) == p:
        for v in pose:
            if type(v) is not float or not _isfinite(v):
                return None
        return pose
    vals = float_list(pose, p)
    return None if vals is None else tuple(vals)
