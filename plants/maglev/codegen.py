"""Generated C99 of the maglev models' Γ, through the contract of :mod:`allocator.emit`.

:func:`generate` is :func:`allocator.emit.generate` with the model's pose domain recorded
(:func:`domain`): the model-independent C (the schedule, the m × m solve with the
singularity test, the correction, the checks and the return codes) is written there,
once. Here are the maglev models' parts, what their ``emit_c`` methods return
(:class:`allocator.emit.ModelC`):

* :func:`maglev_c`: :class:`~plants.maglev.model.MaglevModel`, eqs. 3-6 on the rigid-body
  geometry of :mod:`plants.maglev.geometry` (the template of ``MaglevModel._columns``),
  and at θ = 0 with nominal centres the two-trigonometric form of
  :meth:`~plants.maglev.model.MaglevModel.effectiveness` (the same expressions);
* :func:`profile_c`: a :class:`~plants.maglev.profile.ProfileModel` (harmonic, tabulated):
  the geometry and the floor on the field once, the profile from the subclass:
  :func:`harmonic_profile_c` (the harmonic series, amplitudes and phases as
  ``static const`` arrays) and :func:`tabulated_profile_c` (the spline coefficients of the
  map as ``static const`` arrays, the Hermite blend in the clearance).

Parameters are **baked in as constants**: a new calibration is a new export (the header
carries a hash of its parameters). :func:`domain` is the pose domain the C enforces
(``CB_DOMAIN`` outside it), read from the model's :class:`~plants.maglev.model.PoseDomain`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from allocator.arrays import FloatArray
from allocator.commutation import CoilSchedule
from allocator.emit import RETURN_CODES, CSource, CTarget, EmittableModel, ModelC
from allocator.emit import generate as _generate
from allocator.errors import ProblemError

from .planar.codegen import planar_c, planar_schedule_c

__all__ = [
    "RETURN_CODES",
    "CDomain",
    "CSource",
    "domain",
    "generate",
    "harmonic_profile_c",
    "maglev_c",
    "planar_c",
    "planar_schedule_c",
    "profile_c",
    "tabulated_profile_c",
]


@dataclass(frozen=True)
class CDomain:
    """The pose domain the generated C enforces (``CB_DOMAIN`` outside it).

    ``min_clearance < pz <= max_clearance`` [m], ``|theta| <= max_theta`` [rad],
    ``px_min <= px <= px_max`` [m], every input finite. Infinite bounds are not emitted.

    Attributes
    ----------
    min_clearance, max_clearance : float
        [m].
    max_theta : float
        [rad].
    px_min, px_max : float
        [m] (±inf: not emitted).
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


class _PoseDomain(Protocol):
    """What :func:`domain` reads of a :class:`~plants.maglev.model.PoseDomain`."""

    pz: tuple[float, float]
    theta_max: float
    px: tuple[float, float]


@runtime_checkable
class HasPoseDomain(Protocol):
    """A maglev model with a pose domain (:class:`~plants.maglev.model.PoseDomain`)."""

    @property
    def domain(self) -> _PoseDomain:
        """The poses the model is valid at."""
        ...


@runtime_checkable
class HasAngleRange(Protocol):
    """A model without a :class:`~plants.maglev.model.PoseDomain`: ``|θ| <= max_theta`` [rad]."""

    @property
    def max_theta(self) -> float:
        """The largest ``|θ|`` [rad] it is valid at."""
        ...


@runtime_checkable
class StatesMaxClearance(Protocol):
    """Optional beside :class:`HasAngleRange`: the largest clearance [m] it is valid at."""

    @property
    def max_clearance(self) -> float:
        """The largest ``pz`` [m]."""
        ...


