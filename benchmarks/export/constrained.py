"""``coilbench export --limits``: constrained commutation as C, checked against the engine.

Writes ``constrained.h``/``constrained.c`` (:func:`allocator.emit_limits.generate_constrained`
of the ``--model`` plan on DAQP: the peak box, the 12 V slew window with back-EMF, the
priority mode) and DAQP's vendored sources under ``daqp/``, and overwrites ``example.c``
with a 10 kHz interrupt routine that calls both the closed form and the constrained step.
Where a compiler exists it builds them, runs the example, counts the allocator calls of
``cbl_init`` and of the per-sample call, and runs :func:`fast_move` (10⁵ samples at 10 kHz:
back-and-forth moves at 14 m/s², whose slew window binds and whose demand the window cannot
meet on some samples) through the C and through :meth:`allocator.Plan.step`, sample by
sample: the largest current difference, the status of every sample, and the time of each
C step (timed inside C) against ``plan.step``.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from allocator import Plan
from allocator.arrays import FloatArray
from allocator.emit_limits import (
    CONSTRAINED_CODES,
    DAQP_FLAGS,
    FLAGS,
    STATUS_OF,
    CompiledConstrained,
    count_allocations,
    daqp_sources,
    generate_constrained,
    write_sources,
)
from allocator.errors import BackendNotFound
from allocator.limits import Amplifier
from plants.maglev import compiled
from plants.maglev.actuator import LinearMaglevActuator

from ..constants import CLEARANCE, FAST_ACCEL, FAST_FRACTION, GRAVITY
from ..report import atomic_write_text
from .variants import Variant

__all__ = [
    "EXAMPLE_LIMITS",
    "MOVE_RATE",
    "MOVE_SAMPLES",
    "N_ACTIVE",
    "SUPPLY",
    "Move",
    "compare",
    "constrained_part",
    "constrained_plan",
    "fast_move",
    "python_path",
]

#: Controller rate of the constrained export's move and example [Hz].
MOVE_RATE = 10_000.0
#: Samples of the equivalence move (10 s at 10 kHz).
MOVE_SAMPLES = 100_000
#: Active coils of the constrained export (the solvers benchmark's fast move scheme).
N_ACTIVE = 6
#: Supply voltage of the move [V]: the solvers benchmark's fast move (back-EMF ≈ 8 V at
#: top speed plus R·i leave little headroom, so the window binds).
SUPPLY = 12.0


@dataclass(frozen=True)
class Move:
    """A trajectory: poses (k, 3), wrenches (k, 3), twists (k, 3), the starting currents."""

    poses: FloatArray
    wrenches: FloatArray
    velocities: FloatArray
    start: FloatArray

    def __len__(self) -> int:
        return int(self.poses.shape[0])


def constrained_plan(
    act: LinearMaglevActuator, var: Variant | None = None, rate: float = MOVE_RATE
) -> Plan:
    """The DAQP plan of the ``N_ACTIVE`` scheme with the amplifier's peak box and the
    :data:`SUPPLY` slew window at ``rate``, of the variant's model and correction."""
    p = act.params
    amp = Amplifier(p.peak_current, SUPPLY, p.resistance, p.inductance)
    opts: dict[str, Any] = {}
    if var is not None and var.name != "nominal":
        opts = {"model": var.model, "correction": var.correction}
    return act.plan(N_ACTIVE, "daqp", amplifier=amp, dt=1.0 / rate, **opts)


