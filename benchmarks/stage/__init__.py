"""``coilbench stage``: the experiments of seed 001 on the simulated dual-coil stage.

:mod:`~benchmarks.stage.run` holds the subcommand (:func:`run` and :func:`summary`,
re-exported here for :mod:`benchmarks.cli`); :mod:`~benchmarks.stage.experiments` the
references, runs and identification, :mod:`~benchmarks.stage.plots` the plots,
:mod:`~benchmarks.stage.report` the report's sections and
:mod:`~benchmarks.stage.report_tables` its tables.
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
