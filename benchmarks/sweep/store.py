"""The sweep's Parquet datasets: rows as tasks finish, failures, resume keys.

``DIR/sweep-data/results.parquet/`` holds one file per flush (``part-<run>-<n>.parquet``),
each written to a temporary name in the same folder and renamed, so a file is either
whole or absent: a run that dies loses only the rows it had not flushed yet, and those
tasks are simply pending again. ``failures.parquet/`` beside it records every failed
attempt. Both grow across runs; :meth:`ResultStore.finished` is what a rerun skips.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
import uuid
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from .spec import DRAW_COLUMNS, KEY_COLUMNS, METRIC_COLUMNS, MODELS, SCHEME_KEY, TIMING_COLUMNS

__all__ = ["FAILURE_COLUMNS", "ROW_COLUMNS", "ResultStore"]

#: [s] a temporary file older than this is a killed run's and is removed (a live run
#: renames its file within a second).
STALE_TMP_S = 600.0
ROW_COLUMNS: dict[str, str] = {**KEY_COLUMNS, **DRAW_COLUMNS, **METRIC_COLUMNS, **TIMING_COLUMNS}
#: One row per failed attempt of a task.
FAILURE_COLUMNS: dict[str, str] = {
    "sweep_version": "int64",
    "root_seed": "int64",
    "level": "float64",
    "draw": "int64",
    "closed_loop": "bool",
    "schemes": "string",
    "attempt": "int64",
    "error": "string",
    "traceback": "string",
    "run_id": "string",
}


def _schema(columns: dict[str, str]) -> pa.Schema:
    types = {
        "int64": pa.int64(),
        "float64": pa.float64(),
        "string": pa.string(),
        "bool": pa.bool_(),
    }
    return pa.schema([(name, types[kind]) for name, kind in columns.items()])


ROW_SCHEMA = _schema(ROW_COLUMNS)
FAILURE_SCHEMA = _schema(FAILURE_COLUMNS)


class ResultStore:
    """The results and failures datasets under ``root`` (``DIR/sweep-data``).

    Parameters
    ----------
    root
        Folder of the datasets; created if missing.
    run_id
        Names this run's files (default: a fresh random id).
    """

    def __init__(self, root: Path, run_id: str | None = None) -> None:
        self.root = Path(root)
        self.results_dir = self.root / "results.parquet"
        self.failures_dir = self.root / "failures.parquet"
        self.run_id = run_id if run_id is not None else uuid.uuid4().hex[:12]
        self._parts = 0
        stale = time.time() - STALE_TMP_S
        for d in (self.results_dir, self.failures_dir):
            d.mkdir(parents=True, exist_ok=True)
            for tmp in d.glob(".tmp-*"):  # left by a run killed mid-write
                with contextlib.suppress(OSError):
                    if tmp.stat().st_mtime < stale:
                        tmp.unlink()

    # ---- writing -------------------------------------------------------------------------
    def _write(self, folder: Path, rows: Sequence[dict[str, Any]], schema: pa.Schema) -> Path:
        """Write ``rows`` as one new Parquet file in ``folder``, atomically."""
        table = pa.Table.from_pylist(list(rows), schema=schema)
        self._parts += 1
        final = folder / f"part-{self.run_id}-{self._parts:05d}.parquet"
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".parquet", dir=folder)
        os.close(fd)
        try:
            pq.write_table(table, tmp)
            os.replace(tmp, final)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return final

    def append(self, rows: Sequence[dict[str, Any]]) -> Path | None:
        """Add result rows (one file); nothing for no rows."""
        return self._write(self.results_dir, rows, ROW_SCHEMA) if rows else None

    def append_failures(self, rows: Sequence[dict[str, Any]]) -> Path | None:
        """Add failure rows (one file); nothing for no rows."""
        return self._write(self.failures_dir, rows, FAILURE_SCHEMA) if rows else None

    # ---- reading -------------------------------------------------------------------------
    @staticmethod
    def _read(folder: Path, schema: pa.Schema, columns: Iterable[str] | None) -> pa.Table:
        files = sorted(str(p) for p in folder.glob("part-*.parquet"))
        cols = list(columns) if columns is not None else None
        if not files:
            return schema.empty_table() if cols is None else schema.empty_table().select(cols)
        return ds.dataset(files, schema=schema, format="parquet").to_table(columns=cols)

    def results(self, columns: Iterable[str] | None = None) -> pa.Table:
        """Every result row written so far (all runs)."""
        return self._read(self.results_dir, ROW_SCHEMA, columns)

    def failures(self) -> pa.Table:
        """Every failed attempt recorded so far (all runs)."""
        return self._read(self.failures_dir, FAILURE_SCHEMA, None)

    def finished(self) -> set[tuple[Any, ...]]:
        """Keys (:data:`~benchmarks.sweep.spec.SCHEME_KEY` tuples) with rows of every
        model."""
        names = list(SCHEME_KEY)
        table = self.results([*names, "model"])
        counts: dict[tuple[Any, ...], set[str]] = {}
        cols = [table.column(c).to_pylist() for c in names]
        for key, model in zip(
            zip(*cols, strict=True), table.column("model").to_pylist(), strict=True
        ):
            counts.setdefault(key, set()).add(model)
        return {k for k, v in counts.items() if v >= set(MODELS)}
