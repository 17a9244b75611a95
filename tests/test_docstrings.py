"""Numpydoc sections on every public function and method of :mod:`allocator` and :mod:`plants`.

The rules and what counts as public are in :mod:`tests.docstring_rules` (python-control's
``test_docstrings`` checks its public API the same way): ``Parameters`` naming every
parameter, ``Returns`` where a value is returned, ``Raises`` naming every exception a
``raise`` statement in the body raises; public nested helpers included.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from .docstring_rules import Item, problems, public_items, raised_names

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
        "plants.dual_coil.sim.simulate",
    ):
        assert name in names
    assert len(ITEMS) > 300


def test_the_rules_catch_a_missing_section() -> None:
    src = '''
def f(a, b):
    """Summary.

    Parameters
    ----------
    a
        The a.
    """
    if a:
        raise ValueError("a")
    return a + b
'''
    node = ast.parse(src).body[0]
    assert isinstance(node, ast.FunctionDef)
    assert raised_names(node) == {"ValueError"}
    found = problems(Item("f", Path("f.py"), node))
    assert found == ["Parameters lacks ['b']", "no Returns section", "Raises lacks ['ValueError']"]


@pytest.mark.parametrize("item", ITEMS, ids=lambda item: item.name)
def test_numpydoc_sections(item: Item) -> None:
    found = problems(item)
    assert not found, f"{item.name} ({item.path.name}:{item.node.lineno}): " + "; ".join(found)
