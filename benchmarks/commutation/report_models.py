"""The measured-Γ sections of the ``coilbench commutation`` report."""

from __future__ import annotations

from typing import Any

from plants.maglev.calibrated import MODELS

from ..report import md_figures, md_table
from .fitted import rms_force
from .report import RIPPLE_HEADS, ripple_cells

__all__ = ["models_report"]


def _intro(fit: dict[str, Any]) -> str:
    p = fit["protocol"]
    return f"""## Commutation on the actuator as built: measured Γ models

Four commutation models drive the same true plant (draw 1), each through its own
closed-form plan (eq. 16 with its Γ and its amplifier correction):

* **nominal**: eqs. 3-6 at the nominal coil centres, no correction;
* **section V**: eqs. 3-6 at the calibrated coil centres, amplifier offsets corrected;
* **fitted**: one coil-force profile shared by all coils (edge zone and harmonics
  included), per-coil position offsets, amplifier scales and offsets, identified by
  regularised least squares from single-coil load-cell sweeps (docs/true_plant.md);
* **oracle**: the true field tabulated at the true coil centres with the true amplifier
  gains and offsets corrected. An upper bound that a lab cannot have, never a calibration.

The fitted model saw {fit["readings"]} load-cell readings (budget {fit["budget"]}): each
coil alone at {", ".join(f"{c:g}" for c in p["currents_A"])} A, at
{" and ".join(f"{g:g}" for g in p["clearances_mm"])} mm clearance, {p["positions"]} positions
{p["step_mm"]:g} mm apart across the 5-coil stroke, load-cell noise {p["force_noise_N"]:g} N and
{p["torque_noise_Nm"] * 1e3:g} mN·m. It never saw the field, the offsets or the gains; the 2 mm
clearance of every result below was held out."""


def _ripple_table(schemes: dict[str, dict[str, Any]]) -> str:
    rows = []
    for n, s in schemes.items():
        rm = s["ripple_models"]
        sec = rms_force(rm["section_v"])
        for name in MODELS:
            r = rm[name]
            rows.append([n, name, *ripple_cells(r), sec / max(rms_force(r), 1e-300)])
    return md_table(
        ["active", "model", *RIPPLE_HEADS, "section V / this (RMS)"],
        rows,
    )


def _tracking_table(schemes: dict[str, dict[str, Any]]) -> str:
    rows = []
    for n, s in schemes.items():
        for name in MODELS:
            slow, fast = s["tracking_models"][name]["slow"], s["tracking_models"][name]["fast"]
            rows.append(
                [
                    n,
                    name,
                    slow["x_rms_um"],
                    slow["x_peak_um"],
                    slow["theta_peak_urad"],
                    fast["top_speed_m_per_s"],
                    fast["x_peak_um"],
                    fast["z_peak_um"],
                    fast["theta_peak_urad"],
                ]
            )
    return md_table(
        [
            "active",
            "model",
            "slow x RMS [µm]",
            "slow x peak [µm]",
            "slow θ peak [µrad]",
            "fast speed [m/s]",
            "fast x peak [µm]",
            "fast z peak [µm]",
            "fast θ peak [µrad]",
        ],
        rows,
    )


def _fit_section(fit: dict[str, Any]) -> str:
    r, h = fit["residual_rms"], fit["held_out"]
    rows = [
        [
            k + 1,
            fit["coil_offset_true_um"][k],
            fit["coil_offset_estimated_um"][k],
            fit["coil_offset_estimated_um"][k] - fit["coil_offset_true_um"][k],
            fit["scale_true"][k],
            fit["scale_estimated"][k],
            fit["offset_true_mA"][k],
            fit["offset_estimated_mA"][k],
            100.0 * h["error_fraction_of_peak"][k],
            h["peak_force_N"][k],
        ]
        for k in range(len(fit["scale_true"]))
    ]
    table = md_table(
        [
            "coil",
            "δ true − mean [µm]",
            "δ fitted [µm]",
            "error [µm]",
            "scale true (g/mean g)",
            "scale fitted",
            "offset true [mA]",
            "offset fitted [mA]",
            "held-out error [% of peak]",
            "peak force at 2 A [N]",
        ],
        rows,
    )
    return f"""### The fit

{fit["iterations"]} alternations (converged: {fit["converged"]}); largest condition number of
the regularised normal matrices {fit["condition"]:.3g}, of the per-coil Gauss-Newton Jacobians
{fit["coil_condition"]:.3g}. Residual RMS Fx {r["fx_N"]:.4g} N, Fz {r["fz_N"]:.4g} N, Ty
{r["ty_Nm"] * 1e3:.4g} mN·m: the load cell's noise, so the basis leaves nothing systematic that
the readings can see. Only relative offsets and scales are identifiable (mean δ = 0 and mean
scale = 1 by convention), so the "true" columns are the truth in that gauge. Held-out: at
{h["clearance_mm"]:g} mm and {h["positions"]} positions halfway between the sweep's, at
{h["current_A"]:g} A, the worst Fx or Fz error of each coil as a fraction of its peak force.

{table}"""


