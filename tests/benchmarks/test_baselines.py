"""The speed benchmarks' baselines compute what they claim (their timings are never asserted).

Each baseline is plain numpy (or a raw solver call) written from the papers; here each
one is checked against the plan's currents, so a ratio against it compares the same
answer computed two ways.
"""

from __future__ import annotations

import numpy as np

import allocator
from allocator import AllocationProblem, Limits
from benchmarks.solvers.baselines import (
    MaglevSheet,
    RawDaqp,
    maglev_all_coils,
    maglev_all_coils_batch,
    maglev_batch,
    maglev_sample,
)
from plants.maglev.actuator import LinearMaglevActuator


def test_the_maglev_baselines_give_the_plans_currents() -> None:
    act = LinearMaglevActuator()
    for n in (5, 7):
        sheet = MaglevSheet(act, n)
        lo, hi = act.scheme(n).stroke
        x = np.linspace(lo, hi, 9)
        pz = 2e-3
        w = np.array([10.0, 10.0, 0.3])
        ref = act.plan(n).run(np.tile(w, (9, 1)), np.stack([x, np.full(9, pz), np.zeros(9)], 1))
        batch = maglev_batch(sheet, np.tile(w, (9, 1)), x, pz)
        full_batch = maglev_all_coils_batch(sheet, np.tile(w, (9, 1)), x, pz)
        np.testing.assert_allclose(full_batch, ref.currents, rtol=0, atol=1e-12)
        for j in range(9):
            coils, gam, _d, i = maglev_sample(sheet, w, float(x[j]), pz)
            full = np.zeros(act.n_coils)
            full[coils] = i
            np.testing.assert_allclose(full, ref.currents[j], rtol=0, atol=1e-12)
            np.testing.assert_allclose(batch[j], i, rtol=0, atol=1e-12)
            np.testing.assert_allclose(
                gam, act.effectiveness(float(x[j]), pz)[:, coils], atol=1e-12
            )
            np.testing.assert_allclose(
                maglev_all_coils(sheet, w, float(x[j]), pz), ref.currents[j], rtol=0, atol=1e-12
            )


def test_the_raw_daqp_call_solves_the_bounded_problem() -> None:
    """One-shot DAQP against the typed DAQP call (a second solver path) and the KKT
    sign of the bound that binds."""
    act = LinearMaglevActuator()
    sch = act.scheme(6)
    px = float(np.mean(sch.stroke))
    _, coils = sch.locate(px)
    gam = act.effectiveness(px, 2e-3)[:, np.asarray(coils)]
    d = np.maximum(sch.weights(px), 0.05)
    w = np.array([10.0, 10.0, 0.0])
    free = allocator.allocate(AllocationProblem(gam, w, d)).currents
    cap = 0.97 * float(np.max(np.abs(free)))
    lo, hi = np.full(6, -cap), np.full(6, cap)
    x = RawDaqp(gam, d)(w, lo, hi)
    typed = allocator.Allocator("daqp").solve(AllocationProblem(gam, w, d, limits=Limits(lo, hi)))
    assert typed.status == "optimal"
    np.testing.assert_allclose(gam @ x, w, atol=1e-8)
    assert np.all(x <= hi + 1e-9) and np.all(x >= lo - 1e-9)
    assert np.isclose(np.max(np.abs(x)), cap, rtol=1e-9)  # the box binds
    np.testing.assert_allclose(x, typed.currents, atol=1e-7)
