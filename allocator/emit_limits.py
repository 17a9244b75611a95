"""Constrained commutation as C: the peak box, the R-L slew window and the priority mode.

:func:`generate_constrained` writes, for a :class:`~allocator.Plan` on the ``"daqp"``
backend whose model and schedule can be emitted (:mod:`allocator.emit`'s contract), the
C of the same steps :meth:`allocator.Plan.step` takes on every sample:

    inputs finite? (CB_DOMAIN) → the model's domain → the schedule's active set (CB_OUTSIDE)
      → the box: |i_k| ≤ d_k i_peak,k met with the slew window a i_prev − g Γᵀν ± gV
        (coils the window keeps off 0 forced in with weight 1e-6; CB_DOMAIN where the
        window's width is lost to round-off)
      → the equality QP on DAQP in u = i/√d, accepted by the backend's tests (CB_OK)
      → else the scaled priority driver: the equality QP on equilibrated rows; where the
        demand cannot be met, stage 1 (least weighted wrench error, DAQP's lifted form,
        polished onto its exact active face) and stage 2 (least loss on the stage-1 face)
        (CB_WRENCH_LIMITED, with the shortfall Γi − w)
      → the judge's status (bounds within 1e-6 of the current scale, the demand within
        1e-7 relative).

Return codes (:data:`CONSTRAINED_CODES`): those of :data:`allocator.emit.RETURN_CODES`
(``CB_OK`` 0, ``CB_OUTSIDE`` 1, ``CB_DOMAIN`` 4) and ``CB_WRENCH_LIMITED`` 5 (the demand
cannot be met: the currents are the exact priority answer, ``err`` the shortfall),
``CB_SOLVER_FAILED`` 6 (DAQP did not solve stage 1, or the judge refused the currents),
``CB_UNREPRODUCED`` 7 (the Python driver would take a rescue branch the C does not carry:
the near-singular polish of the first equality QP, a stage-1 point that neither DAQP nor
the C's bounded least squares puts on a certified face, a stage-2 re-solve; treat it as
``solver_failed``; docs/export.md lists them with how often the Python path reaches them), ``CB_NOT_READY`` 8 (no :c:func:`cbl_init`). The currents
and the shortfall are written only for codes 0 and 5.

The QPs are DAQP's (Arnström, Bemporad, Axehill, IEEE TAC 2022), from its C sources
vendored with their licence in ``allocator/_vendor/daqp`` (version 0.11.0, the version the
Python backend runs). One DAQP workspace per problem size is set up once by
:c:func:`cbl_init` (the only call that allocates); :c:func:`cbl_step` updates and solves
them in place, allocation-free, with DAQP's working set reset on every update as the
Python backend does. docs/export.md has the wiring and the worst case.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .arrays import FloatArray, IntArray
from .emit import CTarget, EmittableModel, ModelC, schedule_c
from .errors import BackendNotFound, ProblemError, UnsupportedLimit

__all__ = [
    "CONSTRAINED_CODES",
    "DAQP_FLAGS",
    "DAQP_VERSION",
    "FLAGS",
    "STATUS_OF",
    "CompiledConstrained",
    "ConstrainedSource",
    "DaqpSourcesMissing",
    "build_constrained",
    "count_allocations",
    "daqp_sources",
    "generate_constrained",
    "write_sources",
]

#: Return codes of ``cbl_step`` (the closed form's 0, 1 and 4, and the constrained ones).
CONSTRAINED_CODES = {
    0: "CB_OK",
    1: "CB_OUTSIDE",
    4: "CB_DOMAIN",
    5: "CB_WRENCH_LIMITED",
    6: "CB_SOLVER_FAILED",
    7: "CB_UNREPRODUCED",
    8: "CB_NOT_READY",
}
#: The engine's status of each code that has one.
STATUS_OF = {0: "optimal", 5: "wrench_limited", 6: "solver_failed", 7: "solver_failed"}
#: The DAQP release vendored (the one ``allocator.backends.daqp_`` was measured with).
DAQP_VERSION = "0.11.0"
#: Flags of the generated file (the closed form's strict set, warnings as errors).
FLAGS = ("-std=c99", "-O3", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fPIC")
#: Flags of DAQP's sources: those of DAQP's own Python build (its setup.py) without
#: ``-DPROFILING``, so that the C solver rounds as the Python backend's does.
DAQP_FLAGS = (
    "-std=c99",
    "-O3",
    "-fPIC",
    "-fassociative-math",
    "-fno-signed-zeros",
    "-fno-trapping-math",
)
_DAQP_FILES = (
    "api.c",
    "auxiliary.c",
    "avi.c",
    "bnb.c",
    "daqp.c",
    "daqp_prox.c",
    "eq_elim.c",
    "factorization.c",
    "hierarchical.c",
    "presolve.c",
    "utils.c",
)
_CORE = Path(__file__).with_name("_c") / "constrained_core.c"


class DaqpSourcesMissing(BackendNotFound):
    """DAQP's C sources are not where the constrained C needs them."""


