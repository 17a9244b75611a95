"""``coilbench export --actuator planar``: the planar actuator's closed form as generated C.

The HPPA-like planar actuator (84 coils, 6 DOF, :mod:`plants.maglev.planar`): its model
Γ (``PlanarModel.emit_c``) and its schedule (the raised cosine over the footprint, padded
to ``n_active`` coils, with the σ_min floor as the schedule's rank test) through the
contract of :mod:`allocator.emit`. No tables: the pose has six coordinates, and a table
over them is not a deployable artefact; the C is. Where a compiler exists the C is
compiled (strict flags), checked against the numpy :meth:`allocator.Plan.run` on random
poses (zero rotation: the model's basis form; rotated: its general branch) and timed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from allocator.emit import generate
from allocator.errors import BackendNotFound
from plants.maglev import compiled
from plants.maglev.planar.actuator import PlanarMaglevActuator

from ..report import Progress, atomic_write_json, atomic_write_text, md_table, run_meta
from ..timing import throughput as rate

__all__ = ["planar_equivalence", "run_planar"]


def _samples(act: PlanarMaglevActuator, k: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random hover wrenches and poses over the stroke, half of them rotated (±3 mrad)."""
    rng = np.random.default_rng(seed)
    (x0, x1), (y0, y1) = act.schedule().stroke
    rot = np.where(np.arange(k) % 2 == 0, 0.0, 1.0)[:, None] * rng.uniform(-3e-3, 3e-3, (k, 3))
    poses = np.column_stack(
        [rng.uniform(x0, x1, k), rng.uniform(y0, y1, k), rng.uniform(0.8e-3, 1.5e-3, k), rot]
    )
    w = np.tile([0.0, 0.0, act.params.mass * 9.81, 0.0, 0.0, 0.0], (k, 1))
    return w + rng.normal(0.0, [2.0, 2.0, 2.0, 0.05, 0.05, 0.05], (k, 6)), poses


def planar_equivalence(act: PlanarMaglevActuator, srcs: dict[str, Any], k: int) -> dict[str, float]:
    """Largest |compiled − numpy Plan.run| currents / peak current, double and float."""
    w, poses = _samples(act, k, 0)
    plan = act.plan()
    plan.compiled = False  # the numpy path: the truth
    ref = plan.run(w, poses).currents
    peak = float(np.abs(ref).max())
    out = {}
    for real, src in srcs.items():
        cmd, status = compiled.CompiledCommutation(src, act.schedule().n_active).run(w, poses)
        out[real] = float(np.abs(cmd - ref).max()) / peak if (status == 0).all() else float("inf")
    return out


def run_planar(out: Path, *, quick: bool = False, verbose: bool = True) -> dict[str, Any]:
    """Write the planar C, ``report.md`` and ``results.json`` into ``out``."""
    act = PlanarMaglevActuator()
    sch = act.schedule()
    prog = Progress("export", 3, enabled=verbose)
    out.mkdir(parents=True, exist_ok=True)
    peak = float(act.params.peak_current)
    srcs = {}
    for real, sfx in (("double", ""), ("float", "_f")):
        src = generate(act.model, [sch], peak=peak, real=real)
        atomic_write_text(out / f"commutation{sfx}.h", src.header)
        atomic_write_text(out / f"commutation{sfx}.c", src.source)
        srcs[real] = src
    prog.step("planar C written")
    g: dict[str, Any] = {
        "model": "planar",
        "digest": srcs["double"].digest,
        "n_active": sch.n_active,
        "files": sorted(p.name for p in out.glob("commutation*")),
    }
    try:
        for src in srcs.values():
            compiled.build(src)
    except BackendNotFound as exc:
        g["compiled"] = False
        g["why_not"] = str(exc)
    else:
        g["compiled"] = True
        g["compiler"] = compiled.compiler()
        g["flags"] = " ".join(compiled.FLAGS)
        k = 2000 if quick else 20_000
        g["equivalence"] = planar_equivalence(act, srcs, k)
        g["equivalence_samples"] = k
        prog.step("compiled and checked against Plan.run")
        batch = 2000 if quick else 20_000
        w, poses = _samples(act, batch, 1)
        poses[:, 3:] = 0.0  # the baseline's poses: zero rotation
        kern = compiled.CompiledCommutation(srcs["double"], sch.n_active)
        numpy_plan = act.plan()
        numpy_plan.compiled = False
        fast = act.plan()
        fast.compiled = True
        g["timing"] = {
            "numpy": rate(lambda: numpy_plan.run(w, poses), batch, repeat=3),
            "plan_run": rate(lambda: fast.run(w, poses), batch, repeat=3),
            "1": rate(lambda: kern.run(w, poses), batch, repeat=3),
            "2": rate(lambda: kern.run(w, poses, threads=2), batch, repeat=3),
        }
        g["timing_batch"] = batch
    prog.step("timed" if g["compiled"] else "not compiled")
    results = {"actuator": "planar", "generated_c": g, "meta": run_meta({})}
    atomic_write_json(out / "results.json", results)
    atomic_write_text(out / "report.md", _report(g))
    return results


def _report(g: dict[str, Any]) -> str:
    head = f"""# The planar actuator's commutation as generated C (coilbench export --actuator planar)

`commutation.h` / `commutation.c` (double) and `commutation_f.h` / `commutation_f.c`
(float), parameters {g["digest"]}: `cb{g["n_active"]}_commutate(pose[6], w[6], cmd[84])`,
`cb{g["n_active"]}_commutate_batch` and `cb{g["n_active"]}_run`. pose = (px, py, pz [m], rx,
ry, rz [rad]), w = (Fx, Fy, Fz [N], Tx, Ty, Tz [N m]) about the centre of mass in world
axes. Per sample: the inputs finite and the model's domain (CB_DOMAIN), the schedule's
stroke (CB_OUTSIDE), the raised cosine of all 84 coils and the {g["n_active"]} active ones
(padded with weight-0 coils), Γ (6 × {g["n_active"]}: the basis form at zero rotation, the
general formula rotated), the schedule's σ_min floor (CB_SINGULAR), the 6 × 6 Cholesky
solve with the closed form's singularity test (CB_SINGULAR), the peak check (CB_PEAK).
No tables: the pose has six coordinates (docs/export.md)."""
    if not g["compiled"]:
        return head + f"\n\n**Not compiled here**: {g['why_not']}\n"
    t = g["timing"]
    rows = [
        ["numpy `plan.run`", f"{t['numpy']:.3g} /s", 1.0],
        [
            "`plan.run` (takes the compiled kernel)",
            f"{t['plan_run']:.3g} /s",
            t["plan_run"] / t["numpy"],
        ],
        ["compiled batch, 1 thread", f"{t['1']:.3g} /s", t["1"] / t["numpy"]],
        ["compiled batch, 2 threads", f"{t['2']:.3g} /s", t["2"] / t["numpy"]],
    ]
    eq = g["equivalence"]
    return (
        head
        + f"""

Compiled with `{g["compiler"]} {g["flags"]}`. Largest current error against the numpy
`Plan.run` over {g["equivalence_samples"]} random poses (half rotated by up to 3 mrad), as
a fraction of the peak current: double {eq["double"]:.3g}, float {eq["float"]:.3g}.

Speed at zero rotation, {g["timing_batch"]} samples per call, side by side in this run:

{md_table(["call", "samples/s", "vs numpy plan.run"], rows, digits=3)}
"""
    )
