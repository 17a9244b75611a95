"""Parameters of the dual-coil flexure stage (seed 001).

All in one place: every parameter of the macro–micro stage with unit and source.

Tags as in ``shared/plant-parameters.md``: ``[PAPER]`` stated in seed 001 (section or
equation named), ``[DERIVED]`` follows from paper facts, ``estimate:`` with its reasoning.
The force-constant curves of the paper's Fig. 5 could not be read; the family of
plant-parameters §4.2 is fitted to the paper's closed-loop figures (``[DERIVED] fitted:``,
benchmarks/stage/fit.py, record ``k_fit.json``); the previous stand-ins stay under
``FORCE_CONSTANT_FAMILIES["stand_in_x5"]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from allocator.errors import ProblemError

from .._checks import as_count, as_scalar
from .._params import Param

__all__ = ["FORCE_CONSTANT_FAMILIES", "StageParameters", "flexure_stiffness"]

#: The force-constant families, as the StageParameters fields each sets. ``"fitted"`` is the
#: default (benchmarks/stage/fit.py, record plants/dual_coil/k_fit.json); ``"stand_in_x5"``
#: the curves used before it (plant-parameters §4.2 stand-ins scaled ×5, a seeded 0.1 %
#: mismatch with a 4 mm ripple), kept to show the change.
FORCE_CONSTANT_FAMILIES: dict[str, dict[str, float]] = {
    "stand_in_x5": {
        "k_macro_curvature": 0.25,
        "k_macro_asymmetry": 0.125,
        "k_micro_curvature": 0.15,
        "k_micro_asymmetry": 0.10,
        "k_macro_offset": 0.0,
        "k_macro_slope": 0.0,
        "k_macro_saturation": 0.0,
        "k_micro_offset": 0.0,
        "k_micro_slope": 0.0,
        "k_micro_saturation": 0.0,
        "k_uncertainty": 0.001,
    },
}

_SOURCES: dict[str, tuple[str, str]] = {
    "mass": ("kg", "[PAPER] eq. 20 / §4.1: identified motional mass 0.090 kg"),
    "damping": ("N·s/m", "[PAPER] eq. 20 / §4.1: identified damping 9.98 N·s/m"),
    "stiffness": ("N/m", "[PAPER] eq. 20 / §4.1: identified stiffness 1685 N/m"),
    "k_macro": ("N/A", "[PAPER] §3.3/§5.1: averaged macro force constant 13.5 N/A"),
    "k_macro_curvature": (
        "-",
        "[DERIVED] fitted: curvature a of the bell shape of plant-parameters §4.2 (K falls by a·(x/5 mm)²; Fig. 5 not readable); joint fit of benchmarks/stage/fit.py to Table 2, Fig. 6 and the averages (record plants/dual_coil/k_fit.json); bounds 0.02-0.45, the lower one from §2.5 'they vary with the stroke'; the fit sits on it",
    ),
    "k_macro_asymmetry": (
        "-",
        "[DERIVED] fitted: push/pull factors 1 ± s (§2.5/Fig. 2a: push ≠ pull; §3.4/§5.1 call it the force hysteresis); the same fit, bounds 0.02-0.30; Fig. 6's MAXE/RMSE of 3.1 is the signature of this term",
    ),
    "k_micro": ("N/A", "[PAPER] §3.3/§5.1: averaged micro force constant 0.5 N/A"),
    "k_micro_curvature": (
        "-",
        "[DERIVED] 0.6 × the fitted macro curvature (the ratio 0.03/0.05 of the plant-parameters §4.2 stand-ins) [ESTIMATE of the ratio]",
    ),
    "k_micro_asymmetry": (
        "-",
        "[DERIVED] 0.8 × the fitted macro asymmetry (the ratio 0.02/0.025 of the previous stand-ins; same stator, §2.5) [ESTIMATE of the ratio]",
    ),
    "k_macro_offset": (
        "-",
        "[DERIVED] fitted: δ0 of the true macro K against the F-I curve (d3 of Fig. 7): K_true = K_model·(1 + δ0 + δ1·x/x_max)·(1 − σ i²); bounds ±2 % (the §3.3 force-sensor slope fit and the open-loop dots that 'line up'); fit of benchmarks/stage/fit.py, record plants/dual_coil/k_fit.json",
    ),
    "k_macro_slope": (
        "-",
        "[DERIVED] fitted: δ1, the position-dependent part of that mismatch (linear over the stroke); bounds ±2 %, as δ0",
    ),
    "k_macro_saturation": (
        "1/A²",
        "[DERIVED] fitted: σ: the true K falls as 1 − σ i² with the current (§2.5: 'the stator saturates', §3.3: slopes 'take saturation into consideration'); the F-I curve is the small-current slope; bounds 0-0.02 /A² (≤ 2 % at 1 A, the current kept below at full stroke, §2.2)",
    ),
    "k_micro_offset": (
        "-",
        "[DERIVED] fitted: δ0 of the true micro K against its F-I curve (d7); bounds ±5 %: forces ≤ 1 N measured with a 0.01 N sensor (§3.3), 0.5 N/A printed with one digit",
    ),
    "k_micro_slope": (
        "-",
        "estimate: δ1 of the micro coil, 0 (micro forces of a few mN do not resolve it)",
    ),
    "k_micro_saturation": (
        "1/A²",
        "estimate: σ of the micro coil, 0 (its currents are a few mA)",
    ),
    "k_uncertainty": (
        "-",
        "estimate: seeded rms mismatch (offset u/√2, 4 mm sine ripple u) of the previous stand-in model, key 'stand_in_x5' (0.1 %); 0 in the fitted family, whose mismatch is δ0, δ1, σ",
    ),
    "k_ripple_period": (
        "m",
        "estimate: period of the seeded ripple of 'stand_in_x5', 4 mm (no paper basis; unused when k_uncertainty = 0)",
    ),
    "g_macro": ("A/V", "[PAPER] eq. 15: measured macro drive transconductance 0.4318 A/V"),
    "i0_macro": ("A", "[PAPER] eq. 15: macro drive zero offset −0.0047 A"),
    "g_micro": ("A/V", "[PAPER] eq. 16: measured micro drive transconductance 0.1989 A/V"),
    "i0_micro": ("A", "[PAPER] eq. 16: micro drive zero offset −0.0174 A"),
    "drive_bandwidth": (
        "Hz",
        "[PAPER] §3.1: current-drive bandwidth 5 kHz (modelled as a first-order current loop)",
    ),
    "r_macro": (
        "Ω",
        "[PAPER] §3.1: macro coil dc resistance 11.9 Ω (measured; 11.7 Ω calculated in §2.2)",
    ),
    "l_macro": ("H", "[PAPER] §3.1: macro coil inductance 1.060 mH at mid-stroke"),
    "r_micro": ("Ω", "[PAPER] §3.1/§2.4: micro coil 0.9 Ω plus the 4 Ω series power resistor"),
    "l_micro": ("H", "[PAPER] §3.1: micro coil inductance 16.5 µH"),
    "supply_macro": ("V", "[PAPER] §2.2: 48 V supply of the macro drive"),
    "supply_micro": ("V", "[PAPER] §2.4: 20 V supply of the micro drive"),
    "drive_drop": ("V", "[PAPER] §2.2/eq. 13: 8 V internal drop of the linear drives"),
    "dac_bits": ("bit", "[PAPER] §2.3: 16-bit DACs"),
    "dac_range": ("V", "[PAPER] §2.3: ±10 V bipolar DAC output"),
    "encoder_resolution": ("m", "[PAPER] §2.4/§4.5: 10 nm encoder (Renishaw RGH24)"),
    "sample_rate": ("Hz", "[PAPER] §3.1: 1 kHz sampling and actuation"),
    "stroke": ("m", "[PAPER] abstract/§2.1: ±5 mm range"),
    "current_noise_macro": (
        "A",
        "estimate: d2, rms drive current noise per sample (supply ripple ≈70 mV, §2.3, through the drive's rejection; Johnson noise of the coil ≈10 nA is negligible). 2 µA: bounded by the paper's 10 nm closed-loop resolution, which ≥ 6 µA would prevent (docs/stage.md)",
    ),
    "current_noise_micro": (
        "A",
        "estimate: d6, the same reasoning for the 20 V micro drive: 1 µA",
    ),
    "force_noise": (
        "N",
        "estimate: d4, rms white mechanical disturbance force per sample (floor vibration, wire forces): 20 µN, bounded like d2 by the paper's 10 nm resolution (0.1 mN alone gives ≈ 17 nm rms open loop)",
    ),
}


def flexure_stiffness(
    young: float = 70.6e9,
    width: float = 4e-3,
    thickness: float = 0.4e-3,
    length: float = 22e-3,
    length_1: float = 18e-3,
    count: int = 1,
) -> float:
    """Stiffness of parallel compound parallelogram flexures (eq. 3).

    .. math::

        K = \\frac{2 E b h^3}{5 l^3 + l_1^3}

    Parameters
    ----------
    young
        Young's modulus :math:`E` [Pa] (aluminium 2A21: 70.6 GPa, Table 1).
    width, thickness
        Blade width :math:`b` and thickness :math:`h` [m] (4 mm and 0.4 mm, §2.1).
    length, length_1
        Blade lengths :math:`l` and :math:`l_1` [m] (22 mm and 18 mm, §2.1).
    count
        Number of flexures in parallel (3 in the assembly).

    Returns
    -------
    float
        Stiffness [N/m]: 612 N/m for one flexure, 1836 N/m for three (§2.1).

    Raises
    ------
    ProblemError
        A dimension, modulus or count that is not finite and > 0.
    """
    values = {
        "young": young,
        "width": width,
        "thickness": thickness,
        "length": length,
        "length_1": length_1,
    }
    for name, raw in values.items():
        value = as_scalar(raw, f"flexure_stiffness.{name}", finite=False)
        if not (math.isfinite(value) and value > 0.0):
            raise ProblemError(f"flexure_stiffness.{name}: must be finite and > 0, got {value}")
        values[name] = value
    count = as_count(count, "flexure_stiffness.count", 1)
    young, width, thickness = values["young"], values["width"], values["thickness"]
    length, length_1 = values["length"], values["length_1"]
    per = 2.0 * young * width * thickness**3 / (5.0 * length**3 + length_1**3)
    return float(count) * per


@dataclass(frozen=True)
class StageParameters:
    """Parameters of the CEDAPS dual-coil stage (SI units).

    Sources and units of every field are in :meth:`table`.

    Parameters
    ----------
    mass, damping, stiffness
        :math:`m` [kg], :math:`c` [N·s/m], :math:`k_s` [N/m] of eq. 19/20.
    k_macro, k_macro_curvature, k_macro_asymmetry
        Macro force constant
        :math:`K_M(x, \\pm) = \\bar K_M (1 - a (x/x_{max})^2)(1 \\pm s)/(1 - a/3)`: the mean
        over stroke and direction [N/A], curvature :math:`a` and push/pull split :math:`s`
        (push = positive current).
    k_micro, k_micro_curvature, k_micro_asymmetry
        The same for the micro coil.
    k_macro_offset, k_macro_slope, k_macro_saturation
        Mismatch of the true macro force constant against the F-I curve (d3):
        :math:`K_{true} = K (1 + \\delta_0 + \\delta_1 x/x_{max})(1 - \\sigma i^2)`, offset
        :math:`\\delta_0`, position slope :math:`\\delta_1` and saturation :math:`\\sigma`
        [1/A²].
    k_micro_offset, k_micro_slope, k_micro_saturation
        The same for the micro coil (d7).
    k_uncertainty, k_ripple_period
        Seeded rms mismatch of the previous stand-in family (``"stand_in_x5"``; 0 in the
        fitted one) and the period [m] of its sine ripple.
    g_macro, i0_macro, g_micro, i0_micro
        Drive transconductance [A/V] and zero offset [A]: :math:`I = g V + i_0` (eqs. 15-16).
    drive_bandwidth
        Current-loop bandwidth of both drives [Hz].
    r_macro, l_macro, r_micro, l_micro
        Coil-circuit resistance [Ω] (the micro one includes its 4 Ω series resistor) and
        inductance [H].
    supply_macro, supply_micro, drive_drop
        Drive supplies [V] and the internal drop of the linear drives [V].
    dac_bits, dac_range
        DAC resolution [bit] and half range [V].
    encoder_resolution
        Encoder count [m].
    sample_rate
        Controller sampling and actuation rate [Hz].
    stroke
        Half stroke :math:`x_{max}` [m]; references beyond it are refused.
    current_noise_macro, current_noise_micro, force_noise
        Rms per-sample noise of the drive currents [A] (d2, d6) and of the mechanical
        disturbance force [N] (d4).
    """

    mass: float = 0.090
    damping: float = 9.98
    stiffness: float = 1685.0
    k_macro: float = 13.5
    k_macro_curvature: float = 0.020000000043
    k_macro_asymmetry: float = 0.14443740055089144
    k_micro: float = 0.5
    k_micro_curvature: float = 0.0120000000258
    k_micro_asymmetry: float = 0.11554992044071316
    k_macro_offset: float = -1.4926954308019935e-07
    k_macro_slope: float = -7.766016140442478e-07
    k_macro_saturation: float = 0.00037033729109840557
    k_micro_offset: float = -0.011111212831600242
    k_micro_slope: float = 0.0
    k_micro_saturation: float = 0.0
    k_uncertainty: float = 0.0
    k_ripple_period: float = 4e-3
    g_macro: float = 0.4318
    i0_macro: float = -0.0047
    g_micro: float = 0.1989
    i0_micro: float = -0.0174
    drive_bandwidth: float = 5000.0
    r_macro: float = 11.9
    l_macro: float = 1.060e-3
    r_micro: float = 4.9
    l_micro: float = 16.5e-6
    supply_macro: float = 48.0
    supply_micro: float = 20.0
    drive_drop: float = 8.0
    dac_bits: int = 16
    dac_range: float = 10.0
    encoder_resolution: float = 10e-9
    sample_rate: float = 1000.0
    stroke: float = 5e-3
    current_noise_macro: float = 2e-6
    current_noise_micro: float = 1e-6
    force_noise: float = 2e-5

    _SIGNED = (
        "i0_macro",
        "i0_micro",
        "k_macro_offset",
        "k_macro_slope",
        "k_micro_offset",
        "k_micro_slope",
    )
    _NONNEG = (
        "k_macro_saturation",
        "k_micro_saturation",
        "k_macro_curvature",
        "k_macro_asymmetry",
        "k_micro_curvature",
        "k_micro_asymmetry",
        "k_uncertainty",
        "current_noise_macro",
        "current_noise_micro",
        "force_noise",
    )

    def __post_init__(self) -> None:
        for f in fields(self):
            field = f"StageParameters.{f.name}"
            if f.name == "dac_bits":
                object.__setattr__(self, f.name, as_count(self.dac_bits, field, 2, 32))
                continue
            value = as_scalar(getattr(self, f.name), field, finite=False)
            object.__setattr__(self, f.name, value)
            if not math.isfinite(value):
                raise ProblemError(f"StageParameters.{f.name}: must be finite, got {value}")
            if f.name in self._SIGNED:
                continue
            if f.name in self._NONNEG:
                if value < 0.0:
                    raise ProblemError(f"StageParameters.{f.name}: must be >= 0, got {value}")
            elif value <= 0.0:
                raise ProblemError(f"StageParameters.{f.name}: must be > 0, got {value}")
        for name in (
            "k_macro_curvature",
            "k_macro_asymmetry",
            "k_micro_curvature",
            "k_micro_asymmetry",
        ):
            if float(getattr(self, name)) >= 0.5:
                raise ProblemError(
                    f"StageParameters.{name}: must be < 0.5, got {getattr(self, name)}"
                )
        for name in ("k_macro_offset", "k_macro_slope", "k_micro_offset", "k_micro_slope"):
            if abs(float(getattr(self, name))) >= 0.25:
                raise ProblemError(
                    f"StageParameters.{name}: must lie in (-0.25, 0.25), got {getattr(self, name)}"
                )
        for coil in ("macro", "micro"):
            sigma = float(getattr(self, f"k_{coil}_saturation"))
            i_lim = self.current_limit(coil)
            if sigma * i_lim**2 >= 0.5:
                raise ProblemError(
                    f"StageParameters.k_{coil}_saturation: {sigma} 1/A² more than halves K at the "
                    f"{i_lim:.3g} A current limit (σ·I² must be < 0.5)"
                )
        if self.drive_drop >= min(self.supply_macro, self.supply_micro):
            raise ProblemError(
                f"StageParameters.drive_drop: {self.drive_drop} V leaves no voltage from the "
                f"supplies {self.supply_macro} V / {self.supply_micro} V"
            )

    def with_(self, **changes: float) -> StageParameters:
        """A copy with some real-valued fields changed (validated again).

        Parameters
        ----------
        **changes : float
            Field names and values.

        Returns
        -------
        StageParameters

        Raises
        ------
        ProblemError
            A changed value the fields' checks refuse.
        """
        return replace(self, **changes)  # type: ignore[arg-type]  # dac_bits is the one int

    def with_family(self, name: str) -> StageParameters:
        """A copy with the force-constant family ``name`` (``"fitted"`` or ``"stand_in_x5"``).

        Parameters
        ----------
        name : {"fitted", "stand_in_x5"}

        Returns
        -------
        StageParameters

        Raises
        ------
        ProblemError
            An unknown family.
        """
        if name == "fitted":
            defaults = StageParameters()
            keys = FORCE_CONSTANT_FAMILIES["stand_in_x5"]
            return self.with_(**{k: float(getattr(defaults, k)) for k in keys})
        if name not in FORCE_CONSTANT_FAMILIES:
            raise ProblemError(
                f"family: expected 'fitted' or one of {sorted(FORCE_CONSTANT_FAMILIES)}, got {name!r}"
            )
        return self.with_(**FORCE_CONSTANT_FAMILIES[name])

    @property
    def ts(self) -> float:
        """Sample period :math:`T_s = 1/f_s` [s]."""
        return 1.0 / self.sample_rate

    @property
    def dac_lsb(self) -> float:
        """DAC step :math:`V_{min} = V_{DAC}/2^{N_{bits}-1}` [V] (eq. 10)."""
        return self.dac_range / 2.0 ** (self.dac_bits - 1)

    @property
    def natural_frequency(self) -> float:
        """:math:`\\omega_n/2\\pi = \\sqrt{k_s/m}/2\\pi` [Hz] (eq. 21)."""
        return math.sqrt(self.stiffness / self.mass) / (2.0 * math.pi)

    def open_loop_resolution(self, coil: str) -> float:
        """Open-loop resolution of one coil [m] (eq. 12).

        .. math::

            X_{min} = V_{min}\\, g\\, \\bar K / k_s

        Parameters
        ----------
        coil : {"macro", "micro"}

        Returns
        -------
        float
            [m].

        Raises
        ------
        ProblemError
            An unknown coil.
        """
        if coil not in ("macro", "micro"):
            raise ProblemError(f"coil: expected 'macro' or 'micro', got {coil!r}")
        g, k = (self.g_macro, self.k_macro) if coil == "macro" else (self.g_micro, self.k_micro)
        return self.dac_lsb * g * k / self.stiffness

    def current_limit(self, coil: str) -> float:
        """Largest current the chain DAC → drive → supply can hold [A].

        .. math::

            I_{max} = \\min\\left(g V_{DAC} + i_0,\\; (V_s - V_i)/R\\right)

        (eq. 13 with :math:`V_{drop} \\ge 0`; the smaller of the two polarities of the DAC).

        Parameters
        ----------
        coil : {"macro", "micro"}

        Returns
        -------
        float
            [A].

        Raises
        ------
        ProblemError
            An unknown coil.
        """
        if coil == "macro":
            g, i0, vs, r = self.g_macro, self.i0_macro, self.supply_macro, self.r_macro
        elif coil == "micro":
            g, i0, vs, r = self.g_micro, self.i0_micro, self.supply_micro, self.r_micro
        else:
            raise ProblemError(f"coil: expected 'macro' or 'micro', got {coil!r}")
        return min(g * self.dac_range - abs(i0), (vs - self.drive_drop) / r)

    def coil_cutoff(self, coil: str) -> float:
        """Electrical cutoff :math:`F_c = R/(2\\pi L)` [Hz] (eq. 14).

        Parameters
        ----------
        coil : {"macro", "micro"}

        Returns
        -------
        float
            [Hz].

        Raises
        ------
        ProblemError
            An unknown coil.
        """
        if coil == "macro":
            return self.r_macro / (2.0 * math.pi * self.l_macro)
        if coil == "micro":
            return self.r_micro / (2.0 * math.pi * self.l_micro)
        raise ProblemError(f"coil: expected 'macro' or 'micro', got {coil!r}")

    def table(self) -> tuple[Param, ...]:
        """Every parameter with its unit and source, plus derived figures.

        Returns
        -------
        tuple of Param
        """
        out = [Param(f.name, float(getattr(self, f.name)), *_SOURCES[f.name]) for f in fields(self)]
        out += [
            Param(
                "flexure_stiffness_eq3",
                flexure_stiffness(count=3),
                "N/m",
                "[DERIVED] eq. 3 for three flexures (paper: 1836 N/m; FEA 1781, measured 1650)",
            ),
            Param(
                "natural_frequency",
                self.natural_frequency,
                "Hz",
                "[DERIVED] eq. 21 (paper: 21.78 Hz)",
            ),
            Param("dac_lsb", self.dac_lsb, "V", "[DERIVED] eq. 10"),
            Param(
                "resolution_macro",
                self.open_loop_resolution("macro"),
                "m",
                "[DERIVED] eq. 12 (paper: 1.04 µm measured open loop)",
            ),
            Param(
                "resolution_micro",
                self.open_loop_resolution("micro"),
                "m",
                "[DERIVED] eq. 12 (paper: 20 nm measured open loop)",
            ),
            Param(
                "current_limit_macro",
                self.current_limit("macro"),
                "A",
                "[DERIVED] min(DAC range × g, (48 − 8) V / R)",
            ),
            Param(
                "current_limit_micro",
                self.current_limit("micro"),
                "A",
                "[DERIVED] min(DAC range × g, (20 − 8) V / R)",
            ),
            Param(
                "cutoff_macro",
                self.coil_cutoff("macro"),
                "Hz",
                "[DERIVED] eq. 14 (paper: 1.787 kHz)",
            ),
            Param(
                "cutoff_micro",
                self.coil_cutoff("micro"),
                "Hz",
                "[DERIVED] eq. 14 with the 4 Ω resistor (paper: 8.686 kHz without it)",
            ),
        ]
        return tuple(out)
