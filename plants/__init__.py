"""Plant models that consume allocations.

- :mod:`plants.maglev.actuator`: the 3-DOF maglev linear actuator of seed 000 (commutation
  model), with :mod:`plants.maglev.true` (finite array, harmonics, tolerances),
  :mod:`plants.maglev.dynamics`, :mod:`plants.maglev.control` and
  :mod:`plants.maglev.calibration` for closed-loop studies;
- :mod:`plants.dual_coil.stage`: the macro/micro coil flexure stage of seed 001, with
  :mod:`plants.dual_coil.control` and :mod:`plants.dual_coil.sim`.
"""

from __future__ import annotations

from .dual_coil.params import StageParameters
from .dual_coil.stage import DualCoilStage
from .maglev.actuator import LinearMaglevActuator
from .maglev.params import MaglevParameters

__all__ = ["DualCoilStage", "LinearMaglevActuator", "MaglevParameters", "StageParameters"]
