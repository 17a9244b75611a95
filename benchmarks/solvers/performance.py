"""Real-time cost of commutation: our API against the plain numpy a user would write.

Measured interleaved (:mod:`benchmarks.timing`), one call per sample along the 5-coil
sweep of seed 000: the median, p99 and max per call, and ratios to the peers. The
trajectory figure is the batched throughput at 10⁵ samples per call, one thread.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from plants.maglev.actuator import LinearMaglevActuator

from ..constants import CLEARANCE, N_ACTIVE, TRAJECTORY_BATCH, WARM_BLOCK, WRENCH
from ..timing import throughput, time_warm_and_interleaved
from .baselines import (
    MaglevSheet,
    maglev_all_coils,
    maglev_all_coils_batch,
    raw_cvxpy,
    raw_qpsolvers_daqp,
)

__all__ = ["closed_form_performance", "constrained_peers"]


def _back_to_back_us(com: Any, poses: np.ndarray) -> float:
    """The plan's step over the whole sweep back to back (a tight real-time loop), best of 5 [µs]."""
    n_samples = poses.shape[0]
    ticks = []
    for _ in range(5):
        t0 = time.perf_counter()
        for j in range(n_samples):
            com.step(WRENCH, poses[j])
        ticks.append((time.perf_counter() - t0) / n_samples)
    return min(ticks) * 1e6


def closed_form_performance(n_samples: int = 3000, batch: int = TRAJECTORY_BATCH) -> dict[str, Any]:
    """Per-sample and trajectory figures of the closed-form commutation (5 active coils)."""
    act = LinearMaglevActuator()
    n = N_ACTIVE
    sch = act.scheme(n)
    com = act.plan(n)
    x = np.linspace(*sch.stroke, n_samples)
    poses = np.stack([x, np.full(n_samples, CLEARANCE), np.zeros(n_samples)], axis=1)
    gams = act.effectiveness_many(x, CLEARANCE)
    sheet = MaglevSheet(act, n)
    xl = x.tolist()
    ds = sch.full_weights_many(x)

    def ours(j: int) -> object:
        """The plan's step."""
        return com.step(WRENCH, poses[j])

    def ours_validated(j: int) -> object:
        """``act.commutate`` (a cached plan's step, inputs validated)."""
        return act.commutate(WRENCH, x[j], CLEARANCE, n_active=n)

    def raw_numpy(j: int) -> object:
        """Eq. 16 in numpy, Γ built."""
        return maglev_all_coils(sheet, WRENCH, xl[j], CLEARANCE)

    def raw_eq16_only(j: int) -> object:
        """The numpy solve alone, Γ given."""
        gd = gams[j] * ds[j]
        return gd.T @ np.linalg.solve(gd @ gams[j].T, WRENCH)

    times = time_warm_and_interleaved(
        {
            "ours_plan_step": ours,
            "ours_commutate_validated": ours_validated,
            "numpy_with_gamma_build": raw_numpy,
            "numpy_eq16_gamma_given": raw_eq16_only,
        },
        n_samples,
        block=WARM_BLOCK,
    )
    back_to_back_us = _back_to_back_us(com, poses)
    xb = np.linspace(*sch.stroke, batch)
    wb = np.broadcast_to(WRENCH, (batch, 3)).copy()
    ours_tp = throughput(lambda: act.commutate_trajectory(wb, xb, CLEARANCE, n_active=n), batch)
    raw_tp = throughput(lambda: maglev_all_coils_batch(sheet, wb, xb, CLEARANCE), batch)
    ours_t, base = times["ours_plan_step"], times["numpy_with_gamma_build"]
    return {
        "per_sample": times,
        "commutation_sample_us": ours_t["median_us"],
        "commutation_sample_p99_us": ours_t["p99_us"],
        "commutation_sample_interleaved_us": ours_t["interleaved_median_us"],
        "commutation_sample_back_to_back_us": back_to_back_us,
        "ratio_to_numpy": float(ours_t["median_us"]) / float(base["median_us"]),
        "ratio_to_numpy_interleaved": float(ours_t["interleaved_median_us"])
        / float(base["interleaved_median_us"]),
        "trajectory_samples_per_s": ours_tp,
        "numpy_trajectory_samples_per_s": raw_tp,
        "trajectory_batch": batch,
        "n_active": n,
    }


