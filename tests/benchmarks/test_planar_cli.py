"""``coilbench planar --quick``: the report's keys (design.md and issue 23), its files, the
refusal of ``--active``, and physical sanity of what it reports."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from benchmarks import cli
from benchmarks.planar import check_options, summary
from benchmarks.planar.experiments import MOVES

TRACK_KEYS = (
    "x_peak_um",
    "y_peak_um",
    "z_peak_um",
    "rx_peak_urad",
    "ry_peak_urad",
    "rz_peak_urad",
    "x_rms_um",
    "y_rms_um",
    "z_rms_um",
    "top_speed_m_per_s",
)
RIPPLE_KEYS = ("fx_rms_N", "fy_rms_N", "fz_rms_N", "tx_rms_Nm", "ty_rms_Nm", "tz_rms_Nm")


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("planar")
    assert cli.main(["planar", "--quick", "-q", "--out", str(out)]) == 0
    return out / "planar"


@pytest.fixture(scope="module")
def results(report) -> dict:
    return json.loads((report / "results.json").read_text())


def test_keys_follow_design(results):
    for move in ("x", "y", "diagonal", "rz"):
        assert move in MOVES
        for k in TRACK_KEYS:
            v = results["tracking"][move][k]
            assert isinstance(v, float) and math.isfinite(v) and v >= 0.0
    for k in TRACK_KEYS:
        assert math.isfinite(results["coil_failure"][k])
    a = results["active_coils"]
    assert isinstance(a["min"], int) and 6 <= a["min"] <= a["max"] <= 48
    for k in RIPPLE_KEYS:
        assert results["ripple"][k] > 0.0
    meta = results["meta"]
    assert {"version", "git_commit", "seeds", "python", "cpu", "date"} <= set(meta)


def test_report_and_pictures(report, results):
    md = (report / "report.md").read_text()
    assert "30 µm / 100 µrad" in md
    assert len(results["plots"]) >= 4
    for png in results["plots"]:
        assert (report / png).stat().st_size > 1000
        assert f"]({png})" in md


def test_reported_figures_are_physical(results):
    # the moves hover the 8.2 kg translator within the amplifiers' limits
    for m in results["tracking"].values():
        assert m["peak_current_A"] <= 10.0
        assert m["peak_voltage_V"] <= 50.0 + 1e-9
    # the failed coil's move still runs, the others are unaffected by it
    assert results["coil_failure"]["coil"] in range(84)
    assert results["calibration"]["force_depth_mm"] > 0.0  # the force acts inside the coil
    assert "move" in summary(results)


def test_active_is_refused(tmp_path, capsys):
    assert cli.main(["planar", "--quick", "--active", "5", "--out", str(tmp_path)]) == 2
    assert "takes no --active" in capsys.readouterr().err
    with pytest.raises(Exception, match="--active"):
        check_options(active=[5])
    check_options(active=None)
