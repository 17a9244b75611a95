"""Adversarial input on the allocator's older surfaces: a typed error or an honest answer.

Issue 20, item 7, one case (at least) per class and surface:

* non-numeric or non-integral scalars given to :class:`allocator.Limits`, to the
  raised-cosine schedule :class:`allocator.CommutationScheme` and to the slew window
  (:class:`allocator.limits.Amplifier`, :func:`allocator.limits.slew_window`,
  :func:`allocator.limits.peak_limits`);
* a back-EMF of the wrong length;
* non-finite priority weights (and weights whose squares over- or underflow);
* absurd velocities or previous currents on the array-level calls.

Each bad input must raise :class:`allocator.ProblemError` whose message names the field
(and the value where one is printable); bools are not numbers; numpy scalars are; a
float equal to an integer is taken as that integer for the integer fields (documented
in :mod:`allocator._scalars`). Where an input is legal, the answer is checked against
independent truth (the exact R-L step, the certified reference of
:mod:`tests.reference`), with fixed thresholds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import allocator
from allocator import AllocationProblem, Allocator, CommutationScheme, Limits, ProblemError
from allocator.limits import Amplifier, back_emf, peak_limits, slew_window
from tests.reference import current_scale, reference

BACKENDS = allocator.available_backends()
CONSTRAINED = [b for b in BACKENDS if b != "closed-form"]

G = np.array([[1.0, 0.5, 0.2, 0.1], [0.0, 1.0, 0.3, -0.2], [0.3, 0.0, 1.0, 0.4]])
W = np.array([1.0, 1.0, 0.5])
PITCH = 0.0126  # [m] 3/2 tau_n of the linear actuator (a plausible value, not needed exactly)

#: Scalars that are not real numbers, with the words the message must contain.
NOT_REAL = [
    ("3", "string"),
    (b"3", "string"),
    (True, "boolean"),
    (np.bool_(False), "boolean"),
    (1 + 2j, "complex"),
    (None, "required"),
    ([3.0], "shape (1,)"),
    (np.array([3.0, 4.0]), "shape (2,)"),
    (object(), "object"),
]


# ---- Limits ----------------------------------------------------------------------------
@pytest.mark.parametrize(("value", "words"), [c for c in NOT_REAL if c[0] is not None])
def test_limits_max_power_must_be_a_real_scalar(value: object, words: str) -> None:
    """(``None`` is legal there: no power limit.)"""
    with pytest.raises(ProblemError, match=r"limits\.max_power") as exc:
        Limits(-1.0, 1.0, resistance=1.0, max_power=value)
    assert words in str(exc.value)


@pytest.mark.parametrize("value", [np.float64(3.0), np.float32(3.0), np.int64(3), np.array(3.0), 3])
def test_limits_max_power_takes_numpy_scalars(value: object) -> None:
    lim = Limits(-1.0, 1.0, resistance=1.0, max_power=value)
    assert type(lim.max_power) is float and lim.max_power == 3.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"resistance": [[1.0, 2.0]]}, r"limits\.resistance: .*1-D"),
        ({"resistance": []}, r"limits\.resistance: .*shape \(0,\)"),
        (
            {"resistance": [1.0, 0.0, 1.0, 1.0]},
            r"limits\.resistance: must be > 0, got 0.0 for coil 1",
        ),
        ({"resistance": [1.0, 2.0]}, r"limits\.resistance: 2 entries, but limits\.lower has 4"),
        ({"resistance": "1"}, r"limits\.resistance: expected numbers"),
        ({"resistance": np.inf}, r"limits\.resistance: infinite"),
    ],
)
def test_limits_resistance_is_checked(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ProblemError, match=match):
        Limits(-np.ones(4), np.ones(4), **kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("field", ["lower", "upper"])
def test_limits_refuse_an_empty_bound(field: str) -> None:
    kwargs = {"lower": -1.0, "upper": 1.0, field: []}
    with pytest.raises(ProblemError, match=rf"limits\.{field}: .*shape \(0,\)"):
        Limits(**kwargs)


# ---- the raised-cosine schedule ---------------------------------------------------------
def _scheme(**kwargs: object) -> CommutationScheme:
    args: dict[str, object] = {"n_active": 5, "pitch": PITCH, "n_coils": 10, "axis": 0}
    args.update(kwargs)
    return CommutationScheme(**args)  # type: ignore[arg-type]


@pytest.mark.parametrize("field", ["n_active", "n_coils", "axis"])
@pytest.mark.parametrize(("value", "words"), NOT_REAL)
def test_scheme_integer_fields_refuse_non_numbers(field: str, value: object, words: str) -> None:
    with pytest.raises(ProblemError, match=rf"^{field}: ") as exc:
        _scheme(**{field: value})
    assert words in str(exc.value)


@pytest.mark.parametrize(("value", "words"), NOT_REAL)
def test_scheme_pitch_refuses_non_numbers(value: object, words: str) -> None:
    with pytest.raises(ProblemError, match=r"^pitch: ") as exc:
        _scheme(pitch=value)
    assert words in str(exc.value)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("n_active", 5.5),
        ("n_active", np.nan),
        ("n_active", np.inf),
        ("n_coils", 10.5),
        ("axis", 0.25),
        ("n_active", np.float64(6.000001)),
    ],
)
def test_scheme_integer_fields_refuse_non_integral_values(field: str, value: object) -> None:
    with pytest.raises(ProblemError, match=rf"^{field}: expected an integer"):
        _scheme(**{field: value})


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("pitch", 0.0, r"^pitch: must be finite and > 0"),
        ("pitch", -PITCH, r"^pitch: must be finite and > 0"),
        ("pitch", np.nan, r"^pitch: must be finite and > 0"),
        ("pitch", np.inf, r"^pitch: must be finite and > 0"),
        ("n_coils", 9, r"^n_coils: expected an even count"),
        ("n_coils", 0, r"^n_coils: expected an even count"),
        ("n_active", 11, r"^n_active: 11 does not fit 10 coils"),
        ("n_active", 1, r"^n_active: 1 does not fit"),
        ("axis", -1, r"^axis: expected a pose index >= 0"),
    ],
)
def test_scheme_fields_out_of_range(field: str, value: object, match: str) -> None:
    with pytest.raises(ProblemError, match=match):
        _scheme(**{field: value})


def test_scheme_takes_numpy_and_integral_float_counts_as_ints() -> None:
    """Documented: numpy integers and floats equal to an integer are those ints, so the
    scheme equals (and hashes as) the one built from Python ints and behaves the same."""
    ref = _scheme()
    for kwargs in (
        {"n_active": np.int64(5), "n_coils": np.int32(10), "axis": np.int8(0)},
        {"n_active": 5.0, "n_coils": 10.0, "axis": 0.0},
        {"n_active": np.array(5), "pitch": np.float64(PITCH)},
    ):
        sch = _scheme(**kwargs)
        assert sch == ref and hash(sch) == hash(ref)
        assert type(sch.n_active) is int and type(sch.n_coils) is int and type(sch.axis) is int
        assert type(sch.pitch) is float
        assert sch.stroke == ref.stroke and sch.alphas == ref.alphas
        poses = np.array([[0.001, 0.002, 0.0], [-0.01, 0.002, 0.0]])
        c1, w1 = sch.active(poses)
        c0, w0 = ref.active(poses)
        np.testing.assert_array_equal(c1, c0)
        np.testing.assert_array_equal(w1, w0)


# ---- the slew window --------------------------------------------------------------------
AMP = {"peak_current": 10.0, "supply_voltage": 24.0, "resistance": 1.2, "inductance": 1.1e-3}


@pytest.mark.parametrize(("value", "words"), NOT_REAL)
def test_slew_window_dt_must_be_a_real_scalar(value: object, words: str) -> None:
    with pytest.raises(ProblemError, match=r"^dt: ") as exc:
        slew_window(np.zeros(4), value, 24.0, 1.2, 1.1e-3)  # type: ignore[arg-type]
    assert words in str(exc.value)


@pytest.mark.parametrize("dt", [0.0, -1e-4, np.nan, np.inf])
def test_slew_window_dt_out_of_range(dt: float) -> None:
    with pytest.raises(ProblemError, match=r"^dt: must be finite and > 0"):
        slew_window(np.zeros(4), dt, 24.0, 1.2, 1.1e-3)


@pytest.mark.parametrize("dt", [np.float32(2.5e-4), np.array(2.5e-4), np.float64(2.5e-4)])
def test_slew_window_dt_takes_numpy_scalars(dt: object) -> None:
    """The same window as the exact step of L di/dt = v − R i − e (written out here)."""
    i0, v, r, ind, e = 1.7, 24.0, 1.2, 1.1e-3, 3.0
    lo, hi = slew_window([i0], dt, v, r, ind, e)  # type: ignore[arg-type]
    step = float(dt)  # type: ignore[arg-type]
    a = math.exp(-r * step / ind)
    assert lo[0] == pytest.approx(a * i0 + (1 - a) * (-v - e) / r, rel=1e-12)
    assert hi[0] == pytest.approx(a * i0 + (1 - a) * (v - e) / r, rel=1e-12)


@pytest.mark.parametrize(
    "field", ["previous_currents", "supply_voltage", "resistance", "inductance", "emf"]
)
@pytest.mark.parametrize(
    ("value", "words"), [("1", "strings"), (True, "booleans"), (1j, "complex")]
)
def test_slew_window_arrays_refuse_non_numbers(field: str, value: object, words: str) -> None:
    args: dict[str, object] = {
        "previous_currents": np.zeros(4),
        "dt": 2.5e-4,
        "supply_voltage": 24.0,
        "resistance": 1.2,
        "inductance": 1.1e-3,
        "emf": 0.0,
    }
    args[field] = value if field != "previous_currents" else [value] * 4
    with pytest.raises(ProblemError, match=rf"^{field}: ") as exc:
        slew_window(**args)  # type: ignore[arg-type]
    assert words in str(exc.value)


@pytest.mark.parametrize("field", list(AMP))
@pytest.mark.parametrize(
    ("value", "words"),
    [("1", "strings"), (True, "booleans"), (1 + 0j, "complex"), (None, "required"), ([], "1-D")],
)
def test_amplifier_refuses_non_numbers(field: str, value: object, words: str) -> None:
    with pytest.raises(ProblemError, match=rf"^Amplifier\.{field}: ") as exc:
        Amplifier(**{**AMP, field: value})
    assert words in str(exc.value)


@pytest.mark.parametrize(("value", "words"), NOT_REAL)
def test_amplifier_slew_box_dt_must_be_a_real_scalar(value: object, words: str) -> None:
    with pytest.raises(ProblemError, match=r"^dt: ") as exc:
        Amplifier(**AMP).slew_box(np.zeros(4), value)  # type: ignore[arg-type]
    assert words in str(exc.value)


@pytest.mark.parametrize(
    ("n", "match"),
    [
        (4.5, r"^n: expected an integer, got 4.5"),
        ("4", r"^n: expected an integer, got the string"),
        (True, r"^n: expected an integer, got the boolean"),
        (None, r"^n: a value is required"),
        (0, r"^n: expected a coil count >= 1"),
        (-3, r"^n: expected a coil count >= 1"),
    ],
)
def test_peak_box_coil_count_is_checked(n: object, match: str) -> None:
    with pytest.raises(ProblemError, match=match):
        peak_limits(10.0, n)  # type: ignore[arg-type]
    with pytest.raises(ProblemError, match=match):
        Amplifier(**AMP).peak_box(n)  # type: ignore[arg-type]


@pytest.mark.parametrize("n", [np.int64(4), 4.0])
def test_peak_box_takes_numpy_and_integral_counts(n: object) -> None:
    lo, hi = Amplifier(**AMP).peak_box(n)  # type: ignore[arg-type]
    np.testing.assert_array_equal(hi, np.full(4, 10.0))
    np.testing.assert_array_equal(lo, np.full(4, -10.0))


# ---- a back-EMF of the wrong length -----------------------------------------------------
@pytest.mark.parametrize("emf", [np.zeros(3), np.zeros(5), np.zeros((1, 4)), np.zeros((4, 1))])
def test_back_emf_of_the_wrong_length(emf: np.ndarray) -> None:
    with pytest.raises(ProblemError, match=rf"^emf: expected a scalar or 4 entries .*{emf.shape}"):
        slew_window(np.zeros(4), 2.5e-4, 24.0, 1.2, 1.1e-3, emf)
    with pytest.raises(ProblemError, match=r"^emf: expected a scalar or 4 entries"):
        Amplifier(**AMP).slew_box(np.zeros(4), 2.5e-4, emf)


def test_back_emf_velocity_of_the_wrong_length() -> None:
    with pytest.raises(ProblemError, match=r"^velocity: expected shape \(3,\), got \(4,\)"):
        back_emf(G, np.zeros(4))


def test_amplifier_of_the_wrong_coil_count() -> None:
    amp = Amplifier(**{**AMP, "supply_voltage": [24.0, 24.0]})
    with pytest.raises(ProblemError, match=r"^supply_voltage: expected a scalar or 4 entries"):
        amp.slew_box(np.zeros(4), 2.5e-4)


# ---- absurd velocities and previous currents --------------------------------------------
def test_back_emf_overflow_names_the_velocity() -> None:
    with pytest.raises(ProblemError, match=r"^velocity: .*back-EMF of coil \d overflow"):
        back_emf(G * 10.0, np.full(3, 1e308))


@pytest.mark.parametrize(
    ("previous", "emf", "field"),
    [
        (np.full(4, 1e300), 0.0, "previous_currents"),
        (np.array([0.0, 1e20, 0.0, 0.0]), 0.0, "previous_currents"),
        (np.zeros(4), 1e300, "emf"),
        (np.zeros(4), np.array([0.0, 0.0, -1e200, 0.0]), "emf"),
    ],
)
def test_slew_window_lost_to_round_off_is_refused(
    previous: np.ndarray, emf: object, field: str
) -> None:
    """A window 4.6 A wide around 1e20 A (or more) cannot be represented: refused."""
    with pytest.raises(ProblemError, match=rf"^{field}: .* for coil \d .*lost to round-off"):
        slew_window(previous, 2.5e-4, 24.0, 1.2, 1.1e-3, emf)
    with pytest.raises(ProblemError, match=rf"^{field}: "):
        Amplifier(**AMP).slew_box(previous, 2.5e-4, emf)


def test_absurd_velocity_through_back_emf_is_refused() -> None:
    """A velocity of 1e200 m/s gives a finite back-EMF (1e200 V) but no usable window."""
    e = back_emf(G, np.full(3, 1e200))
    with pytest.raises(ProblemError, match=r"^emf: .*lost to round-off"):
        slew_window(np.zeros(4), 2.5e-4, 24.0, 1.2, 1.1e-3, e)


def test_large_but_representable_previous_currents_give_the_exact_window() -> None:
    """1e6 A is unphysical but representable: the window is the exact R-L step."""
    i0, v, r, ind, dt = 1e6, 24.0, 1.2, 1.1e-3, 2.5e-4
    lo, hi = slew_window([i0], dt, v, r, ind)
    a = math.exp(-r * dt / ind)
    assert lo[0] == pytest.approx(a * i0 - (1 - a) * v / r, rel=1e-12)
    assert hi[0] - lo[0] == pytest.approx(2 * (1 - a) * v / r, rel=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("field", "index"), [("lower", 1), ("upper", 2)])
def test_solve_arrays_refuses_non_finite_window_edges(backend: str, field: str, index: int) -> None:
    """A NaN bound (what a window computed from NaN currents would give) is refused."""
    lo, hi = np.full(4, -1.0), np.full(4, 1.0)
    (lo if field == "lower" else hi)[index] = np.nan
    with pytest.raises(ProblemError, match="lower/upper: coil"):
        Allocator(backend).solve_arrays(G, W, np.ones(4), lo, hi)


# ---- priority weights -------------------------------------------------------------------
BAD_PRIORITY = [
    ([1.0, np.inf, 1.0], "finite and > 0, got inf at index 1|infinite value inf"),
    ([1.0, np.nan, 1.0], "finite and > 0, got nan at index 1|NaN at index"),
    ([np.nan, 1.0, 1.0], "finite and > 0, got nan at index 0|NaN at index"),
    ([1.0, 1.0, -np.inf], "finite and > 0, got -inf at index 2|infinite value -inf"),
    ([1.0, 0.0, 1.0], "finite and > 0, got 0.0 at index 1"),
    ([1.0, -1.0, 1.0], "finite and > 0, got -1.0 at index 1"),
    ([1e300, 1.0, 1.0], "underflows"),
    ([1e-300, 1.0, 1.0], "underflows"),
]


@pytest.mark.parametrize(("s", "match"), BAD_PRIORITY)
def test_problem_refuses_bad_priority_weights(s: list[float], match: str) -> None:
    with pytest.raises(ProblemError, match=rf"^priority_weights: (.*)({match})"):
        AllocationProblem(G, W, limits=Limits(-0.3, 0.3), priority_weights=s)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("s", "match"), BAD_PRIORITY)
def test_solve_arrays_refuses_bad_priority_weights(
    backend: str, s: list[float], match: str
) -> None:
    """The per-sample path too: for a demand that is met (where S does not matter) and
    one that is not."""
    al = Allocator(backend)
    for w in (W * 0.1, W * 10.0):
        with pytest.raises(ProblemError, match=rf"^priority_weights: (.*)({match})"):
            al.solve_arrays(G, w, np.ones(4), np.full(4, -0.3), np.full(4, 0.3), np.array(s))


def test_plan_refuses_bad_priority_weights() -> None:
    model = _Affine()
    sch = _scheme(n_active=4, n_coils=4)
    for s, match in BAD_PRIORITY:
        with pytest.raises(ProblemError, match=rf"^priority_weights: (.*)({match})"):
            allocator.Plan(model, sch, "daqp", priority_weights=s)


class _Affine:
    """A minimal effectiveness model: Γ = G for every pose (4 coils, 3 DOF, pose size 3)."""

    n_coils, n_dof, pose_size = 4, 3, 3

    def effectiveness(self, poses: np.ndarray, coils: np.ndarray) -> np.ndarray:
        return np.asarray(G[:, coils].transpose(1, 0, 2), dtype=np.float64)


@pytest.mark.parametrize("backend", CONSTRAINED)
@pytest.mark.parametrize("scale", [1e-120, 1e120, 1e300])
def test_priority_weights_only_their_ratios_matter(backend: str, scale: float) -> None:
    """Priority weights of 1e300 (whose squares overflow) give the answer of their
    ratios: the certified reference of the problem with s / max(s), to 1e-6 of the
    current scale."""
    ratios = np.array([1.0, 0.25, 0.5])
    prob = AllocationProblem(G, W * 10, limits=Limits(-0.3, 0.3), priority_weights=ratios * scale)
    ref = reference(AllocationProblem(G, W * 10, limits=Limits(-0.3, 0.3), priority_weights=ratios))
    res = Allocator(backend).solve(prob)
    if res.status == "solver_failed":
        assert backend not in {"daqp", "osqp", "clarabel"}, res.message
        return
    assert res.status == "wrench_limited", (res.status, res.message)
    s = current_scale(prob.lower, prob.upper, res.currents)
    np.testing.assert_allclose(res.currents, ref, atol=1e-6 * s, rtol=0)


def test_wls_priority_weights_that_overflow_with_gamma_are_refused() -> None:
    prob = AllocationProblem(G, W * 10, limits=Limits(-0.3, 0.3), priority_weights=[1e160] * 3)
    with pytest.raises(ProblemError, match=r"^priority_weights: with mode='wls'.*overflows"):
        allocator.allocate(prob, backend="daqp", mode="wls", gamma=1e6)


# ---- absurd demands on the array-level calls --------------------------------------------
HUGE = np.full(3, 1e300)  # [N, N, N·m] from Γ of 1e-10 N/A: 1e310 A, beyond float64


def test_allocate_batch_refuses_overflowing_currents() -> None:
    with pytest.raises(ProblemError, match=r"^wrench: eq\. 16's currents of sample 1 overflow"):
        allocator.allocate_batch(G * 1e-10, np.vstack((W, HUGE)))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("bounded", [False, True])
def test_overflowing_demand_is_a_problem_error(backend: str, bounded: bool) -> None:
    """Typed, naming the wrench, on the typed and the array-level calls (never NaN
    currents with a status)."""
    lo, hi = (np.full(4, -1.0), np.full(4, 1.0)) if bounded else (None, None)
    lim = Limits(lo, hi) if bounded else None
    with pytest.raises(ProblemError, match=r"^wrench: .*overflow"):
        Allocator(backend).solve(AllocationProblem(G * 1e-10, HUGE, limits=lim))
    with pytest.raises(ProblemError, match=r"^wrench: .*overflow"):
        Allocator(backend).solve_arrays(G * 1e-10, HUGE, np.ones(4), lo, hi)


@pytest.mark.parametrize("backend", BACKENDS)
def test_large_but_representable_demand_is_answered(backend: str) -> None:
    """1e150 N from Γ of 1e-10 N/A: currents of 1e160 A are representable, and eq. 16
    (bounds inactive) is the exact answer; relative agreement 1e-9."""
    prob = AllocationProblem(G * 1e-10, W * 1e150)
    res = Allocator(backend).solve(prob)
    expect = allocator.allocate_batch(G, W[None, :])[0] * 1e160
    if res.status == "solver_failed":
        assert backend not in {"closed-form", "daqp", "osqp", "clarabel"}, res.message
        return
    assert res.status == "optimal", res.message
    np.testing.assert_allclose(res.currents, expect, rtol=1e-9, atol=0)
