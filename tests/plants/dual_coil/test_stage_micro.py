"""Why the paper's micro PI gain (Kpµ = 2 N/N) cannot be stable in the 1 kHz loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from allocator.errors import ProblemError
from plants.dual_coil.control import (
    PAPER_GAINS,
    ControllerGains,
    max_stable_micro_gain,
    micro_loop_gain_margin,
    spectral_radius,
)
from plants.dual_coil.stage import DualCoilStage

STAGE = DualCoilStage()


def test_ideal_loop_margin_is_exactly_two() -> None:
    # independent truth: for 1/(m s²) under ZOH and P⁻¹ = m(1 − z⁻¹)²/Ts²,
    # P⁻¹G(e^jθ) = cos(θ/2) e^(−1.5jθ): −180° at θ = 2π/3 with modulus 1/2
    theta = 2.0 * math.pi / 3.0
    h = math.cos(theta / 2.0) * np.exp(-1.5j * theta)
    assert np.angle(h) == pytest.approx(-math.pi, abs=1e-12) or np.angle(h) == pytest.approx(
        math.pi, abs=1e-12
    )
    gm, f = micro_loop_gain_margin(STAGE, 0.0, mass_only=True, drive_lag=False)
    assert gm == pytest.approx(1.0 / abs(h), rel=1e-4)
    assert f == pytest.approx(STAGE.params.sample_rate / 3.0, rel=1e-3)


def test_every_real_term_lowers_the_margin_below_two() -> None:
    ideal, _ = micro_loop_gain_margin(STAGE, 0.0, mass_only=True, drive_lag=False)
    spring, _ = micro_loop_gain_margin(STAGE, 0.0, mass_only=False, drive_lag=False)
    lag, _ = micro_loop_gain_margin(STAGE, 0.0, mass_only=False, drive_lag=True)
    assert lag < spring < ideal
    assert lag < PAPER_GAINS.kp_micro
    # the margin agrees with the poles of the micro loop alone: stable just below, not above
    g = ControllerGains(ki_micro=0.0)
    assert spectral_radius(STAGE, g.with_(kp_micro=0.98 * lag), "micro") < 1.0
    assert spectral_radius(STAGE, g.with_(kp_micro=1.02 * lag), "micro") > 1.0


@pytest.mark.parametrize("kp", [15.0, 120.0, 180.0])
def test_largest_stable_micro_gain_is_below_the_papers(kp: float) -> None:
    g = ControllerGains(kp=kp)
    kmax = max_stable_micro_gain(STAGE, g)
    assert 1.0 < kmax < PAPER_GAINS.kp_micro
    assert spectral_radius(STAGE, g.with_(kp_micro=kmax), "macro_micro") < 1.0
    assert spectral_radius(STAGE, g.with_(kp_micro=kmax + 2e-4), "macro_micro") >= 1.0
    # ours (the paper's 2 read as A/N times 0.5 N/A) is stable at every Kp
    assert spectral_radius(STAGE, g, "macro_micro") < 1.0


def test_margin_rejects_bad_input() -> None:
    with pytest.raises(ProblemError, match="ki_micro"):
        micro_loop_gain_margin(STAGE, -1.0)
