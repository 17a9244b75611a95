"""The result of :meth:`allocator.Plan.run`: one array per quantity, one row per sample."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .arrays import BoolArray, FloatArray

__all__ = ["PathResult"]


@dataclass(frozen=True)
class PathResult:
    """Currents and diagnostics of k samples.

    Parameters
    ----------
    currents
        (k, n_coils) physical coil currents [A].
    status
        (k,) statuses of :class:`~allocator.AllocationResult` (``"optimal"``, ...).
    wrench_error
        (k, m) :math:`\\Gamma i - w` of each sample, in the wrench's units.
    ok
        (k,) True for ``"optimal"`` and ``"wrench_limited"``.
    iterations
        (k,) solver iterations, -1 where the backend has none.
    commanded
        (k, n_coils) amplifier commands :math:`(i - \\text{offset}) / \\text{gain}` of a
        plan with a correction, else ``None``.
    messages
        One solver message per sample (empty where there is nothing to say).
    solve_time_s
        Wall time of the whole run [s].
    """

    currents: FloatArray
    status: NDArray[np.str_]
    wrench_error: FloatArray
    ok: BoolArray
    iterations: NDArray[np.int64]
    commanded: FloatArray | None = None
    messages: tuple[str, ...] = field(default=(), repr=False)
    solve_time_s: float = 0.0

    @classmethod
    def from_arrays(
        cls,
        currents: FloatArray,
        status: NDArray[np.str_],
        wrench_error: FloatArray,
        iterations: NDArray[np.int64],
        commanded: FloatArray | None,
        messages: list[str],
        solve_time_s: float,
    ) -> PathResult:
        """Build from the arrays of a run (``ok`` derived from ``status``).

        Parameters
        ----------
        currents : ndarray, shape (k, n)
            Currents [A] per sample.
        status : ndarray of str, shape (k,)
            The judge's status per sample.
        wrench_error : ndarray, shape (k, m)
            :math:`\\Gamma i - w` per sample.
        iterations : ndarray of int, shape (k,)
            Solver iterations per sample (-1 where not reported).
        commanded : ndarray or None
            Amplifier commands (k, n) of a corrected plan.
        messages : list of str
            One message per sample.
        solve_time_s : float
            Wall time of the run [s].

        Returns
        -------
        PathResult
        """
        ok = np.isin(status, ("optimal", "wrench_limited"))
        return cls(
            currents, status, wrench_error, ok, iterations, commanded, tuple(messages), solve_time_s
        )

    def __len__(self) -> int:
        return int(self.currents.shape[0])

    @property
    def all_ok(self) -> bool:
        """True when every sample is ``"optimal"`` or ``"wrench_limited"``."""
        return bool(self.ok.all())
