"""Load-cell calibration of coil positions and amplifier offsets.

As in seed 000, section V.

Per coil :math:`k`, with only amplifier :math:`k` enabled, the H-drive sweeps the
translator around a position where the coil's :math:`F_x` must vanish and the load cell
records the wrench at a constant command :math:`I` and at zero command. By eq. 3,
:math:`F_x \\propto -\\sin(\\pi(c_k - p_x)/\\tau_n)`, so :math:`F_x = 0` at
:math:`p_x = c_k + m\\tau_n` with the slope sign :math:`(-1)^m\\,\\mathrm{sgn}(I)`. The
crossing nearest the middle of the translator that lies inside the stroke is used: for
the central coils :math:`m = 0` (the paper's :math:`p_x = c_x`), for the end coils, which
never reach :math:`p_x = c_k`, a crossing a few :math:`\\tau_n` inside. A line fitted to
:math:`F_x(I) - F_x(0)` near the crossing gives :math:`p_x^*` and the coil-position
correction

.. math::

    \\hat\\delta_k = p_x^* - (c_k + m\\tau_n).

The zero-command run measures the amplifier offset: with :math:`i = g\\,i_{cmd} + o`,
:math:`F(0) = \\gamma\\,o` and :math:`F(I) - F(0) = \\gamma\\,g I`, so the least-squares
ratio over the sweep (Fx and Fz) is :math:`\\hat o_k/\\hat g_k`, which is subtracted from
every command. Gains are not corrected (the load cell cannot separate them from the
magnet strength of that coil); they remain in the residual ripple, as in the paper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from allocator.arrays import FloatArray
from allocator.errors import ProblemError

from .actuator import LinearMaglevActuator
from .params import MaglevParameters
from .true import TrueMaglevActuator

__all__ = [
    "AmplifierTrim",
    "CalibrationResult",
    "CalibrationSettings",
    "LabCalibration",
    "LabSettings",
    "calibrate",
    "calibrate_lab",
    "calibrate_load_cell",
    "compensate_temperature",
    "trim_amplifiers",
]


@dataclass(frozen=True)
class CalibrationSettings:
    """Settings of the calibration sweep.

    Parameters
    ----------
    current
        Constant command of the swept coil [A].
    half_range
        Half width of the sweep around the expected crossing [m].
    step
        Position step of the sweep [m].
    fit_half_width
        Half width of the window around the crossing used for the line fit [m].
    noise
        Load-cell noise, 1σ per sample and component [N] (seeded; 0 for none).
    pz
        Mechanical clearance during the calibration [m].
    """

    current: float = 2.0
    half_range: float = 2e-3
    step: float = 0.1e-3
    fit_half_width: float = 1e-3
    noise: float = 0.02
    pz: float = 2e-3

    def __post_init__(self) -> None:
        for name in ("current", "half_range", "step", "fit_half_width", "pz"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ProblemError(f"CalibrationSettings.{name}: must be finite and > 0, got {v}")
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise ProblemError(f"CalibrationSettings.noise: must be >= 0, got {self.noise}")
        if self.fit_half_width > self.half_range:
            raise ProblemError(
                f"CalibrationSettings.fit_half_width: {self.fit_half_width} exceeds half_range "
                f"{self.half_range}"
            )


@dataclass(frozen=True)
class CalibrationResult:
    """Estimated corrections, per coil.

    Parameters
    ----------
    coil_offsets
        Estimated coil-centre offsets :math:`\\hat\\delta_k` [m].
    offset_correction
        Estimated amplifier offset over gain :math:`\\hat o_k/\\hat g_k` [A].
    crossings
        Position :math:`p_x^*` of the zero crossing used [m].
    orders
        The :math:`m` of each crossing.
    """

    coil_offsets: FloatArray
    offset_correction: FloatArray
    crossings: FloatArray
    orders: tuple[int, ...]

    def model(self, params: MaglevParameters | None = None) -> LinearMaglevActuator:
        """The commutation model with the calibrated coil positions.

        Parameters
        ----------
        params : MaglevParameters, optional
            The nominal parameters (default: the defaults).

        Returns
        -------
        LinearMaglevActuator
        """
        return LinearMaglevActuator(params, coil_offsets=self.coil_offsets)


def _order(c: float, tau_n: float, lo: float, hi: float) -> int:
    """Smallest |m| with c + m·τn in [lo, hi]."""
    m_lo, m_hi = math.ceil((lo - c) / tau_n), math.floor((hi - c) / tau_n)
    if m_lo > m_hi:
        raise ProblemError(
            f"stroke: [{lo * 1e3:.4g}, {hi * 1e3:.4g}] mm holds no crossing of the coil at "
            f"{c * 1e3:.4g} mm (it is narrower than τn = {tau_n * 1e3:.4g} mm)"
        )
    return int(min(range(m_lo, m_hi + 1), key=abs))


def _crossing(x: FloatArray, f: FloatArray, centre: float, half: float) -> tuple[float, float]:
    """Zero and slope of a line fitted to f(x) near ``centre``."""
    sel = np.abs(x - centre) <= half + 1e-12
    if sel.sum() < 3:
        raise ProblemError(f"fit_half_width: only {int(sel.sum())} sweep points in the fit window")
    slope, icpt = np.polyfit(x[sel] - centre, f[sel], 1)
    if slope == 0:
        raise ProblemError(
            "calibration: Fx does not change along the sweep (coil not under the array?)"
        )
    return centre - icpt / slope, float(slope)


def calibrate(
    plant: TrueMaglevActuator,
    stroke: tuple[float, float],
    settings: CalibrationSettings | None = None,
    seed: int = 0,
) -> CalibrationResult:
    """Estimate coil positions and amplifier offsets.

    From simulated load-cell sweeps.

    Parameters
    ----------
    plant
        The true actuator being calibrated (its tolerances are unknown to the procedure).
    stroke
        Interval ``(lo, hi)`` [m] the H-drive can reach (e.g. the 5-coil stroke).
    settings
        Sweep settings.
    seed
        Seed of the load-cell noise.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ProblemError
        If a coil has no crossing inside the stroke, or the slope has the wrong sign.
    """
    cfg = settings if settings is not None else CalibrationSettings()
    p = plant.params.base
    rng = np.random.default_rng(seed)
    lo, hi = float(stroke[0]) + cfg.half_range, float(stroke[1]) - cfg.half_range
    n = plant.n_coils
    nominal = plant.nominal_centres
    offsets, ratios, crossings, orders = np.zeros(n), np.zeros(n), np.zeros(n), []
    steps = np.arange(-cfg.half_range, cfg.half_range + 0.5 * cfg.step, cfg.step)
    tol = plant.tolerances
    lab = plant.lab
    for k in range(n):
        m = _order(float(nominal[k]), p.tau_n, lo, hi)
        expected = float(nominal[k]) + m * p.tau_n
        x = expected + steps
        i_on = tol.amp_gains[k] * cfg.current + tol.amp_offsets[k]
        if lab is None:
            gam = plant.effectiveness_many(x, cfg.pz, 0.0, at_calibration=True)[
                :, :2, k
            ]  # (s, 2): Fx, Fz per A
            on, off = gam * i_on, gam * tol.amp_offsets[k]
        else:  # the same lab as the sweeps: axis, clearance reference, tilt, load cell
            g3 = plant.effectiveness_many(
                lab.position(x), cfg.pz + lab.clearance_error, lab.sweep_tilt, at_calibration=True
            )[:, :, k]
            mid = np.full(x.size, 0.5)
            on = lab.read(g3 * i_on, mid)[:, :2]
            off = lab.read(g3 * tol.amp_offsets[k], mid)[:, :2]
        f_on = on + rng.normal(0.0, cfg.noise, on.shape)
        f_off = off + rng.normal(0.0, cfg.noise, off.shape)
        delta = f_on - f_off  # = γ g I (+ noise)
        x_star, slope = _crossing(x, delta[:, 0], expected, cfg.fit_half_width)
        x_star, slope = _crossing(x, delta[:, 0], x_star, cfg.fit_half_width)  # re-centred
        want = (-1.0) ** m * math.copysign(1.0, cfg.current)
        if math.copysign(1.0, slope) != want:
            raise ProblemError(
                f"calibration: coil {k + 1} Fx slope {slope:.4g} N/m at px = "
                f"{x_star * 1e3:.4g} mm has the wrong sign for crossing m = {m}"
            )
        offsets[k] = x_star - expected
        ratios[k] = cfg.current * float(np.sum(f_off * delta) / np.sum(delta * delta))
        crossings[k] = x_star
        orders.append(m)
    return CalibrationResult(offsets, ratios, crossings, tuple(orders))


# ---- lab-grade calibration of the measurement chain (issue 24) ---------------------------

#: Standard gravity [m/s²] of the reference weights (the lab knows its local g to 1e-5).
G_LOCAL = 9.80665


@dataclass(frozen=True)
class LabSettings:
    """What a good lab uses to calibrate its load cell and its clearance reference.

    Parameters
    ----------
    masses
        Reference masses [kg] hung on the cell along each axis (Fx with the cell turned
        on its side, Fz upright) and at ± ``arm`` for Ty.
    mass_rel_std
        Relative 1σ error of a reference mass and of g (estimate: 1e-4, OIML class M1
        weights with g from a gravity map).
    alignment_std
        1σ misalignment of the applied force with the cell axis [rad] (estimate: 0.5 mrad,
        a fixture levelled with a 0.1 mm/m spirit level, twice over).
    arm
        Lever arm of the torque weights [m] (estimate: 50 mm, known to ``arm_std``).
    arm_std
        1σ error of that arm [m] (estimate: 20 µm, a machined lever measured with calipers).
    repeats
        Readings averaged per load.
    touchdown_std
        1σ error of the clearance reference after a touch-down against a gauge block [m]
        (estimate: 2 µm, 1 µm gauge plus the contact detection).
    amplifier_trim
        Whether the lab re-measures each amplifier's offset and gain when warm, just before
        operation (:func:`trim_amplifiers`); the fitted model's correction then follows it.
    trim_gain_std
        1σ relative error of one gain measurement against the reference shunt, the
        operating wander after the trim included (estimate: 1e-4, a 0.01 % four-wire shunt
        read by a 6½-digit DMM at 2 A, plus 25 ppm/K × 2 K of amplifier temperature after
        warm-up).
    trim_offset_std
        1σ error of one zero-command offset measurement, the operating wander included [A]
        (estimate: 0.2 mA: about 5 µV of thermal EMF and DMM noise on the 0.1 Ω shunt,
        0.05 mA, plus 10 µV/K × 2 K of amplifier temperature after warm-up, 0.2 mA).
    shunt_rel_std
        1σ tolerance of the reference shunt (estimate: 1e-4, a 0.01 % class shunt); common
        to the cold and the warm measurement, so it cancels in the gain ratio.
    thermal_compensation
        Whether the fitted model is scaled for the magnets' estimated temperature in
        operation (:func:`compensate_temperature`): the translator carries no sensor (a
        cable-free moving-magnet stage), so the lab estimates it from an air thermometer
        beside the translator and the coils' temperature from their resistance.
    thermometer_std
        1σ error of the magnets' ambient-driven temperature change as the air thermometer
        sees it [K] (estimate: 0.2 K, a Pt100 reads the air to 0.05 K; the magnets lag it).
    coupling_rel_std
        1σ relative error of the lab's coil-to-magnet coupling κ (estimate: 0.3, from one
        warm-up run with a thermocouple on the parked translator).
    remanence_coefficient_rel_std
        1σ relative error of the magnets' α_Br the lab takes from the datasheet (estimate:
        0.1, the datasheet's −0.10 to −0.12 %/K).
    """

    masses: tuple[float, ...] = (0.5, 1.0, 2.0)
    mass_rel_std: float = 1e-4
    alignment_std: float = 0.5e-3
    arm: float = 0.05
    arm_std: float = 20e-6
    repeats: int = 20
    touchdown_std: float = 2e-6
    amplifier_trim: bool = True
    trim_gain_std: float = 1e-4
    trim_offset_std: float = 0.2e-3
    shunt_rel_std: float = 1e-4
    thermal_compensation: bool = True
    thermometer_std: float = 0.2
    coupling_rel_std: float = 0.3
    remanence_coefficient_rel_std: float = 0.1

    def __post_init__(self) -> None:
        m = np.asarray(self.masses, dtype=np.float64)
        if m.ndim != 1 or m.size < 1 or not (np.isfinite(m).all() and (m > 0).all()):
            raise ProblemError(f"LabSettings.masses: expected masses > 0 [kg], got {self.masses!r}")
        for flag in ("amplifier_trim", "thermal_compensation"):
            if not isinstance(getattr(self, flag), bool):
                raise ProblemError(
                    f"LabSettings.{flag}: expected a bool, got {getattr(self, flag)!r}"
                )
        for name in (
            "mass_rel_std",
            "alignment_std",
            "arm_std",
            "touchdown_std",
            "trim_gain_std",
            "trim_offset_std",
            "shunt_rel_std",
            "thermometer_std",
            "coupling_rel_std",
            "remanence_coefficient_rel_std",
        ):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise ProblemError(f"LabSettings.{name}: must be finite and >= 0, got {v}")
        if not (math.isfinite(self.arm) and self.arm > 0):
            raise ProblemError(f"LabSettings.arm: must be > 0 [m], got {self.arm}")
        if isinstance(self.repeats, bool) or not isinstance(self.repeats, int) or self.repeats < 1:
            raise ProblemError(
                f"LabSettings.repeats: expected an integer >= 1, got {self.repeats!r}"
            )


@dataclass(frozen=True)
class LabCalibration:
    """The lab's corrections of its measurement chain.

    Parameters
    ----------
    cell_matrix
        Estimated load-cell matrix :math:`\\hat C` (3, 3): indicated = C · true; readings
        are corrected by :math:`\\hat C^{-1}`.
    clearance_error
        Estimated true minus indicated clearance of the sweeps [m] (touch-down).
    """

    cell_matrix: FloatArray
    clearance_error: float

    def correct(self, readings: FloatArray) -> FloatArray:
        """Readings (k, 3) corrected by :math:`\\hat C^{-1}`.

        Parameters
        ----------
        readings : ndarray, shape (k, 3)

        Returns
        -------
        ndarray, shape (k, 3)
        """
        w = np.asarray(readings, dtype=np.float64)
        inv = np.linalg.inv(self.cell_matrix)
        return np.asarray(np.einsum("ij,kj->ki", inv, w))  # einsum: no threaded BLAS


def calibrate_load_cell(
    cell_matrix: FloatArray,
    noise: FloatArray,
    settings: LabSettings | None = None,
    seed: int = 0,
) -> FloatArray:
    """Estimate the load cell's matrix :math:`C` from reference masses.

    Each load (mass :math:`m` along +x, −x, +z, −z, and a force couple :math:`m g a`
    at ± the arm for Ty, plus zero) is applied ``repeats`` times; the cell indicates
    :math:`C w + \\varepsilon` for the true :math:`w`, which differs from the nominal
    :math:`w_0` by the mass, g, alignment and arm errors. Least squares over the loads
    (with a zero column for the cell's offset) gives :math:`\\hat C` from :math:`w_0`
    alone: the lab never sees :math:`C` nor :math:`w`.

    Parameters
    ----------
    cell_matrix
        The true :math:`C` (3, 3) (the simulation's; the estimate uses only readings).
    noise
        1σ reading noise of ``[Fx, Fz, Ty]``.
    settings, seed
        The lab's references, and the seed of their errors and of the noise.

    Returns
    -------
    ndarray, shape (3, 3)
        :math:`\\hat C`.

    Raises
    ------
    ProblemError
        A malformed matrix, noise or settings.
    """
    cfg = settings if settings is not None else LabSettings()
    c = np.asarray(cell_matrix, dtype=np.float64)
    if c.shape != (3, 3) or not np.isfinite(c).all():
        raise ProblemError(f"cell_matrix: expected a finite (3, 3) matrix, got shape {c.shape}")
    rng = np.random.default_rng([int(seed), 2024])
    nominal, true = [], []
    for m in cfg.masses:
        f0 = m * G_LOCAL
        for sign in (1.0, -1.0):
            for axis in range(3):
                w0 = np.zeros(3)
                w0[axis] = sign * (f0 * cfg.arm if axis == 2 else f0)
                f = f0 * (1.0 + float(rng.normal(0.0, cfg.mass_rel_std)))
                a = float(rng.normal(0.0, cfg.alignment_std))
                w = np.zeros(3)
                if axis == 2:
                    w[2] = sign * f * (cfg.arm + rng.normal(0.0, cfg.arm_std))
                else:
                    w[axis] = sign * f * math.cos(a)
                    w[1 - axis] = sign * f * math.sin(a)
                for _ in range(cfg.repeats):
                    nominal.append(w0)
                    true.append(w)
    w0s = np.array(nominal)
    ws = np.array(true)
    sig = np.asarray(noise, dtype=np.float64)
    readings = np.einsum("ij,kj->ki", c, ws) + rng.normal(0.0, 1.0, ws.shape) * sig
    design = np.column_stack([w0s, np.ones(len(w0s))])
    # normal equations by einsum (4 x 4): the same bits on any number of BLAS threads
    coef = np.linalg.solve(
        np.einsum("ki,kj->ij", design, design), np.einsum("ki,kj->ij", design, readings)
    )
    return np.asarray(coef[:3].T)


def calibrate_lab(
    plant: TrueMaglevActuator,
    noise: FloatArray,
    settings: LabSettings | None = None,
    seed: int = 0,
) -> LabCalibration:
    """The lab-grade calibration of ``plant``'s measurement chain.

    The load cell against reference masses (:func:`calibrate_load_cell`) and the
    clearance reference by a touch-down against a gauge block (its error
    ``touchdown_std``). A plant without imperfections (``plant.lab`` None) has an ideal
    chain, which the procedure still estimates from its (noisy) references.

    Parameters
    ----------
    plant : TrueMaglevActuator
    noise : ndarray, shape (3,)
        1σ reading noise of ``[Fx, Fz, Ty]``.
    settings : LabSettings, optional
    seed : int, optional

    Returns
    -------
    LabCalibration
    """
    cfg = settings if settings is not None else LabSettings()
    lab = plant.lab
    c = np.eye(3) if lab is None else lab.cell_matrix
    clr = 0.0 if lab is None else lab.clearance_error
    rng = np.random.default_rng([int(seed), 2025])
    est = clr + rng.normal(0.0, cfg.touchdown_std)
    return LabCalibration(calibrate_load_cell(c, noise, cfg, seed), float(est))


@dataclass(frozen=True)
class AmplifierTrim:
    """The lab's re-measurement of its amplifiers when warm, just before operation.

    Parameters
    ----------
    gain_ratio
        Per coil, the measured warm gain over the gain measured during the sweeps [-].
    offset_shift
        Per coil, the measured warm offset minus the offset during the sweeps [A].
    gain_at_sweeps
        Per coil, the gain measured during the sweeps against the reference shunt [-].
    """

    gain_ratio: FloatArray
    offset_shift: FloatArray
    gain_at_sweeps: FloatArray

    def apply(self, gains: FloatArray, offsets: FloatArray) -> tuple[FloatArray, FloatArray]:
        r"""A fitted correction ``(a, b)`` carried to operation.

        The fit's per-coil scale and offset are in profile units,
        :math:`a_k \approx s_k g_k`, :math:`b_k \approx s_k o_k` with an unknown
        :math:`s_k`; the trim knows :math:`g_k` from the shunt, so
        :math:`s_k \approx a_k/\hat g_k` and

        .. math::

            a_k' = a_k\,\widehat{g'_k/g_k}, \qquad
            b_k' = b_k + \frac{a_k}{\hat g_k}\,\widehat{\Delta o_k} .

        Parameters
        ----------
        gains : ndarray, shape (N,)
            :math:`a_k`, the fit's per-coil scale (profile units per ampere).
        offsets : ndarray, shape (N,)
            :math:`b_k`, the fit's per-coil offset (profile units).

        Returns
        -------
        gains, offsets : ndarray, shape (N,)
            :math:`a_k'` and :math:`b_k'`, in the same units, with
            :math:`\widehat{g'_k/g_k}` = :attr:`gain_ratio`,
            :math:`\widehat{\Delta o_k}` = :attr:`offset_shift` [A] and
            :math:`\hat g_k` = :attr:`gain_at_sweeps`.
        """
        a = np.asarray(gains, dtype=np.float64)
        b = np.asarray(offsets, dtype=np.float64)
        return a * self.gain_ratio, b + a / self.gain_at_sweeps * self.offset_shift


def trim_amplifiers(
    plant: TrueMaglevActuator, settings: LabSettings | None = None, seed: int = 0
) -> AmplifierTrim:
    r"""Re-measure every amplifier's offset and gain when warm (a lab's pre-operation trim).

    Each amplifier drives a reference shunt (four-wire, read by a DMM) at zero command and
    at a test current, once during the sweeps and once after warm-up at the operating
    duty; each measurement has the relative gain error ``trim_gain_std`` and the offset
    error ``trim_offset_std`` (drawn independently), and the shunt's own tolerance
    (``shunt_rel_std``, common to both) cancels in the ratio. What it sees is the amplifier drift of
    ``plant.lab`` (:class:`~plants.maglev.true_params.ImperfectionDraw`), nothing else:
    the magnets' temperature is not in the current.

    With the true gain :math:`g_k`, its drift :math:`\Delta g_k`, the shunt's factor
    :math:`1 + \sigma_s\eta` and independent :math:`\eta_{k,\cdot}`:

    .. math::

        \hat g_k = g_k(1 + \sigma_s\eta)(1 + \sigma_g\eta_{k,1}), \quad
        \hat g'_k = (g_k + \Delta g_k)(1 + \sigma_s\eta)(1 + \sigma_g\eta_{k,2}),

    and the offsets :math:`o_k + \sigma_o\eta_{k,3}`, :math:`o_k + \Delta o_k +
    \sigma_o\eta_{k,4}`.

    Parameters
    ----------
    plant : TrueMaglevActuator
        The true actuator (its gains and offsets, and ``plant.lab``'s drifts; none when
        ``plant.lab`` is None).
    settings : LabSettings or None, optional
        The lab: ``trim_gain_std`` :math:`\sigma_g` [-], ``trim_offset_std``
        :math:`\sigma_o` [A], ``shunt_rel_std`` :math:`\sigma_s` [-]; None: the default.
    seed : int, optional
        Seed of the measurement errors (its own stream: ``[seed, 2026]``).

    Returns
    -------
    AmplifierTrim
        ``gain_ratio`` :math:`\hat g'_k/\hat g_k` [-], ``offset_shift`` the warm minus
        the cold offset [A], ``gain_at_sweeps`` :math:`\hat g_k` [-].
    """
    cfg = settings if settings is not None else LabSettings()
    tol = plant.tolerances
    n = plant.n_coils
    lab = plant.lab
    g_drift = np.zeros(n) if lab is None else lab.amp_gain_drift
    o_drift = np.zeros(n) if lab is None else lab.amp_offset_drift
    rng = np.random.default_rng([int(seed), 2026])
    shunt = 1.0 + rng.normal(0.0, cfg.shunt_rel_std)  # the shunt's tolerance, common to both
    cold_g = tol.amp_gains * shunt * (1.0 + rng.normal(0.0, cfg.trim_gain_std, n))
    warm_g = (tol.amp_gains + g_drift) * shunt * (1.0 + rng.normal(0.0, cfg.trim_gain_std, n))
    cold_o = tol.amp_offsets + rng.normal(0.0, cfg.trim_offset_std, n)
    warm_o = tol.amp_offsets + o_drift + rng.normal(0.0, cfg.trim_offset_std, n)
    return AmplifierTrim(warm_g / cold_g, warm_o - cold_o, cold_g)


def compensate_temperature(
    plant: TrueMaglevActuator, settings: LabSettings | None = None, seed: int = 0
) -> float:
    r"""The lab's estimate of :math:`\Gamma_{operation}/\Gamma_{sweeps}` (the magnets' temperature).

    The magnets' change :math:`\Delta T_m = \Delta T_{amb} + \kappa\,\Delta T_c`
    (:class:`~plants.maglev.true_params.ThermalModel`) is estimated term by term: the
    ambient part from an air thermometer (error ``thermometer_std``), the coils' rise
    :math:`\Delta T_c` from their resistance (copper's +0.39 %/K, read to about 0.1 K:
    negligible beside the rest) times the lab's :math:`\hat\kappa` (relative error
    ``coupling_rel_std``), and the scale is :math:`1 + \hat\alpha_{Br}\widehat{\Delta T_m}`
    with :math:`\hat\alpha_{Br}` known to ``remanence_coefficient_rel_std``. For a plant
    without imperfections (``plant.lab`` None) the true change is 0 and the default
    :class:`~plants.maglev.true_params.ThermalModel` is taken; the lab still reads its
    thermometer, so the estimate is :math:`1 + \hat\alpha_{Br}\,\sigma_{th}\,\eta`, not
    exactly 1.

    Parameters
    ----------
    plant : TrueMaglevActuator
        The true actuator (``plant.lab``: its magnets' temperature change [K], thermal
        model and coil heating).
    settings : LabSettings or None, optional
        The lab: ``thermometer_std`` :math:`\sigma_{th}` [K], ``coupling_rel_std`` [-],
        ``remanence_coefficient_rel_std`` [-]; None: the default.
    seed : int, optional
        Seed of the three estimation errors (its own stream: ``[seed, 2027]``).

    Returns
    -------
    float
        :math:`1 + \hat\alpha_{Br}\widehat{\Delta T_m}` [-], the estimated scale of Γ in
        operation over Γ during the sweeps.
    """
    cfg = settings if settings is not None else LabSettings()
    lab = plant.lab
    rng = np.random.default_rng([int(seed), 2027])
    e_th, e_k, e_a = rng.normal(0.0, 1.0, 3)
    if lab is None:
        from .true_params import ThermalModel

        thermal, total, heating = ThermalModel(), 0.0, 0.0
    else:
        thermal, total = lab.thermal, lab.magnet_temperature
        spread = lab.spreads.coil_heating
        heating = thermal.magnet_rise(spread) if spread else 0.0
    ambient = total - heating
    estimate = ambient + cfg.thermometer_std * e_th + heating * (1.0 + cfg.coupling_rel_std * e_k)
    alpha = thermal.remanence_coefficient * (1.0 + cfg.remanence_coefficient_rel_std * e_a)
    return float(1.0 + alpha * estimate)
