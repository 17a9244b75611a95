"""``coilbench commutation``: the paper's commutation experiment (seed 000 §V) and more.

Constant wrench Fx = 10 N, Fz = 10 N, Ty = 0, mechanical clearance 2 mm, θ = 0, the
translator swept over each scheme's whole stroke at 0.02 m/s; the commutation model's
currents, losses, slew and conditioning per number of active coils (5 to 10). On the true
plant (:mod:`benchmarks.commutation.true`): the open-loop wrench ripple before and after
calibration, and closed-loop tracking on the slow sweep and the fast move.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.calibrated import MODEL_LABELS, MODELS, CalibratedModels
from plants.maglev.calibration import LabSettings
from plants.maglev.measurement import save_csv
from plants.maglev.true import TrueMaglevActuator
from plants.maglev.true_params import ThermalModel

from ..constants import CLEARANCE, SWEEP_SPEED, WRENCH
from ..options import scheme_counts
from ..report import (
    Progress,
    atomic_write_json,
    atomic_write_text,
    md_figures,
    md_table,
    run_meta,
    save_figure,
)
from .budget import budget_report, budget_rows, error_budget
from .fitted import (
    GENERALISATION_DRAWS,
    READING_STEPS,
    fit_summary,
    generalisation,
    readings_study,
    targets,
)
from .plots import delay_plot, readings_plot, ripple_models_plot, tracking_plot, wrench_plot
from .report import true_plant_report
from .report_models import models_report
from .true import SEEDS, TrueBench, ripple_metrics

__all__ = [
    "CLEARANCE",
    "DEFAULT_ACTIVE",
    "HELP",
    "NAME",
    "ORDER",
    "OUTPUTS",
    "PLAIN_QUICK",
    "SWEEP_SPEED",
    "TAKES_ACTIVE",
    "WRENCH",
    "add_arguments",
    "check_options",
    "options",
    "run",
    "summary",
    "sweep",
]

NAME = "commutation"
#: One line for ``coilbench --help`` and the index.
HELP = "5-10 (or --active) coils on the maglev actuator: loss, stroke, slew, ripple, tracking"
#: Its place in a plain ``coilbench``.
ORDER = 10
#: A plain ``coilbench`` runs it at its size (--quick or default).
PLAIN_QUICK = False
#: Folders written under ``--out`` besides its own: none.
OUTPUTS: tuple[str, ...] = ()
DEFAULT_ACTIVE = (5, 6, 7, 8, 9, 10)
#: ``--active`` selects the schemes (5-10 coils).
TAKES_ACTIVE = True


def sweep(act: LinearMaglevActuator, n_active: int, step: float) -> dict[str, Any]:
    """Sweep one scheme over its stroke with position ``step`` [m]; all per-sample data."""
    sch = act.scheme(n_active)
    lo, hi = sch.stroke
    k = int(np.ceil((hi - lo) / step)) + 1
    x = np.linspace(lo, hi, k)
    w = np.broadcast_to(WRENCH, (k, 3))
    currents = act.commutate_trajectory(w, x, CLEARANCE, n_active=n_active)
    gam = act.effectiveness_many(x, CLEARANCE, 0.0)
    d = sch.full_weights_many(x)
    achieved = np.einsum("kmn,kn->km", gam, currents)
    gram = np.einsum("kmn,kn,kpn->kmp", gam, d, gam)
    return {
        "x": x,
        "currents": currents,
        "loss_W": act.loss_W(currents),
        "achieved": achieved,
        "cond": np.linalg.cond(gram),
        "alpha": sch.alpha_of(x),
    }


def scheme_metrics(
    act: LinearMaglevActuator, n_active: int, data: dict[str, Any]
) -> dict[str, Any]:
    """The per-scheme figures of ``commutation/results.json``."""
    sch = act.scheme(n_active)
    x, i = data["x"], data["currents"]
    dt = np.diff(x) / SWEEP_SPEED
    di = np.abs(np.diff(i, axis=0))
    slew = di / dt[:, None]
    err = np.max(np.abs(data["achieved"] - WRENCH), axis=1) / np.max(np.abs(WRENCH))
    switches = np.flatnonzero(np.diff(data["alpha"]) != 0)
    jump_at_switch = float(np.max(di[switches])) if switches.size else 0.0
    lo, hi = sch.stroke
    return {
        "stroke_mm": (hi - lo) * 1e3,
        "stroke_tau_n": (hi - lo) / act.params.tau_n,
        "stroke_limits_mm": [lo * 1e3, hi * 1e3],
        "switch_periods": sch.switch_periods,
        "alphas": list(sch.alphas),
        "mean_loss_W": float(np.mean(data["loss_W"])),
        "peak_loss_W": float(np.max(data["loss_W"])),
        "peak_current_A": float(np.max(np.abs(i))),
        "max_slew_A_per_s": float(np.max(slew)),
        "max_wrench_error": float(np.max(err)),
        "cond_gram_min": float(np.min(data["cond"])),
        "cond_gram_max": float(np.max(data["cond"])),
        "cond_gram_median": float(np.median(data["cond"])),
        "max_step_change_A": float(np.max(di)),
        "max_step_change_at_switch_A": jump_at_switch,
        "samples": int(x.size),
        "step_um": float((x[1] - x[0]) * 1e6),
    }


def _currents_plot(act: LinearMaglevActuator, n: int, data: dict[str, Any], out: Path) -> str:
    """currents_<n>.png: every coil's current along one scheme's stroke, α windows marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sch = act.scheme(n)
    fig, ax = plt.subplots(figsize=(9, 4.2))
    x_mm = data["x"] * 1e3
    for k in range(act.n_coils):
        ik = data["currents"][:, k]
        if np.any(ik != 0):
            ax.plot(x_mm, ik, lw=1.2, label=f"coil {k + 1}")
    for a in sch.alphas:
        start = sch.alpha_start(a) * 1e3
        ax.axvline(start, color="0.6", lw=0.6, ls="--")
        ax.text(
            start + 0.5 * sch.pitch * 1e3,
            0.96,
            f"α={a}",
            transform=ax.get_xaxis_transform(),
            ha="center",
            va="top",
            fontsize=8,
            color="0.3",
        )
    ax.set_xlabel("translator position $p_x$ [mm]")
    ax.set_ylabel("coil current [A]")
    ax.set_title(f"{n} active coils: Fx = 10 N, Fz = 10 N, Ty = 0, clearance 2 mm, θ = 0")
    ax.legend(ncol=1, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)
    name = f"currents_{n}.png"
    save_figure(fig, out / name)
    return name


