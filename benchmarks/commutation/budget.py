"""The error budget of ``coilbench commutation`` (issue 24).

Each imperfection of :class:`~plants.maglev.true_params.Imperfections` alone, none, and
all together, on tolerance draw 1: the plant is drawn, calibrated (section V), its
measurement chain calibrated as a good lab would (:func:`~plants.maglev.calibration.calibrate_lab`),
measured with :data:`~plants.maglev.calibrated.LAB_PROTOCOL` and fitted; then the
open-loop ripple of the nominal, section V and fitted models at the held-out 2 mm
clearance, the same fit without the warm amplifier trim and the thermal compensation
(``fitted_no_trim``: what the sweeps alone give), and the
same fit without the chain calibration (today's two-clearance protocol,
``fitted_raw_lab``), which show what the trim and the chain calibration remove. The fit's
residual against the load cell's noise is what the readings themselves can detect.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.calibrated import CalibratedModels
from plants.maglev.calibration import LabSettings
from plants.maglev.true import TrueMaglevActuator
from plants.maglev.true_params import IMPERFECTIONS, Imperfections

from ..report import md_table
from .true import ripple_metrics

__all__ = ["BUDGET_MODELS", "budget_report", "budget_rows", "error_budget"]

#: Models of each budget row (``fitted_no_trim``: the lab-grade fit without the warm
#: amplifier trim and the thermal compensation, what the sweeps alone give;
#: ``fitted_raw_lab``: the fit without any chain calibration).
BUDGET_MODELS = ("nominal", "section_v", "fitted", "fitted_no_trim", "fitted_raw_lab")
KEYS = ("fx_rms_N", "fz_rms_N", "ty_rms_Nm")


def budget_rows() -> dict[str, Imperfections]:
    """``none``, ``all`` and one row per imperfection (its default σ alone)."""
    rows = {"none": Imperfections.none(), "all": Imperfections()}
    rows.update({name: Imperfections.only(name) for name in IMPERFECTIONS})
    return rows


def _ripple(
    com: CalibratedModels, name: str, n: int, x: np.ndarray, clearance: float, wrench: np.ndarray
) -> dict[str, float]:
    m = ripple_metrics(com.true_wrench(name, n, x, clearance, wrench) - wrench)
    return {k: m[k] for k in KEYS}


def error_budget(
    act: LinearMaglevActuator,
    *,
    schemes: list[int],
    clearance: float,
    wrench: np.ndarray,
    seeds: dict[str, int],
    samples: int = 2001,
    progress: Any = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``error_budget`` per scheme and row, and what the fit residual detects per row.

    Returns ``(budget, detection)``: ``budget[str(n)][row][model]`` has the three RMS
    figures; ``detection[row]`` the fit's residual RMS over the load cell's 1σ per
    component (all coils, and the worst coil), with the chain calibrated.
    """
    budget: dict[str, Any] = {str(n): {} for n in schemes}
    detection: dict[str, Any] = {}
    lab = LabSettings()
    for row, imp in budget_rows().items():
        plant = TrueMaglevActuator(seed=seeds["tolerances"], imperfections=imp)
        com = CalibratedModels.build(
            act,
            plant,
            calibration_seed=seeds["load_cell_noise"],
            fit_seed=seeds["fit_load_cell"],
            oracle=False,
            lab=lab,
        )
        raw = CalibratedModels.build(
            act,
            plant,
            calibration_seed=seeds["load_cell_noise"],
            fit_seed=seeds["fit_load_cell"],
            oracle=False,
            calibration=com.calibration,
        )
        untrimmed = replace(com, trim=None, thermal_scale=1.0)
        for n in schemes:
            x = np.linspace(*act.scheme(n).stroke, samples)
            budget[str(n)][row] = {
                "nominal": _ripple(com, "nominal", n, x, clearance, wrench),
                "section_v": _ripple(com, "section_v", n, x, clearance, wrench),
                "fitted": _ripple(com, "fitted", n, x, clearance, wrench),
                "fitted_no_trim": _ripple(untrimmed, "fitted", n, x, clearance, wrench),
                "fitted_raw_lab": _ripple(raw, "fitted", n, x, clearance, wrench),
            }
        m = com.measurements
        base = com.fit if com.growth is None else com.growth.base
        resid = m.wrench - base.predict(m)
        per_coil = np.array(
            [np.sqrt(np.mean(resid[m.coil == k] ** 2, axis=0)) for k in range(plant.n_coils)]
        )
        detection[row] = {
            "residual_over_noise": (base.residual_rms / m.sigma).tolist(),
            "worst_coil_residual_over_noise": (per_coil.max(axis=0) / m.sigma).tolist(),
            "grown_residual_over_noise": (com.fit.residual_rms / m.sigma).tolist(),
            "raw_lab_residual_over_noise": (raw.fit.residual_rms / m.sigma).tolist(),
            "per_coil_rank": None if com.growth is None else com.growth.rank,
            "readings": com.fit.readings,
        }
        if progress is not None:
            progress(row)
    return budget, detection


