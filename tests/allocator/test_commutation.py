"""Long-stroke switching: active sets, strokes, weights and current continuity (seed 000)."""

from __future__ import annotations

import numpy as np
import pytest

from allocator import OutOfStroke, ProblemError
from allocator.commutation import CommutationScheme
from plants.maglev.actuator import LinearMaglevActuator

ACT = LinearMaglevActuator()
TAU_N = 0.030 / np.sqrt(2)
P = 1.5 * TAU_N
WRENCH = np.array([10.0, 10.0, 0.0])


@pytest.mark.parametrize(
    ("n", "alphas", "stroke_tau_n"),
    [
        (5, range(-3, 3), 9.0),
        (6, range(-2, 3), 7.5),
        (7, range(-2, 2), 6.0),
        (8, range(-1, 2), 4.5),
        (9, range(-1, 1), 3.0),
        (10, range(0, 1), 1.5),
    ],
)
def test_alphas_and_stroke(n, alphas, stroke_tau_n):
    sch = ACT.scheme(n)
    assert sch.alphas == tuple(alphas)
    assert sch.switch_periods == 11 - n
    lo, hi = sch.stroke
    assert hi - lo == pytest.approx(stroke_tau_n * TAU_N, rel=1e-12)
    assert hi - lo == pytest.approx((11 - n) * 1.5 * TAU_N, rel=1e-12)
    assert lo == pytest.approx(-hi)


def test_five_coil_stroke_is_the_papers_191_mm():
    lo, hi = ACT.scheme(5).stroke
    assert (hi - lo) * 1e3 == pytest.approx(190.9, abs=0.05)


def test_active_sets_follow_the_paper():
    # seed 000: alpha = 0 -> i4..i8 (0-based 3..7); alpha = 1 -> i5..i9
    s5 = ACT.scheme(5)
    assert s5.locate(0.5 * P) == (0, (3, 4, 5, 6, 7))
    assert s5.locate(1.5 * P) == (1, (4, 5, 6, 7, 8))
    assert s5.locate(s5.stroke[0]) == (-3, (0, 1, 2, 3, 4))
    assert s5.locate(s5.stroke[1]) == (2, (5, 6, 7, 8, 9))  # last window owns x_max
    s6 = ACT.scheme(6)
    assert s6.locate(0.0) == (0, (2, 3, 4, 5, 6, 7))  # centred window [-p/2, p/2)
    assert s6.locate(-0.5 * P) == (0, (2, 3, 4, 5, 6, 7))
    assert s6.locate(0.5 * P)[0] == 1  # half-open: the boundary belongs to the next window
    s7 = ACT.scheme(7)
    assert s7.locate(0.0) == (0, (2, 3, 4, 5, 6, 7, 8))
    assert s7.locate(s7.stroke[1]) == (1, (3, 4, 5, 6, 7, 8, 9))


@pytest.mark.parametrize("n", [5, 6, 7, 8, 9, 10])
def test_raised_cosine_weights(n):
    sch = ACT.scheme(n)
    for a in sch.alphas:
        start = sch.alpha_start(a)
        w0 = sch.weights(start)
        assert w0[0] == pytest.approx(1.0) and w0[-1] == pytest.approx(0.0, abs=1e-15)
        mid = sch.weights(start + 0.5 * P)
        assert mid[0] == pytest.approx(0.5) and mid[-1] == pytest.approx(0.5)
        np.testing.assert_array_equal(mid[1:-1], 1.0)
        # eqs. 14-15 with the argument from the window start
        r = 0.3 * P
        w = sch.weights(start + r)
        assert w[0] == pytest.approx(0.5 + 0.5 * np.cos(2 * np.pi * r / (3 * TAU_N)))
        assert w[-1] == pytest.approx(0.5 - 0.5 * np.cos(2 * np.pi * r / (3 * TAU_N)))


@pytest.mark.parametrize("n", [5, 6, 7, 8, 9, 10])
def test_full_weights_are_continuous_across_switches(n):
    sch = ACT.scheme(n)
    eps = 1e-9
    for a in sch.alphas[1:]:
        x = sch.alpha_start(a)
        left, right = sch.full_weights(x - eps), sch.full_weights(x)
        np.testing.assert_allclose(left, right, atol=1e-6)


def test_out_of_stroke_names_the_stroke():
    sch = ACT.scheme(5)
    with pytest.raises(
        OutOfStroke, match=r"px: 96 mm is outside the 5-coil stroke \[-95.4594, 95.4594\] mm"
    ):
        sch.locate(0.096)
    with pytest.raises(OutOfStroke, match="7-coil stroke"):
        ACT.commutate(WRENCH, 0.07, 2e-3, n_active=7)
    with pytest.raises(OutOfStroke, match=r"px\[1\]"):
        ACT.commutate_trajectory(np.tile(WRENCH, (2, 1)), [0.0, 0.5], 2e-3)
    with pytest.raises(OutOfStroke):
        sch.locate(float("nan"))


@pytest.mark.parametrize("n", [4, 11, 0, 5.5, True])
def test_n_active_that_does_not_fit(n):
    with pytest.raises(ProblemError, match="n_active"):
        ACT.scheme(n)
    with pytest.raises(ProblemError):
        CommutationScheme(12, P, 10)


def test_generic_scheme_rejects_bad_geometry():
    with pytest.raises(ProblemError, match="n_coils"):
        CommutationScheme(5, P, 9)
    with pytest.raises(ProblemError, match="pitch"):
        CommutationScheme(5, -1.0, 10)


@pytest.mark.parametrize("n", [5, 6, 7])
def test_currents_continuous_at_switches(n):
    """The largest change between neighbouring sweep points shrinks with the step."""
    sch = ACT.scheme(n)
    lo, hi = sch.stroke
    jumps = []
    for k in (2001, 4001, 8001):
        x = np.linspace(lo, hi, k)
        i = ACT.commutate_trajectory(np.broadcast_to(WRENCH, (k, 3)), x, 2e-3, n_active=n)
        switches = np.flatnonzero(np.diff(sch.alpha_of(x)) != 0)
        assert switches.size == sch.switch_periods - 1
        jumps.append(np.abs(np.diff(i, axis=0))[switches].max())
    # halving the step halves the change at the switches (no jump)
    assert jumps[1] / jumps[0] == pytest.approx(0.5, rel=0.1)
    assert jumps[2] / jumps[1] == pytest.approx(0.5, rel=0.1)
