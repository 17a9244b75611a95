"""The documentation states what the code does."""

from __future__ import annotations

from pathlib import Path

from plants._params import markdown_table
from plants.maglev.params import MaglevParameters

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_parameter_table_in_sync():
    text = (DOCS / "parameters.md").read_text()
    for row in markdown_table(MaglevParameters().table()).splitlines()[2:]:
        assert row in text, f"docs/parameters.md is stale: missing {row!r}"


def test_docs_exist():
    for name in ("theory.md", "usage.md", "developing.md", "parameters.md"):
        assert (DOCS / name).stat().st_size > 1000, name