def daqp_sources(folder: Path | str | None = None) -> Path:
    """The folder holding DAQP's ``include/`` and ``src/`` (default: the vendored copy).

    Parameters
    ----------
    folder : Path or str or None, optional
        A folder laid out as an unpacked daqp-0.11.0 source distribution's ``csrc/``
        (``include/``, ``src/``, ``LICENSE``); None: ``allocator/_vendor/daqp``.

    Returns
    -------
    Path
        That folder, every file the constrained C compiles checked present.

    Raises
    ------
    DaqpSourcesMissing
        A file of :data:`_DAQP_FILES`, ``include/api.h`` or the licence is missing,
        naming it.
    """
    root = Path(__file__).with_name("_vendor") / "daqp" if folder is None else Path(folder)
    need = [root / "include" / "api.h", root / "LICENSE"] + [root / "src" / f for f in _DAQP_FILES]
    missing = [str(p) for p in need if not p.is_file()]
    if missing:
        raise DaqpSourcesMissing(
            f"DAQP {DAQP_VERSION} C sources: {len(missing)} file(s) missing, first "
            f"{missing[0]} (the package ships them in allocator/_vendor/daqp; or give the "
            "folder of an unpacked daqp-0.11.0 source distribution's csrc/ with its LICENSE)"
        )
    return root


@dataclass(frozen=True)
class ConstrainedSource:
    """The header and source of a constrained commutation (:func:`generate_constrained`).

    Attributes
    ----------
    header : str
        The C header (``cbl_workspace``, ``cbl_init``, ``cbl_step``, ``cbl_run``, the
        return codes and the sizes ``CBL_N``, ``CBL_M``, ``CBL_P``).
    source : str
        The C source: the model's Γ and domain, the schedule, the amplifier's constants
        and the constrained core.
    digest : str
        The first 16 hex digits of the SHA-256 of the source's body (the parameters).
    n_coils : int
        :math:`n`, the coils.
    n_dof : int
        :math:`m`, the wrench components.
    pose_size : int
        :math:`p`, the pose coordinates.
    n_active : int
        :math:`a`, the coils of the active set.
    slew : bool
        Whether the R-L slew window is compiled in (the plan has a ``dt``).
    header_name : str, optional
        The header's file name (:func:`write_sources`).
    source_name : str, optional
        The source's file name; it includes ``header_name``.
    """

    header: str
    source: str
    digest: str
    n_coils: int
    n_dof: int
    pose_size: int
    n_active: int
    slew: bool
    header_name: str = "constrained.h"
    source_name: str = "constrained.c"


def _array(name: str, values: object) -> str:
    """``static const double name[] = {...};`` with ``HUGE_VAL`` for +inf."""
    a = np.asarray(values, dtype=np.float64).reshape(-1)
    lits = []
    for v in a.tolist():
        if v == math.inf:
            lits.append("HUGE_VAL")
        elif not math.isfinite(v):
            raise ProblemError(f"C array {name}: {v!r} is not finite")
        else:
            lits.append(repr(v))
    body = ",\n    ".join(", ".join(lits[i : i + 6]) for i in range(0, len(lits), 6))
    return f"static const double {name}[{a.size}] = {{\n    {body}}};"


def _plan_parts(plan: object) -> dict[str, object]:
    """What the C needs from ``plan``, checked: every option it does not carry refused."""
    from .backends._qp import _normalised_priority
    from .backends.daqp_ import DEFAULT_SETTINGS
    from .limits import WINDOW_RTOL, rl_step
    from .plan import Plan

    if not isinstance(plan, Plan):
        raise ProblemError(f"plan: expected an allocator.Plan, got {type(plan).__name__}")
    if plan.backend != "daqp":
        raise ProblemError(
            f"plan.backend: the constrained C reproduces the 'daqp' backend, got {plan.backend!r}"
        )
    if plan.mode != "priority" or plan.objective != "loss":
        raise ProblemError(
            f"plan: the constrained C is the priority mode with the least-loss objective, "
            f"got mode={plan.mode!r}, objective={plan.objective!r}"
        )
    if plan.limits is not None:
        raise UnsupportedLimit(
            "plan.limits: the constrained C takes the amplifier's peak box and slew window "
            "only (a Limits box is not carried); give amplifier= and dt="
        )
    if plan.amplifier is None:
        raise ProblemError("plan.amplifier: the constrained C needs the amplifier's limits")
    settings = getattr(plan.allocator.backend, "settings", None)
    if settings != DEFAULT_SETTINGS:
        raise ProblemError(
            f"plan settings: the constrained C runs DAQP at {DEFAULT_SETTINGS}, got {settings}"
        )
    model = plan.model
    if not isinstance(model, EmittableModel):
        raise ProblemError(
            f"plan.model: expected an EmittableModel (allocator.emit), got {type(model).__name__}"
        )
    n, m = plan.n_coils, plan.n_dof
    amp = plan.amplifier
    vals = {
        k: np.broadcast_to(getattr(amp, k), (n,)).astype(np.float64)
        for k in ("peak_current", "supply_voltage", "resistance", "inductance")
    }
    out: dict[str, object] = {"peak": vals["peak_current"], "slew": plan.dt is not None}
    if plan.dt is not None:
        a, g = rl_step(vals["resistance"], vals["inductance"], plan.dt)
        gv = g * vals["supply_voltage"]
        gv2 = 2.0 * gv
        out.update(a=a, g=g, gv=gv, gv2=gv2, gvtol=WINDOW_RTOL * gv2)
    else:
        z = np.zeros(n)
        out.update(a=z, g=z, gv=z, gv2=z, gvtol=z)
    s_arg = plan._s_arg
    out["s"] = np.ones(m) if s_arg is None else _normalised_priority(s_arg, "priority", 1e6)
    out["primal_tol"] = float(DEFAULT_SETTINGS["primal_tol"])
    return out


