"""``coilbench sweep`` on real dask clusters: local, a separately started scheduler with two
workers, a killed run resumed, a killed worker, tasks that raise, 1 worker against 2.

Every run is small (draws of the 5-coil scheme, about a second each) and checked against
the same reference: the rows of :func:`benchmarks.sweep.task.run_task` called in this
process, with no dask at all. Rows are compared exactly, timing columns excluded.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pa = pytest.importorskip("pyarrow")
distributed = pytest.importorskip("distributed")

from benchmarks.sweep.engine import HOLD_ENV  # noqa: E402
from benchmarks.sweep.run import run  # noqa: E402
from benchmarks.sweep.spec import TIMING_COLUMNS, TaskSpec  # noqa: E402
from benchmarks.sweep.store import ResultStore  # noqa: E402
from benchmarks.sweep.task import run_task  # noqa: E402

SEED, LEVEL, DRAWS, SCHEMES = 7, 1.0, 4, (5,)
OPTS: dict[str, Any] = dict(
    draws=DRAWS, levels=[LEVEL], seed=SEED, active=list(SCHEMES), verbose=False, scale_tasks=0
)
#: A level at which the section V calibration fails for most draws (coil σ 3 mm: a
#: crossing leaves its fit window), so the task raises a ProblemError.
BAD_LEVEL = 20.0


def _identity(row: dict[str, Any]) -> tuple[Any, ...]:
    return tuple((k, row[k]) for k in sorted(row) if k not in TIMING_COLUMNS)


def _rows(data: Path) -> list[tuple[Any, ...]]:
    table = ResultStore(data).results()
    return sorted(_identity(r) for r in table.to_pylist())


@pytest.fixture(scope="module")
def reference() -> list[tuple[Any, ...]]:
    """The rows straight from run_task, in this process (no cluster)."""
    rows = []
    for d in range(DRAWS):
        rows += run_task(TaskSpec(SEED, LEVEL, d, SCHEMES, False))["rows"]
    return sorted(_identity(r) for r in rows)


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    root = tmp_path_factory.mktemp("local")
    (root / "sweep").mkdir()
    res = run(root / "sweep", data_dir=root / "data", workers=2, **OPTS)
    return root, res


def test_local_cluster_run(local_run: tuple[Path, dict[str, Any]], reference: list[Any]) -> None:
    root, res = local_run
    assert _rows(root / "data") == reference
    rt = res["runtime"]
    assert (rt["tasks"], rt["done"], rt["failed"], rt["workers"]) == (DRAWS, DRAWS, 0, 2)
    assert rt["scheduler"] == "LocalCluster" and rt["tasks_per_s"] > 0
    assert rt["worker_env"]["OPENBLAS_NUM_THREADS"] == "1"
    assert rt["speedup_2_vs_1"] is None and "skipped" in rt["why_no_speedup"]
    assert rt["noop_roundtrip_ms"] > 0
    entry = res["levels"]["1"]["5"]["fitted"]
    for key in ("fx_rms_p50_N", "fx_rms_p95_N", "fx_rms_p99_N", "fz_rms_p95_N", "ty_rms_p95_Nm"):
        assert entry[key] > 0
    assert entry["draws"] == DRAWS and 0.0 <= entry["yield"] <= 1.0
    # the report and results.json are written; the plots exist
    saved = json.loads((root / "sweep" / "results.json").read_text())
    assert set(saved) >= {"levels", "runtime", "meta"}
    assert set(saved["runtime"]) >= {"tasks", "failed", "wall_s", "workers", "tasks_per_s"}
    assert "speedup_2_vs_1" in saved["runtime"]
    report = (root / "sweep" / "report.md").read_text()
    for section in ("Ripple percentiles", "calibration recovers", "Failures", "Runtime"):
        assert section in report
    assert (root / "sweep" / "ripple_cdf.png").stat().st_size > 1000
    assert (root / "sweep" / "percentiles.png").stat().st_size > 1000


def test_fitted_beats_nominal_on_every_draw(local_run: tuple[Path, dict[str, Any]]) -> None:
    rows = ResultStore(local_run[0] / "data").results().to_pylist()
    by = {(r["draw"], r["model"]): r["fx_rms_N"] for r in rows}
    for d in range(DRAWS):
        assert by[(d, "fitted")] < 0.1 * by[(d, "nominal")]


def test_rerun_skips_finished_tasks_and_adds_no_rows(
    local_run: tuple[Path, dict[str, Any]], reference: list[Any], tmp_path: Path
) -> None:
    root, _ = local_run
    res = run(tmp_path, data_dir=root / "data", workers=1, **OPTS)
    assert res["runtime"]["tasks"] == 0 and res["runtime"]["skipped_finished"] == DRAWS
    assert _rows(root / "data") == reference  # no duplicates
    assert res["levels"]["1"]["5"]["nominal"]["draws"] == DRAWS  # reported from the dataset


def test_one_worker_gives_the_same_rows(tmp_path: Path, reference: list[Any]) -> None:
    run(tmp_path, data_dir=tmp_path / "data", workers=1, **OPTS)
    assert _rows(tmp_path / "data") == reference


def _cli(out: Path, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "benchmarks.cli", "sweep", "--out", str(out), "--quiet",
        "--draws", str(DRAWS * 2), "--levels", str(LEVEL), "--seed", str(SEED),
        "--active", "5", "--scale-tasks", "0", "--workers", "2", *extra,
    ]  # fmt: skip


def _parts(data: Path) -> list[Path]:
    return list((data / "results.parquet").glob("part-*.parquet"))


def test_killed_run_resumes_to_the_uninterrupted_rows(tmp_path: Path, reference: list[Any]) -> None:
    """Killed at a known point (the engine's hold hook: two tasks flushed, then it waits),
    so the partial count is exact on any machine, then resumed to the full rows."""
    out = tmp_path / "reports"
    data = out / "sweep-data"
    held = 2
    env = {**os.environ, HOLD_ENV: str(held)}
    proc = subprocess.Popen(_cli(out), start_new_session=True, stderr=subprocess.PIPE, env=env)
    try:
        deadline = time.monotonic() + 300  # a generous bound on a stuck run, not a timing
        while len(_parts(data)) < held and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the held run exited instead of waiting to be killed"
        assert len(_parts(data)) == held, "the held run did not flush its tasks"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the command and its cluster, mid-run
        proc.wait()
    partial = ResultStore(data).results().num_rows
    assert partial == held * 3  # one row per model, for each flushed task
    # a file caught mid-write stays a ".tmp-" file, which no reader opens
    res = subprocess.run(_cli(out), capture_output=True, text=True, check=False, timeout=300)
    assert res.returncode == 0, res.stderr
    saved = json.loads((out / "sweep" / "results.json").read_text())
    assert saved["runtime"]["skipped_finished"] == held
    rows = _rows(data)
    assert len(rows) == DRAWS * 2 * 3  # no duplicates
    assert [r for r in rows if dict(r)["draw"] < DRAWS] == reference


def _failing_draws() -> set[int]:
    bad = set()
    for d in range(2):
        try:
            run_task(TaskSpec(SEED, BAD_LEVEL, d, SCHEMES, False))
        except Exception:
            bad.add(d)
    return bad


def test_a_task_that_raises_is_recorded_retried_and_counted(tmp_path: Path) -> None:
    bad = _failing_draws()
    assert bad, "expected the calibration to fail at this level"
    opts = {**OPTS, "draws": 2, "levels": [LEVEL, BAD_LEVEL]}
    res = run(tmp_path, data_dir=tmp_path / "data", workers=2, **opts)
    rt = res["runtime"]
    assert rt["failed"] == len(bad) and rt["retried"] == len(bad) and rt["done"] == 4 - len(bad)
    fails = ResultStore(tmp_path / "data").failures().to_pylist()
    assert sorted((f["draw"], f["attempt"]) for f in fails) == sorted(
        (d, a) for d in bad for a in (1, 2)
    )
    assert all("ProblemError" in f["error"] and f["level"] == BAD_LEVEL for f in fails)
    assert res["failures"]["draws_without_rows"] == len(bad)
    assert "ProblemError" in (tmp_path / "report.md").read_text()
    # a rerun skips the finished tasks and retries the failed ones
    again = run(tmp_path, data_dir=tmp_path / "data", workers=2, **opts)
    assert again["runtime"]["skipped_finished"] == 4 - len(bad)
    assert again["runtime"]["failed"] == len(bad)
    assert len(ResultStore(tmp_path / "data").failures()) == 4 * len(bad)


@pytest.fixture(scope="module")
def external_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """``dask scheduler`` and ``dask worker --nworkers 2`` as separate processes."""
    d = tmp_path_factory.mktemp("cluster")
    sfile = d / "scheduler.json"
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "134217728"}
    common = ["--no-dashboard"]
    sched = subprocess.Popen(
        [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
         "--scheduler-file", str(sfile), *common],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while not sfile.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    workers = subprocess.Popen(
        [sys.executable, "-m", "dask", "worker", "--scheduler-file", str(sfile),
         "--nworkers", "2", "--nthreads", "1", *common],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True,
    )  # fmt: skip
    try:
        address = json.loads(sfile.read_text())["address"]
        with distributed.Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=90)
        yield address
    finally:
        for p in (workers, sched):
            os.killpg(p.pid, signal.SIGTERM)
        for p in (workers, sched):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_separate_scheduler_and_two_workers(
    external_cluster: str, tmp_path: Path, reference: list[Any]
) -> None:
    opts = {**OPTS, "scale_tasks": 1}
    res = run(tmp_path, data_dir=tmp_path / "data", scheduler=external_cluster, **opts)
    assert _rows(tmp_path / "data") == reference
    rt = res["runtime"]
    assert rt["workers"] == 2 and rt["scheduler"] == external_cluster
    assert rt["speedup_2_vs_1"] is not None and rt["tasks_per_s_2"] > 0
    assert {r["worker"] for r in ResultStore(tmp_path / "data").results().to_pylist()}


def test_killed_worker_loses_only_its_running_task(
    external_cluster: str, tmp_path: Path, reference: list[Any]
) -> None:
    with distributed.Client(external_cluster) as c:
        c.wait_for_workers(2, timeout=90)
        pids = c.run(os.getpid)
        box: dict[str, Any] = {}

        def go() -> None:
            try:
                box["res"] = run(
                    tmp_path, data_dir=tmp_path / "data", scheduler=external_cluster, **OPTS
                )
            except BaseException as exc:  # pragma: no cover - reported below
                box["exc"] = exc

        t = threading.Thread(target=go)
        t.start()
        killed = None
        deadline = time.monotonic() + 120
        while killed is None and time.monotonic() < deadline and t.is_alive():
            for addr, keys in c.processing().items():
                if any(str(k).startswith("sweep-") for k in keys) and addr in pids:
                    os.kill(pids[addr], signal.SIGKILL)
                    killed = addr
                    break
            time.sleep(0.02)
        t.join(timeout=300)
        c.wait_for_workers(2, timeout=90)  # the nanny restarts it
    assert "exc" not in box, box.get("exc")
    assert killed is not None, "no sweep task was seen running"
    assert box["res"]["runtime"]["failed"] == 0
    assert _rows(tmp_path / "data") == reference


def test_closed_loop_task_fills_the_fast_move_columns() -> None:
    """With the loop closed, every model's fast move is measured; the fitted commutation
    (ripple removed) disturbs θ less than the nominal one on the same build."""
    rows = run_task(TaskSpec(SEED, LEVEL, 0, SCHEMES, True))["rows"]
    by = {r["model"]: r for r in rows}
    for r in rows:
        for col in ("fast_x_rms_m", "fast_x_peak_m", "fast_z_peak_m", "fast_theta_peak_rad"):
            assert r[col] is not None and 0 < r[col] < 1e-3, (r["model"], col, r[col])
    assert by["fitted"]["fast_theta_peak_rad"] < by["nominal"]["fast_theta_peak_rad"]
    # the open-loop columns are those of the open-loop task (the loop is extra work only)
    open_rows = run_task(TaskSpec(SEED, LEVEL, 0, SCHEMES, False))["rows"]
    for a, b in zip(rows, open_rows, strict=True):
        assert a["fx_rms_N"] == b["fx_rms_N"] and a["ty_peak_Nm"] == b["ty_peak_Nm"]


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path: Path) -> None:
    from benchmarks import cli

    argv = ["sweep", "--out", str(tmp_path), "--quiet", "--scheduler", "tcp://127.0.0.1:9"]
    assert cli.main(argv) == 2
    assert not (tmp_path / "sweep").exists()


def test_rows_do_not_depend_on_a_compiled_kernel_in_the_cache() -> None:
    """The sweep pins the numpy path: rows computed here after a nominal kernel was built
    equal those of a fresh process that cannot compile (COILBENCH_NO_COMPILE), to the last
    bit. (Before the pin, a cached kernel changed the nominal Ty in the 16th digit.)"""
    from plants.maglev import compiled
    from plants.maglev.actuator import LinearMaglevActuator

    if compiled.compiler() is None:
        pytest.skip("no C compiler: no kernel to build")
    import numpy as np

    act = LinearMaglevActuator()
    plan = act.plan(5)
    plan.compiled = True
    x = np.linspace(*act.scheme(5).stroke, 2000)
    plan.run(np.tile([10.0, 10.0, 0.0], (x.size, 1)), np.stack([x, 0 * x + 2e-3, 0 * x], 1))
    assert plan._kernel is not None
    here = run_task(TaskSpec(SEED, LEVEL, 0, SCHEMES, False))["rows"]
    code = (
        "import json; from benchmarks.sweep.task import run_task; "
        "from benchmarks.sweep.spec import TaskSpec; "
        f"print(json.dumps(run_task(TaskSpec({SEED}, {LEVEL}, 0, {SCHEMES}, False))['rows']))"
    )
    env = {**os.environ, "COILBENCH_NO_COMPILE": "1"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    fresh = json.loads(out.stdout)
    assert sorted(map(_identity, here)) == sorted(map(_identity, fresh))
