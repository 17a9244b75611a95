"""``coilbench export``: commutation tables in the formats controller tools read.

:mod:`~benchmarks.export.run` holds the subcommand (:func:`run` and :func:`summary`,
re-exported here for :mod:`benchmarks.cli`).
"""

from __future__ import annotations

from .run import TAKES_ACTIVE, check_options, run, summary

__all__ = ["TAKES_ACTIVE", "check_options", "run", "summary"]