def domain(model: object) -> CDomain:
    """The pose domain the C enforces, read from the model.

    The model's ``domain`` (a :class:`~plants.maglev.model.PoseDomain`: ``pz`` bounds,
    ``theta_max``, ``px`` bounds) where it has one: the same rule as its Python path, so
    a pose the Python path refuses with :class:`~allocator.OutOfDomain` is ``CB_DOMAIN``.
    Without one: ``pz > 0``, the model's ``max_clearance`` [m] if it states one (else no
    upper bound), and ``|θ| <= model.max_theta``.

    Parameters
    ----------
    model : object
        A maglev effectiveness model.

    Returns
    -------
    CDomain

    Raises
    ------
    ProblemError
        Bounds that are not ordered, or ``max_theta <= 0``.
    """
    if isinstance(model, HasPoseDomain):
        dom = model.domain
        lo, hi = (float(v) for v in dom.pz)
        px = tuple(float(v) for v in dom.px)
        out = CDomain(lo, hi, float(dom.theta_max), px[0], px[1])
    elif isinstance(model, HasAngleRange):
        zmax = model.max_clearance if isinstance(model, StatesMaxClearance) else math.inf
        out = CDomain(0.0, float(zmax), float(model.max_theta))
    else:
        raise ProblemError(
            f"model: {type(model).__name__} has neither a domain nor max_theta, which the C "
            "of its pose domain needs"
        )
    if not out.ordered or math.isnan(out.min_clearance):
        raise ProblemError(
            f"model: its domain must have ordered bounds and max_theta > 0, got {out}"
        )
    return out


def domain_c(model: Any, t: CTarget) -> str:
    """The body of ``<prefix>_domain``: the bounds of :func:`domain` (finite ones only)."""
    dom = domain(model)
    lit, fabs = t.lit, t.fn("fabs")
    tests = [f"!(pose[1] > {lit(dom.min_clearance)})"]
    if math.isfinite(dom.max_clearance):
        tests.append(f"!(pose[1] <= {lit(dom.max_clearance)})")
    if math.isfinite(dom.max_theta):
        tests.append(f"!({fabs}(pose[2]) <= {lit(dom.max_theta)})")
    if math.isfinite(dom.px_min):
        tests.append(f"!(pose[0] >= {lit(dom.px_min)})")
    if math.isfinite(dom.px_max):
        tests.append(f"!(pose[0] <= {lit(dom.px_max)})")
    words = (
        f"{dom.min_clearance!r} < pz <= {dom.max_clearance!r} m, |theta| <= "
        f"{dom.max_theta!r} rad, {dom.px_min!r} <= px <= {dom.px_max!r} m"
    )
    cond = "\n        || ".join(tests)
    return f"""    /* the model's domain (PoseDomain): {words} */
    if ({cond})
        return CB_DOMAIN;
    return CB_OK;"""