def fast_move(act: LinearMaglevActuator, k: int = MOVE_SAMPLES, rate: float = MOVE_RATE) -> Move:
    """Back-and-forth moves over :data:`~benchmarks.constants.FAST_FRACTION` of the stroke.

    Each leg accelerates at :data:`~benchmarks.constants.FAST_ACCEL` for half its length
    and brakes for the other half (top speed √(a L) = 1.33 m/s on the 127 mm leg), the
    next leg back; wrench [m a, m g, 0], twist [v, 0, 0] for the back-EMF, clearance
    2 mm, θ = 0, starting from the hover currents of the first pose.
    """
    p = act.params
    x0, x1 = act.scheme(N_ACTIVE).stroke
    length = FAST_FRACTION * (x1 - x0)
    acc = FAST_ACCEL
    leg_t = 2.0 * np.sqrt(length / acc)
    t = np.arange(k) / rate
    phase = np.mod(t, 2.0 * leg_t)
    back = phase >= leg_t
    tau = np.where(back, phase - leg_t, phase)
    first = tau < leg_t / 2
    a = np.where(first, acc, -acc)
    v = np.where(first, acc * tau, acc * (leg_t - tau))
    s = np.where(first, 0.5 * acc * tau**2, length - 0.5 * acc * (leg_t - tau) ** 2)
    sign = np.where(back, -1.0, 1.0)
    px = x0 + 0.1 * (x1 - x0) + np.where(back, length - s, s)
    w = np.stack([sign * p.mass * a, np.full(k, p.mass * GRAVITY), np.zeros(k)], axis=1)
    nu = np.stack([sign * v, np.zeros(k), np.zeros(k)], axis=1)
    poses = np.stack([px, np.full(k, CLEARANCE), np.zeros(k)], axis=1)
    hover = act.commutate([0.0, p.mass * GRAVITY, 0.0], float(px[0]), CLEARANCE, n_active=N_ACTIVE)
    return Move(poses, w, nu, np.asarray(hover.currents, dtype=np.float64))


def python_path(plan: Plan, move: Move) -> dict[str, Any]:
    """``plan.step`` along ``move`` from its start currents: currents (k, n), statuses,
    each step's time [s], and per sample whether a bound is active (a current of a coil
    with d > 0 within 1e-9 A of its box)."""
    plan.reset(move.start)
    k, n = len(move), plan.n_coils
    cur = np.zeros((k, n))
    status: list[str] = []
    step_s = np.zeros(k)
    active = np.zeros(k, dtype=bool)
    for j in range(k):
        t0 = time.perf_counter()
        r = plan.step(move.wrenches[j], move.poses[j], move.velocities[j])
        step_s[j] = time.perf_counter() - t0
        cur[j] = r.currents
        status.append(r.status)
        prob = r.problem
        on = prob.weights > 0.0  # the coils of the problem (the others are held at 0)
        i = r.currents[on]
        active[j] = bool(
            np.any(np.abs(i - prob.lower[on]) <= 1e-9) or np.any(np.abs(i - prob.upper[on]) <= 1e-9)
        )
    return {"currents": cur, "status": np.array(status), "step_s": step_s, "bound_active": active}


def compare(cc: CompiledConstrained, py: dict[str, Any], move: Move) -> dict[str, Any]:
    """The C along ``move`` (timed inside C) against :func:`python_path`'s answers."""
    cur, _err, code, iters, ns = cc.run(
        move.wrenches, move.poses, move.velocities, move.start, timed=True
    )
    assert ns is not None
    cpu_ns = cc.run(move.wrenches, move.poses, move.velocities, move.start, timed=True, cpu=True)[4]
    assert cpu_ns is not None
    k = len(py["status"])
    c_status = np.array([STATUS_OF.get(int(c), CONSTRAINED_CODES.get(int(c), "?")) for c in code])
    same = c_status[:k] == py["status"]
    both = np.isfinite(cur[:k]).all(axis=1)
    diff = np.abs(cur[:k] - py["currents"])[both]
    us = ns * 1e-3
    return {
        "samples": k,
        "samples_timed": len(move),
        "status_mismatches": int((~same).sum()),
        "max_current_difference_A": float(diff.max()) if diff.size else float("nan"),
        "samples_over_1e-9_A": int((diff.max(axis=1) > 1e-9).sum()) if diff.size else 0,
        "python_statuses": dict(Counter(py["status"].tolist())),
        "c_codes": {CONSTRAINED_CODES[int(c)]: int(v) for c, v in Counter(code.tolist()).items()},
        "bound_active_samples": int(py["bound_active"].sum()),
        "wrench_limited_samples": int((py["status"] == "wrench_limited").sum()),
        "c_us": {
            "median_us": float(np.median(us)),
            "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max()),
            "max_iterations": int(iters.max()),
        },
        "c_cpu_us": {
            "median_us": float(np.median(cpu_ns) * 1e-3),
            "p99_us": float(np.percentile(cpu_ns, 99) * 1e-3),
            "max_us": float(cpu_ns.max() * 1e-3),
        },
        "python_step_median_us": float(np.median(py["step_s"]) * 1e6),
    }