def generate_constrained(plan: object) -> ConstrainedSource:
    """The C of ``plan``'s constrained step (see the module docstring).

    Parameters
    ----------
    plan
        An :class:`~allocator.Plan` on ``"daqp"`` in priority mode with the least-loss
        objective, an :class:`~allocator.limits.Amplifier` (its peak box, and with ``dt``
        its slew window), no :class:`~allocator.Limits` box, DAQP's default settings, an
        :class:`~allocator.emit.EmittableModel` and a schedule :mod:`allocator.emit` can
        emit.

    Returns
    -------
    ConstrainedSource
        The header and source (constants: the peak box :math:`d_k i_{peak,k}` [A], and
        with ``dt`` the R-L step :math:`a = e^{-R\\Delta t/L}`, :math:`g = (1 - a)/R`
        [A/V], :math:`gV` and :math:`2gV` [A] of the window
        :math:`a\\,i_{prev} - g\\,\\Gamma^\\top\\nu \\pm gV`; the priority weights).

    Raises
    ------
    ProblemError, UnsupportedLimit
        An option the C does not carry, named.
    """
    parts = _plan_parts(plan)
    from .plan import Plan

    assert isinstance(plan, Plan)
    model = plan.model
    n, m, p, a = plan.n_coils, plan.n_dof, plan.pose_size, plan.n_active
    if n > 32:
        raise ProblemError(
            f"plan.model: {n} coils; the constrained C sizes one DAQP workspace per problem "
            "size up to n_coils (about (n + m)² doubles each), written for n <= 32"
        )
    if not isinstance(model, EmittableModel):  # checked by _plan_parts; narrows the type
        raise ProblemError(f"plan.model: {type(model).__name__} cannot emit its Γ as C")
    mt = CTarget("double", "cb_model")
    mc = model.emit_c(mt)
    if not isinstance(mc, ModelC):
        raise ProblemError(f"model.emit_c: expected a ModelC, got {type(mc).__name__}")
    sc = schedule_c(model, plan.schedule, CTarget("double", "cbl_sch"))
    if sc is None:
        raise ProblemError(
            f"plan.schedule: {type(plan.schedule).__name__} cannot be emitted (allocator.emit)"
        )
    consts = [
        _array("cbl_peak", parts["peak"]),
        _array("cbl_ra", parts["a"]),
        _array("cbl_rg", parts["g"]),
        _array("cbl_gv", parts["gv"]),
        _array("cbl_gv2", parts["gv2"]),
        _array("cbl_gvtol", parts["gvtol"]),
        _array("cbl_s", parts["s"]),
    ]
    if plan.correction is not None:
        gain, offset = plan.correction
        consts += [_array("cbl_gain", gain), _array("cbl_offset", offset)]
        command = "((cur[k] - cbl_offset[k]) / cbl_gain[k])"
    else:
        command = "(cur[k])"
    body = "\n".join(
        [
            "/* ---- the model: Γ and its domain (allocator.emit's contract) ---- */",
            mc.declarations,
            f"static int cb_model_domain(const double pose[{p}])\n{{\n{mc.domain}\n}}\n",
            f"static int cb_model_gamma(const double pose[{p}], int count, const int coil[], "
            f"double g[])\n{{\n{mc.gamma}\n}}\n",
            f"/* ---- the schedule: {sc.describe.replace('*/', '* /')} ---- */",
            sc.declarations,
            f"static int cbl_sch_active(const double pose[{p}], int coil[{a}], double d[{a}])"
            f"\n{{\n{sc.active}\n}}\n",
            "/* ---- the amplifier (peak box, R-L step a, g = (1 - a)/R, gV, 2gV, the window's",
            "   width tolerance) and the priority weights ---- */",
            *consts,
            f"#define CBL_SLEW {1 if parts['slew'] else 0}",
            f"#define CBL_PRIMAL_TOL {parts['primal_tol']!r}",
            f"#define CBL_COMMAND(k) {command}",
            "",
            _CORE.read_text(encoding="utf-8"),
        ]
    )
    digest = hashlib.sha256(body.encode()).hexdigest()[:16]
    about = (mc.describe or type(model).__name__).replace("*/", "* /")
    header = f"""/* Generated by coilbench (allocator/emit_limits.py), parameters {digest}, double.
   Constrained commutation (the priority mode of allocator.Plan on DAQP) of:
   {about}
   Schedule: {sc.describe.replace("*/", "* /")}
   Peak box |i_k| <= d_k i_peak,k{"; R-L slew window with back-EMF, dt = " + repr(plan.dt) + " s" if parts["slew"] else ""}.
   cbl_init(ws) once (sets up DAQP's workspaces: the only allocation), then per sample
   cbl_step(ws, pose[{p}], w[{m}], nu[{m}] or NULL, prev[{n}] or NULL, cur[{n}], err[{m}], &iters):
   returns CB_OK (0), CB_OUTSIDE (1), CB_DOMAIN (4), CB_WRENCH_LIMITED (5),
   CB_SOLVER_FAILED (6), CB_UNREPRODUCED (7) or CB_NOT_READY (8); cur and err are
   written for 0 and 5 only. Not reentrant on one workspace: one workspace per thread. */
#ifndef CB_CONSTRAINED_H
#define CB_CONSTRAINED_H
#include "api.h" /* DAQP {DAQP_VERSION} (vendored: allocator/_vendor/daqp/include) */
#include "utils.h" /* daqp_update_ldp */
#ifndef CB_OK
#define CB_OK 0
#define CB_OUTSIDE 1
#define CB_DOMAIN 4
#endif
#define CB_WRENCH_LIMITED 5
#define CB_SOLVER_FAILED 6
#define CB_UNREPRODUCED 7
#define CB_NOT_READY 8
#define CBL_N {n}
#define CBL_M {m}
#define CBL_P {p}
#define CBL_A {a}
#define CBL_NMAX CBL_N /* coils in one problem: the active ones and any forced in */
#define CBL_NX (CBL_NMAX + CBL_M)
typedef struct {{
    DAQPWorkspace work;
    DAQPProblem qp;
    double H[CBL_NX * CBL_NX], f[CBL_NX], A[CBL_M * CBL_NX];
    double bu[CBL_NX + CBL_M], bl[CBL_NX + CBL_M], x[CBL_NX], lam[CBL_NX + CBL_M];
    int sense[CBL_NX + CBL_M];
    int rows, nx, nb, k, ready;
}} cbl_slot;
typedef struct {{
    cbl_slot e[CBL_M][CBL_NMAX]; /* equality QP of r rows, k coils: e[r - 1][k - 1] */
    cbl_slot l[CBL_NMAX];        /* stage 1 (lifted least squares) of k coils */
    int ready;
}} cbl_workspace;
int cbl_init(cbl_workspace *ws);
void cbl_free(cbl_workspace *ws);
int cbl_step(cbl_workspace *ws, const double pose[CBL_P], const double w[CBL_M],
             const double nu[CBL_M], const double prev[CBL_N], double cur[CBL_N],
             double err[CBL_M], long *iterations);
long cbl_run(cbl_workspace *ws, long count, const double *poses, const double *w,
             const double *nu, const double *prev0, double *cur, double *err, int *status,
             long *iterations);
int cbl_commands(const double cur[CBL_N], double cmd[CBL_N]);
#endif
"""
    source = (
        f"/* Generated by coilbench (allocator/emit_limits.py), parameters {digest}. */\n"
        "#include <float.h>\n#include <math.h>\n#include <string.h>\n"
        '#include "constrained.h"\n\n' + body
    )
    return ConstrainedSource(header, source, digest, n, m, p, a, bool(parts["slew"]))


