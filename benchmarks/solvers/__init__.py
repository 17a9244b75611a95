"""``coilbench solvers``: every available backend on the same allocation scenarios.

:mod:`~benchmarks.solvers.run` holds the subcommand (:func:`run` and :func:`summary`,
re-exported here for :mod:`benchmarks.cli`); :mod:`~benchmarks.solvers.scenarios` the
named scenarios and their references, :mod:`~benchmarks.solvers.metrics` the per-backend
runs and the raw-solver comparison, and :mod:`~benchmarks.solvers.performance` the
real-time cost against plain numpy and the peers.
"""

from __future__ import annotations

from .run import run, summary

__all__ = ["run", "summary"]
