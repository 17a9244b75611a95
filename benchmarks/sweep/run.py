"""``coilbench sweep``: a Monte-Carlo tolerance study of the maglev commutation on dask.

Draws of the true plant at tolerance levels (× the default σ's of ``docs/true_plant.md``),
each calibrated as every model prescribes (nominal, section V, fitted) and swept along
every scheme's stroke (:mod:`benchmarks.sweep.task`). The rows go to the Parquet dataset
``DIR/sweep-data/results.parquet/`` as tasks finish; the report (``DIR/sweep/``) is made
from every row of this sweep in the dataset, so a resumed run reports the whole sweep.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from allocator.errors import BackendNotFound, ProblemError

from ..options import count, finite, finite_arg, scheme_counts
from ..report import atomic_write_json, atomic_write_text, run_meta
from .spec import MAX_SEED, SCHEME_KEY, SIZES, SweepSpec, TaskSpec, scheme_key

__all__ = [
    "DATA_DIR",
    "HELP",
    "INSTALL",
    "NAME",
    "ORDER",
    "OUTPUTS",
    "PLAIN_QUICK",
    "SPEEDUP_TARGET",
    "TAKES_ACTIVE",
    "add_arguments",
    "check_options",
    "max_workers",
    "options",
    "require_extra",
    "run",
    "summary",
]

NAME = "sweep"
#: One line for ``coilbench --help`` and the index.
HELP = (
    "Monte-Carlo tolerance study on dask.distributed (extra [sweep]): ripple percentiles, "
    "yield, calibration recovery"
)
#: Its place in a plain ``coilbench``.
ORDER = 60
#: A plain ``coilbench`` runs it at its quick size (the full sweep takes long).
PLAIN_QUICK = True
#: ``--active`` selects the schemes (5-10 coils; default all six).
TAKES_ACTIVE = True
#: Folder of the datasets, beside the report folders under ``--out``.
DATA_DIR = "sweep-data"
#: Folders written under ``--out`` besides ``sweep/``: the datasets.
OUTPUTS = (DATA_DIR,)
INSTALL = "pip install 'coilbench[sweep]'"
#: Tasks/s on 2 workers over 1 that the issue asks for on 2 cores.
SPEEDUP_TARGET = 1.6
#: Tasks pinned to one worker in the scale measurement (twice as many on two).
SCALE_TASKS = {"quick": 3, "default": 8}
#: Most tasks per worker of the scale measurement: two workers take twice as many from
#: the quick size's draws at level 1 (25).
MAX_SCALE_TASKS = SIZES["quick"][0] // 2
#: Most local workers per core: each is a process of 145-190 MB (benchmarks.sweep.engine).
WORKERS_PER_CORE = 4
#: The study a projection is made for: draws and cluster cores.
PROJECT_DRAWS, PROJECT_CORES = 100_000, 64
_EXTRA = ("distributed", "pyarrow", "tqdm")


def require_extra() -> None:
    """Raise :class:`BackendNotFound` with the install command if the extra is missing."""
    missing = []
    for module in _EXTRA:
        try:
            importlib.import_module(module)
        except ImportError:
            missing.append(module)
    if missing:
        raise BackendNotFound(
            f"coilbench sweep needs the [sweep] extra (dask.distributed, pyarrow, tqdm; "
            f"missing: {', '.join(missing)}): {INSTALL}"
        )


def make_spec(
    quick: bool,
    active: Sequence[int] | None,
    draws: int | None,
    levels: Sequence[float] | None,
    seed: int,
    spec: float,
    closed_loop: bool,
) -> SweepSpec:
    """The sweep's size from the options (``--quick`` sizes unless given)."""
    size_draws, size_levels = SIZES["quick" if quick else "default"]
    return SweepSpec(
        draws=int(draws if draws is not None else size_draws),
        levels=tuple(float(v) for v in (levels if levels else size_levels)),
        seed=int(seed),
        spec=float(spec),
        closed_loop=bool(closed_loop),
        schemes=tuple(int(n) for n in (active if active else range(5, 11))),
    )