# ---- the compiled wrapper (tests and timing) ---------------------------------------------
_HELPER = r"""/* coilbench's ctypes helpers of the constrained C (not part of the export). */
#define _POSIX_C_SOURCE 199309L
#include <stddef.h>
#include <time.h>
#include "constrained.h"

size_t cbl_workspace_size(void) { return sizeof(cbl_workspace); }

/* cbl_run with each cbl_step timed in ns: CLOCK_MONOTONIC (wall), or with cpu != 0
   CLOCK_THREAD_CPUTIME_ID (the thread's CPU time: preemption excluded) */
long cbl_time_run(cbl_workspace *ws, long count, const double *poses, const double *w,
                  const double *nu, const double *prev0, double *cur, double *err,
                  int *status, long *iterations, double *ns, int cpu)
{
    long s, failed = 0;
    const double *prev = prev0;
    struct timespec t0, t1;
    const clockid_t clk = cpu ? CLOCK_THREAD_CPUTIME_ID : CLOCK_MONOTONIC;
    for (s = 0; s < count; ++s) {
        clock_gettime(clk, &t0);
        status[s] = cbl_step(ws, poses + CBL_P * s, w + CBL_M * s,
                             nu == NULL ? NULL : nu + CBL_M * s, prev, cur + CBL_N * s,
                             err + CBL_M * s, iterations + s);
        clock_gettime(clk, &t1);
        ns[s] = (double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec);
        if (status[s] == CB_OK || status[s] == CB_WRENCH_LIMITED)
            prev = cur + CBL_N * s;
        else
            ++failed;
    }
    return failed;
}
"""


