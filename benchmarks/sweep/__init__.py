"""``coilbench sweep``: Monte-Carlo tolerance sweeps on dask.distributed.

Modules, in the order of the data: :mod:`~benchmarks.sweep.spec` (the sweep and its rows),
:mod:`~benchmarks.sweep.task` (one draw, run on a worker), :mod:`~benchmarks.sweep.engine`
(the cluster and the task loop), :mod:`~benchmarks.sweep.store` (the Parquet datasets),
:mod:`~benchmarks.sweep.analysis`, :mod:`~benchmarks.sweep.report` and
:mod:`~benchmarks.sweep.plots`. Importing this package needs neither dask nor pyarrow:
:func:`run` checks for the ``[sweep]`` extra first.
"""

from __future__ import annotations

from .run import (
    HELP,
    NAME,
    ORDER,
    OUTPUTS,
    PLAIN_QUICK,
    TAKES_ACTIVE,
    add_arguments,
    check_options,
    options,
    run,
    summary,
)

__all__ = [
    "HELP",
    "NAME",
    "ORDER",
    "OUTPUTS",
    "PLAIN_QUICK",
    "TAKES_ACTIVE",
    "add_arguments",
    "check_options",
    "options",
    "run",
    "summary",
]
