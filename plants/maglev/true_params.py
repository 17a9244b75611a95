"""Parameters of the true maglev actuator and its tolerances.

The true plant (:mod:`plants.maglev.true`) shares the device data of
:class:`~plants.maglev.params.MaglevParameters` and adds what the commutation model leaves
out: the magnet height, the coil cross-section, the finite array, the higher spatial
harmonics and the manufacturing tolerances. Tags as in ``shared/plant-parameters.md``:
``[PAPER]``, ``[DERIVED]``, ``[ESTIMATE]`` (with the reasoning), ``[CHOICE]`` for numerical
settings that are not device data.

:class:`TrueMaglevParameters` and :class:`Tolerances` live in :mod:`plants.maglev.true_device`
and are re-exported here; this module holds the imperfections outside every model's family
(:class:`Imperfections`, :class:`ThermalModel`, :class:`ImperfectionDraw`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from allocator.arrays import FloatArray
from allocator.errors import ProblemError

from .._params import Param
from .params import MaglevParameters
from .true_device import Tolerances, TrueMaglevParameters

__all__ = [
    "CELL_ARM",
    "IMPERFECTIONS",
    "ImperfectionDraw",
    "Imperfections",
    "ThermalModel",
    "Tolerances",
    "TrueMaglevParameters",
    "magnet_segments",
]

# ---- imperfections outside every model's family (issue 24) --------------------------------

_IMPERFECTION_SOURCES: dict[str, tuple[str, str]] = {
    "shape_std": (
        "-",
        "[ESTIMATE] 3 % (1σ) per-coil relative error of the bundle width and of the coil "
        "height: hand-wound coils of 10 mm bundles whose wire layers pack to ±0.3 mm "
        "(one wire diameter of a 0.5 mm wire, half of it per side), issue 24's default",
    ),
    "length_std": (
        "-",
        "[ESTIMATE] 1 % (1σ) per-coil effective length error: the end turns' shape and the "
        "potting of a 85 mm long side vary by about 1 mm",
    ),
    "pitch_std": (
        "m",
        "[ESTIMATE] 0.1 mm (1σ) per-coil error of the bundle-centre spacing (winding pitch) "
        "of a former-wound coil",
    ),
    "cell_gain_std": (
        "-",
        "[ESTIMATE] 0.5 % (1σ) per-channel gain error of a 6-axis strain-gauge load cell "
        "used with its factory calibration (typical 0.5-1 % of full scale), issue 24's "
        "default",
    ),
    "cell_crosstalk_std": (
        "-",
        "[ESTIMATE] 0.5 % (1σ) off-diagonal crosstalk between Fx and Fz (and, times a "
        "10 mm arm, from each force into Ty): the 1-2 % crosstalk datasheets quote, "
        "half of it after the factory decoupling matrix; issue 24's default",
    ),
    "cell_drift_std": (
        "N",
        "[ESTIMATE] 10 mN (1σ) zero drift of each force channel over the whole sweep "
        "campaign (hours; a few mK of temperature on a 0.02 N-noise cell); Ty drifts by "
        "this times 10 mm",
    ),
    "clearance_ref_std": (
        "m",
        "[ESTIMATE] 20 µm (1σ) error of the clearance reference of the sweeps (the zero of "
        "the z stage set against a shim or by eye), issue 24's default",
    ),
    "position_noise_std": (
        "m",
        "[ESTIMATE] 2 µm (1σ) random positioning error of the sweep axis per position "
        "(a ball-screw H-drive with a rotary encoder)",
    ),
    "position_scale_std": (
        "-",
        "[ESTIMATE] 100 ppm (1σ) scale error of the sweep axis (lead error of a C5 ball screw, "
        "thermal expansion of the frame)",
    ),
    "sweep_tilt_std": (
        "rad",
        "[ESTIMATE] 50 µrad (1σ) constant tilt θ of the translator in the sweep fixture "
        "(levelled to 0.05 mm/m)",
    ),
    "amp_gain_drift_std": (
        "-",
        "[ESTIMATE] 0.05 % (1σ) amplifier gain change between the calibration and operation "
        "(current-sense shunt tempco 25 ppm/K over 20 K of amplifier warm-up)",
    ),
    "amp_offset_drift_std": (
        "A",
        "[ESTIMATE] 2 mA (1σ) amplifier offset change between calibration and operation "
        "(10 µV/K op-amp offset drift on a 0.1 Ω shunt over 20 K of warm-up)",
    ),
    "magnet_remanence_std": (
        "-",
        "[ESTIMATE] 1 % (1σ) relative remanence error of each magnet segment: sintered NdFeB "
        "of one grade is sold to ±2-3 % of Br batch to batch, ±1 % within a sorted batch; "
        "the 2-D field model has one magnet per x segment, so the errors are not averaged "
        "over the magnets along a coil's length (an upper estimate)",
    ),
    "magnet_angle_std": (
        "rad",
        "[ESTIMATE] 1° (17.5 mrad, 1σ) error of each segment's magnetisation direction: "
        "the ±1-3° direction tolerance magnet makers quote, plus the segment's placement "
        "in the array",
    ),
    "ambient_temperature_std": (
        "K",
        "[ESTIMATE] 1 K (1σ) magnet-array temperature in operation minus during the sweeps "
        "from the lab's ambient (an air-conditioned lab holds about ±1 K over a day)",
    ),
    "coil_heating": (
        "-",
        "[CHOICE] multiplier of the coil losses of the thermal model (1: the operating "
        "current of ThermalModel; 0 switches the heating off; the sweep's level multiplies "
        "it like a σ)",
    ),
}

#: The imperfections, each with its own switch, and the σ fields each one scales.
IMPERFECTIONS: dict[str, tuple[str, ...]] = {
    "coil_shape": ("shape_std", "length_std", "pitch_std"),
    "load_cell_gain": ("cell_gain_std",),
    "load_cell_crosstalk": ("cell_crosstalk_std",),
    "load_cell_drift": ("cell_drift_std",),
    "clearance_reference": ("clearance_ref_std",),
    "sweep_position": ("position_noise_std", "position_scale_std"),
    "sweep_tilt": ("sweep_tilt_std",),
    "amplifier_drift": ("amp_gain_drift_std", "amp_offset_drift_std"),
    "magnet_array": ("magnet_remanence_std", "magnet_angle_std"),
    "temperature": ("ambient_temperature_std", "coil_heating"),
}
#: Arm [m] that turns a force-channel crosstalk or drift into the Ty channel's [N·m].
CELL_ARM = 0.01


@dataclass(frozen=True)
class Imperfections:
    """Spreads of the imperfections no commutation model contains, each switchable.

    Every σ has a unit and an estimate (:meth:`table`). ``Imperfections()`` is the
    default magnitude of each; :meth:`none` switches all off (the in-family plant:
    the model's own family, docs/true_plant.md), :meth:`only` keeps one, :meth:`scaled` multiplies every σ
    (the sweep's level).

    Parameters
    ----------
    shape_std, length_std
        Per-coil relative errors (1σ) of bundle width and coil height, and of the
        effective length [-].
    pitch_std
        Per-coil error of the bundle-centre spacing [m].
    cell_gain_std, cell_crosstalk_std
        Load-cell channel gain errors and off-diagonal crosstalk [-].
    cell_drift_std
        Load-cell zero drift over the sweep campaign, per force channel [N].
    clearance_ref_std
        Error of the clearance reference of the sweeps [m].
    position_noise_std, position_scale_std
        Sweep-axis random positioning error [m] and scale error [-].
    sweep_tilt_std
        Tilt θ of the translator during the sweeps [rad].
    amp_gain_drift_std, amp_offset_drift_std
        Amplifier gain [-] and offset [A] changes between calibration and operation.
    magnet_remanence_std, magnet_angle_std
        Per-segment relative remanence error [-] and magnetisation-angle error [rad] of
        the magnet array (they move with the translator).
    ambient_temperature_std
        The magnets' temperature in operation minus during the sweeps, from the ambient [K].
    coil_heating
        Multiplier of the coil losses of :class:`ThermalModel` [-] (the deterministic
        heating of the magnets by the coils in operation).
    """

    shape_std: float = 0.03
    length_std: float = 0.01
    pitch_std: float = 0.1e-3
    cell_gain_std: float = 0.005
    cell_crosstalk_std: float = 0.005
    cell_drift_std: float = 0.01
    clearance_ref_std: float = 20e-6
    position_noise_std: float = 2e-6
    position_scale_std: float = 100e-6
    sweep_tilt_std: float = 50e-6
    amp_gain_drift_std: float = 0.0005
    amp_offset_drift_std: float = 0.002
    magnet_remanence_std: float = 0.01
    magnet_angle_std: float = math.radians(1.0)
    ambient_temperature_std: float = 1.0
    coil_heating: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float | np.integer | np.floating)
                or not (math.isfinite(v) and v >= 0)
            ):
                raise ProblemError(f"Imperfections.{f.name}: must be finite and >= 0, got {v!r}")
            object.__setattr__(self, f.name, float(v))
        if self.shape_std > 0.2 or self.length_std > 0.2:
            raise ProblemError(
                f"Imperfections.shape_std/length_std: at most 0.2 (the tables are linearised "
                f"in the shape), got {self.shape_std}, {self.length_std}"
            )

    @classmethod
    def none(cls) -> Imperfections:
        """Every imperfection switched off.

        Returns
        -------
        Imperfections
        """
        return cls(**{f.name: 0.0 for f in fields(cls)})

    @classmethod
    def only(cls, name: str, base: Imperfections | None = None) -> Imperfections:
        """Only imperfection ``name`` (a key of :data:`IMPERFECTIONS`) at ``base``'s σ.

        Parameters
        ----------
        name : str
            A key of :data:`IMPERFECTIONS`.
        base : Imperfections, optional
            Where the σ comes from (default: the defaults).

        Returns
        -------
        Imperfections

        Raises
        ------
        ProblemError
            An unknown name.
        """
        if name not in IMPERFECTIONS:
            raise ProblemError(
                f"imperfection: expected one of {tuple(IMPERFECTIONS)}, got {name!r}"
            )
        src = base if base is not None else cls()
        keep = IMPERFECTIONS[name]
        return cls(**{f.name: getattr(src, f.name) if f.name in keep else 0.0 for f in fields(cls)})

    def scaled(self, level: float) -> Imperfections:
        """Every σ times ``level`` (>= 0).

        Parameters
        ----------
        level : float
            >= 0.

        Returns
        -------
        Imperfections

        Raises
        ------
        ProblemError
            ``level`` not finite and >= 0.
        """
        if not (math.isfinite(level) and level >= 0):
            raise ProblemError(f"level: must be finite and >= 0, got {level!r}")
        return Imperfections(**{f.name: getattr(self, f.name) * level for f in fields(self)})

    def active(self) -> tuple[str, ...]:
        """The imperfections with a nonzero σ.

        Returns
        -------
        tuple of str
        """
        return tuple(
            k for k, names in IMPERFECTIONS.items() if any(getattr(self, n) for n in names)
        )

    def table(self) -> tuple[Param, ...]:
        """Every σ with its unit and source.

        Returns
        -------
        tuple of Param
        """
        return tuple(
            Param(f.name, float(getattr(self, f.name)), *_IMPERFECTION_SOURCES[f.name])
            for f in fields(self)
        )


_THERMAL_SOURCES: dict[str, tuple[str, str]] = {
    "remanence_coefficient": (
        "1/K",
        "[ESTIMATE] -0.11 %/K reversible temperature coefficient of Br, the middle of "
        "sintered NdFeB's -0.10 to -0.12 %/K (magnet makers' datasheets; issue 24)",
    ),
    "copper_coefficient": (
        "1/K",
        "[DERIVED] +0.39 %/K, copper's resistance coefficient near 20 °C (0.00393/K of the "
        "annealed-copper standard, IEC 60028; plant-parameters §2.3)",
    ),
    "thermal_resistance": (
        "K/W",
        "[ESTIMATE] 2 K/W from a coil to the stator plate's ambient: a potted 85 × 32 mm coil "
        "glued to an aluminium plate (about 1 K/W through 1 mm of epoxy over its footprint, "
        "the same again from the plate to the air)",
    ),
    "magnet_coupling": (
        "-",
        "[ESTIMATE] 0.25 of the coils' temperature rise reaches the translator's magnets at "
        "steady state: heat crosses the 2 mm air gap by conduction and radiation while the "
        "translator loses it to the air from its whole surface",
    ),
    "operating_current": (
        "A",
        "[DERIVED] 0.6 A RMS per active coil in operation: the nominal model's currents for "
        "the §V demand (10 N, 10 N, 0) over the 5-coil stroke are 0.48-0.67 A RMS on the "
        "central coils (measured with LinearMaglevActuator().plan(5))",
    ),
}


@dataclass(frozen=True)
class ThermalModel:
    r"""The magnets' temperature in operation: coil losses and a gap coupling.

    A coil carrying the RMS current :math:`I` loses :math:`P = I^2 R_{20}(1 + \alpha_{Cu}
    \Delta T_c)`; through the thermal resistance :math:`R_{th}` it settles at

    .. math::

        \Delta T_c = \frac{R_{th} I^2 R_{20}}{1 - \alpha_{Cu} R_{th} I^2 R_{20}},

    (the copper's resistance rising with its temperature, a fixed point), and the magnets
    above it at :math:`\Delta T_m = \kappa\,\Delta T_c`. Their remanence, and so every
    coil's Γ, scales by :math:`1 + \alpha_{Br}\Delta T_m`. The amplifiers drive current,
    so the copper's resistance changes the loss and the voltage headroom, not the force;
    the coil's thermal expansion (17 ppm/K of copper over a few K) is neglected. The
    sweeps run one coil at a time at 2 A for about a second per position step: their
    heating is taken as zero (the reference temperature).

    Parameters
    ----------
    remanence_coefficient
        :math:`\alpha_{Br}` [1/K].
    copper_coefficient
        :math:`\alpha_{Cu}` [1/K].
    thermal_resistance
        :math:`R_{th}`, coil to ambient [K/W].
    magnet_coupling
        :math:`\kappa`, the fraction of the coils' rise the magnets reach [-].
    operating_current
        :math:`I`, RMS current of an active coil in operation [A].
    resistance
        :math:`R_{20}` [Ω] (the device's, :class:`~plants.maglev.params.MaglevParameters`).
    """

    remanence_coefficient: float = -0.0011
    copper_coefficient: float = 0.0039
    thermal_resistance: float = 2.0
    magnet_coupling: float = 0.25
    operating_current: float = 0.6
    resistance: float = MaglevParameters().resistance

    def __post_init__(self) -> None:
        for f in fields(self):
            v = float(getattr(self, f.name))
            if not math.isfinite(v):
                raise ProblemError(f"ThermalModel.{f.name}: must be finite, got {v}")
            if f.name != "remanence_coefficient" and v < 0:
                raise ProblemError(f"ThermalModel.{f.name}: must be >= 0, got {v}")

    def coil_rise(self, heating: float = 1.0) -> float:
        r"""Steady coil temperature rise [K] at ``heating`` times the operating loss.

        With :math:`P_{20} = h\,I^2 R_{20}` (``heating`` :math:`h`), the fixed point of
        :math:`\Delta T_c = R_{th} P_{20}(1 + \alpha_{Cu}\Delta T_c)`:

        .. math::

            \Delta T_c = \frac{R_{th} P_{20}}{1 - \alpha_{Cu} R_{th} P_{20}} .

        Parameters
        ----------
        heating : float, optional
            The loss as a multiple of the operating one, :math:`I^2 R_{20}` [-]
            (1: :attr:`operating_current` in every active coil; 0: none).

        Returns
        -------
        float
            :math:`\Delta T_c` [K] above the ambient.

        Raises
        ------
        ProblemError
            Thermal runaway: :math:`\alpha_{Cu} R_{th} P_{20} \ge 1` (no fixed point).
        """
        p20 = heating * self.operating_current**2 * self.resistance
        loop = self.copper_coefficient * self.thermal_resistance * p20
        if loop >= 1.0:
            raise ProblemError(
                f"ThermalModel: thermal runaway (α_Cu R_th P = {loop:.3g} >= 1) at heating "
                f"{heating}"
            )
        return self.thermal_resistance * p20 / (1.0 - loop)

    def magnet_rise(self, heating: float = 1.0) -> float:
        r"""Steady magnet temperature rise [K] from the coils.

        :math:`\Delta T_m = \kappa\,\Delta T_c` (:meth:`coil_rise`).

        Parameters
        ----------
        heating : float, optional
            The coils' loss as a multiple of the operating one [-] (see :meth:`coil_rise`).

        Returns
        -------
        float
            :math:`\Delta T_m` [K] above the ambient.

        Raises
        ------
        ProblemError
            Thermal runaway (from :meth:`coil_rise`).
        """
        return self.magnet_coupling * self.coil_rise(heating)

    def table(self) -> tuple[Param, ...]:
        """Every constant with its unit and source (``resistance``: the device's).

        Returns
        -------
        tuple of Param
            One entry per field, in field order: name, value, unit and source.
        """
        out = []
        for f in fields(self):
            unit, src = _THERMAL_SOURCES.get(
                f.name, ("Ω", "the device's coil resistance (MaglevParameters.resistance)")
            )
            out.append(Param(f.name, float(getattr(self, f.name)), unit, src))
        return tuple(out)


def magnet_segments(tp: TrueMaglevParameters) -> int:
    """Magnet segments of the array: a Halbach array of two segments per pole pitch τn.

    Parameters
    ----------
    tp : TrueMaglevParameters
        The device (``tp.base.array_length`` :math:`L` and ``tp.base.tau_n``
        :math:`\\tau_n`, both [m]).

    Returns
    -------
    int
        :math:`S = \\max(1, \\mathrm{round}(2L/\\tau_n))` [-].
    """
    return max(1, round(tp.base.array_length / (0.5 * tp.base.tau_n)))


def _stream(seed: int, name: str) -> np.random.Generator:
    """An independent generator per (seed, imperfection): one switch never moves another."""
    return np.random.default_rng([int(seed), 24, *name.encode()])


@dataclass(frozen=True)
class ImperfectionDraw:
    """One seeded draw of :class:`Imperfections` (what the lab and the actuator really are).

    Parameters
    ----------
    spreads
        The σ's drawn from.
    shape
        Per coil (N, 4): relative bundle width, relative coil height, relative effective
        length and absolute pitch errors [-, -, -, m].
    cell_matrix
        The load cell's reading of a true ``[Fx, Fz, Ty]``, (3, 3): identity plus gain
        errors on the diagonal, crosstalk off it (Ty rows and columns through
        :data:`CELL_ARM`).
    cell_drift
        Zero drift of ``[Fx, Fz, Ty]`` at the end of the campaign [N, N, N·m] (linear in
        the reading's index from 0).
    clearance_error
        True minus indicated clearance of the sweeps [m].
    position_scale
        Relative scale error of the sweep axis [-].
    position_noise
        Generator seed of the per-position error (drawn per position by :meth:`position`).
    sweep_tilt
        θ of the translator during the sweeps [rad].
    amp_gain_drift, amp_offset_drift
        Per coil, operating minus calibration-time gain [-] and offset [A].
    magnet_remanence, magnet_angle
        Per magnet segment (S,), relative remanence error [-] and magnetisation-angle
        error [rad] (segment 0 at the array's −x end).
    magnet_temperature
        The magnets' temperature in operation minus during the sweeps [K]: the coils'
        heating (:class:`ThermalModel`) plus the ambient's change.
    thermal
        The thermal model used.
    """

    spreads: Imperfections
    shape: FloatArray
    cell_matrix: FloatArray
    cell_drift: FloatArray
    clearance_error: float
    position_scale: float
    position_noise: int
    sweep_tilt: float
    amp_gain_drift: FloatArray
    amp_offset_drift: FloatArray
    magnet_remanence: FloatArray = field(default_factory=lambda: np.zeros(0))
    magnet_angle: FloatArray = field(default_factory=lambda: np.zeros(0))
    magnet_temperature: float = 0.0
    thermal: ThermalModel = field(default_factory=lambda: ThermalModel())

    @classmethod
    def draw(
        cls,
        spreads: Imperfections,
        n_coils: int,
        seed: int,
        segments: int | None = None,
        thermal: ThermalModel | None = None,
    ) -> ImperfectionDraw:
        """Normal draws, one independent stream per imperfection (deterministic in seed).

        ``segments`` is the array's magnet count (default: :func:`magnet_segments` of the
        default device); ``thermal`` the thermal model (default :class:`ThermalModel`).

        Parameters
        ----------
        spreads : Imperfections
            The 1σ of each imperfection.
        n_coils : int
        seed : int
        segments : int, optional
            The array's magnet count.
        thermal : ThermalModel, optional
            The thermal model.

        Returns
        -------
        ImperfectionDraw
        """
        s = spreads
        r = _stream(seed, "coil_shape")
        shape = r.normal(0.0, 1.0, (n_coils, 4)) * np.array(
            [s.shape_std, s.shape_std, s.length_std, s.pitch_std]
        )
        c = np.eye(3)
        c[np.diag_indices(3)] += _stream(seed, "load_cell_gain").normal(0.0, s.cell_gain_std, 3)
        x = _stream(seed, "load_cell_crosstalk").normal(0.0, s.cell_crosstalk_std, 6)
        c[0, 1], c[1, 0] = x[0], x[1]
        c[2, 0], c[2, 1] = x[2] * CELL_ARM, x[3] * CELL_ARM
        c[0, 2], c[1, 2] = x[4] / CELL_ARM, x[5] / CELL_ARM
        d = _stream(seed, "load_cell_drift").normal(0.0, s.cell_drift_std, 3) * np.array(
            [1.0, 1.0, CELL_ARM]
        )
        clr = float(_stream(seed, "clearance_reference").normal(0.0, s.clearance_ref_std))
        rp = _stream(seed, "sweep_position")
        scale = float(rp.normal(0.0, s.position_scale_std))
        noise_seed = int(rp.integers(0, 2**31))
        tilt = float(_stream(seed, "sweep_tilt").normal(0.0, s.sweep_tilt_std))
        ra = _stream(seed, "amplifier_drift")
        gd = ra.normal(0.0, s.amp_gain_drift_std, n_coils)
        od = ra.normal(0.0, s.amp_offset_drift_std, n_coils)
        n_seg = magnet_segments(TrueMaglevParameters()) if segments is None else int(segments)
        rm = _stream(seed, "magnet_array")
        rem = rm.normal(0.0, s.magnet_remanence_std, n_seg)
        ang = rm.normal(0.0, s.magnet_angle_std, n_seg)
        th = thermal if thermal is not None else ThermalModel()
        heat = th.magnet_rise(s.coil_heating) if s.coil_heating else 0.0
        temp = heat + float(_stream(seed, "temperature").normal(0.0, s.ambient_temperature_std))
        return cls(s, shape, c, d, clr, scale, noise_seed, tilt, gd, od, rem, ang, temp, th)

    @property
    def remanence_scale(self) -> float:
        r"""Every coil's Γ in operation over Γ during the sweeps.

        :math:`1 + \alpha_{Br}\Delta T_m` (1 without the temperature imperfection).
        """
        return 1.0 + self.thermal.remanence_coefficient * self.magnet_temperature

    def position(self, px: FloatArray) -> FloatArray:
        """True sweep-axis positions for indicated ``px`` [m] (scale and random error).

        Parameters
        ----------
        px : ndarray
            Indicated positions [m].

        Returns
        -------
        ndarray
            True positions [m].
        """
        x = np.asarray(px, dtype=np.float64)
        out = x * (1.0 + self.position_scale)
        if self.spreads.position_noise_std:
            rng = np.random.default_rng(self.position_noise)
            out = out + rng.normal(0.0, self.spreads.position_noise_std, x.shape)
        return np.asarray(out, dtype=np.float64)

    def read(self, wrench: FloatArray, fraction: FloatArray) -> FloatArray:
        """What the load cell indicates for true wrenches (k, 3) read at campaign
        ``fraction`` in [0, 1] (k,): ``C w + fraction · drift``.

        Parameters
        ----------
        wrench : ndarray, shape (k, 3)
            True wrenches [N, N, N·m].
        fraction : ndarray, shape (k,)
            Where in the campaign each reading is taken, in [0, 1].

        Returns
        -------
        ndarray, shape (k, 3)
            The indicated wrenches.
        """
        w = np.asarray(wrench, dtype=np.float64)
        indicated = np.einsum("ij,kj->ki", self.cell_matrix, w)  # einsum: no threaded BLAS
        return np.asarray(indicated + np.outer(fraction, self.cell_drift))
