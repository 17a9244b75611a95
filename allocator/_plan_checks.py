"""Checks of :class:`allocator.Plan`: structure once at construction, values per sample."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .arrays import FloatArray, as_float_array
from .errors import ProblemError

__all__ = [
    "check_active",
    "check_correction",
    "check_gamma",
    "check_model",
    "check_schedule",
    "float_list",
    "float_pose",
    "pose_error",
    "samples",
    "vector",
]

_NDARRAY, _F64 = np.ndarray, np.dtype(np.float64)
_INF = float("inf")
_isfinite = math.isfinite


def _count(value: object, field: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ProblemError(f"{field}: expected an integer >= {low}, got {value!r}")
    return int(value)


def check_model(model: Any) -> tuple[int, int, int]:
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


def check_schedule(schedule: Any, n_coils: int) -> int:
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
    return a


def check_correction(correction: object, n: int) -> tuple[FloatArray, FloatArray] | None:
    """``(gain, offset)``, each (n,) finite, gain > 0; or ``None``."""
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
    if not (gain > 0).all():
        k = int(np.argmax(~(gain > 0)))
        raise ProblemError(f"correction.gain: must be > 0, got {gain[k]} for coil {k}")
    gain.setflags(write=False)
    offset.setflags(write=False)
    return gain, offset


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


def check_active(coils: Any, d: Any, k: int, a: int, n: int) -> tuple[Any, Any]:
    """The schedule's answer, checked: coils (k, a) integers in 0..n-1, weights (k, a)
    finite in [0, 1]; a ProblemError naming ``schedule.active`` otherwise."""
    c = np.asarray(coils)
    w = np.asarray(d)
    if c.shape != (k, a) or w.shape != (k, a):
        raise ProblemError(
            f"schedule.active: returned coils {c.shape} and weights {w.shape}, expected "
            f"({k}, {a}) each"
        )
    if c.dtype.kind not in "iu" or (k and not (c.min() >= 0 and c.max() < n)):
        raise ProblemError(
            f"schedule.active: coil indices must be integers in 0..{n - 1}, got {c.dtype} "
            f"from {c.min()} to {c.max()}"
        )
    if w.dtype.kind != "f" or not (w.min() >= 0.0 and w.max() <= 1.0):
        raise ProblemError(
            f"schedule.active: weights must be floats in [0, 1], got {w.min()}..{w.max()}"
        )
    return c, w


def check_gamma(gam: Any, shape: tuple[int, int, int]) -> FloatArray:
    """The model's Γ, checked: float64 of ``shape`` (k, m, a) and finite."""
    g = np.asarray(gam, dtype=np.float64)
    if g.shape != shape:
        raise ProblemError(
            f"model.effectiveness: returned shape {g.shape}, expected (k, m, a) = {shape}"
        )
    if not np.isfinite(g).all():
        j = int(np.argmax(~np.isfinite(g).reshape(shape[0], -1).all(axis=1)))
        raise ProblemError(f"model.effectiveness: non-finite Γ at pose {j}")
    return g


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
