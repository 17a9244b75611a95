"""Input coercion shared by the plants (internal).

Every public entry point of :mod:`plants` turns its scalar, count and array arguments
into floats, ints and float64 arrays through these helpers, so that degenerate input
(``None``, a string, a complex number, a 1-element array where a scalar is expected, a
non-integral count, NaN or inf) raises :class:`~allocator.ProblemError` with a message
that names the field and the value, never a ``TypeError``, an ``AttributeError`` or a
silently wrong answer.

The per-sample fast paths test ``type(x) is float`` themselves and call these only
otherwise, so the common case costs a type comparison.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from allocator._scalars import as_integer, as_real, show
from allocator.arrays import FloatArray, as_float_array, as_sample_vector
from allocator.errors import ProblemError

__all__ = [
    "as_count",
    "as_flag",
    "as_name",
    "as_real_array",
    "as_sample_vector",
    "as_scalar",
    "check_instance",
]

_BOOL_TYPES = (bool, np.bool_)


def as_scalar(value: Any, field: str, *, finite: bool = True) -> float:
    """``value`` as a Python float, or :class:`ProblemError` naming ``field``.

    Accepts Python and numpy real numbers and 0-d real arrays; refuses ``None``, bools,
    strings, complex numbers and arrays with one or more axes (a 1-element array too:
    pass a float). ``finite`` also refuses NaN and inf; ``finite=False`` converts only
    (for callers that check the range themselves, NaN included).
    """
    x = value if type(value) is float else as_real(value, field)
    if finite and not math.isfinite(x):
        raise ProblemError(f"{field}: must be finite, got {x}")
    return x


def as_pose(px: Any, pz: Any, theta: Any) -> tuple[float, float, float]:
    """The maglev pose as floats, a type test each for floats and numpy float64s.

    Anything else goes through :func:`as_scalar` (1-element arrays, strings, complex
    refused). Finiteness and ranges are left to the model's window (or ``commutate``).
    """
    if type(px) is not float:
        px = float(px) if type(px) is np.float64 else as_scalar(px, "px", finite=False)
    if type(pz) is not float:
        pz = float(pz) if type(pz) is np.float64 else as_scalar(pz, "pz", finite=False)
    if type(theta) is not float:
        theta = (
            float(theta) if type(theta) is np.float64 else as_scalar(theta, "theta", finite=False)
        )
    return px, pz, theta


def as_count(value: Any, field: str, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int in ``lo..hi`` (either bound optional).

    Any real number equal to an integer is taken as that integer (``5.0`` and
    ``np.int64(5)`` are 5); ``5.5``, ``"5"``, ``True``, ``None`` and values outside the
    range raise :class:`ProblemError` naming ``field``.
    """
    n = value if type(value) is int else as_integer(value, field)
    if (lo is not None and n < lo) or (hi is not None and n > hi):
        lo_txt = "" if lo is None else str(lo)
        hi_txt = "" if hi is None else str(hi)
        want = (
            f"{lo_txt}..{hi_txt}"
            if lo is not None and hi is not None
            else (f">= {lo}" if lo is not None else f"<= {hi}")
        )
        raise ProblemError(f"{field}: {n} does not fit; expected {want}")
    return n


def as_flag(value: Any, field: str) -> bool:
    """A bool (Python or numpy); anything else raises :class:`ProblemError`."""
    if isinstance(value, _BOOL_TYPES):
        return bool(value)
    raise ProblemError(f"{field}: expected True or False, got {show(value)}")


def as_name(value: Any, field: str, choices: tuple[str, ...] | None = None) -> str:
    """A string (optionally one of ``choices``); anything else raises ProblemError."""
    if not isinstance(value, str):
        want = f"one of {choices}" if choices else "a name (str)"
        raise ProblemError(f"{field}: expected {want}, got {type(value).__name__} {show(value)}")
    if choices is not None and value not in choices:
        raise ProblemError(f"{field}: expected one of {choices}, got {value!r}")
    return value


def check_instance(value: Any, cls: type | tuple[type, ...], field: str) -> None:
    """Raise :class:`ProblemError` unless ``value`` is an instance of ``cls``."""
    if not isinstance(value, cls):
        names = " or ".join(c.__name__ for c in cls) if isinstance(cls, tuple) else cls.__name__
        raise ProblemError(f"{field}: expected {names}, got {type(value).__name__} {show(value)}")


def as_real_array(
    value: Any,
    field: str,
    *,
    shape: tuple[int | None, ...] | None = None,
    allow_inf: bool = False,
) -> FloatArray:
    """A private float64 copy of ``value``: :func:`allocator.arrays.as_float_array`.

    It refuses what numpy would cast silently or misreport (``None``, complex values,
    strings, booleans, ``None`` entries), then checks shape and finiteness.
    """
    return as_float_array(value, field, shape=shape, allow_inf=allow_inf)
