"""Running sweep tasks on dask.distributed: the cluster, the task loop, the scale figures.

Imported only once the ``[sweep]`` extra is known to be installed
(:func:`benchmarks.sweep.run.require_extra`).

* :func:`connect`: a ``LocalCluster`` (one single-threaded worker process per core, BLAS
  at one thread) started and stopped around the run, or a client of a running scheduler
  (``dask scheduler`` and ``dask worker`` processes, here or elsewhere).
* :func:`execute`: keeps a bounded window of tasks in flight, writes rows as tasks
  finish (every :data:`FLUSH_S` seconds or :data:`FLUSH_TASKS` tasks, whichever is first),
  and retries a task that raised once, recording every failed attempt. A worker that dies
  is dask's to handle: the scheduler re-runs its tasks elsewhere. With
  :data:`HOLD_ENV` set to ``N``, it flushes after every task and, once ``N`` tasks' rows
  are on disk, waits until the process is killed: a kill at a known point, so that the
  resume test does not depend on the machine's speed.
* :func:`measure_scale`: tasks/s on one and on two workers of the same cluster, with
  start-up excluded, and the round trip of a no-op task.
"""

from __future__ import annotations

import logging
import os
import socket
import struct
import sys
import time
import traceback
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import dask
import numpy as np
from distributed import Client, Future, LocalCluster, as_completed, wait
from tqdm import tqdm

from allocator.errors import ProblemError

from .spec import SWEEP_VERSION, TaskSpec
from .store import ResultStore
from .task import noop, run_task, warm_up

__all__ = ["FLUSH_S", "FLUSH_TASKS", "HOLD_ENV", "ExecStats", "connect", "execute", "measure_scale"]

#: [s] how long to wait for a scheduler to answer, and for its first worker.
CONNECT_S = 10
#: [B] the most a dask handshake may announce (a scheduler of dask 2026.11 sends 58 B).
HANDSHAKE_BYTES = 64 * 2**10
#: Flush finished rows at least this often [s] ...
FLUSH_S = 2.0
#: ... or after this many finished tasks.
FLUSH_TASKS = 25
#: No-op tasks timed one at a time (median) and all at once (mean per task).
NOOP_ROUND_TRIPS, NOOP_PIPELINED = 30, 200
#: Environment variable: flush after every task and hold (sleep until killed) once this
#: many tasks are flushed. A test hook for a deterministic mid-run kill (tests/benchmarks/test_sweep.py).
HOLD_ENV = "COILBENCH_SWEEP_HOLD_AFTER"
#: Attempts per task: the first and one retry.
ATTEMPTS = 2
#: Environment of local workers: one BLAS/OpenMP thread each (one worker per core).
WORKER_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}
#: [B] glibc's trim threshold in local workers. dask sets 64 KiB before it spawns a
#: worker (``distributed.nanny.pre-spawn-environ``) so that memory goes back to the OS;
#: setting any threshold also fixes glibc's mmap threshold at 128 KiB, and the tasks,
#: which allocate numpy temporaries of 0.1-10 MB, then ran 30 % slower (measured here:
#: 1.29 against 0.99 s per task). 128 MiB keeps the adaptive behaviour's speed; a worker
#: process held 145-190 MB here in all. Workers started with ``dask worker`` take it from the
#: environment (``MALLOC_TRIM_THRESHOLD_=134217728 dask worker ...``; docs/sweep.md).
TRIM_THRESHOLD = 128 * 2**20


@contextmanager
def connect(scheduler: str | None, workers: int | None) -> Iterator[tuple[Client, float]]:
    """A client and the seconds it took to get one with workers ready.

    Parameters
    ----------
    scheduler
        Address of a running scheduler (``tcp://host:8786``); None starts a local cluster.
    workers
        Local worker processes (default: one per core); ignored with ``scheduler`` (the
        command refuses both together).

    Raises
    ------
    ProblemError
        One line naming ``--scheduler``: it cannot be reached ("cannot connect"), it is
        not a dask scheduler (a peer that sends something else, or accepts and stays
        silent for :data:`CONNECT_S`), or no worker joins it within :data:`CONNECT_S`.
    """
    t0 = time.perf_counter()
    if scheduler is not None:
        client = _remote_client(scheduler)
        with client:
            try:
                client.wait_for_workers(1, timeout=CONNECT_S)
            except TimeoutError as exc:
                raise ProblemError(
                    f"--scheduler {scheduler}: no worker joined within {CONNECT_S} s"
                ) from exc
            yield client, time.perf_counter() - t0
        return
    n = workers if workers is not None else (os.cpu_count() or 1)
    config = {
        "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": TRIM_THRESHOLD,
        # the statistical profiler samples the task's stack every 10 ms: off (2-9 % here)
        "distributed.worker.profile.enabled": False,
    }
    with (
        dask.config.set(config),
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
            env=WORKER_ENV,
        ) as cluster,
        Client(cluster) as client,
    ):
        client.wait_for_workers(n, timeout=120)
        yield client, time.perf_counter() - t0


