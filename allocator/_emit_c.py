"""The C text of the closed-form export (:mod:`allocator.emit`).

:class:`CTarget` (where emitted C goes: its real type and prefix, literals and arrays),
:class:`ModelC` and :class:`ScheduleC` (the C an emitter returns), and the text of one
scheme's functions: the eq. 16 core (Gram matrix, its Cholesky solve, the currents and
the wrench error) and the entry points ``<p>_commutate``, ``<p>_commutate_batch`` and
``<p>_run``. Import the classes from :mod:`allocator.emit`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .backends.closed_form import SINGULARITY_RATIO
from .errors import ProblemError

__all__ = ["CTarget", "ModelC", "ScheduleC"]

_MATH = ("sin", "cos", "exp", "floor", "fabs", "sqrt", "log")


@dataclass(frozen=True)
class CTarget:
    """Where emitted C goes: the real type and the prefix of the emitter's symbols.

    Attributes
    ----------
    real
        ``"double"`` or ``"float"``: the C type of every real number.
    prefix
        The prefix every file-scope name the emitter declares must start with (e.g.
        ``cb_model`` or ``cb_model_f``), so that emitted parts never collide.
    """

    real: str
    prefix: str

    def __post_init__(self) -> None:
        if self.real not in ("double", "float"):
            raise ProblemError(f"real: expected 'double' or 'float', got {self.real!r}")

    def lit(self, v: float) -> str:
        """A C literal of ``v`` that round-trips (``%.17g``; ``f``-suffixed in float).

        Parameters
        ----------
        v : float
            A finite value.

        Returns
        -------
        str

        Raises
        ------
        ProblemError
            ``v`` is not finite.
        """
        s = f"{float(v):.17g}"
        if not math.isfinite(float(v)):
            raise ProblemError(f"C literal: {v!r} is not finite")
        if "e" not in s and "." not in s:
            s += ".0"
        return s + ("f" if self.real == "float" else "")

    def array(self, name: str, values: object) -> str:
        """``static const real name[size] = {...};`` of ``values`` (flattened), each the
        shortest literal that round-trips (Python's ``repr``; ``f``-suffixed in float).

        Parameters
        ----------
        name : str
            The C identifier.
        values : array_like
            Finite real values.

        Returns
        -------
        str

        Raises
        ------
        ProblemError
            A value is not finite.
        """
        a = np.asarray(values, dtype=np.float64).reshape(-1)
        if not np.isfinite(a).all():
            raise ProblemError(f"C array {name}: its values must be finite")
        if a.size == 0:
            a = np.zeros(1)
        sfx = "f" if self.real == "float" else ""
        lits = [repr(v) + sfx for v in a.tolist()]  # finite: always a '.' or an exponent
        body = ",\n    ".join(", ".join(lits[i : i + 6]) for i in range(0, len(lits), 6))
        return f"static const {self.real} {name}[{a.size}] = {{\n    {body}}};"

    def int_array(self, name: str, values: object) -> str:
        """``static const int name[size] = {...};``.

        Parameters
        ----------
        name : str
            The C identifier.
        values : array_like of int

        Returns
        -------
        str
        """
        a = np.asarray(values, dtype=np.int64).reshape(-1)
        return f"static const int {name}[{max(a.size, 1)}] = {{{', '.join(map(str, a)) or '0'}}};"

    def fn(self, name: str) -> str:
        """The C99 math function ``name`` (``sin``, ``exp``, ...) of this real type.

        Parameters
        ----------
        name : str
            A C99 math function of :data:`_MATH`.

        Returns
        -------
        str
            ``name``, ``f``-suffixed for ``float``.

        Raises
        ------
        ProblemError
            An unknown function.
        """
        if name not in _MATH:
            raise ProblemError(f"fn: {name!r} is not one of {_MATH}")
        return name + ("f" if self.real == "float" else "")

    @property
    def big(self) -> str:
        """The largest finite real, as a literal (the finiteness test ``fabs(v) <= big``)."""
        return self.lit(float(np.finfo(np.float32 if self.real == "float" else np.float64).max))


@dataclass(frozen=True)
class ModelC:
    """The C of one model's Γ (what :meth:`EmittableModel.emit_c` returns).

    Attributes
    ----------
    declarations
        File-scope C: ``static const`` arrays and ``static`` helper functions, every name
        starting with the target's prefix.
    domain
        The body of ``static int <prefix>_domain(const real pose[P])``: return ``CB_OK``
        for a pose in the model's domain, ``CB_DOMAIN`` outside it (every entry is finite
        already). The same rule as the model's Python check.
    gamma
        The body of ``static int <prefix>_gamma(const real pose[P], int count,
        const int coil[], real g[])``: Γ of the ``count`` coils ``coil[0..count-1]`` at a
        pose in the domain, row-major (m, count): ``g[r * count + j]`` is wrench component
        ``r`` per ampere of coil ``coil[j]``. Returns ``CB_OK``, or ``CB_DOMAIN`` where the
        model's Python path raises :class:`~allocator.OutOfDomain` (e.g. a field below its
        floor, a coordinate off its map).
    describe
        One paragraph for the header: what the model is, its units and assumptions.
    """

    declarations: str
    domain: str
    gamma: str
    describe: str = ""


@dataclass(frozen=True)
class ScheduleC:
    """The C of one schedule (what :meth:`EmittableSchedule.emit_c` returns).

    Attributes
    ----------
    declarations
        File-scope C, names starting with the target's prefix.
    active
        The body of ``static int <prefix>_active(const real pose[P], int coil[A],
        real d[A])``: ``CB_OUTSIDE`` for a pose the schedule does not cover (its
        ``contains`` is False), else the active coils and their weights and ``CB_OK``.
    describe
        One line for the header (e.g. the stroke).
    check
        Optional: the body of ``static int <prefix>_check(const real pose[P],
        const real gram[M * M])``, called with the weighted Gram matrix
        :math:`\\Gamma D \\Gamma^\\top` (row-major m × m): ``CB_SINGULAR`` where the
        schedule's own rank test refuses the active set (e.g. the planar schedule's σ_min
        floor), else ``CB_OK``. Empty: none.
    sparse
        True when many active coils may have weight 0 (a schedule padded to a fixed
        count): the generated core then moves the coils with d > 0 to the front and
        evaluates Γ, the Gram matrix and the currents on those only (a weight-0 coil adds
        exactly 0 to every sum, and its current is exactly 0). False (default): every
        loop runs over the A active coils, a constant the compiler unrolls.
    """

    declarations: str
    active: str
    describe: str = ""
    check: str = ""
    sparse: bool = False


def _solve_c(m: int, real: str, lit: str) -> str:
    """C of M (``gram``) → λ with the singularity test (λ into ``lam``)."""
    if m == 3:
        return f"""    {{
        const {real} m00 = gram[0], m01 = gram[1], m02 = gram[2];
        const {real} m11 = gram[4], m12 = gram[5], m22 = gram[8];
        {real} c00, c01, c02, c11, c12, c22, det, prod;
        c00 = m11 * m22 - m12 * m12;
        c01 = m02 * m12 - m01 * m22;
        c02 = m01 * m12 - m02 * m11;
        det = m00 * c00 + m01 * c01 + m02 * c02;
        prod = m00 * m11 * m22;
        if (!(prod > 0) || !(det / prod > {lit})) return CB_SINGULAR;
        c11 = m00 * m22 - m02 * m02;
        c12 = m01 * m02 - m00 * m12;
        c22 = m00 * m11 - m01 * m01;
        lam[0] = (c00 * w[0] + c01 * w[1] + c02 * w[2]) / det;
        lam[1] = (c01 * w[0] + c11 * w[1] + c12 * w[2]) / det;
        lam[2] = (c02 * w[0] + c12 * w[1] + c22 * w[2]) / det;
    }}"""
    return f"""    {{
        /* Cholesky M = L Lᵀ in place (lower triangle); det M / prod M_rr = prod L_rr² / M_rr */
        {real} ratio = 1, s;
        int r, c, q;
        for (r = 0; r < {m}; ++r)
            if (!(gram[r * {m} + r] > 0)) return CB_SINGULAR;
        for (c = 0; c < {m}; ++c) {{
            const {real} diag = gram[c * {m} + c];
            s = diag;
            for (q = 0; q < c; ++q) s -= gram[c * {m} + q] * gram[c * {m} + q];
            ratio *= s / diag;
            if (!(s > 0) || !(ratio > {lit})) return CB_SINGULAR;
            gram[c * {m} + c] = sqrt(s);
            for (r = c + 1; r < {m}; ++r) {{
                s = gram[r * {m} + c];
                for (q = 0; q < c; ++q) s -= gram[r * {m} + q] * gram[c * {m} + q];
                gram[r * {m} + c] = s / gram[c * {m} + c];
            }}
        }}
        for (r = 0; r < {m}; ++r) {{  /* L y = w */
            s = w[r];
            for (q = 0; q < r; ++q) s -= gram[r * {m} + q] * lam[q];
            lam[r] = s / gram[r * {m} + r];
        }}
        for (r = {m - 1}; r >= 0; --r) {{  /* Lᵀ λ = y */
            s = lam[r];
            for (q = r + 1; q < {m}; ++q) s -= gram[q * {m} + r] * lam[q];
            lam[r] = s / gram[r * {m} + r];
        }}
    }}"""


def _active_set_c(
    sp: str, sched: ScheduleC, real: str, a: int, m: int, p: int
) -> tuple[str, str, str, str, str]:
    """The optional parts of ``<sp>_core`` that depend on the schedule.

    Returns ``(check_fn, check_call, na, compact, decl_na)``: the schedule's rank test
    and its call (empty without ``sched.check``), and for a sparse schedule the count
    ``na`` of coils with d > 0, the loop that moves them to the front and its declaration
    (``str(a)`` and empty strings otherwise).
    """
    check_fn = check_call = ""
    if sched.check:
        check_fn = (
            f"\n/* the schedule's rank test of the active set (CB_SINGULAR) */\n"
            f"static int {sp}_check(const {real} pose[{p}], const {real} gram[{m * m}])\n"
            f"{{\n{sched.check}\n}}\n"
        )
        check_call = f"\n    rc = {sp}_check(pose, gram);\n    if (rc != CB_OK) return rc;"
    if sched.sparse:
        na = "na"
        compact = f"""
    /* the coils with d > 0 to the front (a weight-0 coil adds exactly 0 everywhere) */
    na = 0;
    for (j = 0; j < {a}; ++j)
        if (d[j] > 0) {{
            coil[na] = coil[j];
            d[na] = d[j];
            ++na;
        }}"""
        decl_na = ", na"
    else:
        na, compact, decl_na = str(a), "", ""
    return check_fn, check_call, na, compact, decl_na


def _scheme_part(
    sp: str,
    mp: str,
    sched: ScheduleC,
    a: int,
    n: int,
    m: int,
    p: int,
    t: CTarget,
    peak: float,
    correction: bool,
) -> str:
    real = t.real
    fabs = t.fn("fabs")
    big = t.big
    finite = "\n        || ".join(
        [f"!({fabs}(pose[{j}]) <= {big})" for j in range(p)]
        + [f"!({fabs}(w[{j}]) <= {big})" for j in range(m)]
    )
    solve = _solve_c(m, real, t.lit(SINGULARITY_RATIO))
    if real == "float":
        solve = solve.replace("sqrt(", "sqrtf(")
    out_expr = f"(cur[k] - {mp}_offset[k]) / {mp}_gain[k]" if correction else "cur[k]"
    check_fn, check_call, na, compact, decl_na = _active_set_c(sp, sched, real, a, m, p)
    return f"""
