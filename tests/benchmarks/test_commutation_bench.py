"""`coilbench commutation --quick` on the true plant: ripple, calibration, tracking keys."""

from __future__ import annotations

import json

import pytest

from benchmarks.cli import main

RIPPLE = ("fx_rms_N", "fz_rms_N", "ty_rms_Nm", "fx_peak_N", "fz_peak_N", "ty_peak_Nm")
TRACK = ("x_rms_um", "x_peak_um", "z_rms_um", "z_peak_um", "theta_rms_urad", "theta_peak_urad")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("reports")
    assert main(["commutation", "--quick", "--quiet", "--out", str(out)]) == 0
    d = out / "commutation"
    return json.loads((d / "results.json").read_text()), d


def test_default_schemes_and_design_keys(results):
    res, _ = results
    assert list(res["schemes"]) == ["5", "6", "7", "8", "9", "10"]
    for s in res["schemes"].values():
        for key in RIPPLE:
            assert isinstance(s["ripple"][key], float)
            assert isinstance(s["ripple"]["calibrated"][key], float)
        for kind in ("slow", "fast"):
            for key in TRACK:
                assert isinstance(s["tracking"][kind][key], float)
        assert s["tracking"]["fast"]["top_speed_m_per_s"] > 0
    assert res["schemes"]["5"]["tracking"]["fast"]["top_speed_m_per_s"] == 1.4
    assert res["schemes"]["10"]["tracking"]["fast"]["top_speed_m_per_s"] < 0.7
    assert res["meta"]["seeds"] == {"tolerances": 1, "load_cell_noise": 2, "fit_load_cell": 3}


MODELS = ("nominal", "section_v", "fitted", "oracle")


def test_every_model_has_ripple_and_tracking_keys(results):
    """design keys of the measured-Γ issue: ripple_models and tracking_models per scheme."""
    res, _ = results
    for s in res["schemes"].values():
        assert set(s["ripple_models"]) == set(MODELS)
        assert set(s["tracking_models"]) == set(MODELS)
        for name in MODELS:
            assert set(s["ripple_models"][name]) == set(RIPPLE)
            for kind in ("slow", "fast"):
                for key in TRACK:
                    assert isinstance(s["tracking_models"][name][kind][key], float)
        # section V is the existing calibrated row, computed through its own plan
        for key in RIPPLE:
            assert s["ripple_models"]["section_v"][key] == pytest.approx(
                s["ripple"]["calibrated"][key], rel=1e-9, abs=1e-12
            )
        assert s["tracking_models"]["section_v"] == {
            k: v for k, v in s["tracking"].items() if k in ("slow", "fast")
        }


def test_fitted_model_beats_section_v_and_oracle_bounds_it(results):
    """Physics: the fitted commutation is far below section V's ripple; the oracle lower."""
    res, _ = results
    for n, s in res["schemes"].items():
        rm = s["ripple_models"]
        fitted = max(rm["fitted"]["fx_rms_N"], rm["fitted"]["fz_rms_N"])
        sec = max(rm["section_v"]["fx_rms_N"], rm["section_v"]["fz_rms_N"])
        oracle = max(rm["oracle"]["fx_rms_N"], rm["oracle"]["fz_rms_N"])
        assert fitted * 4 <= sec, n
        assert oracle < fitted, n
    mm = res["measured_models"]
    assert mm["fit"]["readings"] <= mm["fit"]["budget"] == 30_000
    assert all("met" in t and "limit" in t for t in mm["targets"])
    assert "ripple_models.png" in res["plots"] and "fit_readings.png" in res["plots"]


def test_ripple_small_for_5_to_7_and_growing_at_the_edge(results):
    res, _ = results
    rms = {
        int(n): max(s["ripple"]["fx_rms_N"], s["ripple"]["fz_rms_N"])
        for n, s in res["schemes"].items()
    }
    assert max(rms[n] for n in (5, 6, 7)) < 0.05 * 10.0  # below 5 % of the 10 N demand
    assert rms[8] > 1.5 * max(rms[5], rms[6]) and rms[9] > 1.5 * rms[8]
    assert rms[10] > 5 * rms[5]
    for n in ("5", "6", "7"):
        r = res["schemes"][n]["ripple"]
        assert r["calibrated"]["fx_rms_N"] < r["fx_rms_N"]
        src = r["sources"]
        assert src["coil_offsets_calibrated"]["fx_rms_N"] < src["coil_offsets_only"]["fx_rms_N"]


def test_tracking_stable_and_reported_against_the_planar_actuator(results):
    res, d = results
    for n in ("5", "6", "7"):
        fast = res["schemes"][n]["tracking"]["fast"]
        # section V on the plant with every imperfection (issue 24): 7 coils reach 101 µrad
        assert fast["x_peak_um"] < 30 and fast["theta_peak_urad"] < (100 if n != "7" else 150)
        assert fast["voltage_headroom_used"] < 1
    text = (d / "report.md").read_text()
    assert "30 µm and 100 µrad at 1.4 m/s and 14 m/s²" in text
    for name in ("wrench_true_5.png", "wrench_true_10.png", "tracking_error.png"):
        assert (d / name).stat().st_size > 10_000
        assert f"]({name})" in text


def test_quick_run_is_deterministic(results, tmp_path):
    res, _ = results
    assert main(["commutation", "--quick", "--quiet", "--out", str(tmp_path), "--active", "6"]) == 0
    again = json.loads((tmp_path / "commutation" / "results.json").read_text())
    assert again["schemes"]["6"]["ripple"] == res["schemes"]["6"]["ripple"]
    assert again["schemes"]["6"]["tracking"] == res["schemes"]["6"]["tracking"]
