"""What :func:`~plants.maglev.fit.fit_profile` refuses, before it allocates anything.

The readings must determine the model (:func:`check_readings`) and the settings' basis
and map must fit in memory and hold a profile (:func:`check_sizes`); each refusal is a
:class:`~allocator.ProblemError` naming the field and the value.
"""

from __future__ import annotations

import math

import numpy as np

from allocator.arrays import FloatArray
from allocator.errors import ProblemError

from .measurement import Measurements
from .params import MaglevParameters

__all__ = ["MAX_BASIS", "MAX_ITERATIONS", "MAX_MAP_POINTS", "MIN_POSITIONS"]

#: Largest number of B-spline basis functions per clearance and component: step 1 solves
#: sparse systems of this size, and the reported condition number is a dense one (the
#: default 2 mm knot over a 5-coil sweep needs about 100).
MAX_BASIS = 2000
#: Largest number of coordinate points of the fitted map (the default 0.25 mm grid over a
#: 5-coil sweep needs about 900; TabulatedModel keeps 12 coefficients per point and gap).
MAX_MAP_POINTS = 100_000
#: Largest number of alternations: each is a few ms; the default fit settles in 10-20.
MAX_ITERATIONS = 10_000
#: Smallest distinct positions per clearance: a cubic needs four points to be determined.
MIN_POSITIONS = 4


def check_readings(m: Measurements, params: MaglevParameters) -> FloatArray:
    """The measured clearances (uniform, >= 2), or a ProblemError naming the field.

    Refused: no readings, a non-finite value, a coil without readings, fewer than two
    distinct commands per coil, fewer than two clearances (or unevenly spaced ones, which
    the fitted map cannot hold), fewer than :data:`MIN_POSITIONS` distinct positions per
    clearance or two per coil, and readings that do not respond to a coil's command
    beyond the load cell's noise (a dead amplifier, all-zero readings).
    """
    if not isinstance(m, Measurements):
        raise ProblemError(f"measurements: expected Measurements, got {type(m).__name__}")
    if not isinstance(params, MaglevParameters):
        raise ProblemError(f"params: expected MaglevParameters, got {type(params).__name__}")
    if m.readings == 0:
        raise ProblemError("measurements: no readings")
    for name in ("command", "px", "pz", "wrench"):
        v = getattr(m, name)
        if not np.isfinite(v).all():
            j = int(np.argmax(~np.isfinite(v).reshape(m.readings, -1).all(axis=1)))
            raise ProblemError(
                f"measurements.{name}: readings must be finite, got {v[j]} at reading {j}"
            )
    n = int(params.n_coils)
    if m.coil.min() < 0 or m.coil.max() >= n or np.unique(m.coil).size != n:
        raise ProblemError(
            f"measurements.coil: every coil 0..{n - 1} needs readings, got {np.unique(m.coil)}"
        )
    gaps = np.unique(m.pz)
    if gaps.size < 2:
        raise ProblemError(f"measurements.pz: need >= 2 clearances, got {gaps}")
    if not gaps[0] > 0:
        raise ProblemError(f"measurements.pz: clearances must be > 0 m, got {gaps[0]}")
    step = np.diff(gaps)
    if np.abs(step - step.mean()).max() > 1e-9 * gaps[-1]:
        raise ProblemError(
            f"measurements.pz: the clearances must be uniformly spaced (the fitted map's "
            f"grid), got {gaps}"
        )
    for g in gaps:
        npos = np.unique(m.px[m.pz == g]).size
        if npos < MIN_POSITIONS:
            raise ProblemError(
                f"measurements.px: clearance {g * 1e3:.6g} mm has {npos} distinct position(s); "
                f"the cubic profile needs >= {MIN_POSITIONS}"
            )
    for k in range(n):
        mine = m.coil == k
        if np.unique(m.command[mine]).size < 2:
            raise ProblemError(f"measurements.command: coil {k} needs >= 2 distinct commands")
        if np.unique(m.px[mine]).size < 2:
            raise ProblemError(f"measurements.px: coil {k} needs >= 2 distinct positions")
    # the response to the command at a fixed pose: readings minus their mean per
    # (coil, px, pz); noise alone leaves about sigma, a live coil several newtons
    _, group = np.unique(np.stack([m.coil, m.px, m.pz], axis=1), axis=0, return_inverse=True)
    group = group.reshape(-1)
    count = np.bincount(group)
    force = m.wrench[:, :2]
    dev = force - np.stack([np.bincount(group, force[:, q]) / count for q in range(2)], 1)[group]
    floor = max(3.0 * float(m.sigma[:2].max()), 1e-12 * float(np.abs(force).max()))
    for k in range(n):
        change = float(rms(dev[m.coil == k]))
        if not change > floor:
            raise ProblemError(
                f"measurements.wrench: coil {k}'s Fx, Fz readings do not change with its command "
                f"beyond the load cell's noise (RMS change {change:.3g} N <= {floor:.3g} N): a "
                "dead coil or amplifier, or readings that carry no signal (all zero)"
            )
    return gaps


def rms(a: FloatArray, axis: int | None = None) -> FloatArray:
    """Root mean square, scaled so that neither huge nor tiny values over- or underflow."""
    s = float(np.abs(a).max()) if a.size else 0.0
    if not (s > 0 and math.isfinite(s)):
        return np.asarray(np.sqrt(np.mean(np.square(a), axis=axis)))
    return np.asarray(s * np.sqrt(np.mean(np.square(a / s), axis=axis)))


def check_sizes(
    span: float, knot: float, grid: float, what: str = "the readings' span of u"
) -> None:
    """Refuse settings whose basis or map would be too large, or too coarse to hold a
    profile, before anything is allocated."""
    nb = span / knot + 9  # knots over the span, the 3-knot margins, the cubic's 3
    if nb > MAX_BASIS:
        raise ProblemError(
            f"FitSettings.knot: {knot:.6g} m over {what} ({span:.6g} m) would need "
            f"{nb:.4g} basis functions, more than {MAX_BASIS} "
            f"(knot >= {span / (MAX_BASIS - 9):.3g} m)"
        )
    if knot > span / 4:
        raise ProblemError(
            f"FitSettings.knot: {knot:.6g} m is coarser than a quarter of {what} "
            f"({span:.6g} m): the profile would have no shape (knot <= {span / 4:.3g} m)"
        )
    points = span / grid + 3
    if points > MAX_MAP_POINTS:
        raise ProblemError(
            f"FitSettings.grid: {grid:.6g} m over {what} ({span:.6g} m) would need "
            f"{points:.4g} map points, more than {MAX_MAP_POINTS} "
            f"(grid >= {span / (MAX_MAP_POINTS - 3):.3g} m)"
        )
    if points < 4 + 3:
        raise ProblemError(
            f"FitSettings.grid: {grid:.6g} m gives fewer than 4 map points over {what} "
            f"({span:.6g} m) (grid <= {span / 4:.3g} m)"
        )
