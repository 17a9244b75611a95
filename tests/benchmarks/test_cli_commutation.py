"""`coilbench commutation` writes its report, JSON keys and plots; bad options fail clearly."""

from __future__ import annotations

import json

import pytest

from benchmarks.cli import main


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reports")
    js = out / "copy.json"
    assert (
        main(
            [
                "commutation",
                "--quick",
                "--quiet",
                "--out",
                str(out),
                "--json",
                str(js),
                "--active",
                "5",
                "6",
                "7",
            ]
        )
        == 0
    )
    return out, js


def test_results_json_keys(quick_run):
    out, js = quick_run
    res = json.loads((out / "commutation" / "results.json").read_text())
    assert json.loads(js.read_text())["schemes"].keys() == res["schemes"].keys()
    assert set(res["schemes"]) >= {"5", "6", "7"}
    for n, periods in (("5", 6), ("6", 5), ("7", 4)):
        s = res["schemes"][n]
        for key in (
            "stroke_mm",
            "switch_periods",
            "mean_loss_W",
            "peak_loss_W",
            "peak_current_A",
            "max_slew_A_per_s",
            "max_wrench_error",
        ):
            assert key in s, key
        assert s["switch_periods"] == periods
        assert s["max_wrench_error"] < 1e-9
    assert res["schemes"]["5"]["stroke_mm"] == pytest.approx(190.9, abs=0.05)
    m = [res["schemes"][n]["mean_loss_W"] for n in ("5", "6", "7")]
    assert m[2] < m[1] < m[0]
    meta = res["meta"]
    for key in ("version", "git_commit", "seeds", "python", "dependencies", "cpu", "date"):
        assert key in meta


def test_report_and_plots_written(quick_run):
    out, _ = quick_run
    d = out / "commutation"
    text = (d / "report.md").read_text()
    assert "| active |" in text
    for name in ("currents_5.png", "currents_6.png", "currents_7.png", "loss.png"):
        assert (d / name).stat().st_size > 10_000
        assert f"]({name})" in text
    assert not list(d.glob(".*"))  # no temp files left behind


def test_bad_active_count_is_a_clear_error(tmp_path, capsys):
    assert main(["commutation", "--quick", "--quiet", "--out", str(tmp_path), "--active", "4"]) == 2
    assert "n_active: 4 does not fit" in capsys.readouterr().err


def test_plain_run_writes_index_and_keyed_json(tmp_path, monkeypatch):
    import benchmarks.cli as cli

    monkeypatch.setattr(cli, "SUBCOMMANDS", {"commutation": "benchmarks.commutation"})
    js = tmp_path / "all.json"
    assert (
        cli.main(["--quick", "--quiet", "--out", str(tmp_path), "--json", str(js), "--active", "5"])
        == 0
    )
    index = (tmp_path / "index.md").read_text()
    assert "[commutation](commutation/report.md)" in index
    assert "wall time" in index
    data = json.loads(js.read_text())
    assert list(data) == ["commutation"]
    assert list(data["commutation"]["schemes"]) == ["5"]


def test_missing_reference_solver_skips_solvers_clearly(tmp_path, monkeypatch, capsys):
    import importlib.util

    import benchmarks.cli as cli

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "cvxpy" else real(name, *a)
    )
    assert cli.main(["solvers", "--quick", "--quiet", "--out", str(tmp_path)]) == 2
    assert "pip install 'coilbench[solvers]'" in capsys.readouterr().err
    monkeypatch.setattr(
        cli,
        "SUBCOMMANDS",
        {"commutation": "benchmarks.commutation", "solvers": "benchmarks.solvers"},
    )
    assert cli.main(["--quick", "--quiet", "--out", str(tmp_path), "--active", "5"]) == 0
    index = (tmp_path / "index.md").read_text()
    assert "| solvers | skipped: coilbench solvers needs ['cvxpy']" in index
    assert "skipped solvers" in capsys.readouterr().err