def _handshake_probe(scheduler: str) -> None:
    """Refuse a TCP peer that does not send a dask handshake within :data:`CONNECT_S`.

    A dask server writes its handshake (an 8-byte length, then that many bytes of
    frames, a msgpack dict) as soon as it accepts a connection. dask's client waits for
    it with no time limit, so a peer that never answers would hang
    :class:`distributed.Client` for ever, and one that sends other bytes makes it fail
    in ways that log tracebacks and leave a client whose clean-up blocks for 20 s. So
    the handshake is read and decoded here first, with dask's own decoder, under a
    deadline. Anything else (not a TCP address, refused, closed before a byte) is left
    to dask, whose errors :func:`_remote_client` words.
    """
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.protocol import loads
    from distributed.protocol.utils import unpack_frames

    try:
        scheme, loc = parse_address(scheduler, strict=False)
        host, port = parse_host_port(loc)
    except ValueError:
        return
    if scheme != "tcp":  # tls: the client speaks first; ucx, inproc: not a socket
        return
    deadline = time.monotonic() + CONNECT_S
    try:
        sock = socket.create_connection((host, port), timeout=CONNECT_S)
    except OSError:
        return
    not_dask = f"--scheduler {scheduler}: not a dask scheduler"
    with sock:
        try:
            head = _recv(sock, 8, deadline)
        except TimeoutError as exc:
            raise ProblemError(
                f"{not_dask} (it accepted the connection but sent no dask handshake within "
                f"{CONNECT_S} s)"
            ) from exc
        except OSError:  # closed or reset before a byte: dask's own connect says so
            return
        (size,) = struct.unpack("Q", head)
        if not 0 < size <= HANDSHAKE_BYTES:
            raise ProblemError(
                f"{not_dask} (its first message announces {size} bytes; a dask handshake "
                f"is under {HANDSHAKE_BYTES})"
            )
        quiet = logging.getLogger("distributed")
        level = quiet.level
        quiet.setLevel(logging.CRITICAL + 1)  # dask logs a failed decode as CRITICAL
        try:
            frames, missing = unpack_frames(_recv(sock, size, deadline), partial=True)
            if size + sum(missing) > HANDSHAKE_BYTES:
                raise ValueError(f"frames of {size + sum(missing)} bytes")
            frames += [memoryview(_recv(sock, n, deadline)) for n in missing]
            info = loads(frames, deserialize=False)
            if not isinstance(info, dict) or "pickle-protocol" not in info:
                raise ValueError(f"a {type(info).__name__} without dask's handshake fields")
        except (TimeoutError, OSError) as exc:
            raise ProblemError(f"{not_dask} (its handshake stopped short: {_brief(exc)})") from exc
        except Exception as exc:  # whatever dask's decoder makes of foreign bytes
            raise ProblemError(
                f"{not_dask} (its first message is not a dask handshake: {_brief(exc)})"
            ) from exc
        finally:
            quiet.setLevel(level)


def _recv(sock: socket.socket, n: int, deadline: float) -> bytes:
    """Exactly ``n`` bytes from ``sock`` before ``deadline``; TimeoutError or OSError."""
    data = b""
    while len(data) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        sock.settimeout(left)
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise ConnectionResetError("closed")
        data += chunk
    return data


def _remote_client(scheduler: str) -> Client:
    """A client of the scheduler at ``scheduler``, or a one-line ProblemError.

    Refused, unreachable or timed out is "cannot connect"; an address dask cannot parse,
    or a peer that answers but does not speak dask's protocol (a web server, ssh: dask
    then reads garbage as frame lengths and fails with ``MemoryError``, ``struct.error``
    or ``ValueError``), is "not a dask scheduler". dask's own log lines about the failed
    handshake are held back; the cause is kept on the ProblemError.
    """
    _handshake_probe(scheduler)
    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL + 1)
    try:
        return Client(scheduler, timeout=f"{CONNECT_S}s")
    except OSError as exc:  # refused, unreachable, timed out (TimeoutError is an OSError)
        raise ProblemError(f"--scheduler {scheduler}: cannot connect ({_brief(exc)})") from exc
    except Exception as exc:  # whatever a foreign peer's bytes (or the address) make dask raise
        raise ProblemError(
            f"--scheduler {scheduler}: not a dask scheduler ({_brief(exc)})"
        ) from exc
    finally:
        quiet.setLevel(level)


