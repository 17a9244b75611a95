"""From the dataset's rows to the sweep's statistics: percentiles, yield, recovery.

The rows of one sweep are those whose key matches its options (:func:`select`); rows of
other seeds, levels, versions or σ's in the same dataset are left alone. Percentiles are
numpy's default (linear) over the draws of each (level, scheme, model).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa

from ..constants import WRENCH
from .spec import MODELS, SWEEP_VERSION, SweepSpec, sigmas

__all__ = ["TY_SPEC", "Columns", "passes", "recovery", "select", "spec_for_yield", "statistics"]

#: [N·m] the torque part of the yield test (issue 14): Ty RMS <= 0.01 N·m.
TY_SPEC = 0.01
#: [N] the per-axis demand the ripple spec is a fraction of (the §V 10 N).
DEMAND = float(np.max(np.abs(WRENCH)))

Columns = dict[str, np.ndarray]


def select(table: pa.Table, spec: SweepSpec) -> Columns:
    """The rows of ``spec``'s sweep, one per (level, draw, scheme, model), as arrays.

    A key seen twice (two runs writing the same dataset at once) keeps its first row.
    """
    cols = {
        name: np.asarray(table.column(name).to_numpy(zero_copy_only=False))
        for name in table.column_names
    }
    n = table.num_rows
    keep = np.ones(n, dtype=bool)
    keep &= cols["sweep_version"] == SWEEP_VERSION
    keep &= cols["root_seed"] == spec.seed
    keep &= cols["closed_loop"] == spec.closed_loop
    keep &= cols["draw"] < spec.draws
    keep &= np.isin(cols["scheme"], spec.schemes)
    level_ok = np.zeros(n, dtype=bool)
    for lv in spec.levels:
        sig = sigmas(lv)
        match = cols["level"] == lv
        for name, value in sig.items():
            match &= cols[name] == value
        level_ok |= match
    keep &= level_ok
    first: dict[tuple[Any, ...], int] = {}
    for i in np.flatnonzero(keep).tolist():
        key = (cols["level"][i], cols["draw"][i], cols["scheme"][i], cols["model"][i])
        first.setdefault(key, i)
    idx = np.array(sorted(first.values()), dtype=np.intp)
    return {name: v[idx] for name, v in cols.items()}


def passes(c: Columns, spec: float) -> np.ndarray:
    """Per row: max(Fx RMS, Fz RMS) <= spec × 10 N and Ty RMS <= 0.01 N·m."""
    force = np.maximum(c["fx_rms_N"], c["fz_rms_N"])
    return np.asarray((force <= spec * DEMAND) & (c["ty_rms_Nm"] <= TY_SPEC))


def spec_for_yield(c: Columns, rows: np.ndarray, target: float) -> float | None:
    """The smallest ``--spec`` at which ``target`` of the ``rows`` pass (None if no spec
    does: Ty fails for more than ``1 - target`` of them).

    The order statistic of max(Fx RMS, Fz RMS) / 10 N over the draws, a draw whose Ty RMS
    exceeds 0.01 N·m counting as never passing (numpy's ``inverted_cdf`` percentile).
    """
    force = np.maximum(c["fx_rms_N"][rows], c["fz_rms_N"][rows]) / DEMAND
    if not force.size:
        return None
    need = np.where(c["ty_rms_Nm"][rows] <= TY_SPEC, force, np.inf)
    v = float(np.percentile(need, 100.0 * target, method="inverted_cdf"))
    return v if np.isfinite(v) else None


def _mask(c: Columns, level: float, scheme: int, model: str) -> np.ndarray:
    return np.asarray((c["level"] == level) & (c["scheme"] == scheme) & (c["model"] == model))


def _pct(v: np.ndarray, q: float) -> float | None:
    return float(np.percentile(v, q)) if v.size else None


def statistics(c: Columns, spec: SweepSpec) -> dict[str, Any]:
    """``{"<level>": {"<scheme>": {"<model>": {...}}}}``: the results.json ``levels``.

    Each entry has the P50/P95/P99 of the Fx, Fz and Ty RMS, the P95 of the peaks, the
    yield over the draws that produced rows, the spec that 95 % of them would meet
    (:func:`spec_for_yield`), and the number of those draws; with
    ``--closed-loop`` also the fast move's P50/P95 x and θ peaks.
    """
    ok = passes(c, spec.spec)
    out: dict[str, Any] = {}
    for lv in spec.levels:
        per_scheme: dict[str, Any] = {}
        for n in spec.schemes:
            per_model: dict[str, Any] = {}
            for model in MODELS:
                m = _mask(c, lv, n, model)
                entry: dict[str, Any] = {"draws": int(m.sum())}
                for key, unit in (("fx", "N"), ("fz", "N"), ("ty", "Nm")):
                    v = c[f"{key}_rms_{unit}"][m]
                    for q in (50, 95, 99):
                        entry[f"{key}_rms_p{q}_{unit}"] = _pct(v, q)
                    entry[f"{key}_peak_p95_{unit}"] = _pct(c[f"{key}_peak_{unit}"][m], 95)
                entry["yield"] = float(ok[m].mean()) if m.any() else None
                entry["spec_for_95_yield"] = spec_for_yield(c, m, 0.95)
                if spec.closed_loop:
                    for name, unit in (("fast_x_peak", "m"), ("fast_theta_peak", "rad")):
                        v = c[f"{name}_{unit}"][m].astype(np.float64)
                        entry[f"{name}_p50_{unit}"] = _pct(v, 50)
                        entry[f"{name}_p95_{unit}"] = _pct(v, 95)
                per_model[model] = entry
            per_scheme[str(n)] = per_model
        out[f"{lv:g}"] = per_scheme
    return out


def recovery(c: Columns, spec: SweepSpec) -> dict[str, Any]:
    """What each calibration recovers, per level and scheme.

    For ``section_v`` and ``fitted``: the fraction of the nominal P95 force ripple
    (max of Fx and Fz RMS) removed, :math:`1 - P95_{model}/P95_{nominal}`, and the
    median over draws of the per-draw ratio nominal / model (same build, same draw).
    """
    force = np.maximum(c["fx_rms_N"], c["fz_rms_N"])
    out: dict[str, Any] = {}
    for lv in spec.levels:
        per_scheme: dict[str, Any] = {}
        for n in spec.schemes:
            base_m = _mask(c, lv, n, "nominal")
            base = dict(zip(c["draw"][base_m].tolist(), force[base_m].tolist(), strict=True))
            p95_nominal = _pct(force[base_m], 95)
            entry: dict[str, Any] = {}
            for model in MODELS[1:]:
                m = _mask(c, lv, n, model)
                p95 = _pct(force[m], 95)
                ratios = [
                    base[d] / f
                    for d, f in zip(c["draw"][m].tolist(), force[m].tolist(), strict=True)
                    if d in base and f > 0
                ]
                entry[model] = {
                    "p95_removed_fraction": (
                        1.0 - p95 / p95_nominal if p95 is not None and p95_nominal else None
                    ),
                    "median_ratio_nominal_over_model": (
                        float(np.median(ratios)) if ratios else None
                    ),
                }
            per_scheme[str(n)] = entry
        out[f"{lv:g}"] = per_scheme
    return out
