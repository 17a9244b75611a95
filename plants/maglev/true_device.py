"""The true maglev device's parameters and its manufacturing tolerances.

:class:`TrueMaglevParameters` (what the true plant adds to
:class:`~plants.maglev.params.MaglevParameters`: the magnet height, the coil cross-section,
the finite array, the higher spatial harmonics) and :class:`Tolerances` (one seeded draw of
the coil placement and amplifier errors). Tags as in ``shared/plant-parameters.md``. Import
them from :mod:`plants.maglev.true_params`, which adds the imperfections outside every
model's family.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from allocator.arrays import FloatArray
from allocator.errors import ProblemError

from .._params import Param
from .params import MaglevParameters

__all__ = ["Tolerances", "TrueMaglevParameters"]

_SOURCES: dict[str, tuple[str, str]] = {
    "magnet_height": (
        "m",
        "[ESTIMATE] 10 mm, 0.25-0.33·τ where the (1 − e^(−√2πh/τ)) gain flattens "
        "(plant-parameters §2.3)",
    ),
    "coil_height": ("m", "[ESTIMATE] 10 mm (plant-parameters §2.3)"),
    "bundle_width": (
        "m",
        "[DERIVED]/[ESTIMATE] 0.5·τn = 10.6 mm: coils side by side at 1.5·τn, bundle centres "
        "τn apart (plant-parameters §2.2(4))",
    ),
    "active_length": (
        "m",
        "[DERIVED] 4·τn = 84.9 mm between end-bundle centres, reading A of plant-parameters "
        "§2.2(3); with it the y-waves of the 2-D array integrate to zero",
    ),
    "harmonic_3": (
        "-",
        "[ESTIMATE] 3rd x-harmonic of the underside Bz over the 1st, chosen so that each coil's "
        "force carries ≈ 2 % 3rd harmonic at 2 mm, the 'few %' of plant-parameters §2.3 (its "
        "(3,1)/(1,3) harmonics are ≈ 14 % after the height average; an ideal 4·τn coil cancels "
        "them along its length, real end turns and length tolerances do not)",
    ),
    "harmonic_5": (
        "-",
        "[ESTIMATE] 5th x-harmonic of the underside Bz over the 1st, between a 2-D "
        "checkerboard's (5,5) term (≈ 0.03) and a 4-segment Halbach's strong-side 5th (≈ 0.26); "
        "≈ 0.16 % per-coil force at 2 mm",
    ),
    "coil_offset_std": (
        "m",
        "[ESTIMATE] 0.15 mm (1σ) coil-centre placement error: hand-wound, potted coils "
        "positioned on a stator plate; the paper calibrates them (section V)",
    ),
    "amp_offset_std": (
        "A",
        "[ESTIMATE] 20 mA (1σ) amplifier current offset, 0.2 % of the ±10 A range; the paper "
        "calibrates them (section V)",
    ),
    "amp_gain_std": (
        "-",
        "[ESTIMATE] 1 % (1σ) amplifier transconductance gain error (shunt and DAC tolerances)",
    ),
    "gap_min": ("m", "[CHOICE] lower end of the tabulated coil-top gap"),
    "gap_max": ("m", "[CHOICE] upper end of the tabulated coil-top gap"),
    "gap_step": ("m", "[CHOICE] gap step of the table (linear interpolation of F·e^(λg))"),
    "grid_step": ("m", "[CHOICE] position step of the FFT grid and of the table"),
    "grid_span": ("m", "[CHOICE] periodic FFT window; ≥ 7× the array, wrap-around negligible"),
    "table_half_width": ("m", "[CHOICE] coil abscissa abs(u) beyond which its force is taken as 0"),
}


@dataclass(frozen=True)
class TrueMaglevParameters:
    """Parameters of the true maglev actuator.

    Finite array, harmonics and tolerance spreads.

    Parameters
    ----------
    base
        Device data shared with the commutation model (τ, N, Bz, array length, ...).
    magnet_height
        Magnet thickness :math:`h_m` [m].
    coil_height
        Coil (conductor bundle) height :math:`h_c` [m].
    bundle_width
        Width :math:`c_w` of each of the two long conductor bundles [m].
    active_length
        Length :math:`\\ell` of the long sides that carry the force [m].
    harmonic_3, harmonic_5
        Underside field harmonics :math:`h_3, h_5` relative to the first harmonic (signed).
    coil_offset_std, amp_offset_std, amp_gain_std
        Standard deviations of the seeded tolerances: coil-centre offsets [m], amplifier
        current offsets [A] and relative gain errors [-].
    gap_min, gap_max, gap_step, grid_step, grid_span, table_half_width
        Numerical settings of the tabulated coil wrench [m].
    """

    base: MaglevParameters = field(default_factory=MaglevParameters)
    magnet_height: float = 10e-3
    coil_height: float = 10e-3
    bundle_width: float = 0.5 * 0.030 / math.sqrt(2.0)
    active_length: float = 4.0 * 0.030 / math.sqrt(2.0)
    harmonic_3: float = -0.25
    harmonic_5: float = 0.10
    coil_offset_std: float = 0.15e-3
    amp_offset_std: float = 0.02
    amp_gain_std: float = 0.01
    gap_min: float = 0.5e-3
    gap_max: float = 4.0e-3
    gap_step: float = 0.1e-3
    grid_step: float = 0.05e-3
    grid_span: float = 2.0**15 * 0.05e-3
    table_half_width: float = 0.30

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "base":
                continue
            value = float(getattr(self, f.name))
            if not math.isfinite(value):
                raise ProblemError(f"TrueMaglevParameters.{f.name}: must be finite, got {value}")
            if f.name.startswith("harmonic"):
                if abs(value) >= 1.0:
                    raise ProblemError(
                        f"TrueMaglevParameters.{f.name}: |h| must be < 1, got {value}"
                    )
            elif f.name.endswith("_std"):
                if value < 0.0:
                    raise ProblemError(f"TrueMaglevParameters.{f.name}: must be >= 0, got {value}")
            elif value <= 0.0:
                raise ProblemError(f"TrueMaglevParameters.{f.name}: must be > 0, got {value}")
        if not self.gap_min < self.gap_max:
            raise ProblemError(
                f"TrueMaglevParameters.gap_min: {self.gap_min} must be < gap_max {self.gap_max}"
            )
        if self.bundle_width >= self.base.tau_n:
            raise ProblemError(
                f"TrueMaglevParameters.bundle_width: {self.bundle_width} m must be < τn "
                f"{self.base.tau_n} m (the bundles would overlap)"
            )
        if self.grid_span < 4.0 * self.base.array_length:
            raise ProblemError(
                f"TrueMaglevParameters.grid_span: {self.grid_span} m must be >= 4 array lengths"
            )
        if abs(math.sqrt(2.0) * self.base.b_xy / self.base.b_z - 1.0) > 1e-9:
            raise ProblemError(
                f"MaglevParameters.b_xy: the true plant's Halbach field needs b_xy = b_z/√2 "
                f"(= {self.base.b_z / math.sqrt(2.0)}), got {self.base.b_xy}"
            )

    def ideal(self) -> TrueMaglevParameters:
        """The same device with no harmonics and no tolerances.

        Returns
        -------
        TrueMaglevParameters
        """
        from dataclasses import replace

        return replace(
            self,
            harmonic_3=0.0,
            harmonic_5=0.0,
            coil_offset_std=0.0,
            amp_offset_std=0.0,
            amp_gain_std=0.0,
        )

    def table(self) -> tuple[Param, ...]:
        """Every own parameter with its unit and source.

        ``base`` has its own table.

        Returns
        -------
        tuple of Param
        """
        out = []
        for f in fields(self):
            if f.name == "base":
                continue
            unit, src = _SOURCES[f.name]
            out.append(Param(f.name, float(getattr(self, f.name)), unit, src))
        return tuple(out)


@dataclass(frozen=True)
class Tolerances:
    """Manufacturing tolerances of one actuator.

    Drawn once from a seeded generator.

    Parameters
    ----------
    coil_offsets
        True coil centre minus nominal centre [m], shape (N,).
    amp_offsets
        Amplifier output current at zero command [A], shape (N,).
    amp_gains
        Amplifier transconductance gains (nominal 1), shape (N,).
    seed
        Seed of :func:`numpy.random.default_rng` that produced them (None if given).

    Notes
    -----
    The amplifier delivers :math:`i_k = g_k\\,i_{k,cmd} + o_k`.
    """

    coil_offsets: FloatArray
    amp_offsets: FloatArray
    amp_gains: FloatArray
    seed: int | None = None

    @classmethod
    def draw(cls, params: TrueMaglevParameters, seed: int) -> Tolerances:
        """Normal draws with the spreads of ``params``.

        Deterministic in ``seed``.

        Parameters
        ----------
        params : TrueMaglevParameters
            Its spreads (coil offsets, amplifier gains and offsets).
        seed : int

        Returns
        -------
        Tolerances
        """
        n = params.base.n_coils
        rng = np.random.default_rng(seed)
        coil = rng.normal(0.0, params.coil_offset_std, n) if params.coil_offset_std else np.zeros(n)
        off = rng.normal(0.0, params.amp_offset_std, n) if params.amp_offset_std else np.zeros(n)
        gain = 1.0 + (rng.normal(0.0, params.amp_gain_std, n) if params.amp_gain_std else 0.0)
        return cls(coil, off, np.asarray(gain, dtype=np.float64) * np.ones(n), seed)

    @classmethod
    def none(cls, n_coils: int = 10) -> Tolerances:
        """An ideal actuator: no offsets, unit gains.

        Parameters
        ----------
        n_coils : int, optional

        Returns
        -------
        Tolerances
        """
        return cls(np.zeros(n_coils), np.zeros(n_coils), np.ones(n_coils), None)

    def __post_init__(self) -> None:
        arrays = (self.coil_offsets, self.amp_offsets, self.amp_gains)
        names = ("coil_offsets", "amp_offsets", "amp_gains")
        n = np.asarray(self.coil_offsets).shape
        for name, arr in zip(names, arrays, strict=True):
            a = np.asarray(arr, dtype=np.float64)
            if a.ndim != 1 or a.shape != n:
                raise ProblemError(f"Tolerances.{name}: expected shape {n}, got {a.shape}")
            if not np.isfinite(a).all():
                raise ProblemError(f"Tolerances.{name}: must be finite, got {a}")
            object.__setattr__(self, name, a)
        if (np.asarray(self.amp_gains) <= 0).any():
            raise ProblemError(f"Tolerances.amp_gains: must be > 0, got {self.amp_gains}")