def _study_section(study: list[dict[str, Any]]) -> str:
    schemes = list(study[0]["ripple_rms_N"])
    rows = [
        [
            row["step_mm"],
            row["readings"],
            row["held_out_max_error_pct"],
            *(row["ripple_rms_N"][n] for n in schemes),
            row["condition"],
        ]
        for row in study
    ]
    table = md_table(
        [
            "step [mm]",
            "readings",
            "held-out error, worst coil [%]",
            *(f"{n}-coil fitted ripple RMS [N]" for n in schemes),
            "condition",
        ],
        rows,
    )
    return f"""### How many readings (same draw, spacing varied)

{table}"""


def _generalisation_section(general: dict[str, Any]) -> str:
    rows = []
    for d, per in general.items():
        for n, row in per.items():
            if not n.isdigit():
                continue
            fitted, sec = rms_force(row["fitted"]), rms_force(row["section_v"])
            rows.append(
                [
                    d,
                    n,
                    sec,
                    fitted,
                    sec / fitted,
                    row["section_v"]["ty_rms_Nm"],
                    row["fitted"]["ty_rms_Nm"],
                ]
            )
    held = ", ".join(
        f"draw {d}: {per['held_out_max_error_pct']:.3g} %" for d, per in general.items()
    )
    table = md_table(
        [
            "draw",
            "active",
            "section V RMS [N]",
            "fitted RMS [N]",
            "section V / fitted",
            "section V Ty RMS [N·m]",
            "fitted Ty RMS [N·m]",
        ],
        rows,
    )
    return f"""### Other tolerance draws, the same procedure

Each draw calibrated (section V), measured and fitted exactly as draw 1 (open loop, 2 mm).
Held-out force error, worst coil: {held}.

{table}"""


def _targets_section(targets: list[dict[str, Any]], sensitivity: dict[str, Any]) -> str:
    rows = []
    for t in targets:
        if t["met"]:
            verdict = "met"
        else:
            lower = t["limit"] > t["value"]  # an at-least target missed from below
            by = abs(t["value"] - t["limit"])
            pct = 100.0 * by / abs(t["limit"])
            verdict = f"**missed** by {by:.3g} ({pct:.3g} %{', too low' if lower else ''})"
        rows.append([t["target"], t["value"], t["limit"], verdict])
    text = "### Targets\n\n" + md_table(["figure", "value", "limit", "verdict"], rows)
    if sensitivity:
        rows = [
            [
                n,
                s["x_peak_um"]["1"],
                s["mean_gain"],
                s["x_peak_um"]["scaled"],
                s["section_v_x_peak_um"],
            ]
            for n, s in sensitivity.items()
        ]
        table = md_table(
            [
                "active",
                "oracle x peak [µm]",
                "force scale (mean gain)",
                "oracle at that scale [µm]",
                "section V [µm]",
            ],
            rows,
        )
        text += f"""

Why the fast-move x peak of 5-7 coils does not fall below section V's: with the fitted (and
the oracle) commutation the true force is the demanded one, so the x peak of the fast move,
during the deceleration, is the position loop's own, not the commutation's: exact
commutation (the oracle) has it too. Section V leaves the amplifier gains alone, so its
force is short by about the mean gain, and a force slightly short lowers this peak. The
oracle's fast move with its force scaled by the mean gain shows how much of the difference
that alone explains:

{table}

Section V's peak falls at the same instant as the oracle's, with the same sign: its force
error there (short by the gains, plus its 0.2-0.3 N RMS ripple) happens to oppose the loop's
own error. A lower x peak is the position controller's business, not Γ's; this issue leaves
the controller as it is."""
    return text


def models_report(
    schemes: dict[str, dict[str, Any]], measured: dict[str, Any], plots: list[str]
) -> str:
    """Markdown of the measured-Γ part: models, ripple, tracking, fit, budget, draws, targets."""
    sections = [
        _intro(measured["fit"]),
        "### Open-loop ripple at 2 mm, every model\n\n" + _ripple_table(schemes),
        "### Closed loop, every model (slow sweep and fast move, delay compensation on)\n\n"
        + _tracking_table(schemes),
        _fit_section(measured["fit"]),
        _study_section(measured["readings_study"]),
        _generalisation_section(measured["generalisation"]),
        _targets_section(measured["targets"], measured.get("force_scale_sensitivity", {})),
        md_figures(plots),
    ]
    return "\n\n".join(sections) + "\n"