def _loss_plot(sweeps: dict[int, dict[str, Any]], out: Path) -> str:
    """loss.png: the ohmic loss along the stroke, one line per scheme."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    for n, data in sweeps.items():
        ax.plot(data["x"] * 1e3, data["loss_W"], label=f"{n} active coils")
    ax.set_xlabel("translator position $p_x$ [mm]")
    ax.set_ylabel("ohmic loss Σ R i² [W]")
    ax.set_title("Ohmic loss along the stroke (constant wrench)")
    ax.grid(alpha=0.3)
    ax.legend()
    save_figure(fig, out / "loss.png")
    return "loss.png"


def _plots(act: LinearMaglevActuator, sweeps: dict[int, dict[str, Any]], out: Path) -> list[str]:
    """The model's PNGs: the currents of each scheme, then the loss; their names."""
    names = [_currents_plot(act, n, data, out) for n, data in sweeps.items()]
    names.append(_loss_plot(sweeps, out))
    return names


def _model_intro(act: LinearMaglevActuator) -> str:
    """Title and the experiment: wrench, clearance, sweep speed, model parameters."""
    p = act.params
    return f"""# Commutation along the stroke (seed 000, section V)

Constant wrench Fx = 10 N, Fz = 10 N, Ty = 0 N·m; mechanical clearance 2 mm; θ = 0; the
translator swept over each scheme's whole stroke at {SWEEP_SPEED} m/s. Currents from the
closed form of eq. 16 with the raised-cosine outer-coil weights of eqs. 13-15. Model:
τ = {p.tau * 1e3:g} mm (τn = {p.tau_n * 1e3:.3f} mm), {p.n_coils} coils at 3/2·τn,
R = {p.resistance:g} Ω per coil (estimate; see docs/parameters.md)."""


