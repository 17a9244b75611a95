"""The fitted model's studies in ``coilbench commutation``: budget, generalisation, targets.

* **Readings.** The same plant draw measured with coarser and finer position spacing
  (fewer and more load-cell readings): the held-out force error and the open-loop ripple
  of the fitted model against the number of readings, to show that the protocol's budget
  is enough.
* **Generalisation.** Draws 2, 3 and 4 of the tolerances, each calibrated (section V),
  measured and fitted by the same procedure: their open-loop ripple.
* **Targets.** The figures of the measured-Γ issue, each with its limit, met or missed
  and by how much.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.calibrated import LAB_PROTOCOL, CalibratedModels
from plants.maglev.calibration import LabSettings
from plants.maglev.fit import FitResult
from plants.maglev.measurement import SweepProtocol
from plants.maglev.true import TrueMaglevActuator
from plants.maglev.true_params import Imperfections

from .models import held_out_error
from .true import ripple_metrics

__all__ = [
    "GENERALISATION_DRAWS",
    "READING_STEPS",
    "fit_summary",
    "generalisation",
    "readings_study",
    "rms_force",
    "targets",
]

#: Position spacings [m] of the readings study (the default protocol's is 0.75 mm).
#: With the four clearances of LAB_PROTOCOL the budget of 30 000 readings allows 1 mm.
READING_STEPS = (4e-3, 2e-3, 1.5e-3, 1e-3)
#: Tolerance draws of the generalisation check (draw 1 is the report's).
GENERALISATION_DRAWS = (2, 3, 4)
#: Ripple limits of the fitted model [N, N·m] and the factor over section V.
RIPPLE_LIMIT = {5: 0.05, 6: 0.05, 7: 0.05, 8: 0.15, 9: 0.15, 10: 0.15}
TY_LIMIT = 0.01
SECTION_V_FACTOR = 4.0
GENERALISATION_SLACK = 1.5
HELD_OUT_LIMIT = 0.01
THETA_LIMIT_URAD = 100.0


def rms_force(metrics: dict[str, float]) -> float:
    """max(Fx RMS, Fz RMS) of a ``ripple`` dict [N]."""
    return max(metrics["fx_rms_N"], metrics["fz_rms_N"])


def fit_summary(com: CalibratedModels, clearance: float) -> dict[str, Any]:
    """The fit's figures: data, conditioning, residual, estimates against the truth."""
    fit: FitResult = com.fit
    tol = com.plant.tolerances
    m = com.measurements
    true_delta = tol.coil_offsets - tol.coil_offsets.mean()
    true_scale = tol.amp_gains / tol.amp_gains.mean()
    protocol = LAB_PROTOCOL if com.growth is not None else SweepProtocol()
    return {
        "readings": fit.readings,
        "budget": protocol.max_readings,
        "protocol": {
            "currents_A": list(protocol.currents),
            "clearances_mm": [g * 1e3 for g in protocol.clearances],
            "step_mm": protocol.step * 1e3,
            "positions": int(np.unique(m.px).size),
            "force_noise_N": float(m.sigma[0]),
            "torque_noise_Nm": float(m.sigma[2]),
        },
        "per_coil_rank": None if com.growth is None else com.growth.rank,
        "per_coil_cv_error": None if com.growth is None else list(com.growth.cv_error),
        "iterations": fit.iterations,
        "converged": fit.converged,
        "condition": fit.condition,
        "coil_condition": fit.coil_condition,
        "residual_rms": {
            "fx_N": float(fit.residual_rms[0]),
            "fz_N": float(fit.residual_rms[1]),
            "ty_Nm": float(fit.residual_rms[2]),
        },
        "coil_offset_estimated_um": (fit.model.coil_offsets * 1e6).tolist(),
        "coil_offset_true_um": (true_delta * 1e6).tolist(),
        "scale_estimated": fit.gains.tolist(),
        "scale_true": true_scale.tolist(),
        "offset_estimated_mA": (fit.offsets * 1e3).tolist(),
        "offset_true_mA": (tol.amp_offsets / tol.amp_gains.mean() * 1e3).tolist(),
        "held_out": held_out_error(com, clearance, protocol.step),
    }


def readings_study(
    act: LinearMaglevActuator,
    plant: TrueMaglevActuator,
    com: CalibratedModels,
    *,
    clearance: float,
    wrench: np.ndarray,
    fit_seed: int,
    steps: tuple[float, ...] = READING_STEPS,
    schemes: tuple[int, ...] = (5, 8),
) -> list[dict[str, Any]]:
    """Held-out error and fitted ripple against the number of readings (one draw)."""
    rows = []
    for step in steps:
        c = CalibratedModels.build(
            act,
            plant,
            calibration_seed=0,
            fit_seed=fit_seed,
            protocol=SweepProtocol(step=step, clearances=LAB_PROTOCOL.clearances),
            calibration=com.calibration,
            lab=LabSettings(),
        )
        ripple = {}
        for n in schemes:
            x = np.linspace(*act.scheme(n).stroke, 2001)
            err = c.true_wrench("fitted", n, x, clearance, wrench) - wrench
            ripple[str(n)] = rms_force(ripple_metrics(err))
        held = held_out_error(c, clearance, step)
        rows.append(
            {
                "step_mm": step * 1e3,
                "readings": c.fit.readings,
                "held_out_max_error_pct": 100.0 * held["max_error_fraction"],
                "ripple_rms_N": ripple,
                "condition": c.fit.condition,
            }
        )
    return rows


