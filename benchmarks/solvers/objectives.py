"""The objectives compared on one move (``coilbench solvers``' ``objectives`` section).

Every sample of the ``fast_move`` scenario (its replayed peak and slew boxes, 5 active
coils) is solved once per objective of :func:`allocator.allocate`, on DAQP (the real-time
backend) where it supports the objective, else on Clarabel (which supports them all;
:data:`BACKENDS`):

* ``loss``: the weighted ohmic loss (eq. 16 inside the limits);
* ``peak``: the least largest current, ties broken by the least loss;
* ``sparse``: the weighted L1 norm (fewest coils, convexly), ties by the least loss;
* ``thermal``: the loss weighted by each coil's resistance at its temperature, with the
  coil nearest the move's start :data:`HOT_RISE` hotter than the others (a coil that has
  dwelt under the translator).

Per objective: the mean ohmic loss Σ R_k(T_k) i_k² [W] at the coils' temperatures (the hot
coil's resistance raised by :data:`ALPHA_CU`), the largest |current| [A], the mean number of
coils above 1 % of that sample's largest current, the largest shortfall ‖Γi − w‖∞ [N]
where the limits bind, and the median solve time [µs] (one call each, after one warm-up).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

import allocator

from .samples import Scenario

__all__ = ["HOT_RISE", "OBJECTIVES", "compare_objectives"]

#: The objectives compared, in report order.
OBJECTIVES = ("loss", "peak", "sparse", "thermal")
#: [K] temperature rise of the hot coil of the ``thermal`` objective (estimate: a coil that
#: carried the hover current under a dwelling translator, about 2 W in a few cm³ of copper).
HOT_RISE = 40.0
#: [1/K] copper's temperature coefficient at 20 °C (IEC 60028; the thermal objective's own)
ALPHA_CU = 0.00393
#: [°C] the other coils' temperature (the resistance's reference temperature).
AMBIENT = 20.0
#: A coil counts as used above this fraction of the sample's largest |current|.
USED_FRACTION = 0.01
#: The backends tried per objective, in order: the first that supports it is used.
BACKENDS = ("daqp", "clarabel")


def _backend(objective: str) -> str:
    """The first of :data:`BACKENDS` that solves ``objective``."""
    for name in BACKENDS:
        try:
            allocator.Allocator(name, objective=objective)
        except allocator.UnsupportedObjective:
            continue
        return name
    raise allocator.UnsupportedObjective(f"objective {objective!r}: none of {BACKENDS}")


def compare_objectives(scenario: Scenario, resistance: float) -> dict[str, Any]:
    """``{objective: {backend, loss_W, peak_A, coils_used, shortfall, median_us, ...}}``
    (``shortfall`` in N: the largest ‖Γi − w‖∞ of the wrench-limited samples).

    Parameters
    ----------
    scenario
        The samples (Γ of the active coils, wrench, weights, box) to solve.
    resistance
        Coil resistance [Ω] at :data:`AMBIENT`, the same for every coil.
    """
    samples = scenario.samples
    n = samples[0].effectiveness.shape[1]
    hot = int(np.argmax(np.abs(samples[0].reference))) if samples[0].reference is not None else 0
    temps = np.full(n, AMBIENT)
    temps[hot] += HOT_RISE
    r_hot = resistance * (1.0 + ALPHA_CU * (temps - AMBIENT))
    out: dict[str, Any] = {}
    for obj in OBJECTIVES:
        backend = _backend(obj)
        al = allocator.Allocator(backend, objective=obj)
        loss, peak, used, short, times = [], [], [], [], []
        problems = [
            allocator.AllocationProblem(
                s.effectiveness,
                s.wrench,
                weights=s.weights,
                limits=allocator.Limits(s.lower, s.upper, resistance=np.full(n, resistance)),
                priority_weights=s.priority_weights,
            )
            for s in samples
        ]
        tk = temps if obj == "thermal" else None
        al.solve(problems[0], temperatures=tk)  # warm-up: imports and set-up out of the timing
        statuses = []
        for prob in problems:
            t0 = time.perf_counter()
            res = al.solve(prob, temperatures=tk)
            times.append(time.perf_counter() - t0)
            i = res.currents
            statuses.append(res.status)
            loss.append(float(r_hot @ (i * i)))
            top = float(np.max(np.abs(i)))
            peak.append(top)
            used.append(int(np.sum(np.abs(i) > USED_FRACTION * top)) if top > 0 else 0)
            if res.status == "wrench_limited":
                short.append(float(np.max(np.abs(res.wrench_error))))
        out[obj] = {
            "backend": backend,
            "loss_W": float(np.mean(loss)),
            "peak_A": float(np.max(peak)),
            "coils_used": float(np.mean(used)),
            "shortfall": float(np.max(short)) if short else 0.0,
            "wrench_limited": int(sum(s == "wrench_limited" for s in statuses)),
            "failed": int(sum(s not in ("optimal", "wrench_limited") for s in statuses)),
            "median_us": float(np.median(times) * 1e6),
            "samples": len(problems),
        }
    out["_setup"] = {
        "scenario": scenario.name,
        "hot_coil": hot,
        "hot_rise_K": HOT_RISE,
        "used_fraction": USED_FRACTION,
    }
    return out


def objectives_section(table: dict[str, Any]) -> str:
    """The report's Markdown section of :func:`compare_objectives`' table."""
    setup = table["_setup"]
    rows = [
        "| objective | backend | mean loss at T [W] | peak [A] | coils used | shortfall [N] | "
        "wrench-limited | failed | median [µs] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for obj in OBJECTIVES:
        r = table[obj]
        rows.append(
            f"| {obj} | {r['backend']} | {r['loss_W']:.2f} | {r['peak_A']:.3f} | {r['coils_used']:.2f} | "
            f"{r['shortfall']:.3g} | {r['wrench_limited']}/{r['samples']} | {r['failed']} | "
            f"{r['median_us']:.0f} |"
        )
    return "\n".join(
        [
            "## Objectives on the fast move",
            "",
            f"Every sample of `{setup['scenario']}` (its replayed peak and slew boxes) solved "
            "once per objective, on DAQP where it solves the objective, else Clarabel. "
            "`thermal`: active coil "
            f"{setup['hot_coil']} (the most loaded at the start) {setup['hot_rise_K']:g} K "
            "hotter. Coils used: above "
            f"{100 * setup['used_fraction']:g} % of the sample's largest current (mean over "
            "the samples); shortfall: the largest ‖Γi − w‖∞ where the limits bind. "
            "docs/constrained.md explains when to pick which.",
            "",
            *rows,
            "",
        ]
    )
