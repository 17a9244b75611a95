"""The stored force-constant fit: within its bounds, the default, reproducible from its record."""

from __future__ import annotations

import math

import numpy as np
import pytest

from allocator.errors import ProblemError
from benchmarks.stage.fit import (
    BOUNDS,
    NAMES,
    _theta,
    _z,
    cost_of,
    evaluate,
    params_from,
    stored_fit,
)
from plants.dual_coil.params import FORCE_CONSTANT_FAMILIES, StageParameters
from plants.dual_coil.stage import DualCoilStage


@pytest.fixture(scope="module")
def record() -> dict:
    return stored_fit()


def test_fitted_parameters_within_their_bounds(record: dict) -> None:
    assert tuple(record["names"]) == NAMES
    assert {k: tuple(v) for k, v in record["bounds"].items()} == BOUNDS
    for name in NAMES:
        lo, hi = BOUNDS[name]
        assert lo <= record["theta"][name] <= hi, name
    # physical sense of the bounds themselves
    assert BOUNDS["k_macro_curvature"][0] > 0 and BOUNDS["k_macro_asymmetry"][0] > 0
    assert BOUNDS["k_macro_saturation"][0] >= 0
    assert max(abs(v) for v in BOUNDS["k_macro_offset"]) <= 0.02


def test_fitted_family_is_the_default(record: dict) -> None:
    fitted = params_from(record["theta"])
    assert fitted == StageParameters()
    assert StageParameters().with_family("fitted") == StageParameters()
    legacy = StageParameters().with_family("stand_in_x5")
    for key, value in FORCE_CONSTANT_FAMILIES["stand_in_x5"].items():
        assert getattr(legacy, key) == value
    with pytest.raises(ProblemError, match="family"):
        StageParameters().with_family("guess")


def test_true_mean_of_the_fitted_curves(record: dict) -> None:
    # the F-I curves average to the paper's 13.5 and 0.5 N/A exactly (trapezoid over the
    # stroke, both directions, against the closed form K̄)
    st = DualCoilStage()
    x = np.linspace(-st.params.stroke, st.params.stroke, 20001)
    for coil, kbar in (("macro", 13.5), ("micro", 0.5)):
        k = 0.5 * (st.k_curve(coil, x, True) + st.k_curve(coil, x, False))
        assert np.trapezoid(k, x) / (x[-1] - x[0]) == pytest.approx(kbar, rel=1e-8)
    assert math.exp(record["residuals"]["k_average:micro"]) == pytest.approx(
        1.0 + record["theta"]["k_micro_offset"],
        rel=1e-5,  # np.mean on 2001 points
    )


def test_stored_fit_is_reproducible_from_its_provenance(record: dict) -> None:
    # the record's residuals come back exactly from its θ (seeded, deterministic runs)
    ev = evaluate(record["theta"])
    assert ev["residuals"].keys() == record["residuals"].keys()
    for key, value in record["residuals"].items():
        assert ev["residuals"][key] == pytest.approx(value, abs=1e-9), key
    cost = 0.5 * sum(v * v for v in ev["residuals"].values())
    assert cost == pytest.approx(record["cost"], rel=1e-9)


def test_short_refinement_finds_no_better_point(record: dict) -> None:
    # one probe per parameter, half of the coordinate search's last spacing (1/27 of the box)
    # towards the interior; a stored optimum that any of them beats by more than 2 % would
    # not be the optimum the record claims
    z0 = _z(record["theta"])
    step = 0.5 / 27.0
    for j, name in enumerate(NAMES):
        z = z0.copy()
        z[j] = z0[j] + step if z0[j] + step <= 1.0 else z0[j] - step
        c = cost_of(_theta(z))
        assert c >= 0.98 * record["cost"], (name, c, record["cost"])
