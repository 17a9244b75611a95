"""The C-emission contract: any effectiveness model on any schedule as generated C99.

A model that can leave Python implements :class:`EmittableModel`: beside its numpy
:math:`\\Gamma` it emits the C of the same :math:`\\Gamma` (:meth:`EmittableModel.emit_c`,
a :class:`ModelC`) for the coils asked for at one pose, and the test of its pose domain.
Everything else is written here, once, for every model and schedule (:func:`generate`):

    inputs finite? (CB_DOMAIN) → the model's domain (CB_DOMAIN)
      → the schedule's active set and weights d (CB_OUTSIDE)
      → Γ of the active coils (the model's C; CB_DOMAIN where its field fails)
      → M = Γ D Γᵀ (m × m) and its solve with the closed form's singularity test
        det(M)/prod(diag(M)) > SINGULARITY_RATIO (CB_SINGULAR)
      → λ = M⁻¹ w, i = D Γᵀ λ (eq. 16), the wrench error Γ i − w
      → the peak check (CB_PEAK) → the amplifier correction (i − offset) / gain.

For ``m = 3`` the solve is the closed form's cofactor formula
(``allocator.backends.closed_form._cofactor3``); for any other ``m`` an in-place
Cholesky factorisation :math:`M = LL^\\top`, whose pivots give the same ratio,
:math:`\\det M / \\prod M_{ii} = \\prod_i L_{ii}^2 / M_{ii}`.

The generated code is C99 with no dynamic allocation, no recursion, no global mutable
state and fixed loop bounds; the parameters are baked in (``static const`` arrays and
literals) and the header carries a hash of them. Functions per scheme (``<p>`` is
``cb<a>`` for a scheme of ``a`` active coils, ``cb<a>_f`` in float):

* ``int <p>_commutate(const real pose[P], const real w[M], real cmd[N])``: one sample,
  the commands after the peak check and the correction; ``cmd`` untouched unless CB_OK;
* ``int <p>_commutate_batch(long count, poses, w, cmd, status)``: ``count`` samples,
  a code each; a failed sample's row is untouched; returns the number that failed;
* ``int <p>_run(long count, poses, w, cur, err, status)``: the plan's batch
  (:meth:`allocator.Plan.run`): currents before any correction, no peak check, the
  wrench error; a failed sample's rows are untouched.

Return codes (:data:`RETURN_CODES`): ``CB_OK`` 0, ``CB_OUTSIDE`` 1 (the pose is not in
the schedule), ``CB_PEAK`` 2, ``CB_SINGULAR`` 3, ``CB_DOMAIN`` 4 (a non-finite input, a
pose outside the model's domain, or a field the model refuses), checked in the order
above. Nothing is clipped.

Schedules: :class:`~allocator.CommutationScheme` is emitted here
(:func:`emit_scheme`); any other schedule may implement :class:`EmittableSchedule`, or
the model may emit the schedules made for it (``emit_schedule_c``, :func:`schedule_c`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from .arrays import FloatArray, IntArray
from .backends.closed_form import SINGULARITY_RATIO
from .commutation import CoilSchedule, CommutationScheme, EffectivenessModel
from .errors import ProblemError

__all__ = [
    "RETURN_CODES",
    "CSource",
    "CTarget",
    "ClosedFormKernel",
    "EmitsSchedules",
    "EmittableModel",
    "EmittableSchedule",
    "KernelModel",
    "ModelC",
    "ScheduleC",
    "emit_scheme",
    "generate",
    "schedule_c",
]

#: Return codes of the generated functions.
RETURN_CODES = {0: "CB_OK", 1: "CB_OUTSIDE", 2: "CB_PEAK", 3: "CB_SINGULAR", 4: "CB_DOMAIN"}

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


@runtime_checkable
class EmittableModel(Protocol):
    """An :class:`~allocator.EffectivenessModel` that can emit its Γ as C99.

    Attributes
    ----------
    n_coils, n_dof, pose_size
        As in :class:`~allocator.EffectivenessModel` (``n``, ``m``, ``p``).

    Notes
    -----
    :meth:`emit_c` returns C of the same formula as :meth:`effectiveness`, evaluated in
    ``target.real``: in double it must agree with :meth:`effectiveness` to rounding
    (tests hold the compiled closed form within 1e-12 relative of :meth:`allocator.Plan.run`).
    The emitted C may use only ``<math.h>`` and the return-code macros ``CB_OK``,
    ``CB_DOMAIN``.
    """

    @property
    def n_coils(self) -> int:
        """Number of coils ``n``."""
        ...

    @property
    def n_dof(self) -> int:
        """Wrench components ``m``."""
        ...

    @property
    def pose_size(self) -> int:
        """Pose coordinates ``p``."""
        ...

    def effectiveness(self, poses: FloatArray, coils: IntArray) -> FloatArray:
        """:math:`\\Gamma` (k, m, a) of coils (k, a) at poses (k, p).

        Parameters
        ----------
        poses : ndarray, shape (k, p)
        coils : ndarray of int, shape (k, a)

        Returns
        -------
        ndarray, shape (k, m, a)
        """
        ...

    def emit_c(self, target: CTarget) -> ModelC:
        """The C of Γ and of the domain test for ``target`` (see :class:`ModelC`).

        Parameters
        ----------
        target : CTarget
            The real type and the literal rules of the C.

        Returns
        -------
        ModelC
        """
        ...


class ClosedFormKernel(Protocol):
    """A compiled closed form: what ``closed_form_kernel`` returns and :meth:`allocator.Plan.run`
    calls for an unbounded closed-form run of k samples.

    ``(wrenches (k, m), poses (k, p)) -> (currents (k, n), wrench error (k, m), codes (k,))``,
    float64 arrays and integer codes (:data:`RETURN_CODES`); the rows of a sample whose
    code is not 0 are unspecified (the plan then runs the numpy path, which words the
    error). It evaluates the same eq. 16 as the numpy path.
    """

    def __call__(
        self, wrenches: FloatArray, poses: FloatArray
    ) -> tuple[FloatArray, FloatArray, IntArray]:
        """Currents, wrench errors and return codes of k samples.

        Parameters
        ----------
        wrenches : ndarray, shape (k, m)
            The demanded wrenches.
        poses : ndarray, shape (k, p)
            The poses.

        Returns
        -------
        currents : ndarray, shape (k, n_coils)
            The commands (after the correction, if any) [A].
        errors : ndarray, shape (k, m)
            :math:`\\Gamma i - w` per sample.
        codes : ndarray of int, shape (k,)
            The C return codes (:data:`RETURN_CODES`; 0 = solved).
        """
        ...


@runtime_checkable
class KernelModel(Protocol):
    """An effectiveness model that offers a compiled closed form to :class:`allocator.Plan`.

    ``closed_form_kernel(schedule, *, build)`` returns a :class:`ClosedFormKernel` of the
    model on ``schedule``, or None (no compiler, a schedule it cannot emit, or with
    ``build=False`` one not built yet). The maglev models build theirs from
    :meth:`EmittableModel.emit_c` (``plants.maglev.compiled.closed_form_kernel``).
    """

    def closed_form_kernel(
        self, schedule: CoilSchedule, *, build: bool = True
    ) -> ClosedFormKernel | None:
        """The compiled closed form on ``schedule``, or None.

        Parameters
        ----------
        schedule : object
            The plan's schedule.
        build : bool, optional
            Compile when no cached kernel exists (``False``: only a cached one).

        Returns
        -------
        ClosedFormKernel or None
            ``None`` when the model cannot compile for ``schedule`` (no C compiler, an
            unknown schedule, ``build=False`` and nothing cached).
        """
        ...


@runtime_checkable
class EmittableSchedule(Protocol):
    """A :class:`~allocator.CoilSchedule` that can emit its active set and weights as C99."""

    @property
    def n_active(self) -> int:
        """Coils ``a`` energised at once."""
        ...

    def emit_c(self, target: CTarget) -> ScheduleC:
        """The C of the active set and weights for ``target`` (see :class:`ScheduleC`).

        Parameters
        ----------
        target : CTarget
            The real type and the literal rules of the C.

        Returns
        -------
        ScheduleC
        """
        ...


@runtime_checkable
class EmitsSchedules(Protocol):
    """Optional member of an :class:`EmittableModel`: the C of schedules made for it.

    ``emit_schedule_c(schedule, target)`` is a :class:`ScheduleC`, or None for a
    schedule it does not know (the planar model emits its planar schedule so).
    """

    def emit_schedule_c(self, schedule: CoilSchedule, target: CTarget) -> ScheduleC | None:
        """The C of ``schedule``'s active set and weights, or None.

        Parameters
        ----------
        schedule : CoilSchedule
            The schedule the plan uses with this model.
        target : CTarget
            The real type and the literal rules of the C.

        Returns
        -------
        ScheduleC or None
            The C (see :class:`ScheduleC`); None for a schedule the model does not
            know, which :func:`schedule_c` then reports as not emittable.
        """
        ...


def schedule_c(
    model: EffectivenessModel, schedule: CoilSchedule, target: CTarget
) -> ScheduleC | None:
    """The C of ``schedule`` for ``model``, or None when it cannot be emitted.

    A :class:`~allocator.CommutationScheme` of the model's coils is emitted here
    (:func:`emit_scheme`); an :class:`EmittableSchedule` emits itself; otherwise a model
    may emit the schedules made for it, ``model.emit_schedule_c(schedule, target)``
    (a :class:`ScheduleC`, or None for a schedule it does not know).

    Parameters
    ----------
    model : object
        The model whose coils the schedule drives.
    schedule : object
        A schedule.
    target : CTarget

    Returns
    -------
    ScheduleC or None

    Raises
    ------
    ProblemError
        An emitter returned something else than a :class:`ScheduleC`.
    """
    if isinstance(schedule, CommutationScheme):
        n, p = model.n_coils, model.pose_size
        if schedule.n_coils != n or not isinstance(p, int) or schedule.axis >= p:
            return None
        return emit_scheme(schedule, target)
    out: object
    if isinstance(schedule, EmittableSchedule):
        out = schedule.emit_c(target)
    elif isinstance(model, EmitsSchedules):
        out = model.emit_schedule_c(schedule, target)
    else:
        out = None
    if out is None:
        return None
    if not isinstance(out, ScheduleC):
        raise ProblemError(f"schedule C: expected a ScheduleC, got {type(out).__name__}")
    return out


def emit_scheme(scheme: CommutationScheme, target: CTarget) -> ScheduleC:
    """The C of a raised-cosine :class:`~allocator.CommutationScheme` (eqs. 7-9, 13-15).

    The same law as :meth:`~allocator.CommutationScheme.active`: the closed stroke, the
    window counter α clamped so that the last window owns the stroke's end, the adjacent
    active coils and the raised-cosine weights of the two outer ones.

    Parameters
    ----------
    scheme : CommutationScheme
    target : CTarget

    Returns
    -------
    ScheduleC
    """
    lit, real, ax = target.lit, target.real, scheme.axis
    lo, hi = scheme.stroke
    al = scheme.alphas
    a = scheme.n_active
    body = f"""    const {real} x = pose[{ax}];
    {real} q, r, cw;
    int alpha, first, j;
    if (!(x >= {lit(lo)} && x <= {lit(hi)})) return CB_OUTSIDE;
    /* the window alpha, clamped: the last window owns the stroke's end (eqs. 7-9) */
    q = (x - {lit(scheme.r_min)}) / {lit(scheme.pitch)};
    alpha = (int)q;  /* floor of a finite q, without the libm call */
    if (q < ({real})alpha) alpha -= 1;
    if (alpha < {al[0]}) alpha = {al[0]};
    if (alpha > {al[-1]}) alpha = {al[-1]};
    first = alpha + {scheme.first_coil(0)};
    /* raised-cosine weights of the outer coils (eqs. 13-15) */
    r = x - ({real})alpha * {lit(scheme.pitch)};
    cw = {target.fn("cos")}({lit(math.pi / scheme.pitch)} * (r - {lit(scheme.r_min)}));
    for (j = 0; j < {a}; ++j) {{
        coil[j] = first + j;
        d[j] = 1;
    }}
    d[0] = {lit(0.5)} + {lit(0.5)} * cw;
    d[{a - 1}] = {lit(0.5)} - {lit(0.5)} * cw;
    return CB_OK;"""
    what = (
        f"{a} adjacent coils of {scheme.n_coils}, raised-cosine weights, stroke "
        f"[{lo!r}, {hi!r}] m along pose[{ax}], pitch {scheme.pitch!r} m"
    )
    return ScheduleC("", body, what)


@dataclass(frozen=True)
class CSource:
    """A generated header and source (:func:`generate`).

    ``functions``/``batch_functions``/``run_functions``: per scheme (its ``n_active``),
    the names of ``<p>_commutate``, ``<p>_commutate_batch`` and ``<p>_run``;
    ``n_coils``, ``n_dof`` (m), ``pose_size`` (p): the sizes of the arrays;
    ``domain``: what the emitter of the model says of its domain (informative).

    Attributes
    ----------
    header, source : str
        The C text of ``<header_name>`` and of the source.
    functions, batch_functions, run_functions : dict of int to str
        Per scheme (its ``n_active``): the names of ``<p>_commutate``,
        ``<p>_commutate_batch`` and ``<p>_run``.
    real : str
        ``"double"`` or ``"float"``.
    digest : str
        The hash of the parameters baked into the C.
    domain : object
        What the model's emitter says of its domain (informative).
    n_coils, n_dof, pose_size : int
        The sizes of the arrays (n, m, p).
    header_name : str
        The file name of the header (the source includes it by this name).
    """

    header: str
    source: str
    functions: dict[int, str]
    batch_functions: dict[int, str]
    real: str
    digest: str
    domain: object = None
    n_coils: int = 10
    n_dof: int = 3
    pose_size: int = 3
    run_functions: dict[int, str] = field(default_factory=dict)
    #: The file names the header and source are written under (the source includes the
    #: header by this name).
    header_name: str = "commutation.h"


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


def _positive_int(v: object, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
        raise ProblemError(f"model.{name}: expected an integer >= 1, got {v!r}")
    return int(v)


def _check_correction(correction: object, n: int) -> tuple[FloatArray, FloatArray] | None:
    if correction is None:
        return None
    if (
        isinstance(correction, str)
        or not isinstance(correction, tuple | list)
        or len(correction) != 2
    ):
        raise ProblemError(f"correction: expected (gain, offset), got {correction!r:.80}")
    gain, offset = (np.asarray(v) for v in correction)
    if gain.dtype.kind not in "iuf" or offset.dtype.kind not in "iuf":
        raise ProblemError(
            f"correction: gain and offset must be real numbers, got {gain.dtype}, {offset.dtype}"
        )
    if gain.shape != (n,) or offset.shape != (n,):
        raise ProblemError(f"correction: expected ({n},) gain and offset")
    if not (np.isfinite(gain).all() and np.isfinite(offset).all() and (gain > 0).all()):
        raise ProblemError("correction: gains must be finite and > 0, offsets finite")
    with np.errstate(divide="ignore", over="ignore"):
        inv = 1.0 / gain.astype(np.float64)
    if not np.isfinite(inv).all():
        raise ProblemError(
            f"correction: gains must have a finite reciprocal, got {gain[~np.isfinite(inv)]}"
        )
    return gain.astype(np.float64), offset.astype(np.float64)


def _checked_inputs(
    model: object,
    schedules: object,
    peak: object,
    correction: object,
    real: object,
    name: object,
    field: str,
) -> tuple[int, int, int, tuple[FloatArray, FloatArray] | None]:
    """The arguments of :func:`generate` checked: ``(n, m, p, correction)``.

    Raises :class:`ProblemError` naming the argument, in the order :func:`generate`
    documents.
    """
    if not isinstance(model, EmittableModel):
        raise ProblemError(
            f"model: expected an EmittableModel (effectiveness and emit_c), got "
            f"{type(model).__name__}"
        )
    n, m, p = (
        _positive_int(model.n_coils, "n_coils"),
        _positive_int(model.n_dof, "n_dof"),
        _positive_int(model.pose_size, "pose_size"),
    )
    if not isinstance(real, str) or real not in ("double", "float"):
        raise ProblemError(f"real: expected 'double' or 'float', got {real!r}")
    if (
        isinstance(peak, bool)
        or not isinstance(peak, int | float | np.integer | np.floating)
        or not (math.isfinite(peak) and peak > 0)
    ):
        raise ProblemError(f"peak: must be a finite number > 0 [A], got {peak!r}")
    if isinstance(schedules, CommutationScheme) or not isinstance(schedules, list | tuple):
        raise ProblemError(f"{field}: expected a list of schedules, got {schedules!r:.80}")
    if not schedules:
        raise ProblemError(f"{field}: expected at least one schedule, got an empty list")
    if not isinstance(name, str) or not name.isidentifier():
        raise ProblemError(f"name: expected a C identifier as the file stem, got {name!r}")
    corr = _check_correction(correction, n)
    return n, m, p, corr


def _schedule_parts(
    model: EmittableModel,
    schedules: Sequence[CoilSchedule],
    parts: list[str],
    field: str,
    mp: str,
    mt: CTarget,
    sfx: str,
    n: int,
    m: int,
    p: int,
    peak: float,
    correction: bool,
) -> tuple[dict[int, str], dict[int, str], dict[int, str], list[str]]:
    """Append each schedule's C to ``parts``; its function names and description.

    Returns ``(funcs, batch, runs, what)`` keyed by ``n_active`` (:class:`CSource`).
    Raises :class:`ProblemError` for a schedule that is out of range, given twice or
    that cannot be emitted.
    """
    real = mt.real
    funcs: dict[int, str] = {}
    batch: dict[int, str] = {}
    runs: dict[int, str] = {}
    what: list[str] = []
    for j, sch in enumerate(schedules):
        a = sch.n_active if isinstance(sch, CoilSchedule) else None
        if isinstance(a, bool) or not isinstance(a, int) or not 1 <= a <= n:
            raise ProblemError(f"{field}[{j}]: n_active must be 1..{n}, got {a!r}")
        if a in funcs:
            raise ProblemError(
                f"{field}[{j}]: the {a}-coil schedule is given twice (each schedule names "
                f"its C functions cb<n>_...)"
            )
        sp = f"cb{a}{sfx}"
        st = CTarget(real, sp)
        if isinstance(sch, CommutationScheme) and (sch.n_coils != n or sch.axis >= p):
            raise ProblemError(
                f"{field}[{j}]: expected a CommutationScheme of {n} coils along a pose index "
                f"< {p}, got {sch!r:.80}"
            )
        sc = schedule_c(model, sch, st)
        if sc is None:
            raise ProblemError(
                f"{field}[{j}]: expected a CommutationScheme, an EmittableSchedule or a "
                f"schedule the model emits (emit_schedule_c), got {type(sch).__name__}"
            )
        funcs[a], batch[a], runs[a] = (f"{sp}_{k}" for k in ("commutate", "commutate_batch", "run"))
        what.append(f"{sp}: {sc.describe}")
        parts.append(_scheme_part(sp, mp, sc, a, n, m, p, mt, peak, correction))
    return funcs, batch, runs, what


def generate(
    model: EmittableModel,
    schedules: Sequence[CoilSchedule],
    *,
    peak: float,
    correction: tuple[FloatArray, FloatArray] | None = None,
    real: str = "double",
    name: str = "commutation",
    field: str = "schedules",
) -> CSource:
    """The header and source of ``schedules`` on ``model`` (one function set per schedule).

    Parameters
    ----------
    model
        An :class:`EmittableModel`.
    schedules
        :class:`~allocator.CommutationScheme` or :class:`EmittableSchedule` objects of the
        model's coils, each of a distinct ``n_active`` (it names the functions ``cb<a>_``).
    peak
        Bound on every current [A] (``CB_PEAK`` above it) of ``<p>_commutate``.
    correction
        ``(gain, offset)`` per coil: commands = (i − offset) / gain; None: commands = i.
    real
        ``"double"`` or ``"float"`` (the float functions end in ``_f``).
    name
        The file stem: the source includes ``<name><_f>.h``.
    field
        What the messages call ``schedules`` (the caller's name for the argument).

    Returns
    -------
    CSource

    Raises
    ------
    ProblemError
        A model that is not an :class:`EmittableModel`, an unknown ``real``, a ``peak``
        that is not finite and > 0, a malformed ``correction``, schedules that are not a
        list of distinct ``n_active`` or that cannot be emitted.
    """
    n, m, p, corr = _checked_inputs(model, schedules, peak, correction, real, name, field)
    sfx = "_f" if real == "float" else ""
    mp = f"cb_model{sfx}"
    mt = CTarget(real, mp)
    mc = model.emit_c(mt)
    if not isinstance(mc, ModelC):
        raise ProblemError(f"model.emit_c: expected a ModelC, got {type(mc).__name__}")
    parts = [
        f"/* ---- the model: Γ and its domain ---- */\n{mc.declarations}\n",
        f"static int {mp}_domain(const {real} pose[{p}])\n{{\n{mc.domain}\n}}\n",
        f"static int {mp}_gamma(const {real} pose[{p}], int count, const int coil[], "
        f"{real} g[])\n{{\n{mc.gamma}\n}}\n",
    ]
    if corr is not None:
        parts.append(mt.array(f"{mp}_gain", corr[0]) + "\n" + mt.array(f"{mp}_offset", corr[1]))
    funcs, batch, runs, what = _schedule_parts(
        model, schedules, parts, field, mp, mt, sfx, n, m, p, float(peak), corr is not None
    )
    body = "\n".join(parts)
    digest = hashlib.sha256(body.encode()).hexdigest()[:16]
    guard = f"CB_{name.upper()}{sfx.upper()}_H"
    decls = "\n".join(
        f"int {funcs[a]}(const {real} pose[{p}], const {real} w[{m}], {real} cmd[{n}]);\n"
        f"int {batch[a]}(long count, const {real} *poses, const {real} *w, {real} *cmd, "
        "int *status);\n"
        f"int {runs[a]}(long count, const {real} *poses, const {real} *w, {real} *cur, "
        f"{real} *err, int *status);"
        for a in funcs
    )
    about = (mc.describe or type(model).__name__).replace("*/", "* /")
    sched_lines = "\n   ".join(w.replace("*/", "* /") for w in what)
    hname = f"{name}{sfx}.h"
    header = f"""/* Generated by coilbench (allocator/emit.py), parameters {digest}, {real}.
   Exact closed-form commutation (eq. 16, i = D Γᵀ (Γ D Γᵀ)⁻¹ w) of:
   {about}
   Schedules:
   {sched_lines}
   pose[{p}], w[{m}] (the wrench), cmd[{n}] the amplifier commands [A].
   Returns CB_OK (0), CB_OUTSIDE (1), CB_PEAK (2), CB_SINGULAR (3) or CB_DOMAIN (4);
   cmd is untouched unless CB_OK. No allocation, no global state: reentrant. */
#ifndef {guard}
#define {guard}
#define CB_OK 0
#define CB_OUTSIDE 1
#define CB_PEAK 2
#define CB_SINGULAR 3
#define CB_DOMAIN 4
#define CB_N_COILS {n}
#define CB_N_DOF {m}
#define CB_POSE_SIZE {p}
{decls}
#endif
"""
    source = (
        f"/* Generated by coilbench (allocator/emit.py), parameters {digest}. */\n"
        f'#include <math.h>\n#include "{hname}"\n\n' + body
    )
    return CSource(header, source, funcs, batch, real, digest, None, n, m, p, runs, hname)
