"""docs/developing.md's recipes, run as the page writes them (tests/recipes_md.py).

The ring toy of the page: a model of 8 coils on a ring and a window of 4 with every
optional member, checked against independent truth (eq. 16 written out here, a plain
``allocator.allocate`` over all coils, the vectorised forms against the one-pose ones, the
compiled C against numpy), its export read back, its ``coilbench`` subcommand run through
the real command, and all of it type-checked by mypy against the protocols.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

import allocator
from allocator import AllocationProblem, Limits, Plan
from plants.maglev import compiled
from tests.recipes_md import ROOT, blocks, installed

W = np.array([0.02, 1.0])  # 0.02 N·m, 1 N
needs_cc = pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler")


@pytest.fixture(scope="module")
def recipes(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    root = tmp_path_factory.mktemp("recipes")
    with installed(root) as (src, bench):
        import importlib

        mods = {
            name: importlib.import_module(name)
            for name in ("ringdemo.model", "ringdemo.schedule", "ringdemo.export")
        }
        yield {"root": root, "src": src, "bench": bench, **mods}


def _model(r: dict[str, Any]) -> Any:
    return r["ringdemo.model"].RingModel()


def _window(r: dict[str, Any]) -> Any:
    return r["ringdemo.schedule"].RingWindow()


def _eq16(model: Any, sched: Any, w: np.ndarray, phi: float) -> np.ndarray:
    """i = D Γᵀ (Γ D Γᵀ)⁻¹ w on the active coils, written out here; 0 on the others."""
    coils, d = sched.active(np.array([[phi]]))
    th = model.theta[coils[0]]
    gam = np.array([model.k_t * np.sin(phi - th), model.k_r * np.cos(phi - th)])
    dm = np.diag(d[0])
    out = np.zeros(8)
    out[coils[0]] = dm @ gam.T @ np.linalg.solve(gam @ dm @ gam.T, w)
    return out


def test_the_page_has_every_recipe() -> None:
    assert set(blocks()) == {
        "ringdemo/__init__.py",
        "ringdemo/model.py",
        "ringdemo/schedule.py",
        "ringdemo/export.py",
        "slsqp_backend/__init__.py",
        "benchmarks/ring/__init__.py",
    }


def test_the_recipes_type_check_against_the_protocols(recipes: dict[str, Any]) -> None:
    pytest.importorskip("mypy")
    root: Path = recipes["root"]
    env = {**os.environ, "MYPYPATH": os.pathsep.join([str(recipes["src"]), str(ROOT)])}
    args = [sys.executable, "-m", "mypy", "--cache-dir", str(root / "mypy-cache")]
    args += ["--python-version", "3.11", "--no-implicit-optional", "--warn-unused-ignores"]
    args += ["--disallow-untyped-defs", "--check-untyped-defs", "--ignore-missing-imports"]
    args += ["--config-file", os.devnull]  # the flags above, not a config found on the way
    args += [str(recipes["src"] / "ringdemo"), str(recipes["src"] / "slsqp_backend")]
    args += [str(recipes["bench"] / "ring" / "__init__.py")]
    res = subprocess.run(args, cwd=root, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr


def test_the_model_and_schedule_meet_the_protocols(recipes: dict[str, Any]) -> None:
    model, sched = _model(recipes), _window(recipes)
    for proto in (allocator.EffectivenessModel, allocator.ScalarModel, allocator.EmittableModel):
        assert isinstance(model, proto), proto
    assert isinstance(model, allocator.KernelModel)
    for proto in (
        allocator.CoilSchedule,
        allocator.ScalarSchedule,
        allocator.DescribesMiss,
        allocator.EmittableSchedule,
    ):
        assert isinstance(sched, proto), proto


def test_the_one_pose_forms_are_the_vectorised_formulas(recipes: dict[str, Any]) -> None:
    model, sched = _model(recipes), _window(recipes)
    phis = np.linspace(-math.pi, math.pi, 997)
    coils, d = sched.active(phis[:, None])
    gam = model.effectiveness(phis[:, None], coils)
    for j, phi in enumerate(phis.tolist()):
        assert sched.contains_at((phi,))
        c1, d1 = sched.active_at((phi,))
        assert list(c1) == coils[j].tolist()
        np.testing.assert_array_equal(d1, d[j])
        cols = model.effectiveness_at((phi,), c1)
        np.testing.assert_array_equal(np.array(cols).T, gam[j])
    assert not sched.contains_at((3.2,)) and not sched.contains(np.array([[np.nan]]))[0]


def test_plan_run_and_step_are_eq16(recipes: dict[str, Any]) -> None:
    model, sched = _model(recipes), _window(recipes)
    plan = Plan(model, sched)
    plan.compiled = False
    phis = np.linspace(-math.pi, math.pi, 721)
    path = plan.run(np.tile(W, (phis.size, 1)), phis[:, None])
    assert (path.status == "optimal").all()
    assert np.abs(path.wrench_error).max() < 1e-12
    for j in range(0, phis.size, 37):
        ref = _eq16(model, sched, W, float(phis[j]))
        np.testing.assert_allclose(path.currents[j], ref, atol=1e-12, rtol=0)
        np.testing.assert_allclose(plan.step(W, phis[j : j + 1]).currents, ref, atol=1e-12)
    # the fading makes the currents continuous across every switch of the window
    assert np.abs(np.diff(path.currents, axis=0)).max() < 0.05 * np.abs(path.currents).max()


def test_the_schedule_words_its_misses_and_the_model_its_domain(recipes: dict[str, Any]) -> None:
    plan = Plan(_model(recipes), _window(recipes))
    with pytest.raises(allocator.OutOfStroke, match=r"φ = 4.0 rad is outside the ring window"):
        plan.step(W, np.array([4.0]))
    with pytest.raises(allocator.OutOfStroke, match="ring window"):
        plan.run(np.tile(W, (2, 1)), np.array([[0.0], [-4.0]]))
    with pytest.raises(allocator.OutOfDomain, match=r"poses\[1\].*beyond"):
        _model(recipes).effectiveness(np.array([[0.0], [200.0]]), np.zeros((2, 4), np.intp))


def test_with_limits_on_a_constrained_backend(recipes: dict[str, Any]) -> None:
    if "daqp" not in allocator.available_backends():
        pytest.skip("daqp is not installed")
    model, sched = _model(recipes), _window(recipes)
    box = Limits(-0.4, 0.4)
    plan = Plan(model, sched, "daqp", limits=box)
    for phi in np.linspace(-3.0, 3.0, 25):
        res = plan.step(W, np.array([phi]))
        coils, d_act = sched.active(np.array([[phi]]))
        d = np.zeros(8)
        d[coils[0]] = d_act[0]
        gam = model.effectiveness(np.array([[phi]]), np.arange(8)[None, :])[0]
        ref = allocator.allocate(AllocationProblem(gam, W, d, limits=box), backend="daqp")
        assert res.status == ref.status
        np.testing.assert_allclose(res.currents, ref.currents, atol=1e-9, rtol=0)
        assert np.abs(res.currents).max() <= 0.4 + 1e-12


@needs_cc
def test_the_compiled_kernel_is_the_numpy_closed_form(recipes: dict[str, Any]) -> None:
    model, sched = _model(recipes), _window(recipes)
    rng = np.random.default_rng(26)
    phis = rng.uniform(-math.pi, math.pi, (4096, 1))
    w = rng.uniform(-1.0, 1.0, (4096, 2))
    numpy_plan = Plan(model, sched)
    numpy_plan.compiled = False
    ref = numpy_plan.run(w, phis).currents
    kernel = model.closed_form_kernel(sched, build=True)
    assert kernel is not None
    cur, err, codes = kernel(w, phis)
    assert (codes == 0).all()
    assert np.abs(err).max() < 1e-12  # Γ i − w [N·m, N]
    peak = np.abs(ref).max()
    assert np.abs(cur - ref).max() <= 1e-12 * peak
    fast = Plan(model, sched)
    fast.compiled = True  # Plan.run calls closed_form_kernel(schedule, build=True)
    np.testing.assert_allclose(fast.run(w, phis).currents, ref, atol=1e-12 * peak, rtol=0)


def test_the_export_writes_tables_that_read_back_and_c(
    recipes: dict[str, Any], tmp_path: Path
) -> None:
    from allocator.tables import CommutationTable

    table, files = recipes["ringdemo.export"].export(tmp_path)
    assert [f.name for f in files] == ["ring.npz", "ring.csv", "ring.h", "ring.c"]
    plan = Plan(_model(recipes), _window(recipes))
    phis = np.linspace(-math.pi, math.pi, 629)
    exact = plan.table(phis[:, None])  # (k, 8, 2)
    for f in files[:2]:
        back = CommutationTable.load(f)
        np.testing.assert_array_equal(back.table, table.table)
        np.testing.assert_array_equal(back.table.reshape(exact.shape), exact)
    if compiled.compiler() is None:
        return
    obj = tmp_path / "ring.o"
    strict = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic"]
    cmd = [str(compiled.compiler()), *strict, "-c", str(files[3]), "-o", str(obj)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    assert "cb4_commutate" in files[2].read_text()


def test_the_subcommand_runs_through_coilbench(
    recipes: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: Any
) -> None:
    import benchmarks.cli as cli

    found = cli.discover()
    assert list(found)[-1] == "ring" and found["ring"] == "benchmarks.ring"
    monkeypatch.setattr(cli, "SUBCOMMANDS", found)
    assert cli.main(["ring", "--quick", "-q", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    results = json.loads((tmp_path / "ring" / "results.json").read_text())
    assert results["points"] == 361 and results["all_optimal"] is True
    assert "meta" in results and "ring: 361 angles" in out
    model, sched = _model(recipes), _window(recipes)
    ref = np.array([_eq16(model, sched, W, phi) for phi in np.linspace(-math.pi, math.pi, 361)])
    assert results["peak_current_A"] == pytest.approx(np.abs(ref).max(), rel=1e-12)
    assert results["mean_loss_A2"] == pytest.approx((ref**2).sum(axis=1).mean(), rel=1e-12)
    for argv, words in (
        (["ring", "--points", "1"], "coilbench: error: --points: must be >= 2, got 1"),
        (["ring", "--active", "5"], "coilbench: error: --active 5: coilbench ring runs"),
    ):
        assert cli.main([*argv, "-q", "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and err[0].startswith(words), err
    assert not (tmp_path / "x").exists()
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert "ring" in capsys.readouterr().out


def test_the_recipes_leave_nothing_behind(tmp_path: Path) -> None:
    import benchmarks

    before = (list(sys.path), list(benchmarks.__path__), allocator.available_backends())
    with installed(tmp_path):
        import slsqp_backend  # noqa: F401  (registers the backend)

        assert "slsqp" in allocator.available_backends()
    after = (list(sys.path), list(benchmarks.__path__), allocator.available_backends())
    assert after == before
    assert not any(
        isinstance(m, ModuleType) and m.__name__.startswith("ringdemo")
        for m in sys.modules.values()
    )
