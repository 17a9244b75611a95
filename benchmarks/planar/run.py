"""``coilbench planar``: the 6-DOF planar actuator on its true plant.

Pose classes over the stroke (active coils, loss, peak current, σ_min), open-loop ripple
of all six wrench components on the true plant, and the closed-loop moves of seed 000's
section VI (x, y, diagonal, rz, and a coil failure) against its 30 µm / 100 µrad
(:mod:`~benchmarks.planar.experiments`); the report with the stator map, current
waveforms and tracking errors (:mod:`~benchmarks.planar.plots`).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..options import no_active
from ..report import Progress, atomic_write_json, atomic_write_text, md_figures, md_table, run_meta
from .experiments import (
    JERK_TIME,
    MOONSHOT,
    MOVES,
    REFERENCE,
    RZ_ACCEL,
    RZ_MOVE,
    RZ_RATE,
    SEEDS,
    Bench,
)
from .plots import plots

__all__ = [
    "HELP",
    "NAME",
    "ORDER",
    "OUTPUTS",
    "PLAIN_QUICK",
    "TAKES_ACTIVE",
    "add_arguments",
    "check_options",
    "options",
    "run",
    "summary",
]

NAME = "planar"
#: One line for ``coilbench --help`` and the index.
HELP = "the 6-DOF planar actuator on its true plant: active coils, ripple, 6-DOF tracking"
#: Its place in a plain ``coilbench``.
ORDER = 50
#: A plain ``coilbench`` runs it at its size (--quick or default).
PLAIN_QUICK = False
#: Folders written under ``--out`` besides its own: none.
OUTPUTS: tuple[str, ...] = ()
#: The planar schedule picks its coils itself: no ``--active``.
TAKES_ACTIVE = False
_DOF_KEYS = (
    ("x", "um"),
    ("y", "um"),
    ("z", "um"),
    ("rx", "urad"),
    ("ry", "urad"),
    ("rz", "urad"),
)
_RIPPLE_RMS = ("fx_rms_N", "fy_rms_N", "fz_rms_N", "tx_rms_Nm", "ty_rms_Nm", "tz_rms_Nm")
_LIMITS = {"peak_current_A": 10.0, "peak_voltage_V": 50.0, "peak_loss_W": 345.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of this subcommand besides the common ones: none."""


def options(args: argparse.Namespace) -> dict[str, Any]:
    """Its own options from the parsed namespace: none."""
    return {}


def check_options(*, quick: bool = False, active: list[int] | None = None) -> None:
    """Refuse ``--active``: the planar schedule chooses its coils (ProblemError)."""
    no_active(active, NAME, "the planar actuator, whose schedule chooses its coils")


def _verdict(m: dict[str, float], ref: dict[str, float]) -> bool:
    xyz = max(m["x_peak_um"], m["y_peak_um"], m["z_peak_um"])
    rot = max(m["rx_peak_urad"], m["ry_peak_urad"], m["rz_peak_urad"])
    return xyz <= ref["xyz_um"] and rot <= ref["rot_urad"]


def run(
    out: Path, *, quick: bool = False, active: list[int] | None = None, verbose: bool = True
) -> dict[str, Any]:
    """Run the planar experiments and write ``report.md``, ``results.json`` and PNGs."""
    check_options(active=active)
    bench = Bench(quick=quick, verbose=verbose)
    prog = Progress(NAME, len(MOVES) + 6, enabled=verbose)
    classes = bench.pose_classes()
    prog.step("pose classes")
    ripple, ripple_traces = bench.ripple()
    depth = bench.calibrate(ripple_traces)
    ripple_cal, _ = bench.ripple(bench.calibrated)
    prog.step("open-loop ripple and calibration")
    tracking, runs, failure, tracking_nominal = bench.tracking(prog)
    limits = {} if quick else bench.limits()  # --quick: skipped (four more runs)
    prog.step("what limits the x move")
    out.mkdir(parents=True, exist_ok=True)
    pngs = plots(out, bench, runs, ripple_traces)
    prog.step("plots")
    counts = [c["active_min"] for c in classes.values()] + [
        c["active_max"] for c in classes.values()
    ]
    results: dict[str, Any] = {
        "tracking": tracking,
        "tracking_nominal": tracking_nominal,
        "coil_failure": failure,
        "calibration": {
            "force_depth_mm": depth * 1e3,
            "model_com_height_mm": bench.calibrated.params.com_height * 1e3,
        },
        "ripple_calibrated": ripple_cal,
        "limits_x_move": limits,
        "active_coils": {"min": min(counts), "max": max(counts)},
        "pose_classes": classes,
        "ripple": ripple,
        "reference": {
            **REFERENCE,
            "moonshot_xyz_um": MOONSHOT["xyz_um"],
            "moonshot_rot_urad": MOONSHOT["rot_urad"],
        },
        "within_reference": {m: _verdict(tracking[m], REFERENCE) for m in MOVES},
        "within_moonshot": {m: _verdict(tracking[m], MOONSHOT) for m in MOVES},
        "limits": _LIMITS,
        "loop": {
            "sample_rate_Hz": bench.params.sample_rate,
            **{k: v for k, v in bench.settings.__dict__.items()},
            "jerk_time_s": JERK_TIME,
            "jerk_m_per_s3": 14.0 / JERK_TIME,
            "rz_move_rad": RZ_MOVE * bench.scale,
            "rz_accel_rad_per_s2": RZ_ACCEL,
            "rz_rate_max_rad_per_s": RZ_RATE,
            "settle_s": bench.settle,
            "after_move_s": bench.dwell_after,
        },
        "plant": {name: value for name, value, _, _ in bench.plant.params.table()},
        "quick": quick,
        "plots": pngs,
        "meta": run_meta(SEEDS),
    }
    atomic_write_json(out / "results.json", results)
    atomic_write_text(out / "report.md", report_md(results))
    prog.step("report")
    return results


