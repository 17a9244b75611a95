"""The C template of the constrained commutation (:mod:`allocator.emit_limits`).

Its constants and return codes, DAQP's vendored sources (:func:`daqp_sources`), the
generated text (:class:`ConstrainedSource`) and :func:`generate_constrained`, which writes
it from a :class:`~allocator.Plan`. Import them from :mod:`allocator.emit_limits`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .emit import CTarget, EmittableModel, ModelC, ScheduleC, schedule_c
from .errors import BackendNotFound, ProblemError, UnsupportedLimit

if TYPE_CHECKING:
    from .plan import Plan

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


def _body_c(plan: Plan, parts: dict[str, object], mc: ModelC, sc: ScheduleC, p: int, a: int) -> str:
    """The body of the constrained source: the model's and the schedule's C, the
    amplifier's constants and the priority weights, and the constrained core
    (``_c/constrained_core.c``)."""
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
    return "\n".join(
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


def _header_c(
    digest: str,
    about: str,
    describe: str,
    dt: object,
    slew: bool,
    n: int,
    m: int,
    p: int,
    a: int,
) -> str:
    """The text of ``constrained.h``: the sizes, the return codes, the workspace and the
    prototypes of ``cbl_init``, ``cbl_step``, ``cbl_run`` and ``cbl_commands``."""
    return f"""/* Generated by coilbench (allocator/emit_limits.py), parameters {digest}, double.
   Constrained commutation (the priority mode of allocator.Plan on DAQP) of:
   {about}
   Schedule: {describe.replace("*/", "* /")}
   Peak box |i_k| <= d_k i_peak,k{"; R-L slew window with back-EMF, dt = " + repr(dt) + " s" if slew else ""}.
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
    body = _body_c(plan, parts, mc, sc, p, a)
    digest = hashlib.sha256(body.encode()).hexdigest()[:16]
    about = (mc.describe or type(model).__name__).replace("*/", "* /")
    header = _header_c(digest, about, sc.describe, plan.dt, bool(parts["slew"]), n, m, p, a)
    source = (
        f"/* Generated by coilbench (allocator/emit_limits.py), parameters {digest}. */\n"
        "#include <float.h>\n#include <math.h>\n#include <string.h>\n"
        '#include "constrained.h"\n\n' + body
    )
    return ConstrainedSource(header, source, digest, n, m, p, a, bool(parts["slew"]))
