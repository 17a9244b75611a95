"""The dual-coil (macro–micro) flexure stage of seed 001 (CEDAPS).

One flexure-guided mover, a mass-spring-damper (eqs. 19-20), driven by two coils wound on
the same bobbin: the macro coil (480 turns, about 13.5 N/A) and the micro coil (20 turns,
about 0.5 N/A). Each coil is fed by a linear current drive (eqs. 15-16, 5 kHz bandwidth,
supply minus 8 V internal drop) from a 16-bit ±10 V DAC; a 10 nm encoder closes the loop
at 1 kHz. The force constants depend on position and on the force direction:

.. math::

    K(x, i) = \\frac{\\bar K}{1 - a/3} \\left(1 - a\\,(x/x_{max})^2\\right)(1 + s\\,\\mathrm{sign}\\, i)
    \\quad \\text{(model, the Force-to-Current block)}

    K_{true}(x, i) = K(x, i)\\,(1 + \\delta_0 + \\delta_1 \\sin(2\\pi x/p + \\varphi))

with :math:`\\delta_0, \\delta_1, \\varphi` drawn once from the seed (d3/d7 of Fig. 7).
Controllers are in :mod:`plants.dual_coil.control`, the simulation in
:mod:`plants.dual_coil.sim`. Importing this module loads numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from allocator.errors import AllocatorError, OutOfStroke, ProblemError

from .._checks import as_count, as_flag, as_name, as_real_array, as_scalar
from .._params import Param
from .params import StageParameters, flexure_stiffness

__all__ = [
    "COILS",
    "DualCoilStage",
    "ReferenceOutOfRange",
    "SampleRateError",
    "StageError",
    "StageParameters",
    "UnstableLoop",
    "flexure_stiffness",
]

COILS = ("macro", "micro")
_isfinite = math.isfinite


_LAZY = {
    "simulate": "dual_coil.sim",
    "SimResult": "dual_coil.sim",
    "ControllerGains": "dual_coil.control",
    "PAPER_GAINS": "dual_coil.control",
    "check_stable": "dual_coil.control",
    "closed_loop_poles": "dual_coil.control",
}


def __getattr__(name: str) -> object:
    """Lazy re-exports of the controller and the simulation.

    No import cycle, and ``import plants.dual_coil.stage`` stays light.
    """
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"plants.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class StageError(AllocatorError):
    """Root of the errors of the dual-coil stage."""


class ReferenceOutOfRange(OutOfStroke):
    """A position reference lies beyond the ±5 mm stroke."""


class UnstableLoop(StageError, ProblemError):
    """Gains that put a discrete closed-loop pole at |z| ≥ 1 (a :class:`ProblemError`)."""


class SampleRateError(StageError, ProblemError):
    """A sampling rate that the current drives or coils cannot follow (a
    :class:`ProblemError`)."""


@dataclass(frozen=True)
class _Mismatch:
    offset: float
    ripple: float
    phase: float


@dataclass
class DualCoilStage:
    """The CEDAPS stage: true plant, hardware chain, models.

    The models are those the controller uses (the Force-to-Current curves).

    Parameters
    ----------
    params
        :class:`StageParameters` (defaults documented with sources).
    seed
        Seed of the force-constant mismatch (d3, d7). The per-sample noise of a run
        has its own seed (:func:`plants.dual_coil.sim.simulate`).
    """

    params: StageParameters = field(default_factory=StageParameters)
    seed: int = 0
    _mismatch: dict[str, _Mismatch] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.params, StageParameters):
            raise ProblemError(
                f"params: expected StageParameters, got {type(self.params).__name__}"
            )
        self.seed = as_count(self.seed, "seed", 0)
        rng = np.random.default_rng(self.seed)
        u = self.params.k_uncertainty
        self._mismatch = {}
        for coil in COILS:
            sign = 1.0 if rng.standard_normal() >= 0 else -1.0
            phase = float(rng.uniform(0.0, 2.0 * math.pi))
            # rms of offset and ripple together is u: (u/√2)² + (u/√2)²... ripple rms is δ1/√2
            self._mismatch[coil] = _Mismatch(sign * u / math.sqrt(2.0), u, phase)

    # ---- force constants -------------------------------------------------------------
    def _shape(self, coil: str) -> tuple[float, float, float]:
        p = self.params
        if coil == "macro":
            return p.k_macro, p.k_macro_curvature, p.k_macro_asymmetry
        if coil == "micro":
            return p.k_micro, p.k_micro_curvature, p.k_micro_asymmetry
        raise ProblemError(f"coil: expected 'macro' or 'micro', got {coil!r}")

    def k_model(self, coil: str, x: float, current: float) -> float:
        """Model force constant [N/A], the Force-to-Current curve.

        :math:`K(x, \\mathrm{sign}\\, i)`, push for ``current >= 0``. ``x`` and
        ``current`` are finite floats (a type test each in the simulation loop).

        Parameters
        ----------
        coil : {"macro", "micro"}

        x : float
            Position [m].
        current : float
            [A] (its sign picks push or pull).

        Returns
        -------
        float
            [N/A].
        """
        kbar, a, s = self._shape(coil)
        if type(x) is not float or not _isfinite(x):
            x = as_scalar(x, "x")
        if type(current) is not float or not _isfinite(current):
            current = as_scalar(current, "current")
        u = x / self.params.stroke
        return kbar / (1.0 - a / 3.0) * (1.0 - a * u * u) * (1.0 + s if current >= 0.0 else 1.0 - s)

    def _mismatch_params(self, coil: str) -> tuple[float, float, float]:
        p = self.params
        if coil == "macro":
            return p.k_macro_offset, p.k_macro_slope, p.k_macro_saturation
        return p.k_micro_offset, p.k_micro_slope, p.k_micro_saturation

    def k_true(self, coil: str, x: float, current: float) -> float:
        """True force constant [N/A]: model curve × mismatch × saturation.

        .. math::

            K_{true} = K(x, i)\\,(1 + \\delta_0 + \\delta_1 x/x_{max}
            + \\delta_0' + \\delta_1' \\sin(2\\pi x/p + \\varphi))(1 - \\sigma i^2)

        (:math:`\\delta_0', \\delta_1', \\varphi` the seeded part, zero unless
        ``k_uncertainty`` > 0).

        Parameters
        ----------
        coil : {"macro", "micro"}

        x : float
            Position [m].
        current : float
            [A].

        Returns
        -------
        float
            [N/A].
        """
        k = self.k_model(coil, x, current)  # validates coil, x and current
        mm = self._mismatch[coil]
        d0, d1, sigma = self._mismatch_params(coil)
        x, current = float(x), float(current)
        rel = (
            d0
            + d1 * x / self.params.stroke
            + mm.offset
            + mm.ripple * math.sin(2.0 * math.pi * x / self.params.k_ripple_period + mm.phase)
        )
        return k * (1.0 + rel) * (1.0 - sigma * current * current)

    def mismatch(self, coil: str) -> tuple[float, float, float]:
        """The seeded :math:`(\\delta_0, \\delta_1, \\varphi)` of one coil.

        Parameters
        ----------
        coil : {"macro", "micro"}

        Returns
        -------
        delta0, delta1, phi : float
        """
        self._shape(coil)  # validates coil
        mm = self._mismatch[coil]
        return mm.offset, mm.ripple, mm.phase

    def k_curve(self, coil: str, x: np.ndarray, push: bool, true: bool = False) -> np.ndarray:
        """Force constant along positions ``x`` [m], vectorised.

        ``push`` selects push (``True``) or pull; ``true`` the true plant at small
        current (the saturation factor :math:`1 - \\sigma i^2` left out).

        Parameters
        ----------
        coil : {"macro", "micro"}

        x : ndarray
            Positions [m].
        push : bool
        true : bool, optional

        Returns
        -------
        ndarray
            [N/A], same shape as ``x``.
        """
        kbar, a, s = self._shape(coil)
        xa = as_real_array(x, "x")
        push = as_flag(push, "push")
        true = as_flag(true, "true")
        k = (
            kbar
            / (1.0 - a / 3.0)
            * (1.0 - a * (xa / self.params.stroke) ** 2)
            * (1.0 + s if push else 1.0 - s)
        )
        if true:
            mm = self._mismatch[coil]
            d0, d1, _ = self._mismatch_params(coil)
            k = k * (
                1.0
                + d0
                + d1 * xa / self.params.stroke
                + mm.offset
                + mm.ripple * np.sin(2 * np.pi * xa / self.params.k_ripple_period + mm.phase)
            )
        return np.asarray(k, dtype=np.float64)

    # ---- hardware chain -------------------------------------------------------------
    def drive(self, coil: str) -> tuple[float, float]:
        """Transconductance [A/V] and offset [A] of a drive.

        :math:`I = gV + i_0` (eqs. 15-16).

        Parameters
        ----------
        coil : {"macro", "micro"}

        Returns
        -------
        g, i0 : float
            [A/V], [A].

        Raises
        ------
        ProblemError
            An unknown coil.
        """
        p = self.params
        if coil == "macro":
            return p.g_macro, p.i0_macro
        if coil == "micro":
            return p.g_micro, p.i0_micro
        raise ProblemError(f"coil: expected 'macro' or 'micro', got {coil!r}")

    def dac(self, volts: float) -> tuple[float, bool]:
        """Quantise a voltage to the DAC grid; returns (volts, saturated).

        Codes :math:`-2^{N-1} \\ldots 2^{N-1}-1` times :math:`V_{min}` (eq. 10).

        Parameters
        ----------
        volts : float

        Returns
        -------
        volts : float
            The quantised voltage [V].
        saturated : bool
        """
        if type(volts) is not float or not _isfinite(volts):
            volts = as_scalar(volts, "volts")
        p = self.params
        lsb = p.dac_lsb
        top = 2 ** (p.dac_bits - 1)
        code = round(volts / lsb)
        if code > top - 1:
            return (top - 1) * lsb, True
        if code < -top:
            return -top * lsb, True
        return code * lsb, False

    def encoder(self, x: float) -> float:
        """Encoder reading of a true position [m] (nearest count).

        Parameters
        ----------
        x : float
            True position [m].

        Returns
        -------
        float
            [m].
        """
        if type(x) is not float or not _isfinite(x):
            x = as_scalar(x, "x")
        res = self.params.encoder_resolution
        return round(x / res) * res

    def check_reference(self, reference: np.ndarray, name: str = "reference") -> None:
        """Raise :class:`ReferenceOutOfRange` beyond the stroke.

        :class:`~allocator.ProblemError` for anything but a non-empty 1-D array of
        finite reals.

        Parameters
        ----------
        reference : ndarray
            Positions [m].
        name : str, optional
            What the message calls it.

        Raises
        ------
        ReferenceOutOfRange
            A sample beyond the stroke.
        ProblemError
            Anything but a non-empty 1-D array of finite reals.
        """
        name = as_name(name, "name")
        r = as_real_array(reference, name)
        if r.ndim != 1 or r.size == 0:
            raise ProblemError(f"{name}: expected a non-empty 1-D array, got shape {r.shape}")
        k = int(np.argmax(np.abs(r)))
        if abs(r[k]) > self.params.stroke * (1 + 1e-12):
            raise ReferenceOutOfRange(
                f"{name}: sample {k} is {r[k] * 1e3:.6g} mm, beyond the ±{self.params.stroke * 1e3:g} mm stroke"
            )

    def check_sample_rate(self, sample_rate: float | None = None) -> None:
        """Raise :class:`SampleRateError` if the drives cannot follow.

        The current loop must follow a new set-point within one sample: ``fs`` may not
        exceed the drive bandwidth nor the electrical cutoff :math:`R/(2\\pi L)` of either
        coil (eq. 14; 1.787 kHz for the macro coil, the reason of the paper's 1 kHz).

        Parameters
        ----------
        sample_rate : float, optional
            [Hz] (default: the parameters').

        Raises
        ------
        SampleRateError
            See above.
        """
        p = self.params
        fs = (
            p.sample_rate
            if sample_rate is None
            else as_scalar(sample_rate, "sample_rate", finite=False)
        )
        limits = {
            "drive_bandwidth": p.drive_bandwidth,
            "macro coil cutoff R/(2πL)": p.coil_cutoff("macro"),
            "micro coil cutoff R/(2πL)": p.coil_cutoff("micro"),
        }
        if not (math.isfinite(fs) and fs > 0):
            raise SampleRateError(f"sample_rate: must be finite and > 0, got {fs}")
        for what, f_max in limits.items():
            if fs > f_max:
                raise SampleRateError(
                    f"sample_rate: {fs:g} Hz is above the {what} of {f_max:g} Hz; "
                    "the drives cannot follow it"
                )

    def table(self) -> tuple[Param, ...]:
        """Parameters with units and sources, plus the seeded mismatch.

        Returns
        -------
        tuple of Param
        """
        out = list(self.params.table())
        for coil in COILS:
            d0, d1, ph = self.mismatch(coil)
            out.append(
                Param(
                    f"delta0_{coil}",
                    d0,
                    "-",
                    f"estimate: seeded (seed {self.seed}) offset of the true {coil} K",
                )
            )
            out.append(
                Param(
                    f"delta1_{coil}",
                    d1,
                    "-",
                    f"estimate: seeded ripple amplitude of the true {coil} K (phase {ph:.3f} rad)",
                )
            )
        return tuple(out)
