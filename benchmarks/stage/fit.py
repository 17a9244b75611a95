"""Offline least-squares fit of the force-constant family to everything seed 001 gives.

The family (:class:`plants.dual_coil.params.StageParameters`): for each coil the F-I curve

.. math::

    K(x, \\pm) = \\frac{\\bar K}{1 - a/3}\\,(1 - a\\,(x/x_{max})^2)\\,(1 \\pm s)

(mean :math:`\\bar K` = 13.5 and 0.5 N/A by construction) and the true plant

.. math::

    K_{true}(x, i) = K(x, \\pm)\\,(1 + \\delta_0 + \\delta_1 x/x_{max})\\,(1 - \\sigma i^2).

Six free parameters θ = (a_M, s_M, δ0_M, δ1_M, σ_M, δ0_µ) with physical bounds
(:data:`BOUNDS`); the micro curve's shape is tied to the macro one by the stand-in ratios of
plant-parameters §4.2 (a_µ = 0.6 a_M, s_µ = 0.8 s_M), δ1_µ = σ_µ = 0.

Residuals (:func:`residuals`), each a weighted log ratio ln(ours / paper):

* Table 2, both actuations, encoder RMSE (weight 1) and MAXE (weight 0.5): 24;
* Fig. 6 without the F-I blocks, 8.01 / 24.88 µm (weight 1): 2;
* the averages 13.5 and 0.5 N/A of the true plant's K at small current (weight 1): 2;
* §4.1's identification through the micro coil against that through the macro coil: m, c, k
  come out 1.011, 1.0073 and 1.0095 times larger (mean 1.0093), which measures
  (1 + δ0_M)/(1 + δ0_µ); weight 30, since the paper's three ratios agree to about 0.2 %
  while Table 2 and Fig. 6 disagree with each other by 13-30 % (0.058 vs 0.066 µm): 1.

The text on Figs. 2 and 5 (push ≠ pull, K varies with the stroke, the stator saturates as the
current grows) is imposed through the lower bounds a, s ≥ 0.02 and σ ≥ 0.

The closed loop is simulated at the default record lengths of ``coilbench stage`` (plant seed 0,
noise seed 1). The fit is offline (:func:`fit`: a coordinate search, then least squares; about
3-5 min on one core)::

    .venv/bin/python -m benchmarks.stage.fit --out plants/dual_coil/k_fit.json

and writes the optimum, the residuals, the cost, the bounds and the data to that record.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plants import dual_coil
from plants.dual_coil.params import StageParameters
from plants.dual_coil.stage import DualCoilStage

from .ablation import fig6_metrics, table2_metrics
from .experiments import PAPER_TABLE2

__all__ = [
    "BOUNDS",
    "NAMES",
    "RECORD",
    "coordinate_search",
    "cost_of",
    "evaluate",
    "fit",
    "params_from",
    "profile",
    "residuals",
    "stored_fit",
]

NAMES = (
    "k_macro_curvature",
    "k_macro_asymmetry",
    "k_macro_offset",
    "k_macro_slope",
    "k_macro_saturation",
    "k_micro_offset",
)
#: Physical bounds of θ (the sources are in plants/dual_coil/params.py).
BOUNDS: dict[str, tuple[float, float]] = {
    "k_macro_curvature": (0.02, 0.45),
    "k_macro_asymmetry": (0.02, 0.30),
    "k_macro_offset": (-0.02, 0.02),
    "k_macro_slope": (-0.02, 0.02),
    "k_macro_saturation": (0.0, 0.02),
    "k_micro_offset": (-0.05, 0.05),
}
MICRO_SHAPE_RATIO = {
    "curvature": 0.6,
    "asymmetry": 0.8,
}  # plant-parameters §4.2: 0.03/0.05, 0.02/0.025
FIG6_PAPER = {"rmse": 8.01, "maxe": 24.88}
K_AVERAGES = {"macro": 13.5, "micro": 0.5}
WEIGHTS = {"rmse": 1.0, "maxe": 0.5, "fig6": 1.0, "k_average": 1.0, "identification": 30.0}
#: §4.1: m, c, k identified through the micro coil over those through the macro coil
#: (0.091/0.090, 10.053/9.98, 1701/1685), their mean 1.0093
IDENT_RATIO_PAPER = (0.091 / 0.090 + 10.053 / 9.98 + 1701.0 / 1685.0) / 3.0
PLANT_SEED, NOISE_SEED = 0, 1
RECORD = Path(dual_coil.__file__).resolve().parent / "k_fit.json"
FloatArray = NDArray[np.float64]


def params_from(theta: dict[str, float], base: StageParameters | None = None) -> StageParameters:
    """StageParameters with the family θ (the micro shape tied to the macro one)."""
    b = StageParameters() if base is None else base
    return b.with_(
        **theta,
        k_micro_curvature=MICRO_SHAPE_RATIO["curvature"] * theta["k_macro_curvature"],
        k_micro_asymmetry=MICRO_SHAPE_RATIO["asymmetry"] * theta["k_macro_asymmetry"],
        k_micro_slope=0.0,
        k_micro_saturation=0.0,
        k_uncertainty=0.0,
    )


def evaluate(theta: dict[str, float]) -> dict[str, Any]:
    """Closed-loop figures and labelled residuals of one θ."""
    stage = DualCoilStage(params_from(theta), seed=PLANT_SEED)
    t2 = table2_metrics(stage, quick=False, seed=NOISE_SEED)
    f6 = fig6_metrics(stage, quick=False, seed=NOISE_SEED)
    res: dict[str, float] = {}
    for name, row in t2.items():
        mr, mm, ur, um, *_ = PAPER_TABLE2[name]
        for mode, (pr, pm) in (("macro", (mr, mm)), ("macro_micro", (ur, um))):
            for key, paper in (("rmse", pr), ("maxe", pm)):
                ours = row[mode][f"{key}_encoder_um"]
                res[f"{name}:{mode}:{key}"] = WEIGHTS[key] * _log_ratio(ours, paper)
    for key, paper in FIG6_PAPER.items():
        res[f"fig6:{key}"] = WEIGHTS["fig6"] * _log_ratio(f6[f"{key}_encoder_um"], paper)
    for coil, kbar in K_AVERAGES.items():
        mean = _true_mean(stage, coil)
        res[f"k_average:{coil}"] = WEIGHTS["k_average"] * math.log(mean / kbar)
    # §4.1: identified through the micro coil's F-I block, m, c and k come out scaled by the
    # ratio of the two coils' true-to-model offsets (the static gain X/F absorbs it)
    p = stage.params
    ratio = (1.0 + p.k_macro_offset) / (1.0 + p.k_micro_offset)
    res["identification:micro/macro"] = WEIGHTS["identification"] * math.log(
        ratio / IDENT_RATIO_PAPER
    )
    return {"table2": t2, "fig6": f6, "residuals": res}


def _log_ratio(ours: float, paper: float) -> float:
    if not (math.isfinite(ours) and ours > 0):
        return 10.0  # a failed run: a large, finite residual
    return math.log(ours / paper)


def _true_mean(stage: DualCoilStage, coil: str) -> float:
    """Mean of the true K over the stroke and both directions at small current."""
    x = np.linspace(-stage.params.stroke, stage.params.stroke, 2001)
    k = 0.5 * (stage.k_curve(coil, x, True, true=True) + stage.k_curve(coil, x, False, true=True))
    return float(np.mean(k))


def residuals(z: FloatArray) -> FloatArray:
    """Residual vector of the normalised parameters ``z`` ∈ [0, 1]⁶."""
    return np.array(list(evaluate(_theta(z))["residuals"].values()))


def _theta(z: FloatArray) -> dict[str, float]:
    return {
        n: BOUNDS[n][0] + float(v) * (BOUNDS[n][1] - BOUNDS[n][0])
        for n, v in zip(NAMES, z, strict=True)
    }


def _z(theta: dict[str, float]) -> FloatArray:
    return np.array([(theta[n] - BOUNDS[n][0]) / (BOUNDS[n][1] - BOUNDS[n][0]) for n in NAMES])


def coordinate_search(
    start: dict[str, float], rounds: int = 3, points: int = 7
) -> tuple[dict[str, float], float, int]:
    """Derivative-free coordinate search on the normalised box.

    Round r tries ``points`` values of each parameter in turn, evenly spaced over a window of
    half-width 3⁻ʳ (normalised units, the whole box in round 0) around the current best and
    clipped to the bounds, keeping the best. The quantisers make the cost piecewise constant
    on small scales, which stalls finite-difference Jacobians; this search does not need them.
    Returns (θ, cost, evaluations).
    """
    z = _z(start)
    best = cost_of(_theta(z))
    nfev = 1
    for r in range(rounds):
        half = 3.0**-r
        for j in range(len(NAMES)):
            for v in np.linspace(max(0.0, z[j] - half), min(1.0, z[j] + half), points):
                if abs(v - z[j]) < 1e-12:
                    continue
                trial = z.copy()
                trial[j] = v
                c = cost_of(_theta(trial))
                nfev += 1
                if c < best:
                    best, z = c, trial
    return _theta(z), best, nfev


def fit(start: dict[str, float], max_nfev: int = 10, restarts: int = 2) -> dict[str, Any]:
    """Coordinate search from ``start``, then bounded least squares (scipy, trf) from there.

    The lower-cost of the two is kept. Then each parameter is tried at its two bounds
    (:func:`profile`); if one of these points is lower, the search restarts from it (at most
    ``restarts`` times), which escapes the valleys a one-parameter-at-a-time search cannot
    follow (the curvature and the asymmetry both set Fig. 6).
    """
    from scipy.optimize import least_squares

    history: list[dict[str, Any]] = []
    theta, nfev_cs, nfev_ls = dict(start), 0, 0
    for attempt in range(restarts + 1):
        theta_cs, cost_cs, n_cs = coordinate_search(theta)
        sol = least_squares(
            residuals, _z(theta_cs), bounds=(0.0, 1.0), diff_step=0.05, max_nfev=max_nfev
        )
        theta_ls = _theta(sol.x)
        cost_ls = cost_of(theta_ls)
        theta, cost = (theta_ls, cost_ls) if cost_ls < cost_cs else (theta_cs, cost_cs)
        nfev_cs, nfev_ls = nfev_cs + n_cs, nfev_ls + int(sol.nfev)
        prof = profile(theta)
        best_edge = min(
            ((c, name, side) for name, v in prof.items() for side, c in v.items()),
            key=lambda t: t[0],
        )
        history.append(
            {
                "coordinate_search": cost_cs,
                "least_squares": cost_ls,
                "least_squares_message": str(sol.message),
                "best_bound_point": list(best_edge),
            }
        )
        if best_edge[0] >= cost or attempt == restarts:
            break
        _, name, side = best_edge
        theta = {**theta, name: BOUNDS[name][0 if side == "lower" else 1]}
    ev = evaluate(theta)
    return {
        "theta": theta,
        "cost": 0.5 * float(sum(v * v for v in ev["residuals"].values())),
        "residuals": ev["residuals"],
        "nfev": {"coordinate_search": nfev_cs, "least_squares": nfev_ls},
        "history": history,
        "profile": profile(theta),
        "table2": ev["table2"],
        "fig6": ev["fig6"],
    }


def cost_of(theta: dict[str, float]) -> float:
    """Half the sum of squared residuals at θ."""
    return 0.5 * float(sum(v * v for v in evaluate(theta)["residuals"].values()))


def profile(theta: dict[str, float]) -> dict[str, dict[str, float]]:
    """Cost with one parameter at its lower or upper bound, the others at θ."""
    out: dict[str, dict[str, float]] = {}
    for name in NAMES:
        lo, hi = BOUNDS[name]
        out[name] = {
            "lower": cost_of({**theta, name: lo}),
            "upper": cost_of({**theta, name: hi}),
        }
    return out


def stored_fit(path: Path = RECORD) -> dict[str, Any]:
    """The stored fit record."""
    return dict(json.loads(path.read_text()))


def main(argv: list[str] | None = None) -> None:
    """Fit and write the record (offline; not part of ``coilbench stage``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=RECORD)
    ap.add_argument("--max-nfev", type=int, default=10)
    args = ap.parse_args(argv)
    start = {
        "k_macro_curvature": 0.25,
        "k_macro_asymmetry": 0.125,
        "k_macro_offset": 0.0,
        "k_macro_slope": 0.0,
        "k_macro_saturation": 0.0,
        "k_micro_offset": 0.0,
    }
    out = fit(start, args.max_nfev)
    record = {
        "max_nfev": args.max_nfev,
        "family": "K(x,±) = K̄/(1−a/3)(1−a(x/x_max)²)(1±s); K_true = K(1+δ0+δ1 x/x_max)(1−σi²)",
        "names": list(NAMES),
        "bounds": BOUNDS,
        "micro_shape_ratio": MICRO_SHAPE_RATIO,
        "weights": WEIGHTS,
        "data": {
            "table2": PAPER_TABLE2,
            "fig6": FIG6_PAPER,
            "k_averages": K_AVERAGES,
            "identification_micro_over_macro": IDENT_RATIO_PAPER,
        },
        "seeds": {"plant": PLANT_SEED, "noise": NOISE_SEED},
        "start": start,
        "method": "coordinate_search (3 rounds × 7 points per parameter, normalised box), then scipy.optimize.least_squares(trf, diff_step 0.05, max_nfev) from its optimum, the lower cost kept; restarted from the best bound point of the profile while one is lower (at most twice)",
        "command": "python -m benchmarks.stage.fit --out plants/dual_coil/k_fit.json",
        **out,
    }
    args.out.write_text(json.dumps(record, indent=1, default=float) + "\n")
    print(json.dumps({k: record[k] for k in ("theta", "cost", "nfev", "history")}, indent=1))


if __name__ == "__main__":
    main()
