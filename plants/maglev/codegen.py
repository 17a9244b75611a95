"""Generated C99 for the maglev actuator's exact closed-form commutation.

One function per scheme, straight-line code from the same parameters as the numpy path:

    pose → α and the active coils (eqs. 7-9) → the raised-cosine weights (eqs. 13-15)
         → Γ of the active coils (eqs. 3-6, :meth:`MaglevModel._columns` on the geometry
           of :mod:`plants.maglev.geometry`) → Gram ΓDΓᵀ and its 3 × 3 cofactor solve
         → currents of all coils (eq. 16) → the peak check → the amplifier correction.

The C beside the numpy formula is a template (:data:`_GAMMA_C` is
``MaglevModel._columns``, :data:`_WEIGHTS_C` is ``CommutationScheme._edges``, the solve
is ``closed_form._cofactor3`` with its singularity test); tests compile it and compare it
with :meth:`allocator.Plan.run` on 10⁵ random poses.

Parameters are **baked in as constants** (``static const`` arrays and literal
``#define``s): the pitch, the force constants, the coil centres (nominal or calibrated)
and the correction. A commutation is exported for one calibration, the compiler folds the
constants, and on a microcontroller the tables sit in flash; a new calibration is a new
export (the header carries a hash of its parameters). Return codes: ``CB_OK`` 0,
``CB_OUTSIDE`` 1 (px outside the stroke), ``CB_PEAK`` 2 (a current above the peak),
``CB_SINGULAR`` 3 (ΓDΓᵀ numerically singular), ``CB_DOMAIN`` 4 (a non-finite input, or a
pose outside the model's domain, :func:`domain`: the clearance bounds, where the field
falls below the model's floor on Γ, and the angle), checked in that order: ``CB_DOMAIN``
before ``CB_OUTSIDE``. On any code but 0 the output is left untouched;
nothing is clipped. No dynamic allocation, no recursion, no global mutable state, fixed
loop bounds; ``double`` and ``float`` variants.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from allocator import CommutationScheme
from allocator.arrays import FloatArray
from allocator.backends.closed_form import SINGULARITY_RATIO
from allocator.errors import ProblemError

__all__ = ["RETURN_CODES", "CDomain", "CSource", "domain", "generate"]

#: Return codes of the generated functions.
RETURN_CODES = {0: "CB_OK", 1: "CB_OUTSIDE", 2: "CB_PEAK", 3: "CB_SINGULAR", 4: "CB_DOMAIN"}

_MATH = {
    "double": {"sin": "sin", "cos": "cos", "exp": "exp", "floor": "floor", "fabs": "fabs"},
    "float": {"sin": "sinf", "cos": "cosf", "exp": "expf", "floor": "floorf", "fabs": "fabsf"},
}


@dataclass(frozen=True)
class CSource:
    """A generated header and source: ``header``, ``source``, the function names."""

    header: str
    source: str
    functions: dict[int, str]
    batch_functions: dict[int, str]
    real: str
    digest: str
    #: The pose domain baked into the C (:func:`domain`).
    domain: CDomain = field(default_factory=lambda: CDomain())


@dataclass(frozen=True)
class CDomain:
    """The pose domain the generated C enforces (``CB_DOMAIN`` outside it).

    ``min_clearance < pz <= max_clearance`` [m], ``|theta| <= max_theta`` [rad],
    ``px_min <= px <= px_max`` [m], every input finite. Infinite bounds are not emitted.
    """

    min_clearance: float = 0.0
    max_clearance: float = math.inf
    max_theta: float = math.inf
    px_min: float = -math.inf
    px_max: float = math.inf

    @property
    def ordered(self) -> bool:
        """Whether the bounds are ordered and not NaN."""
        return bool(
            self.min_clearance < self.max_clearance
            and self.max_theta > 0
            and self.px_min < self.px_max
        )


def domain(model: Any) -> CDomain:
    """The pose domain the C enforces, read from the model.

    The model's ``domain`` (a :class:`~plants.maglev.model.PoseDomain`: ``pz`` bounds,
    ``theta_max``, ``px`` bounds) where it has one: the same rule as its Python path, so
    a pose the Python path refuses with :class:`~allocator.OutOfDomain` is ``CB_DOMAIN``.
    Without one: ``pz > 0``, the model's ``max_clearance`` [m] if it states one (else no
    upper bound), and ``|θ| <= model.max_theta``.
    """
    dom = getattr(model, "domain", None)
    if dom is not None and hasattr(dom, "pz") and hasattr(dom, "theta_max"):
        lo, hi = (float(v) for v in dom.pz)
        px = tuple(float(v) for v in getattr(dom, "px", (-math.inf, math.inf)))
        out = CDomain(lo, hi, float(dom.theta_max), px[0], px[1])
    else:
        zmax = getattr(model, "max_clearance", None)
        out = CDomain(0.0, math.inf if zmax is None else float(zmax), float(model.max_theta))
    if not out.ordered or math.isnan(out.min_clearance):
        raise ProblemError(
            f"model: its domain must have ordered bounds and max_theta > 0, got {out}"
        )
    return out


def _lit(v: float, real: str) -> str:
    s = f"{float(v):.17g}"
    if "e" not in s and "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s + ("f" if real == "float" else "")


def _array(name: str, values: FloatArray, real: str) -> str:
    body = ", ".join(_lit(v, real) for v in values)
    return f"static const {real} {name}[{values.size}] = {{{body}}};"


def _function(
    model: Any,
    scheme: CommutationScheme,
    prefix: str,
    real: str,
    peak: float,
    correction: tuple[FloatArray, FloatArray] | None,
) -> str:
    """The C of one scheme (see the module docstring)."""
    m = _MATH[real]
    lit = lambda v: _lit(v, real)  # noqa: E731
    n, a = model.n_coils, scheme.n_active
    lo, hi = scheme.stroke
    alphas = scheme.alphas
    off = scheme.first_coil(0)
    corr = ""
    if correction is not None:
        corr = (
            _array(f"{prefix}_gain", np.asarray(correction[0], dtype=np.float64), real)
            + "\n"
            + _array(f"{prefix}_offset", np.asarray(correction[1], dtype=np.float64), real)
            + "\n"
        )
        out_expr = f"(cur[k] - {prefix}_offset[k]) / {prefix}_gain[k]"
    else:
        out_expr = "cur[k]"
    gamma = _gamma_c(model, prefix, real, a)
    dom = domain(model)
    big = lit(float(np.finfo(np.float32 if real == "float" else np.float64).max))
    tests = [f"!(z > {lit(dom.min_clearance)})"]
    words = [f"{dom.min_clearance!r} < pz"]
    if math.isfinite(dom.max_clearance):
        tests.append(f"!(z <= {lit(dom.max_clearance)})")
        words[0] += f" <= {dom.max_clearance!r} m"
    tests.append(f"!({m['fabs']}(th) <= {lit(dom.max_theta)})")
    words.append(f"|theta| <= {dom.max_theta!r}")
    if math.isfinite(dom.px_min):
        tests.append(f"!(x >= {lit(dom.px_min)})")
    if math.isfinite(dom.px_max):
        tests.append(f"!(x <= {lit(dom.px_max)})")
    if math.isfinite(dom.px_min) or math.isfinite(dom.px_max):
        words.append(f"{dom.px_min!r} <= px <= {dom.px_max!r}")
    domain_test = " || ".join(tests)
    domain_words = ", ".join(words)
    quad = _quad_array(model, prefix, real) if model._periodic else ""
    return f"""