def _scheme_table(schemes: dict[str, dict[str, Any]]) -> str:
    """Per scheme: stroke, switch periods, loss, current, slew, wrench error, conditioning."""
    keys = (
        "stroke_mm",
        "stroke_tau_n",
        "switch_periods",
        "mean_loss_W",
        "peak_loss_W",
        "peak_current_A",
        "max_slew_A_per_s",
        "max_wrench_error",
        "cond_gram_min",
        "cond_gram_max",
    )
    return md_table(
        [
            "active",
            "stroke [mm]",
            "stroke [τn]",
            "switch periods",
            "mean loss [W]",
            "peak loss [W]",
            "peak current [A]",
            "peak \\|di/dt\\| [A/s]",
            "max rel. wrench error",
            "cond(ΓDΓᵀ) min",
            "cond(ΓDΓᵀ) max",
        ],
        [[n, *(s[k] for k in keys)] for n, s in schemes.items()],
    )


def _continuity_section(schemes: dict[str, dict[str, Any]]) -> str:
    """The largest current step between sweep points, overall and at an α switch."""
    keys = ("samples", "step_um", "max_step_change_A", "max_step_change_at_switch_A")
    table = md_table(
        [
            "active",
            "samples",
            "step [µm]",
            "largest step change [A]",
            "largest change at an α switch [A]",
        ],
        [[n, *(s[k] for k in keys)] for n, s in schemes.items()],
    )
    return (
        "Continuity: the largest change of any current between neighbouring sweep points, and the\n"
        "largest at an α switch (it shrinks in proportion to the step; no jump at switches).\n\n"
        + table
    )


_CONDITIONING_NOTE = """The conditioning of Γ D Γᵀ along the stroke is the paper's "position-dependent
sensitivity": the model error that reaches the wrench scales with it."""


def _report(schemes: dict[str, dict[str, Any]], plots: list[str], act: LinearMaglevActuator) -> str:
    """The model part of ``report.md``: experiment, per-scheme table, continuity, figures."""
    sections = [
        _model_intro(act),
        _scheme_table(schemes),
        _continuity_section(schemes),
        _CONDITIONING_NOTE,
        md_figures(plots),
    ]
    return "\n\n".join(sections) + "\n"


