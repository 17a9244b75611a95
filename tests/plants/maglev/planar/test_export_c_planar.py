"""The planar actuator's closed form as generated C (allocator.emit), compiled and compared.

84 coils, 6 DOF, the schedule's 48 active coils padded with weight-0 ones: the truth is
the numpy path of :meth:`allocator.Plan.run` (its basis form at zero rotation, its
general branch at rotated poses, its σ_min test), and the return codes are the Python
path's errors: OutOfStroke where the schedule does not cover the pose, OutOfDomain where
the model refuses it, SingularProblem where the schedule's rank test fails.
"""

from __future__ import annotations

import dataclasses
import subprocess

import numpy as np
import pytest

from allocator.emit import generate
from allocator.errors import OutOfDomain, OutOfStroke, SingularProblem
from plants.maglev import compiled
from plants.maglev.planar.actuator import PlanarMaglevActuator

pytestmark = pytest.mark.skipif(
    compiled.compiler() is None, reason="no C compiler (cc, gcc, clang): the C is not compiled"
)
RNG = np.random.default_rng(84)
ACT = PlanarMaglevActuator()


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("COILBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "cb-cache"))


def _samples(k: int) -> tuple[np.ndarray, np.ndarray]:
    (x0, x1), (y0, y1) = ACT.schedule().stroke
    rot = np.where(np.arange(k) % 2 == 0, 0.0, 1.0)[:, None] * RNG.uniform(-3e-3, 3e-3, (k, 3))
    poses = np.column_stack(
        [RNG.uniform(x0, x1, k), RNG.uniform(y0, y1, k), RNG.uniform(0.8e-3, 1.5e-3, k), rot]
    )
    w = np.tile([0.0, 0.0, ACT.params.mass * 9.81, 0.0, 0.0, 0.0], (k, 1))
    return w + RNG.normal(0.0, [2.0, 2.0, 2.0, 0.05, 0.05, 0.05], (k, 6)), poses


def test_the_planar_c_compiles_strictly_and_equals_plan_run(tmp_path) -> None:
    sch = ACT.schedule()
    src = generate(ACT.model, [sch], peak=1e3)
    assert (src.n_coils, src.n_dof, src.pose_size) == (84, 6, 6)
    (tmp_path / src.header_name).write_text(src.header)
    (tmp_path / "commutation.c").write_text(src.source)
    for opt in ("-O2", "-O3"):
        done = subprocess.run(
            [
                compiled.compiler(),
                "-std=c99",
                "-Wall",
                "-Wextra",
                "-Werror",
                "-pedantic",
                opt,
                "-c",
                "commutation.c",
                "-o",
                "x.o",
            ],
            capture_output=True,
            text=True,
            cwd=tmp_path,
        )
        assert done.returncode == 0, done.stderr
    w, poses = _samples(4000)
    plan = ACT.plan()
    plan.compiled = False
    ref = plan.run(w, poses)
    cmd, status = compiled.CompiledCommutation(src, sch.n_active).run(w, poses)
    assert (status == 0).all()
    assert np.abs(cmd - ref.currents).max() <= 1e-12 * np.abs(ref.currents).max()
    # and the engine takes it: plan.run through the kernel gives the same currents
    fast = ACT.plan()
    fast.compiled = True
    got = fast.run(w, poses)
    assert fast._kernel is not None
    assert np.abs(got.currents - ref.currents).max() <= 1e-12 * np.abs(ref.currents).max()


def test_the_planar_return_codes_are_the_python_errors() -> None:
    sch = ACT.schedule()
    cc = compiled.CompiledCommutation(generate(ACT.model, [sch], peak=1e3), sch.n_active)
    (_x0, x1), _ = sch.stroke
    w = [0.0, 0.0, 10.0, 0.0, 0.0, 0.0]
    plan = ACT.plan()
    for pose, code, err in (
        ((x1 + 1e-3, 0.0, 1e-3, 0.0, 0.0, 0.0), 1, OutOfStroke),
        ((0.0, 0.0, 0.02, 0.0, 0.0, 0.0), 1, OutOfStroke),  # above the schedule's 10 mm
        ((0.0, 0.0, 1e-4, 0.0, 0.02, 0.0), 4, OutOfDomain),  # the array's corner touches
    ):
        out = np.full(84, 7.0)
        assert cc.step_into(np.array([*pose, *w]), out) == code, pose
        assert (out == 7.0).all()
        with pytest.raises(err):
            plan.step(w, pose)
    # outside both (beyond the rotation range): the C checks the model's domain first
    assert cc.step_into(np.array([0.0, 0.0, 1e-3, 0.0, 0.5, 0.0, *w]), np.zeros(84)) == 4
    with pytest.raises(OutOfDomain):
        cc.commutate(w, (0.0, 0.0, 1e-4, 0.0, 0.02, 0.0))
    # a floor no pose reaches: the schedule's rank test refuses every active set
    strict = PlanarMaglevActuator(dataclasses.replace(ACT.params, sigma_floor=1e6))
    s2 = strict.schedule()
    c2 = compiled.CompiledCommutation(generate(strict.model, [s2], peak=1e3), s2.n_active)
    pose = (0.0, 0.0, 1e-3, 0.0, 0.0, 0.0)
    assert c2.step_into(np.array([*pose, *w]), np.zeros(84)) == 3
    with pytest.raises(SingularProblem):
        strict.plan().step(w, pose)


def test_coilbench_export_actuator_planar(tmp_path) -> None:
    import json

    from benchmarks.cli import main

    args = ["export", "--quick", "--quiet", "--out", str(tmp_path), "--actuator", "planar"]
    assert main(args) == 0
    d = tmp_path / "export"
    res = json.loads((d / "results.json").read_text())
    g = res["generated_c"]
    assert res["actuator"] == "planar" and g["compiled"]
    assert g["equivalence"]["double"] <= 1e-12 and g["equivalence"]["float"] <= 1e-5
    for f in ("commutation.h", "commutation.c", "commutation_f.h", "commutation_f.c"):
        assert (d / f).stat().st_size > 0
    a = ACT.schedule().n_active
    decl = f"int cb{a}_commutate(const double pose[6], const double w[6], double cmd[84]);"
    assert decl in (d / "commutation.h").read_text()
    assert main([*args, "--model", "fitted"]) == 2  # the planar actuator has one model
