"""Setpoints for the closed-loop runs on the true maglev plant.

A point-to-point move with a trapezoidal acceleration (jerk-limited): jerk ramps of
duration :math:`t_j`, constant acceleration :math:`a`, a cruise at :math:`v`, and the mirror
image to stop. Accelerating to :math:`v` takes :math:`T_a = v/a + t_j` and covers
:math:`v T_a/2`, so a move of length :math:`D` reaches

.. math::

    v = \\min\\Big(v_{max},\\; \\tfrac{a}{2}\\big(\\sqrt{t_j^2 + 4D/a} - t_j\\big)\\Big).

The profile is an exact piecewise polynomial (acceleration piecewise linear, position
piecewise quartic), so reference acceleration, velocity and position are consistent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PPoly

from allocator.arrays import FloatArray
from allocator.commutation import CommutationScheme
from allocator.errors import OutOfStroke, ProblemError

__all__ = ["Setpoint", "move", "top_speed"]


@dataclass(frozen=True)
class Setpoint:
    """A sampled reference along x (z and θ references are constant).

    Parameters
    ----------
    t
        Sample times [s], uniform, starting at 0.
    x, v, a
        Reference position [m], velocity [m/s] and acceleration [m/s²] at ``t``.
    top_speed
        The cruise speed of the move [m/s].
    pz, theta
        Constant clearance [m] and angle [rad] references.
    """

    t: FloatArray
    x: FloatArray
    v: FloatArray
    a: FloatArray
    top_speed: float
    pz: float
    theta: float = 0.0

    def check_stroke(self, scheme: CommutationScheme, margin: float = 0.0) -> None:
        """Raise if x leaves the stroke less ``margin``.

        Raises :class:`~allocator.errors.OutOfStroke`.

        Parameters
        ----------
        scheme : CommutationScheme
        margin : float, optional
            [m], kept clear at both ends.

        Raises
        ------
        OutOfStroke
            Naming the first sample outside.
        """
        lo, hi = scheme.stroke
        bad = (self.x < lo + margin) | (self.x > hi - margin)
        if bad.any():
            k = int(np.argmax(bad))
            raise OutOfStroke(
                f"setpoint.x[{k}]: {self.x[k] * 1e3:.6g} mm leaves the {scheme.n_active}-coil "
                f"stroke [{lo * 1e3:.6g}, {hi * 1e3:.6g}] mm less a margin of "
                f"{margin * 1e3:.3g} mm"
            )


def top_speed(distance: float, v_max: float, accel: float, jerk_time: float) -> float:
    """Cruise speed of a move of ``distance`` [m].

    See the module docstring.

    Parameters
    ----------
    distance : float
        Length of the move [m] (its sign is ignored).
    v_max : float
        Speed limit [m/s].
    accel : float
        Acceleration [m/s²].
    jerk_time : float
        Duration of each jerk ramp [s].

    Returns
    -------
    float
        [m/s].

    Raises
    ------
    ProblemError
        A parameter that is not finite and positive.
    """
    for name, val in (("distance", distance), ("v_max", v_max), ("accel", accel)):
        if not (math.isfinite(val) and val > 0):
            raise ProblemError(f"{name}: must be finite and > 0, got {val}")
    if not (math.isfinite(jerk_time) and jerk_time >= 0):
        raise ProblemError(f"jerk_time: must be finite and >= 0, got {jerk_time}")
    fit = 0.5 * accel * (math.sqrt(jerk_time**2 + 4.0 * distance / accel) - jerk_time)
    return min(v_max, fit)


def move(
    start: float,
    distance: float,
    *,
    v_max: float,
    accel: float,
    jerk_time: float,
    dt: float,
    dwell_before: float = 0.01,
    dwell_after: float = 0.05,
    pz: float = 2e-3,
) -> Setpoint:
    """Jerk-limited move from ``start`` by ``distance`` [m].

    ``distance`` > 0 moves forward, < 0 back.

    Parameters
    ----------
    start, distance
        Start position and signed length of the move [m].
    v_max, accel, jerk_time
        Speed limit [m/s], acceleration [m/s²] and duration of each jerk ramp [s]
        (``jerk_time`` must not exceed the acceleration phase; it is shortened if needed).
    dt
        Sample time [s].
    dwell_before, dwell_after
        Standstill before and after the move [s].
    pz
        Constant clearance reference [m].

    Returns
    -------
    Setpoint

    Raises
    ------
    ProblemError
        A parameter that is not finite and positive (``distance`` nonzero, dwell >= 0).
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ProblemError(f"dt: must be finite and > 0, got {dt}")
    d = abs(float(distance))
    sgn = 1.0 if distance >= 0 else -1.0
    v = top_speed(d, v_max, accel, jerk_time)
    tj = min(jerk_time, v / accel)  # ramp cannot be longer than the acceleration phase
    ta = v / accel + tj
    t_cruise = max(d / v - ta, 0.0)
    # acceleration breakpoints: ramp up, hold, ramp down, cruise, mirror
    a_hold = v / (ta - tj)
    knots = [0.0, tj, ta - tj, ta, ta + t_cruise, ta + t_cruise + tj, 2 * ta + t_cruise - tj]
    knots.append(2 * ta + t_cruise)
    acc = [0.0, a_hold, a_hold, 0.0, 0.0, -a_hold, -a_hold, 0.0]
    bp = np.array([-dwell_before, *knots, knots[-1] + dwell_after])
    vals = np.array([0.0, *acc, 0.0])
    slopes = np.diff(vals) / np.maximum(np.diff(bp), 1e-300)
    coeffs = np.vstack([slopes, vals[:-1]])
    keep = np.diff(bp) > 0
    pa = PPoly(coeffs[:, keep], np.concatenate([bp[:-1][keep], bp[-1:]]))
    pv = pa.antiderivative()
    px = pv.antiderivative()
    n = math.floor((bp[-1] - bp[0]) / dt) + 1
    t = np.arange(n, dtype=np.float64) * dt
    tt = t + bp[0]
    return Setpoint(
        t=t,
        x=start + sgn * px(tt),
        v=sgn * pv(tt),
        a=sgn * pa(tt),
        top_speed=float(v),
        pz=float(pz),
    )