/* ---- {a} active coils: stroke [{lo!r}, {hi!r}] m ---- */
{quad}
{_array(f"{prefix}_centre", np.asarray(model.coil_centres), real)}
{corr}
/* eq. 16 of one sample: the currents of all coils and the wrench error Γi − w */
static int {prefix}_core(const {real} pose[3], const {real} w[3], {real} cur[{n}], {real} err[3])
{{
    const {real} x = pose[0], z = pose[1], th = pose[2];
    {real} gx[{a}], gz[{a}], gt[{a}], d[{a}], i[{a}];
    {real} m00 = 0, m01 = 0, m02 = 0, m11 = 0, m12 = 0, m22 = 0;
    {real} c00, c01, c02, c11, c12, c22, det, prod, l0, l1, l2, r, cw, q;
    int alpha, first, j, k;
    /* the model's domain (CB_DOMAIN): every input finite (NaN fails each comparison),
       {domain_words}; then the scheme's stroke (CB_OUTSIDE) */
    if (!({m["fabs"]}(x) <= {big}) || !({m["fabs"]}(z) <= {big}) || !({m["fabs"]}(th) <= {big})
        || !({m["fabs"]}(w[0]) <= {big}) || !({m["fabs"]}(w[1]) <= {big})
        || !({m["fabs"]}(w[2]) <= {big}))
        return CB_DOMAIN;
    if ({domain_test}) return CB_DOMAIN;
    if (!(x >= {lit(lo)} && x <= {lit(hi)})) return CB_OUTSIDE;
    /* the window alpha, clamped: the last window owns the stroke's end (eqs. 7-9) */
    q = (x - {lit(scheme.r_min)}) / {lit(scheme.pitch)};
    alpha = (int)q;  /* floor of a finite q, without the libm call */
    if (q < ({real})alpha) alpha -= 1;
    if (alpha < {alphas[0]}) alpha = {alphas[0]};
    if (alpha > {alphas[-1]}) alpha = {alphas[-1]};
    first = alpha + {off};
    /* raised-cosine weights of the outer coils (eqs. 13-15) */
    r = x - ({real})alpha * {lit(scheme.pitch)};
    cw = {m["cos"]}({lit(math.pi / scheme.pitch)} * (r - {lit(scheme.r_min)}));
    for (j = 0; j < {a}; ++j) d[j] = 1;
    d[0] = {lit(0.5)} + {lit(0.5)} * cw;
    d[{a - 1}] = {lit(0.5)} - {lit(0.5)} * cw;
    /* Γ of the active coils (eqs. 3-6 on the rigid-body geometry) */
{gamma}
    /* Gram matrix Γ D Γᵀ and its cofactor solve (eq. 16) */
    for (j = 0; j < {a}; ++j) {{
        const {real} dgx = d[j] * gx[j], dgz = d[j] * gz[j], dgt = d[j] * gt[j];
        m00 += dgx * gx[j]; m01 += dgx * gz[j]; m02 += dgx * gt[j];
        m11 += dgz * gz[j]; m12 += dgz * gt[j]; m22 += dgt * gt[j];
    }}
    c00 = m11 * m22 - m12 * m12;
    c01 = m02 * m12 - m01 * m22;
    c02 = m01 * m12 - m02 * m11;
    det = m00 * c00 + m01 * c01 + m02 * c02;
    prod = m00 * m11 * m22;
    if (!(prod > 0) || !(det / prod > {lit(SINGULARITY_RATIO)})) return CB_SINGULAR;
    c11 = m00 * m22 - m02 * m02;
    c12 = m01 * m02 - m00 * m12;
    c22 = m00 * m11 - m01 * m01;
    l0 = (c00 * w[0] + c01 * w[1] + c02 * w[2]) / det;
    l1 = (c01 * w[0] + c11 * w[1] + c12 * w[2]) / det;
    l2 = (c02 * w[0] + c12 * w[1] + c22 * w[2]) / det;
    for (j = 0; j < {a}; ++j) i[j] = d[j] * (gx[j] * l0 + gz[j] * l1 + gt[j] * l2);
    err[0] = -w[0];
    err[1] = -w[1];
    err[2] = -w[2];
    for (j = 0; j < {a}; ++j) {{
        err[0] += gx[j] * i[j];
        err[1] += gz[j] * i[j];
        err[2] += gt[j] * i[j];
    }}
    for (k = 0; k < {n}; ++k) cur[k] = 0;
    for (j = 0; j < {a}; ++j) cur[first + j] = i[j];
    return CB_OK;
}}

