"""``coilbench export``: the closed form's commutation matrix T(p) as lookup tables.

For each scheme that ``--active`` selects (default 5, 6 and 7 coils), ``plan.table`` of the
maglev actuator's closed-form plan on a breakpoint grid over px (step ``GRID_STEP``, both
stroke ends included) at the 2 mm clearance, θ = 0, or over px and the clearance with
``--clearance-grid START STOP STEP`` [mm]. Written as ``table_<n>.mat`` (Simulink's n-D
Lookup Table layout), ``.csv``, ``.npz`` and ``.h`` (a C header with the lookup routine),
see :mod:`allocator.tables`. The report states the interpolation error against the exact
plan as a function of the grid step: the largest current error along the stroke at
w = [10, 10, 0] N and 2 mm, as a fraction of that sweep's peak current, for linear and
cubic interpolation.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from allocator.errors import ProblemError
from allocator.tables import CommutationTable, commutation_table
from plants.maglev.actuator import LinearMaglevActuator

from ..constants import CLEARANCE
from ..options import finite, finite_arg, scheme_counts
from ..report import Progress, atomic_write_json, atomic_write_text, md_figures, md_table, run_meta
from .generated import generated_part
from .study import error_plot, interpolation_error
from .variants import EXPORT_MODELS, variant

__all__ = [
    "DEFAULT_ACTIVE",
    "GRID_STEP",
    "HELP",
    "MAX_CLEARANCES",
    "MIN_CLEARANCE_STEP_MM",
    "NAME",
    "ORDER",
    "OUTPUTS",
    "PLAIN_QUICK",
    "STUDY_STEPS",
    "TAKES_ACTIVE",
    "add_arguments",
    "check_options",
    "options",
    "run",
    "summary",
    "table_for",
]

NAME = "export"
#: One line for ``coilbench --help`` and the index.
HELP = "commutation for controllers: lookup tables (.mat, CSV, .npz, C header) and generated C"
#: Its place in a plain ``coilbench``.
ORDER = 40
#: A plain ``coilbench`` runs it at its size (--quick or default).
PLAIN_QUICK = False
#: Folders written under ``--out`` besides its own: none.
OUTPUTS: tuple[str, ...] = ()
DEFAULT_ACTIVE = (5, 6, 7)
#: ``--active`` selects the schemes (5-10 coils).
TAKES_ACTIVE = True
#: Breakpoint step along px [m]: linear interpolation stays within 1e-4 of the peak current.
GRID_STEP = 0.1e-3
#: Least ``--clearance-grid`` STEP (and STOP - START) [mm].
MIN_CLEARANCE_STEP_MM = 1e-3
#: Grid steps of the interpolation-error study [m].
STUDY_STEPS = (0.05e-3, 0.1e-3, 0.2e-3, 0.5e-3, 1e-3, 2e-3)
FORMATS = (".mat", ".csv", ".npz", ".h")
WRENCH_NAMES, WRENCH_UNITS = ("Fx", "Fz", "Ty"), ("N", "N", "N*m")


#: Most clearance breakpoints ``--clearance-grid`` may ask for (the 2-D table of 5 coils
#: over px at 0.1 mm then holds 1911 x 250 x 30 = 1.4e7 values, within MAX_TABLE_VALUES).
#: Each clearance adds 0.46 MB of table per scheme at the default step, twice that in the
#: error study's finest table, and 1.0-2.0x that in each of the four files (measured on an
#: 11-clearance 5-coil table: .npz 1.0, .csv 1.6, .h 1.7, .mat 2.0).
MAX_CLEARANCES = 250


def _count(lo: float, hi: float, step: float) -> float:
    """Breakpoints from lo to hi at most ``step`` apart, as a float (may be huge or inf)."""
    return math.ceil((hi - lo) / step - 1e-9) + 1 if (hi - lo) / step < 1e15 else math.inf


def _grid(lo: float, hi: float, step: float) -> np.ndarray:
    """Breakpoints from lo to hi, both included, at most ``step`` apart."""
    return np.linspace(lo, hi, int(_count(lo, hi, step)))


def table_for(
    act: LinearMaglevActuator,
    n: int,
    step: float,
    clearances: np.ndarray | None = None,
    model: Any = None,
    correction: Any = None,
) -> CommutationTable:
    """The closed-form table of the ``n``-coil scheme over px (and the clearance), of
    ``model`` (default: the actuator's nominal model), carrying ``correction`` (the
    table's ``gain`` and ``offset``, docs/export.md)."""
    plan = act.plan(n) if model is None else act.plan(n, model=model, correction=correction)
    bp_x = _grid(*act.scheme(n).stroke, step)
    axes: list[tuple[str, int, object]] = [("px", 0, bp_x)]
    units = ["m"]
    if clearances is not None:
        axes.append(("pz", 1, clearances))
        units.append("m")
    return commutation_table(
        plan,
        (0.0, CLEARANCE, 0.0),
        axes,
        wrench_names=WRENCH_NAMES,
        wrench_units=WRENCH_UNITS,
        axis_units=units,
    )


def _clearances(spec: Sequence[float] | None) -> np.ndarray | None:
    """``--clearance-grid START STOP STEP`` [mm] as breakpoints [m], or None.

    At most :data:`MAX_CLEARANCES` breakpoints; a ProblemError naming the option otherwise.
    """
    if spec is None:
        return None
    if isinstance(spec, (str, bytes)) or len(spec) != 3:
        raise ProblemError(f"--clearance-grid: expected START STOP STEP [mm], got {spec!r}")
    start, stop, step = (finite(v, "--clearance-grid") for v in spec)
    if not (0 < start < stop and step > 0):
        raise ProblemError(
            f"--clearance-grid: expected 0 < START < STOP and STEP > 0 [mm], "
            f"got {start:.15g} {stop:.15g} {step:.15g}"
        )
    count = _count(start, stop, step)
    if count > MAX_CLEARANCES:
        raise ProblemError(
            f"--clearance-grid: a {step:.15g} mm step from {start:.15g} to {stop:.15g} mm "
            f"gives {count:.4g} clearances, more than {MAX_CLEARANCES} "
            f"(STEP >= {(stop - start) / (MAX_CLEARANCES - 1):.3g} mm)"
        )
    if step < MIN_CLEARANCE_STEP_MM or stop - start < MIN_CLEARANCE_STEP_MM:
        raise ProblemError(
            f"--clearance-grid {start:.15g} {stop:.15g} {step:.15g}: STEP and STOP - START "
            f"must be at least {MIN_CLEARANCE_STEP_MM:g} mm (breakpoints 1 µm apart or more)"
        )
    return _grid(start * 1e-3, stop * 1e-3, step * 1e-3)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--clearance-grid``, ``--model``, ``--actuator`` and ``--limits`` (besides the common
    options)."""
    parser.add_argument(
        "--clearance-grid",
        type=finite_arg,
        nargs=3,
        default=None,
        metavar=("START", "STOP", "STEP"),
        help="also grid the clearance [mm] (a 2-D table over px and pz)",
    )
    parser.add_argument(
        "--model",
        choices=("nominal", "section_v", "fitted", "harmonic"),
        default="nominal",
        help="the commutation model exported as tables and C (default nominal)",
    )
    parser.add_argument(
        "--actuator",
        choices=("linear", "planar"),
        default="linear",
        help="the actuator whose commutation is exported (planar: its C only)",
    )
    parser.add_argument(
        "--limits",
        action="store_true",
        help="also the constrained commutation in C (peak box, slew window, priority)",
    )


def options(args: argparse.Namespace) -> dict[str, Any]:
    """``clearance_grid``, ``model``, ``actuator`` and ``limits`` from the parsed namespace.

    A plain ``coilbench`` has no export subparser: the defaults then.
    """
    given = vars(args)
    return {
        "clearance_grid": given.get("clearance_grid"),
        "model": given.get("model", "nominal"),
        "actuator": given.get("actuator", "linear"),
        "limits": bool(given.get("limits", False)),
    }


def check_options(
    *,
    quick: bool = False,
    active: list[int] | None = None,
    clearance_grid: Sequence[float] | None = None,
    model: str = "nominal",
    actuator: str = "linear",
    limits: bool = False,
) -> tuple[list[int], np.ndarray | None]:
    """The schemes (``--active``, each 5-10, none twice, or :data:`DEFAULT_ACTIVE`) and
    the clearance breakpoints [m] (None without ``--clearance-grid``), after checking
    ``--model`` (one of :data:`~benchmarks.export.variants.EXPORT_MODELS`) and
    ``--actuator`` (``linear`` or ``planar``; the planar export is its nominal C only) and
    ``--limits`` (the constrained C; linear actuator only).

    Raises
    ------
    ProblemError
        An option outside its domain, named.
    """
    if actuator not in ("linear", "planar"):
        raise ProblemError(f"--actuator: expected 'linear' or 'planar', got {actuator!r}")
    if model not in EXPORT_MODELS:
        raise ProblemError(f"--model: expected one of {EXPORT_MODELS}, got {model!r}")
    if not isinstance(limits, bool):
        raise ProblemError(f"--limits: expected a flag (True or False), got {limits!r}")
    if actuator == "planar" and limits:
        raise ProblemError(
            "--limits with --actuator planar: the constrained C is written for the linear "
            "actuator (one DAQP workspace per problem size up to n_coils: 84 planar coils "
            "would need about 38 MB of workspaces)"
        )
    if actuator == "planar" and (model != "nominal" or active or clearance_grid is not None):
        raise ProblemError(
            "--actuator planar: exports its nominal model's C only (no --model other than "
            "nominal, no --active, no --clearance-grid: its schedule is the planar one, "
            "and a table over a 6-coordinate pose is not written)"
        )
    return scheme_counts(active, DEFAULT_ACTIVE), _clearances(clearance_grid)


def run(
    out: Path,
    *,
    quick: bool = False,
    active: list[int] | None = None,
    verbose: bool = True,
    clearance_grid: Sequence[float] | None = None,
    model: str = "nominal",
    actuator: str = "linear",
    limits: bool = False,
) -> dict[str, Any]:
    """Write the tables, ``report.md``, ``results.json`` and the error plot into ``out``.

    ``model`` (``--model``): which commutation model is exported, tables and C
    (:data:`benchmarks.export.variants.EXPORT_MODELS`). ``actuator`` (``--actuator``):
    ``linear`` (default) or ``planar`` (:func:`benchmarks.export.planar.run_planar`: its
    generated C only, the nominal model, no ``--active`` or ``--clearance-grid``).
    ``limits`` (``--limits``): also the constrained C beside the closed form
    (:func:`benchmarks.export.constrained.constrained_part`, ``results["constrained"]``).
    """
    schemes, gaps = check_options(
        active=active, clearance_grid=clearance_grid, model=model, actuator=actuator, limits=limits
    )
    if actuator == "planar":
        from .planar import run_planar

        return run_planar(out, quick=quick, verbose=verbose)
    act = LinearMaglevActuator()
    var = variant(act, model)
    steps = STUDY_STEPS[1::2] if quick else STUDY_STEPS
    prog = Progress(NAME, 2 * len(schemes) + 1 + int(limits), enabled=verbose)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"schemes": {}, "grid_step_mm": GRID_STEP * 1e3}
    for n in schemes:
        tab = table_for(act, n, GRID_STEP, gaps, var.model, var.correction)
        files = {}
        for suffix in FORMATS:
            path = tab.save(out / f"table_{n}{suffix}")
            files[suffix[1:]] = {"file": path.name, "bytes": os.path.getsize(path)}
        prog.step(f"{n} active coils: {tab.table.shape[:-2]} grid, {len(FORMATS)} formats")
        study = interpolation_error(
            act, n, steps, partial(table_for, act, n, model=var.model), var.model
        )
        results["schemes"][str(n)] = {
            "grid": list(tab.table.shape[:-2]),
            "axes": list(tab.axes),
            "files": files,
            "interpolation_error": study,
            "default_linear_error": next(
                r["linear"] for r in study if abs(r["step_mm"] - GRID_STEP * 1e3) < 1e-12
            ),
        }
        prog.step(f"{n} active coils: interpolation error at {len(steps)} grid steps")
    plot = error_plot(results["schemes"], GRID_STEP, out)
    results["plots"] = [plot]
    results["clearance_grid_mm"] = None if gaps is None else (gaps * 1e3).tolist()
    results["model"] = {"name": model, "description": var.describe, **var.info}
    results["generated_c"] = generated_part(act, schemes, out, quick, var)
    prog.step(
        "generated C: written"
        + (", compiled and checked" if results["generated_c"]["compiled"] else "")
    )
    if limits:
        from .constrained import constrained_part

        results["constrained"] = constrained_part(act, var, out, quick, schemes)
        prog.step(
            "constrained C: written"
            + (", checked and timed" if results["constrained"]["compiled"] else "")
        )
    results["meta"] = run_meta({})
    atomic_write_json(out / "results.json", results)
    atomic_write_text(out / "report.md", _report(results, [plot]))
    return results


def _report(results: dict[str, Any], plots: list[str]) -> str:
    rows = []
    for n, s in results["schemes"].items():
        for r in s["interpolation_error"]:
            rows.append([n, r["step_mm"], r["breakpoints"], r["linear"], r["cubic"]])
    files = [
        [
            n,
            " × ".join(map(str, s["grid"])),
            *(f"{s['files'][f[1:]]['bytes'] / 1024:.0f} kB" for f in FORMATS),
        ]
        for n, s in results["schemes"].items()
    ]
    grid = results["clearance_grid_mm"]
    axes = "px" if grid is None else f"px and the clearance ({grid[0]:g}-{grid[-1]:g} mm)"
    worst = max(s["default_linear_error"] for s in results["schemes"].values())
    return f"""# Commutation tables for controllers (coilbench export)

The closed form's commutation matrix T(p) (i = T(p) w, eq. 16 with the raised-cosine
weights; `allocator.Plan.table`) of the maglev actuator's {results["model"]["name"]} model
({results["model"]["description"]}; its amplifier correction, if any, in the table's gain
and offset), sampled over
{axes} at θ = 0 (clearance {CLEARANCE * 1e3:g} mm unless gridded), every
{GRID_STEP * 1e3:g} mm along the stroke with both ends included. Each scheme's table is
written as `table_<n>.mat` (scipy.io: breakpoints `bp_px`[, `bp_pz`] and one table
`T_c<coil>_<component>` per coil and wrench component, as Simulink's n-D Lookup Table block
takes them, plus the stacked `table`), `.csv` (units in the header, `%.17g`), `.npz` and
`.h` (`static const double` arrays and `cb_table_currents`, a linear lookup that returns 1
instead of clipping outside the grid); docs/export.md says how to use them.

