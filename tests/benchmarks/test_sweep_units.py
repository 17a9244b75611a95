"""The sweep's parts that need no cluster: seeds, options, the store, the statistics, the CLI
without the extra, and the light imports."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from allocator.errors import AllocatorError, BackendNotFound, ProblemError
from benchmarks import cli
from benchmarks.sweep.spec import KEY_COLUMNS, MODELS, SweepSpec, TaskSpec, draw_seeds, sigmas

pa = pytest.importorskip("pyarrow")
pytest.importorskip("distributed")


def _spec(**kw: object) -> SweepSpec:
    base: dict[str, object] = dict(
        draws=3, levels=(1.0,), seed=1, spec=0.01, closed_loop=False, schemes=(5,)
    )
    base.update(kw)
    return SweepSpec(**base)  # type: ignore[arg-type]


def test_seeds_depend_only_on_root_level_and_draw() -> None:
    a = {
        (t.level, t.draw): draw_seeds(t.root_seed, t.level, t.draw)
        for t in _spec(levels=(1.0, 2.0)).tasks()
    }
    b = {
        (t.level, t.draw): draw_seeds(t.root_seed, t.level, t.draw)
        for t in _spec(levels=(2.0, 1.0)).tasks()
    }
    assert a == b
    flat = [s for v in a.values() for s in v]
    assert len(set(flat)) == len(flat)  # every stream distinct
    assert draw_seeds(1, 1.0, 0) != draw_seeds(2, 1.0, 0)
    assert draw_seeds(1, 1.0, 0) == draw_seeds(1, 1.0, 0)


def test_sigmas_scale_the_documented_defaults() -> None:
    s = sigmas(2.0)
    assert s == {"coil_offset_std_m": 0.3e-3, "amp_offset_std_A": 0.04, "amp_gain_std": 0.02}


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"draws": 0}, "--draws"),
        ({"levels": ()}, "--levels"),
        ({"levels": (1.0, float("nan"))}, "--levels"),
        ({"levels": (-1.0,)}, "--levels"),
        ({"levels": (1.0, 1.0001)}, "--levels"),
        ({"seed": -1}, "--seed"),
        ({"spec": 0.0}, "--spec"),
        ({"spec": float("inf")}, "--spec"),
        ({"schemes": (4,)}, "--active"),
    ],
)
def test_bad_options_are_named(kw: dict[str, object], field: str) -> None:
    with pytest.raises(ProblemError, match=field):
        _spec(**kw)


def test_cli_bad_option_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["sweep", "--draws", "0", "--out", str(tmp_path)]) == 2
    assert "--draws" in capsys.readouterr().err
    assert not (tmp_path / "sweep").exists()


def _rows(n: int, model: str = "nominal", level: float = 1.0) -> list[dict[str, object]]:
    sig = sigmas(level)
    rows = []
    for d in range(n):
        row: dict[str, object] = {
            "sweep_version": 1, "root_seed": 1, "level": level, "draw": d, "scheme": 5,
            "model": model, "closed_loop": False, **sig, "tolerance_seed": d,
            "coil_offset_rms_m": 1e-4, "amp_offset_rms_A": 0.02, "amp_gain_error_rms": 0.01,
            "fx_rms_N": 0.05 * (d + 1), "fz_rms_N": 0.01, "ty_rms_Nm": 0.001,
            "fx_peak_N": 0.1, "fz_peak_N": 0.02, "ty_peak_Nm": 0.002,
            "fast_x_rms_m": None, "fast_x_peak_m": None, "fast_z_peak_m": None,
            "fast_theta_peak_rad": None, "task_s": 1.0, "worker": "w", "run_id": "r",
        }  # fmt: skip
        rows.append(row)
    return rows


def test_store_round_trip_atomic_and_finished(tmp_path: Path) -> None:
    from benchmarks.sweep.store import ResultStore

    store = ResultStore(tmp_path / "data", run_id="t")
    assert store.results().num_rows == 0 and store.finished() == set()
    store.append(_rows(2, "nominal"))
    store.append(_rows(2, "section_v"))
    assert store.finished() == set()  # fitted missing: not finished
    store.append(_rows(2, "fitted"))
    table = store.results()
    assert table.num_rows == 6
    assert table.column("fx_rms_N").to_pylist()[:2] == [0.05, 0.1]
    assert len(store.finished()) == 2
    names = [p.name for p in (tmp_path / "data" / "results.parquet").iterdir()]
    assert all(n.startswith("part-t-") for n in names) and len(names) == 3  # no temp files
    # a second store (a later run) sees the same rows
    assert ResultStore(tmp_path / "data").results().num_rows == 6


def test_statistics_against_numpy(tmp_path: Path) -> None:
    from benchmarks.sweep.analysis import recovery, select, statistics
    from benchmarks.sweep.store import ResultStore

    store = ResultStore(tmp_path)
    for model in MODELS:
        store.append(_rows(10, model))
    store.append(_rows(10, "nominal"))  # a duplicate write: kept once
    spec = _spec(draws=10)
    cols = select(store.results(), spec)
    assert cols["model"].size == 30
    e = statistics(cols, spec)["1"]["5"]["nominal"]
    fx = 0.05 * np.arange(1, 11)
    assert e["fx_rms_p95_N"] == pytest.approx(np.percentile(fx, 95))
    assert e["fx_rms_p50_N"] == pytest.approx(np.median(fx))
    # spec 0.01 x 10 N = 0.1 N: draws 0 and 1 (0.05, 0.10 N) pass
    assert e["yield"] == pytest.approx(0.2)
    assert recovery(cols, spec)["1"]["5"]["fitted"]["p95_removed_fraction"] == pytest.approx(0.0)
    # 95 % of 10 draws is 10 draws (the order statistic): the largest, 0.5 N / 10 N
    assert e["spec_for_95_yield"] == pytest.approx(0.05)
    from benchmarks.sweep.analysis import spec_for_yield

    rows = cols["model"] == "nominal"
    assert spec_for_yield(cols, rows, 0.8) == pytest.approx(0.04)  # 8th of 10: 0.4 N
    cols["ty_rms_Nm"][np.flatnonzero(rows)[:3]] = 1.0  # 3 of 10 fail Ty: no spec gives 80 %
    assert spec_for_yield(cols, rows, 0.8) is None
    # other seeds' or levels' rows in the dataset are not this sweep's
    assert select(store.results(), _spec(draws=10, seed=2))["model"].size == 0
    assert select(store.results(), _spec(draws=10, levels=(2.0,)))["model"].size == 0


def test_closed_loop_statistics_and_report(tmp_path: Path) -> None:
    from benchmarks.sweep.analysis import recovery, select, statistics
    from benchmarks.sweep.report import report_md
    from benchmarks.sweep.store import ResultStore

    store = ResultStore(tmp_path)
    for model in MODELS:
        rows = _rows(4, model)
        for r in rows:
            r.update(closed_loop=True, fast_x_rms_m=1e-6, fast_x_peak_m=1e-5 * (1 + r["draw"]),
                     fast_z_peak_m=2e-6, fast_theta_peak_rad=3e-5)  # fmt: skip
        store.append(rows)
    spec = _spec(draws=4, closed_loop=True)
    cols = select(store.results(), spec)
    e = statistics(cols, spec)["1"]["5"]["fitted"]
    assert e["fast_x_peak_p95_m"] == pytest.approx(np.percentile([1e-5, 2e-5, 3e-5, 4e-5], 95))
    assert e["fast_theta_peak_p50_rad"] == pytest.approx(3e-5)
    runtime = {"tasks": 0, "done": 0, "failed": 0, "retried": 0, "skipped_finished": 4,
               "workers": 1, "scheduler": "LocalCluster", "startup_s": 1.0, "wall_s": 0.0,
               "tasks_per_s": None, "task_s_median": None, "speedup_2_vs_1": None,
               "why_no_speedup": "skipped", "noop_roundtrip_ms": 1.0, "noop_pipelined_ms": 1.0,
               "total_s": 1.0}  # fmt: skip
    results = {
        "levels": statistics(cols, spec),
        "recovery": recovery(cols, spec),
        "runtime": runtime,
        "projection": {"available": False},
        "sweep": {
            "draws": 4,
            "levels": [1.0],
            "seed": 1,
            "spec": 0.01,
            "closed_loop": True,
            "schemes": [5],
            "rows": 12,
            "dataset": "d",
        },
        "failures": {"attempts_failed": 0, "draws_without_rows": 0, "examples": []},
    }
    text = report_md(results, [])
    assert "fast move" in text and "| 38.5 |" in text  # x peak P95 [µm] of the table


def test_rows_keyed_as_the_issue_says() -> None:
    assert {"root_seed", "level", "draw", "scheme", "model"} <= set(KEY_COLUMNS)
    assert {"coil_offset_std_m", "amp_offset_std_A", "amp_gain_std"} <= set(KEY_COLUMNS)
    assert TaskSpec(1, 1.0, 2, (5,), False).key == (1, 1.0, 2, False)


def test_missing_extra_is_exit_2_with_install_command(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import now fails: not installed
    assert cli.main(["sweep", "--quick", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "pip install 'coilbench[sweep]'" in err and "distributed" in err
    with pytest.raises(BackendNotFound) as info:
        from benchmarks.sweep.run import require_extra

        require_extra()
    assert isinstance(info.value, AllocatorError)


def test_plain_coilbench_without_extra_says_it_skipped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setattr(cli, "SUBCOMMANDS", {"sweep": "benchmarks.sweep"})
    js = tmp_path / "all.json"
    assert cli.main(["--quiet", "--out", str(tmp_path), "--json", str(js)]) == 0
    index = (tmp_path / "index.md").read_text()
    assert "sweep" in index and "skipped" in index and "coilbench[sweep]" in index
    assert json.loads(js.read_text()) == {}


def test_import_allocator_and_plants_never_import_dask() -> None:
    code = (
        "import sys, allocator, plants, benchmarks.cli, benchmarks.sweep, benchmarks.sweep.task;"
        "bad = [m for m in ('dask', 'distributed', 'pyarrow', 'tqdm') if m in sys.modules];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stdout + res.stderr
