"""The tables of ``stage/report.md``, one function per table, from the ``results`` objects.

:mod:`~benchmarks.stage.report` puts them into the report's sections with their prose.
"""

from __future__ import annotations

from typing import Any

from plants.dual_coil.stage import DualCoilStage

from ..report import md_table
from .experiments import MODES
from .plots import LABEL as _LABEL

__all__ = [
    "encoder_table",
    "events_table",
    "identification_table",
    "input_checks_table",
    "micro_alone_table",
    "micro_gain_table",
    "micro_limit_table",
    "model_sensitivity_text",
    "n_sensitivity_table",
    "no_force_compensation_table",
    "resolution_detail_table",
    "resolution_table",
    "stability_margins_table",
    "stability_n200_table",
    "stability_n_table",
    "step_table",
    "table2",
]


def _pct(v: float | None) -> str:
    """A printed percentage, or an en dash when the paper prints none."""
    return "–" if v is None else f"{v:.1f}"


def _table2_row(name: str, e: dict[str, Any]) -> list[Any]:
    """One random-path experiment: paper and ours per mode, and the improvements."""
    p = e["paper"]
    ours, alloc = e["improvement_pct"], e["allocation_improvement_pct"]
    printed = p["printed_improvement_pct"]
    comp = p["improvement_from_values_pct"]
    return [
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


def table2(exps: dict[str, Any]) -> str:
    """Table 2: paper against ours for the experiments the paper gives RMSE / MAXE for."""
    rows = [
        _table2_row(name, e) for name, e in exps.items() if "rmse_um" in e["paper"].get("macro", {})
    ]
    return md_table(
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


def encoder_table(exps: dict[str, Any]) -> str:
    """Encoder-based RMSE / MAXE per experiment and mode."""
    enc_rows = [
        [n, *(f"{e[m]['rmse_encoder_um']:.3f} / {e[m]['maxe_encoder_um']:.3f}" for m in MODES)]
        for n, e in exps.items()
    ]
    return md_table(["experiment", *(_LABEL[m] for m in MODES)], enc_rows)


def step_table(st: dict[str, Any]) -> str:
    """The 5 mm step: hold and ramp-plus-settling errors per mode, the paper's band."""
    return md_table(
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


def _events(ev: dict[str, Any]) -> str:
    """The hardware events of one run that occurred, or ``none``."""
    keys = ("dac_macro", "dac_micro", "volt_macro", "volt_micro", "micro_limited")
    vals = [f"{k}={ev[k]}" for k in keys if ev.get(k)]
    return ", ".join(vals) or "none"


def events_table(exps: dict[str, Any]) -> str:
    """Hardware events per experiment and mode."""
    ev_rows = [[n, *(_events(e[m]["events"]) for m in MODES)] for n, e in exps.items()]
    return md_table(["experiment", *(_LABEL[m] for m in MODES)], ev_rows)


def no_force_compensation_table(nf: dict[str, Any]) -> str:
    """Fig. 6: with and without the Force-to-Current blocks, against the paper."""
    cases = (
        ("macro only, F-I off", "macro_only_without"),
        ("macro only, F-I on", "macro_only_with"),
        (
            "macro + micro, F-I off, plant-parameters §4.2 curves unscaled",
            "stand_in_curves_unscaled",
        ),
    )
    return md_table(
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
            *([label, nf[k]["rmse_um"], nf[k]["maxe_um"], None, None] for label, k in cases),
        ],
    )


def resolution_table(res: dict[str, Any]) -> str:
    """Closed-loop resolution per noise seed and mode, and the paper's."""
    res_rows = [[f"seed {s}", *(v[m] for m in MODES)] for s, v in res["seeds"].items()]
    res_rows.append(["paper", 50, 10, None])
    return md_table(["run", *(_LABEL[m] for m in MODES)], res_rows)


def resolution_detail_table(res: dict[str, Any]) -> str:
    """Per mode and step size: plateau rises, holding noise, whether all resolved."""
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
    return md_table(
        ["mode", "step [nm]", "plateau rises [nm]", "holding noise (rms) [nm]", "all resolved"],
        detail_rows,
    )


def identification_table(idf: dict[str, Any], stage: DualCoilStage) -> str:
    """Identified m, c, k, fit and natural frequency (both coils) against plant and paper."""
    idm = idf["micro_coil"]
    quantities = (("m [kg]", "m_kg"), ("c [N·s/m]", "c_Ns_per_m"), ("k [N/m]", "k_N_per_m"))
    return md_table(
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
            for q, k in quantities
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


def stability_n200_table(stab: dict[str, Any]) -> str:
    """Largest closed-loop pole modulus per gains, error unit and Kp, at N = 200 1/s."""
    sel = [r for r in stab["rows"] if r["n"] == 200.0]
    return md_table(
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


def stability_n_table(stab: dict[str, Any]) -> str:
    """Largest closed-loop pole modulus against the derivative filter N (error in metres)."""
    sel2 = [r for r in stab["rows"] if r["error_unit"] == "m"]
    return md_table(
        ["gains", "N [1/s]", "Kp", "max pole modulus, macro", "max pole modulus, macro + micro"],
        [[r["gains"], r["n"], r["kp"], r["macro"], r["macro_micro"]] for r in sel2],
        digits=5,
    )


def micro_alone_table(stab: dict[str, Any]) -> str:
    """Largest pole modulus of the micro PI loop alone per micro Kp."""
    return md_table(
        ["micro Kp [N/N] (Ki 18)", "max pole modulus, micro loop alone"],
        list(stab["micro_alone"].items()),
        digits=5,
    )


def stability_margins_table(stab: dict[str, Any]) -> str:
    """Gain and phase margins of the macro loop per Kp (python-control)."""
    keys = ("gain_margin_dB", "phase_margin_deg", "gain_crossover_Hz", "phase_crossover_Hz")
    return md_table(
        [
            "Kp",
            "gain margin [dB]",
            "phase margin [deg]",
            "gain crossover [Hz]",
            "phase crossover [Hz]",
        ],
        [[kp, *(v[k] for k in keys)] for kp, v in stab["macro_margins"].items()],
    )


def micro_gain_table(mg: dict[str, Any]) -> str:
    """The paper scheme's improvement per micro Kp and experiment (or its instability)."""
    if not mg:
        return "(default size only)"
    mg_rows = []
    for kpm, row in mg.items():
        for name, v in row.items():
            if "unstable_spectral_radius" in v:
                mg_rows.append([kpm, name, f"unstable ({v['unstable_spectral_radius']:.4f})"])
            else:
                imp = v["improvement_pct"]
                mg_rows.append([kpm, name, f"{imp['rmse']:.1f} / {imp['maxe']:.1f}"])
    return md_table(
        ["micro Kp [N/N]", "experiment", "macro+micro improvement % (RMSE / MAXE)"], mg_rows
    )


def _ns_cell(v: dict[str, float]) -> str:
    """RMSE / MAXE of one run, or its holding noise for the hold experiment."""
    if "holding_noise_nm" in v:
        return f"holding noise {v['holding_noise_nm']:.1f} nm rms"
    return f"{v['rmse_um']:.3f} / {v['maxe_um']:.3f}"


def n_sensitivity_table(ns: dict[str, Any]) -> str:
    """Tracking per experiment and derivative filter N, macro and macro + micro."""
    return md_table(
        ["experiment : N", "macro RMSE / MAXE [µm]", "macro + micro RMSE / MAXE [µm]"],
        [[k, _ns_cell(v["macro"]), _ns_cell(v["macro_micro"])] for k, v in ns.items()],
    )


def model_sensitivity_text(msens: dict[str, Any]) -> str:
    """Tracking per force-constant uncertainty, and the resolution with three times the noise."""
    if not msens:
        return "(default size only)"
    sens_rows = [
        [
            f"k_uncertainty = {u}",
            f"{v['macro']['rmse_um']:.3f} / {v['macro']['maxe_um']:.3f}",
            f"{v['macro_micro']['rmse_um']:.3f} / {v['macro_micro']['maxe_um']:.3f}",
        ]
        for u, v in msens["k_uncertainty"].items()
    ]
    return (
        "sine 5 mm 1 Hz, RMSE / MAXE [µm] (paper macro 0.779 / 1.768):\n\n"
        + md_table(["plant", "macro", "macro + micro"], sens_rows)
        + "\n\nResolution [nm] with the noise estimates d2, d4, d6 three to five times larger "
        "(6 µA, 3 µA, 0.1 mN): "
        + ", ".join(f"{_LABEL[m]} {v}" for m, v in msens["noise_x3_resolution_nm"].items())
    )


def micro_limit_table(demo: dict[str, Any]) -> str:
    """The split's micro current limit: errors, limited samples, peak micro current."""
    keys = ("rmse_um", "maxe_um", "micro_limited_samples", "samples", "peak_micro_current_mA")
    return md_table(
        [
            "micro current limit",
            "RMSE [µm]",
            "MAXE [µm]",
            "samples limited",
            "of",
            "peak micro current [mA]",
        ],
        [[k, *(v[c] for c in keys)] for k, v in demo.items()],
    )


def input_checks_table(checks: dict[str, Any]) -> str:
    """Each bad input: the error type raised and its message (or the failure)."""
    return md_table(
        ["bad input", "error type", "message / failure"],
        [
            [
                k,
                v.get("error") or "–",
                (v.get("message") or v.get("failure") or "").replace("|", "/"),
            ]
            for k, v in checks.items()
        ],
    )
