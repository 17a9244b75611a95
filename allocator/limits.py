"""Current limits derived from amplifier and coil physics.

Two boxes bound each coil current at the next sample:

* the amplifier's **peak current**, :math:`|i_k| \\le i_{peak,k}`;
* the **voltage-slew window**. Coil ``k`` is an R-L circuit driven by an amplifier of
  supply :math:`\\pm V_k`, with back-EMF :math:`e_k`:

  .. math::

      v_k = R_k i_k + L_k \\frac{di_k}{dt} + e_k, \\qquad
      e_k = \\Gamma_{:,k}(p)^\\top \\begin{bmatrix} v_x & v_z & \\omega_y \\end{bmatrix}^\\top

  (reciprocity: the wrench per ampere of a coil is also its back-EMF per unit
  velocity). Holding :math:`v_k` and :math:`e_k` constant over one sample
  :math:`\\Delta t` (zero-order hold) the exact step of this linear ODE is

  .. math::

      i_k^{+} = a_k\\, i_k + (1 - a_k)\\,\\frac{v_k - e_k}{R_k}, \\qquad
      a_k = e^{-R_k \\Delta t / L_k},

  monotone in :math:`v_k`, so :math:`v_k \\in [-V_k, V_k]` gives the reachable box

  .. math::

      a_k i_k + (1-a_k)\\frac{-V_k - e_k}{R_k} \\;\\le\\; i_k^{+} \\;\\le\\;
      a_k i_k + (1-a_k)\\frac{V_k - e_k}{R_k}.

The box moves with the previous current, so a trajectory carries it sample to sample
(see :meth:`allocator.Plan.run`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._scalars import as_integer, as_real
from .arrays import FloatArray, as_float_array
from .errors import ProblemError
from .problem import Limits

__all__ = [
    "WINDOW_RTOL",
    "Amplifier",
    "back_emf",
    "check_window",
    "peak_limits",
    "rl_step",
    "slew_bounds",
    "slew_window",
    "window_of",
]

_EMPTY: list[int] = []
#: Relative accuracy the slew window's computed width :math:`2gV` must keep: a window
#: centred so far from 0 (an absurd previous current or back-EMF) that its width is
#: lost to round-off is refused instead of being returned as a point.
WINDOW_RTOL = 1e-3
_minimum, _maximum = np.minimum, np.maximum
_any = np.logical_or.reduce


def back_emf(effectiveness: object, velocity: object) -> FloatArray:
    """Back-EMF of every coil, :math:`e = \\Gamma^\\top \\nu` [V].

    Parameters
    ----------
    effectiveness
        :math:`\\Gamma`, shape (m, n) [N/A, N·m/A].
    velocity
        Velocity twist :math:`\\nu`, shape (m,): for the maglev actuator
        ``[vx, vz, wy]`` of the centre of mass [m/s, m/s, rad/s].

    Returns
    -------
    numpy.ndarray
        :math:`e`, shape (n,) [V].

    Raises
    ------
    ProblemError
        A wrong shape, a non-finite entry, or a velocity so large that the back-EMF
        overflows (naming ``velocity``).
    """
    gam = as_float_array(effectiveness, "effectiveness", shape=(None, None))
    nu = as_float_array(velocity, "velocity", shape=(gam.shape[0],))
    with np.errstate(over="ignore", invalid="ignore"):
        e = np.asarray(gam.T @ nu, dtype=np.float64)
    if not np.isfinite(e).all():
        k = int(np.argmax(~np.isfinite(e)))
        raise ProblemError(
            f"velocity: {nu.tolist()} makes the back-EMF of coil {k} overflow ({e[k]} V)"
        )
    return e


def peak_limits(peak_current: object, n: int, weights: object = None) -> Limits:
    """The amplifier box :math:`|i_k| \\le d_k\\, i_{peak,k}`.

    Parameters
    ----------
    peak_current
        :math:`i_{peak}` [A], a scalar or shape (n,), each > 0 (``inf`` allowed).
    n
        Number of coils, >= 1 (an integer; a float equal to one is accepted).
    weights
        Optional fading weights :math:`d_k \\in [0, 1]` that scale the bound (the
        commutation layer's rule, so the attainable wrench set shrinks continuously
        at a switch); ``None`` means no scaling.

    Returns
    -------
    Limits
        The box :math:`-d_k i_{peak,k} \\le i_k \\le d_k i_{peak,k}`.

    Raises
    ------
    ProblemError
        A peak current that is not > 0, of the wrong shape or not a number, a count
        below 1, or weights outside [0, 1].
    """
    n = _count(n)
    peak = _positive(peak_current, "peak_current", n)
    if weights is not None:
        d = as_float_array(weights, "weights", shape=(n,))
        if ((d < 0) | (d > 1)).any():
            raise ProblemError(f"weights: every weight must lie in [0, 1], got {d}")
        with np.errstate(invalid="ignore"):
            peak = np.where(d == 0.0, 0.0, d * peak)
    return Limits(-peak, peak)


def slew_window(
    previous_currents: object,
    dt: float,
    supply_voltage: object,
    resistance: object,
    inductance: object,
    emf: object = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Currents reachable in one sample (exact R-L step).

    The window around ``previous_currents`` for supply ±V and back-EMF e.

    .. math::

        i^{\\pm} = a\\, i_{prev} + (1 - a)\\,\\frac{\\pm V - e}{R},
        \\qquad a = e^{-R\\,\\Delta t / L}

    Parameters
    ----------
    previous_currents
        :math:`i_{prev}` [A], shape (n,).
    dt
        Sample time :math:`\\Delta t` [s], > 0.
    supply_voltage, resistance, inductance
        :math:`V` [V], :math:`R` [Ω], :math:`L` [H]: scalars or shape (n,), > 0.
    emf
        Back-EMF :math:`e` [V] (see :func:`back_emf`), scalar or shape (n,).

    Returns
    -------
    lower, upper
        The window, each shape (n,) [A].

    Raises
    ------
    ProblemError
        Naming the field: a value that is not a number (``dt`` a real scalar, the others
        real arrays; booleans, strings and complex numbers refused), a non-finite entry,
        ``dt``, :math:`V`, :math:`R` or :math:`L` not > 0, a back-EMF or voltage of the
        wrong length, or previous currents and back-EMF so large that the window's
        width is lost to round-off (:func:`check_window`).
    """
    i_prev = as_float_array(previous_currents, "previous_currents", shape=(None,))
    n = i_prev.shape[0]
    if n == 0:
        raise ProblemError("previous_currents: expected one entry per coil, got none")
    step = _sample_time(dt)
    v = _positive(supply_voltage, "supply_voltage", n, finite=True)
    r = _positive(resistance, "resistance", n, finite=True)
    ind = _positive(inductance, "inductance", n, finite=True)
    e = _per_coil(emf, "emf", n)
    a, g = rl_step(r, ind, step)
    gv = g * v
    lo, hi = window_of(a, g, gv, i_prev, e)
    check_window(lo, hi, gv, i_prev, e)
    return lo, hi


