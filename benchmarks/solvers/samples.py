"""The sample and scenario types of ``coilbench solvers``: plain arrays per allocation."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from allocator import AllocationProblem, Limits
from allocator.arrays import FloatArray

__all__ = ["Sample", "Scenario"]


@dataclass
class Sample:
    """One allocation with its reference currents.

    Γ (m, n), w, d, bounds, priority weights, reference currents and status."""

    effectiveness: FloatArray
    wrench: FloatArray
    weights: FloatArray
    lower: FloatArray
    upper: FloatArray
    priority_weights: FloatArray
    reference: FloatArray | None = None
    reference_status: str | None = None
    #: indices (0..9) of the actuator coils these columns belong to (maglev only)
    coils: Any = None


@dataclass
class Scenario:
    """A named, ordered list of samples and its comparison mode."""

    name: str
    description: str
    samples: list[Sample]
    mode: str = "priority"
    gamma: float = 1e6
    info: dict[str, Any] = field(default_factory=dict)

    def problem(self, j: int) -> AllocationProblem:
        """Sample ``j`` as a validated ``AllocationProblem``."""
        s = self.samples[j]
        bounded = bool(np.isfinite(s.lower).any() or np.isfinite(s.upper).any())
        lim = Limits(s.lower, s.upper) if bounded else None
        return AllocationProblem(s.effectiveness, s.wrench, s.weights, lim, s.priority_weights)
