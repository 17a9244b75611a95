"""``coilbench stage``: dual-coil stage experiments (seed 001).

Sinusoids (Table 2, Figs. 9-10), a random path (Fig. 11), the ramped 5 mm step (Fig. 12),
closed-loop resolution (Fig. 13), the effect of removing the Force-to-Current blocks
(Fig. 6), the swept-sine identification (section 4.1, eq. 20) and the stability of the
paper's gains in our discrete loop. Three controller modes: macro only, the paper's
macro–micro scheme, and the project's allocation split.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from allocator.errors import AllocatorError
from plants.dual_coil.control import (
    PAPER_GAINS,
    ControllerGains,
    check_stable,
    loop_margins,
    max_stable_micro_gain,
    micro_loop_gain_margin,
    spectral_radius,
)
from plants.dual_coil.params import FORCE_CONSTANT_FAMILIES, StageParameters
from plants.dual_coil.sim import simulate
from plants.dual_coil.stage import DualCoilStage

from ..options import no_active
from ..report import Progress, atomic_write_json, atomic_write_text, run_meta
from .ablation import ablation_study, fig6_metrics, table2_metrics
from .experiments import (
    EXPERIMENTS,
    MODES,
    RES_SIZES_NM,
    identify,
    paper_improvements,
    reference,
    resolution_test,
    run_experiment,
)
from .plots import plots
from .report import report_md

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

NAME = "stage"
#: One line for ``coilbench --help`` and the index.
HELP = "the dual-coil stage experiments of seed 001"
#: Its place in a plain ``coilbench``.
ORDER = 30
#: A plain ``coilbench`` runs it at its size (--quick or default).
PLAIN_QUICK = False
#: Folders written under ``--out`` besides its own: none.
OUTPUTS: tuple[str, ...] = ()
#: No coil schemes: no ``--active``.
TAKES_ACTIVE = False
PLANT_SEED = 0
NOISE_SEED = 1
RESOLUTION_SEEDS = (1, 2, 3)
N_SENSITIVITY = (50.0, 100.0, 200.0, 300.0, 400.0, 600.0)


def stability_study(stage: DualCoilStage, quick: bool = False) -> dict[str, Any]:
    """Spectral radius of the loop: paper's gains and our choices."""
    ours = ControllerGains()
    rows: list[dict[str, Any]] = []
    for label, base in (("paper micro PI 2/18", PAPER_GAINS), ("ours micro PI 1/18", ours)):
        for unit, scale in (("m", 1.0), ("mm", 1e3), ("µm", 1e6)):
            for n in (200.0,) if quick else N_SENSITIVITY:
                for kp in (15.0, 120.0, 180.0):
                    g = base.with_(kp=kp, n=n, error_scale=scale)
                    rows.append(
                        {
                            "gains": label,
                            "error_unit": unit,
                            "n": n,
                            "kp": kp,
                            "macro": spectral_radius(stage, g, "macro"),
                            "macro_micro": spectral_radius(stage, g, "macro_micro"),
                        }
                    )
    micro_alone = {
        f"{kpm:g}": spectral_radius(stage, ours.with_(kp_micro=kpm), "micro")
        for kpm in (0.5, 1.0, 1.5, 2.0)
    }
    margins = (
        {}
        if quick  # python-control takes about a second to import
        else {f"{kp:g}": loop_margins(stage, ours.with_(kp=kp)) for kp in (15.0, 120.0, 180.0)}
    )
    margin_cases = {
        "mass only, no drive lag, P only": dict(mass_only=True, drive_lag=False, ki=0.0),
        "+ spring and damper": dict(mass_only=False, drive_lag=False, ki=0.0),
        "+ 5 kHz drive lag": dict(mass_only=False, drive_lag=True, ki=0.0),
        "+ integrator Kiµ = 18 (the loop as simulated)": dict(
            mass_only=False, drive_lag=True, ki=ours.ki_micro
        ),
    }
    micro_margin = {}
    for label, kw in margin_cases.items():
        gm, f = micro_loop_gain_margin(
            stage, float(kw["ki"]), mass_only=bool(kw["mass_only"]), drive_lag=bool(kw["drive_lag"])
        )
        micro_margin[label] = {"gain_margin": gm, "frequency_Hz": f}
    max_kpm = {
        f"{kp:g}": max_stable_micro_gain(stage, ours.with_(kp=kp)) for kp in (15.0, 120.0, 180.0)
    }
    return {
        "rows": rows,
        "micro_alone": micro_alone,
        "macro_margins": margins,
        "micro_loop_gain_margin": micro_margin,
        "max_stable_kp_micro": max_kpm,
    }


