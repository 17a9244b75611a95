"""The documentation states what the code does."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from plants._params import markdown_table
from plants.maglev.params import MaglevParameters
from tests import REPO_ROOT

DOCS = REPO_ROOT / "docs"
README = DOCS.parent / "README.md"
#: Entry points the commutation engine (allocator.Plan) replaced, with no shims.
REMOVED = (
    ".commutator(",
    "constrained_commutator",
    "commutate_path",
    "MaglevCommutator",
    "ConstrainedCommutator",
    "initial_currents",
    "solver=",
    "allocator._validate",
    "maglev_fast",
    "maglev_realtime",
)


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


def test_parameter_table_in_sync() -> None:
    text = (DOCS / "parameters.md").read_text()
    for row in markdown_table(MaglevParameters().table()).splitlines()[2:]:
        assert row in text, f"docs/parameters.md is stale: missing {row!r}"


def test_docs_exist() -> None:
    for name in ("theory.md", "usage.md", "developing.md", "parameters.md"):
        assert (DOCS / name).stat().st_size > 1000, name


@pytest.mark.parametrize("name", ["README.md", "usage.md", "constrained.md", "true_plant.md"])
def test_examples_use_the_plan_api(name: str) -> None:
    path = README if name == "README.md" else DOCS / name
    blocks = _python_blocks(path)
    assert blocks, f"{name} has no python example"
    for code in blocks:
        for old in REMOVED:
            assert old not in code, f"{name}: an example still uses {old!r}"


def test_true_plant_example_runs() -> None:
    """The calibration example of docs/true_plant.md runs, and its commands are the
    corrected currents."""
    import numpy as np

    (code,) = _python_blocks(DOCS / "true_plant.md")
    env: dict[str, object] = {}
    exec(compile(code, "docs/true_plant.md", "exec"), env)
    path, cal = env["path"], env["cal"]
    np.testing.assert_array_equal(env["commands"], path.currents - cal.offset_correction)  # type: ignore[attr-defined]
    assert path.all_ok  # type: ignore[attr-defined]


def test_measured_models_example_runs(tmp_path, monkeypatch) -> None:
    """The measured-Γ example of docs/usage.md runs as written (its map file in tmp_path)."""
    (code,) = [
        b for b in _python_blocks(DOCS / "usage.md") if "fit_profile" in b and "load_csv" not in b
    ]
    monkeypatch.chdir(tmp_path)
    scope: dict[str, object] = {}
    exec(compile(code, "usage.md", "exec"), scope)
    assert (tmp_path / "fitted_map.npz").exists()
    assert scope["fit"].readings <= 30_000  # type: ignore[attr-defined]


def test_readings_csv_example_runs(tmp_path, monkeypatch) -> None:
    """The CSV walk-through of docs/usage.md runs as written, its file is the one
    ``coilbench commutation`` builds its fitted model from, and every table is written."""
    import numpy as np

    from plants.maglev.calibrated import CalibratedModels
    from plants.maglev.calibration import LabSettings

    (code,) = [b for b in _python_blocks(DOCS / "usage.md") if "load_csv" in b]
    monkeypatch.chdir(tmp_path)
    scope: dict[str, object] = {}
    exec(compile(code, "usage.md", "exec"), scope)
    for name in ("fitted.npz", "fitted_5.npz", "fitted_5.csv", "fitted_5.mat", "fitted_5.h"):
        assert (tmp_path / name).stat().st_size > 0, name
    com = CalibratedModels.build(
        scope["act"],  # type: ignore[arg-type]
        scope["lab_plant"],  # type: ignore[arg-type]
        calibration_seed=2,
        fit_seed=3,
        oracle=False,
        lab=LabSettings(),
    )
    m = scope["m"]
    np.testing.assert_array_equal(m.wrench, com.measurements.wrench)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(scope["model"].values, com.fit.model.values)  # type: ignore[attr-defined]
