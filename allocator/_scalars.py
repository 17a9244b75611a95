"""Scalar checks of the allocator's constructors (internal).

Every scalar a user passes to :class:`~allocator.Limits` (``max_power``),
:class:`~allocator.CommutationScheme` (``n_active``, ``pitch``, ``n_coils``, ``axis``)
and the slew window (``dt``, the coil count ``n``) goes through one of these, so that a
value that is not a number raises :class:`~allocator.ProblemError` naming the field and
the value, never a ``TypeError`` from deep inside numpy or a silently converted number.

The rules (:mod:`plants` uses these very functions, through ``plants._checks``):

* **Real scalars** (:func:`as_real`): Python and numpy integers and floats and 0-d real
  arrays are accepted; ``None``, booleans (``True`` is not the number 1 here), strings
  (``"0.01"`` is not parsed), complex numbers and arrays with one or more axes (also a
  1-element list: pass a float) are refused.
* **Counts and indices** (:func:`as_integer`): Python and numpy integers, and any real
  number equal to an integer (``10.0`` is 10, so that a count read from a file or
  computed in floating point is taken as what it is); ``10.5``, NaN, inf, booleans and
  the refused kinds above raise. The value is returned as a Python ``int``.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from .errors import ProblemError

__all__ = ["as_integer", "as_real", "refuse", "show"]

_REAL_TYPES = (float, int, np.floating, np.integer)
_BOOL_TYPES = (bool, np.bool_)
_COMPLEX_TYPES = (complex, np.complexfloating)
_TEXT_TYPES = (str, bytes)


def show(value: object, limit: int = 80) -> str:
    """``repr(value)`` on one line, cut to ``limit`` characters (for error messages)."""
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def refuse(value: object, field: str, want: str) -> ProblemError:
    """The error for a value that is not a real scalar at all, naming ``field``."""
    if value is None:
        return ProblemError(f"{field}: a value is required, got None")
    if isinstance(value, _BOOL_TYPES):
        return ProblemError(f"{field}: expected {want}, got the boolean {value!r}")
    if isinstance(value, _COMPLEX_TYPES):
        return ProblemError(f"{field}: expected {want}, got the complex number {value!r}")
    if isinstance(value, _TEXT_TYPES):
        return ProblemError(f"{field}: expected {want}, got the string {value!r}")
    if isinstance(value, (np.ndarray, list, tuple)):
        shape = value.shape if isinstance(value, np.ndarray) else np.shape(value)
        return ProblemError(
            f"{field}: expected {want}, got an array of shape {shape} ({show(value)}); "
            f"pass a scalar, e.g. float({field}[0])"
        )
    return ProblemError(f"{field}: expected {want}, got {type(value).__name__} {show(value)}")


def as_real(value: object, field: str) -> float:
    """``value`` as a Python float (NaN and inf included: the caller checks the range).

    Raises
    ------
    ProblemError
        ``value`` is not a real scalar (see the module docstring), naming ``field``.
    """
    if type(value) is float:
        return value
    if isinstance(value, _REAL_TYPES) and not isinstance(value, _BOOL_TYPES):
        return float(value)
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        return float(value)
    if isinstance(value, numbers.Real) and not isinstance(value, _BOOL_TYPES):
        return float(value)
    raise refuse(value, field, "a real number")


def as_integer(value: object, field: str) -> int:
    """``value`` as a Python int; an integral float (``10.0``) is accepted as that integer.

    Raises
    ------
    ProblemError
        ``value`` is not an integer or a real number equal to one, naming ``field``.
    """
    if type(value) is int:
        return value
    if isinstance(value, _BOOL_TYPES):
        raise refuse(value, field, "an integer")
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        value = value[()]
    if isinstance(value, numbers.Real) and not isinstance(value, _BOOL_TYPES):
        x = float(value)
        if not (math.isfinite(x) and x == math.floor(x)):
            raise ProblemError(f"{field}: expected an integer, got {value!r}")
        return int(x)
    raise refuse(value, field, "an integer")
