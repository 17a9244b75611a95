"""Error budget of Table 2: every error source of the stage switched off alone.

For each of Table 2's six sine rows and both actuations (macro, macro + micro) the encoder
RMSE / MAXE is measured with all sources present, with each source of
:mod:`plants.dual_coil.ablation` removed alone, and with all of them removed (the floor the
loop's structure leaves). The micro loop's gain is varied instead of removed (it is not an
error source): ×0.5 and ×1.5 of ours, and the paper's 2 N/N, whose loop is unstable.
"""

from __future__ import annotations

from typing import Any

from plants.dual_coil.ablation import SWITCHES, Ablation
from plants.dual_coil.control import ControllerGains, max_stable_micro_gain, spectral_radius
from plants.dual_coil.sim import simulate
from plants.dual_coil.stage import DualCoilStage

from .experiments import EXPERIMENTS, reference

__all__ = ["TABLE2_ROWS", "ablation_study", "fig6_metrics", "table2_metrics"]

TABLE2_ROWS = tuple(e for e in EXPERIMENTS if e.kind == "sine")
ACTUATIONS = ("macro", "macro_micro")
FIG6_ROW = "sine_2.5mm_1Hz"
#: what each switch removes, for the report
LABELS = {
    "k_offset": "F-I curve vs true K: offset δ0",
    "k_position_mismatch": "F-I curve vs true K: position dependence δ1",
    "k_curvature": "position dependence of the curves (a)",
    "k_asymmetry": "push/pull asymmetry s (the paper's force hysteresis)",
    "k_saturation": "saturation σ of the true K",
    "drive_nonlinearity": "drive nonlinearity (eqs. 15-16 → ideal 0.4/0.2 A/V)",
    "drive_lag": "drive current-loop lag (5 kHz)",
    "voltage_limit": "drive voltage limit",
    "dac_macro": "macro DAC quantisation (d1)",
    "dac_micro": "micro DAC quantisation (d5)",
    "encoder": "encoder quantisation (10 nm)",
    "noise_macro": "macro drive noise d2",
    "noise_micro": "micro drive noise d6",
    "noise_force": "force noise d4",
    "p_inv_delay": "1.5-sample lag of P⁻¹y against F_cmd (micro comparison)",
}


def _run(
    stage: DualCoilStage,
    name: str,
    mode: str,
    *,
    quick: bool,
    seed: int,
    gains: ControllerGains | None = None,
    ablation: Ablation | None = None,
    force_compensation: bool = True,
) -> dict[str, Any]:
    exp = next(e for e in EXPERIMENTS if e.name == name)
    ref, start = reference(exp, stage.params.ts, quick, seed)
    g = (gains or ControllerGains()).with_(kp=exp.kp)
    sim = simulate(
        stage,
        ref,
        mode=mode,  # type: ignore[arg-type]
        gains=g,
        seed=seed,
        ablation=ablation,
        force_compensation=force_compensation,
        check_gains=False,
    )
    enc = sim.metrics(start, encoder=True)
    true = sim.metrics(start)
    return {
        "rmse_encoder_um": enc["rmse_um"],
        "maxe_encoder_um": enc["maxe_um"],
        "rmse_um": true["rmse_um"],
        "maxe_um": true["maxe_um"],
        "failure": sim.failure,
    }


def table2_metrics(
    stage: DualCoilStage,
    *,
    quick: bool,
    seed: int,
    gains: ControllerGains | None = None,
    ablation: Ablation | None = None,
    rows: tuple[str, ...] | None = None,
) -> dict[str, dict[str, dict[str, Any]]]:
    """Encoder and true RMSE / MAXE [µm] of Table 2's rows (default all), both actuations."""
    names = tuple(e.name for e in TABLE2_ROWS) if rows is None else rows
    return {
        name: {
            mode: _run(stage, name, mode, quick=quick, seed=seed, gains=gains, ablation=ablation)
            for mode in ACTUATIONS
        }
        for name in names
    }


def fig6_metrics(
    stage: DualCoilStage, *, quick: bool, seed: int, ablation: Ablation | None = None
) -> dict[str, Any]:
    """Fig. 6: 2.5 mm 1 Hz, macro + micro, the F-I blocks replaced by the averages."""
    return _run(
        stage,
        FIG6_ROW,
        "macro_micro",
        quick=quick,
        seed=seed,
        ablation=ablation,
        force_compensation=False,
    )


def ablation_study(
    stage: DualCoilStage, *, quick: bool, seed: int, rows: tuple[str, ...] | None = None
) -> dict[str, Any]:
    """Table 2 and Fig. 6 with each source removed alone, all removed, micro gain varied.

    ``rows`` limits the Table 2 rows (default all six).
    """
    names = tuple(e.name for e in TABLE2_ROWS) if rows is None else rows
    out: dict[str, Any] = {"labels": LABELS, "rows": {}}
    cases: dict[str, Ablation] = {"baseline": Ablation()}
    cases.update({name: Ablation.only(name) for name in SWITCHES})
    # every error source off; the P⁻¹ alignment is a change of the scheme, not a source
    cases["all_off"] = Ablation.only(*(n for n in SWITCHES if n != "p_inv_delay"))
    for case, abl in cases.items():
        out["rows"][case] = {
            "table2": table2_metrics(stage, quick=quick, seed=seed, ablation=abl, rows=names),
            "fig6": fig6_metrics(stage, quick=quick, seed=seed, ablation=abl),
        }
    base = ControllerGains()
    gain_rows: dict[str, Any] = {}
    for label, kpm in (("x0.5", 0.5 * base.kp_micro), ("x1.5", 1.5 * base.kp_micro)):
        g = base.with_(kp_micro=kpm)
        gain_rows[label] = {
            "kp_micro": kpm,
            "spectral_radius": {
                exp.name: spectral_radius(stage, g.with_(kp=exp.kp), "macro_micro")
                for exp in TABLE2_ROWS
                if exp.name in names
            },
            "table2": {
                name: {
                    "macro_micro": _run(stage, name, "macro_micro", quick=quick, seed=seed, gains=g)
                }
                for name in names
            },
        }
    out["micro_gain"] = gain_rows
    # the linear floor of the 1 Hz rows (Kp 15) at 98 % of the largest micro gain that keeps
    # the Kp 15 loop stable, with every source removed and with all of them present
    k15 = 0.98 * max_stable_micro_gain(stage, base.with_(kp=15.0))
    g15 = base.with_(kp_micro=k15)
    all_off = cases["all_off"]
    out["floor_near_stability_limit"] = {
        "kp_micro": k15,
        "rows": {
            name: {
                "floor": _run(
                    stage, name, "macro_micro", quick=quick, seed=seed, gains=g15, ablation=all_off
                ),
                "all_sources": _run(stage, name, "macro_micro", quick=quick, seed=seed, gains=g15),
            }
            for name in names
            if next(e for e in EXPERIMENTS if e.name == name).kp == 15.0
        },
    }
    return out