def _brief(exc: BaseException) -> str:
    """``Type: message`` of ``exc`` on one line, at most 200 characters of message."""
    if isinstance(exc, MemoryError):  # its message is the absurd size dask tried to allocate
        return "MemoryError: the reply is not dask's protocol"
    kind = type(exc)
    name = (
        kind.__qualname__
        if kind.__module__ == "builtins"
        else f"{kind.__module__}.{kind.__qualname__}"
    )
    text = " ".join(str(exc).split())
    if len(text) > 200:
        text = text[:197] + "..."
    return f"{name}: {text}" if text else name


def _workers(client: Client) -> list[str]:
    return sorted(client.scheduler_info(n_workers=-1)["workers"])


def _future_key(run_id: str, task: TaskSpec, attempt: int) -> str:
    return f"sweep-{run_id}-{task.level:g}-{task.draw}-{int(task.closed_loop)}-a{attempt}"


@dataclass
class ExecStats:
    """What :func:`execute` did."""

    done: int = 0
    failed: int = 0
    retried: int = 0
    rows: int = 0
    wall_s: float = 0.0
    task_s: list[float] = field(default_factory=list)


def _failure_row(task: TaskSpec, attempt: int, fut: Future, run_id: str) -> dict[str, Any]:
    exc = fut.exception()
    tb = fut.traceback()
    return {
        "sweep_version": SWEEP_VERSION,
        "root_seed": task.root_seed,
        "level": task.level,
        "draw": task.draw,
        "closed_loop": task.closed_loop,
        "schemes": ",".join(map(str, task.schemes)),
        "attempt": attempt,
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": "".join(traceback.format_tb(tb)) if tb is not None else "",
        "run_id": run_id,
    }


def _hold_after() -> int | None:
    """The :data:`HOLD_ENV` count, or None when it is not set."""
    raw = os.environ.get(HOLD_ENV)
    if raw is None or raw == "":
        return None
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise ProblemError(f"{HOLD_ENV} must be a positive integer, got {raw!r}")
    return n


def execute(
    client: Client,
    tasks: Sequence[TaskSpec],
    store: ResultStore,
    *,
    verbose: bool = True,
    window: int | None = None,
) -> ExecStats:
    """Run ``tasks`` on ``client``'s cluster, writing rows to ``store`` as they finish.

    Parameters
    ----------
    window
        Tasks in flight at once (default: 4 per worker thread, at least 8).

    Returns
    -------
    ExecStats
        Counts, the main phase's wall time and every task's own time.
    """
    stats = ExecStats()
    if not tasks:
        return stats
    threads = sum(client.nthreads().values()) or 1
    limit = window if window is not None else max(8, 4 * threads)
    queue = list(reversed(tasks))
    owner: dict[Any, tuple[TaskSpec, int]] = {}
    rows: list[dict[str, Any]] = []
    fails: list[dict[str, Any]] = []
    bar = tqdm(total=len(tasks), desc="sweep", unit="draw", file=sys.stderr, disable=not verbose)
    t0 = last = time.perf_counter()
    pending_tasks = 0
    hold = _hold_after()
    flush_tasks = 1 if hold is not None else FLUSH_TASKS

    def flush() -> None:
        nonlocal rows, fails, pending_tasks
        store.append(rows)
        store.append_failures(fails)
        stats.rows += len(rows)
        rows, fails, pending_tasks = [], [], 0

    def submit(task: TaskSpec, attempt: int) -> Future:
        key = _future_key(store.run_id, task, attempt)
        fut = client.submit(run_task, task, key=key, pure=False)
        owner[fut.key] = (task, attempt)
        return fut

    ac = as_completed([submit(queue.pop(), 1) for _ in range(min(limit, len(queue)))])
    for fut in ac:
        task, attempt = owner.pop(fut.key)
        if fut.status == "finished":
            res = fut.result()
            for row in res["rows"]:
                row.update(task_s=res["task_s"], worker=res["worker"], run_id=store.run_id)
            rows.extend(res["rows"])
            stats.task_s.append(res["task_s"])
            stats.done += 1
            pending_tasks += 1
            bar.update(1)
        else:
            fails.append(_failure_row(task, attempt, fut, store.run_id))
            if attempt < ATTEMPTS:
                stats.retried += 1
                ac.add(submit(task, attempt + 1))
            else:
                stats.failed += 1
                bar.update(1)
        fut.release()
        now = time.perf_counter()
        if pending_tasks >= flush_tasks or now - last >= FLUSH_S or ac.is_empty():
            flush()
            last = now
            if hold is not None and stats.done >= hold:
                while True:  # the test hook: wait here to be killed
                    time.sleep(3600)
        while queue and ac.count() < limit:
            ac.add(submit(queue.pop(), 1))
    flush()
    stats.wall_s = time.perf_counter() - t0
    bar.close()
    return stats


