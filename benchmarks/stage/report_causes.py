"""Tables of the report's "causes" sections: the ablation, the fit, the families.

From the ``results`` objects of :func:`benchmarks.stage.run.run`.
"""

from __future__ import annotations

from typing import Any

from ..report import md_table
from .ablation import LABELS
from .experiments import PAPER_TABLE2

__all__ = [
    "ablation_table",
    "criteria_table",
    "family_table",
    "fit_table",
    "floor_table",
    "micro_gain_ablation_table",
    "micro_margin_table",
    "profile_table",
    "residual_table",
    "split_table",
]


def _short(name: str) -> str:
    return name.replace("sine_", "").replace("_", " ")


def _cell(t2: dict[str, Any], name: str) -> str:
    row = t2.get(name)
    if row is None:
        return "–"
    return f"{row['macro']['rmse_encoder_um']:.3f} / {row['macro_micro']['rmse_encoder_um']:.3f}"


def ablation_table(abl: dict[str, Any]) -> str:
    """Encoder RMSE [µm] (macro / macro + micro) of every row with one source removed."""
    rows_of = abl["rows"]
    names = list(rows_of["baseline"]["table2"])
    header = ["source switched off", *(_short(n) for n in names), "Fig. 6 RMSE / MAXE"]
    paper = [
        "**paper**",
        *(f"{PAPER_TABLE2[n][0]:g} / {PAPER_TABLE2[n][2]:g}" for n in names),
        "8.01 / 24.88",
    ]
    body = [paper]
    for case, row in rows_of.items():
        label = {
            "baseline": "none (all sources present)",
            "all_off": "all sources (the P⁻¹ alignment kept as is): the loop's linear floor",
        }.get(case, LABELS.get(case, case))
        f6 = row["fig6"]
        body.append(
            [
                label,
                *(_cell(row["table2"], n) for n in names),
                f"{f6['rmse_encoder_um']:.2f} / {f6['maxe_encoder_um']:.2f}",
            ]
        )
    return md_table(header, body)


def micro_gain_ablation_table(abl: dict[str, Any]) -> str:
    """Macro + micro encoder RMSE [µm] with the micro PI gain scaled."""
    names = list(abl["rows"]["baseline"]["table2"])
    body = []
    for label, row in abl["micro_gain"].items():
        body.append(
            [
                f"Kpµ {label} = {row['kp_micro']:g} N/N",
                *(
                    f"{row['table2'][n]['macro_micro']['rmse_encoder_um']:.3f} "
                    f"(ρ {row['spectral_radius'][n]:.3f})"
                    for n in names
                ),
            ]
        )
    return md_table(["micro PI", *(_short(n) for n in names)], body)


def fit_table(fit: dict[str, Any]) -> str:
    """The fitted parameters with their bounds."""
    body = [
        [name, f"{fit['theta'][name]:.5g}", f"{lo:g} … {hi:g}"]
        for name, (lo, hi) in fit["bounds"].items()
    ]
    return md_table(["parameter", "fitted", "bounds"], body)


def residual_table(fit: dict[str, Any]) -> str:
    """Each residual of the fit: ln(ours / paper) times its weight, and the ratio."""
    w = fit["weights"]
    body = []
    for key, r in fit["residuals"].items():
        kind = key.rsplit(":", 1)[-1]
        if key.startswith("fig6"):
            weight = w["fig6"]
        elif key.startswith("identification"):
            weight = w["identification"]
        else:
            weight = w.get(kind, w["k_average"])
        ratio = 2.718281828459045 ** (r / weight)
        body.append([key, f"{r:+.3f}", f"{weight:g}", f"{ratio:.3f}"])
    return md_table(["residual", "weighted ln(ours/paper)", "weight", "ours / paper"], body)


def family_table(fam: dict[str, Any], exps: dict[str, Any], nofc: dict[str, Any]) -> str:
    """Encoder RMSE [µm] of Table 2 and Fig. 6: paper, fitted (default), stand-in ×5."""
    names = [n for n in exps if n in PAPER_TABLE2 and n.startswith("sine")]
    body = [
        [
            _short(n),
            f"{PAPER_TABLE2[n][0]:g} / {PAPER_TABLE2[n][2]:g}",
            f"{exps[n]['macro']['rmse_encoder_um']:.3f} / {exps[n]['macro_micro']['rmse_encoder_um']:.3f}",
            _cell(fam["table2"], n),
        ]
        for n in names
    ]
    f6 = fam["fig6"]
    body.append(
        [
            "Fig. 6 (RMSE / MAXE)",
            "8.01 / 24.88",
            f"{nofc['rmse_encoder_um']:.2f} / {nofc['maxe_encoder_um']:.2f}",
            f"{f6['rmse_encoder_um']:.2f} / {f6['maxe_encoder_um']:.2f}",
        ]
    )
    return md_table(
        [
            "row (macro / macro + micro)",
            "paper",
            "fitted family (default)",
            "`stand_in_x5` (the previous curves)",
        ],
        body,
    )


