"""Controllers of the dual-coil stage and loop stability.

Macro coil: feed-forward (eq. 18 with the acceleration term corrected) plus an ISA PID
(eq. 17); both produce a force that the Force-to-Current and Current-to-Voltage blocks turn
into a DAC voltage. Micro coil: a PI force loop on the difference between the commanded
force and the force inferred from the encoder through :math:`P^{-1}` (eq. 18 again):

.. math::

    u_{pid} = K_p\\left(1 + K_i \\frac{T_s}{z-1} + K_d \\frac{N}{1 + N T_s/(z-1)}\\right) e

    F_{ff} = \\left(m \\frac{(1-z^{-1})^2}{T_s^2} + c \\frac{1-z^{-1}}{T_s} + k_s\\right) r,
    \\qquad \\hat F = \\left(\\cdots\\right) y

    F_\\mu = K_{p\\mu}\\left(1 + K_{i\\mu} \\frac{T_s}{z-1}\\right)(F_{ff} + u_{pid} - \\hat F)

The linearised loop (inverse blocks exact, quantisers removed) has the characteristic
polynomial of :math:`1 + G\\,(C\\,(1 + C_\\mu) + C_\\mu P^{-1}) = 0` with :math:`G` the
zero-order-hold plant including the first-order drive lag; :func:`closed_loop_poles`
returns its roots. Import cost: numpy; scipy and python-control load inside functions.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from allocator.errors import ProblemError

from .._checks import as_name, as_scalar, check_instance
from .stage import DualCoilStage, UnstableLoop

__all__ = [
    "PAPER_GAINS",
    "ControllerGains",
    "LoopMode",
    "check_stable",
    "closed_loop_poles",
    "loop_margins",
    "max_stable_micro_gain",
    "micro_loop_gain_margin",
    "plant_polynomials",
    "spectral_radius",
]

LoopMode = Literal["macro", "macro_micro", "micro"]
_MODES = ("macro", "macro_micro", "micro")
Poly = NDArray[np.float64]


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the macro PID (eq. 17) and the micro PI.

    Also the two choices the paper does not state (N and the error unit).

    Parameters
    ----------
    kp, ki, kd
        Macro ISA PID: :math:`K_p` [N per error unit], :math:`K_i` [1/s], :math:`K_d` [s]
        (paper: 15, 11 000, 1; :math:`K_p` = 120 and 180 for 5 and 10 Hz).
    n
        Derivative filter coefficient :math:`N` [1/s] (not given in the paper; our
        choice 200, see docs/stage.md for the sensitivity). Needs :math:`0 < N T_s < 2`.
    kp_micro, ki_micro
        Micro PI: :math:`K_{p\\mu}` [N/N], :math:`K_{i\\mu}` [1/s]. The paper's 2 and 18 make
        our loop unstable (|z| = 1.05); we use 1.0, the paper's 2 read as A/N times
        :math:`\\bar K_\\mu` = 0.5 N/A.
    error_scale
        Error unit of the PID input: the error in metres times this (1 = metres, 1e3 =
        millimetres, 1e6 = micrometres). The paper does not state it; only metres give
        a stable loop with its gains.
    """

    kp: float = 15.0
    ki: float = 11000.0
    kd: float = 1.0
    n: float = 200.0
    kp_micro: float = 1.0
    ki_micro: float = 18.0
    error_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "n", "kp_micro", "ki_micro", "error_scale"):
            value = as_scalar(getattr(self, name), f"ControllerGains.{name}", finite=False)
            object.__setattr__(self, name, value)
            if not math.isfinite(value):
                raise ProblemError(f"ControllerGains.{name}: must be finite, got {value}")
            if name in ("kp", "n", "error_scale") and value <= 0.0:
                raise ProblemError(f"ControllerGains.{name}: must be > 0, got {value}")
            if value < 0.0:
                raise ProblemError(f"ControllerGains.{name}: must be >= 0, got {value}")

    def with_(self, **changes: float) -> ControllerGains:
        """A copy with some gains changed (validated again).

        Parameters
        ----------
        **changes : float
            Gain names and values.

        Returns
        -------
        ControllerGains
        """
        return replace(self, **changes)