def input_checks(stage: DualCoilStage, quick: bool) -> dict[str, Any]:
    """Bad inputs and what they give (typed errors or failures)."""
    out: dict[str, Any] = {}
    t = np.arange(400 if quick else 1000) * stage.params.ts
    ref = 0.5e-3 * np.sin(2 * np.pi * t)
    cases = {
        "reference_beyond_stroke": lambda: simulate(stage, ref * 10.2, mode="macro"),
        "paper_micro_gains": lambda: check_stable(stage, PAPER_GAINS, "macro_micro"),
        "error_in_micrometres": lambda: check_stable(
            stage, ControllerGains(error_scale=1e6), "macro"
        ),
        "derivative_filter_n_4000": lambda: check_stable(stage, ControllerGains(n=4000.0), "macro"),
        "sample_rate_2kHz": lambda: DualCoilStage(
            StageParameters(sample_rate=2000.0)
        ).check_sample_rate(),
    }
    for name, fn in cases.items():
        try:
            fn()
            out[name] = {"error": None, "message": "accepted"}
        except AllocatorError as exc:
            out[name] = {"error": type(exc).__name__, "message": str(exc)}
    sim = simulate(stage, ref, mode="macro_micro", gains=PAPER_GAINS, check_gains=False)
    out["paper_micro_gains_unchecked_run"] = {"error": None, "failure": sim.failure}
    return out


def _no_force_compensation(stage: DualCoilStage, quick: bool) -> tuple[dict[str, Any], Any]:
    exp = next(e for e in EXPERIMENTS if e.name == "sine_2.5mm_1Hz")
    ref, start = reference(exp, stage.params.ts, quick, NOISE_SEED)
    sims = {}
    res: dict[str, Any] = {}
    for mode in ("macro", "macro_micro"):
        for fc in (False, True):
            sim = simulate(stage, ref, mode=mode, force_compensation=fc, seed=NOISE_SEED)
            sims[(mode, fc)] = sim
            res[f"{mode}_{'with' if fc else 'without'}"] = sim.metrics(start)
    stand_in = DualCoilStage(
        StageParameters(
            k_macro_curvature=0.05,
            k_macro_asymmetry=0.025,
            k_micro_curvature=0.03,
            k_micro_asymmetry=0.02,
        ),
        seed=PLANT_SEED,
    )
    unscaled = simulate(
        stand_in, ref, mode="macro_micro", force_compensation=False, seed=NOISE_SEED
    )
    main = res["macro_micro_without"]
    enc = sims[("macro_micro", False)].metrics(start, encoder=True)
    out = {
        "rmse_um": main["rmse_um"],
        "maxe_um": main["maxe_um"],
        "rmse_encoder_um": enc["rmse_um"],
        "maxe_encoder_um": enc["maxe_um"],
        "with_compensation": res["macro_micro_with"],
        "ratio_rmse": main["rmse_um"] / res["macro_micro_with"]["rmse_um"],
        "ratio_maxe": main["maxe_um"] / res["macro_micro_with"]["maxe_um"],
        "macro_only_without": res["macro_without"],
        "macro_only_with": res["macro_with"],
        "stand_in_curves_unscaled": unscaled.metrics(start),
        "paper": {
            "rmse_um": 8.01,
            "maxe_um": 24.88,
            "with_compensation": {"rmse_um": 0.058, "maxe_um": 0.136},
        },
        "experiment": "sine 2.5 mm 1 Hz, macro + micro, averaged 13.5 and 0.5 N/A in the F-I blocks",
    }
    return out, (sims, start)