def micro_margin_table(stab: dict[str, Any]) -> str:
    """Gain margin of the micro loop P⁻¹G, term by term, and the largest stable Kpµ."""
    body = [
        [label, f"{v['gain_margin']:.4f}", f"{v['frequency_Hz']:.1f}"]
        for label, v in stab["micro_loop_gain_margin"].items()
    ]
    first = md_table(["micro loop C_PI·P⁻¹·G", "gain margin [N/N]", "at [Hz]"], body)
    second = md_table(
        ["macro Kp", "largest stable Kpµ of the whole loop [N/N]"],
        [[kp, f"{v:.3f}"] for kp, v in stab["max_stable_kp_micro"].items()],
    )
    return f"{first}\n\n{second}"


def profile_table(fit: dict[str, Any]) -> str:
    """Cost with one parameter moved to a bound (the others at the optimum)."""
    prof = fit.get("profile") or {}
    body = [
        [name, f"{fit['cost']:.4f}", f"{v['lower']:.4f}", f"{v['upper']:.4f}"]
        for name, v in prof.items()
    ]
    return md_table(
        ["parameter", "cost at the optimum", "at the lower bound", "at the upper bound"], body
    )


def split_table(exps: dict[str, Any]) -> str:
    """Encoder RMSE / MAXE [µm]: paper's scheme (paper, ours) against the allocation split."""
    body = []
    for name, e in exps.items():
        if name not in PAPER_TABLE2:
            continue
        p = PAPER_TABLE2[name]
        mm, al = e["macro_micro"], e["allocation"]
        body.append(
            [
                _short(name),
                f"{p[2]:g} / {p[3]:g}",
                f"{mm['rmse_encoder_um']:.3f} / {mm['maxe_encoder_um']:.3f}",
                f"{al['rmse_encoder_um']:.3f} / {al['maxe_encoder_um']:.3f}",
                f"{100 * (1 - al['rmse_encoder_um'] / mm['rmse_encoder_um']):+.0f} %",
            ]
        )
    return md_table(
        [
            "row",
            "paper's scheme, paper",
            "paper's scheme, ours",
            "allocation split, ours",
            "split vs scheme (RMSE reduction)",
        ],
        body,
    )


def criteria_table(exps: dict[str, Any], nofc: dict[str, Any]) -> str:
    """Issue 29's criteria: Table 2 encoder RMSE within ±30 %, Fig. 6 within ±15 %."""
    body = []
    for name, e in exps.items():
        if name not in PAPER_TABLE2 or not name.startswith("sine"):
            continue
        p = PAPER_TABLE2[name]
        for mode, paper in (("macro", p[0]), ("macro_micro", p[2])):
            ours = e[mode]["rmse_encoder_um"]
            ratio = ours / paper
            body.append(
                [_short(name), mode, f"{paper:g}", f"{ours:.3f}", f"{ratio:.2f}", _mark(ratio, 0.3)]
            )
    for key, paper in (("rmse", 8.01), ("maxe", 24.88)):
        ours = nofc[f"{key}_um"]
        ratio = ours / paper
        body.append(
            ["Fig. 6", key, f"{paper:g}", f"{ours:.2f}", f"{ratio:.2f}", _mark(ratio, 0.15)]
        )
    return md_table(
        ["row", "actuation / metric", "paper [µm]", "ours [µm]", "ours / paper", "within"], body
    )


def _mark(ratio: float, tol: float) -> str:
    return f"yes (±{tol:.0%})" if abs(ratio - 1.0) <= tol else f"**no** (±{tol:.0%})"


def floor_table(abl: dict[str, Any]) -> str:
    """Macro + micro encoder RMSE [µm] of the 1 Hz rows near the micro loop's stability limit."""
    fl = abl["floor_near_stability_limit"]
    body = []
    for name, row in fl["rows"].items():
        a = row["all_sources"]
        body.append(
            [
                _short(name),
                f"{PAPER_TABLE2[name][2]:g}",
                f"{abl['rows']['all_off']['table2'][name]['macro_micro']['rmse_encoder_um']:.3f}",
                f"{row['floor']['rmse_encoder_um']:.3f}",
                "fails: " + a["failure"][:40] + "…"
                if a["failure"]
                else f"{a['rmse_encoder_um']:.3f}",
            ]
        )
    return md_table(
        [
            "row (Kp 15)",
            "paper",
            "linear floor, ours (Kpµ 1)",
            f"linear floor, Kpµ {fl['kp_micro']:.3f}",
            f"all sources, Kpµ {fl['kp_micro']:.3f}",
        ],
        body,
    )
