"""Array checks shared by the allocator and the plants that build problems for it.

Every check raises :class:`~allocator.ProblemError` naming the offending field and
value: complex or text input, NaN, an infinite value where none is allowed, a wrong
shape, weights outside [0, 1]. Plants and user code use these instead of private
helpers, so that one message format covers the whole library.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ProblemError

FloatArray = NDArray[np.float64]
_NDARRAY, _F64 = np.ndarray, np.dtype(np.float64)
_min_reduce, _max_reduce = np.minimum.reduce, np.maximum.reduce
_add_reduce = np.add.reduce
_INF, _NINF = float("inf"), float("-inf")
_BOOL_TYPES = (bool, np.bool_)
_COMPLEX_TYPES = (complex, np.complexfloating)
_TEXT_TYPES = (str, bytes)
#: Vectors up to this length are checked on Python floats.
_SHORT = 64
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

__all__ = [
    "BoolArray",
    "FloatArray",
    "IntArray",
    "as_float_array",
    "as_sample_vector",
    "check_weights",
]


def as_float_array(
    value: object,
    field: str,
    *,
    shape: tuple[int | None, ...] | None = None,
    allow_inf: bool = False,
) -> FloatArray:
    """Convert ``value`` to a float64 array and check its shape and finiteness.

    ``shape`` entries of ``None`` accept any length on that axis. The returned array is
    a private copy, so later changes to the caller's array do not alter a problem.

    Parameters
    ----------
    value : array_like
        Real numbers (Python or numpy); complex values, text, booleans, ``None`` and
        objects are refused.
    field : str
        The name the error message gives the value.
    shape : tuple of (int or None), optional
        The required shape (``None``: any).
    allow_inf : bool, optional
        Accept ±inf (NaN never).

    Returns
    -------
    ndarray of float64
        A private copy.

    Raises
    ------
    ProblemError
        Naming ``field`` and the offending value or shape.
    """
    if type(value) is _NDARRAY and value.dtype is _F64:
        arr = value.copy()
    else:
        arr = _convert(value, field)
    if shape is not None:
        got_shape = arr.shape
        fits = len(got_shape) == len(shape)
        if fits:
            for got, want in zip(got_shape, shape, strict=True):
                if want is not None and got != want:
                    fits = False
                    break
        if not fits:
            parts = ["any" if s is None else str(s) for s in shape]
            want_txt = "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"
            raise ProblemError(f"{field}: expected shape {want_txt}, got {arr.shape}")
    # the common case in one test: a sum is NaN or ±inf when an entry is (on Python
    # floats for small arrays, where a numpy reduction costs more than the additions);
    # an overflowing sum of finite entries only sends the array to the exact checks
    total = sum(arr.ravel().tolist()) if arr.size <= _SHORT else float(_add_reduce(arr, None))
    if (total == total) if allow_inf else (total - total == 0.0):
        return arr
    if np.isnan(arr).any():
        idx = tuple(int(i) for i in np.argwhere(np.isnan(arr))[0])
        raise ProblemError(f"{field}: NaN at index {idx}")
    if not allow_inf and np.isinf(arr).any():
        idx = tuple(int(i) for i in np.argwhere(np.isinf(arr))[0])
        raise ProblemError(f"{field}: infinite value {arr[idx]} at index {idx}")
    return arr


def _show(value: object, limit: int = 80) -> str:
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _convert(value: Any, field: str) -> FloatArray:
    """``value`` as a new float64 array, refusing first what numpy would cast silently
    or misreport: ``None``, complex values (numpy drops the imaginary part), text (numpy
    parses ``"0.1"``), booleans and ``None`` entries (numpy makes them NaN)."""
    if value is None:
        raise ProblemError(f"{field}: a value is required, got None")
    try:
        raw = value if isinstance(value, np.ndarray) else np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nesting
        raise ProblemError(f"{field}: cannot convert {_show(value)} to a float array") from exc
    kind = raw.dtype.kind
    obj = kind == "O"
    if kind == "c" or (obj and any(isinstance(x, _COMPLEX_TYPES) for x in raw.flat)):
        raise ProblemError(f"{field}: complex values are not accepted, got {_show(value)}")
    if kind in "USa" or (obj and any(isinstance(x, _TEXT_TYPES) for x in raw.flat)):
        raise ProblemError(f"{field}: expected numbers, got strings {_show(value)}")
    if kind == "b" or (obj and any(isinstance(x, _BOOL_TYPES) for x in raw.flat)):
        raise ProblemError(f"{field}: expected numbers, got booleans {_show(value)}")
    if obj and any(x is None for x in raw.flat):
        raise ProblemError(
            f"{field}: a value is required at every entry, got None in {_show(value)}"
        )
    if kind not in "iufO":
        raise ProblemError(f"{field}: expected numbers, got dtype {raw.dtype} {_show(value)}")
    try:
        return np.array(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ProblemError(f"{field}: cannot convert {_show(value)} to a float array") from exc


def check_weights(d: FloatArray, field: str = "weights") -> None:
    """Weights must lie in [0, 1] and not all be zero (last axis = coils).

    Parameters
    ----------
    d : ndarray
        Weights :math:`d`, shape (n,) or (k, n).
    field : str, optional
        The name the error message gives them.

    Raises
    ------
    ProblemError
        An entry outside [0, 1] (named with its index), or all weights of a sample zero.
    """
    if d.ndim == 1 and 0 < d.shape[0] <= _SHORT:
        vals = d.tolist()
        if min(vals) >= 0.0 and 0.0 < max(vals) <= 1.0:  # the common case
            return
    bad = (d < 0.0) | (d > 1.0)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ProblemError(
            f"{field}: every weight must lie in [0, 1]; got {d[idx]!r} at index {idx}"
        )
    if d.ndim == 1:
        if not (d > 0.0).any():
            raise ProblemError(f"{field}: all weights are zero, so every current is forced to 0")
    else:
        dead = ~(d > 0.0).any(axis=-1)
        if dead.any():
            k = int(np.argmax(dead))
            raise ProblemError(f"{field}: all weights of sample {k} are zero")


def as_sample_vector(value: object, field: str, k: int) -> FloatArray:
    """A finite scalar (broadcast to k samples) or a finite array of shape (k,).

    Parameters
    ----------
    value : float or array_like
        A scalar or one value per sample.
    field : str
        The name the error message gives the value.
    k : int
        Number of samples.

    Returns
    -------
    ndarray, shape (k,)

    Raises
    ------
    ProblemError
        Not real and finite, or another shape than () or (k,).
    """
    arr = as_float_array(value, field)
    if arr.ndim == 0:
        return np.full(k, float(arr))
    if arr.shape != (k,):
        raise ProblemError(f"{field}: expected a scalar or shape ({k},), got {arr.shape}")
    return arr
