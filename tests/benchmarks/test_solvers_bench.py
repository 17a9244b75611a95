"""``coilbench solvers --quick``: keys of design.md, sane values, files written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("cvxpy")  # the maglev reference
pytest.importorskip("daqp")

from benchmarks import solvers
from benchmarks.cli import main

SCENARIOS = (
    "sweep",
    "peak_limit_ok",
    "peak_limit_short",
    "fast_move",
    "coil_failure",
    "f18_sls",
    "f18_wls",
    "admire7",
)
KEYS = (
    "median_us",
    "p99_us",
    "max_us",
    "success_rate",
    "max_equality_residual",
    "max_bound_violation",
    "max_deviation_from_reference",
    "median_iterations",
    "samples",
)


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("reports")
    assert main(["solvers", "--quick", "--out", str(out), "-q"]) == 0
    data = json.loads((out / "solvers" / "results.json").read_text())
    return data, out / "solvers"


def test_files(results: tuple[dict, Path]) -> None:
    _, d = results
    for name in ("report.md", "results.json", "latency.png", "currents.png"):
        assert (d / name).stat().st_size > 0
    text = (d / "report.md").read_text()
    assert "fast_move" in text and "raw" in text


def test_keys_and_values(results: tuple[dict, Path]) -> None:
    data, _ = results
    assert set(data["scenarios"]) == set(SCENARIOS)
    for sname, rows in data["scenarios"].items():
        assert "daqp" in rows
        for b, r in rows.items():
            for k in KEYS:
                assert k in r, (sname, b, k)
            assert 0.0 <= r["success_rate"] <= 1.0
            assert r["samples"] >= 1
            if b in ("daqp", "osqp", "clarabel"):
                # the native constrained backends pass every sample
                assert r["success_rate"] == 1.0, (sname, b, r)
                assert r["max_bound_violation"] <= 1e-6
    perf = data["performance"]
    for b in ("daqp", "osqp", "clarabel"):
        assert {"ours_median_us", "raw_median_us", "ratio"} <= set(perf[b])
        assert perf[b]["max_difference_A"] <= 1e-6
    assert "commutation_sample_us" in perf and "trajectory_samples_per_s" in perf
    if "compiled_ratio" in perf:  # design.md's performance keys, beside each other
        assert perf["fitted_compiled_ratio"] == perf["compiled_targets"]["fitted_compiled_ratio"]
    meta = data["meta"]
    assert meta["cpu"] and meta["dependencies"]["daqp"]


def test_summary(results: tuple[dict, Path]) -> None:
    data, _ = results
    text = solvers.summary(data)
    assert "sweep" in text and "performance" in text


def test_objectives_on_the_fast_move(results: tuple[dict, Path]) -> None:
    """Issue 30's comparison: every objective on the same samples, with the invariants
    that hold whatever the solver: the least-peak objective's largest current is no larger
    than the least-loss one's, and every objective meets the same attainable wrench (the
    priority stage 1 is shared), so the shortfalls agree."""
    data, d = results
    obj = data["objectives"]
    for name in ("loss", "peak", "sparse", "thermal"):
        row = obj[name]
        assert {"loss_W", "peak_A", "coils_used", "shortfall", "median_us"} <= set(row)
        assert row["failed"] == 0 and row["samples"] >= 1, (name, row)
        assert row["loss_W"] > 0 and row["median_us"] > 0
        assert row["shortfall"] == pytest.approx(obj["loss"]["shortfall"], rel=1e-6, abs=1e-9)
    assert obj["peak"]["peak_A"] <= obj["loss"]["peak_A"] * (1 + 1e-9)
    assert "## Objectives on the fast move" in (d / "report.md").read_text()
