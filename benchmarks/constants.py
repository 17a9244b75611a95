"""Constants shared by several benchmarks, each defined once, with its unit and source.

Seed 000 §V is the paper's commutation experiment (constant 10 N + 10 N demand swept
along the stroke at 2 mm clearance); ref. [10] of seed 000 is the planar actuator whose
fast-move figures the long-stroke moves reuse.
"""

from __future__ import annotations

import numpy as np

from plants.maglev.params import MaglevParameters

__all__ = [
    "CLEARANCE",
    "FAST_ACCEL",
    "FAST_FRACTION",
    "FAST_SPEED",
    "GRAVITY",
    "N_ACTIVE",
    "SWEEP_SPEED",
    "TRAJECTORY_BATCH",
    "WARM_BLOCK",
    "WRENCH",
]

#: Demanded wrench (Fx, Fz, Ty) [N, N, N·m]: the paper's 10 N + 10 N sweep, seed 000 §V.
WRENCH = np.array([10.0, 10.0, 0.0])
#: Mechanical clearance [m], seed 000 §V: 2 mm, the one in the maglev parameters.
CLEARANCE = MaglevParameters().clearance
#: Translator speed of the constant-wrench sweep [m/s], seed 000 §V.
SWEEP_SPEED = 0.02
#: Active coils of the 5-coil scheme, the smallest one (the real-time and calibration cases).
N_ACTIVE = 5
#: Acceleration of the long-stroke fast move [m/s²], ref. [10] of seed 000.
FAST_ACCEL = 14.0
#: Top speed of the fast move [m/s], ref. [10] of seed 000 (or the top speed that fits
#: :data:`FAST_FRACTION` of the stroke).
FAST_SPEED = 1.4
#: Length of the fast move as a fraction of the scheme's stroke (80 %).
FAST_FRACTION = 0.8
#: Gravitational acceleration [m/s²] of the hover wrench m·g.
GRAVITY = 9.81
#: Samples per call of the batched trajectory throughput (10⁵).
TRAJECTORY_BATCH = 100_000
#: Consecutive calls per case in the warm timing mode (:mod:`benchmarks.timing`): a few ms.
WARM_BLOCK = 50
