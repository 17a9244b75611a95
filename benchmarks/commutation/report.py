"""The true-plant sections of the ``coilbench commutation`` report."""

from __future__ import annotations

from typing import Any

import numpy as np

from plants._params import markdown_table
from plants.maglev.true import effective_force_depth

from ..constants import SWEEP_SPEED
from ..report import md_figures, md_table
from .true import (
    FAST_ACCEL,
    FAST_FRACTION,
    FAST_SPEED,
    JERK_TIME,
    PLANAR_REFERENCE,
    SEEDS,
    TrueBench,
)

__all__ = ["RIPPLE_CELLS", "RIPPLE_HEADS", "ripple_cells", "true_plant_report"]

#: The six ``ripple`` keys in table order (RMS, then peak; Fx, Fz, Ty).
RIPPLE_CELLS = ("fx_rms_N", "fz_rms_N", "ty_rms_Nm", "fx_peak_N", "fz_peak_N", "ty_peak_Nm")


#: Their column heads.
RIPPLE_HEADS = (
    "Fx RMS [N]",
    "Fz RMS [N]",
    "Ty RMS [N·m]",
    "Fx peak [N]",
    "Fz peak [N]",
    "Ty peak [N·m]",
)


def ripple_cells(r: dict[str, Any]) -> list[float]:
    """The six ``ripple`` figures of ``r`` in table order."""
    return [r[key] for key in RIPPLE_CELLS]


def _ripple_table(schemes: dict[str, dict[str, Any]], demand: float) -> str:
    """Open-loop ripple per scheme: RMS and peak, nominal and calibrated commutation."""
    rows = []
    for n, s in schemes.items():
        r, c = s["ripple"], s["ripple"]["calibrated"]
        rows.append(
            [
                n,
                *ripple_cells(r),
                c["fx_rms_N"],
                c["fz_rms_N"],
                c["ty_rms_Nm"],
                c["fx_peak_N"],
                c["fz_peak_N"],
                100.0 * max(c["fx_rms_N"], c["fz_rms_N"]) / demand,
            ]
        )
    return md_table(
        [
            "active",
            *RIPPLE_HEADS,
            "cal. Fx RMS [N]",
            "cal. Fz RMS [N]",
            "cal. Ty RMS [N·m]",
            "cal. Fx peak [N]",
            "cal. Fz peak [N]",
            "cal. RMS / 10 N [%]",
        ],
        rows,
    )


def _sources_table(schemes: dict[str, dict[str, Any]]) -> str:
    """Ripple RMS per cause: finite array, harmonics, coil offsets (raw and calibrated)."""
    names = (
        ("finite_array_only", "finite array only"),
        ("with_harmonics", "+ 3rd/5th harmonics"),
        ("coil_offsets_only", "coil offsets only (+ harmonics)"),
        ("coil_offsets_calibrated", "coil offsets, calibrated"),
    )
    rows = []
    for n, s in schemes.items():
        src = s["ripple"]["sources"]
        rows.append([n] + [src[key]["fx_rms_N"] for key, _ in names])
        rows[-1] += [src[key]["fz_rms_N"] for key, _ in names]
    heads = ["active"] + [f"Fx RMS: {label} [N]" for _, label in names]
    heads += [f"Fz RMS: {label} [N]" for _, label in names]
    return md_table(heads, rows)


def _tracking_table(schemes: dict[str, dict[str, Any]], kind: str) -> str:
    """Closed-loop errors, currents, slew and voltage per scheme for one move ``kind``."""
    rows = []
    for n, s in schemes.items():
        t = s["tracking"][kind]
        rows.append(
            [
                n,
                t.get("top_speed_m_per_s", SWEEP_SPEED),
                t["x_rms_um"],
                t["x_peak_um"],
                t["z_rms_um"],
                t["z_peak_um"],
                t["theta_rms_urad"],
                t["theta_peak_urad"],
                t["peak_current_A"],
                t["max_slew_A_per_s"],
                t["peak_voltage_V"],
                100.0 * t["voltage_headroom_used"],
                int(t["saturated_samples"]),
            ]
        )
    return md_table(
        [
            "active",
            "speed [m/s]",
            "x RMS [µm]",
            "x peak [µm]",
            "z RMS [µm]",
            "z peak [µm]",
            "θ RMS [µrad]",
            "θ peak [µrad]",
            "peak current [A]",
            "peak \\|di/dt\\| [A/s]",
            "peak voltage [V]",
            "supply used [%]",
            "saturated samples",
        ],
        rows,
    )


def _calibration_table(bench: TrueBench) -> str:
    """Per coil: crossing, true and estimated offsets, amplifier offset over gain."""
    c = bench.calibration_summary()
    rows = []
    for k in range(len(c["coil_offset_true_um"])):
        rows.append(
            [
                k + 1,
                c["crossing_order_m"][k],
                c["crossing_px_mm"][k],
                c["coil_offset_true_um"][k],
                c["coil_offset_estimated_um"][k],
                c["coil_offset_estimated_um"][k] - c["coil_offset_true_um"][k],
                c["amp_offset_over_gain_true_mA"][k],
                c["amp_offset_over_gain_estimated_mA"][k],
                c["amp_gain_true"][k],
            ]
        )
    return md_table(
        [
            "coil",
            "m",
            "crossing px [mm]",
            "δ true [µm]",
            "δ estimated [µm]",
            "error [µm]",
            "o/g true [mA]",
            "o/g estimated [mA]",
            "gain (not corrected)",
        ],
        rows,
    )