def generalisation(
    act: LinearMaglevActuator,
    *,
    draws: tuple[int, ...],
    schemes: list[int],
    clearance: float,
    wrench: np.ndarray,
    calibration_seed: int,
    fit_seed: int,
) -> dict[str, Any]:
    """Open-loop ripple of section V and of the fitted model on other tolerance draws."""
    out: dict[str, Any] = {}
    for d in draws:
        plant = TrueMaglevActuator(seed=d, imperfections=Imperfections())
        com = CalibratedModels.build(
            act, plant, calibration_seed=calibration_seed, fit_seed=fit_seed, lab=LabSettings()
        )
        per: dict[str, Any] = {}
        for n in schemes:
            x = np.linspace(*act.scheme(n).stroke, 4001)
            row = {}
            for name in ("section_v", "fitted"):
                m = ripple_metrics(com.true_wrench(name, n, x, clearance, wrench) - wrench)
                row[name] = {key: m[key] for key in ("fx_rms_N", "fz_rms_N", "ty_rms_Nm")}
            per[str(n)] = row
        per["held_out_max_error_pct"] = (
            100.0 * held_out_error(com, clearance, LAB_PROTOCOL.step)["max_error_fraction"]
        )
        out[str(d)] = per
    return out


def _check(name: str, value: float, limit: float, upper: bool = True) -> dict[str, Any]:
    met = value <= limit if upper else value >= limit
    return {"target": name, "value": value, "limit": limit, "met": bool(met)}


def targets(
    schemes: dict[str, dict[str, Any]], fit: dict[str, Any], general: dict[str, Any]
) -> list[dict[str, Any]]:
    """Every figure of the measured-Γ issue against its limit (draw 1 and the others)."""
    out = []
    for key, s in schemes.items():
        n = int(key)
        rm = s["ripple_models"]
        fitted, sec = rms_force(rm["fitted"]), rms_force(rm["section_v"])
        out.append(_check(f"{n} coils: fitted ripple RMS [N]", fitted, RIPPLE_LIMIT[n]))
        out.append(
            _check(f"{n} coils: section V / fitted ripple", sec / fitted, SECTION_V_FACTOR, False)
        )
        out.append(_check(f"{n} coils: fitted Ty RMS [N·m]", rm["fitted"]["ty_rms_Nm"], TY_LIMIT))
        tm = s.get("tracking_models")
        if tm is not None:
            fast, ref = tm["fitted"]["fast"], tm["section_v"]["fast"]
            if n >= 8:
                out.append(
                    _check(
                        f"{n} coils: fitted fast-move θ peak [µrad]",
                        fast["theta_peak_urad"],
                        THETA_LIMIT_URAD,
                    )
                )
            else:
                out.append(
                    _check(
                        f"{n} coils: fitted fast-move x peak [µm] (≤ section V's)",
                        fast["x_peak_um"],
                        ref["x_peak_um"],
                    )
                )
    out.append(
        _check(
            "held-out force error, largest coil [% of peak]",
            100.0 * fit["held_out"]["max_error_fraction"],
            100.0 * HELD_OUT_LIMIT,
        )
    )
    for d, per in general.items():
        for key, row in per.items():
            if not key.isdigit():
                continue
            n = int(key)
            fitted, sec = rms_force(row["fitted"]), rms_force(row["section_v"])
            out.append(
                _check(
                    f"draw {d}, {n} coils: fitted ripple RMS [N] (1.5× limit)",
                    fitted,
                    GENERALISATION_SLACK * RIPPLE_LIMIT[n],
                )
            )
            out.append(
                _check(
                    f"draw {d}, {n} coils: section V / fitted (limit / 1.5)",
                    sec / fitted,
                    SECTION_V_FACTOR / GENERALISATION_SLACK,
                    False,
                )
            )
            out.append(
                _check(
                    f"draw {d}, {n} coils: fitted Ty RMS [N·m] (1.5× limit)",
                    row["fitted"]["ty_rms_Nm"],
                    GENERALISATION_SLACK * TY_LIMIT,
                )
            )
        out.append(
            _check(
                f"draw {d}: held-out force error [% of peak] (1.5× limit)",
                per["held_out_max_error_pct"],
                GENERALISATION_SLACK * 100.0 * HELD_OUT_LIMIT,
            )
        )
    return out