int {prefix}_commutate(const {real} pose[3], const {real} w[3], {real} cmd[{n}])
{{
    {real} cur[{n}], err[3];
    int k, rc = {prefix}_core(pose, w, cur, err);
    if (rc != CB_OK) return rc;
    for (k = 0; k < {n}; ++k)
        if (!({m["fabs"]}(cur[k]) <= {lit(peak)})) return CB_PEAK;
    for (k = 0; k < {n}; ++k) cmd[k] = {out_expr};
    return CB_OK;
}}

int {prefix}_commutate_batch(long count, const {real} *poses, const {real} *w, {real} *cmd,
                             int *status)
{{
    long s;
    int failed = 0;
    for (s = 0; s < count; ++s) {{
        status[s] = {prefix}_commutate(poses + 3 * s, w + 3 * s, cmd + {n} * s);
        failed += status[s] != CB_OK;
    }}
    return failed;
}}

/* the engine's batch (allocator.Plan.run): currents before any correction, no peak check,
   the wrench error, a code per sample */
int {prefix}_run(long count, const {real} *poses, const {real} *w, {real} *cur, {real} *err,
                 int *status)
{{
    long s;
    int failed = 0;
    for (s = 0; s < count; ++s) {{
        status[s] = {prefix}_core(poses + 3 * s, w + 3 * s, cur + {n} * s, err + 3 * s);
        failed += status[s] != CB_OK;
    }}
    return failed;
}}
"""


def _quad_array(model: Any, prefix: str, real: str) -> str:
    """Per coil, Fx and Fz per ampere in terms of (sin φ, cos φ) (MaglevModel._quad)."""
    q = np.stack(model._quad, axis=1)  # (n, 4): Fx from sin, Fx from cos, Fz from sin, cos
    return _array(f"{prefix}_quad", q.reshape(-1), real)


def _gamma_c(model: Any, prefix: str, real: str, a: int) -> str:
    """Γ of the active coils in C: the general formula, and at θ = 0 with nominal centres
    the two-trig form of :meth:`MaglevModel.effectiveness` (the same expressions)."""
    p = model.params
    m = _MATH[real]
    f, h, lam = float(p.force_depth), float(p.com_height), float(p.lam)
    kph, kx, kz = math.pi / p.tau_n, float(p.k_x), float(p.k_z)
    lit = lambda v: _lit(v, real)  # noqa: E731
    general = f"""        {real} ct = {m["cos"]}(th), st = {m["sin"]}(th);
        for (j = 0; j < {a}; ++j) {{
            const {real} c = {prefix}_centre[first + j];
            const {real} dx = c - x, depth = z + {lit(f)};
            const {real} u = ct * dx + st * depth, gap = ct * depth - st * dx - {lit(f)};
            const {real} decay = {m["exp"]}({lit(-lam)} * gap), phase = {lit(kph)} * u;
            const {real} ftx = {lit(-kx)} * decay * {m["sin"]}(phase);
            const {real} ftz = {lit(kz)} * decay * {m["cos"]}(phase);
            gx[j] = ct * ftx + st * ftz;
            gz[j] = ct * ftz - st * ftx;
            gt[j] = ({lit(-f)} - (z + ct * {lit(h)})) * gx[j] - (c - (x + st * {lit(h)})) * gz[j];
        }}"""
    if not model._periodic:
        return f"    {{\n{general}\n    }}"
    c0 = float(model.coil_centres[0])
    return f"""    if (th == 0) {{  /* nominal centres 270° apart: two trigonometric functions */
        const {real} amp = {m["exp"]}({lit(-lam)} * z), phi = {lit(kph)} * (x - {lit(c0)});
        const {real} s_ = amp * {m["sin"]}(phi), c_ = amp * {m["cos"]}(phi);
        for (j = 0; j < {a}; ++j) {{
            const {real} *q = {prefix}_quad + 4 * (first + j);
            const {real} c = {prefix}_centre[first + j];
            gx[j] = q[0] * s_ + q[1] * c_;
            gz[j] = q[2] * s_ + q[3] * c_;
            gt[j] = (x - c) * gz[j] - ({lit(f)} + z + {lit(h)}) * gx[j];
        }}
    }} else {{
{general}
    }}"""


def generate(
    model: Any,
    schemes: list[CommutationScheme],
    *,
    peak: float,
    correction: tuple[FloatArray, FloatArray] | None = None,
    real: str = "double",
) -> CSource:
    """The header and source of ``schemes`` on ``model`` (one function pair per scheme).

    ``peak`` [A] bounds every current (``CB_PEAK`` above it); ``correction`` is
    ``(gain, offset)`` per coil, commands = (i − offset) / gain.
    """
    if not all(hasattr(model, a) for a in ("params", "coil_centres", "_quad", "max_theta")):
        raise ProblemError(f"model: expected a MaglevModel, got {type(model).__name__}")
    domain(model)
    if not isinstance(real, str) or real not in _MATH:
        raise ProblemError(f"real: expected 'double' or 'float', got {real!r}")
    if (
        isinstance(peak, bool)
        or not isinstance(peak, int | float | np.integer | np.floating)
        or not (math.isfinite(peak) and peak > 0)
    ):
        raise ProblemError(f"peak: must be a finite number > 0 [A], got {peak!r}")
    if isinstance(schemes, CommutationScheme) or not isinstance(schemes, list | tuple):
        raise ProblemError(f"schemes: expected a list of CommutationScheme, got {schemes!r:.80}")
    if not schemes:
        raise ProblemError("schemes: expected at least one scheme, got an empty list")
    if correction is not None:
        if isinstance(correction, str) or len(correction) != 2:
            raise ProblemError(f"correction: expected (gain, offset), got {correction!r:.80}")
        gain, offset = (np.asarray(v) for v in correction)
        if gain.dtype.kind not in "iuf" or offset.dtype.kind not in "iuf":
            raise ProblemError(
                f"correction: gain and offset must be real numbers, got {gain.dtype}, "
                f"{offset.dtype}"
            )
        if gain.shape != (model.n_coils,) or offset.shape != (model.n_coils,):
            raise ProblemError(f"correction: expected ({model.n_coils},) gain and offset")
        with np.errstate(divide="ignore", over="ignore"):
            inv = 1.0 / gain
        if not (np.isfinite(gain).all() and np.isfinite(offset).all() and (gain > 0).all()):
            raise ProblemError("correction: gains must be finite and > 0, offsets finite")
        if not np.isfinite(inv).all():
            raise ProblemError(
                f"correction: gains must have a finite reciprocal, got {gain[~np.isfinite(inv)]}"
            )
        gain, offset = gain.astype(np.float64), offset.astype(np.float64)
        correction = (gain, offset)
    sfx = "_f" if real == "float" else ""
    funcs, batch, parts = {}, {}, []
    for j, sch in enumerate(schemes):
        if not isinstance(sch, CommutationScheme) or sch.n_coils != model.n_coils:
            raise ProblemError(
                f"schemes[{j}]: expected a CommutationScheme of {model.n_coils} coils, got "
                f"{sch!r:.80}"
            )
        if sch.n_active in funcs:
            raise ProblemError(
                f"schemes[{j}]: the {sch.n_active}-coil scheme is given twice (each scheme "
                "names its C functions cb<n>_...)"
            )
        if sch.axis != 0 or sch.pitch != model.params.coil_pitch:
            raise ProblemError(
                f"schemes[{j}]: expected the model's raised-cosine scheme along px at its coil "
                f"pitch, got axis {sch.axis}, pitch {sch.pitch}"
            )
        prefix = f"cb{sch.n_active}{sfx}"
        funcs[sch.n_active] = f"{prefix}_commutate"
        batch[sch.n_active] = f"{prefix}_commutate_batch"
        parts.append(_function(model, sch, prefix, real, peak, correction))
    body = "".join(parts)
    digest = hashlib.sha256(body.encode()).hexdigest()[:16]
    guard = f"CB_COMMUTATION{sfx.upper()}_H"
    decls = "\n".join(
        f"int {funcs[k]}(const {real} pose[3], const {real} w[3], {real} cmd[{model.n_coils}]);\n"
        f"int {batch[k]}(long count, const {real} *poses, const {real} *w, {real} *cmd, "
        "int *status);\n"
        f"int {funcs[k].replace('_commutate', '_run')}(long count, const {real} *poses, "
        f"const {real} *w, {real} *cur, {real} *err, int *status);"
        for k in funcs
    )
    header = f"""/* Generated by coilbench (plants/maglev/codegen.py), parameters {digest}.
   Exact closed-form commutation of the maglev actuator (seed 000, eq. 16), {real}.
   pose = (px [m], pz [m], theta [rad]), w = (Fx [N], Fz [N], Ty [N m]),
   cmd = the {model.n_coils} amplifier commands [A]. Returns CB_OK (0), CB_OUTSIDE (1),
   CB_PEAK (2), CB_SINGULAR (3) or CB_DOMAIN (4); cmd is untouched unless CB_OK. */
#ifndef {guard}
#define {guard}
#define CB_OK 0
#define CB_OUTSIDE 1
#define CB_PEAK 2
#define CB_SINGULAR 3
#define CB_DOMAIN 4
#define CB_N_COILS {model.n_coils}
{decls}
#endif
"""
    source = (
        f"/* Generated by coilbench (plants/maglev/codegen.py), parameters {digest}. */\n"
        f'#include <math.h>\n#include "commutation{sfx}.h"\n' + body
    )
    return CSource(header, source, funcs, batch, real, digest, domain(model))
