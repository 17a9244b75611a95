"""Model-based commutation posed as convex allocation.

Find coil currents :math:`i` that produce a wrench :math:`w = \\Gamma(p)\\, i` at least
weighted ohmic loss :math:`i^\\top D^{-1} i`, within current, slew and power limits.
Importing this package loads numpy only; solver packages load when a backend is used.
"""

from __future__ import annotations

from ._compiled import native_available
from .api import Allocator, allocate
from .backends import available_backends, register_backend
from .backends.closed_form_batch import allocate_batch
from .commutation import (
    CoilSchedule,
    CommutationScheme,
    DescribesMiss,
    EffectivenessModel,
    ScalarModel,
    ScalarSchedule,
)
from .emit import ClosedFormKernel, EmittableModel, EmittableSchedule, KernelModel
from .errors import (
    AllocatorError,
    BackendNotFound,
    OutOfDomain,
    OutOfStroke,
    ProblemError,
    SingularProblem,
    SolverError,
    UnknownSetting,
    UnsupportedLimit,
    UnsupportedObjective,
)
from .path import PathResult
from .plan import Plan
from .problem import AllocationProblem, Limits
from .result import AllocationResult

__version__ = "0.1.0"

__all__ = [
    "AllocationProblem",
    "AllocationResult",
    "Allocator",
    "AllocatorError",
    "BackendNotFound",
    "ClosedFormKernel",
    "CoilSchedule",
    "CommutationScheme",
    "DescribesMiss",
    "EffectivenessModel",
    "EmittableModel",
    "EmittableSchedule",
    "KernelModel",
    "Limits",
    "OutOfDomain",
    "OutOfStroke",
    "PathResult",
    "Plan",
    "ProblemError",
    "ScalarModel",
    "ScalarSchedule",
    "SingularProblem",
    "SolverError",
    "UnknownSetting",
    "UnsupportedLimit",
    "UnsupportedObjective",
    "__version__",
    "allocate",
    "allocate_batch",
    "available_backends",
    "native_available",
    "register_backend",
]
