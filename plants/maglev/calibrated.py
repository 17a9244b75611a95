"""The commutation models of one true-plant draw: nominal, section V, fitted, oracle.

The calibration pipeline of the maglev actuator, beside the measurement
(:mod:`~plants.maglev.measurement`), the fit (:mod:`~plants.maglev.fit`) and the
calibrations (:mod:`~plants.maglev.calibration`) it strings together:

* ``nominal``: the first-harmonic model of seed 000 (eqs. 3-6), nominal coil centres, no
  amplifier correction.
* ``section_v``: the same model at the coil centres of the section V calibration, with
  its amplifier-offset correction :math:`(1, \\hat o/\\hat g)`
  (:func:`~plants.maglev.calibration.calibrate`).
* ``fitted``: the shared-profile model identified from single-coil load-cell sweeps
  (:func:`~plants.maglev.measurement.measure`, :func:`~plants.maglev.fit.fit_profile`),
  with its amplifier scale and offset correction. It sees the readings only; with the
  lab-grade chain calibration it is grown per coil (:func:`~plants.maglev.fit.grow_per_coil`).
* ``oracle``: the upper bound, not a calibration: the true field tabulated at the true
  coil centres (:meth:`~plants.maglev.tabulated.TabulatedModel.from_field`), with the
  true amplifier gains and offsets corrected.

``coilbench commutation`` and ``coilbench sweep`` build their models here
(``benchmarks.commutation.models.Commutations`` is this class under its former name).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from allocator import Plan
from allocator.arrays import FloatArray
from allocator.errors import ProblemError

from .actuator import LinearMaglevActuator
from .calibration import (
    AmplifierTrim,
    CalibrationResult,
    LabSettings,
    calibrate,
    calibrate_lab,
    compensate_temperature,
    trim_amplifiers,
)
from .fit import FitResult, FitSettings, GrowthResult, fit_profile, grow_per_coil
from .measurement import LoadCell, Measurements, SweepProtocol, measure
from .model import MaglevModel
from .tabulated import TabulatedModel
from .true import TrueMaglevActuator

__all__ = [
    "LAB_PROTOCOL",
    "MODELS",
    "MODEL_LABELS",
    "ORACLE_GAPS",
    "ORACLE_U",
    "SWEEP_COILS",
    "CalibratedModels",
    "operating_amplifier",
    "oracle_map",
]

MODELS = ("nominal", "section_v", "fitted", "oracle")
MODEL_LABELS = {
    "nominal": "nominal (eqs. 3-6)",
    "section_v": "section V calibration",
    "fitted": "fitted (load-cell sweeps)",
    "oracle": "oracle (true field, true errors; upper bound)",
}
#: The oracle's map [m]: u over ±0.3 m in 0.25 mm (the true plant's table is zero beyond),
#: clearances 1.0-3.0 mm in 0.1 mm (the true plant's own gap step).
ORACLE_U = np.linspace(-0.3, 0.3, 2401)
ORACLE_GAPS = np.linspace(1.0e-3, 3.0e-3, 21)
#: The lab-grade sweeps: four clearances 0.5 mm apart around the held-out 2 mm, 1 mm
#: position spacing (the readings study's flat part): 10 × 3 × 4 × 192 = 23 040 readings.
LAB_PROTOCOL = SweepProtocol(clearances=(1.25e-3, 1.75e-3, 2.25e-3, 2.75e-3), step=1e-3)
#: Active coils of the scheme whose stroke the calibration sweeps cover: the 5-coil
#: scheme, the smallest and so the longest stroke [-].
SWEEP_COILS = 5


@dataclass
class CalibratedModels:
    """The four commutation models of one plant draw, and their plans.

    Parameters
    ----------
    act
        The nominal commutation model (its schemes serve every model).
    plant
        The true actuator of this draw.
    calibration
        Section V's estimates.
    measurements, fit
        The single-coil sweeps and the model fitted to them.
    oracle_model
        The true field as a map (upper bound), or None when not built (the tolerance
        sweep compares only the calibrations a user can run).
    compiled
        Whether the plans may take the compiled kernel (:attr:`allocator.Plan.compiled`).
    growth
        The cross-validated per-coil growth of the fit (lab-grade builds only), else None.
    trim
        The warm re-measurement of the amplifiers (lab-grade builds with
        ``LabSettings.amplifier_trim``), else None; the fitted plan's correction follows it
        (:attr:`fitted_correction`), ``fit`` stays what the sweeps gave.
    thermal_scale
        The lab's estimate of Γ in operation over Γ during the sweeps (the magnets'
        temperature, lab-grade builds with ``LabSettings.thermal_compensation``), else 1.
    """

    act: LinearMaglevActuator
    plant: TrueMaglevActuator
    calibration: CalibrationResult
    measurements: Measurements
    fit: FitResult
    oracle_model: TabulatedModel | None
    #: :attr:`allocator.Plan.compiled` of every plan made here (None: the plan's default).
    compiled: bool | None = None
    #: The cross-validated per-coil growth of the fit (lab-grade builds only), else None.
    growth: GrowthResult | None = None
    #: The amplifiers' warm trim (lab-grade builds), else None.
    trim: AmplifierTrim | None = None
    #: The estimated Γ(operation)/Γ(sweeps) of the magnets' temperature (1: none).
    thermal_scale: float = 1.0

    @property
    def fitted_correction(self) -> tuple[FloatArray, FloatArray]:
        r"""The fitted model's ``(gain, offset)`` in operation.

        The fit's, carried through the warm trim if any, and times :attr:`thermal_scale`:
        the force of the fitted model is :math:`\Gamma_{fit}(a\,i_{cmd} + b)` in profile
        units, and warm magnets scale it by :math:`s_T`, which is the same as
        :math:`(s_T a, s_T b)`.
        """
        gains, offsets = self.fit.correction
        if self.trim is not None:
            gains, offsets = self.trim.apply(gains, offsets)
        if self.thermal_scale != 1.0:
            return gains * self.thermal_scale, offsets * self.thermal_scale
        return gains, offsets

    @classmethod
    def build(
        cls,
        act: LinearMaglevActuator,
        plant: TrueMaglevActuator,
        *,
        calibration_seed: int,
        fit_seed: int,
        protocol: SweepProtocol | None = None,
        settings: FitSettings | None = None,
        calibration: CalibrationResult | None = None,
        oracle: bool = True,
        lab: LabSettings | None = None,
        sweep_coils: int = SWEEP_COILS,
    ) -> CalibratedModels:
        """Calibrate (section V), measure and fit one draw; tabulate its oracle if asked.

        The sweeps cover the stroke of the ``sweep_coils``-coil scheme. With ``lab``, the
        fitted model's sweeps use the lab-grade calibration of the measurement chain
        (:func:`~plants.maglev.calibration.calibrate_lab`: the load cell against
        reference masses, the clearance by touch-down) and, unless ``protocol`` says
        otherwise, :data:`LAB_PROTOCOL` (four clearances); the fit is then grown by
        per-coil corrections of the cross-validated rank
        (:func:`~plants.maglev.fit.grow_per_coil`); with ``lab.amplifier_trim`` the
        amplifiers are re-measured warm before operation
        (:func:`~plants.maglev.calibration.trim_amplifiers`), and with
        ``lab.thermal_compensation`` the fitted model follows the magnets' estimated
        temperature (:func:`~plants.maglev.calibration.compensate_temperature`).

        Parameters
        ----------
        act : LinearMaglevActuator
            The nominal commutation model (its schemes serve every model).
        plant : TrueMaglevActuator
            The true actuator of this draw.
        calibration_seed : int
            Seed of the section V calibration's noise (unused when ``calibration`` is
            given).
        fit_seed : int
            Seed of the sweeps' readings, and of the lab's chain calibration, warm trim
            and temperature estimate.
        protocol : SweepProtocol or None, optional
            The sweeps; None: :func:`~plants.maglev.measurement.measure`'s default, or
            :data:`LAB_PROTOCOL` with ``lab``.
        settings : FitSettings or None, optional
            The fit's settings; None: :func:`~plants.maglev.fit.fit_profile`'s default.
        calibration : CalibrationResult or None, optional
            Section V's estimates if already made (the sweep shares one); None: run
            :func:`~plants.maglev.calibration.calibrate` over the sweeps' stroke.
        oracle : bool, optional
            Tabulate the oracle (:func:`oracle_map`); False leaves ``oracle_model`` None.
        lab : LabSettings or None, optional
            The lab-grade chain calibration, growth, trim and thermal compensation;
            None: the plain sweeps.
        sweep_coils : int, optional
            The scheme (active coils) whose stroke [m] the calibration and sweeps cover.

        Returns
        -------
        CalibratedModels
            The four models' data (``compiled`` left at None).
        """
        stroke = act.scheme(sweep_coils).stroke
        cal = (
            calibration
            if calibration is not None
            else calibrate(plant, stroke, seed=calibration_seed)
        )
        growth = None
        trim = None
        thermal = 1.0
        if lab is not None:
            chain = calibrate_lab(plant, LoadCell().sigma, lab, seed=fit_seed)
            proto = protocol if protocol is not None else LAB_PROTOCOL
            m = measure(plant, stroke, proto, seed=fit_seed, correction=chain)
        else:
            m = measure(plant, stroke, protocol, seed=fit_seed)
        fit = fit_profile(m, act.params, settings)
        if lab is not None:
            growth = grow_per_coil(fit, m, act.params)
            fit = growth.fit
            if lab.amplifier_trim:
                trim = trim_amplifiers(plant, lab, seed=fit_seed)
            if lab.thermal_compensation:
                thermal = compensate_temperature(plant, lab, seed=fit_seed)
        table = oracle_map(plant) if oracle else None
        return cls(act, plant, cal, m, fit, table, growth=growth, trim=trim, thermal_scale=thermal)

    def plan(self, name: str, n: int) -> Plan:
        """The closed-form plan of model ``name`` for the ``n``-coil scheme.

        Parameters
        ----------
        name : {"nominal", "section_v", "fitted", "oracle"}
            The model (:data:`MODELS`).
        n : int
            The scheme's number of active coils.

        Returns
        -------
        Plan
            The plan of ``act.plan(n)`` with that model and its amplifier correction
            (none for ``"nominal"``; :math:`(1, \\hat o/\\hat g)` for ``"section_v"``;
            :attr:`fitted_correction`; the true operating gains and offsets for
            ``"oracle"``), with :attr:`compiled` when set.

        Raises
        ------
        ProblemError
            An unknown ``name``, or ``"oracle"`` when it was not built.
        """
        plan = self._plan(name, n)
        if self.compiled is not None:
            plan.compiled = self.compiled
        return plan

    def _plan(self, name: str, n: int) -> Plan:
        act, n_coils = self.act, self.act.n_coils
        if name == "nominal":
            return act.plan(n)
        if name == "section_v":
            model = MaglevModel(act.params, self.calibration.coil_offsets)
            return act.plan(
                n, model=model, correction=(np.ones(n_coils), self.calibration.offset_correction)
            )
        if name == "fitted":
            return act.plan(n, model=self.fit.model, correction=self.fitted_correction)
        if name == "oracle":
            if self.oracle_model is None:
                raise ProblemError(
                    "model: 'oracle' was not built (CalibratedModels.build(oracle=False))"
                )
            return act.plan(n, model=self.oracle_model, correction=operating_amplifier(self.plant))
        raise ProblemError(f"model: expected one of {MODELS}, got {name!r}")

    def true_wrench(
        self, name: str, n: int, x: FloatArray, clearance: float, wrench: FloatArray
    ) -> FloatArray:
        """The true wrench (k, 3) of model ``name``'s commands for ``wrench`` along ``x``.

        Parameters
        ----------
        name : {"nominal", "section_v", "fitted", "oracle"}
            The model (:data:`MODELS`).
        n : int
            The scheme's number of active coils.
        x : ndarray, shape (k,)
            Positions along the array :math:`p_x` [m] (all within the scheme's stroke).
        clearance : float
            The clearance :math:`p_z` [m], at :math:`\\theta = 0`.
        wrench : ndarray, shape (3,)
            The demanded wrench :math:`(F_x, F_z, \\tau_y)` [N, N, N·m], at every
            position.

        Returns
        -------
        ndarray, shape (k, 3)
            :math:`\\Gamma_{true}(p)\\,(g\\,i_{cmd} + o)` [N, N, N·m] of the plan's
            commanded currents, through the plant's amplifiers.
        """
        poses = np.stack([x, np.full_like(x, clearance), np.zeros_like(x)], axis=1)
        res = self.plan(name, n).run(np.broadcast_to(wrench, (x.size, 3)), poses)
        cmd = res.currents if res.commanded is None else res.commanded
        return self.plant.wrench_many(cmd, x, clearance)


def operating_amplifier(plant: TrueMaglevActuator) -> tuple[FloatArray, FloatArray]:
    """The amplifiers' true gains and offsets in operation (after any drift, issue 24).

    Parameters
    ----------
    plant : TrueMaglevActuator
        The true actuator.

    Returns
    -------
    gains : ndarray, shape (N,)
        :math:`g_k` [-]: the drawn gains, plus ``plant.lab.amp_gain_drift`` when the
        plant has lab settings.
    offsets : ndarray, shape (N,)
        :math:`o_k` [A]: the drawn offsets, plus ``plant.lab.amp_offset_drift``.
    """
    tol = plant.tolerances
    if plant.lab is None:
        return tol.amp_gains, tol.amp_offsets
    return tol.amp_gains + plant.lab.amp_gain_drift, tol.amp_offsets + plant.lab.amp_offset_drift


def oracle_map(plant: TrueMaglevActuator) -> TabulatedModel:
    """The true field in operation as a map at the true coil centres.

    One map per coil when the coil shapes or the magnets differ (issue 24), else
    :meth:`TabulatedModel.from_field`'s shared one; times the plant's
    ``remanence_scale`` (the magnets' temperature in operation) when it is not 1.

    Parameters
    ----------
    plant : TrueMaglevActuator
        The true actuator.

    Returns
    -------
    TabulatedModel
        Γ on :data:`ORACLE_U` × :data:`ORACLE_GAPS` [m] at the true coil offsets
        :math:`\\delta_k` [m], zero outside the table.
    """
    if plant.tables is None and plant.remanence_scale == 1.0:
        return TabulatedModel.from_field(plant, ORACLE_U, ORACLE_GAPS)
    grid_u, grid_g = np.meshgrid(ORACLE_U, ORACLE_GAPS)
    tables = plant.tables if plant.tables is not None else [plant.table]
    values = np.stack([t.lookup(grid_u, grid_g) for t in tables])  # (N or 1, 3, gaps, u)
    values = values * plant.remanence_scale
    return TabulatedModel(
        plant.params.base, ORACLE_U, ORACLE_GAPS, values, plant.tolerances.coil_offsets, "zero"
    )
