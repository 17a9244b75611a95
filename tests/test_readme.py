"""The README's library example runs as written."""

from __future__ import annotations

import re

from tests import REPO_ROOT

README = REPO_ROOT / "README.md"


def test_readme_python_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no python example"
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {})


def test_usage_examples_run():
    usage = README.parent / "docs" / "usage.md"
    blocks = re.findall(r"```python\n(.*?)```", usage.read_text(), flags=re.S)
    assert len(blocks) >= 2
    for code in blocks:
        exec(compile(code, "docs/usage.md", "exec"), {})


def test_readme_quick_start_has_two_commands():
    text = README.read_text()
    quick = text.split("## Quick start", 1)[1].split("```sh", 1)[1].split("```", 1)[0]
    commands = [line.split("#")[0].strip() for line in quick.strip().splitlines()]
    assert commands == ["sh run.sh bench", "sh run.sh test"]
    ci = (README.parent / ".ci" / "run").read_text()
    assert "sh run.sh test" in ci
