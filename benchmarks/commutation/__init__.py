"""``coilbench commutation``: the commutation experiment of seed 000 on the maglev actuator.

:mod:`~benchmarks.commutation.run` holds the subcommand (the sweep over the number of
active coils, :func:`run` and :func:`summary`, re-exported here for
:mod:`benchmarks.cli`); :mod:`~benchmarks.commutation.true` the experiments on the true
plant, :mod:`~benchmarks.commutation.plots` and :mod:`~benchmarks.commutation.report` their
plots and report sections.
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