def run(
    out: Path, *, quick: bool = False, active: list[int] | None = None, verbose: bool = True
) -> dict[str, Any]:
    """Run the experiment, write ``report.md``, ``results.json`` and PNGs into ``out``."""
    schemes_n = check_options(active=active)
    act = LinearMaglevActuator()
    # 4 kHz sample rate at 0.02 m/s is a 5 µm step; --quick uses 0.25 mm
    step = 0.25e-3 if quick else SWEEP_SPEED / act.params.sample_rate
    rows = budget_rows()
    prog = Progress(NAME, 2 * len(schemes_n) + 4 + len(rows), enabled=verbose)
    bench = TrueBench(act, WRENCH, CLEARANCE, quick, lab=LabSettings())
    prog.step(
        f"true plant with {len(bench.imperfections.active())} imperfections, calibrations, "
        f"{bench.models.fit.readings}-reading fit"
    )
    in_family = CalibratedModels.build(
        act,
        TrueMaglevActuator(seed=SEEDS["tolerances"]),
        calibration_seed=SEEDS["load_cell_noise"],
        fit_seed=SEEDS["fit_load_cell"],
    )
    prog.step("the in-family plant of the measured-Γ issue, its calibration and fit")
    sweeps: dict[int, dict[str, Any]] = {}
    schemes: dict[str, dict[str, Any]] = {}
    ripples: dict[int, dict[str, Any]] = {}
    runs: dict[int, dict[str, Any]] = {}
    for n in schemes_n:
        sweeps[n] = sweep(act, n, step)
        schemes[str(n)] = scheme_metrics(act, n, sweeps[n])
        ripples[n] = bench.ripple(n, sweeps[n]["x"])
        schemes[str(n)]["ripple_models"] = ripples[n]["metrics"].pop("models")
        schemes[str(n)]["ripple"] = ripples[n]["metrics"]
        schemes[str(n)]["ripple_models_in_family"] = {
            name: ripple_metrics(
                in_family.true_wrench(name, n, sweeps[n]["x"], CLEARANCE, WRENCH) - WRENCH
            )
            for name in MODELS
        }
        prog.step(f"{n} active coils, {sweeps[n]['x'].size} samples, ripple")
        schemes[str(n)]["tracking"], runs[n] = bench.tracking(n)
        schemes[str(n)]["tracking_models"], _ = bench.tracking_models(n, runs[n])
        fast = schemes[str(n)]["tracking"]["fast"]
        schemes[str(n)]["headroom"] = {
            "fast_max_slew_A_per_s": fast["max_slew_A_per_s"],
            "fast_peak_voltage_V": fast["peak_voltage_V"],
            "fast_voltage_headroom_used": fast["voltage_headroom_used"],
            "supply_voltage_V": act.params.supply_voltage,
            "peak_current_A": fast["peak_current_A"],
            "peak_current_limit_A": act.params.peak_current,
        }
        prog.step(f"{n} active coils, closed loop")
    budget, detection = error_budget(
        act,
        schemes=schemes_n,
        clearance=CLEARANCE,
        wrench=WRENCH,
        seeds=dict(SEEDS),
        samples=501 if quick else 2001,
        progress=lambda row: prog.step(f"error budget: {row}"),
    )
    for n in schemes_n:
        schemes[str(n)]["error_budget"] = budget[str(n)]
    measured = _measured_models(act, bench, schemes, schemes_n, quick)
    measured["error_budget_detection"] = detection
    measured["imperfections"] = {
        p.name: {"value": p.value, "unit": p.unit, "source": p.source}
        for p in bench.imperfections.table()
    }
    lab_draw = bench.plant.lab
    measured["thermal_model"] = {
        p.name: {"value": p.value, "unit": p.unit, "source": p.source}
        for p in (lab_draw.thermal if lab_draw is not None else ThermalModel()).table()
    }
    trim = bench.models.trim
    measured["warm_steps"] = {
        "magnet_temperature_K": 0.0 if lab_draw is None else lab_draw.magnet_temperature,
        "remanence_scale_true": bench.plant.remanence_scale,
        "remanence_scale_estimated": bench.models.thermal_scale,
        "amp_offset_drift_true_mA": None
        if lab_draw is None
        else (lab_draw.amp_offset_drift * 1e3).tolist(),
        "amp_offset_drift_estimated_mA": None
        if trim is None
        else (trim.offset_shift * 1e3).tolist(),
    }
    prog.step("readings study and other tolerance draws")
    out.mkdir(parents=True, exist_ok=True)
    # the simulated lab's readings (after its load-cell calibration), for a user's own path:
    # plants.maglev.measurement.load_csv -> fit_profile -> grow_per_coil -> model.save
    save_csv(bench.models.measurements, out / "readings_lab.csv")
    plots = _plots(act, sweeps, out)
    true_plots = [
        wrench_plot(
            n, sweeps[n]["x"], sweeps[n]["achieved"], r["true_raw"], r["true_calibrated"], out
        )
        for n, r in ripples.items()
    ]
    true_plots.append(tracking_plot(runs, out))
    first = schemes_n[0]
    true_plots.append(delay_plot(first, runs[first], out))
    curves = {
        n: (sweeps[n]["x"], {name: r["models"][name] - WRENCH for name in MODELS})
        for n, r in ripples.items()
    }
    model_plots = [
        ripple_models_plot(curves, MODEL_LABELS, out),
        readings_plot(
            measured["readings_study"],
            measured["fit"]["budget"],
            measured["fit"]["readings"],
            out,
        ),
    ]
    results = {
        "schemes": schemes,
        "wrench": WRENCH.tolist(),
        "clearance_m": CLEARANCE,
        "sweep_speed_m_per_s": SWEEP_SPEED,
        "calibration": bench.calibration_summary(),
        "measured_models": measured,
        "plots": plots + true_plots + model_plots,
        "readings_csv": "readings_lab.csv",
        "meta": run_meta(dict(SEEDS)),
    }
    atomic_write_json(out / "results.json", results)
    text = (
        _report(schemes, plots, act)
        + "\n"
        + true_plant_report(schemes, bench, true_plots)
        + "\n"
        + models_report(schemes, measured, model_plots)
        + "\n"
        + budget_report(budget, detection)
    )
    atomic_write_text(out / "report.md", text)
    return results