/* ---- scheme {sp}: {sched.describe} ---- */
{sched.declarations}
static int {sp}_active(const {real} pose[{p}], int coil[{a}], {real} d[{a}])
{{
{sched.active}
}}
{check_fn}
/* eq. 16 of one sample: the currents of all coils and the wrench error Γi − w */
static int {sp}_core(const {real} pose[{p}], const {real} w[{m}], {real} cur[{n}], {real} err[{m}])
{{
    {real} g[{m * a}], d[{a}], i[{a}], gram[{m * m}], lam[{m}];
    int coil[{a}], j, k, r, c, rc{decl_na};
    /* every input finite (NaN fails each comparison), then the model's domain */
    if ({finite})
        return CB_DOMAIN;
    rc = {mp}_domain(pose);
    if (rc != CB_OK) return rc;
    rc = {sp}_active(pose, coil, d);
    if (rc != CB_OK) return rc;{compact}
    rc = {mp}_gamma(pose, {na}, coil, g);
    if (rc != CB_OK) return rc;
    /* Gram matrix M = Γ D Γᵀ (symmetric): per entry the sum over the coils in order,
       the entries accumulated side by side */
    for (r = 0; r < {m}; ++r)
        for (c = r; c < {m}; ++c) gram[r * {m} + c] = 0;
    for (j = 0; j < {na}; ++j)
        for (r = 0; r < {m}; ++r) {{
            const {real} dg = d[j] * g[r * {na} + j];
            for (c = r; c < {m}; ++c) gram[r * {m} + c] += dg * g[c * {na} + j];
        }}
    for (r = 1; r < {m}; ++r)
        for (c = 0; c < r; ++c) gram[r * {m} + c] = gram[c * {m} + r];{check_call}
{solve}
    /* i = D Γᵀ λ and the wrench error Γ i − w */
    for (j = 0; j < {na}; ++j) {{
        {real} s = 0;
        for (r = 0; r < {m}; ++r) s += g[r * {na} + j] * lam[r];
        i[j] = d[j] * s;
    }}
    for (r = 0; r < {m}; ++r) {{
        {real} s = -w[r];
        for (j = 0; j < {na}; ++j) s += g[r * {na} + j] * i[j];
        err[r] = s;
    }}
    for (k = 0; k < {n}; ++k) cur[k] = 0;
    for (j = 0; j < {na}; ++j) cur[coil[j]] = i[j];
    return CB_OK;
}}
""" + _entry_points_c(sp, real, n, m, p, fabs, t.lit(peak), out_expr)


def _entry_points_c(
    sp: str, real: str, n: int, m: int, p: int, fabs: str, peak: str, out_expr: str
) -> str:
    """The public C functions of scheme ``sp`` over its ``<sp>_core``.

    ``<sp>_commutate`` (one sample, the ``peak`` test and the amplifier commands
    ``out_expr``), ``<sp>_commutate_batch`` and ``<sp>_run`` (currents and wrench error).
    """
    return f"""