def _timed_batch(
    client: Client, tasks: Sequence[TaskSpec], workers: list[str], tag: str
) -> tuple[float, list[float]]:
    """Seconds to run ``tasks`` dealt in turn to ``workers`` (each pinned), and each
    task's own time; results discarded."""
    t0 = time.perf_counter()
    futs = [
        client.submit(
            run_task,
            t,
            key=f"scale-{tag}-{i}-{time.time_ns()}",
            workers=[workers[i % len(workers)]],
            allow_other_workers=False,
            pure=False,
        )
        for i, t in enumerate(tasks)
    ]
    wait(futs)
    elapsed = time.perf_counter() - t0
    bad = [f for f in futs if f.status != "finished"]
    if bad:
        raise RuntimeError(f"scale task failed: {bad[0].exception()!r}")
    return elapsed, [float(f.result()["task_s"]) for f in futs]


def measure_scale(client: Client, sample: Sequence[TaskSpec], per_worker: int) -> dict[str, Any]:
    """Tasks/s on 1 and 2 workers, and a no-op's round trip, on a warmed-up cluster.

    ``per_worker`` tasks run pinned to the first worker, then ``2 × per_worker`` dealt in
    turn to the first two (pinned, so neither idles while the other has a queue); both
    from ``sample`` (the quick size's tasks). ``compute_speedup_2_vs_1`` is the same
    ratio from the tasks' own median times: below 2 when two tasks slow each other down
    (shared cache, memory bandwidth, a busy hypervisor), whatever the engine does. Every worker first runs
    :func:`~benchmarks.sweep.task.warm_up` (imports, coil table), which is not timed.
    """
    names = _workers(client)
    env = client.run(warm_up)
    out: dict[str, Any] = {
        "workers_available": len(names),
        "per_worker_tasks": per_worker,
        "worker_env": {k: v for k, v in env[names[0]].items() if k != "worker"},
    }
    seq = []
    for i in range(NOOP_ROUND_TRIPS):
        t0 = time.perf_counter()
        client.submit(noop, i, key=f"noop-{i}-{time.time_ns()}", pure=False).result()
        seq.append(time.perf_counter() - t0)
    seq.sort()
    out["noop_roundtrip_ms"] = 1e3 * seq[len(seq) // 2]
    t0 = time.perf_counter()
    n = NOOP_PIPELINED
    futs = client.map(noop, range(n), key=[f"noopb-{i}-{time.time_ns()}" for i in range(n)])
    wait(futs)
    out["noop_pipelined_ms"] = 1e3 * (time.perf_counter() - t0) / n
    if per_worker == 0:
        out["speedup_2_vs_1"] = None
        out["why_no_speedup"] = "the scale measurement was skipped (scale_tasks=0)"
        return out
    try:
        t1, own1 = _timed_batch(client, sample[:per_worker], names[:1], "1")
        out["tasks_per_s_1"] = per_worker / t1
        out["task_s_1"] = float(np.median(own1))
        if len(names) >= 2:
            t2, own2 = _timed_batch(client, sample[: 2 * per_worker], names[:2], "2")
            out["tasks_per_s_2"] = 2 * per_worker / t2
            out["task_s_2"] = float(np.median(own2))
            out["speedup_2_vs_1"] = out["tasks_per_s_2"] / out["tasks_per_s_1"]
            # how much of a shortfall is the task itself running slower beside another
            out["compute_speedup_2_vs_1"] = 2.0 * out["task_s_1"] / out["task_s_2"]
        else:
            out["speedup_2_vs_1"] = None
            out["why_no_speedup"] = "the cluster has one worker"
    except RuntimeError as exc:
        out["speedup_2_vs_1"] = None
        out["why_no_speedup"] = str(exc)
    return out
