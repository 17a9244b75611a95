"""Checks of the ``coilbench`` options, shared by the subcommands.

Every subcommand module exposes ``check_options(**options)``: the command calls it
before it creates any folder or computes anything, and the subcommand's ``run`` calls it
again at its start (for callers from Python). A value outside the subcommand's domain is
a :class:`~allocator.errors.ProblemError` that names the option and the value; the command
turns it into one line on stderr and exit status 2.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

from allocator.errors import ProblemError
from plants.maglev.actuator import LinearMaglevActuator

__all__ = ["count", "finite", "finite_arg", "no_active", "scheme_counts"]


def count(
    value: object, option: str, lo: int | None = None, hi: int | None = None, why: str = ""
) -> int:
    """``value`` as an integer in ``lo..hi`` (either bound optional), else a ProblemError.

    ``why`` is appended to the message of a value above ``hi`` (the reason for the bound).
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ProblemError(f"{option}: expected an integer, got {value!r}")
    n = int(value)
    if lo is not None and n < lo:
        raise ProblemError(f"{option}: must be >= {lo}, got {n}")
    if hi is not None and n > hi:
        raise ProblemError(f"{option}: must be <= {hi}{why}, got {n}")
    return n


def finite(value: object, option: str) -> float:
    """``value`` as a finite float, else a ProblemError naming ``option``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ProblemError(f"{option}: expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ProblemError(f"{option}: must be finite, got {x}")
    return x


def finite_arg(text: str) -> float:
    """An argparse ``type``: a finite number (no nan, inf or overflow to inf)."""
    import argparse

    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return x


def scheme_counts(active: Sequence[int] | None, default: Sequence[int]) -> list[int]:
    """The active-coil counts to run: ``active`` (each a scheme of the maglev actuator,
    none twice) or, when it is None or empty, ``default``."""
    if not active:
        return list(default)
    act = LinearMaglevActuator()
    out: list[int] = []
    for value in active:
        n = count(value, "--active")  # the range is the actuator's
        try:
            act.scheme(n)
        except ProblemError as exc:
            raise ProblemError(f"--active {n}: {exc}") from exc
        if n in out:
            raise ProblemError(f"--active: {n} is given twice")
        out.append(n)
    return out


def no_active(active: Sequence[int] | None, command: str, what: str) -> None:
    """Refuse ``--active`` for a subcommand that runs fixed ``what``."""
    if active:
        values = " ".join(str(v) for v in active)
        raise ProblemError(
            f"--active {values}: coilbench {command} runs {what} and takes no --active"
        )
