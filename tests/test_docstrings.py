"""Numpydoc sections on every public function and method of :mod:`allocator` and :mod:`plants`.

The rules and what counts as public are in :mod:`tests.docstring_rules`. ``TO_FIX``
lists the docstrings not yet brought up to them (scikit-learn's
``test_docstrings`` keeps the same kind of list): a new public function must pass,
and one on the list that passes must leave it, so the list only shrinks.
"""

from __future__ import annotations

import pytest

from .docstring_rules import Item, problems, public_items

#: Public names whose docstrings do not yet meet the rules (to be emptied, never grown).
TO_FIX: frozenset[str] = frozenset(
    {
        "plants.dual_coil.ablation.Ablation",
        "plants.dual_coil.ablation.Ablation.only",
        "plants.dual_coil.ablation.ablated_stage",
        "plants.dual_coil.control.ControllerGains.with_",
        "plants.dual_coil.control.check_stable",
        "plants.dual_coil.control.closed_loop_poles",
        "plants.dual_coil.control.loop_margins",
        "plants.dual_coil.control.max_stable_micro_gain",
        "plants.dual_coil.control.max_stable_micro_gain.<locals>.stable",
        "plants.dual_coil.control.micro_loop_gain_margin",
        "plants.dual_coil.control.plant_polynomials",
        "plants.dual_coil.control.spectral_radius",
        "plants.dual_coil.params.StageParameters.coil_cutoff",
        "plants.dual_coil.params.StageParameters.current_limit",
        "plants.dual_coil.params.StageParameters.open_loop_resolution",
        "plants.dual_coil.params.StageParameters.table",
        "plants.dual_coil.params.StageParameters.with_",
        "plants.dual_coil.params.StageParameters.with_family",
        "plants.dual_coil.params.flexure_stiffness",
        "plants.dual_coil.sim.SimResult.error",
        "plants.dual_coil.sim.SimResult.metrics",
        "plants.dual_coil.stage.DualCoilStage.check_reference",
        "plants.dual_coil.stage.DualCoilStage.check_sample_rate",
        "plants.dual_coil.stage.DualCoilStage.dac",
        "plants.dual_coil.stage.DualCoilStage.drive",
        "plants.dual_coil.stage.DualCoilStage.encoder",
        "plants.dual_coil.stage.DualCoilStage.k_curve",
        "plants.dual_coil.stage.DualCoilStage.k_model",
        "plants.dual_coil.stage.DualCoilStage.k_true",
        "plants.dual_coil.stage.DualCoilStage.mismatch",
        "plants.dual_coil.stage.DualCoilStage.table",
    }
)

ITEMS = public_items()


def test_the_scan_finds_the_public_api() -> None:
    names = {item.name for item in ITEMS}
    # a few that design.md fixes, reached through the modules that define them
    for name in (
        "allocator.api.Allocator.solve",
        "allocator.plan.Plan.step",
        "allocator.plan.Plan.run",
        "allocator.problem.AllocationProblem",
        "plants.maglev.actuator.LinearMaglevActuator.commutate",
    ):
        assert name in names


@pytest.mark.parametrize(
    "item", [item for item in ITEMS if item.name not in TO_FIX], ids=lambda item: item.name
)
def test_numpydoc_sections(item: Item) -> None:
    found = problems(item)
    assert not found, f"{item.name} ({item.path.name}:{item.node.lineno}): " + "; ".join(found)


def test_to_fix_lists_only_public_items_that_still_fail() -> None:
    fixed = sorted(item.name for item in ITEMS if item.name in TO_FIX and not problems(item))
    assert not fixed, f"these now pass, remove them from TO_FIX: {fixed}"
    assert TO_FIX <= {item.name for item in ITEMS}
