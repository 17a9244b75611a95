"""The one-pose float path of :meth:`allocator.Plan.step`.

Where the model and the schedule offer their one-pose forms (``effectiveness_at``,
``contains_at``, ``active_at``: the same formulas on Python floats), a sample is evaluated
on floats until the currents; an unbounded closed-form 3-DOF sample is solved by
:func:`~allocator.backends.closed_form.solve_one`, every other one goes on to the plan's
one-sample step with Γ of the active coils.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from ._plan_checks import (
    check_active_one,
    check_flag,
    float_list,
    float_pose,
    gamma_columns,
    vector,
)
from .backends.closed_form import solve_one
from .commutation import ScalarModel, ScalarSchedule
from .errors import ProblemError
from .result import AllocationResult

if TYPE_CHECKING:
    from collections.abc import Callable

    from .arrays import FloatArray, IntArray
    from .problem import AllocationProblem

_perf = time.perf_counter
_sample = AllocationResult._sample
#: Checked coil sets a plan remembers for :meth:`Plan.step` (a raised-cosine scheme has
#: at most ``n_coils`` of them; a 2-D schedule more).
_SETS = 4096


class _OnePose:
    """The one-pose float part of :class:`allocator.Plan` (a mixin of it)."""

    # set by Plan.__init__ (declared here for the type checker)
    n_coils: int
    n_dof: int
    n_active: int
    pose_size: int
    backend: str
    correction: tuple[FloatArray, FloatArray] | None
    _free3: bool
    _prev: FloatArray | None
    _pm: ScalarModel
    _ps: ScalarSchedule
    _sets: dict[tuple[int, ...], tuple[int, ...]]
    _commanded: Callable[[FloatArray], FloatArray | None]
    _problem: Callable[..., AllocationProblem]
    _locate: Callable[[FloatArray], tuple[IntArray, FloatArray]]
    _sample_step: Callable[..., tuple[AllocationResult, FloatArray, IntArray]]

    def _step_floats(
        self, wrench: object, pose: object, nu: FloatArray | None, t0: float
    ) -> AllocationResult:
        """:meth:`Plan.step` of a sample on the one-pose forms (see its Notes)."""
        # one-pose forms: Python floats until the currents (see the Notes)
        wl = float_list(wrench, self.n_dof)
        if wl is None:  # not float64 (m,) or m floats, all finite: the full check
            wl = vector(wrench, "wrench", self.n_dof).tolist()
        pt = float_pose(pose, self.pose_size)
        if pt is None:
            pt = tuple(vector(pose, "pose", self.pose_size).tolist())
        inside = self._ps.contains_at(pt)
        if inside is not True and not check_flag(inside, "schedule.contains_at"):
            self._locate(np.array([pt]))  # raises OutOfStroke with the schedule's message
            raise ProblemError(
                f"schedule.contains_at: says pose {list(pt)} is outside, "
                "schedule.contains says inside"
            )
        # the schedule's answer: a coil set seen before is found in a table of checked
        # sets (one lookup; the table's tuple is used, so only checked integers index the
        # currents); the weights take a min, a max and a sum (NaN fails the sum)
        answer = self._ps.active_at(pt)
        c_t = None
        try:
            c_in, d_l = answer
            c_t = self._sets.get(c_in)
            if c_t is not None:
                tot = sum(d_l)
                if (
                    len(d_l) != self.n_active
                    or not (0.0 <= min(d_l) and max(d_l) <= 1.0 and tot == tot)
                    or isinstance(tot, complex)
                ):
                    c_t = None
        except (TypeError, ValueError):  # not two sequences, or not numbers: named below
            c_t = None
        if c_t is None:
            c_t, d_l = self._active_one(answer)
        cols = self._pm.effectiveness_at(pt, c_t)
        if self._free3:
            try:
                i = solve_one(cols, d_l, wl)
            except (TypeError, ValueError):  # not a columns of 3 numbers: named below
                gamma_columns(cols, len(c_t), 3)
                raise
            if i is not None and type(i[0]) is float:  # complex Γ: named below
                cur_l = [0.0] * self.n_coils
                for k, v in zip(c_t, i, strict=True):
                    cur_l[k] = v
                cur = np.array(cur_l)
                self._prev = cur.copy()  # its own array: the result's may be changed
                return _sample(
                    lambda: self._problem(
                        np.array(wl), np.array(pt), np.array(c_t), np.array(d_l), None
                    ),
                    cur,
                    "optimal",
                    self.backend,
                    _perf() - t0,
                    None if self.correction is None else self._commanded(cur),
                )
        gam = gamma_columns(cols, len(c_t), self.n_dof)
        return self._sample_step(
            np.array(wl), np.array(pt), nu, np.array(c_t), np.array(d_l, dtype=np.float64), gam, t0
        )[0]

    def _active_one(self, answer: Any) -> tuple[tuple[int, ...], list[float]]:
        """``schedule.active_at``'s answer, checked in full; its coil set remembered."""
        try:
            coils, d = answer
        except (TypeError, ValueError):
            raise ProblemError(
                f"schedule.active_at: expected (coils, weights), got {type(answer).__name__}"
            ) from None
        c_ok, d_ok = check_active_one(coils, d, self.n_active, self.n_coils)
        known = self._sets
        if len(known) >= _SETS:
            known.clear()
        known[c_ok] = c_ok
        return c_ok, d_ok