def _force(r: dict[str, float]) -> float:
    return max(r["fx_rms_N"], r["fz_rms_N"])


def budget_report(budget: dict[str, Any], detection: dict[str, Any]) -> str:
    """The budget section of ``report.md``: the table, then what is removed, detected, hidden."""
    schemes = list(budget)
    rows = list(next(iter(budget.values())))
    head = [
        "imperfection",
        *(f"{n}: sec. V / fitted / sweeps only (raw lab) [mN]" for n in schemes),
    ]
    head += ["residual / noise (Fx, Fz, Ty)", "worst coil", "rank"]
    table = []
    for row in rows:
        cells: list[Any] = [row]
        for n in schemes:
            b = budget[n][row]
            cells.append(
                f"{1e3 * _force(b['section_v']):.0f} / {1e3 * _force(b['fitted']):.1f} / "
                f"{1e3 * _force(b['fitted_no_trim']):.1f} ({1e3 * _force(b['fitted_raw_lab']):.1f})"
            )
        d = detection[row]
        cells.append(", ".join(f"{v:.2f}" for v in d["residual_over_noise"]))
        cells.append(", ".join(f"{v:.2f}" for v in d["worst_coil_residual_over_noise"]))
        cells.append(d["per_coil_rank"])
        table.append(cells)
    none = detection["none"]["residual_over_noise"]
    seen, hidden = [], []
    for row in rows:
        if row in ("none", "all"):
            continue
        d = detection[row]["residual_over_noise"]
        w = detection[row]["worst_coil_residual_over_noise"]
        wn = detection["none"]["worst_coil_residual_over_noise"]
        if any(a > 1.02 * b for a, b in zip(d, none, strict=True)) or any(
            a > 1.05 * b for a, b in zip(w, wn, strict=True)
        ):
            seen.append(row)
        else:
            hidden.append(row)
    first = schemes[0]
    removed = [
        r
        for r in rows
        if r not in ("none", "all")
        and _force(budget[first][r]["fitted"]) < 0.5 * _force(budget[first][r]["fitted_raw_lab"])
    ]
    warm = [
        r
        for r in rows
        if r not in ("none", "all")
        and _force(budget[first][r]["fitted"]) < 0.7 * _force(budget[first][r]["fitted_no_trim"])
    ]
    dominant = sorted(
        (r for r in rows if r not in ("none", "all")),
        key=lambda r: -_force(budget[first][r]["fitted"]),
    )
    return f"""## Error budget (issue 24: reality the models do not contain)

Tolerance draw 1 with each imperfection alone at its default magnitude
(`plants/maglev/true_params.py`, `Imperfections`; docs/true_plant.md), none of them and all
of them; open-loop ripple max(Fx RMS, Fz RMS) at the held-out 2 mm clearance. "fitted" is
the fit after the lab-grade calibration of the measurement chain (load cell against
reference masses, clearance by touch-down, four clearances, `LAB_PROTOCOL`), then the
amplifiers re-measured warm and the model scaled for the magnets' estimated temperature;
"sweeps only" is the same fit without these two warm steps; "raw lab" is the in-family
protocol on the uncalibrated chain. The residual columns are the shared-profile fit's
residual RMS over the load cell's 1σ noise (1.0 = noise alone), over all coils and for the
worst coil, before the per-coil growth; "rank" is the growth's cross-validated rank.

{md_table(head, table)}

* **What the lab-grade protocol removes** (chain calibration, grown family and warm
  steps; {first} coils, fitted ripple halved or better against the raw lab): {
        ", ".join(removed) or "nothing"
    }.
* **What the warm steps remove** (the amplifier trim and the thermal compensation:
  fitted below 0.7 of "sweeps only" at {first} coils): {", ".join(warm) or "nothing"}; their
  own errors cost the `none` row {1e3 * _force(budget[first]["none"]["fitted"]):.1f} against
  {1e3 * _force(budget[first]["none"]["fitted_no_trim"]):.1f} mN.
* **What the fit residual detects** (residual above the `none` row's by > 2 %, or the
  worst coil's by > 5 %): {", ".join(seen) or "nothing"}.
* **What nothing here detects** (the readings fit as well as without it): {
        ", ".join(hidden) or "nothing"
    }. Such an error is consistent with a slightly different actuator, so the
  readings cannot tell it apart; only an independent reference can (reference masses, a
  gauge, a re-calibration when warm).
* **Largest fitted contributions** ({first} coils): {
        ", ".join(f"{r} {1e3 * _force(budget[first][r]['fitted']):.1f} mN" for r in dominant[:3])
    }; all together {1e3 * _force(budget[first]["all"]["fitted"]):.1f} mN, none
  {1e3 * _force(budget[first]["none"]["fitted"]):.1f} mN.
"""