def max_workers() -> int:
    """The most local workers ``--workers`` may ask for: :data:`WORKERS_PER_CORE` per core."""
    return WORKERS_PER_CORE * (os.cpu_count() or 1)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The sweep's own options (defaults: the sweep's, or ``--quick``'s)."""
    parser.add_argument(
        "--draws",
        type=int,
        default=None,
        metavar="N",
        help="draws per level (default 200, --quick 25)",
    )
    parser.add_argument(
        "--levels",
        type=finite_arg,
        nargs="+",
        default=None,
        metavar="L",
        help="multipliers of the default tolerance sigmas (default 0.5 1 2, --quick 1 2)",
    )
    parser.add_argument("--seed", type=int, default=1, metavar="S", help="root seed (default 1)")
    parser.add_argument(
        "--spec",
        type=finite_arg,
        default=0.01,
        metavar="F",
        help="ripple spec as a fraction of the 10 N demand (default 0.01)",
    )
    parser.add_argument("--closed-loop", action="store_true", help="also run the fast move")
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="connect to a running dask scheduler instead of a local cluster",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local workers (default: one per core)",
    )
    parser.add_argument(
        "--scale-tasks",
        type=int,
        default=None,
        metavar="N",
        help="tasks per worker of the 1-vs-2-worker speed-up run (default 8, --quick 3; 0 skips it)",
    )


#: The keywords :func:`add_arguments` adds (``dest`` names).
_OPTIONS = ("draws", "levels", "seed", "spec", "closed_loop", "scheduler", "workers", "scale_tasks")


def options(args: argparse.Namespace) -> dict[str, Any]:
    """The sweep's own options from the parsed namespace (those a plain ``coilbench`` lacks
    are left to :func:`run`'s defaults)."""
    given = vars(args)
    return {k: given[k] for k in _OPTIONS if k in given}


def check_options(
    *,
    quick: bool = False,
    active: Sequence[int] | None = None,
    draws: int | None = None,
    levels: Sequence[float] | None = None,
    seed: int = 1,
    spec: float = 0.01,
    closed_loop: bool = False,
    scheduler: str | None = None,
    workers: int | None = None,
    scale_tasks: int | None = None,
) -> tuple[SweepSpec, int]:
    """The sweep and the scale measurement's tasks per worker, from checked options.

    Needs neither dask nor pyarrow: the command calls it before anything is created or
    computed.

    Raises
    ------
    ProblemError
        An option outside its domain (named): ``--draws`` < 1, a level or ``--spec``
        that is not finite, ``--workers`` outside 1..:func:`max_workers` or given with
        ``--scheduler`` (whose workers are started by ``dask worker``), ``--scale-tasks``
        outside 0..:data:`MAX_SCALE_TASKS`, an empty or blank ``--scheduler``, and every
        check of :class:`~benchmarks.sweep.spec.SweepSpec`.
    """
    schemes = scheme_counts(active, range(5, 11))
    if draws is not None:
        draws = count(draws, "--draws", 1)
    if levels is not None:
        levels = [finite(v, "--levels") for v in levels]
    seed = count(seed, "--seed", 0, MAX_SEED, " (int64)")
    spec = finite(spec, "--spec")
    sweep = make_spec(quick, schemes, draws, levels, seed, spec, closed_loop)
    if scheduler is not None:
        if (
            not isinstance(scheduler, str)
            or not scheduler.strip()
            or scheduler != scheduler.strip()
        ):
            raise ProblemError(
                f"--scheduler: expected an address (tcp://host:port), got {scheduler!r}"
            )
        if workers is not None:
            raise ProblemError(
                f"--workers {workers}: sizes the local cluster only; a --scheduler's workers "
                "are the `dask worker` processes started for it"
            )
    if workers is not None:
        count(workers, "--workers", 1, max_workers(), f" ({WORKERS_PER_CORE} per core)")
    per_worker = (
        SCALE_TASKS["quick" if quick else "default"] if scale_tasks is None else scale_tasks
    )
    per_worker = count(
        per_worker,
        "--scale-tasks",
        0,
        MAX_SCALE_TASKS,
        f" (two workers take twice as many of the {SIZES['quick'][0]} sample draws)",
    )
    return sweep, per_worker


