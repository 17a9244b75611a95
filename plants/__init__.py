"""Plant models that consume allocations.

- :mod:`plants.maglev_linear`: the 3-DOF maglev linear actuator of seed 000 (commutation
  model), with :mod:`plants.maglev_true` (finite array, harmonics, tolerances),
  :mod:`plants.maglev_dynamics`, :mod:`plants.maglev_control` and
  :mod:`plants.maglev_calibration` for closed-loop studies;
- :mod:`plants.dual_coil_stage`: the macro/micro coil flexure stage of seed 001, with
  :mod:`plants.dual_coil_control` and :mod:`plants.dual_coil_sim`.
"""

from __future__ import annotations

from .dual_coil_params import StageParameters
from .dual_coil_stage import DualCoilStage
from .maglev_linear import LinearMaglevActuator
from .maglev_params import MaglevParameters

__all__ = ["DualCoilStage", "LinearMaglevActuator", "MaglevParameters", "StageParameters"]
