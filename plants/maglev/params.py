"""Parameters of the 3-DOF maglev linear actuator (seed 000), all in one place.

Table I of the paper could not be read (``shared/plant-parameters.md`` §0), so most values
are reasoned estimates. The tags are those of that file: ``[PAPER]`` stated in seed 000,
``[DERIVED]`` follows from paper facts by geometry/algebra, ``estimate:`` with its
reasoning. Only the products N·Bz, N·Bxy (force) and N² (R, L) matter to the model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from allocator.errors import ProblemError

from .._checks import as_count, as_scalar
from .._params import Param

__all__ = ["MaglevParameters"]

_SOURCES: dict[str, tuple[str, str]] = {
    "tau": (
        "m",
        "[DERIVED] pole pitch 30 mm: the only τ for which 9·τ/√2 ≈ 191 mm, the paper's stroke (plant-parameters §2.2(1))",
    ),
    "n_coils": ("-", "[PAPER] ten stator coils (section II)"),
    "turns": ("-", "estimate: 200 turns (plant-parameters §2.3); only N·B and N² enter"),
    "b_z": (
        "T",
        "estimate: effective Bz 0.49 T = Bz,11 1.05 T × 0.900 bundle factor × 0.522 coil-height average (plant-parameters §2.3, range 0.41-0.56)",
    ),
    "b_xy": ("T", "estimate: Bz/√2 for a pure first harmonic (plant-parameters §2.3: ≈ 0.35 T)"),
    "resistance": (
        "Ω",
        "estimate: ρ_Cu·N²·l_turn/(fill·c_w·h_c) ≈ 2.5 Ω at 20 °C (plant-parameters §2.3)",
    ),
    "inductance": (
        "H",
        "estimate: 2.3 mH air-core filament (Neumann) calculation, L/R ≈ 0.9 ms (plant-parameters §2.3)",
    ),
    "mass": (
        "kg",
        "estimate: 2.5 kg = magnets 1.7 + carrier 0.5 + sensor targets 0.3 (plant-parameters §2.3)",
    ),
    "inertia_yy": ("kg·m²", "estimate: m·(L² + t²)/12 ≈ 0.011 kg·m² (plant-parameters §2.3)"),
    "com_height": (
        "m",
        "estimate: centre of mass 8.3 mm above the magnet underside: (1.7 kg·5 mm + 0.5 kg·12.5 mm + 0.3 kg·20 mm)/2.5 kg for 10 mm magnets, a 5 mm carrier and targets on top",
    ),
    "force_depth": (
        "m",
        "estimate: 5.26 mm below the coil top, where the first-harmonic force acts for the torque (virtual work): the centroid of the e^(−λz) force density over a 10 mm coil height, 1/λ − h·e^(−λh)/(1 − e^(−λh)) = 3.81 mm, plus the couple of Fz across a 0.5·τn bundle, 1/λ − (c_w/2)·cot(λc_w/2) = τn(1/π − 1/4) = 1.45 mm",
    ),
    "array_length": (
        "m",
        "estimate: 223 mm ≈ 7 coil pitches, consistent with 'good up to 7 active coils' (plant-parameters §2.2(5))",
    ),
    "peak_current": (
        "A",
        "estimate: ±10 A peak amplifier channel (plant-parameters §2.3, amplifiers)",
    ),
    "supply_voltage": (
        "V",
        "estimate: ±50 V supply, covers R·I 25 V, back-EMF ≈ 7 V at 1 m/s and ≈ 11 A/ms slew (plant-parameters §2.3)",
    ),
    "current_bandwidth": (
        "Hz",
        "estimate: current-loop bandwidth ≥ 1 kHz (plant-parameters §2.3, amplifiers)",
    ),
    "sample_rate": (
        "Hz",
        "estimate: 4 kHz controller rate, typical dSPACE of 2005-2008 (plant-parameters §2.3)",
    ),
    "clearance": (
        "m",
        "[PAPER] mechanical clearance of the commutation experiment, 2 mm (section V)",
    ),
}


@dataclass(frozen=True)
class MaglevParameters:
    """Parameters of the linear maglev actuator (SI units; sources in :meth:`table`).

    Parameters
    ----------
    tau
        Pole pitch of the magnet array in its own frame [m]; :math:`\\tau_n = \\tau/\\sqrt2`.
    n_coils
        Stator coils, pitch :math:`3/2\\,\\tau_n`, origin between the middle two.
    turns, b_z, b_xy
        Turns per coil and effective first-harmonic flux densities [T] of eq. 3.
    resistance, inductance
        Per-coil R [Ω] and L [H].
    mass, inertia_yy
        Translator mass [kg] and pitch inertia [kg·m²].
    com_height
        Height of the centre of mass above the magnet underside [m].
    force_depth
        Depth of the coil force plane below the coil top [m]. The torque arm of eq. 4 is
        ``force_depth + pz + com_height``.
    array_length
        Length of the magnet array along x [m] (used by the true plant).
    peak_current, supply_voltage, current_bandwidth, sample_rate
        Amplifier peak current [A], supply [V], current-loop bandwidth [Hz] and the
        controller sample rate [Hz].
    clearance
        Mechanical clearance of the paper's experiment [m].
    """

    tau: float = 0.030
    n_coils: int = 10
    turns: float = 200.0
    b_z: float = 0.49
    b_xy: float = 0.49 / math.sqrt(2.0)
    resistance: float = 2.5
    inductance: float = 2.3e-3
    mass: float = 2.5
    inertia_yy: float = 0.011
    com_height: float = 8.3e-3
    force_depth: float = 5.26e-3
    array_length: float = 0.223
    peak_current: float = 10.0
    supply_voltage: float = 50.0
    current_bandwidth: float = 1000.0
    sample_rate: float = 4000.0
    clearance: float = 2e-3

    def __post_init__(self) -> None:
        for f in fields(self):
            field = f"MaglevParameters.{f.name}"
            if f.name == "n_coils":
                object.__setattr__(self, f.name, as_count(self.n_coils, field, 2))
                continue
            value = as_scalar(getattr(self, f.name), field, finite=False)
            if not (math.isfinite(value) and value > 0.0):
                raise ProblemError(f"{field}: must be finite and > 0, got {value}")
            object.__setattr__(self, f.name, value)
        if self.n_coils % 2:
            raise ProblemError(f"MaglevParameters.n_coils: must be even, got {self.n_coils}")

    @property
    def tau_n(self) -> float:
        """Effective pole pitch after the 45° rotation, :math:`\\tau/\\sqrt2` [m]."""
        return self.tau / math.sqrt(2.0)

    @property
    def lam(self) -> float:
        """Decay constant :math:`\\lambda = \\pi/\\tau_n` [1/m]."""
        return math.pi / self.tau_n

    @property
    def coil_pitch(self) -> float:
        """Coil pitch :math:`3/2\\,\\tau_n` [m] (270° electrical)."""
        return 1.5 * self.tau_n

    @property
    def k_x(self) -> float:
        """Peak Fx constant at zero clearance, :math:`4 N B_z \\tau_n` [N/A] (eq. 3)."""
        return 4.0 * self.turns * self.b_z * self.tau_n

    @property
    def k_z(self) -> float:
        """Peak Fz constant at zero clearance, :math:`4\\sqrt2 N B_{xy} \\tau_n` [N/A] (eq. 3)."""
        return 4.0 * math.sqrt(2.0) * self.turns * self.b_xy * self.tau_n

    def table(self) -> tuple[Param, ...]:
        """Every parameter with its unit and source.

        Returns
        -------
        tuple of Param
        """
        out = []
        for f in fields(self):
            unit, src = _SOURCES[f.name]
            out.append(Param(f.name, float(getattr(self, f.name)), unit, src))
        out.append(Param("tau_n", self.tau_n, "m", "[DERIVED] τ/√2"))
        out.append(Param("k_x", self.k_x, "N/A", "[DERIVED] 4·N·Bz·τn, eq. 3 at pz = 0"))
        out.append(Param("k_z", self.k_z, "N/A", "[DERIVED] 4·√2·N·Bxy·τn, eq. 3 at pz = 0"))
        return tuple(out)
