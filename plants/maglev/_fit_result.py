"""The result of :func:`~plants.maglev.fit.fit_profile`, and the readings it predicts.

:class:`FitResult` holds the fitted model and what the fit reports;
:func:`predict_readings` is the readings a model predicts through the θ = 0 geometry,
shared by the fit and its per-coil growth (:mod:`plants.maglev.growth`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from allocator.arrays import FloatArray

from .geometry import coil_frame, stage_wrench
from .measurement import Measurements
from .tabulated import TabulatedModel

__all__ = ["FitResult", "predict_readings"]


@dataclass(frozen=True)
class FitResult:
    """The identified commutation model and what the fit reports.

    Parameters
    ----------
    model
        The fitted effectiveness model: one shared map, coil offsets :math:`\\delta_k`.
    gains, offsets
        Per-coil amplifier scale :math:`a_k` [-] and offset :math:`b_k` [A, profile units]
        relative to the profile: ``correction = (gains, offsets)``.
    iterations
        Alternations run.
    converged
        Whether the coil parameters settled within the tolerance.
    condition
        Largest condition number of the regularised normal matrices of step 1.
    coil_condition
        Largest condition number of the per-coil Gauss-Newton Jacobians of step 2.
    residual_rms
        RMS of reading minus prediction, ``[Fx, Fz, Ty]`` [N, N, N·m]; near the load
        cell's noise when the basis holds.
    sigma
        The load cell's 1σ noise (from the measurements).
    readings
        Load-cell readings used.
    reason
        Why the fit did not converge (empty when it did): the iterations ran out, an
        update became non-finite or the gauge degenerate, or a coil's parameters were
        not determined by its readings.
    """

    model: TabulatedModel
    gains: FloatArray
    offsets: FloatArray
    iterations: int
    converged: bool
    condition: float
    coil_condition: float
    residual_rms: FloatArray
    sigma: FloatArray
    readings: int
    reason: str = ""

    @property
    def correction(self) -> tuple[FloatArray, FloatArray]:
        """``(gain, offset)`` for :class:`allocator.Plan`'s ``correction``."""
        return self.gains, self.offsets

    def predict(self, m: Measurements) -> FloatArray:
        """The predicted readings (r, 3) of the sweeps ``m``.

        Parameters
        ----------
        m : Measurements

        Returns
        -------
        ndarray, shape (r, 3)
            :math:`(F_x, F_z, T_y)` per reading.
        """
        return predict_readings(self.model, self.gains, self.offsets, m)


def predict_readings(
    model: TabulatedModel, gains: FloatArray, offsets: FloatArray, m: Measurements
) -> FloatArray:
    """The readings the fitted model predicts: its map through the θ = 0 geometry.

    :func:`~plants.maglev.geometry.coil_frame` and :func:`~plants.maglev.geometry.
    stage_wrench` as the model's ``effectiveness`` applies them, without its domain check:
    a reading where a coil's field is nil (far from the magnets) is predicted as nil,
    not refused.
    """
    p = model.params
    f, h = float(p.force_depth), float(p.com_height)
    c = model.coil_centres[m.coil]
    one, zero = np.ones_like(m.px), np.zeros_like(m.px)
    u, gap = coil_frame(m.px, m.pz, one, zero, c, f)
    ftx, ftz, mom = model.lookup(u, gap, m.coil)
    gam = np.stack(stage_wrench(ftx, ftz, mom, m.px, m.pz, one, zero, c, f, h), axis=1)
    return np.asarray(gam * (gains[m.coil] * m.command + offsets[m.coil])[:, None])
