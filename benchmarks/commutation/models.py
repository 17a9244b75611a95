"""The commutation models compared on the true plant, as the benchmarks name them.

The pipeline lives in :mod:`plants.maglev.calibrated`; ``Commutations`` is
:class:`~plants.maglev.calibrated.CalibratedModels` under the name the benchmarks used
before it moved. :func:`held_out_error` is the benchmark's held-out check of the fit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from plants.maglev.calibrated import (
    LAB_PROTOCOL,
    MODEL_LABELS,
    MODELS,
    ORACLE_GAPS,
    ORACLE_U,
    CalibratedModels,
    operating_amplifier,
    oracle_map,
)
from plants.maglev.measurement import SweepProtocol

from ..constants import N_ACTIVE

__all__ = [
    "LAB_PROTOCOL",
    "MODELS",
    "MODEL_LABELS",
    "ORACLE_GAPS",
    "ORACLE_U",
    "Commutations",
    "held_out_error",
    "operating_amplifier",
    "oracle_map",
]

#: The calibration pipeline under its former name (:class:`CalibratedModels`).
Commutations = CalibratedModels


def held_out_error(
    com: Commutations, clearance: float, step: float, current: float = 2.0
) -> dict[str, Any]:
    """The fitted model's per-coil force prediction error at held-out poses.

    At ``clearance`` (not in the fit) and at positions halfway between the sweep's
    (:meth:`SweepProtocol.positions` with ``step``), at the command ``current``: the
    largest :math:`|F_{pred} - F_{true}|` over Fx and Fz, as a fraction of the coil's
    peak force (its largest :math:`|F_x|` or :math:`|F_z|` at ``current`` over the
    stroke at ``clearance``).
    """
    stroke = com.act.scheme(N_ACTIVE).stroke
    grid = SweepProtocol(step=step).positions(stroke)
    x = 0.5 * (grid[1:] + grid[:-1])
    n = com.plant.n_coils
    tol, fit = com.plant.tolerances, com.fit
    gam_true = com.plant.effectiveness_many(x, clearance, 0.0, at_calibration=True)[:, :2]
    poses = np.stack([x, np.full_like(x, clearance), np.zeros_like(x)], axis=1)
    errors, peaks = [], []
    for k in range(n):
        true = gam_true[:, :, k] * (tol.amp_gains[k] * current + tol.amp_offsets[k])
        gam = fit.model.effectiveness(poses, np.full((x.size, 1), k))[:, :2, 0]
        pred = gam * (fit.gains[k] * current + fit.offsets[k])
        peak = float(np.abs(true).max())
        peaks.append(peak)
        errors.append(float(np.abs(pred - true).max()) / peak)
    return {
        "clearance_mm": clearance * 1e3,
        "positions": int(x.size),
        "current_A": current,
        "error_fraction_of_peak": errors,
        "peak_force_N": peaks,
        "max_error_fraction": max(errors),
    }