int {sp}_commutate(const {real} pose[{p}], const {real} w[{m}], {real} cmd[{n}])
{{
    {real} cur[{n}], err[{m}];
    int k, rc = {sp}_core(pose, w, cur, err);
    if (rc != CB_OK) return rc;
    for (k = 0; k < {n}; ++k)
        if (!({fabs}(cur[k]) <= {peak})) return CB_PEAK;
    for (k = 0; k < {n}; ++k) cmd[k] = {out_expr};
    return CB_OK;
}}

int {sp}_commutate_batch(long count, const {real} *poses, const {real} *w, {real} *cmd,
                         int *status)
{{
    long s;
    int failed = 0;
    for (s = 0; s < count; ++s) {{
        status[s] = {sp}_commutate(poses + {p} * s, w + {m} * s, cmd + {n} * s);
        failed += status[s] != CB_OK;
    }}
    return failed;
}}

int {sp}_run(long count, const {real} *poses, const {real} *w, {real} *cur, {real} *err,
             int *status)
{{
    long s;
    int failed = 0;
    for (s = 0; s < count; ++s) {{
        status[s] = {sp}_core(poses + {p} * s, w + {m} * s, cur + {n} * s, err + {m} * s);
        failed += status[s] != CB_OK;
    }}
    return failed;
}}
"""