def _plant_section(bench: TrueBench) -> str:
    """The true plant: magnet array, coil bundles, harmonics, seeded tolerances, parameters."""
    tp = bench.plant.params
    mode = "`--quick` (the slow sweep covers only 3 mm)" if bench.quick else "default size"
    return f"""## The true plant (docs/true_plant.md)

A finite magnet array ({tp.base.array_length * 1e3:g} mm, 2-D Fourier/charge model of the
x-wave, strong side down) acting on coils with a {tp.bundle_width * 1e3:.3g} × {tp.coil_height * 1e3:g} mm bundle
cross-section, underside harmonics h3 = {tp.harmonic_3:g}, h5 = {tp.harmonic_5:g}, and seeded
tolerances (seed {SEEDS["tolerances"]}; load-cell noise seed {SEEDS["load_cell_noise"]}):
coil offsets σ = {tp.coil_offset_std * 1e3:g} mm, amplifier offsets σ = {tp.amp_offset_std * 1e3:g} mA,
gains σ = {tp.amp_gain_std * 100:g} %. Its first harmonic equals the commutation model far from the
array ends (a test); its torque acts {effective_force_depth(tp) * 1e3:.3g} mm below the coil top
(height centroid plus the couple inside each bundle), the model's `force_depth` =
{tp.base.force_depth * 1e3:g} mm. Run: {mode}.

{markdown_table(tp.table())}"""


def _calibration_section(bench: TrueBench) -> str:
    """The calibration of section V: procedure and the per-coil estimates."""
    return f"""### Calibration (section V)

Per coil, alone: constant command 2 A and zero command, a ±2 mm sweep around the crossing
px = c_k + m·τn nearest the translator centre inside the 5-coil stroke, a line fit of
Fx(I) − Fx(0) near the crossing (slope sign checked), and the offset over gain from the
zero-command wrench (load-cell noise 0.02 N). The end coils (m = ±3) sit 64 mm off centre,
inside the array's edge zone, so their estimate is biased by the end field.

{_calibration_table(bench)}"""


def _ripple_section(schemes: dict[str, dict[str, Any]], bench: TrueBench) -> str:
    """Open-loop ripple on the true plant, nominal and calibrated, and its sources."""
    demand = float(np.max(np.abs(bench.wrench)))
    return f"""### Open-loop ripple on the true plant (analogue of Figs. 13-18)

True minus demanded wrench over the constant-wrench sweep (RMS and peak, mean included),
with the nominal commutation and with the calibrated one (coil positions and amplifier
offsets corrected). Demand: Fx = Fz = {demand:g} N.

{_ripple_table(schemes, demand)}

Where it comes from (RMS, nominal commutation unless noted; the coil-offset columns have
harmonics but no amplifier errors):

{_sources_table(schemes)}"""


def _tracking_section(schemes: dict[str, dict[str, Any]], bench: TrueBench) -> str:
    """Closed-loop tracking: the loop, the slow sweep, the fast move with and without compensation."""
    ref = PLANAR_REFERENCE
    return f"""### Closed-loop tracking on the true plant

PID + acceleration and gravity feed-forward per DOF (crossover 100 Hz), {1e-3 * bench.model.params.sample_rate:g} kHz,
one sample of computation delay, calibrated commutation with delay compensation, R-L coils
behind 1 kHz PI current loops with a ±{bench.model.params.supply_voltage:g} V supply, gravity on.
Planar actuator of ref. [10]: {ref["x_um"]:g} µm and {ref["theta_urad"]:g} µrad at 1.4 m/s and 14 m/s².

Slow sweep (0.02 m/s along the stroke less 1 mm at each end):

{_tracking_table(schemes, "slow")}

Fast move ({FAST_ACCEL:g} m/s², up to {FAST_SPEED:g} m/s or the top speed that fits
{FAST_FRACTION * 100:g} % of the stroke, jerk ramps {JERK_TIME * 1e3:g} ms):

{_tracking_table(schemes, "fast")}

Fast move without delay compensation of the commutation:

{_tracking_table(schemes, "fast_uncompensated")}"""


def _delay_compensation_note(schemes: dict[str, dict[str, Any]]) -> str:
    """Peak errors of the first scheme's fast move without → with delay compensation."""
    first = next(iter(schemes))
    on, off = schemes[first]["tracking"]["fast"], schemes[first]["tracking"]["fast_uncompensated"]
    return f"""Delay compensation, {first} active coils at {on["top_speed_m_per_s"]:.3g} m/s: peak z error
{off["z_peak_um"]:.3g} → {on["z_peak_um"]:.3g} µm, peak θ error {off["theta_peak_urad"]:.3g} →
{on["theta_peak_urad"]:.3g} µrad, peak x error {off["x_peak_um"]:.3g} → {on["x_peak_um"]:.3g} µm."""


def true_plant_report(
    schemes: dict[str, dict[str, Any]], bench: TrueBench, plots: list[str]
) -> str:
    """Markdown: true plant, calibration, ripple, tracking, figures."""
    sections = [
        _plant_section(bench),
        _calibration_section(bench),
        _ripple_section(schemes, bench),
        _tracking_section(schemes, bench),
        _delay_compensation_note(schemes),
        md_figures(plots),
    ]
    return "\n\n".join(sections) + "\n"
