"""``coilbench planar``: the 6-DOF planar actuator on its true plant.

:mod:`~benchmarks.planar.run` holds the subcommand (:func:`run`, :func:`summary`,
:func:`check_options`, re-exported here for :mod:`benchmarks.cli`);
:mod:`~benchmarks.planar.experiments` the pose classes, ripple sweeps and moves,
:mod:`~benchmarks.planar.plots` the pictures.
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