EXAMPLE_LIMITS = """/* A usage example of the generated commutation (coilbench export --limits). Build:
   cc -std=c99 -O2 -Wall -Wextra -Werror -pedantic -Idaqp/include -c example.c constrained.c commutation.c
   cc -std=c99 -O3 -fassociative-math -fno-signed-zeros -fno-trapping-math -Idaqp/include -c daqp/src/[a-z]*.c
   cc [a-z]*.o -lm -o example
   A 10 kHz control interrupt: the constrained step (peak box, slew window, priority mode),
   with the exact closed form as what it replaces. */
#include <stdio.h>
#include "commutation.h"
#include "constrained.h"

static cbl_workspace ws;       /* DAQP's workspaces: set up once, before the interrupt runs */
static double prev[CBL_N];     /* the currents of the last sample (the slew window's start) */
static int have_prev = 0;

/* The interrupt routine, every 100 µs: pose and twist from the sensors, w from the
   motion controller; the commands go to the amplifiers. */
static int control_isr(const double pose[3], const double nu[3], const double w[3],
                       double cmd[CBL_N])
{
    double cur[CBL_N], err[3];
    long iters;
    int k, rc = cbl_step(&ws, pose, w, nu, have_prev ? prev : NULL, cur, err, &iters);
    if (rc == CB_OK || rc == CB_WRENCH_LIMITED) {   /* WRENCH_LIMITED: err is the shortfall */
        for (k = 0; k < CBL_N; ++k) prev[k] = cur[k];
        have_prev = 1;
        cbl_commands(cur, cmd);
    }                                                /* else: cmd unchanged, the caller's fault path */
    return rc;
}

int main(void)
{
    const double m = 2.0, g = 9.81, a = 14.0;        /* kg (see constrained.h), m/s², m/s² */
    double pose[3] = {-0.07, 0.002, 0.0}, nu[3] = {0.0, 0.0, 0.0}, w[3], cmd[CBL_N];
    double cf[CB_N_COILS];
    int s, rc, counts[9] = {0};
    if (cbl_init(&ws) != CB_OK) { printf("cbl_init failed\\n"); return 1; }
    for (s = 0; s < 1600; ++s) {                     /* 0.16 s: accelerate, then brake */
        const double acc = s < 800 ? a : -a;
        w[0] = m * acc; w[1] = m * g; w[2] = 0.0;
        rc = control_isr(pose, nu, w, cmd);
        counts[rc] += 1;
        nu[0] += acc * 1e-4;
        pose[0] += nu[0] * 1e-4;
    }
    printf("1600 samples (90 mm): %d optimal, %d wrench-limited, %d other\\n", counts[CB_OK],
           counts[CB_WRENCH_LIMITED], 1600 - counts[CB_OK] - counts[CB_WRENCH_LIMITED]);
    printf("last command:");
    for (s = 0; s < CBL_N; ++s) printf(" %+.4f", cmd[s]);
    printf("\\n");
    rc = CB_N_ACTIVE_FN(pose, w, cf);                /* the closed form at the same sample */
    printf("closed form at the end: code %d\\n", rc);
    pose[0] = 1.0;                                   /* outside the stroke: CB_OUTSIDE */
    printf("px = 1 m: code %d\\n", control_isr(pose, nu, w, cmd));
    cbl_free(&ws);
    return 0;
}
"""