QUICK_ABLATION_ROWS = ("sine_0.5mm_1Hz", "sine_5mm_1Hz")


def family_comparison(quick: bool) -> dict[str, Any]:
    """Table 2 and Fig. 6 with the previous force-constant curves (``"stand_in_x5"``)."""
    rows = QUICK_ABLATION_ROWS if quick else None
    st = DualCoilStage(StageParameters().with_family("stand_in_x5"), seed=PLANT_SEED)
    return {
        "family": "stand_in_x5",
        "parameters": FORCE_CONSTANT_FAMILIES["stand_in_x5"],
        "table2": table2_metrics(st, quick=quick, seed=NOISE_SEED, rows=rows),
        "fig6": fig6_metrics(st, quick=quick, seed=NOISE_SEED),
    }


def fit_summary() -> dict[str, Any]:
    """The stored force-constant fit (plants/dual_coil/k_fit.json) without its traces."""
    from .fit import stored_fit

    rec = stored_fit()
    keys = (
        "family",
        "theta",
        "bounds",
        "weights",
        "data",
        "cost",
        "residuals",
        "profile",
        "history",
        "nfev",
        "max_nfev",
        "method",
        "command",
    )
    return {k: rec[k] for k in keys if k in rec}


def micro_gain_sensitivity(stage: DualCoilStage, quick: bool) -> dict[str, Any]:
    """Micro-scheme improvement for micro PI gains 1.0 and 1.5 N/N."""
    if quick:
        return {}
    out: dict[str, Any] = {}
    for kpm in (1.0, 1.5):
        row: dict[str, Any] = {}
        for exp in EXPERIMENTS[:6]:
            g = ControllerGains(kp_micro=kpm)
            rho = spectral_radius(stage, g.with_(kp=exp.kp), "macro_micro")
            if rho >= 1.0:
                row[exp.name] = {"unstable_spectral_radius": rho}
                continue
            res, _ = run_experiment(
                stage, exp, quick=False, seed=NOISE_SEED, gains=g, modes=("macro", "macro_micro")
            )
            row[exp.name] = {"improvement_pct": res["improvement_pct"], "spectral_radius": rho}
        out[f"{kpm:g}"] = row
    return out


def micro_limit_demo(stage: DualCoilStage, quick: bool) -> dict[str, Any]:
    """The split with the micro current limited below the residual.

    The macro DAC step is about 1.8 mN, so the residual needs up to about 1.8 mA of micro
    current; with 0.5 mA the allocator reports ``wrench_limited`` in some samples.
    """
    exp = next(e for e in EXPERIMENTS if e.name == "sine_0.5mm_1Hz")
    ref, start = reference(exp, stage.params.ts, quick, NOISE_SEED)
    out: dict[str, Any] = {}
    for limit in (None, 2e-3, 5e-4):
        sim = simulate(stage, ref, mode="allocation", seed=NOISE_SEED, micro_limit=limit)
        key = "hardware" if limit is None else f"{limit * 1e3:g} mA"
        out[key] = {
            **sim.metrics(start),
            "micro_limited_samples": sim.events["micro_limited"],
            "samples": int(sim.t.size),
            "peak_micro_current_mA": float(np.max(np.abs(sim.current_micro)) * 1e3),
        }
    return out