def _pending(spec: SweepSpec, finished: set[tuple[Any, ...]]) -> tuple[list[TaskSpec], int]:
    """Tasks with a scheme still missing (only those schemes), and the count skipped."""
    out, skipped = [], 0
    for task in spec.tasks():
        missing = tuple(
            n
            for n in task.schemes
            if tuple(scheme_key(task, n)[c] for c in SCHEME_KEY) not in finished
        )
        if missing:
            out.append(TaskSpec(task.root_seed, task.level, task.draw, missing, task.closed_loop))
        else:
            skipped += 1
    return out, skipped


def _projection(runtime: dict[str, Any]) -> dict[str, Any]:
    """Wall time of a 100 000-draw study on 64 cores, from this run's figures."""
    t_task = runtime.get("task_s_median")
    speedup = runtime.get("speedup_2_vs_1")
    if not t_task or not speedup:
        return {"available": False, "why": "needs a per-task time and the 2-vs-1 speed-up"}
    efficiency = min(1.0, speedup / 2.0)
    compute = PROJECT_DRAWS * t_task / (PROJECT_CORES * efficiency)
    overhead = PROJECT_DRAWS * runtime["noop_pipelined_ms"] * 1e-3
    return {
        "available": True,
        "draws": PROJECT_DRAWS,
        "cores": PROJECT_CORES,
        "task_s": t_task,
        "parallel_efficiency": efficiency,
        "compute_s": compute,
        "scheduler_overhead_s": overhead,
        "wall_s": max(compute, overhead),
    }


def run(
    out: Path,
    *,
    quick: bool = False,
    active: list[int] | None = None,
    verbose: bool = True,
    data_dir: Path | None = None,
    draws: int | None = None,
    levels: Sequence[float] | None = None,
    seed: int = 1,
    spec: float = 0.01,
    closed_loop: bool = False,
    scheduler: str | None = None,
    workers: int | None = None,
    scale_tasks: int | None = None,
) -> dict[str, Any]:
    """Run (or resume) the sweep, then write ``report.md``, ``results.json`` and PNGs.

    Parameters
    ----------
    out
        The report folder (``DIR/sweep``, staged by the command).
    data_dir
        The datasets' folder (default ``out.parent / "sweep-data"``); it survives reruns.
    draws, levels, seed, spec, closed_loop
        The sweep (:class:`~benchmarks.sweep.spec.SweepSpec`); ``draws`` and ``levels``
        default to the ``--quick`` or default size.
    scheduler, workers
        A running scheduler's address, or the local cluster's worker count.
    scale_tasks
        Tasks per worker of the 1-vs-2-worker measurement (default 3 with ``quick``,
        else 8); 0 skips it (``speedup_2_vs_1`` is then null, and says why).

    Raises
    ------
    BackendNotFound
        Without the ``[sweep]`` extra (the command exits 2 with the install command).
    ProblemError
        A bad option (named).
    """
    sweep, per_worker = check_options(
        quick=quick,
        active=active,
        draws=draws,
        levels=levels,
        seed=seed,
        spec=spec,
        closed_loop=closed_loop,
        scheduler=scheduler,
        workers=workers,
        scale_tasks=scale_tasks,
    )
    require_extra()
    from .analysis import recovery, select, statistics
    from .engine import connect, execute, measure_scale
    from .report import report_md
    from .store import ResultStore

    t_start = time.perf_counter()
    store = ResultStore(data_dir if data_dir is not None else Path(out).parent / DATA_DIR)
    todo, skipped = _pending(sweep, store.finished())
    sample = make_spec(True, sweep.schemes, None, (1.0,), seed, spec, closed_loop).tasks()
    with connect(scheduler, workers) as (client, startup_s):
        n_workers = len(client.scheduler_info(n_workers=-1)["workers"])
        scale = measure_scale(client, sample, per_worker)
        stats = execute(client, todo, store, verbose=verbose)
    cols = select(store.results(), sweep)
    failures = store.failures().to_pylist()
    runtime: dict[str, Any] = {
        "tasks": stats.done + stats.failed,
        "done": stats.done,
        "failed": stats.failed,
        "retried": stats.retried,
        "skipped_finished": skipped,
        "rows_written": stats.rows,
        "wall_s": stats.wall_s,
        "total_s": time.perf_counter() - t_start,
        "startup_s": startup_s,
        "workers": n_workers,
        "scheduler": scheduler or "LocalCluster",
        "tasks_per_s": stats.done / stats.wall_s if stats.wall_s > 0 else None,
        "task_s_median": float(np.median(stats.task_s)) if stats.task_s else None,
        **scale,
        "speedup_target": SPEEDUP_TARGET,
    }
    sp = runtime.get("speedup_2_vs_1")
    runtime["speedup_met"] = None if sp is None else bool(sp >= SPEEDUP_TARGET)
    results: dict[str, Any] = {
        "levels": statistics(cols, sweep),
        "recovery": recovery(cols, sweep),
        "runtime": runtime,
        "projection": _projection(runtime),
        "sweep": {
            "draws": sweep.draws,
            "levels": list(sweep.levels),
            "seed": sweep.seed,
            "spec": sweep.spec,
            "closed_loop": sweep.closed_loop,
            "schemes": list(sweep.schemes),
            "rows": int(cols["model"].size),
            "dataset": str(store.results_dir),
        },
        "failures": _failure_summary(failures, sweep, cols),
        "meta": run_meta(seeds={"root": sweep.seed}),
    }
    plots = _plots(cols, results["levels"], sweep, out)
    atomic_write_text(out / "report.md", report_md(results, plots))
    atomic_write_json(out / "results.json", results)
    return results


