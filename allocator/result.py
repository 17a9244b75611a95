"""One result type for every backend; residuals are computed from the problem."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from .arrays import FloatArray
from .problem import AllocationProblem, Limits

__all__ = ["STATUSES", "AllocationResult", "Status"]

_new = object.__new__

Status = Literal["optimal", "wrench_limited", "limits_violated", "solver_failed"]
STATUSES: tuple[str, ...] = ("optimal", "wrench_limited", "limits_violated", "solver_failed")


def problem_of(
    gam: FloatArray,
    w: FloatArray,
    d: FloatArray,
    lo: FloatArray | None,
    hi: FloatArray | None,
    s: FloatArray | None,
) -> AllocationProblem:
    """The validated problem of a per-sample solve, from its arrays.

    A bound ``None`` is unbounded, ``s`` ``None`` is :math:`S = I`. The per-sample paths
    call it lazily (when a result's :attr:`AllocationResult.problem` is first read),
    so the arrays must not change before then.
    """
    given = not (lo is None and hi is None)
    limits = Limits(lo, hi) if given else None
    return AllocationProblem(gam, w, d, limits=limits, priority_weights=s)


@dataclass
class AllocationResult:
    """Currents and diagnostics of one allocation.

    Parameters
    ----------
    problem
        The problem that was solved; residuals are computed from it, never read from
        the solver.
    currents
        Coil currents :math:`i` [A], shape (n,).
    status
        ``"optimal"`` (demand met within tolerance, limits respected),
        ``"wrench_limited"`` (limits prevent the demand; currents respect them, satisfy
        the KKT conditions of the least wrench error, and :attr:`wrench_error` says by
        how much), ``"limits_violated"`` (the closed form was given limits that eq. 16
        breaks) or ``"solver_failed"`` (including "solved inaccurate", iteration and
        time limits; :attr:`message` says why). The status is decided by
        :func:`allocator.backends._judge.judge` on the returned currents: bounds within
        :math:`10^{-6} s` (s the current scale), the demand met when
        :math:`\\lVert\\Gamma i - w\\rVert_\\infty \\le \\epsilon \\max(\\lVert w
        \\rVert_\\infty, 10^{-5}\\max_r \\sum_k |\\Gamma_{rk}||i_k|)` with
        :math:`\\epsilon = 10^{-7}` (constrained backends) or :math:`10^{-9}` (closed
        form).
    backend
        Registry name of the backend that produced the result.
    solve_time_s
        Wall time of the solve itself [s] (problem set-up excluded).
    iterations
        Solver iterations, or ``None`` where the backend has none.
    message
        Solver message (e.g. the reason of a failure).
    extras
        Backend-specific details: ``"stages"`` (3 when the priority fallback ran),
        ``"slew_overrides"`` and ``"forced_coils"`` (set by the slew window of
        :class:`allocator.Plan`, see :func:`allocator.limits.slew_bounds`).
    commanded
        With an amplifier correction (:class:`allocator.Plan`'s ``correction``), the
        amplifier commands :math:`(i - \\text{offset}) / \\text{gain}` [A] of all coils;
        else ``None``. :attr:`currents` stay the physical coil currents.
    """

    problem: AllocationProblem = field(repr=False)
    currents: FloatArray
    status: Status
    backend: str
    solve_time_s: float = 0.0
    iterations: int | None = None
    message: str = ""
    extras: dict[str, Any] = field(default_factory=dict, repr=False)
    commanded: FloatArray | None = field(default=None, repr=False)

    @classmethod
    def build(
        cls,
        problem: AllocationProblem | Callable[[], AllocationProblem],
        currents: FloatArray,
        status: Status,
        backend: str,
        *,
        solve_time_s: float = 0.0,
        iterations: int | None = None,
        message: str = "",
        extras: dict[str, Any] | None = None,
        commanded: FloatArray | None = None,
    ) -> AllocationResult:
        """The constructor of the per-sample paths (no dataclass ``__init__``, no checks).

        ``problem`` is the problem, or a callable without arguments that builds it on
        first access of :attr:`problem` (the per-sample paths of :class:`allocator.Plan`
        and :meth:`allocator.Allocator.solve_arrays` use that: the full problem costs
        about as much as the solve, and most loops never read it). The arrays are
        referenced, not copied.

        Parameters
        ----------
        problem : AllocationProblem or callable
            The problem, or a function of no arguments that builds it.
        currents : ndarray, shape (n,)
            The currents [A].
        status : str
            The judge's status.
        backend : str
            The backend's name.
        solve_time_s : float, optional
            Wall time of the solve [s].
        iterations : int, optional
            The solver's iterations, if it reports them.
        message : str, optional
            The judge's or the solver's message.
        extras : dict, optional
            Backend-specific details.
        commanded : ndarray, optional
            The amplifier commands after a correction, if any.

        Returns
        -------
        AllocationResult
        """
        res = _new(cls)
        d: dict[str, Any] = {
            "currents": currents,
            "status": status,
            "backend": backend,
            "solve_time_s": solve_time_s,
            "iterations": iterations,
            "message": message,
            "commanded": commanded,
        }
        if extras is not None:  # else an empty dict of its own on first access
            d["extras"] = extras
        if type(problem) is AllocationProblem:
            d["problem"] = problem
        else:
            d["_factory"] = problem
        res.__dict__ = d
        return res

    def __getstate__(self) -> dict[str, Any]:
        """Pickling and copying build a deferred :attr:`problem` first."""
        _ = self.problem
        _ = self.extras
        return dict(self.__dict__)

    if not TYPE_CHECKING:  # type checkers see the ``problem`` field above

        def __getattr__(self, name: str) -> Any:
            # only reached when ``name`` is missing: a lazily built problem
            if name == "problem":
                factory = self.__dict__.pop("_factory", None)
                if factory is not None:
                    self.problem = problem = factory()
                    return problem
            elif name == "extras":  # not set by a per-sample constructor: its own dict
                self.extras = extras = {}
                return extras
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @staticmethod
    def _sample(
        factory: Callable[[], AllocationProblem],
        currents: FloatArray,
        status: Status,
        backend: str,
        solve_time_s: float,
        commanded: FloatArray | None,
    ) -> AllocationResult:
        """:meth:`build` of a per-sample path with a deferred problem, no iterations, no
        message and no extras (positional arguments, four entries fewer to set: the
        defaults are the class's, ``extras`` a dict of its own on first access)."""
        res = _new(AllocationResult)
        res.__dict__ = {
            "currents": currents,
            "status": status,
            "backend": backend,
            "solve_time_s": solve_time_s,
            "commanded": commanded,
            "_factory": factory,
        }
        return res

    @property
    def wrench_error(self) -> FloatArray:
        """:math:`\\Gamma i - w`, shape (m,), in N and N·m."""
        p = self.problem
        return np.asarray(p.effectiveness @ self.currents - p.wrench, dtype=np.float64)

    @property
    def relative_wrench_error(self) -> float:
        """:math:`\\lVert \\Gamma i - w \\rVert_\\infty / \\max(\\lVert w \\rVert_\\infty, 10^{-12})`."""
        scale = max(float(np.max(np.abs(self.problem.wrench))), 1e-12)
        return float(np.max(np.abs(self.wrench_error))) / scale

    @property
    def loss(self) -> float:
        """Objective :math:`\\sum_k i_k^2 / d_k` [A²] over coils with :math:`d_k > 0`."""
        d = self.problem.weights
        on = d > 0
        return float(np.sum(self.currents[on] ** 2 / d[on]))

    @property
    def bound_violation(self) -> float:
        """Largest violation of a current bound [A] (0 when every bound holds).

        Coils with weight 0 count their current as a violation of :math:`i_k = 0`.
        """
        p = self.problem
        i = self.currents
        viol = np.maximum(p.lower - i, i - p.upper)
        forced = np.abs(i[p.weights == 0.0])
        worst = max(float(np.max(viol, initial=0.0)), float(np.max(forced, initial=0.0)))
        return max(worst, 0.0)

    @property
    def power_violation(self) -> float:
        """Excess of :math:`\\sum_k R_k i_k^2` over ``max_power`` [W] (0 if none)."""
        lim = self.problem.limits
        if lim is None or lim.max_power is None or lim.resistance is None:
            return 0.0
        p = float(np.sum(np.broadcast_to(lim.resistance, self.currents.shape) * self.currents**2))
        return max(p - lim.max_power, 0.0)

    @property
    def wrench_limited(self) -> bool:
        """True when the limits prevent the demanded wrench."""
        return self.status == "wrench_limited"

    @property
    def ok(self) -> bool:
        """True for ``"optimal"`` and ``"wrench_limited"``."""
        return self.status in ("optimal", "wrench_limited")
