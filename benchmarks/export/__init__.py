"""``coilbench export``: commutation tables in the formats controller tools read.

:mod:`~benchmarks.export.run` holds the subcommand (:func:`run` and :func:`summary`,
re-exported here for :mod:`benchmarks.cli`).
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
