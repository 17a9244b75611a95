"""Shared checks of the compiled paths' tests: counting wrappers and the same-error test.

A compiled path must both be taken (a counter proves it) and agree with the numpy path,
errors included (the same type and message, a typed :class:`allocator.AllocatorError`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import allocator


class CountedStep:
    """A kernel's ``step_into`` that counts its calls and the codes it returned."""

    def __init__(self, fn: Any) -> None:
        self.fn = fn
        self.calls = 0
        self.codes: list[int] = []

    def __call__(self, *args: Any) -> int:
        self.calls += 1
        code = int(self.fn(*args))
        self.codes.append(code)
        return code


class CountedWorkspace:
    """An ``allocator._native.Workspace`` that counts its answers: all of them, and those
    of the reduced form (arrays longer than the workspace's coils)."""

    def __init__(self, ws: Any) -> None:
        self.ws = ws
        self.answers = 0
        self.reduced = 0

    def solve(self, *args: Any) -> Any:
        out = self.ws.solve(*args)
        if isinstance(out, tuple):
            self.answers += 1
            self.reduced += int(np.shape(out[0])[0] > self.ws.shape[1])
        return out


def count_workspaces(plan: allocator.Plan) -> list[CountedWorkspace]:
    """Put a :class:`CountedWorkspace` around each compiled workspace the plan's DAQP
    backend holds now; the counters."""
    out = []
    for slot in plan.allocator._backend._slots.values():  # type: ignore[attr-defined]
        if slot.native is not None:
            slot.native = CountedWorkspace(slot.native)
            out.append(slot.native)
    return out


def errors_match(fast: allocator.Plan, slow: allocator.Plan, w: Any, pose: Any) -> type[Exception]:
    """Both plans' steps raise the same typed error with the same message; its type."""
    with pytest.raises(Exception) as a:
        fast.step(w, pose)
    with pytest.raises(Exception) as b:
        slow.step(w, pose)
    assert type(a.value) is type(b.value)
    assert str(a.value) == str(b.value)
    assert isinstance(a.value, allocator.AllocatorError)
    return type(a.value)