def maglev_c(model: Any, t: CTarget) -> ModelC:
    """The C of :class:`~plants.maglev.model.MaglevModel`'s Γ (its ``emit_c``).

    Parameters
    ----------
    model : MaglevModel

    t : CTarget
        The real type of the C.

    Returns
    -------
    ModelC
    """
    p = model.params
    real, lit = t.real, t.lit
    sin, cos, exp = t.fn("sin"), t.fn("cos"), t.fn("exp")
    f, h, lam = float(p.force_depth), float(p.com_height), float(p.lam)
    kph, kx, kz = math.pi / p.tau_n, float(p.k_x), float(p.k_z)
    pre = t.prefix
    decls = [t.array(f"{pre}_centre", np.asarray(model.coil_centres))]
    general = f"""        const {real} ct = {cos}(th), st = {sin}(th);
        for (j = 0; j < count; ++j) {{
            const {real} c = {pre}_centre[coil[j]];
            const {real} dx = c - x, depth = z + {lit(f)};
            const {real} u = ct * dx + st * depth, gap = ct * depth - st * dx - {lit(f)};
            const {real} decay = {exp}({lit(-lam)} * gap), phase = {lit(kph)} * u;
            const {real} ftx = {lit(-kx)} * decay * {sin}(phase);
            const {real} ftz = {lit(kz)} * decay * {cos}(phase);
            const {real} gx = ct * ftx + st * ftz, gz = ct * ftz - st * ftx;
            g[j] = gx;
            g[count + j] = gz;
            g[2 * count + j] = ({lit(-f)} - (z + ct * {lit(h)})) * gx - (c - (x + st * {lit(h)})) * gz;
        }}"""
    head = f"""    const {real} x = pose[0], z = pose[1], th = pose[2];
    int j;
    /* Γ of the coils (eqs. 3-6 on the rigid-body geometry) */"""
    if model._periodic:
        q = np.stack(model._quad, axis=1)  # (n, 4): Fx from sin, Fx from cos, Fz from sin, cos
        decls.append(t.array(f"{pre}_quad", q.reshape(-1)))
        c0 = float(model.coil_centres[0])
        body = f"""{head}
    if (th == 0) {{  /* nominal centres 270° apart: two trigonometric functions */
        const {real} amp = {exp}({lit(-lam)} * z), phi = {lit(kph)} * (x - {lit(c0)});
        const {real} s_ = amp * {sin}(phi), c_ = amp * {cos}(phi);
        for (j = 0; j < count; ++j) {{
            const {real} *q = {pre}_quad + 4 * coil[j];
            const {real} c = {pre}_centre[coil[j]];
            const {real} gx = q[0] * s_ + q[1] * c_, gz = q[2] * s_ + q[3] * c_;
            g[j] = gx;
            g[count + j] = gz;
            g[2 * count + j] = (x - c) * gz - ({lit(f)} + z + {lit(h)}) * gx;
        }}
    }} else {{
{general}
    }}
    return CB_OK;"""
    else:
        body = f"{head}\n    {{\n{general}\n    }}\n    return CB_OK;"
    kind = "nominal" if not model.coil_offsets.any() else "calibrated"
    about = (
        f"MaglevModel, {model.n_coils} coils, {kind} centres (first harmonic, seed 000 eqs. "
        "3-6). pose = (px [m], pz [m], theta [rad]), w = (Fx [N], Fz [N], Ty [N m])"
    )
    return ModelC("\n".join(decls), domain_c(model, t), body, about)


def profile_c(model: Any, t: CTarget, profile: tuple[str, str], what: str) -> ModelC:
    """The C of a :class:`~plants.maglev.profile.ProfileModel`'s Γ.

    ``profile`` = (declarations, body of ``static int <prefix>_profile(int k, real u,
    real gap, real out[3])``: ``(F^t_x, F^t_z, M)`` per ampere of coil ``k``, ``CB_OK`` or
    ``CB_DOMAIN``). The geometry (:func:`~plants.maglev.geometry.coil_frame`,
    :func:`~plants.maglev.geometry.stage_wrench`) and the floor on the field are here.

    Parameters
    ----------
    model : ProfileModel

    t : CTarget
        The real type of the C.

    profile : tuple of str
        (declarations, body), see above.
    what : str
        The model's description for the header comment.

    Returns
    -------
    ModelC
    """
    real, lit, pre = t.real, t.lit, t.prefix
    f, h = (float(v) for v in model._consts)
    floor = float(model.domain.gamma_floor)
    decls = "\n".join(
        [
            t.array(f"{pre}_centre", np.asarray(model.coil_centres)),
            profile[0],
            f"static int {pre}_profile(int k, {real} u, {real} gap, {real} out[3])\n"
            f"{{\n{profile[1]}\n}}",
        ]
    )
    body = f"""    const {real} x = pose[0], z = pose[1], th = pose[2];
    const {real} ct = {t.fn("cos")}(th), st = {t.fn("sin")}(th);
    {real} field = 0, pr[3];
    int j, rc;
    for (j = 0; j < count; ++j) {{
        const {real} c = {pre}_centre[coil[j]];
        const {real} dx = c - x, depth = z + {lit(f)};
        const {real} u = ct * dx + st * depth, gap = ct * depth - st * dx - {lit(f)};
        {real} gx, gz;
        rc = {pre}_profile(coil[j], u, gap, pr);
        if (rc != CB_OK) return rc;
        field += pr[0] * pr[0] + pr[1] * pr[1];
        gx = ct * pr[0] + st * pr[1];
        gz = ct * pr[1] - st * pr[0];
        g[j] = gx;
        g[count + j] = gz;
        g[2 * count + j] = ({lit(-f)} - (z + ct * {lit(h)})) * gx - (c - (x + st * {lit(h)})) * gz + pr[2];
    }}
    /* the floor on the field of the coils evaluated (PoseDomain.gamma_floor) */
    if (!(field >= {lit(floor * floor)})) return CB_DOMAIN;
    return CB_OK;"""
    return ModelC(decls, domain_c(model, t), body, what)