def constrained_peers(samples: list[Any], n_samples: int, cvxpy_cap: int) -> dict[str, Any]:
    """Our best constrained path against the peers a user would reach for, interleaved.

    ``samples`` carry ``effectiveness``, ``wrench``, ``weights``, ``lower``, ``upper``
    (every weight > 0, the equality QP feasible: the one-solve path). Cases: ours
    (``Allocator("daqp").solve_arrays``), qpsolvers → DAQP (one ``solve_qp`` call),
    our ``"qpsolvers:daqp"`` backend, cvxpy with Parameters + Clarabel (raw) and our
    ``"cvxpy"`` backend; the cvxpy cases run on the first ``cvxpy_cap`` samples only,
    in a run of their own with a second DAQP case, so that every ratio compares medians
    of one run. Both timing modes of :func:`~benchmarks.timing.time_warm_and_interleaved`;
    the ratios use the warm medians (``*_interleaved``: one call at a time).
    """
    import allocator

    avail = allocator.available_backends()
    if "daqp" not in avail:
        return {}
    data = [(s.effectiveness, s.wrench, s.weights, s.lower, s.upper) for s in samples]
    k = min(n_samples, len(data))
    ours = allocator.Allocator("daqp")
    cases: dict[str, Any] = {"ours_daqp": lambda j: ours.solve_arrays(*data[j % k])}
    if "qpsolvers:daqp" in avail:
        raw_q = raw_qpsolvers_daqp()
        ours_q = allocator.Allocator("qpsolvers:daqp")
        cases["raw_qpsolvers_daqp"] = lambda j: raw_q(*data[j % k])
        cases["ours_qpsolvers_daqp"] = lambda j: ours_q.solve_arrays(*data[j % k])
    out: dict[str, Any] = time_warm_and_interleaved(cases, k, block=WARM_BLOCK)
    ratios = {}
    best = out["ours_daqp"]["median_us"]
    for name in ("raw_qpsolvers_daqp", "ours_qpsolvers_daqp"):
        if name in out:
            ratios[f"speedup_vs_{name}"] = out[name]["median_us"] / best
    if "cvxpy" in avail:
        m, n = data[0][0].shape
        raw_c = raw_cvxpy(m, n)
        ours_c = allocator.Allocator("cvxpy")
        kc = min(cvxpy_cap, k)
        tc = time_warm_and_interleaved(
            {
                "ours_daqp_cvxpy_run": lambda j: ours.solve_arrays(*data[j]),
                "raw_cvxpy_clarabel": lambda j: raw_c(*data[j]),
                "ours_cvxpy": lambda j: ours_c.solve_arrays(*data[j]),
            },
            kc,
            block=max(1, kc // 6),
            warmup=5,
        )
        out.update(tc)
        # side by side: the DAQP median of the same run
        best_c = tc["ours_daqp_cvxpy_run"]["median_us"]
        cold_c = tc["ours_daqp_cvxpy_run"]["interleaved_median_us"]
        for name in ("raw_cvxpy_clarabel", "ours_cvxpy"):
            ratios[f"speedup_vs_{name}"] = tc[name]["median_us"] / best_c
            ratios[f"speedup_vs_{name}_interleaved"] = tc[name]["interleaved_median_us"] / cold_c
    out["ratios"] = ratios
    return out


def _timing_table(cases: dict[str, Any]) -> str:
    """Warm and interleaved median and p99, max and samples per timed case."""
    from ..report import md_table

    rows = [
        [
            name,
            v["median_us"],
            v["p99_us"],
            v["interleaved_median_us"],
            v["interleaved_p99_us"],
            v["max_us"],
            v["samples"],
        ]
        for name, v in cases.items()
        if isinstance(v, dict) and "median_us" in v
    ]
    head = [
        "case",
        "warm median [µs]",
        "warm p99 [µs]",
        "interleaved median [µs]",
        "interleaved p99 [µs]",
        "max [µs]",
        "samples",
    ]
    return md_table(head, rows, digits=3)


MODES_NOTE = (
    "*Warm*: blocks of consecutive calls per case, the order of the cases rotating from "
    "block to block (as a tight loop over one call runs; the first call of each block runs "
    "cold). *Interleaved*: one call of each case in turn, so each call finds the caches "
    "its neighbours left (a 1 ms cvxpy call evicts most of a 10 µs call's code and data)."
)


def report_section(perf: dict[str, Any]) -> str:
    """Markdown tables of the closed-form and peer comparisons (``performance`` object)."""
    parts = []
    cf = perf.get("closed_form_commutation")
    if cf:
        parts.append(
            "### One closed-form commutation sample (5 active coils, Γ build included)\n\n"
            "Single calls along the 5-coil sweep. *ours_plan_step*: "
            "`act.plan(5).step(w, (px, pz, 0))`; *ours_commutate_validated*: "
            "`act.commutate` (a cached plan's step); "
            "*numpy_with_gamma_build*: eq. 16 as a user writes it in numpy (Γ of all ten "
            "coils, D, a 3×3 solve); *numpy_eq16_gamma_given*: the numpy solve alone. "
            + MODES_NOTE
            + "\n\n"
            + _timing_table(cf["per_sample"])
            + f"\n\nOurs / numpy with Γ build: {cf['ratio_to_numpy']:.2f} warm, "
            f"{cf['ratio_to_numpy_interleaved']:.2f} interleaved. The plan's step over the "
            f"whole sweep back to back: {cf['commutation_sample_back_to_back_us']:.2f} µs "
            "per sample. Batched trajectory "
            f"(`commutate_trajectory`, {cf['trajectory_batch']} samples per call, one thread): "
            f"{cf['trajectory_samples_per_s'] / 1e6:.2f} M samples/s against "
            f"{cf['numpy_trajectory_samples_per_s'] / 1e6:.2f} M samples/s for batched plain "
            "numpy (einsum + `np.linalg.solve`).\n"
        )
    peers = perf.get("peers")
    if peers:
        ratios = ", ".join(
            f"{k.removeprefix('speedup_vs_')} {v:.1f}×" for k, v in peers["ratios"].items()
        )
        parts.append(
            "### One constrained sample against the peers (the one-solve path)\n\n"
            "The same samples for every case. The cvxpy cases run on fewer samples, in a "
            "run of their own with a second DAQP case (*ours_daqp_cvxpy_run*), so each "
            "ratio compares medians of one run. "
            + MODES_NOTE
            + "\n\n"
            + _timing_table(peers)
            + f"\n\nSpeed-up of ours (DAQP) over: {ratios} (warm medians unless marked "
            "interleaved).\n"
        )
    return "\n".join(parts)
