"""Plant models that consume allocations: the maglev linear actuator (seed 000) and the
dual-coil stage (seed 001)."""

from __future__ import annotations

from .maglev_linear import LinearMaglevActuator
from .maglev_params import MaglevParameters

__all__ = ["LinearMaglevActuator", "MaglevParameters"]