#: The paper's gains verbatim (micro PI 2 / 18 in N/N), with our N = 200 and metres.
PAPER_GAINS = ControllerGains(kp=15.0, ki=11000.0, kd=1.0, n=200.0, kp_micro=2.0, ki_micro=18.0)


def plant_polynomials(stage: DualCoilStage) -> tuple[Poly, Poly]:
    """ZOH discretisation of the plant: (numerator, denominator) in z.

    .. math::

        G(s) = \\frac{\\omega_d}{s + \\omega_d}\\,\\frac{1}{m s^2 + c s + k_s},
        \\qquad \\omega_d = 2\\pi f_{drive}

    Parameters
    ----------
    stage : DualCoilStage

    Returns
    -------
    numerator, denominator : Poly
    """
    from scipy.signal import cont2discrete

    check_instance(stage, DualCoilStage, "stage")
    p = stage.params
    wd = 2.0 * math.pi * p.drive_bandwidth
    den = np.polymul([p.mass, p.damping, p.stiffness], [1.0, wd])
    num, dd, _ = cont2discrete(([wd], den), p.ts, method="zoh")
    return np.trim_zeros(np.asarray(num, dtype=np.float64).ravel(), "f"), np.asarray(
        dd, dtype=np.float64
    )


def _controller_polys(stage: DualCoilStage, g: ControllerGains) -> dict[str, Poly]:
    ts = stage.params.ts
    p = stage.params
    a1 = np.array([1.0, -1.0])
    a2 = np.array([1.0, -1.0 + g.n * ts])
    ac = np.polymul(a1, a2)
    bc = (
        g.kp
        * g.error_scale
        * np.polyadd(np.polyadd(ac, g.ki * ts * a2), g.kd * g.n * np.polymul(a1, a1))
    )
    bp = g.kp_micro * np.array([1.0, -1.0 + g.ki_micro * ts])
    ap = a1
    # P^{-1}(z) = (b0 z^2 + b1 z + b2) / z^2
    bi = np.array(
        [
            p.mass / ts**2 + p.damping / ts + p.stiffness,
            -2.0 * p.mass / ts**2 - p.damping / ts,
            p.mass / ts**2,
        ]
    )
    return {"bc": bc, "ac": ac, "bp": bp, "ap": ap, "bi": bi, "z2": np.array([1.0, 0.0, 0.0])}


def closed_loop_poles(
    stage: DualCoilStage, gains: ControllerGains, mode: LoopMode
) -> NDArray[np.complex128]:
    """Poles of the linearised discrete closed loop.

    Parameters
    ----------
    stage
        The plant (its nominal m, c, k and drive bandwidth).
    gains
        Controller gains.
    mode
        ``"macro"`` (PID alone: :math:`1 + GC = 0`), ``"macro_micro"`` (both loops, also the
        loop of the allocation split) or ``"micro"`` (the micro PI loop alone:
        :math:`1 + C_\\mu P^{-1} G = 0`).

    Returns
    -------
    ndarray of complex
    """
    as_name(mode, "mode", _MODES)
    check_instance(gains, ControllerGains, "gains")
    bg, ag = plant_polynomials(stage)
    c = _controller_polys(stage, gains)
    if mode == "macro":
        ch = np.polyadd(np.polymul(ag, c["ac"]), np.polymul(bg, c["bc"]))
    elif mode == "micro":
        ch = np.polyadd(
            np.polymul(np.polymul(ag, c["ap"]), c["z2"]),
            np.polymul(bg, np.polymul(c["bp"], c["bi"])),
        )
    else:
        t1 = np.polymul(np.polymul(ag, c["ac"]), np.polymul(c["ap"], c["z2"]))
        inner = np.polyadd(
            np.polymul(np.polymul(c["bc"], np.polyadd(c["ap"], c["bp"])), c["z2"]),
            np.polymul(np.polymul(c["bp"], c["bi"]), c["ac"]),
        )
        ch = np.polyadd(t1, np.polymul(bg, inner))
    return np.asarray(np.roots(ch), dtype=np.complex128)