def _example(n_cf: int, mass: float) -> str:
    return (
        EXAMPLE_LIMITS.replace("CB_N_ACTIVE_FN", f"cb{n_cf}_commutate")
        .replace("const double m = 2.0,", f"const double m = {mass!r},")
        .replace("/* kg (see constrained.h), m/s², m/s² */", "/* kg, m/s², m/s² */")
    )


def _build_command() -> str:
    return (
        f"cc {' '.join(FLAGS)} -Idaqp/include -c constrained.c && "
        f"cc {' '.join(DAQP_FLAGS)} -Idaqp/include -c daqp/src/*.c "
        "(then link constrained.o and the DAQP objects with your code and -lm)"
    )


def run_example(out: Path) -> str | None:
    """Build ``example.c`` (constrained + closed form + DAQP) in ``out`` and run it."""
    cc = compiled.compiler()
    if cc is None:
        return None
    build = out / "_example_build"
    build.mkdir(exist_ok=True)
    try:
        objs = []
        jobs: list[tuple[Path, tuple[str, ...]]] = [
            (out / f, FLAGS) for f in ("example.c", "constrained.c", "commutation.c")
        ]
        jobs += [(p, DAQP_FLAGS) for p in sorted((out / "daqp" / "src").glob("*.c"))]
        for path, flags in jobs:
            obj = build / (path.stem + ".o")
            fl = [f for f in flags if f != "-fPIC"]
            done = subprocess.run(
                [
                    cc,
                    *fl,
                    f"-I{out}",
                    f"-I{out / 'daqp' / 'include'}",
                    "-c",
                    str(path),
                    "-o",
                    str(obj),
                ],
                capture_output=True,
                text=True,
            )
            if done.returncode != 0:
                return f"{path.name} did not compile:\n{done.stderr[-2000:]}"
            objs.append(str(obj))
        exe = build / "example"
        done = subprocess.run([cc, *objs, "-lm", "-o", str(exe)], capture_output=True, text=True)
        if done.returncode != 0:
            return f"example did not link:\n{done.stderr[-2000:]}"
        res = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
        return res.stdout
    finally:
        shutil.rmtree(build, ignore_errors=True)


def constrained_part(
    act: LinearMaglevActuator,
    var: Variant,
    out: Path,
    quick: bool,
    schemes: list[int],
    python_samples: int | None = None,
) -> dict[str, Any]:
    """Write, build, check and time the constrained C (``results["constrained"]``).

    The C runs the whole :func:`fast_move`; ``plan.step`` its first ``python_samples``
    (default: all of it, 2·10⁴ with ``quick``)."""
    plan = constrained_plan(act, var)
    src = generate_constrained(plan)
    write_sources(src, out)
    root = daqp_sources()
    dst = out / "daqp"
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(root, dst)
    info: dict[str, Any] = {
        "model": var.name,
        "n_active": N_ACTIVE,
        "files": ["constrained.h", "constrained.c", "daqp/", "example.c"],
        "digest": src.digest,
        "supply_V": SUPPLY,
        "rate_Hz": MOVE_RATE,
        "daqp": "vendored: allocator/_vendor/daqp (DAQP 0.11.0 C sources and licence), "
        "copied into daqp/ here",
        "build_command": _build_command(),
    }
    if 5 in schemes:
        atomic_write_text(out / "example.c", _example(5, float(act.params.mass)))
    else:
        info["files"].remove("example.c")
    try:
        cc = CompiledConstrained(plan)
    except BackendNotFound as exc:
        info["compiled"] = False
        info["why_not"] = str(exc)
        return info
    info["compiled"] = True
    info["compiler"] = compiled.compiler()
    move = fast_move(act)
    k_py = python_samples if python_samples is not None else (20_000 if quick else len(move))
    sub = Move(move.poses[:k_py], move.wrenches[:k_py], move.velocities[:k_py], move.start)
    py = python_path(constrained_plan(act, var), sub)
    eq = compare(cc, py, move)
    info["equivalence"] = eq
    info["allocations"] = count_allocations(
        src, move.wrenches, move.poses, move.velocities, move.start
    )
    if 5 in schemes:
        info["example_output"] = run_example(out)
    info["timing"] = {
        **eq["c_us"],
        "cpu_time": eq["c_cpu_us"],
        "python_step_median_us": eq["python_step_median_us"],
        "ratio": eq["c_us"]["median_us"] / eq["python_step_median_us"],
    }
    return info


