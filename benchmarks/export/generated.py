"""The generated C part of ``coilbench export``: sources, a usage example, checks, timing.

Writes ``commutation.h``/``.c`` (double) and ``commutation_f.h``/``.c`` (float) for the
selected schemes of the model ``--model`` selects (:mod:`benchmarks.export.variants`:
nominal, section V, fitted, harmonic; every one through the contract of
:mod:`allocator.emit`), and ``example.c``. Where a C compiler exists it
compiles them (the strict flags of :data:`plants.maglev.compiled.FLAGS`), checks the
commands against :meth:`allocator.Plan.run` on random samples with every α switch and both
stroke ends, builds and runs the example, and times the compiled batch (1 and 2 threads)
and the one-sample call against the numpy plan, side by side.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from allocator import Plan
from allocator.arrays import FloatArray
from allocator.errors import BackendNotFound
from plants.maglev import compiled
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.codegen import CSource, generate

from ..constants import CLEARANCE, WRENCH
from ..report import atomic_write_text
from ..timing import throughput as rate
from .variants import Variant, variant

__all__ = ["EXAMPLE", "compiled_throughput", "equivalence", "numpy_plan", "write_sources"]

EXAMPLE = """/* A usage example of the generated commutation (coilbench export). Build:
   cc -std=c99 -O2 -Wall -Wextra -Werror -pedantic example.c commutation.c -lm -o example */
#include <stdio.h>
#include "commutation.h"

