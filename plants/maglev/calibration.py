"""Load-cell calibration of coil positions and amplifier offsets.

As in seed 000, section V.

Per coil :math:`k`, with only amplifier :math:`k` enabled, the H-drive sweeps the
translator around a position where the coil's :math:`F_x` must vanish and the load cell
records the wrench at a constant command :math:`I` and at zero command. By eq. 3,
:math:`F_x \\propto -\\sin(\\pi(c_k - p_x)/\\tau_n)`, so :math:`F_x = 0` at
:math:`p_x = c_k + m\\tau_n` with the slope sign :math:`(-1)^m\\,\\mathrm{sgn}(I)`. The
crossing nearest the middle of the translator that lies inside the stroke is used: for
the central coils :math:`m = 0` (the paper's :math:`p_x = c_x`), for the end coils, which
never reach :math:`p_x = c_k`, a crossing a few :math:`\\tau_n` inside. A line fitted to
:math:`F_x(I) - F_x(0)` near the crossing gives :math:`p_x^*` and the coil-position
correction

.. math::

    \\hat\\delta_k = p_x^* - (c_k + m\\tau_n).

The zero-command run measures the amplifier offset: with :math:`i = g\\,i_{cmd} + o`,
:math:`F(0) = \\gamma\\,o` and :math:`F(I) - F(0) = \\gamma\\,g I`, so the least-squares
ratio over the sweep (Fx and Fz) is :math:`\\hat o_k/\\hat g_k`, which is subtracted from
every command. Gains are not corrected (the load cell cannot separate them from the
magnet strength of that coil); they remain in the residual ripple, as in the paper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from allocator.arrays import FloatArray
from allocator.errors import ProblemError

from .actuator import LinearMaglevActuator
from .params import MaglevParameters
from .true import TrueMaglevActuator

__all__ = ["CalibrationResult", "CalibrationSettings", "calibrate"]


@dataclass(frozen=True)
class CalibrationSettings:
    """Settings of the calibration sweep.

    Parameters
    ----------
    current
        Constant command of the swept coil [A].
    half_range
        Half width of the sweep around the expected crossing [m].
    step
        Position step of the sweep [m].
    fit_half_width
        Half width of the window around the crossing used for the line fit [m].
    noise
        Load-cell noise, 1σ per sample and component [N] (seeded; 0 for none).
    pz
        Mechanical clearance during the calibration [m].
    """

    current: float = 2.0
    half_range: float = 2e-3
    step: float = 0.1e-3
    fit_half_width: float = 1e-3
    noise: float = 0.02
    pz: float = 2e-3

    def __post_init__(self) -> None:
        for name in ("current", "half_range", "step", "fit_half_width", "pz"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ProblemError(f"CalibrationSettings.{name}: must be finite and > 0, got {v}")
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise ProblemError(f"CalibrationSettings.noise: must be >= 0, got {self.noise}")
        if self.fit_half_width > self.half_range:
            raise ProblemError(
                f"CalibrationSettings.fit_half_width: {self.fit_half_width} exceeds half_range "
                f"{self.half_range}"
            )


@dataclass(frozen=True)
class CalibrationResult:
    """Estimated corrections, per coil.

    Parameters
    ----------
    coil_offsets
        Estimated coil-centre offsets :math:`\\hat\\delta_k` [m].
    offset_correction
        Estimated amplifier offset over gain :math:`\\hat o_k/\\hat g_k` [A].
    crossings
        Position :math:`p_x^*` of the zero crossing used [m].
    orders
        The :math:`m` of each crossing.
    """

    coil_offsets: FloatArray
    offset_correction: FloatArray
    crossings: FloatArray
    orders: tuple[int, ...]

    def model(self, params: MaglevParameters | None = None) -> LinearMaglevActuator:
        """The commutation model with the calibrated coil positions."""
        return LinearMaglevActuator(params, coil_offsets=self.coil_offsets)


def _order(c: float, tau_n: float, lo: float, hi: float) -> int:
    """Smallest |m| with c + m·τn in [lo, hi]."""
    m_lo, m_hi = math.ceil((lo - c) / tau_n), math.floor((hi - c) / tau_n)
    if m_lo > m_hi:
        raise ProblemError(
            f"stroke: [{lo * 1e3:.4g}, {hi * 1e3:.4g}] mm holds no crossing of the coil at "
            f"{c * 1e3:.4g} mm (it is narrower than τn = {tau_n * 1e3:.4g} mm)"
        )
    return int(min(range(m_lo, m_hi + 1), key=abs))


def _crossing(x: FloatArray, f: FloatArray, centre: float, half: float) -> tuple[float, float]:
    """Zero and slope of a line fitted to f(x) near ``centre``."""
    sel = np.abs(x - centre) <= half + 1e-12
    if sel.sum() < 3:
        raise ProblemError(f"fit_half_width: only {int(sel.sum())} sweep points in the fit window")
    slope, icpt = np.polyfit(x[sel] - centre, f[sel], 1)
    if slope == 0:
        raise ProblemError(
            "calibration: Fx does not change along the sweep (coil not under the array?)"
        )
    return centre - icpt / slope, float(slope)


def calibrate(
    plant: TrueMaglevActuator,
    stroke: tuple[float, float],
    settings: CalibrationSettings | None = None,
    seed: int = 0,
) -> CalibrationResult:
    """Estimate coil positions and amplifier offsets.

    From simulated load-cell sweeps.

    Parameters
    ----------
    plant
        The true actuator being calibrated (its tolerances are unknown to the procedure).
    stroke
        Interval ``(lo, hi)`` [m] the H-drive can reach (e.g. the 5-coil stroke).
    settings
        Sweep settings.
    seed
        Seed of the load-cell noise.

    Raises
    ------
    ProblemError
        If a coil has no crossing inside the stroke, or the slope has the wrong sign.
    """
    cfg = settings if settings is not None else CalibrationSettings()
    p = plant.params.base
    rng = np.random.default_rng(seed)
    lo, hi = float(stroke[0]) + cfg.half_range, float(stroke[1]) - cfg.half_range
    n = plant.n_coils
    nominal = plant.nominal_centres
    offsets, ratios, crossings, orders = np.zeros(n), np.zeros(n), np.zeros(n), []
    steps = np.arange(-cfg.half_range, cfg.half_range + 0.5 * cfg.step, cfg.step)
    tol = plant.tolerances
    for k in range(n):
        m = _order(float(nominal[k]), p.tau_n, lo, hi)
        expected = float(nominal[k]) + m * p.tau_n
        x = expected + steps
        gam = plant.effectiveness_many(x, cfg.pz, 0.0)[:, :2, k]  # (s, 2): Fx, Fz per ampere
        i_on = tol.amp_gains[k] * cfg.current + tol.amp_offsets[k]
        f_on = gam * i_on + rng.normal(0.0, cfg.noise, gam.shape)
        f_off = gam * tol.amp_offsets[k] + rng.normal(0.0, cfg.noise, gam.shape)
        delta = f_on - f_off  # = γ g I (+ noise)
        x_star, slope = _crossing(x, delta[:, 0], expected, cfg.fit_half_width)
        x_star, slope = _crossing(x, delta[:, 0], x_star, cfg.fit_half_width)  # re-centred
        want = (-1.0) ** m * math.copysign(1.0, cfg.current)
        if math.copysign(1.0, slope) != want:
            raise ProblemError(
                f"calibration: coil {k + 1} Fx slope {slope:.4g} N/m at px = "
                f"{x_star * 1e3:.4g} mm has the wrong sign for crossing m = {m}"
            )
        offsets[k] = x_star - expected
        ratios[k] = cfg.current * float(np.sum(f_off * delta) / np.sum(delta * delta))
        crossings[k] = x_star
        orders.append(m)
    return CalibrationResult(offsets, ratios, crossings, tuple(orders))
