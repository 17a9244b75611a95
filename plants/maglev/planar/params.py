"""Parameters of the HPPA-like 6-DOF planar actuator, all in one place.

The data sheet is ``shared/plant-parameters.md`` §3. The body text of the HPPA papers
could not be read, so the device counts are ``[RECOLLECTION]`` (84 coils, 24 active,
8.2 kg: unverified) and the rest ``[ESTIMATE]`` or ``[DERIVED]``; the tracking target
is ``[PAPER]`` (seed 000, section VI, its ref. [10]). This is an "HPPA-like" parameter
set, not the HPPA.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from allocator.errors import ProblemError

from ..._checks import as_count, as_scalar
from ..._params import Param
from ..first_harmonic import force_constants

__all__ = ["PlanarParameters"]

_PS = "plant-parameters §3.1"
_SOURCES: dict[str, tuple[str, str]] = {
    "tau": (
        "m",
        f"[RECOLLECTION] pole pitch 25 mm (= the same-class Sci. Rep. 15:13922 value; {_PS})",
    ),
    "turns": ("-", f"[ESTIMATE] 200 turns per coil ({_PS}); only N·B and N² enter"),
    "b_z": (
        "T",
        f"[DERIVED] effective Bz 0.43 T = surface 1.02 T × 0.90 bundle factor × 0.468 over 10 mm of coil height ({_PS})",
    ),
    "resistance": ("Ω", f"[ESTIMATE] 2.5 Ω per coil at 20 °C, +0.39 %/K ({_PS})"),
    "inductance": ("H", f"[ESTIMATE] 1.8 mH per coil ({_PS})"),
    "bundle_width": ("m", f"[ESTIMATE] 8.8 mm ≈ τn/2 ({_PS})"),
    "coil_height": ("m", f"[ESTIMATE] 10 mm ({_PS})"),
    "blocks_x": ("-", f"[ESTIMATE] 6 blocks along x of 3 parallel coils, 4.5τn square ({_PS})"),
    "blocks_y": (
        "-",
        f"[ESTIMATE] 5 blocks along y ({_PS}); with the two corner blocks removed, the [RECOLLECTION] 84 coils",
    ),
    "array_side": ("m", f"[ESTIMATE] magnet array 16τn = 283 mm square, in coil axes ({_PS})"),
    "remanence": (
        "T",
        f"[ESTIMATE] Br 1.3 T from the same-class machine ({_PS}); not used by the first-harmonic model",
    ),
    "magnet_height": (
        "m",
        f"[ESTIMATE] 7 mm from the same-class machine ({_PS}); not used by the first-harmonic model",
    ),
    "mass": ("kg", f"[RECOLLECTION] translator 8.2 kg ({_PS})"),
    "inertia_xx": ("kg·m²", f"[ESTIMATE] 0.055 kg·m² ({_PS})"),
    "inertia_yy": ("kg·m²", f"[ESTIMATE] 0.055 kg·m² ({_PS})"),
    "inertia_zz": ("kg·m²", f"[ESTIMATE] 0.109 kg·m² ({_PS})"),
    "com_height": ("m", f"[ESTIMATE] centre of mass 15 mm above the magnet face ({_PS})"),
    "gap": ("m", f"[ESTIMATE] nominal gap 1 mm (0.5-2 mm; seed 000 measured at 2 mm) ({_PS})"),
    "edge_margin": ("m", "[ESTIMATE] m_e = τn/2 inside the array edge (§3.3)"),
    "ramp": ("m", "[ESTIMATE] raised-cosine ramp over 1.5τn (§3.3)"),
    "peak_current": ("A", f"[ESTIMATE] ±10 A per amplifier, one per coil ({_PS})"),
    "supply_voltage": ("V", f"[ESTIMATE] ±50 V; at 1.4 m/s R·i ≈ 14 V, back-EMF ≈ 7 V ({_PS})"),
    "current_bandwidth": ("Hz", f"[ESTIMATE] current loop ≥ 1 kHz ({_PS})"),
    "sample_rate": ("Hz", f"[ESTIMATE] 4 kHz control rate (2-5 kHz) ({_PS})"),
    "max_rotation": (
        "rad",
        "[ESTIMATE] the pose-aware model's domain |rx|, |ry|, |rz| ≤ 20 mrad: it neglects the coil's tilt in the field (≈ 0.3 % force error per mrad of tilt, docs/planar.md)",
    ),
    "sigma_floor": (
        "N/A",
        "[ESTIMATE] least σ_min(S·Γ·D^½) accepted, S = diag(1, 1, 1, 2/a, 2/a, 2/a): 11 % of the in-stroke minimum at the nominal 1 mm gap (4.43 N/A), 56 % of it at the 10 mm the schedule covers (0.89 N/A), measured (docs/planar.md)",
    ),
}


@dataclass(frozen=True)
class PlanarParameters:
    """Parameters of the HPPA-like planar actuator (SI units; sources in :meth:`table`).

    Parameters
    ----------
    tau
        Pole pitch of the magnet array in its own axes [m]; :math:`\\tau_n = \\tau/\\sqrt2`.
    turns, b_z
        Turns per coil and the effective first-harmonic :math:`B_z` [T];
        :math:`B_{xy} = B_z/\\sqrt2` is derived (:attr:`b_xy`), exactly.
    resistance, inductance
        Per-coil R [Ω] and L [H].
    bundle_width, coil_height
        Coil bundle width and height [m] (the outer size is :math:`4.5\\tau_n \\times
        1.5\\tau_n`, the long sides :math:`4\\tau_n` long between end-bundle centres).
    blocks_x, blocks_y
        Stator blocks (:math:`4.5\\tau_n` square, 3 parallel coils each); orientation 0
        (long sides ∥ y) where ``I + J`` is even, and the corner blocks (0, 0) and
        (blocks_x − 1, blocks_y − 1) removed.
    array_side
        Side of the square magnet array in coil axes [m].
    remanence, magnet_height
        Magnet data (for a later true plant; the first-harmonic model uses ``b_z``).
    mass, inertia_xx, inertia_yy, inertia_zz, com_height
        Translator mass [kg], principal inertias [kg·m²] and the height of its centre of
        mass above the magnet face [m].
    gap
        Nominal gap above the coil plane [m].
    edge_margin, ramp
        The active window: full weight up to ``edge_margin`` inside the array edge, then
        a raised cosine over ``ramp`` [m] (§3.3).
    peak_current, supply_voltage, current_bandwidth, sample_rate
        Amplifier peak current [A], supply [V], current-loop bandwidth [Hz], control
        rate [Hz].
    max_rotation
        Largest |rx|, |ry|, |rz| of the model [rad].
    sigma_floor
        The schedule's floor on :math:`\\sigma_{min}(S\\Gamma D^{1/2})` [N/A].
    """

    tau: float = 0.025
    turns: float = 200.0
    b_z: float = 0.43
    resistance: float = 2.5
    inductance: float = 1.8e-3
    bundle_width: float = 8.8e-3
    coil_height: float = 10e-3
    blocks_x: int = 6
    blocks_y: int = 5
    array_side: float = 16 * 0.025 / math.sqrt(2.0)
    remanence: float = 1.3
    magnet_height: float = 7e-3
    mass: float = 8.2
    inertia_xx: float = 0.055
    inertia_yy: float = 0.055
    inertia_zz: float = 0.109
    com_height: float = 15e-3
    gap: float = 1e-3
    edge_margin: float = 0.5 * 0.025 / math.sqrt(2.0)
    ramp: float = 1.5 * 0.025 / math.sqrt(2.0)
    peak_current: float = 10.0
    supply_voltage: float = 50.0
    current_bandwidth: float = 1000.0
    sample_rate: float = 4000.0
    max_rotation: float = 0.02
    sigma_floor: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            field = f"PlanarParameters.{f.name}"
            if f.name in ("blocks_x", "blocks_y"):
                object.__setattr__(self, f.name, as_count(getattr(self, f.name), field, 2))
                continue
            value = as_scalar(getattr(self, f.name), field, finite=False)
            if not (math.isfinite(value) and value > 0.0):
                raise ProblemError(f"{field}: must be finite and > 0, got {value}")
            object.__setattr__(self, f.name, value)
        if self.max_rotation > 0.1:
            raise ProblemError(
                f"PlanarParameters.max_rotation: the pose-aware model holds for small angles "
                f"(<= 0.1 rad), got {self.max_rotation}"
            )
        inner = self.array_side / 2 - self.edge_margin
        if not inner > 3.0 * self.tau_n:
            raise ProblemError(
                f"PlanarParameters.edge_margin: {self.edge_margin} m leaves no full-weight "
                f"window inside an array of side {self.array_side} m"
            )
        if self.array_side > min(self.stator_size):
            raise ProblemError(
                f"PlanarParameters.array_side: {self.array_side} m exceeds the stator "
                f"{self.stator_size} m, so there is no stroke"
            )

    @property
    def tau_n(self) -> float:
        """Effective pole pitch in coil axes, :math:`\\tau/\\sqrt2` [m]."""
        return self.tau / math.sqrt(2.0)

    @property
    def lam(self) -> float:
        """Decay constant :math:`\\lambda = \\pi/\\tau_n` [1/m]."""
        return math.pi / self.tau_n

    @property
    def b_xy(self) -> float:
        """:math:`B_{xy} = B_z/\\sqrt2` [T], exactly (a pure first harmonic)."""
        return self.b_z / math.sqrt(2.0)

    @property
    def k(self) -> float:
        """Force constant at zero gap, :math:`4NB_z\\tau_n` [N/A]."""
        return force_constants(self.turns, self.b_z, self.b_xy, self.tau_n)[0]

    @property
    def k_z(self) -> float:
        """Vertical force constant at zero gap, :math:`4\\sqrt2 NB_{xy}\\tau_n` [N/A]."""
        return force_constants(self.turns, self.b_z, self.b_xy, self.tau_n)[1]

    @property
    def k_t(self) -> float:
        """Intrinsic torque constant at zero gap, :math:`2\\sqrt2 NB_{xy}\\tau_n^2` [N·m/A]."""
        return force_constants(self.turns, self.b_z, self.b_xy, self.tau_n)[2]

    @property
    def block_size(self) -> float:
        """Side of a stator block, :math:`4.5\\tau_n` [m]."""
        return 4.5 * self.tau_n

    @property
    def stator_size(self) -> tuple[float, float]:
        """Stator extent ``(x, y)`` [m]."""
        return (self.blocks_x * self.block_size, self.blocks_y * self.block_size)

    @property
    def n_coils(self) -> int:
        """Coils: three per block, two corner blocks removed."""
        return 3 * (self.blocks_x * self.blocks_y - 2)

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
        kg = math.exp(-self.lam * self.gap)
        out += [
            Param("tau_n", self.tau_n, "m", "[DERIVED] τ/√2"),
            Param("lam", self.lam, "1/m", "[DERIVED] π/τn"),
            Param(
                "b_xy", self.b_xy, "T", "[DERIVED] Bz/√2 exactly (the data sheet's 0.304 T rounded)"
            ),
            Param("k", self.k, "N/A", "[DERIVED] 4·N·Bz·τn at g = 0 (§3.2)"),
            Param("k_z", self.k_z, "N/A", "[DERIVED] 4·√2·N·Bxy·τn at g = 0 (§3.2), = k"),
            Param("k_t", self.k_t, "N·m/A", "[DERIVED] 2·√2·N·Bxy·τn² at g = 0 (§3.2)"),
            Param("k_at_gap", self.k * kg, "N/A", "[DERIVED] k·e^(−λg) at the nominal gap"),
            Param(
                "n_coils",
                float(self.n_coils),
                "-",
                "[DERIVED] 3·(blocks_x·blocks_y − 2) = 84, the [RECOLLECTION] count",
            ),
        ]
        return tuple(out)
