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

from ._emit_c import CTarget, ModelC, ScheduleC, _scheme_part
from .arrays import FloatArray, IntArray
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
    error). It evaluates the same eq. 16 as the numpy path. Its :meth:`step_into` is the
    one-sample call of :meth:`allocator.Plan.step` and ``act.commutate``.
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

    def step_into(self, inputs: FloatArray, currents: FloatArray, error: FloatArray) -> int:
        """One sample into preallocated buffers: what :meth:`allocator.Plan.step` calls.

        ``inputs`` (p + m,) = [pose, wrench], ``currents`` (n,) and ``error`` (m,) are
        contiguous float64 arrays the caller owns and reuses from sample to sample (an
        implementation may keep their addresses between calls); returns the sample's
        return code (:data:`RETURN_CODES`). ``currents`` and ``error`` are written only
        with code 0; otherwise the plan runs the numpy path, which words the error. The
        same eq. 16 as :meth:`__call__`, with no result object and no checks of its own
        beyond the generated code's: the plan checks the inputs and judges the answer.
        Optional: a kernel without it gives a plan whose steps take the numpy path.

        Parameters
        ----------
        inputs : ndarray, shape (p + m,)
            The pose [m, rad] followed by the wrench [N, N·m], float64, contiguous.
        currents : ndarray, shape (n,)
            Written with the coil currents [A] of eq. 16 (code 0 only).
        error : ndarray, shape (m,)
            Written with the wrench error Γ i − w (code 0 only).

        Returns
        -------
        int
            The sample's return code (:data:`RETURN_CODES`; 0: answered).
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
