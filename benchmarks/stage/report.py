"""``report.md`` of ``coilbench stage``: paper vs ours."""

from __future__ import annotations

from typing import Any

from plants._params import markdown_table
from plants.dual_coil.stage import DualCoilStage

from ..report import md_table
from .experiments import MODES
from .plots import LABEL as _LABEL

__all__ = ["report_md"]


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{v:.1f}"


def report_md(results: dict[str, Any], stage: DualCoilStage, pngs: list[str]) -> str:
    """The Markdown report."""
    exps = results["experiments"]
    rows = []
    for name, e in exps.items():
        p = e["paper"]
        if "rmse_um" not in p.get("macro", {}):
            continue
        ours, alloc = e["improvement_pct"], e["allocation_improvement_pct"]
        printed = p["printed_improvement_pct"]
        comp = p["improvement_from_values_pct"]
        rows.append(
            [
                name,
                f"{p['macro']['rmse_um']:g} / {p['macro']['maxe_um']:g}",
                f"{e['macro']['rmse_um']:.3f} / {e['macro']['maxe_um']:.3f}",
                f"{p['macro_micro']['rmse_um']:g} / {p['macro_micro']['maxe_um']:g}",
                f"{e['macro_micro']['rmse_um']:.3f} / {e['macro_micro']['maxe_um']:.3f}",
                f"{e['allocation']['rmse_um']:.3f} / {e['allocation']['maxe_um']:.3f}",
                f"{_pct(printed['rmse'])} / {_pct(printed['maxe'])}",
                f"{comp['rmse']:.1f} / {comp['maxe']:.1f}",
                ", ".join(p["printed_mismatch"]) or "–",
                f"{ours['rmse']:.1f} / {ours['maxe']:.1f}",
                f"{alloc['rmse']:.1f} / {alloc['maxe']:.1f}",
            ]
        )
    table2 = md_table(
        [
            "experiment",
            "paper macro RMSE / MAXE [µm]",
            "ours macro",
            "paper macro+micro",
            "ours macro+micro",
            "ours allocation",
            "paper printed % (RMSE / MAXE)",
            "% from paper's values",
            "printed % off",
            "ours % macro+micro",
            "ours % allocation",
        ],
        rows,
    )
    enc_rows = [
        [n, *(f"{e[m]['rmse_encoder_um']:.3f} / {e[m]['maxe_encoder_um']:.3f}" for m in MODES)]
        for n, e in exps.items()
    ]
    enc = md_table(["experiment", *(_LABEL[m] for m in MODES)], enc_rows)
    st = exps["step_5mm"]
    step = md_table(
        [
            "mode",
            "hold RMSE [nm]",
            "hold MAXE [nm]",
            "ramp + settling RMSE [µm]",
            "ramp + settling MAXE [µm]",
            "paper band [nm]",
        ],
        [
            [
                _LABEL[m],
                st[m]["rmse_um"] * 1e3,
                st[m]["maxe_um"] * 1e3,
                st[m]["ramp_and_settling"]["rmse_um"],
                st[m]["ramp_and_settling"]["maxe_um"],
                {"macro": "±40", "macro_micro": "±10"}.get(m, "–"),
            ]
            for m in MODES
        ],
    )
    ev_rows = [[n, *(_events(e[m]["events"]) for m in MODES)] for n, e in exps.items()]
    events = md_table(["experiment", *(_LABEL[m] for m in MODES)], ev_rows)
    nf = results["no_force_compensation"]
    nofc = md_table(
        ["case", "RMSE [µm]", "MAXE [µm]", "paper RMSE [µm]", "paper MAXE [µm]"],
        [
            ["macro + micro, F-I blocks off", nf["rmse_um"], nf["maxe_um"], 8.01, 24.88],
            [
                "macro + micro, F-I blocks on",
                nf["with_compensation"]["rmse_um"],
                nf["with_compensation"]["maxe_um"],
                0.058,
                0.136,
            ],
            [
                "macro only, F-I off",
                nf["macro_only_without"]["rmse_um"],
                nf["macro_only_without"]["maxe_um"],
                None,
                None,
            ],
            [
                "macro only, F-I on",
                nf["macro_only_with"]["rmse_um"],
                nf["macro_only_with"]["maxe_um"],
                None,
                None,
            ],
            [
                "macro + micro, F-I off, plant-parameters §4.2 curves unscaled",
                nf["stand_in_curves_unscaled"]["rmse_um"],
                nf["stand_in_curves_unscaled"]["maxe_um"],
                None,
                None,
            ],
        ],
    )
    res = results["resolution"]
    res_rows = [[f"seed {s}", *(v[m] for m in MODES)] for s, v in res["seeds"].items()]
    res_rows.append(["paper", 50, 10, None])
    restab = md_table(["run", *(_LABEL[m] for m in MODES)], res_rows)
    detail_rows = []
    for m in MODES:
        for size, d in res["detail"][m]["sizes"].items():
            detail_rows.append(
                [
                    _LABEL[m],
                    size,
                    " ".join(f"{v:.1f}" for v in d["rise_nm"]),
                    " ".join(f"{v:.1f}" for v in d["noise_nm"]),
                    all(d["resolved"]),
                ]
            )
    resdetail = md_table(
        ["mode", "step [nm]", "plateau rises [nm]", "holding noise (rms) [nm]", "all resolved"],
        detail_rows,
    )
    idf = results["identification"]
    idm = idf["micro_coil"]
    idtab = md_table(
        [
            "quantity",
            "simulated plant",
            "paper eq. 20 (macro)",
            "identified (macro coil)",
            "error [%]",
            "identified (micro coil)",
            "error [%]",
            "paper (micro coil)",
        ],
        [
            [
                q,
                idf["true"][k],
                idf["paper"][k],
                idf[k],
                idf["error_pct"][k],
                idm[k],
                idm["error_pct"][k],
                idm["paper"][k],
            ]
            for q, k in (("m [kg]", "m_kg"), ("c [N·s/m]", "c_Ns_per_m"), ("k [N/m]", "k_N_per_m"))
        ]
        + [
            ["fit [%]", None, 94.0, idf["fit_pct"], None, idm["fit_pct"], None, 91.0],
            [
                "natural frequency [Hz]",
                stage.params.natural_frequency,
                21.78,
                idf["natural_frequency_Hz"],
                None,
                idm["natural_frequency_Hz"],
                None,
                21.76,
            ],
        ],
    )
    stab = results["stability"]
    sel = [r for r in stab["rows"] if r["n"] == 200.0]
    stab1 = md_table(
        [
            "gains",
            "error unit",
            "Kp",
            "max pole modulus, macro loop",
            "max pole modulus, macro + micro",
        ],
        [[r["gains"], r["error_unit"], r["kp"], r["macro"], r["macro_micro"]] for r in sel],
        digits=5,
    )
    sel2 = [r for r in stab["rows"] if r["error_unit"] == "m"]
    stab2 = md_table(
        ["gains", "N [1/s]", "Kp", "max pole modulus, macro", "max pole modulus, macro + micro"],
        [[r["gains"], r["n"], r["kp"], r["macro"], r["macro_micro"]] for r in sel2],
        digits=5,
    )
    micro_alone = md_table(
        ["micro Kp [N/N] (Ki 18)", "max pole modulus, micro loop alone"],
        list(stab["micro_alone"].items()),
        digits=5,
    )
    marg = md_table(
        [
            "Kp",
            "gain margin [dB]",
            "phase margin [deg]",
            "gain crossover [Hz]",
            "phase crossover [Hz]",
        ],
        [
            [
                kp,
                v["gain_margin_dB"],
                v["phase_margin_deg"],
                v["gain_crossover_Hz"],
                v["phase_crossover_Hz"],
            ]
            for kp, v in stab["macro_margins"].items()
        ],
    )
    ns = md_table(
        ["experiment : N", "macro RMSE / MAXE [µm]", "macro + micro RMSE / MAXE [µm]"],
        [
            [k, _ns_cell(v["macro"]), _ns_cell(v["macro_micro"])]
            for k, v in results["derivative_filter_sensitivity"].items()
        ],
    )
    msens = results.get("model_sensitivity") or {}
    if msens:
        sens_rows = [
            [
                f"k_uncertainty = {u}",
                f"{v['macro']['rmse_um']:.3f} / {v['macro']['maxe_um']:.3f}",
                f"{v['macro_micro']['rmse_um']:.3f} / {v['macro_micro']['maxe_um']:.3f}",
            ]
            for u, v in msens["k_uncertainty"].items()
        ]
        model_sens = (
            "sine 5 mm 1 Hz, RMSE / MAXE [µm] (paper macro 0.779 / 1.768):\n\n"
            + md_table(["plant", "macro", "macro + micro"], sens_rows)
            + "\n\nResolution [nm] with the noise estimates d2, d4, d6 three to five times larger "
            "(6 µA, 3 µA, 0.1 mN): "
            + ", ".join(f"{_LABEL[m]} {v}" for m, v in msens["noise_x3_resolution_nm"].items())
        )
    else:
        model_sens = "(default size only)"
    mg = results.get("micro_gain_sensitivity") or {}
    if mg:
        mg_rows = []
        for kpm, row in mg.items():
            for name, v in row.items():
                if "unstable_spectral_radius" in v:
                    mg_rows.append([kpm, name, f"unstable ({v['unstable_spectral_radius']:.4f})"])
                else:
                    imp = v["improvement_pct"]
                    mg_rows.append([kpm, name, f"{imp['rmse']:.1f} / {imp['maxe']:.1f}"])
        micro_gain = md_table(
            ["micro Kp [N/N]", "experiment", "macro+micro improvement % (RMSE / MAXE)"], mg_rows
        )
    else:
        micro_gain = "(default size only)"
    demo = md_table(
        [
            "micro current limit",
            "RMSE [µm]",
            "MAXE [µm]",
            "samples limited",
            "of",
            "peak micro current [mA]",
        ],
        [
            [
                k,
                v["rmse_um"],
                v["maxe_um"],
                v["micro_limited_samples"],
                v["samples"],
                v["peak_micro_current_mA"],
            ]
            for k, v in results["micro_limit_demo"].items()
        ],
    )
    checks = md_table(
        ["bad input", "error type", "message / failure"],
        [
            [
                k,
                v.get("error") or "–",
                (v.get("message") or v.get("failure") or "").replace("|", "/"),
            ]
            for k, v in results["input_checks"].items()
        ],
    )
    figs = "\n\n".join(f"![{p}]({p})" for p in pngs)
    mode = "`--quick` (short records, one resolution seed)" if results["quick"] else "default size"
    return f"""# Dual-coil (macro–micro) stage of seed 001

Simulated CEDAPS: mass-spring-damper m = {stage.params.mass} kg, c = {stage.params.damping} N·s/m,
k = {stage.params.stiffness} N/m (eq. 20), macro and micro coils with position- and direction-dependent
force constants (stand-ins for Fig. 5, [ESTIMATE]), 16-bit ±10 V DACs, drives of eqs. 15-16 with
5 kHz bandwidth and supply limits, 10 nm encoder, 1 kHz control. Run at {mode}. Errors are
`r − x` on the **true** position (the encoder-based figures, what the paper could measure, are
listed below). Modes: *macro only* (micro drive off), *macro + micro* = the paper's scheme
(micro PI force loop on F_cmd − P⁻¹y), *allocation* = the project's split (demand on Γ = [K_M, K_µ];
macro current on its DAC grid, micro coil the remainder within its current limit, solved by
`allocator` with backend `{exps["sine_0.5mm_1Hz"]["allocation"]["events"]["allocator_backend"]}`).
See docs/stage.md for the model and every choice.

## Table 2, random path: paper vs ours (RMSE / MAXE in µm)

{table2}

"printed % off": the printed percentage lies outside what the paper's own values allow after
rounding (each value ± half a unit of its last digit, the percentage ± 0.05). §5.1 quotes a
41-80 % MAXE reduction, which matches the values (41.6-80.3 %) rather than the printed
percentages (51.6-70.3 %). Fig. 6 gives 0.058 / 0.136 µm for the same experiment as Table 2's
2.5 mm row (0.066 / 0.188 µm).

Encoder-based errors (µm, RMSE / MAXE):

{enc}

## 5 mm step along the 0.0625 m/s ramp (Fig. 12)

Scored on the hold from 0.5 s after the ramp ends (the micro PI recovers from the ramp, where
its DAC saturates for a few samples); the ramp itself is dominated by the 1.5-sample lag of the
backward-difference feed-forward (≈ 0.0625 m/s × 1.5 ms ≈ 94 µm).

{step}

Hardware events per run (DAC saturation / drive voltage limit / micro limit in the split):

{events}

The split's micro current limit at work (sine 0.5 mm 1 Hz; the allocator returns `wrench_limited`
when the residual of the macro DAC grid needs more micro current than allowed; those samples are
counted, and the commanded micro current stays inside the limit; the peak below is the true drive
current, which adds the micro DAC step of 61 µA and the drive noise):

{demo}

## Removing the Force-to-Current blocks (Fig. 6)

{nofc}

Ratio without / with the F-I blocks: RMSE {nf["ratio_rmse"]:.0f}×, MAXE {nf["ratio_maxe"]:.0f}× (paper 138× and 183×).

## Closed-loop resolution (Fig. 13)

Criterion: {res["criterion"]}. Resolution [nm] (None: not even 100 nm):

{restab}

Detail (seed of the main run):

{resdetail}

## Identification (section 4.1, eq. 20)

0.1 N logarithmic swept sine through the F-I and C-V blocks, open loop; ARX fit of the exact ZOH
structure mapped to continuous m, c, k.

{idtab}

## Stability of the paper's gains in our discrete loop

Linearised loop (inverse blocks exact, quantisers removed), ZOH plant with the 5 kHz drive lag,
largest modulus of the closed-loop poles (stable below 1). N = 200 1/s:

{stab1}

Derivative filter N (error in metres):

{stab2}

Micro PI loop alone:

{micro_alone}

Macro loop margins (python-control, ours N = 200):

{marg}

Micro PI gain (paper scheme; Ki 18):

{micro_gain}

Tracking sensitivity to N:

{ns}

## Sensitivity to the estimated parameters

{model_sens}

## Bad inputs

{checks}

## Parameters

{markdown_table(stage.table())}

## Plots

{figs}
"""


def _ns_cell(v: dict[str, float]) -> str:
    if "holding_noise_nm" in v:
        return f"holding noise {v['holding_noise_nm']:.1f} nm rms"
    return f"{v['rmse_um']:.3f} / {v['maxe_um']:.3f}"


def _events(ev: dict[str, Any]) -> str:
    keys = ("dac_macro", "dac_micro", "volt_macro", "volt_micro", "micro_limited")
    vals = [f"{k}={ev[k]}" for k in keys if ev.get(k)]
    return ", ".join(vals) or "none"
