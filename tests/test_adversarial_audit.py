"""Regressions of the issue-20 audit: what an independent adversarial probe still found.

Each case is a class of bad input that gave an untyped exception, a silent answer or a
wrong status after the first round of fixes: a typed :class:`~allocator.ProblemError`
naming the member or field is the expected outcome, and the good neighbour of each case
still answers. The oracle is the broken input itself (which field was broken), fixed
here, and for the good neighbours Γ i = w through the model's own Γ at 1e-9 relative.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from allocator import Plan, ProblemError
from allocator.limits import Amplifier
from allocator.tables import CommutationTable, commutation_table
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.planar.actuator import PlanarMaglevActuator
from tests.allocator.test_adversarial_engine import Toy, Window

ACT = LinearMaglevActuator()
HUGE = np.full((3, 3), 1e308)
POSES = np.tile([0.0, 2e-3, 0.0], (3, 1))


def _raises(fn: Any, *words: str) -> None:
    with pytest.raises(ProblemError) as info:
        fn()
    for w in words:
        assert w in str(info.value), (w, str(info.value))


# ---- a demand beyond float64 on the vectorised closed form ---------------------------------
def test_commutate_trajectory_refuses_a_demand_it_cannot_represent() -> None:
    """It returned all-zero currents (the run's solver_failed status dropped)."""
    _raises(lambda: ACT.commutate_trajectory(HUGE, np.zeros(3), 2e-3), "wrenches[0]", "overflow")


def test_plan_run_refuses_a_demand_that_overflows_as_plan_step_does() -> None:
    """plan.run said solver_failed ("Γ D Γᵀ ill-conditioned") where plan.step raises."""
    plan = ACT.plan(5)
    _raises(lambda: plan.step(HUGE[0], POSES[0]), "wrench")
    _raises(lambda: plan.run(HUGE, POSES), "wrenches[0]", "overflow")
    w = np.array([[2.0, 10.0, 0.01], [1e308, 1e308, 1e308], [2.0, 10.0, 0.01]])
    _raises(lambda: plan.run(w, POSES), "wrenches[1]")


def test_a_large_representable_demand_still_runs_exactly() -> None:
    w = np.array([[2e150, 1e151, 1e148]] * 3)
    cur = ACT.commutate_trajectory(w, np.zeros(3), 2e-3)
    gam = ACT.effectiveness(0.0, 2e-3)
    for j in range(3):
        assert np.abs(gam @ cur[j] - w[j]).max() <= 1e-9 * np.abs(w[j]).max()


# ---- a schedule whose active() is not a pair -----------------------------------------------
class _Answer(Window):
    def __init__(self, answer: Any) -> None:
        self.answer = answer

    def active(self, poses: np.ndarray) -> Any:
        coils, d = Window.active(self, poses)
        return self.answer(coils, d)


@pytest.mark.parametrize(
    "answer",
    [
        lambda c, d: c,
        lambda c, d: None,
        lambda c, d: (c, d, d),
        lambda c, d: (c,),
        lambda c, d: "cd",
        lambda c, d: {"coils": c, "weights": d},
    ],
    ids=["coils only", "None", "three", "one", "text", "dict"],
)
@pytest.mark.parametrize("path", ["step", "run", "table"])
def test_an_active_answer_that_is_not_coils_and_weights_is_named(answer: Any, path: str) -> None:
    """These raised ValueError or TypeError from the plan's own unpacking."""
    plan = Plan(Toy(), _Answer(answer))
    poses = np.linspace(0.1, 3.9, 5)[:, None]
    w = np.tile([1.5, -0.7, 0.4], (5, 1))
    call = {
        "step": lambda: plan.step(w[0], [1.3]),
        "run": lambda: plan.run(w, poses),
        "table": lambda: plan.table(poses),
    }[path]
    _raises(call, "schedule.active", "(coils, weights)")


def test_an_active_answer_as_a_list_pair_is_taken() -> None:
    plan = Plan(Toy(), _Answer(lambda c, d: [c, d]))
    want = Plan(Toy(), Window()).step([1.5, -0.7, 0.4], [1.3]).currents
    np.testing.assert_array_equal(plan.step([1.5, -0.7, 0.4], [1.3]).currents, want)


# ---- a schedule's stroke -------------------------------------------------------------------
@pytest.mark.parametrize(
    "stroke",
    [(4.0, 0.0), (np.nan, 1.0), "ab", (0.0,), (0.0, 1.0, 2.0), ((0.0, 1.0), (2.0, 1.0)), None],
)
def test_a_stroke_that_is_not_ordered_pairs_is_refused_at_construction(stroke: object) -> None:
    """Reversed, NaN and text strokes were accepted (and printed in OutOfStroke messages)."""
    sched = type("S", (Window,), {"stroke": stroke})()
    _raises(lambda: Plan(Toy(), sched), "schedule.stroke")


@pytest.mark.parametrize(
    "stroke", [(0.0, 4.0), (-np.inf, np.inf), ((0.0, 4.0), (-1.0, 1.0)), (1, 1), [0, 4]]
)
def test_an_ordered_stroke_is_taken(stroke: object) -> None:
    sched = type("S", (Window,), {"stroke": stroke})()
    assert Plan(Toy(), sched).step([1.5, -0.7, 0.4], [1.3]).status == "optimal"


# ---- the planar schedule called directly ---------------------------------------------------
PLANAR = PlanarMaglevActuator()
SCHED = PLANAR.schedule()
GOOD = np.array([[0.01, -0.02, 1e-3, 0.0, 0.0, 0.0]])


@pytest.mark.parametrize("member", ["contains", "active", "weights"])
@pytest.mark.parametrize(
    "poses",
    [np.zeros((2, 5)), np.zeros(6), "pose", np.zeros((1, 6)) + 1j, None],
    ids=["(2,5)", "(6,)", "text", "complex", "None"],
)
def test_planar_schedule_names_poses_it_cannot_read(member: str, poses: object) -> None:
    """contains took a (2, 5) array and answered; text raised AttributeError."""
    _raises(lambda: getattr(SCHED, member)(poses), "poses")


def test_planar_schedule_reads_lists_and_nan_is_outside() -> None:
    assert SCHED.contains(GOOD.tolist()).tolist() == [True]
    assert SCHED.contains(np.full((1, 6), np.nan)).tolist() == [False]
    c_list, d_list = SCHED.active(GOOD.tolist())
    c_arr, d_arr = SCHED.active(GOOD)
    np.testing.assert_array_equal(c_list, c_arr)
    np.testing.assert_array_equal(d_list, d_arr)
    _raises(lambda: SCHED.active(np.full((1, 6), np.nan).tolist()), "poses")


# ---- the table's names and units -----------------------------------------------------------
def _table() -> CommutationTable:
    return commutation_table(
        ACT.plan(5),
        (0.0, 2e-3, 0.0),
        [("px", 0, [0.0, 0.01])],
        wrench_names=("Fx", "Fz", "Ty"),
        wrench_units=("N", "N", "N*m"),
        axis_units=("m",),
    )


@pytest.mark.parametrize(
    "field, value",
    [
        ("wrench_names", None),
        ("wrench_names", "FxFzTy"),
        ("wrench_units", None),
        ("axis_units", "m"),
        ("axis_units", 5),
        ("axes", None),
        ("breakpoints", None),
        ("breakpoints", "ab"),
    ],
)
def test_table_fields_that_are_not_sequences_are_named(field: str, value: object) -> None:
    """wrench_names=None raised TypeError (len of None)."""
    t = _table()
    args = {
        "axes": t.axes,
        "breakpoints": t.breakpoints,
        "table": t.table,
        "wrench_names": t.wrench_names,
        "wrench_units": t.wrench_units,
        "axis_units": t.axis_units,
    }
    args[field] = value
    _raises(lambda: CommutationTable(**args), field)  # type: ignore[arg-type]


def test_table_fields_as_lists_are_taken() -> None:
    t = _table()
    u = CommutationTable(
        list(t.axes),
        list(t.breakpoints),
        t.table,
        list(t.wrench_names),
        list(t.wrench_units),
        list(t.axis_units),
    )
    assert u.wrench_names == ("Fx", "Fz", "Ty") and u.axes == ("px",)
    np.testing.assert_array_equal(u.table, t.table)


# ---- the slew window's message names the velocity ------------------------------------------
def test_an_absurd_velocity_is_named_as_the_back_emf_of_the_velocity() -> None:
    p = ACT.params
    amp = Amplifier(p.peak_current, 12.0, p.resistance, p.inductance)
    plan = ACT.plan(5, "closed-form", amplifier=amp)
    assert plan.step([10.0, 10.0, 0.0], [0.012, 2e-3, 0.0]).status == "optimal"  # a slew window
    _raises(
        lambda: plan.step([10.0, 10.0, 0.0], [0.012, 2e-3, 0.0], [1e200, 0.0, 0.0]),
        "emf",
        "velocity",
    )


def test_a_planar_demand_whose_wrench_overflows_is_named_by_the_closed_form() -> None:
    """6 × 1e308 N: eq. 16's currents are finite (7.6e307 A) but Γi overflows; the closed
    form names the wrench, as the 3-DOF path and plan.run do (it said solver_failed,
    'Γ D Γᵀ ill-conditioned'), and an ordinary demand still answers."""
    act = PlanarMaglevActuator()
    pose = [0.0, 0.0, 1e-3, 0.0, 0.0, 0.0]
    with np.errstate(over="ignore", invalid="ignore"):
        with pytest.raises(ProblemError, match=r"^wrench: .*overflows float64"):
            act.commutate(np.full(6, 1e308), pose)
    assert act.commutate([0.0, 0.0, 80.0, 0.0, 0.0, 0.0], pose).status == "optimal"