def harmonic_profile_c(model: Any, t: CTarget) -> tuple[str, str]:
    """The harmonic series of :class:`~plants.maglev.harmonic.HarmonicModel` in C.

    Parameters
    ----------
    model : HarmonicModel

    t : CTarget
        The real type of the C.

    Returns
    -------
    declarations, body : str
    """
    real, pre = t.real, t.prefix
    sin, cos, exp = t.fn("sin"), t.fn("cos"), t.fn("exp")
    nl = np.array([o * model._lam for o in model.orders])
    no = len(model.orders)
    a, ph = model.amplitudes, model.phases  # (n, orders, 2)
    decls = "\n".join(
        [
            t.array(f"{pre}_nl", nl),
            t.array(f"{pre}_ax", a[:, :, 0]),
            t.array(f"{pre}_phx", ph[:, :, 0]),
            t.array(f"{pre}_az", a[:, :, 1]),
            t.array(f"{pre}_phz", ph[:, :, 1]),
        ]
    )
    body = f"""    /* F^t_x = -sum A^x e^(-n lam g) sin(n lam u + phx), F^t_z = sum A^z e^(...) cos(...) */
    {real} ftx = 0, ftz = 0;
    int o;
    for (o = 0; o < {no}; ++o) {{
        const {real} decay = {exp}(-{pre}_nl[o] * gap), arg = {pre}_nl[o] * u;
        ftx -= {pre}_ax[k * {no} + o] * decay * {sin}(arg + {pre}_phx[k * {no} + o]);
        ftz += {pre}_az[k * {no} + o] * decay * {cos}(arg + {pre}_phz[k * {no} + o]);
    }}
    out[0] = ftx;
    out[1] = ftz;
    out[2] = 0;
    return CB_OK;"""
    return decls, body