int main(void)
{
    const double w[3] = {10.0, 10.0, 0.0};   /* Fx [N], Fz [N], Ty [N m] */
    double cmd[CB_N_COILS];
    double pose[3] = {0.0, 0.002, 0.0};      /* px [m], pz [m], theta [rad] */
    int s, k, rc;
    for (s = 0; s < 3; ++s) {
        pose[0] = -0.02 + 0.02 * s;
        rc = cb5_commutate(pose, w, cmd);
        if (rc != CB_OK) { printf("px = %g m: code %d\\n", pose[0], rc); continue; }
        printf("px = %+.3f m:", pose[0]);
        for (k = 0; k < CB_N_COILS; ++k) printf(" %+.4f", cmd[k]);
        printf("\\n");
    }
    pose[0] = 1.0;                           /* outside the stroke: CB_OUTSIDE, cmd untouched */
    printf("px = 1 m: code %d\\n", cb5_commutate(pose, w, cmd));
    return 0;
}
"""


def write_sources(
    act: LinearMaglevActuator, schemes: list[int], out: Path, var: Variant | None = None
) -> dict[str, CSource]:
    """Generate and write the double and float sources and the example into ``out``."""
    peak = float(act.params.peak_current)
    model = act.model if var is None else var.model
    corr = None if var is None else var.correction
    srcs = {}
    for real, sfx in (("double", ""), ("float", "_f")):
        src = generate(
            model, [act.scheme(n) for n in schemes], peak=peak, correction=corr, real=real
        )
        atomic_write_text(out / f"commutation{sfx}.h", src.header)
        atomic_write_text(out / f"commutation{sfx}.c", src.source)
        srcs[real] = src
    if 5 in schemes:
        atomic_write_text(out / "example.c", EXAMPLE)
    return srcs


def run_example(out: Path) -> str | None:
    """Compile and run ``example.c`` in ``out``; its output, or None without a compiler."""
    cc = compiled.compiler()
    if cc is None or not (out / "example.c").exists():
        return None
    exe = out / "example"
    flags = [f for f in compiled.FLAGS if f not in ("-shared", "-fPIC")]
    cmd = [cc, *flags, str(out / "example.c"), str(out / "commutation.c"), "-lm", "-o", str(exe)]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=out)
    if done.returncode != 0:
        return f"example.c did not compile:\n{done.stderr[-2000:]}"
    res = subprocess.run([str(exe)], capture_output=True, text=True, timeout=30)
    exe.unlink()
    return res.stdout


def equivalence(
    act: LinearMaglevActuator,
    srcs: dict[str, CSource],
    n: int,
    k: int,
    seed: int = 0,
    var: Variant | None = None,
) -> dict[str, float]:
    """Largest |compiled − Plan.run| commands / peak command, double and float."""
    rng = np.random.default_rng(seed)
    sch = act.scheme(n)
    lo, hi = sch.stroke
    x = rng.uniform(lo, hi, k)
    sw = np.array([sch.alpha_start(a) for a in sch.alphas[1:]])
    x[: sw.size] = sw
    x[sw.size : sw.size + 2] = lo, hi
    theta = np.where(np.arange(k) % 2 == 0, 0.0, rng.uniform(-2e-3, 2e-3, k))
    # a clearance where every model is defined at |θ| <= 2 mrad (the fitted map: 1.5-2.5 mm at
    # the coils, the gap moves by θ·(c − px), up to 0.25 mm)
    poses = np.stack([x, rng.uniform(1.8e-3, 2.2e-3, k), theta], axis=1)
    w = rng.uniform([-20.0, -20.0, -0.3], [20.0, 20.0, 0.3], (k, 3))
    opts: dict[str, Any] = {} if var is None else {"model": var.model, "correction": var.correction}
    res = numpy_plan(act, n, **opts).run(w, poses)  # the numpy path, not the kernel
    ref = res.currents if res.commanded is None else res.commanded
    peak = float(np.abs(ref).max())
    out = {}
    for real, src in srcs.items():
        cmd, status = compiled.CompiledCommutation(src, n).run(w, poses)
        out[real] = float(np.abs(cmd - ref).max()) / peak if (status == 0).all() else float("inf")
    return out


def numpy_plan(act: LinearMaglevActuator, n: int, **options: Any) -> Plan:
    """A closed-form plan of scheme ``n`` whose ``run`` takes the numpy path for good."""
    plan = act.plan(n, **options)
    plan.compiled = False
    return plan


#: Samples per batch call of the compiled rates (the issue's ">= 10⁶ per call").
COMPILED_BATCH = 1_000_000


def compiled_throughput(
    act: LinearMaglevActuator,
    src: CSource,
    n: int,
    batch: int,
    *,
    model: Any = None,
    correction: tuple[FloatArray, FloatArray] | None = None,
    compiled_batch: int = COMPILED_BATCH,
) -> dict[str, float]:
    """Samples/s of the compiled batch on 1 and 2 threads, of numpy ``plan.run`` and of
    ``plan.run`` with the compiled kernel (what a user's plan takes), and the wrapper.

    numpy ``plan.run`` is timed on ``batch`` samples; the compiled batch on
    ``compiled_batch`` samples per call (``"1"``, ``"2"``: ``CompiledCommutation.run``
    with 1 and 2 threads, the arrays allocated by each call; ``"kernel_2"``: the bare C
    calls on 2 threads into preallocated arrays, so ``1 - kernel_2/2`` of the time is the
    wrapper: allocation, first touch of the output pages and the checks). ``plan_run``
    is ``plan.run`` through the kernel; ``plan_run_kernel_share`` the share of its time
    spent in the kernel call itself (the rest: the input checks, the wrench-error test
    and the result arrays). Also the one-sample call (``step_into``) and ``plan.step``
    [µs], side by side.
    """
    kern = compiled.CompiledCommutation(src, n)
    opts: dict[str, Any] = {}
    if model is not None:
        opts = {"model": model, "correction": correction}

    def samples(k: int) -> tuple[np.ndarray, np.ndarray]:
        x = np.linspace(*act.scheme(n).stroke, k)
        poses = np.stack([x, np.full(k, CLEARANCE), np.zeros(k)], axis=1)
        return np.ascontiguousarray(np.broadcast_to(WRENCH, (k, 3))), poses

    w, poses = samples(batch)
    wc, pc = samples(compiled_batch)
    plan = numpy_plan(act, n, **opts)
    fast = act.plan(n, **opts)
    fast.compiled = True  # a user's plan once warm (its kernel built), not mid-build
    engine = fast._compiled_kernel(build=True)
    cmd = np.empty((compiled_batch, kern.n_coils))
    status = np.empty(compiled_batch, dtype=np.intc)
    half = compiled_batch // 2
    bare = kern._batch

    def bare2() -> None:
        list(
            compiled._pool(2).map(
                lambda lo: bare(
                    half,
                    pc.ctypes.data + lo * 24,
                    wc.ctypes.data + lo * 24,
                    cmd.ctypes.data + lo * 8 * kern.n_coils,
                    status.ctypes.data + lo * 4,
                ),
                (0, half),
            )
        )

    rates = {
        "numpy": rate(lambda: plan.run(w, poses), batch),
        "plan_run": rate(lambda: fast.run(w, poses), batch),
        "1": rate(lambda: kern.run(wc, pc), compiled_batch),
        "2": rate(lambda: kern.run(wc, pc, threads=2), compiled_batch),
        "kernel_2": rate(bare2, compiled_batch),
        "compiled_batch": float(compiled_batch),
    }
    if engine is not None:  # alternated, best of 7 each: the share of one machine state
        t_plan, t_kern = _alternated(lambda: fast.run(w, poses), lambda: engine(w, poses))
        rates["plan_run_kernel"] = batch / t_kern
        rates["plan_run_kernel_share"] = t_kern / t_plan
    buf = np.concatenate([poses[batch // 3], WRENCH])
    out = np.zeros(act.n_coils)
    reps = 2000
    t_c = rate(lambda: [kern.step_into(buf, out) for _ in range(reps)], reps)
    pose, wl = poses[batch // 3].copy(), WRENCH.copy()
    t_p = rate(lambda: [plan.step(wl, pose) for _ in range(reps)], reps)
    rates["step_us"] = 1e6 / t_c
    rates["plan_step_us"] = 1e6 / t_p
    return rates


def _alternated(
    a: Callable[[], object], b: Callable[[], object], repeat: int = 7
) -> tuple[float, float]:
    """Best wall time [s] of ``a`` and of ``b``, called alternately ``repeat`` times each."""
    a()
    b()
    ta = tb = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        a()
        t1 = time.perf_counter()
        b()
        t2 = time.perf_counter()
        ta, tb = min(ta, t1 - t0), min(tb, t2 - t1)
    return ta, tb


def generated_part(
    act: LinearMaglevActuator,
    schemes: list[int],
    out: Path,
    quick: bool,
    model: str | Variant = "nominal",
) -> dict[str, Any]:
    """Write, compile, check and time the generated C (``results["generated_c"]``) of
    the export model ``model`` (:data:`benchmarks.export.variants.EXPORT_MODELS`)."""
    var = model if isinstance(model, Variant) else variant(act, model)
    srcs = write_sources(act, schemes, out, var)
    info: dict[str, Any] = {
        "model": var.name,
        "model_description": var.describe,
        "model_info": var.info,
        "files": [*sorted(p.name for p in out.glob("commutation*")), "example.c"],
        "digest": srcs["double"].digest,
        "constants": "baked in (static const arrays and literals; a new calibration is a new export)",
    }
    try:
        compiled.build(srcs["double"])
        compiled.build(srcs["float"])
    except BackendNotFound as exc:
        info["compiled"] = False
        info["why_not"] = str(exc)
        return info
    info["compiled"] = True
    info["compiler"] = compiled.compiler()
    info["flags"] = " ".join(compiled.FLAGS)
    k = 20_000 if quick else 100_000
    info["equivalence"] = {str(n): equivalence(act, srcs, n, k, var=var) for n in schemes}
    info["equivalence_samples"] = k
    info["example_output"] = run_example(out)
    first = schemes[0]
    batch = 20_000 if quick else 100_000
    info["timing"] = {
        str(first): compiled_throughput(
            act, srcs["double"], first, batch, model=var.model, correction=var.correction
        )
    }
    info["timing_batch"] = batch
    return info