def _n_sensitivity(stage: DualCoilStage, quick: bool) -> dict[str, Any]:
    names = ("sine_0.5mm_1Hz",) if quick else ("sine_0.5mm_1Hz", "sine_0.5mm_10Hz")
    out: dict[str, Any] = {}
    for name in names:
        exp = next(e for e in EXPERIMENTS if e.name == name)
        for n in (100.0, 200.0, 300.0):
            res, _ = run_experiment(
                stage,
                exp,
                quick=quick,
                seed=NOISE_SEED,
                gains=ControllerGains(n=n),
                modes=("macro", "macro_micro"),
            )
            out[f"{name}:N={n:g}"] = {
                m: {k: res[m][k] for k in ("rmse_um", "maxe_um")} for m in ("macro", "macro_micro")
            }
    hold = np.zeros(1000 if quick else 2500)
    for n in (100.0, 200.0, 300.0):
        row = {}
        for mode in ("macro", "macro_micro"):
            sim = simulate(stage, hold, mode=mode, gains=ControllerGains(n=n), seed=NOISE_SEED)
            row[mode] = {"holding_noise_nm": float(np.std(sim.position[500:]) * 1e9)}
        out[f"hold_at_0:N={n:g}"] = row
    return out


def model_sensitivity(quick: bool) -> dict[str, Any]:
    """How the estimated parameters move the results.

    Default size only (empty for ``--quick``).
    """
    if quick:
        return {}
    exp = next(e for e in EXPERIMENTS if e.name == "sine_5mm_1Hz")
    out: dict[str, Any] = {"k_uncertainty": {}, "noise_x3_resolution_nm": {}}
    for u in (0.0, 0.001, 0.003):
        st = DualCoilStage(StageParameters(k_uncertainty=u), seed=PLANT_SEED)
        res, _ = run_experiment(
            st, exp, quick=False, seed=NOISE_SEED, modes=("macro", "macro_micro")
        )
        out["k_uncertainty"][f"{u:g}"] = {
            m: {k: res[m][k] for k in ("rmse_um", "maxe_um")} for m in ("macro", "macro_micro")
        }
    noisy = DualCoilStage(
        StageParameters(current_noise_macro=6e-6, current_noise_micro=3e-6, force_noise=1e-4),
        seed=PLANT_SEED,
    )
    rt = resolution_test(noisy, seed=NOISE_SEED)
    out["noise_x3_resolution_nm"] = {m: rt["modes"][m]["resolution_nm"] for m in MODES}
    out["noise_x3_holding_noise_nm"] = {m: rt["modes"][m]["sizes"]["10"]["noise_nm"] for m in MODES}
    return out


def run(
    out: Path, *, quick: bool = False, active: list[int] | None = None, verbose: bool = True
) -> dict[str, Any]:
    """Run every experiment and write the report into ``out``.

    Writes ``report.md``, ``results.json`` and the PNG plots.
    """
    check_options(active=active)
    stage = DualCoilStage(seed=PLANT_SEED)
    stage.check_sample_rate()
    prog = Progress(NAME, len(EXPERIMENTS) + 6, enabled=verbose)
    stability = stability_study(stage, quick)
    checks = input_checks(stage, quick)
    prog.step("stability and input checks")
    experiments: dict[str, Any] = {}
    traces: dict[str, Any] = {}
    for exp in EXPERIMENTS:
        res, sims = run_experiment(stage, exp, quick=quick, seed=NOISE_SEED)
        res["paper"] = paper_improvements(exp.name)
        experiments[exp.name] = res
        traces[exp.name] = (sims, res["scored_from_s"])
        prog.step(exp.name)
    nofc, nofc_traces = _no_force_compensation(stage, quick)
    prog.step("no force compensation")
    seeds = RESOLUTION_SEEDS[:1] if quick else RESOLUTION_SEEDS
    sizes = (10.0, 20.0, 100.0) if quick else RES_SIZES_NM
    res_runs = {seed: resolution_test(stage, seed=seed, sizes_nm=sizes) for seed in seeds}
    main_res = res_runs[seeds[0]]
    resolution = {
        "criterion": main_res["criterion"],
        "noise_seeds": list(seeds),
        "seeds": {
            str(s): {m: r["modes"][m]["resolution_nm"] for m in MODES} for s, r in res_runs.items()
        },
        "detail": main_res["modes"],
        "paper": {
            "macro": 50.0,
            "macro_micro": 10.0,
            "open_loop_macro": 1040.0,
            "open_loop_micro": 20.0,
        },
    }
    prog.step("resolution")
    ident = {
        coil: identify(stage, quick=quick, seed=NOISE_SEED, coil=coil)
        for coil in ("macro", "micro")
    }
    id_traces = {coil: ident[coil].pop("_trace") for coil in ident}
    prog.step("identification")
    n_sens = _n_sensitivity(stage, quick)
    model_sens = model_sensitivity(quick)
    limit_demo = micro_limit_demo(stage, quick)
    micro_gain = micro_gain_sensitivity(stage, quick)
    ablation = ablation_study(
        stage, quick=quick, seed=NOISE_SEED, rows=QUICK_ABLATION_ROWS if quick else None
    )
    families = {"stand_in_x5": family_comparison(quick)}
    prog.step("ablation and force-constant families")
    out.mkdir(parents=True, exist_ok=True)
    pngs = plots(out, stage, traces, nofc_traces, main_res, ident, id_traces, quick)
    prog.step("plots")
    results: dict[str, Any] = {
        "experiments": experiments,
        "resolution_nm": {m: main_res["modes"][m]["resolution_nm"] for m in MODES},
        "resolution": resolution,
        "identification": {**ident["macro"], "micro_coil": ident["micro"]},
        "no_force_compensation": nofc,
        "stability": stability,
        "derivative_filter_sensitivity": n_sens,
        "model_sensitivity": model_sens,
        "micro_limit_demo": limit_demo,
        "micro_gain_sensitivity": micro_gain,
        "ablation": ablation,
        "force_constant_fit": fit_summary(),
        "force_constant_families": families,
        "input_checks": checks,
        "gains": {"ours": ControllerGains().__dict__, "paper": PAPER_GAINS.__dict__},
        "plant": {p.name: p.value for p in stage.table()},
        "quick": quick,
        "plots": pngs,
        "meta": run_meta({"plant_seed": PLANT_SEED, "noise_seed": NOISE_SEED}),
    }
    atomic_write_json(out / "results.json", results)
    atomic_write_text(out / "report.md", report_md(results, stage, pngs))
    return results