def _compiler() -> str:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    raise BackendNotFound(
        "no C compiler found (cc, gcc or clang): install one, e.g. `apt install gcc`, "
        "or set $CC; the constrained C is still written by generate_constrained"
    )


def _cache() -> Path:
    env = os.environ.get("COILBENCH_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "coilbench"


def write_sources(src: ConstrainedSource, folder: Path) -> list[Path]:
    """Write the header and source into ``folder``; returns their paths.

    Parameters
    ----------
    src : ConstrainedSource
        What :func:`generate_constrained` made.
    folder : Path
        Where to write them (created with its parents if missing; files of the same
        names are overwritten).

    Returns
    -------
    list of Path
        The header's path and the source's, in that order.
    """
    folder.mkdir(parents=True, exist_ok=True)
    h, c = folder / src.header_name, folder / src.source_name
    h.write_text(src.header, encoding="utf-8")
    c.write_text(src.source, encoding="utf-8")
    return [h, c]


def build_constrained(src: ConstrainedSource, *, daqp_dir: Path | str | None = None) -> Path:
    """Compile ``src`` with DAQP's sources into a shared library in the user cache.

    The generated file is compiled with :data:`FLAGS` (warnings are errors), DAQP's
    files with :data:`DAQP_FLAGS`, each with only its folder and DAQP's ``include/`` on
    the include path. Once per hash of the sources, flags and compiler.

    Parameters
    ----------
    src : ConstrainedSource
        What :func:`generate_constrained` made.
    daqp_dir : Path or str or None, optional
        DAQP's sources (:func:`daqp_sources`; None: the vendored copy).

    Returns
    -------
    Path
        The shared library, ``constrained_<hash>.so`` in the user cache
        (``$COILBENCH_CACHE``, else ``$XDG_CACHE_HOME/coilbench`` or
        ``~/.cache/coilbench``).

    Raises
    ------
    DaqpSourcesMissing
        DAQP's sources are missing (before the compiler is looked for).
    BackendNotFound
        No C compiler.
    ProblemError
        The compiler failed (its messages attached).
    """
    root = daqp_sources(daqp_dir)
    cc = _compiler()
    files = [(root / "src" / f).read_bytes() for f in _DAQP_FILES]
    key = hashlib.sha256(
        b"\0".join(
            [
                src.header.encode(),
                src.source.encode(),
                _HELPER.encode(),
                *files,
                " ".join(FLAGS + DAQP_FLAGS).encode(),
                cc.encode(),
            ]
        )
    ).hexdigest()[:20]
    lib = _cache() / f"constrained_{key}.so"
    if lib.exists():
        return lib
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        t = Path(tmp)
        objs = _objects(src, t, root, cc, [_HELPER])
        out = t / "lib.so"
        done = subprocess.run(
            [cc, "-shared", "-o", str(out), *objs, "-lm"], capture_output=True, text=True
        )
        if done.returncode != 0:
            raise ProblemError(f"constrained C: linking failed:\n{done.stderr[-4000:]}")
        os.replace(out, lib)
    return lib


def _daqp_objects(root: Path, cc: str) -> list[str]:
    """DAQP's object files (:data:`DAQP_FLAGS`), compiled once into the user cache."""
    texts = [(root / "src" / f).read_bytes() for f in _DAQP_FILES]
    texts += [p.read_bytes() for p in sorted((root / "include").glob("*.h"))]
    key = hashlib.sha256(
        b"\0".join([*texts, " ".join(DAQP_FLAGS).encode(), cc.encode()])
    ).hexdigest()[:20]
    folder = _cache() / f"daqp_{key}"
    objs = [folder / (Path(f).stem + ".o") for f in _DAQP_FILES]
    if all(o.exists() for o in objs):
        return [str(o) for o in objs]
    folder.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder.parent) as tmp:
        t = Path(tmp)
        for f in _DAQP_FILES:
            _compile(
                cc, root / "src" / f, t / (Path(f).stem + ".o"), DAQP_FLAGS, [root / "include"]
            )
        if not folder.exists():
            try:
                os.replace(t, folder)  # atomic: a concurrent build finds all objects or none
            except OSError:
                pass  # another process put its copy first
            else:
                t.mkdir()  # (the context manager removes its folder)
    return [str(o) for o in objs]