def check_window(
    lower: FloatArray, upper: FloatArray, gv: FloatArray, previous: FloatArray, emf: FloatArray
) -> None:
    """Refuse a slew window whose width :math:`2gV` is lost to round-off.

    The window :math:`a\\,i_{prev} - g\\,e \\pm gV` is computed in floating point; when
    its centre is so far from 0 (previous currents or a back-EMF far beyond any
    amplifier: 1e300 A, a velocity of 1e200 m/s) that ``upper - lower`` differs from
    :math:`2gV` by more than :data:`WINDOW_RTOL`, it would be returned as a point (or
    as ±inf) and the allocation built on it would be meaningless.

    Raises
    ------
    ProblemError
        Naming ``previous_currents`` or ``emf`` (whichever is the larger term) and the
        coil.

    Parameters
    ----------
    lower, upper : ndarray
        The computed window [A].
    gv : ndarray
        Its half-width :math:`gV` [A].
    previous : ndarray
        The previous currents [A].
    emf : ndarray
        The back-EMF [V] times :math:`g` as it entered the centre.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        width = upper - lower
        bad = ~(np.abs(width - 2.0 * gv) <= WINDOW_RTOL * 2.0 * gv)
    if not bad.any():
        return
    k = int(np.argmax(bad))
    ik = float(previous[k])
    ek = float(np.broadcast_to(emf, previous.shape)[k])
    field, value, unit = (
        ("previous_currents", ik, "A")
        if abs(ik) >= abs(ek)
        else ("emf", ek, "V (the back-EMF, Γᵀ·velocity)")
    )
    raise ProblemError(
        f"{field}: {value:.6g} {unit} for coil {k} puts the slew window at "
        f"[{float(lower[k]):.6g}, {float(upper[k]):.6g}] A, where its width "
        f"{2.0 * float(gv[k]):.6g} A is lost to round-off"
    )


def rl_step(
    resistance: FloatArray, inductance: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """:math:`a = e^{-R\\Delta t/L}` and :math:`g = (1 - a)/R` of the exact R-L step.

    The coil :math:`L\\,di/dt + R i = v - e` driven by a constant voltage over
    :math:`\\Delta t` gives :math:`i_{+} = a\\,i + g\\,(v - e)`.

    Parameters
    ----------
    resistance : ndarray
        :math:`R` [Ω], > 0.
    inductance : ndarray
        :math:`L` [H], > 0.
    dt : float
        :math:`\\Delta t` [s].

    Returns
    -------
    a : ndarray
        :math:`e^{-R\\Delta t/L}` [-].
    g : ndarray
        :math:`(1 - a)/R` [A/V].
    """
    a = np.exp(-resistance * dt / inductance)
    return a, (1.0 - a) / resistance


def window_of(
    a: FloatArray, g: FloatArray, gv: FloatArray, previous: FloatArray, emf: FloatArray | float
) -> tuple[FloatArray, FloatArray]:
    """The slew window :math:`a\\,i_{prev} - g\\,e \\pm g V` from the step constants
    (:func:`rl_step`, ``gv`` = :math:`gV`): the one copy of its arithmetic, which
    :func:`slew_window` and :class:`allocator.Plan` share.

    Parameters
    ----------
    a, g : ndarray
        The step constants of :func:`rl_step`.
    gv : ndarray
        :math:`gV` [A], :math:`V` the supply voltage.
    previous : ndarray
        The previous currents [A].
    emf : ndarray or float
        The back-EMF [V].

    Returns
    -------
    lower, upper : ndarray
        :math:`a\\,i_{prev} - g\\,e - gV` and :math:`a\\,i_{prev} - g\\,e + gV` [A].
    """
    base = a * previous - g * emf
    return np.asarray(base - gv, dtype=np.float64), np.asarray(base + gv, dtype=np.float64)


def slew_bounds(
    lo: FloatArray, hi: FloatArray, slo: FloatArray, shi: FloatArray, d: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, list[int], list[int]]:
    r"""One sample's box: the other bounds ``[lo, hi]`` met with the slew window.

    .. math::

        \ell' = \min(\max(\ell, s^-), s^+), \qquad u' = \max(\min(u, s^+), s^-)

    is the intersection where it is not empty. Where the window ``[slo, shi]`` misses
    ``[lo, hi]``, physics wins: the coil is held at the window's edge nearest to them
    (``overrides``; then :math:`\ell' < \ell` or :math:`u' > u`). A coil with
    :math:`d_k = 0` whose box then excludes 0 cannot reach 0 within the sample and is
    held there with a weight floor of 1e-6 (``forced``).

    Returns
    -------
    lo, hi, d, overrides, forced
        The box, the weights (a copy when a coil is forced), and the coil indices (into
        the given arrays).

    Parameters
    ----------
    lo, hi : ndarray
        The other bounds of the sample (peak box, user limits) [A].
    slo, shi : ndarray
        The slew window [A].
    d : ndarray
        The coils' weights :math:`d_k`.
    """
    new_lo = _minimum(_maximum(lo, slo), shi)
    new_hi = _maximum(_minimum(hi, shi), slo)
    overrides = _EMPTY
    if _any(new_lo < lo) or _any(new_hi > hi):
        overrides = np.flatnonzero((shi < lo) | (slo > hi)).tolist()
    forced = _EMPTY
    stuck = (d == 0.0) & ((new_lo > 0.0) | (new_hi < 0.0))
    if _any(stuck):
        forced = np.flatnonzero(stuck).tolist()
        d = d.copy()
        d[stuck] = 1e-6
    return new_lo, new_hi, d, overrides, forced


def _count(n: object) -> int:
    """The coil count ``n`` as an int >= 1."""
    k = as_integer(n, "n")
    if k < 1:
        raise ProblemError(f"n: expected a coil count >= 1, got {n!r}")
    return k


def _sample_time(dt: object) -> float:
    """``dt`` as a finite float > 0 [s]."""
    step = as_real(dt, "dt")
    if not (math.isfinite(step) and step > 0):
        raise ProblemError(f"dt: must be finite and > 0, got {dt!r}")
    return step


def _per_coil(value: object, field: str, n: int) -> FloatArray:
    """A finite scalar broadcast to n coils, or a finite vector of n entries."""
    arr = as_float_array(value, field)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ProblemError(
            f"{field}: expected a scalar or {n} entries (one per coil), got shape {arr.shape}"
        )
    return arr


def _positive(value: object, field: str, n: int, *, finite: bool = False) -> FloatArray:
    arr = as_float_array(value, field, allow_inf=not finite)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ProblemError(
            f"{field}: expected a scalar or {n} entries (one per coil), got shape {arr.shape}"
        )
    if (arr <= 0).any():
        k = int(np.argmax(arr <= 0))
        raise ProblemError(f"{field}: must be > 0, got {arr[k]} for coil {k}")
    return arr


@dataclass(frozen=True, init=False, eq=False)
class Amplifier:
    """Per-coil amplifier and coil data behind the current limits.

    Parameters
    ----------
    peak_current
        Peak current :math:`i_{peak}` [A] (scalar or one per coil; ``inf`` = none).
    supply_voltage
        Supply :math:`V` [V]: the amplifier drives :math:`v \\in [-V, V]`.
    resistance, inductance
        Coil :math:`R` [Ω] and :math:`L` [H].

    Notes
    -----
    Immutable (read-only arrays), equal and hashable by value.
    """

    peak_current: FloatArray
    supply_voltage: FloatArray
    resistance: FloatArray
    inductance: FloatArray

    def __init__(
        self,
        peak_current: object,
        supply_voltage: object,
        resistance: object,
        inductance: object,
    ) -> None:
        for name, value, finite in (
            ("peak_current", peak_current, False),
            ("supply_voltage", supply_voltage, True),
            ("resistance", resistance, True),
            ("inductance", inductance, True),
        ):
            arr = as_float_array(value, f"Amplifier.{name}", allow_inf=not finite)
            if arr.ndim > 1 or arr.size == 0:
                raise ProblemError(
                    f"Amplifier.{name}: expected a scalar or a 1-D array of one entry per coil, got shape "
                    f"{arr.shape}"
                )
            if (arr <= 0).any():
                raise ProblemError(f"Amplifier.{name}: must be > 0, got {arr}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def _key(self) -> tuple[object, ...]:
        return tuple(
            (a.shape, a.tobytes())
            for a in (self.peak_current, self.supply_voltage, self.resistance, self.inductance)
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Amplifier):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def time_constant(self) -> FloatArray:
        """Coil time constants :math:`L/R` [s].

        Returns
        -------
        ndarray
            :math:`\\tau_k = L_k/R_k` [s], per coil (or a scalar for shared values).
        """
        return np.asarray(self.inductance / self.resistance, dtype=np.float64)

    def peak_box(self, n: int, weights: object = None) -> tuple[FloatArray, FloatArray]:
        """The peak box of ``n`` coils, scaled by ``weights``.

        See :func:`peak_limits`.

        Parameters
        ----------
        n : int
            Number of coils.
        weights : array_like, optional
            Fading weights :math:`d_k \\in [0, 1]` scaling the bound (``None``: 1).

        Returns
        -------
        lower, upper : ndarray, shape (n,)
            :math:`\\mp d_k\\, i_{peak,k}` [A].
        """
        lim = peak_limits(self.peak_current, n, weights)
        return lim.box(n)

    def slew_box(
        self, previous_currents: object, dt: float, emf: object = 0.0
    ) -> tuple[FloatArray, FloatArray]:
        """The slew window from ``previous_currents``.

        See :func:`slew_window`.

        Parameters
        ----------
        previous_currents : array_like
            The currents :math:`i_{prev}` [A] at the start of the sample.
        dt : float
            The sample time :math:`\\Delta t` [s], > 0.
        emf : array_like or float, optional
            Back-EMF per coil :math:`e_k` [V] (default 0).

        Returns
        -------
        lower, upper : ndarray
            The window :math:`a\\,i_{prev} - g\\,e \\pm gV` [A] of the exact R-L step
            (:func:`rl_step`).
        """
        return slew_window(
            previous_currents, dt, self.supply_voltage, self.resistance, self.inductance, emf
        )
