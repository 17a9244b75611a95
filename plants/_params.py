"""A parameter record with unit and source, rendered into docs and reports."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Param", "markdown_table"]


@dataclass(frozen=True)
class Param:
    """One model parameter: SI value, unit and where it comes from.

    ``source`` starts with a tag: ``[PAPER]``, ``[DERIVED]``, ``[SOURCE]`` or
    ``estimate:`` followed by the reasoning (tags of ``shared/plant-parameters.md``).
    """

    name: str
    value: float
    unit: str
    source: str


def markdown_table(params: tuple[Param, ...] | list[Param]) -> str:
    """A Markdown table of parameters (name, value, unit, source)."""
    rows = ["| parameter | value | unit | source |", "|---|---|---|---|"]
    rows += [f"| `{p.name}` | {p.value:.6g} | {p.unit} | {p.source} |" for p in params]
    return "\n".join(rows)