def _compile(cc: str, path: Path, obj: Path, flags: tuple[str, ...], inc: list[Path]) -> None:
    done = subprocess.run(
        [cc, *flags, *(f"-I{i}" for i in inc), "-c", str(path), "-o", str(obj)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        raise ProblemError(f"constrained C: {cc} failed on {path.name}:\n{done.stderr[-4000:]}")


def _objects(src: ConstrainedSource, t: Path, root: Path, cc: str, extra: list[str]) -> list[str]:
    """Compile the generated file and the ``extra`` C texts in ``t``; with DAQP's objects."""
    write_sources(src, t)
    paths = [t / src.source_name]
    for j, text in enumerate(extra):
        (t / f"extra{j}.c").write_text(text, encoding="utf-8")
        paths.append(t / f"extra{j}.c")
    objs = []
    for path in paths:
        obj = t / (path.stem + ".o")
        _compile(cc, path, obj, FLAGS, [t, root / "include"])
        objs.append(str(obj))
    return objs + _daqp_objects(root, cc)


_COUNTER = r"""/* counts the allocator calls of cbl_init and of cbl_run (linked with --wrap) */
#include <stdio.h>
#include <stdlib.h>
#include "constrained.h"
static long n_calls = 0;
void *__real_malloc(size_t s);
void *__real_calloc(size_t n, size_t s);
void *__real_realloc(void *p, size_t s);
void __real_free(void *p);
void *__wrap_malloc(size_t s) { ++n_calls; return __real_malloc(s); }
void *__wrap_calloc(size_t n, size_t s) { ++n_calls; return __real_calloc(n, s); }
void *__wrap_realloc(void *p, size_t s) { ++n_calls; return __real_realloc(p, s); }
void __wrap_free(void *p) { ++n_calls; __real_free(p); }
static cbl_workspace ws;
int main(int argc, char **argv)
{
    long k, a0, a_init, a_run, it_max = 0, s;
    double *buf, *cur, *err;
    int *status;
    long *iters;
    FILE *f;
    if (argc != 2 || (f = fopen(argv[1], "rb")) == NULL) return 2;
    if (fread(&k, sizeof k, 1, f) != 1) return 2;
    buf = __real_malloc(sizeof(double) * (size_t)k * (CBL_P + 2 * CBL_M) + sizeof(double) * CBL_N);
    cur = __real_malloc(sizeof(double) * (size_t)k * CBL_N);
    err = __real_malloc(sizeof(double) * (size_t)k * CBL_M);
    status = __real_malloc(sizeof(int) * (size_t)k);
    iters = __real_malloc(sizeof(long) * (size_t)k);
    if (fread(buf, sizeof(double), (size_t)k * (CBL_P + 2 * CBL_M) + CBL_N, f) !=
        (size_t)k * (CBL_P + 2 * CBL_M) + CBL_N) return 2;
    fclose(f);
    a0 = n_calls;
    if (cbl_init(&ws) != CB_OK) return 3;
    a_init = n_calls - a0;
    a0 = n_calls;
    cbl_run(&ws, k, buf, buf + k * CBL_P, buf + k * (CBL_P + CBL_M),
            buf + k * (CBL_P + 2 * CBL_M), cur, err, status, iters);
    a_run = n_calls - a0;
    for (s = 0; s < k; ++s)
        if (iters[s] > it_max) it_max = iters[s];
    printf("%ld %ld %ld\n", a_init, a_run, it_max);
    cbl_free(&ws);
    return 0;
}
"""


def count_allocations(
    src: ConstrainedSource,
    wrenches: FloatArray,
    poses: FloatArray,
    velocities: FloatArray,
    previous: FloatArray,
    *,
    daqp_dir: Path | str | None = None,
) -> dict[str, int] | None:
    """Allocator calls of ``cbl_init`` and of a ``cbl_run`` over the samples given.

    Links a small program whose ``malloc``/``calloc``/``realloc``/``free`` are wrapped
    by the GNU linker (``-Wl,--wrap=...``, no LD_PRELOAD): every call from DAQP or the
    generated code is counted.

    Parameters
    ----------
    src : ConstrainedSource
        What :func:`generate_constrained` made.
    wrenches : ndarray, shape (k, m)
        The demanded wrenches [N, N·m].
    poses : ndarray, shape (k, p)
        The poses (SI: m, rad).
    velocities : ndarray, shape (k, m)
        The twists for the back-EMF :math:`\\Gamma^\\top\\nu` [m/s, rad/s].
    previous : ndarray, shape (n,)
        The currents before the first sample [A].
    daqp_dir : Path or str or None, optional
        DAQP's sources (:func:`daqp_sources`; None: the vendored copy).

    Returns
    -------
    dict of str to int, or None
        ``{"init": ..., "run": ..., "max_iterations": ...}``: the allocator calls of
        ``cbl_init``, those of the ``cbl_run`` over the k samples, and the most DAQP
        iterations of one sample; None where the program does not link (a linker
        without ``--wrap``: not GNU ld).

    Raises
    ------
    DaqpSourcesMissing
        DAQP's sources are missing.
    BackendNotFound
        No C compiler.
    ProblemError
        A compile step failed, or the counting program exited with an error.
    """
    root = daqp_sources(daqp_dir)
    cc = _compiler()
    k = int(np.asarray(wrenches).shape[0])
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        objs = _objects(src, t, root, cc, [])
        main = t / "counter.c"
        main.write_text(_COUNTER, encoding="utf-8")
        exe = t / "counter"
        wrap = ",".join(f"--wrap={f}" for f in ("malloc", "calloc", "realloc", "free"))
        done = subprocess.run(
            [
                cc,
                "-std=c99",
                "-O2",
                f"-I{t}",
                f"-I{root / 'include'}",
                str(main),
                *objs,
                f"-Wl,{wrap}",
                "-lm",
                "-o",
                str(exe),
            ],
            capture_output=True,
            text=True,
        )
        if done.returncode != 0:
            return None
        data = t / "samples.bin"
        with open(data, "wb") as f:
            f.write(np.int64(k).tobytes())
            for a in (poses, wrenches, velocities):
                f.write(np.ascontiguousarray(a, dtype=np.float64).tobytes())
            f.write(np.ascontiguousarray(previous, dtype=np.float64).tobytes())
        res = subprocess.run([str(exe), str(data)], capture_output=True, text=True, timeout=600)
        if res.returncode != 0:
            raise ProblemError(f"constrained C: the allocation counter exited {res.returncode}")
        a_init, a_run, it_max = (int(v) for v in res.stdout.split())
    return {"init": a_init, "run": a_run, "max_iterations": it_max}


_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)
_L = ctypes.POINTER(ctypes.c_long)


def _flat(v: object) -> np.ndarray:
    """``v`` as one row (1, size) of float64 (its shape is checked by the caller)."""
    return np.asarray(v, dtype=np.float64).reshape(1, -1)


def _ptr(a: np.ndarray | None, kind: type = _D) -> object:
    return None if a is None else a.ctypes.data_as(kind)


class CompiledConstrained:
    """The compiled constrained step of a plan (:func:`generate_constrained`), via ctypes.

    For tests and timing: one workspace (set up at construction) per object, so one
    object per thread. ``run`` carries the previous currents from sample to sample as
    :meth:`allocator.Plan.step` does (a sample with code 0 or 5 becomes the previous one).

    Parameters
    ----------
    plan : Plan
        A plan :func:`generate_constrained` accepts.
    daqp_dir : Path or str or None, optional
        DAQP's sources (:func:`daqp_sources`; None: the vendored copy).

    Raises
    ------
    ProblemError, UnsupportedLimit
        The plan has an option the C does not carry, the compiler failed, or
        ``cbl_init`` refused a workspace.
    DaqpSourcesMissing, BackendNotFound
        DAQP's sources are missing, or there is no C compiler.
    """

    def __init__(self, plan: object, *, daqp_dir: Path | str | None = None) -> None:
        self.source = generate_constrained(plan)
        self.library = build_constrained(self.source, daqp_dir=daqp_dir)
        lib = ctypes.CDLL(str(self.library))
        lib.cbl_workspace_size.restype = ctypes.c_size_t
        lib.cbl_init.argtypes = [ctypes.c_void_p]
        lib.cbl_free.argtypes = [ctypes.c_void_p]
        lib.cbl_step.argtypes = [ctypes.c_void_p, _D, _D, _D, _D, _D, _D, _L]
        run_args: list[Any] = [ctypes.c_void_p, ctypes.c_long, _D, _D, _D, _D, _D, _D, _I, _L]
        lib.cbl_run.argtypes = run_args
        lib.cbl_run.restype = ctypes.c_long
        lib.cbl_time_run.argtypes = [*run_args, _D, ctypes.c_int]
        lib.cbl_time_run.restype = ctypes.c_long
        self._lib = lib
        self._ws = ctypes.create_string_buffer(int(lib.cbl_workspace_size()))
        if lib.cbl_init(self._ws) != 0:
            raise ProblemError("constrained C: cbl_init failed (DAQP's setup refused a workspace)")
        self.n_coils, self.n_dof, self.pose_size = (
            self.source.n_coils,
            self.source.n_dof,
            self.source.pose_size,
        )

    def __del__(self) -> None:
        lib = getattr(self, "_lib", None)
        if lib is not None:
            lib.cbl_free(self._ws)

    def _rows(self, v: object, k: int, width: int, name: str) -> np.ndarray:
        a = np.ascontiguousarray(np.asarray(v, dtype=np.float64))
        if a.shape != (k, width):
            raise ProblemError(f"{name}: expected shape ({k}, {width}), got {a.shape}")
        return a

    def step(
        self, wrench: object, pose: object, velocity: object = None, previous: object = None
    ) -> tuple[int, FloatArray, FloatArray, int]:
        """One ``cbl_step``: (code, currents (n,), shortfall Γi − w (m,), DAQP iterations).

        Currents and shortfall are NaN unless the code is 0 or 5.

        Parameters
        ----------
        wrench : array_like, shape (m,)
            The demanded wrench [N, N·m].
        pose : array_like, shape (p,)
            The pose (SI: m, rad).
        velocity : array_like, shape (m,), optional
            The twist for the back-EMF :math:`\\Gamma^\\top\\nu` [m/s, rad/s]; None: 0.
        previous : array_like, shape (n,), optional
            The previous currents [A] of the slew window; None: no window this sample.

        Returns
        -------
        code : int
            The return code (:data:`CONSTRAINED_CODES`).
        currents : ndarray, shape (n,)
            The currents [A].
        shortfall : ndarray, shape (m,)
            :math:`\\Gamma i - w` [N, N·m].
        iterations : int
            DAQP's iterations.

        Raises
        ------
        ProblemError
            An argument of the wrong size, named.
        """
        n, m, p = self.n_coils, self.n_dof, self.pose_size
        w = self._rows(_flat(wrench), 1, m, "wrench")[0]
        pv = self._rows(_flat(pose), 1, p, "pose")[0]
        nu = None if velocity is None else self._rows(_flat(velocity), 1, m, "velocity")[0]
        prev = None if previous is None else self._rows(_flat(previous), 1, n, "previous")[0]
        cur, err = np.full(n, np.nan), np.full(m, np.nan)
        it = ctypes.c_long(0)
        code = self._lib.cbl_step(
            self._ws,
            _ptr(pv),
            _ptr(w),
            _ptr(nu),
            _ptr(prev),
            _ptr(cur),
            _ptr(err),
            ctypes.byref(it),
        )
        return int(code), cur, err, int(it.value)

    def run(
        self,
        wrenches: object,
        poses: object,
        velocities: object = None,
        previous: object = None,
        *,
        timed: bool = False,
        cpu: bool = False,
    ) -> tuple[FloatArray, FloatArray, IntArray, IntArray, FloatArray | None]:
        """``cbl_run`` over k samples: currents (k, n), shortfalls (k, m), codes (k,),
        DAQP iterations (k,) and, with ``timed``, each step's time [ns] (else None):
        wall time (``CLOCK_MONOTONIC``), or with ``cpu`` the thread's CPU time
        (``CLOCK_THREAD_CPUTIME_ID``: preemption excluded, each read a system call).

        Parameters
        ----------
        wrenches : array_like, shape (k, m)
            The demanded wrenches [N, N·m].
        poses : array_like, shape (k, p)
            The poses (SI: m, rad).
        velocities : array_like, shape (k, m), optional
            The twists for the back-EMF [m/s, rad/s]; None: 0.
        previous : array_like, shape (n,), optional
            The currents before the first sample [A]; None: no window on it.
        timed : bool, optional
            Time each step (``cbl_time_run``).
        cpu : bool, optional
            With ``timed``: thread CPU time instead of wall time.

        Returns
        -------
        currents : ndarray, shape (k, n)
            The currents [A] (NaN where the code is not 0 or 5).
        shortfalls : ndarray, shape (k, m)
            :math:`\\Gamma i - w` [N, N·m] (NaN where the code is not 0 or 5).
        codes : ndarray of int, shape (k,)
            The return codes (:data:`CONSTRAINED_CODES`).
        iterations : ndarray of int, shape (k,)
            DAQP's iterations per sample.
        times : ndarray, shape (k,), or None
            Each step's time [ns] with ``timed``, else None.

        Raises
        ------
        ProblemError
            An argument of the wrong shape, named.
        """
        w = np.ascontiguousarray(np.asarray(wrenches, dtype=np.float64))
        if w.ndim != 2 or w.shape[1] != self.n_dof:
            raise ProblemError(f"wrenches: expected shape (k, {self.n_dof}), got {w.shape}")
        k = w.shape[0]
        pv = self._rows(poses, k, self.pose_size, "poses")
        nu = None if velocities is None else self._rows(velocities, k, self.n_dof, "velocities")
        prev = None
        if previous is not None:
            prev = self._rows(_flat(previous), 1, self.n_coils, "previous")[0]
        cur = np.full((k, self.n_coils), np.nan)
        err = np.full((k, self.n_dof), np.nan)
        status = np.zeros(k, dtype=np.intc)
        iters = np.zeros(k, dtype=np.int_)
        args = [
            self._ws,
            k,
            _ptr(pv),
            _ptr(w),
            _ptr(nu),
            _ptr(prev),
            _ptr(cur),
            _ptr(err),
            _ptr(status, _I),
            _ptr(iters, _L),
        ]
        ns = None
        if timed:
            ns = np.zeros(k)
            self._lib.cbl_time_run(*args, _ptr(ns), int(cpu))
        else:
            self._lib.cbl_run(*args)
        return cur, err, status.astype(np.int64), iters.astype(np.int64), ns
