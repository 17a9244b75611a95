"""``coilbench export --limits``: the constrained C written beside the closed form."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from allocator.errors import ProblemError
from benchmarks import cli
from benchmarks.export.constrained import constrained_part, report_section
from benchmarks.export.generated import write_sources
from benchmarks.export.run import check_options
from benchmarks.export.variants import variant
from plants.maglev.actuator import LinearMaglevActuator


def test_options() -> None:
    args = cli._parser().parse_args(["export", "--limits", "--model", "fitted"])
    assert cli._options("export", args)["limits"] is True
    args = cli._parser().parse_args(["export"])
    assert cli._options("export", args)["limits"] is False
    with pytest.raises(ProblemError, match="--limits with --actuator planar"):
        check_options(limits=True, actuator="planar")
    with pytest.raises(ProblemError, match="--limits: expected a flag"):
        check_options(limits="yes")  # type: ignore[arg-type]


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_constrained_part_writes_checks_and_times(tmp_path: Path) -> None:
    act = LinearMaglevActuator()
    var = variant(act, "nominal")
    write_sources(act, [5], tmp_path, var)  # the closed form beside it (example.c calls both)
    info = constrained_part(act, var, tmp_path, True, [5], python_samples=2500)
    for name in ("constrained.h", "constrained.c", "example.c", "daqp/LICENSE", "daqp/src/daqp.c"):
        assert (tmp_path / name).is_file(), name
    assert "cbl_step" in (tmp_path / "example.c").read_text()
    assert info["compiled"] is True
    eq = info["equivalence"]
    assert eq["samples"] == 2500 and eq["samples_timed"] == 100_000
    assert eq["status_mismatches"] == 0
    assert eq["max_current_difference_A"] <= 1e-9
    assert eq["wrench_limited_samples"] > 0 and eq["bound_active_samples"] > 0
    t = info["timing"]
    assert set(t) >= {"median_us", "p99_us", "max_us", "max_iterations", "ratio"}
    assert 0 < t["median_us"] <= t["p99_us"] <= t["max_us"]
    if info["allocations"] is not None:
        assert info["allocations"]["run"] == 0
    out = info["example_output"]
    assert "wrench-limited" in out and "px = 1 m: code 1" in out, out
    text = report_section(info)
    assert "status mismatches" in text and "ratio" in text
    json.dumps(info)  # results.json can hold it
    assert np.isfinite(t["ratio"])
