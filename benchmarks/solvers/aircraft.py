"""The aircraft scenarios of ``coilbench solvers``: QCAT's F-18 and the DBB book's ADMIRE.

Data shipped in ``benchmarks/data`` with their published references.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from allocator import AllocationProblem, Allocator, Limits

from .samples import Sample, Scenario

__all__ = ["DATA", "admire7", "f18", "f18_data"]

DATA = Path(__file__).resolve().parents[1] / "data"


def f18_data() -> dict[str, Any]:
    """QCAT's F-18 data and the rate-limited references (SLS and WLS)."""
    raw = json.loads((DATA / "qcat_f18.json").read_text())
    out: dict[str, Any] = {
        k: np.asarray(raw[k], dtype=np.float64) for k in ("B", "plim", "rlim", "v", "tn")
    }
    out["T"] = float(raw["T1"])
    for kind in ("sls", "wls"):
        tab = np.loadtxt(DATA / f"f18_ref_ratelimited_{kind}.csv", delimiter=",", skiprows=1)
        out[kind] = tab[:, 1:9]
    return out


def f18(mode: str) -> Scenario:
    """F-18 (3 × 8) rate-limited sequence, replayed.

    The boxes are built around the reference trajectory.

    Box at step t: [max(pmin, u_prev + rmin·T), min(pmax, u_prev + rmax·T)], T = 0.25 s,
    with u_prev the reference at t − 1 (at t = 0 the position-limited WLS solution of
    v(:, 1), as QCAT's ``alloc_sim``). S = I, d = 1.
    """
    data = f18_data()
    b, plim, rlim, v, t_step = data["B"], data["plim"], data["rlim"], data["v"], data["T"]
    ref = data["sls" if mode == "priority" else "wls"]
    u0 = (
        Allocator("daqp", mode="wls", gamma=1e6)
        .solve(AllocationProblem(b, v[:, 0], limits=Limits(plim[:, 0], plim[:, 1])))
        .currents
    )
    samples = []
    prev = u0
    for t in range(v.shape[1]):
        lo = np.maximum(plim[:, 0], prev + rlim[:, 0] * t_step)
        hi = np.minimum(plim[:, 1], prev + rlim[:, 1] * t_step)
        samples.append(
            Sample(b, v[:, t].copy(), np.ones(8), lo, hi, np.ones(3), ref[t].copy(), None)
        )
        prev = ref[t]
    name = "f18_sls" if mode == "priority" else "f18_wls"
    desc = f"F-18 3x8 rate-limited sequence (QCAT qp_sim semantics), {mode}, vs the _{'sls' if mode == 'priority' else 'wls'} reference"
    return Scenario(name, desc, samples, mode=mode, gamma=1e6)


def admire7() -> Scenario:
    """ADMIRE 3 × 7 (DBB book), 12 demands with exact SLS solutions."""
    raw = json.loads((DATA / "dbb_admire7_cases.json").read_text())
    b = np.asarray(raw["B"], dtype=np.float64)
    lo = np.asarray(raw["umin"], dtype=np.float64)
    hi = np.asarray(raw["umax"], dtype=np.float64)
    samples = [
        Sample(
            b,
            np.asarray(c["v"], dtype=np.float64),
            np.ones(7),
            lo,
            hi,
            np.ones(3),
            np.asarray(c["u_sls"], dtype=np.float64),
            None,
        )
        for c in raw["cases"]
    ]
    return Scenario("admire7", "ADMIRE 3x7, 12 demands, exact SLS references", samples)