def _track_rows(tracking: dict[str, Any]) -> list[list[Any]]:
    rows = []
    for move, m in tracking.items():
        rows.append(
            [move, m["top_speed_m_per_s"]]
            + [m[f"{k}_peak_{u}"] for k, u in _DOF_KEYS]
            + [m["x_rms_um"], m["y_rms_um"], m["z_rms_um"]]
        )
    return rows


#: The tracking tables' columns after the first two (peaks, then RMS of the translations).
_TRACK_COLUMNS = [
    "x pk [µm]",
    "y pk",
    "z pk",
    "rx pk [µrad]",
    "ry pk",
    "rz pk",
    "x rms [µm]",
    "y rms",
    "z rms",
]


def _track_table(tracking: dict[str, Any], first: str, speed: str) -> str:
    """One tracking table of the report: a row per move (or case) of ``tracking``."""
    return md_table([first, speed, *_TRACK_COLUMNS], _track_rows(tracking), digits=3)


def report_md(r: dict[str, Any]) -> str:
    """The report."""
    t, f = r["tracking"], r["coil_failure"]
    quick = (
        "\n**--quick run**: moves at 8 % of their length (far below 1.4 m/s), a coarser "
        "quadrature of the true plant, fewer poses; the figures are not the seed's "
        "scenario.\n"
        if r["quick"]
        else ""
    )
    ok = ", ".join(f"{m}: {'yes' if v else 'no'}" for m, v in r["within_reference"].items())
    moon = ", ".join(f"{m}: {'yes' if v else 'no'}" for m, v in r["within_moonshot"].items())
    lp = r["loop"]
    out = [
        "# coilbench planar: the HPPA-like 6-DOF planar actuator on its true plant",
        quick,
        "The commutation is the model's closed form (eq. 16 through `allocator.Plan`) over "
        "the true plant (finite array with 3rd and 5th harmonics and an edge zone, real "
        "coil bundles at the full 6-DOF pose, seeded coil, shape and amplifier "
        "tolerances; docs/planar.md). Errors are those of the centre of mass over the "
        "whole move and the time after it.",
        "",
        f"Loop: {lp['sample_rate_Hz']:.0f} Hz, {lp['delay_samples']} sample of computation "
        f"delay, PID per DOF at {lp['bandwidth_xy_hz']:.0f} Hz (x, y), "
        f"{lp['bandwidth_z_hz']:.0f} Hz (z), {lp['bandwidth_tilt_hz']:.0f} Hz (rx, ry), "
        f"{lp['bandwidth_rz_hz']:.0f} Hz (rz) with mass/inertia and gravity feed-forward; "
        f"sensor noise {lp['noise_position'] * 1e6:.2g} µm and {lp['noise_angle'] * 1e6:.2g} "
        f"µrad RMS, quantisation {lp['quant_position'] * 1e9:.0f} nm and "
        f"{lp['quant_angle'] * 1e6:.2g} µrad. Moves: 14 m/s², jerk {lp['jerk_m_per_s3']:.0f} "
        f"m/s³, 80 % of the stroke in their direction at 1.4 m/s or the top speed that fits; "
        f"rz: {lp['rz_move_rad'] * 1e3:.3g} mrad at {lp['rz_accel_rad_per_s2']:g} rad/s².",
        "",
        "## Tracking against the seed's 30 µm / 100 µrad",
        "",
        _track_table(t, "move", "top speed [m/s or rad/s]"),
        "",
        f"Within 30 µm / 100 µrad: {ok}. Within the moonshot 10 µm / 30 µrad: {moon}.",
        "",
        f"The commutation of these runs is the model calibrated once on the true plant: "
        f"the open-loop sweeps below (the nominal model's currents, the true wrench as a "
        f"load cell would measure it) give the depth at which the bundles' force acts, "
        f"d = {r['calibration']['force_depth_mm']:.3f} mm below the coil plane, and the "
        f"calibrated model's torque arm uses h + d = "
        f"{r['calibration']['model_com_height_mm']:.3f} mm. With the nominal model (the "
        "force at the coil plane) the same moves give:",
        "",
        _track_table(r["tracking_nominal"], "move", "top speed"),
        "",
        "## What limits it (the x move, one cause removed at a time)",
        "",
        (
            _track_table(
                {"as above": t["x"]}
                | {k: v for k, v in r["limits_x_move"].items() if "error" not in v},
                "case",
                "top speed",
            )
            if r["limits_x_move"]
            else "(not run with --quick)"
        ),
        "",
        "".join(
            f"`{k}` failed: {v['error']}. " for k, v in r["limits_x_move"].items() if "error" in v
        )
        + "`ideal_plant`: the first harmonic of the infinite array over the real bundles, no "
        "tolerances; `no_sensor_noise`: no noise, no quantisation; `no_delay`: no "
        "computation delay; `bandwidth_150Hz`: every loop at 150 Hz.",
        "",
        "## Coil failure",
        "",
        f"Coil {f['coil']} (the most loaded at mid-move) is switched off at "
        f"t = {f['time_s'] * 1e3:.1f} ms of the x move; the schedule sets its weight to 0 at "
        "the same sample.",
        "",
        _track_table({"x move, coil off": f, "x move, intact": t["x"]}, "case", "top speed"),
        "",
        "## Amplifier and copper limits (data sheet ±10 A, ±50 V, 345 W)",
        "",
        md_table(
            [
                "move",
                "peak current [A]",
                "peak voltage [V]",
                "peak loss [W]",
                "mean loss [W]",
                "saturated samples",
            ],
            [
                [
                    m,
                    v["peak_current_A"],
                    v["peak_voltage_V"],
                    v["peak_loss_W"],
                    v["mean_loss_W"],
                    v["saturated_samples"],
                ]
                for m, v in {**t, "coil_failure": f}.items()
            ],
            digits=4,
        ),
        "",
        "## Pose classes over the stroke (model, hover + 14 m/s² along x)",
        "",
        md_table(
            [
                "class",
                "poses",
                "active min",
                "max",
                "full weight min",
                "max",
                "mean loss [W]",
                "peak loss [W]",
                "peak current [A]",
                "σ_min [N/A]",
            ],
            [
                [
                    n,
                    c["poses"],
                    c["active_min"],
                    c["active_max"],
                    c["full_weight_min"],
                    c["full_weight_max"],
                    c["mean_loss_W"],
                    c["peak_loss_W"],
                    c["peak_current_A"],
                    c["sigma_min_N_per_A"],
                ]
                for n, c in r["pose_classes"].items()
            ],
            digits=4,
        ),
        "",
        "## Open-loop ripple on the true plant (true − demanded, mean included)",
        "",
        f"Demand: {r['ripple']['demand']}; the model's closed-form currents through the "
        "seeded amplifiers.",
        "",
        md_table(
            ["sweep", "Fx rms [N]", "Fy rms", "Fz rms", "Tx rms [N·m]", "Ty rms", "Tz rms"],
            [
                [n]
                + [
                    s[k]
                    for k in (
                        "fx_rms_N",
                        "fy_rms_N",
                        "fz_rms_N",
                        "tx_rms_Nm",
                        "ty_rms_Nm",
                        "tz_rms_Nm",
                    )
                ]
                for n, s in {**r["ripple"]["sweeps"], "all": r["ripple"]}.items()
            ],
            digits=4,
        ),
        "",
        "With the calibrated model:",
        "",
        md_table(
            ["sweep", "Fx rms [N]", "Fy rms", "Fz rms", "Tx rms [N·m]", "Ty rms", "Tz rms"],
            [
                [n] + [s[k] for k in _RIPPLE_RMS]
                for n, s in {
                    **r["ripple_calibrated"]["sweeps"],
                    "all": r["ripple_calibrated"],
                }.items()
            ],
            digits=4,
        ),
        "",
        "## Pictures",
        "",
        md_figures(r["plots"]),
        "",
    ]
    return "\n".join(out)


def summary(results: dict[str, Any]) -> str:
    """A plain-text table for the terminal."""
    lines = [f"{'move':<13} {'v [m/s]':>8} {'xyz pk um':>10} {'rot pk urad':>12} {'I pk A':>7}"]
    rows = {**results["tracking"], "coil_failure": results["coil_failure"]}
    for move, m in rows.items():
        xyz = max(m["x_peak_um"], m["y_peak_um"], m["z_peak_um"])
        rot = max(m["rx_peak_urad"], m["ry_peak_urad"], m["rz_peak_urad"])
        lines.append(
            f"{move:<13} {m['top_speed_m_per_s']:8.3g} {xyz:10.3g} {rot:12.3g} "
            f"{m['peak_current_A']:7.3g}"
        )
    a = results["active_coils"]
    lines.append(
        f"active coils {a['min']}-{a['max']}; ripple rms Fx {results['ripple']['fx_rms_N']:.3g} N, "
        f"Fz {results['ripple']['fz_rms_N']:.3g} N, Ty {results['ripple']['ty_rms_Nm']:.3g} N·m "
        "(reference 30 um / 100 urad)"
    )
    return "\n".join(lines)