def spectral_radius(stage: DualCoilStage, gains: ControllerGains, mode: LoopMode) -> float:
    """Largest pole magnitude of the closed loop (stable when < 1).

    Parameters
    ----------
    stage : DualCoilStage
    gains : ControllerGains
    mode : {"macro", "macro_micro", "micro"}

    Returns
    -------
    float
    """
    return float(np.max(np.abs(closed_loop_poles(stage, gains, mode))))


def check_stable(stage: DualCoilStage, gains: ControllerGains, mode: LoopMode) -> float:
    """Raise :class:`UnstableLoop` unless every pole has |z| < 1.

    Also checks the derivative filter itself (:math:`0 < N T_s < 2`). Returns the
    spectral radius.

    Parameters
    ----------
    stage : DualCoilStage
    gains : ControllerGains
    mode : {"macro", "macro_micro", "micro"}

    Returns
    -------
    float
        The spectral radius.

    Raises
    ------
    UnstableLoop
        A pole with :math:`|z| \\ge 1`, or :math:`N T_s` outside (0, 2).
    """
    check_instance(stage, DualCoilStage, "stage")
    check_instance(gains, ControllerGains, "gains")
    as_name(mode, "mode", _MODES)
    nts = gains.n * stage.params.ts
    if not 0.0 < nts < 2.0:
        raise UnstableLoop(
            f"ControllerGains.n: N·Ts = {nts:g} (N = {gains.n:g} 1/s, Ts = {stage.params.ts:g} s) "
            "puts the derivative filter pole 1 − N·Ts outside the unit circle; need 0 < N·Ts < 2"
        )
    rho = spectral_radius(stage, gains, "macro" if mode == "macro" else "macro_micro")
    if rho >= 1.0:
        raise UnstableLoop(
            f"gains kp={gains.kp:g}, ki={gains.ki:g}, kd={gains.kd:g}, n={gains.n:g}, "
            f"kp_micro={gains.kp_micro:g}, ki_micro={gains.ki_micro:g}, "
            f"error_scale={gains.error_scale:g}: the {mode} loop has a pole with |z| = {rho:.4f} >= 1"
        )
    return rho


def loop_margins(stage: DualCoilStage, gains: ControllerGains) -> dict[str, Any]:
    """Gain and phase margins of the macro loop :math:`L = GC`.

    Computed with python-control.

    Returns gain margin [dB], phase margin [deg] and their crossover frequencies [Hz].

    Parameters
    ----------
    stage : DualCoilStage
    gains : ControllerGains

    Returns
    -------
    dict
        ``gain_margin_dB``, ``phase_margin_deg``, ``phase_crossover_Hz`` and
        ``gain_crossover_Hz`` (``None`` where python-control finds none).
    """
    import control

    check_instance(gains, ControllerGains, "gains")
    bg, ag = plant_polynomials(stage)
    c = _controller_polys(stage, gains)
    ts = stage.params.ts
    loop = control.tf(bg, ag, ts) * control.tf(c["bc"], c["ac"], ts)
    with warnings.catch_warnings():
        # python-control notes that it falls back to its frequency-response method
        warnings.simplefilter("ignore", UserWarning)
        gm, pm, wcg, wcp = control.margin(loop)
    return {
        "gain_margin_dB": float(20 * np.log10(gm)) if np.isfinite(gm) and gm > 0 else None,
        "phase_margin_deg": float(pm) if np.isfinite(pm) else None,
        "phase_crossover_Hz": float(wcg / (2 * np.pi)) if np.isfinite(wcg) else None,
        "gain_crossover_Hz": float(wcp / (2 * np.pi)) if np.isfinite(wcp) else None,
    }