def report_section(c: dict[str, Any]) -> str:
    """The report's section on the constrained C."""
    head = f"""## Constrained commutation in C: the {c["model"]} model (`--limits`)

`constrained.h` / `constrained.c` (parameters {c["digest"]}): `cbl_step(ws, pose, w, nu,
prev, cur, err, &iters)`, the {c["n_active"]}-coil scheme on DAQP with the peak box and the
{c["supply_V"]:g} V slew window with back-EMF at {c["rate_Hz"]:g} Hz, priority mode (the
shortfall Γi − w in `err`). DAQP's C sources: {c["daqp"]}. Build: `{c["build_command"]}`.
Return codes 0 `CB_OK`, 1 `CB_OUTSIDE`, 4 `CB_DOMAIN`, 5 `CB_WRENCH_LIMITED`, 6
`CB_SOLVER_FAILED`, 7 `CB_UNREPRODUCED`, 8 `CB_NOT_READY` (docs/export.md)."""
    if not c["compiled"]:
        return head + f"\n\n**Not compiled here**: {c['why_not']}"
    e, t = c["equivalence"], c["timing"]
    alloc = c.get("allocations")
    alloc_line = (
        "the linker's allocation counter was not available here"
        if alloc is None
        else f"`cbl_init` made {alloc['init']} allocator calls, `cbl_run` over the "
        f"{e['samples_timed']} samples made {alloc['run']}"
    )
    return (
        head
        + f"""

Against `Plan.step` on DAQP along the move ({e["samples"]} samples compared, {e["samples_timed"]}
timed; 10 kHz back-and-forth moves at 14 m/s²): largest current difference
{e["max_current_difference_A"]:.3g} A ({e["samples_over_1e-9_A"]} samples above 1e-9 A),
{e["status_mismatches"]} status mismatches. Python statuses {e["python_statuses"]}; C codes
{e["c_codes"]}; a bound active on {e["bound_active_samples"]} samples, the demand not met on
{e["wrench_limited_samples"]}. Allocation: {alloc_line}.

C step (timed inside C, CLOCK_MONOTONIC around each call): median {t["median_us"]:.3g} µs,
p99 {t["p99_us"]:.3g} µs, max {t["max_us"]:.3g} µs, at most {t["max_iterations"]} DAQP
iterations a sample; `plan.step` median {t["python_step_median_us"]:.3g} µs: ratio
{t["ratio"]:.3g} (goal ≤ 0.1). In the thread's CPU time (CLOCK_THREAD_CPUTIME_ID, a second
pass: preemption excluded, each clock read a system call): median
{t["cpu_time"]["median_us"]:.3g} µs, p99 {t["cpu_time"]["p99_us"]:.3g} µs, max
{t["cpu_time"]["max_us"]:.3g} µs.

`example.c` (with `--limits` it is this 10 kHz interrupt routine, which also calls the
closed form: the closed-form example above ran before it was replaced), compiled with
DAQP's sources from `daqp/` and run:

```
{(c.get("example_output") or "").strip()}
```"""
    )
