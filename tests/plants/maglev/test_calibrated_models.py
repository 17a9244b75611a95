"""The calibration pipeline in plants (issue 26 item 5): one class, two names, one stroke."""

from __future__ import annotations

import ast
from pathlib import Path

import plants.maglev.calibrated as calibrated
from benchmarks.commutation import models
from benchmarks.constants import N_ACTIVE


def test_benchmarks_name_is_the_plants_class() -> None:
    assert models.Commutations is calibrated.CalibratedModels
    for name in ("LAB_PROTOCOL", "MODELS", "MODEL_LABELS", "operating_amplifier", "oracle_map"):
        assert getattr(models, name) is getattr(calibrated, name)


def test_sweeps_cover_the_benchmarks_scheme() -> None:
    # the benchmarks' calibration scheme and the pipeline's default must be one number
    assert calibrated.SWEEP_COILS == N_ACTIVE


def test_calibrated_imports_nothing_from_benchmarks() -> None:
    tree = ast.parse(Path(calibrated.__file__).read_text(encoding="utf-8"))
    names = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)] + [
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    ]
    assert not [m for m in names if m.startswith("benchmarks")]
