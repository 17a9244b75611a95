"""Exception hierarchy of the allocator.

Every error raised on purpose by :mod:`allocator`, :mod:`plants` and :mod:`benchmarks`
derives from :class:`AllocatorError`. Leaves also derive from the matching builtin so
that ``except ValueError`` keeps working in users' code.
"""

from __future__ import annotations

__all__ = [
    "AllocatorError",
    "BackendNotFound",
    "OutOfDomain",
    "OutOfStroke",
    "ProblemError",
    "SingularProblem",
    "SolverError",
    "UnknownSetting",
    "UnsupportedLimit",
    "UnsupportedObjective",
]


class AllocatorError(Exception):
    """Root of every error raised on purpose by this project."""


class ProblemError(AllocatorError, ValueError):
    """An input is malformed: wrong shape, NaN/inf, out of range or inconsistent.

    The message names the offending field and its value or shape.
    """


class SingularProblem(ProblemError):
    """The weighted Gram matrix Γ D Γᵀ is singular (or numerically so).

    Raised by the closed form, which needs its inverse: all weights zero, a lost
    degree of freedom, or too few active coils for the wrench dimension.
    """


class OutOfStroke(ProblemError):
    """A position lies outside the stroke of a commutation scheme."""


class OutOfDomain(ProblemError):
    """A pose lies outside an effectiveness model's valid domain.

    Each model documents its domain (for the maglev models: the clearance and angle
    bounds, and the floor on Γ below which its field has fallen away); there the pose
    is not a commutation problem, so every path raises this rather than return a status.
    """


class UnsupportedLimit(AllocatorError, ValueError):
    """The chosen backend cannot represent a requested limit (e.g. a cone)."""


class UnsupportedObjective(AllocatorError, ValueError):
    """The chosen backend cannot solve a requested objective or mode.

    Raised before any solve, naming the backend and the objective (``objective="peak"``
    on eq. 16, ``mode="direction"`` on a backend without an LP), or an objective that
    has no form in the requested mode (``"peak"`` or ``"sparse"`` with ``mode="wls"``).
    """


class BackendNotFound(AllocatorError, ImportError):
    """The requested backend is unknown or its solver package is not installed."""


class SolverError(AllocatorError, RuntimeError):
    """A solver raised instead of returning a status (wrapped with ``from``)."""


class UnknownSetting(AllocatorError, TypeError):
    """A setting the backend does not accept (raised at construction, naming the backend
    and the accepted names).

    A :class:`TypeError`, like Python's own for an unknown keyword, and an
    :class:`AllocatorError`, like every error the package raises on purpose.
    """