def micro_loop_gain_margin(
    stage: DualCoilStage,
    ki_micro: float = 0.0,
    *,
    mass_only: bool = False,
    drive_lag: bool = True,
) -> tuple[float, float]:
    """Gain margin of the micro loop :math:`H = C_{PI} P^{-1} G` and its frequency [Hz].

    With ``mass_only`` the plant is :math:`1/(m s^2)` and :math:`P^{-1} = m(1 - z^{-1})^2/T_s^2`;
    then, without the drive lag and the integrator,

    .. math::

        P^{-1} G(e^{j\\theta}) = \\cos(\\theta/2)\\, e^{-1.5 j\\theta},

    whose phase reaches −180° at :math:`\\theta = 2\\pi/3` (:math:`f_s/3`) with modulus 1/2:
    a proportional gain of exactly 2 N/N is marginal. The spring, the damper, the drive lag and
    the integrator each lower the margin. Returns (margin, frequency of the phase crossover).

    Parameters
    ----------
    stage : DualCoilStage
    ki_micro : float, optional
        :math:`K_{i\\mu}` [1/s], >= 0.
    mass_only : bool, optional
        The plant :math:`1/(m s^2)` alone.
    drive_lag : bool, optional
        Include the drive's first-order lag.

    Returns
    -------
    margin : float
    frequency : float
        [Hz].

    Raises
    ------
    ProblemError
        ``ki_micro`` not finite and >= 0.
    """
    from scipy.signal import cont2discrete

    check_instance(stage, DualCoilStage, "stage")
    ki = as_scalar(ki_micro, "ki_micro", finite=False)
    if not (math.isfinite(ki) and ki >= 0.0):
        raise ProblemError(f"ki_micro: must be finite and >= 0, got {ki}")
    p = stage.params
    ts = p.ts
    m, c, k = (p.mass, 0.0, 0.0) if mass_only else (p.mass, p.damping, p.stiffness)
    den = np.array([m, c, k])
    num = np.array([1.0])
    if drive_lag:
        wd = 2.0 * math.pi * p.drive_bandwidth
        den, num = np.polymul(den, [1.0, wd]), np.array([wd])
    bg, ag, _ = cont2discrete((num, den), ts, method="zoh")
    theta = np.linspace(1e-4, math.pi - 1e-4, 100_000)
    z = np.exp(1j * theta)
    g = np.polyval(np.ravel(bg), z) / np.polyval(np.ravel(ag), z)
    back = 1.0 - 1.0 / z
    h = g * (m * back**2 / ts**2 + c * back / ts + k) * (1.0 + ki * ts / (z - 1.0))
    phase = np.unwrap(np.angle(h))
    idx = int(np.argmin(np.abs(phase + math.pi)))
    return float(1.0 / abs(h[idx])), float(theta[idx] / (2.0 * math.pi * ts))


def max_stable_micro_gain(
    stage: DualCoilStage, gains: ControllerGains, step: float = 0.05, top: float = 4.0
) -> float:
    """Largest micro PI gain :math:`K_{p\\mu}` [N/N] below which the whole loop is stable.

    Scans :math:`K_{p\\mu}` = step, 2·step, … ≤ ``top`` with the other gains of ``gains``
    until the first unstable value, then bisects between it and the last stable one to
    1e-4 N/N. Returns 0 if the first is unstable, ``top`` if none is.

    Parameters
    ----------
    stage : DualCoilStage
    gains : ControllerGains
    step : float, optional
        Scan step [N/N].
    top : float, optional
        Largest gain scanned [N/N].

    Returns
    -------
    float
        [N/N].
    """
    check_instance(gains, ControllerGains, "gains")

    def stable(kpm: float) -> bool:
        """Whether the loop is stable with micro gain ``kpm``.

        Parameters
        ----------
        kpm : float
            :math:`K_{p\\mu}` [N/N].

        Returns
        -------
        bool
            Its spectral radius is below 1.
        """
        return spectral_radius(stage, gains.with_(kp_micro=kpm), "macro_micro") < 1.0

    last = 0.0
    for kpm in np.arange(step, top + 0.5 * step, step):
        if not stable(float(kpm)):
            lo, hi = last, float(kpm)
            while hi - lo > 1e-4:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if stable(mid) else (lo, mid)
            return lo
        last = float(kpm)
    return last
