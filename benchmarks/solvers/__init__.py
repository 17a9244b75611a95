"""``coilbench solvers``: every available backend on the same allocation scenarios.

:mod:`~benchmarks.solvers.run` holds the subcommand (:func:`run` and :func:`summary`,
re-exported here for :mod:`benchmarks.cli`); :mod:`~benchmarks.solvers.scenarios` the
named maglev scenarios and their references (the :mod:`~benchmarks.solvers.samples` types;
the aircraft cases of :mod:`~benchmarks.solvers.aircraft`), :mod:`~benchmarks.solvers.metrics`
the per-backend runs and the raw-solver comparison, :mod:`~benchmarks.solvers.performance`
the real-time cost against plain numpy and the peers, :mod:`~benchmarks.solvers.plots` and
:mod:`~benchmarks.solvers.report_sections` the plots and the report's sections.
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