def _measured_models(
    act: LinearMaglevActuator,
    bench: TrueBench,
    schemes: dict[str, dict[str, Any]],
    schemes_n: list[int],
    quick: bool,
) -> dict[str, Any]:
    """The fit, the readings study, the other draws, the targets (``measured_models``)."""
    fit = fit_summary(bench.models, CLEARANCE)
    study = readings_study(
        act,
        bench.plant,
        bench.models,
        clearance=CLEARANCE,
        wrench=WRENCH,
        fit_seed=SEEDS["fit_load_cell"],
        steps=(2e-3, 1e-3) if quick else READING_STEPS,
    )
    general = generalisation(
        act,
        draws=GENERALISATION_DRAWS[:1] if quick else GENERALISATION_DRAWS,
        schemes=schemes_n,
        clearance=CLEARANCE,
        wrench=WRENCH,
        calibration_seed=SEEDS["load_cell_noise"],
        fit_seed=SEEDS["fit_load_cell"],
    )
    return {
        "models": dict(MODEL_LABELS),
        "fit": fit,
        "readings_study": study,
        "generalisation": general,
        "targets": targets(schemes, fit, general),
        "force_scale_sensitivity": {
            str(n): bench.force_scale_sensitivity(n) for n in schemes_n if n <= 7
        },
    }


def summary(results: dict[str, Any]) -> str:
    """A plain-text table for the terminal."""
    head = (
        f"{'active':>6} {'stroke mm':>10} {'periods':>7} {'mean W':>8} {'peak W':>8} "
        f"{'peak A':>7} {'max err':>9} {'Fx rip N':>9} {'cal N':>7} {'fast x um':>9} "
        f"{'θ urad':>7} {'v m/s':>6}"
    )
    lines = [head]
    for n, s in results["schemes"].items():
        rip = s.get("ripple", {})
        fast = s.get("tracking", {}).get("fast", {})
        lines.append(
            f"{n:>6} {s['stroke_mm']:10.2f} {s['switch_periods']:7d} {s['mean_loss_W']:8.3f} "
            f"{s['peak_loss_W']:8.3f} {s['peak_current_A']:7.3f} {s['max_wrench_error']:9.2e} "
            f"{rip.get('fx_rms_N', float('nan')):9.3f} "
            f"{rip.get('calibrated', {}).get('fx_rms_N', float('nan')):7.3f} "
            f"{fast.get('x_peak_um', float('nan')):9.2f} "
            f"{fast.get('theta_peak_urad', float('nan')):7.1f} "
            f"{fast.get('top_speed_m_per_s', float('nan')):6.3f}"
        )
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of this subcommand besides the common ones: none."""


def options(args: argparse.Namespace) -> dict[str, Any]:
    """Its own options from the parsed namespace: none."""
    return {}


def check_options(*, quick: bool = False, active: list[int] | None = None) -> list[int]:
    """The schemes to run: ``--active``'s coil counts (each 5-10, none twice) or
    :data:`DEFAULT_ACTIVE`; a ProblemError naming ``--active`` otherwise."""
    return scheme_counts(active, DEFAULT_ACTIVE)
