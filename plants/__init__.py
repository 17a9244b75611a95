"""Plant models that consume allocations.

- :mod:`plants.maglev.actuator`: the 3-DOF maglev linear actuator of seed 000 (commutation
  model), with :mod:`plants.maglev.true` (finite array, harmonics, tolerances),
  :mod:`plants.maglev.dynamics`, :mod:`plants.maglev.control` and
  :mod:`plants.maglev.calibration` for closed-loop studies;
- :mod:`plants.maglev.planar`: the HPPA-like 6-DOF planar actuator of seed 000's section VI
  (84 coils), on the moving-magnet physics it shares with the linear one
  (:mod:`plants.maglev.first_harmonic`);
- :mod:`plants.dual_coil.stage`: the macro/micro coil flexure stage of seed 001, with
  :mod:`plants.dual_coil.control` and :mod:`plants.dual_coil.sim`.
"""

from __future__ import annotations

from .dual_coil.params import StageParameters
from .dual_coil.stage import DualCoilStage
from .maglev.actuator import LinearMaglevActuator
from .maglev.params import MaglevParameters
from .maglev.planar.actuator import PlanarMaglevActuator
from .maglev.planar.params import PlanarParameters

__all__ = [
    "DualCoilStage",
    "LinearMaglevActuator",
    "MaglevParameters",
    "PlanarMaglevActuator",
    "PlanarParameters",
    "StageParameters",
]