{md_table(["active", "grid", *FORMATS], files)}

## Interpolation error against the exact plan

Largest current error along the stroke (20 001 poses) at w = [10, 10, 0] N and 2 mm, as a
fraction of that sweep's peak current. At the default {GRID_STEP * 1e3:g} mm grid, linear
interpolation stays within {worst:.2g} (goal 1e-4).

{md_table(["active", "step [mm]", "breakpoints", "linear", "cubic"], rows, digits=3)}

{_generated_section(results["generated_c"])}
{_constrained_section(results)}
{md_figures(plots)}
"""


def _constrained_section(results: dict[str, Any]) -> str:
    if "constrained" not in results:
        return ""
    from .constrained import report_section

    return "\n" + report_section(results["constrained"]) + "\n"


def _generated_section(g: dict[str, Any]) -> str:
    head = f"""## Generated C of the exact closed form: the {g["model"]} model

Model: {g["model_description"]} (`--model {g["model"]}`; its C through the contract of
`allocator.emit`). `commutation.h` / `commutation.c` (double) and `commutation_f.h` /
`commutation_f.c` (float), parameters {g["digest"]}, one `cb<n>_commutate(pose, w, cmd)`,
`cb<n>_commutate_batch` and `cb<n>_run` per scheme: pose → domain → α → weights → Γ (the
model's C) → 3 × 3 cofactor solve → currents → peak check (10 A) → correction, with the
constants {g["constants"]}. Return codes
0 `CB_OK`, 1 `CB_OUTSIDE`, 2 `CB_PEAK`, 3 `CB_SINGULAR`, 4 `CB_DOMAIN`; the output is
untouched unless 0. `example.c` shows the call (docs/export.md)."""
    if not g["compiled"]:
        return head + f"\n\n**Not compiled here**: {g['why_not']}"
    rows = [[n, e["double"], e["float"]] for n, e in g["equivalence"].items()]
    t = next(iter(g["timing"].items()))
    n, r = t
    timing = md_table(
        ["call", "samples/s or µs", "vs numpy plan"],
        [
            ["numpy `plan.run`", f"{r['numpy']:.3g} /s", 1.0],
            ["compiled batch, 1 thread", f"{r['1']:.3g} /s", r["1"] / r["numpy"]],
            ["compiled batch, 2 threads", f"{r['2']:.3g} /s", r["2"] / r["numpy"]],
            [
                "the bare C calls, 2 threads, preallocated arrays",
                f"{r['kernel_2']:.3g} /s",
                r["kernel_2"] / r["numpy"],
            ],
            [
                "`plan.run` (takes the compiled kernel)",
                f"{r['plan_run']:.3g} /s",
                r["plan_run"] / r["numpy"],
            ],
            ["`plan.step`", f"{r['plan_step_us']:.3g} µs", 1.0],
            [
                "compiled one sample (`step_into`)",
                f"{r['step_us']:.3g} µs",
                r["step_us"] / r["plan_step_us"],
            ],
        ],
        digits=3,
    )
    example = g.get("example_output") or ""
    return (
        head
        + f"""

Compiled with `{g["compiler"]} {g["flags"]}` (warnings are errors): it compiled. Largest
command error against `Plan.run` over {g["equivalence_samples"]} random samples per scheme
(every α switch, both stroke ends, θ = 0 and θ ≠ 0, random wrenches), as a fraction of the
peak current (goals: double 1e-12, float 1e-5):

{md_table(["active", "double", "float"], rows, digits=3)}

Speed, {n} coils, side by side in this run (numpy `plan.run` and `plan.run` on
{g["timing_batch"]} samples per call, the compiled batch on {int(r["compiled_batch"])} per
call; the one-sample call through ctypes with preallocated buffers):

{timing}

The wrapper's share of the 2-thread batch (allocating and first touching the result
arrays, the status scan): {1 - r["2"] / r["kernel_2"]:.2g}. The kernel call's share of
`plan.run` through the kernel: {r.get("plan_run_kernel_share", float("nan")):.2g} (the
rest: the input checks, the wrench-error test and the result arrays).

`example.c`, compiled and run:

```
{example.strip()}
```"""
    )


def summary(results: dict[str, Any]) -> str:
    """A plain-text table for the terminal."""
    if results.get("actuator") == "planar":
        g = results["generated_c"]
        if not g["compiled"]:
            return f"planar C written, not compiled: {g['why_not']}"
        t = g["timing"]
        return (
            f"planar C: {g['n_active']} active of 84 coils, double error "
            f"{g['equivalence']['double']:.2e}; plan.run {t['plan_run']:.3g}/s, numpy "
            f"{t['numpy']:.3g}/s, compiled {t['1']:.3g}/s (1 thread), {t['2']:.3g}/s (2)"
        )
    lines = [f"{'active':>6} {'grid':>12} {'linear err':>11} {'files':>30}"]
    for n, s in results["schemes"].items():
        grid = "x".join(map(str, s["grid"]))
        names = " ".join(v["file"] for v in s["files"].values())
        lines.append(f"{n:>6} {grid:>12} {s['default_linear_error']:11.2e} {names[:30]:>30}")
    return "\n".join(lines)