def summary(results: dict[str, Any]) -> str:
    """A plain-text table for the terminal."""
    head = f"{'experiment':<17} {'macro rmse/maxe um':>19} {'macro+micro':>15} {'allocation':>15} {'paper m+m':>13}"
    lines = [head]
    for name, e in results["experiments"].items():
        pm = e["paper"].get("macro_micro", {})
        paper = f"{pm['rmse_um']:.3f}/{pm['maxe_um']:.3f}" if "rmse_um" in pm else "band 10 nm"
        lines.append(
            f"{name:<17} {e['macro']['rmse_um']:9.3f}/{e['macro']['maxe_um']:<9.3f} "
            f"{e['macro_micro']['rmse_um']:7.3f}/{e['macro_micro']['maxe_um']:<7.3f} "
            f"{e['allocation']['rmse_um']:7.3f}/{e['allocation']['maxe_um']:<7.3f} {paper:>13}"
        )
    r, nf, idf = (
        results["resolution_nm"],
        results["no_force_compensation"],
        results["identification"],
    )
    lines.append(
        f"resolution [nm]: macro {r['macro']}, macro+micro {r['macro_micro']}, allocation "
        f"{r['allocation']} (paper 50 / 10)"
    )
    lines.append(
        f"no F-I blocks: {nf['rmse_um']:.3f}/{nf['maxe_um']:.3f} um ({nf['ratio_rmse']:.0f}x; paper 8.01/24.88)"
    )
    lines.append(
        f"identified m {idf['m_kg']:.4f} kg, c {idf['c_Ns_per_m']:.3f} Ns/m, k {idf['k_N_per_m']:.1f} N/m"
    )
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of this subcommand besides the common ones: none."""


def options(args: argparse.Namespace) -> dict[str, Any]:
    """Its own options from the parsed namespace: none."""
    return {}


def check_options(*, quick: bool = False, active: list[int] | None = None) -> None:
    """Refuse ``--active``: the dual-coil stage has no coil schemes (ProblemError)."""
    no_active(active, NAME, "the dual-coil stage (no coil schemes)")
