"""The true-plant part of ``coilbench commutation``.

* Open-loop ripple (the analogue of Figs. 13-18): the commutation model's currents for the
  constant wrench of §V along each scheme's stroke, through the seeded amplifiers, into the
  true actuator; RMS and peak of true minus demanded wrench (mean included), before and
  after the calibration of :mod:`plants.maglev.calibration`.
* Ripple sources: the same sweep on an ideal plant (finite array only), with harmonics, and
  with the tolerances, so that each cause can be seen.
* Closed-loop tracking on the true plant with the calibrated commutation: the paper's slow
  sweep (0.02 m/s over the stroke) and the fast move of ref. [10] (14 m/s², 1.4 m/s or the
  top speed that fits 80 % of the stroke), with and without delay compensation.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from allocator.arrays import FloatArray
from allocator.errors import ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.calibrated import MODELS, CalibratedModels, operating_amplifier
from plants.maglev.calibration import CalibrationResult, LabSettings, calibrate
from plants.maglev.control import ClosedLoopResult, ControllerSettings, simulate
from plants.maglev.true import TrueMaglevActuator
from plants.maglev.true_params import Imperfections, Tolerances
from plants.maglev.true_setpoints import Setpoint, move

from ..constants import FAST_ACCEL, FAST_FRACTION, FAST_SPEED, N_ACTIVE
from ..constants import SWEEP_SPEED as SLOW_SPEED

__all__ = [
    "FAST_ACCEL",
    "FAST_FRACTION",
    "FAST_SPEED",
    "JERK_TIME",
    "PLANAR_REFERENCE",
    "SEEDS",
    "TrueBench",
    "ripple_metrics",
    "setpoints",
]

SEEDS = {"tolerances": 1, "load_cell_noise": 2, "fit_load_cell": 3}
JERK_TIME = 5e-3  # [s] jerk ramps of the setpoints (estimate: 2800 m/s³)
SLOW_ACCEL, SLOW_JERK_TIME = 0.5, 20e-3  # gentle start and stop of the slow sweep
STROKE_MARGIN = 1e-3  # [m] slow sweep stays this far inside the stroke
PLANAR_REFERENCE = {"x_um": 30.0, "theta_urad": 100.0}  # ref. [10] at 1.4 m/s, 14 m/s²
RIPPLE_KEYS = ("fx", "fz", "ty")
RIPPLE_UNITS = ("N", "N", "Nm")


def ripple_metrics(error: FloatArray) -> dict[str, float]:
    """RMS and peak of a wrench error (k, 3), mean included.

    The ``ripple`` keys of design.md.
    """
    out: dict[str, float] = {}
    for j, (key, unit) in enumerate(zip(RIPPLE_KEYS, RIPPLE_UNITS, strict=True)):
        out[f"{key}_rms_{unit}"] = float(np.sqrt(np.mean(error[:, j] ** 2)))
    for j, (key, unit) in enumerate(zip(RIPPLE_KEYS, RIPPLE_UNITS, strict=True)):
        out[f"{key}_peak_{unit}"] = float(np.max(np.abs(error[:, j])))
    return out


def setpoints(
    act: LinearMaglevActuator, n: int, clearance: float, *, quick: bool = False
) -> tuple[Setpoint, Setpoint]:
    """The slow sweep and the fast move of scheme ``n`` at ``clearance``.

    The slow sweep runs at :data:`SLOW_SPEED` over the stroke less :data:`STROKE_MARGIN`
    at each end (3 mm with ``quick``); the fast move covers :data:`FAST_FRACTION` of the
    stroke about its centre at :data:`FAST_ACCEL` up to :data:`FAST_SPEED`.
    """
    dt = 1.0 / act.params.sample_rate
    lo, hi = act.scheme(n).stroke
    length = hi - lo - 2 * STROKE_MARGIN
    if quick:
        length = min(length, 3e-3)
    slow = move(
        lo + STROKE_MARGIN,
        length,
        v_max=SLOW_SPEED,
        accel=SLOW_ACCEL,
        jerk_time=SLOW_JERK_TIME,
        dt=dt,
        dwell_after=0.02,
        pz=clearance,
    )
    dist = FAST_FRACTION * (hi - lo)
    fast = move(
        0.5 * (lo + hi) - dist / 2,
        dist,
        v_max=FAST_SPEED,
        accel=FAST_ACCEL,
        jerk_time=JERK_TIME,
        dt=dt,
        pz=clearance,
    )
    return slow, fast


class TrueBench:
    """The seeded true actuator, its calibration and experiments.

    Parameters
    ----------
    model
        The nominal commutation model.
    wrench, clearance
        The constant wrench and clearance of the open-loop sweep (§V).
    quick
        Shorter slow sweep (for tests).
    imperfections
        The plant's imperfections outside every model's family (issue 24; default: all at
        their default magnitudes). ``Imperfections.none()`` is the in-family plant of the
        measured-Γ issue.
    lab
        The lab's references for the fitted model's sweeps: the lab-grade chain
        calibration and :data:`~plants.maglev.calibrated.LAB_PROTOCOL` (None:
        today's protocol on the uncalibrated chain).
    """

    def __init__(
        self,
        model: LinearMaglevActuator,
        wrench: FloatArray,
        clearance: float,
        quick: bool,
        imperfections: Imperfections | None = None,
        lab: LabSettings | None = None,
    ) -> None:
        self.model = model
        self.wrench = np.asarray(wrench, dtype=np.float64)
        self.clearance = float(clearance)
        self.quick = quick
        self.imperfections = imperfections if imperfections is not None else Imperfections()
        self.lab = lab
        self.plant = TrueMaglevActuator(seed=SEEDS["tolerances"], imperfections=self.imperfections)
        self.ideal = TrueMaglevActuator(
            self.plant.params.ideal(), Tolerances.none(self.model.n_coils)
        )
        self.harmonic = TrueMaglevActuator(self.plant.params, Tolerances.none(self.model.n_coils))
        self.positions_only = TrueMaglevActuator(
            self.plant.params,
            replace(
                Tolerances.none(self.model.n_coils),
                coil_offsets=self.plant.tolerances.coil_offsets,
            ),
        )
        self.calibration: CalibrationResult = calibrate(
            self.plant, model.scheme(N_ACTIVE).stroke, seed=SEEDS["load_cell_noise"]
        )
        self.calibrated = self.calibration.model(model.params)
        #: The four commutation models of this draw (nominal, section V, fitted, oracle).
        self.models = CalibratedModels.build(
            model,
            self.plant,
            calibration_seed=SEEDS["load_cell_noise"],
            fit_seed=SEEDS["fit_load_cell"],
            calibration=self.calibration,
            lab=lab,
        )
        self.dt = 1.0 / model.params.sample_rate

    # ---- open loop -----------------------------------------------------------------------
    def _true_wrench(
        self, plant: TrueMaglevActuator, model: LinearMaglevActuator, x: FloatArray, n: int
    ) -> FloatArray:
        """The true wrench of ``model``'s uncorrected commutation on ``plant`` along ``x``."""
        w = np.broadcast_to(self.wrench, (x.size, 3))
        i = model.commutate_trajectory(w, x, self.clearance, n_active=n)
        return plant.wrench_many(i, x, self.clearance)

    def ripple(self, n: int, x: FloatArray) -> dict[str, Any]:
        """Ripple metrics and the true wrench of every model (nominal = raw, section V =
        calibrated), and the ripple's sources."""
        models = {
            name: self.models.true_wrench(name, n, x, self.clearance, self.wrench)
            for name in MODELS
        }
        raw, cal = models["nominal"], models["section_v"]
        metrics: dict[str, Any] = ripple_metrics(raw - self.wrench)
        metrics["calibrated"] = ripple_metrics(cal - self.wrench)
        sources = {
            "finite_array_only": self._true_wrench(self.ideal, self.model, x, n),
            "with_harmonics": self._true_wrench(self.harmonic, self.model, x, n),
            "coil_offsets_only": self._true_wrench(self.positions_only, self.model, x, n),
            "coil_offsets_calibrated": self._true_wrench(
                self.positions_only, self.calibrated, x, n
            ),
        }
        metrics["sources"] = {
            k: {"fx_rms_N": v["fx_rms_N"], "fz_rms_N": v["fz_rms_N"], "ty_rms_Nm": v["ty_rms_Nm"]}
            for k, v in ((k, ripple_metrics(w - self.wrench)) for k, w in sources.items())
        }
        metrics["models"] = {name: ripple_metrics(w - self.wrench) for name, w in models.items()}
        return {"metrics": metrics, "true_raw": raw, "true_calibrated": cal, "models": models}

    def calibration_summary(self) -> dict[str, Any]:
        """Injected and estimated corrections, per coil (µm, mA)."""
        tol, cal = self.plant.tolerances, self.calibration
        return {
            "coil_offset_true_um": (tol.coil_offsets * 1e6).tolist(),
            "coil_offset_estimated_um": (cal.coil_offsets * 1e6).tolist(),
            "amp_offset_over_gain_true_mA": (tol.amp_offsets / tol.amp_gains * 1e3).tolist(),
            "amp_offset_over_gain_estimated_mA": (cal.offset_correction * 1e3).tolist(),
            "amp_gain_true": tol.amp_gains.tolist(),
            "crossing_order_m": list(cal.orders),
            "crossing_px_mm": (cal.crossings * 1e3).tolist(),
        }

    # ---- closed loop ---------------------------------------------------------------------
    def setpoints(self, n: int) -> tuple[Setpoint, Setpoint]:
        """Slow sweep and fast move of scheme ``n`` (:func:`setpoints`)."""
        return setpoints(self.model, n, self.clearance, quick=self.quick)

    def track(
        self, n: int, setpoint: Setpoint, delay_compensation: bool = True, model: str = "section_v"
    ) -> ClosedLoopResult:
        """One closed-loop run with commutation ``model`` (default: section V's)."""
        settings = ControllerSettings(delay_compensation=delay_compensation)
        if model == "section_v":
            return simulate(
                self.plant,
                self.calibrated,
                setpoint,
                n,
                settings=settings,
                offset_correction=self.calibration.offset_correction,
            )
        plan = self.models.plan(model, n)
        return simulate(self.plant, self.model, setpoint, n, settings=settings, plan=plan)

    def tracking(self, n: int) -> tuple[dict[str, Any], dict[str, ClosedLoopResult]]:
        """``tracking`` metrics of scheme ``n`` and the runs for plots."""
        slow, fast = self.setpoints(n)
        runs = {
            "slow": self.track(n, slow),
            "fast": self.track(n, fast),
            "fast_uncompensated": self.track(n, fast, delay_compensation=False),
        }
        metrics: dict[str, Any] = {}
        for name, run in runs.items():
            m = run.metrics()
            if name == "slow":
                m.pop("top_speed_m_per_s")
            metrics[name] = m
        return metrics, runs

    def force_scale_sensitivity(self, n: int) -> dict[str, Any]:
        """The oracle's fast-move x peak at its true force and scaled by the mean gain.

        Section V leaves the amplifier gains uncorrected, so its force is short by the mean
        gain; this shows what that alone does to the fast move (schemes of 5-7 coils).
        """
        _, fast = self.setpoints(n)
        gains, offsets = operating_amplifier(self.plant)
        scale = float(gains.mean())
        oracle = self.models.oracle_model
        if oracle is None:  # TrueBench builds it; never the nominal model in its place
            raise ProblemError("force_scale_sensitivity: the oracle model was not built")
        peaks = {}
        for key, s in (("1", 1.0), ("scaled", scale)):
            plan = self.model.plan(n, model=oracle, correction=(gains / s, offsets))
            run = simulate(self.plant, self.model, fast, n, plan=plan)
            peaks[key] = run.metrics()["x_peak_um"]
        return {
            "n": n,
            "mean_gain": scale,
            "x_peak_um": peaks,
            "section_v_x_peak_um": self.track(n, fast).metrics()["x_peak_um"],
        }

    def tracking_models(
        self, n: int, runs: dict[str, ClosedLoopResult]
    ) -> tuple[dict[str, Any], dict[str, dict[str, ClosedLoopResult]]]:
        """``tracking_models`` of scheme ``n``: slow and fast moves with every model.

        Section V's runs are those of :meth:`tracking` (``runs``).
        """
        slow, fast = self.setpoints(n)
        out: dict[str, Any] = {}
        all_runs: dict[str, dict[str, ClosedLoopResult]] = {}
        for name in MODELS:
            if name == "section_v":
                pair = {"slow": runs["slow"], "fast": runs["fast"]}
            else:
                pair = {
                    "slow": self.track(n, slow, model=name),
                    "fast": self.track(n, fast, model=name),
                }
            all_runs[name] = pair
            out[name] = {}
            for kind, run in pair.items():
                m = run.metrics()
                if kind == "slow":
                    m.pop("top_speed_m_per_s")
                out[name][kind] = m
        return out, all_runs