def _failure_summary(
    failures: list[dict[str, Any]], sweep: SweepSpec, cols: dict[str, Any]
) -> dict[str, Any]:
    """This sweep's failed attempts, and the draws that never produced rows."""
    mine = [
        f
        for f in failures
        if f["root_seed"] == sweep.seed
        and f["closed_loop"] == sweep.closed_loop
        and f["level"] in sweep.levels
        and f["draw"] < sweep.draws
    ]
    have = set(zip(cols["level"].tolist(), cols["draw"].tolist(), strict=True))
    unresolved = sorted({(f["level"], f["draw"]) for f in mine} - have)
    return {
        "attempts_failed": len(mine),
        "draws_without_rows": len(unresolved),
        "examples": [
            {"level": f["level"], "draw": f["draw"], "attempt": f["attempt"], "error": f["error"]}
            for f in mine[:5]
        ],
    }


def _plots(cols: dict[str, Any], stats: dict[str, Any], sweep: SweepSpec, out: Path) -> list[str]:
    from .plots import cdf_plot, percentile_plot

    if not cols["model"].size:
        return []
    return [cdf_plot(cols, sweep, out), percentile_plot(stats, sweep, out)]


def _fmt(v: Any, scale: float = 1.0) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v * scale:.3g}"


def summary(results: dict[str, Any]) -> str:
    """A plain-text table for the terminal: P95 Fx RMS [mN] and yield at each level."""
    lines = [
        f"{'level':>6} {'coils':>5} "
        + " ".join(f"{m:>22}" for m in ("nominal", "section_v", "fitted"))
    ]
    for lv, schemes in results["levels"].items():
        for n, models in schemes.items():
            cells = [
                f"{_fmt(e['fx_rms_p95_N'], 1e3):>10} mN {_fmt(e['yield'], 100):>6} %"
                for e in models.values()
            ]
            lines.append(f"{lv:>6} {n:>5} " + " ".join(f"{c:>22}" for c in cells))
    rt = results["runtime"]
    lines.append(
        f"tasks {rt['tasks']} (skipped {rt['skipped_finished']}, failed {rt['failed']}) in "
        f"{rt['wall_s']:.1f} s on {rt['workers']} workers; speed-up 2 vs 1: "
        f"{_fmt(rt.get('speedup_2_vs_1'))}"
    )
    return "\n".join(lines)
