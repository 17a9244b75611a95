"""Entry points: :func:`allocate` and the persistent :class:`Allocator`."""

from __future__ import annotations

from typing import Any

from .backends import Backend, make_backend
from .errors import ProblemError
from .problem import AllocationProblem
from .result import AllocationResult

__all__ = ["MODES", "Allocator", "allocate"]

MODES = ("priority", "wls")


def _check_mode(mode: str, gamma: float) -> None:
    if mode not in MODES:
        raise ProblemError(f"mode: expected one of {MODES}, got {mode!r}")
    if not (gamma > 0 and gamma < float("inf")):
        raise ProblemError(f"gamma: must be finite and > 0, got {gamma!r}")


class Allocator:
    """A persistent allocator: solver objects built once, reused and warm-started.

    Parameters
    ----------
    backend
        Registry name (see :func:`allocator.available_backends`).
    mode
        ``"priority"`` (exact: minimise :math:`\\lVert S(\\Gamma i - w)\\rVert` within the
        limits, then the loss) or ``"wls"`` (:math:`\\gamma \\lVert S(\\Gamma i - w)\\rVert^2
        + i^\\top D^{-1} i`), used only when the demand cannot be met.
    gamma
        WLS weight.
    **settings
        Passed unchanged to the solver.
    """

    def __init__(
        self,
        backend: str = "closed-form",
        *,
        mode: str = "priority",
        gamma: float = 1e6,
        **settings: Any,
    ) -> None:
        _check_mode(mode, gamma)
        self.mode = mode
        self.gamma = float(gamma)
        self.backend_name = backend
        self._backend: Backend = make_backend(backend, **settings)

    def solve(self, problem: AllocationProblem) -> AllocationResult:
        """Solve one problem, reusing the solver set-up of earlier calls."""
        if not isinstance(problem, AllocationProblem):
            raise ProblemError(f"problem: expected AllocationProblem, got {type(problem).__name__}")
        return self._backend.solve(problem, mode=self.mode, gamma=self.gamma)


def allocate(
    problem: AllocationProblem,
    backend: str = "closed-form",
    mode: str = "priority",
    gamma: float = 1e6,
    **settings: Any,
) -> AllocationResult:
    """Solve one allocation problem.

    .. math::

        \\min_i \\; i^\\top D^{-1} i \\quad \\text{s.t.} \\quad \\Gamma i = w,
        \\; i_{lo} \\le i \\le i_{hi}

    Parameters
    ----------
    problem
        The validated problem.
    backend
        Registry name; the default ``"closed-form"`` is eq. 16.
    mode, gamma
        How a demand the limits cannot meet is handled (see :class:`Allocator`).
    **settings
        Solver settings, passed through unchanged.
    """
    return Allocator(backend, mode=mode, gamma=gamma, **settings).solve(problem)
