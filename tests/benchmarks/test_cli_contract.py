"""The subcommand contract of ``coilbench`` (benchmarks/cli.py's ``Subcommand``).

The command finds its subcommands by a package scan of :mod:`benchmarks` and names none of
them; each subpackage declares its help, place, options and run. (The recipe of
docs/developing.md adds one from outside: tests/test_recipes.py.)
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import re

import pytest

import benchmarks.cli as cli
from tests import REPO_ROOT

ROOT = REPO_ROOT
NAMES = ["commutation", "solvers", "stage", "export", "planar", "sweep"]


def test_the_scan_finds_every_subcommand_in_its_order() -> None:
    found = cli.discover()
    assert list(found) == NAMES == list(cli.SUBCOMMANDS)
    orders = [importlib.import_module(m).ORDER for m in found.values()]
    assert orders == sorted(orders) and len(set(orders)) == len(orders)


def test_cli_names_no_subcommand() -> None:
    code = (ROOT / "benchmarks" / "cli.py").read_text()
    for name in NAMES:
        assert not re.search(rf"[\"']{name}[\"']", code), name
        assert f"benchmarks.{name}" not in code, name


@pytest.mark.parametrize("name", NAMES)
def test_each_subcommand_keeps_the_contract(name: str) -> None:
    mod = importlib.import_module(f"benchmarks.{name}")
    assert isinstance(mod, cli.Subcommand)
    assert mod.NAME == name
    assert mod.HELP and "\n" not in mod.HELP
    assert isinstance(mod.PLAIN_QUICK, bool) and isinstance(mod.TAKES_ACTIVE, bool)
    assert all(isinstance(f, str) and f != name for f in mod.OUTPUTS)
    # its own options parse to keywords that check_options and run both take
    parser = argparse.ArgumentParser()
    mod.add_arguments(parser)
    own = mod.options(parser.parse_args([]))
    for fn in (mod.check_options, mod.run):
        params = inspect.signature(fn).parameters
        assert {"quick", "active"} <= set(params), fn
        assert set(own) <= set(params), (fn, own)
    active = [5] if mod.TAKES_ACTIVE else None
    first = mod.check_options(quick=True, active=active, **own)
    # a plain coilbench has no subparser for it: options() then gives run's defaults
    assert (
        mod.check_options(quick=True, active=active, **mod.options(argparse.Namespace())) == first
    )


def test_only_the_sweep_runs_quick_in_a_plain_coilbench_and_writes_beside_its_folder() -> None:
    mods = {n: importlib.import_module(f"benchmarks.{n}") for n in NAMES}
    assert [n for n, m in mods.items() if m.PLAIN_QUICK] == ["sweep"]
    assert {n: m.OUTPUTS for n, m in mods.items() if m.OUTPUTS} == {"sweep": ("sweep-data",)}
    assert [n for n, m in mods.items() if m.TAKES_ACTIVE] == ["commutation", "export", "sweep"]


def test_the_help_lists_each_subcommand_with_its_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        cli.main(["--help"])
    assert done.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for name in NAMES:
        help_ = " ".join(importlib.import_module(f"benchmarks.{name}").HELP.split())
        assert f"{name} {help_}" in text, name
    assert "numbers of active coils (commutation, export, sweep: 5-10)" in text