def tabulated_profile_c(model: Any, t: CTarget, slack: float) -> tuple[str, str]:
    """The map of :class:`~plants.maglev.tabulated.TabulatedModel` in C: its spline
    coefficients as one ``static const`` array, the same interpolation as ``lookup``
    (``slack`` [m]: the round-off the map allows at its grid's ends).

    Parameters
    ----------
    model : TabulatedModel

    t : CTarget
        The real type of the C.

    slack : float
        [m].

    Returns
    -------
    declarations, body : str
    """
    _SLACK = slack
    real, lit, pre = t.real, t.lit, t.prefix
    g0, dg, ng, u0, du, nu, lam = model._scalars
    coef = model._coef  # (maps, gaps, intervals, 3, 4)
    decls = "\n".join(
        [
            f"/* spline coefficients of the map: (maps {coef.shape[0]}, gaps {ng}, intervals "
            f"{nu - 1}, (Fx, Fz, M), t^3 t^2 t 1) */",
            t.array(f"{pre}_coef", coef),
            t.int_array(f"{pre}_map", model._map),
        ]
    )
    outside = (
        "return CB_DOMAIN;  /* outside='error' */"
        if model.outside == "error"
        else "{ out[0] = 0; out[1] = 0; out[2] = 0; return CB_OK; }  /* outside='zero' */"
    )
    if ng == 2:
        blend = """    if (fg < 0) fg = 0;
    if (fg > 1) fg = 1;
    nodes[0] = 0; wt[0] = 1 - fg;
    nodes[1] = 1; wt[1] = fg;
    nodes[2] = 0; wt[2] = 0;
    nodes[3] = 0; wt[3] = 0;"""
    else:
        blend = f"""    {{  /* cubic Hermite in g with finite-difference slopes, as weights on 4 nodes */
        {real} s, s2, s3, wa, wb;
        int jg, jm, jp;
        if (fg < 0) fg = 0;
        if (fg > {lit(ng - 1.0)}) fg = {lit(ng - 1.0)};
        jg = (int)fg;
        if (jg > {ng - 2}) jg = {ng - 2};
        s = fg - ({real})jg;
        s2 = s * s;
        s3 = s * s * s;
        jm = jg > 0 ? jg - 1 : 0;
        jp = jg + 2 < {ng - 1} ? jg + 2 : {ng - 1};
        wa = (s3 - 2 * s2 + s) / ({real})(jg + 1 - jm);
        wb = (s3 - s2) / ({real})(jp - jg);
        nodes[0] = jm; wt[0] = -wa;
        nodes[1] = jg; wt[1] = 2 * s3 - 3 * s2 + 1 - wb;
        nodes[2] = jg + 1; wt[2] = -2 * s3 + 3 * s2 + wa;
        nodes[3] = jp; wt[3] = wb;
    }}"""
    body = f"""    {real} fg = (gap - {lit(g0)}) / {lit(dg)}, fu = (u - {lit(u0)}) / {lit(du)}, t, e, wt[4];
    {real} acc[3] = {{0, 0, 0}};
    int iu, nodes[4], q, r;
    if (!(fg >= {lit(-_SLACK / dg)} && fg <= {lit(ng - 1 + _SLACK / dg)}))
        return CB_DOMAIN;  /* the clearance is off the map */
    if (!(fu >= {lit(-_SLACK / du)} && fu <= {lit(nu - 1 + _SLACK / du)}))
        {outside}
    if (fu < 0) fu = 0;
    if (fu > {lit(nu - 1.0)}) fu = {lit(nu - 1.0)};
    iu = (int)fu;
    if (iu > {nu - 2}) iu = {nu - 2};
    t = (fu - ({real})iu) * {lit(du)};
{blend}
    for (q = 0; q < 4; ++q) {{
        const {real} *c = {pre}_coef + 12 * (({pre}_map[k] * {ng} + nodes[q]) * {nu - 1} + iu);
        for (r = 0; r < 3; ++r)
            acc[r] += (((c[4 * r] * t + c[4 * r + 1]) * t + c[4 * r + 2]) * t + c[4 * r + 3]) * wt[q];
    }}
    e = {t.fn("exp")}({lit(-lam)} * gap);
    out[0] = acc[0] * e;
    out[1] = acc[1] * e;
    out[2] = acc[2] * e;
    return CB_OK;"""
    return decls, body


def generate(
    model: EmittableModel,
    schemes: Sequence[CoilSchedule],
    *,
    peak: float,
    correction: tuple[FloatArray, FloatArray] | None = None,
    real: str = "double",
) -> CSource:
    """:func:`allocator.emit.generate` of a maglev model, its :func:`domain` recorded.

    ``peak`` [A] bounds every current (``CB_PEAK`` above it); ``correction`` is
    ``(gain, offset)`` per coil, commands = (i − offset) / gain.

    Parameters
    ----------
    model : object
        A maglev model (:class:`allocator.emit.EmittableModel`).
    schemes : list
        Schedules, each of a distinct ``n_active``.
    peak : float
        [A].
    correction : tuple of ndarray, optional
        ``(gain, offset)`` per coil.
    real : {"double", "float"}, optional

    Returns
    -------
    CSource

    Raises
    ------
    ProblemError
        As :func:`allocator.emit.generate`, or a model whose domain cannot be read.
    """
    if not isinstance(model, EmittableModel):
        raise ProblemError(f"model: expected a model with emit_c, got {type(model).__name__}")
    src = _generate(model, schemes, peak=peak, correction=correction, real=real, field="schemes")
    dom = domain(model) if isinstance(model, HasPoseDomain | HasAngleRange) else None
    return dataclasses.replace(src, domain=dom)
