"""Generated C99 of the planar actuator's Γ and its 2-D schedule (:mod:`allocator.emit`).

:func:`planar_c` is :meth:`PlanarModel.emit_c <plants.maglev.planar.model.PlanarModel.emit_c>`:
the pose-aware first-harmonic Γ (6 × 84) as C, and :func:`planar_schedule_c` the
raised-cosine schedule of :class:`~plants.maglev.planar.schedule.PlanarSchedule` as C
(the active set and the weights). Parameters are baked in as constants, as for the
linear actuator (:mod:`plants.maglev.codegen`, which re-exports both).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from allocator.emit import CTarget, ModelC, ScheduleC
from allocator.errors import ProblemError

__all__ = ["planar_c", "planar_schedule_c"]


def planar_c(model: Any, t: CTarget) -> ModelC:
    """The C of :class:`~plants.maglev.planar.model.PlanarModel`'s Γ (its ``emit_c``).

    At zero rotation the basis form of the numpy path (Γ of coil j = C_j v(p), the
    (6, 16) blocks of ``_flat_basis`` as one ``static const`` array: one exp and two
    sin/cos pairs per pose); otherwise steps 1-4 of the model's docstring per coil (R, q,
    the wave force, the end torque, F = R Fᵗ, T = R Tᵗ + r × F). Its domain: the gap in
    (0, pz_max], |r| <= max_rotation, the magnet face's lowest corner above the coils.

    Parameters
    ----------
    model : PlanarModel

    t : CTarget
        The real type of the C.

    Returns
    -------
    ModelC

    Notes
    -----
    The domain's C is :func:`_domain_c`, Γ's :func:`_gamma_c`.
    """
    pre = t.prefix
    n = model.n_coils
    decls = "\n".join(
        [
            t.array(f"{pre}_cx", model.coil_positions[:, 0]),
            t.array(f"{pre}_cy", model.coil_positions[:, 1]),
            t.int_array(f"{pre}_o", model.coil_orientations),
            f"/* the basis form at zero rotation: Γ[r] of coil j = sum_q basis[(j*6 + r)*16 + q] "
            f"v[q] ({n} coils × 6 × 16) */",
            t.array(f"{pre}_basis", model._basis),
        ]
    )
    domain = _domain_c(model, t)
    gamma = _gamma_c(model, t)
    about = (
        f"PlanarModel, {n} coils (HPPA-like, first harmonic). pose = (px, py, pz [m], rx, ry, "
        "rz [rad]), w = (Fx, Fy, Fz [N], Tx, Ty, Tz [N m]) about the centre of mass, world axes"
    )
    return ModelC(decls, domain, gamma, about)


def _domain_c(model: Any, t: CTarget) -> str:
    """The body of ``<prefix>_domain``: gap, rotation and lowest corner (:func:`planar_c`)."""
    lit = t.lit
    sin, cos, fabs = t.fn("sin"), t.fn("cos"), t.fn("fabs")
    p = model.params
    lim, half = float(p.max_rotation), 0.5 * float(p.array_side)
    return f"""    /* 0 < pz <= pz_max (the field above the floor), |r| <= max_rotation, and the
       magnet face's lowest corner above the coil plane */
    if (!(pose[2] > 0 && pose[2] <= {lit(model.pz_max)})) return CB_DOMAIN;
    if (!({fabs}(pose[3]) <= {lit(lim)} && {fabs}(pose[4]) <= {lit(lim)}
          && {fabs}(pose[5]) <= {lit(lim)}))
        return CB_DOMAIN;
    if (!(pose[2] - {lit(half)} * ({fabs}({sin}(pose[4])) + {fabs}({cos}(pose[4]) * {sin}(pose[3]))) > 0))
        return CB_DOMAIN;
    return CB_OK;"""


def _gamma_c(model: Any, t: CTarget) -> str:
    """The body of ``<prefix>_gamma``: the basis form at zero rotation, else steps 1-4 of
    the model's docstring per coil (:func:`planar_c`)."""
    real, lit, pre = t.real, t.lit, t.prefix
    sin, cos, exp = t.fn("sin"), t.fn("cos"), t.fn("exp")
    k_, kz, kt, lam, kph, h = (float(v) for v in model._consts)
    return f"""    const {real} px = pose[0], py = pose[1], pz = pose[2];
    int j, r, q;
    if (pose[3] == 0 && pose[4] == 0 && pose[5] == 0) {{  /* R = I: the basis form */
        const {real} amp = {exp}({lit(-lam)} * pz), arm = pz + {lit(h)};
        const {real} tr[4] = {{{sin}({lit(kph)} * px), {cos}({lit(kph)} * px),
                              {sin}({lit(kph)} * py), {cos}({lit(kph)} * py)}};
        {real} v[16];
        for (q = 0; q < 4; ++q) {{
            const {real} a = amp * tr[q];
            v[4 * q] = a;
            v[4 * q + 1] = a * px;
            v[4 * q + 2] = a * py;
            v[4 * q + 3] = a * arm;
        }}
        for (j = 0; j < count; ++j) {{  /* the six rows side by side, each summed in q */
            const {real} *b = {pre}_basis + 96 * coil[j];
            {real} acc[6] = {{0, 0, 0, 0, 0, 0}};
            for (q = 0; q < 16; ++q)
                for (r = 0; r < 6; ++r) acc[r] += b[16 * r + q] * v[q];
            for (r = 0; r < 6; ++r) g[r * count + j] = acc[r];
        }}
        return CB_OK;
    }}
    {{
        const {real} cx = {cos}(pose[3]), sx = {sin}(pose[3]), cy = {cos}(pose[4]);
        const {real} sy = {sin}(pose[4]), cz = {cos}(pose[5]), sz = {sin}(pose[5]);
        /* R = Rz(rz) Ry(ry) Rx(rx), row-major */
        const {real} r00 = cz * cy, r01 = cz * sy * sx - sz * cx, r02 = cz * sy * cx + sz * sx;
        const {real} r10 = sz * cy, r11 = sz * sy * sx + cz * cx, r12 = sz * sy * cx - cz * sx;
        const {real} r20 = -sy, r21 = cy * sx, r22 = cy * cx;
        (void)q;
        for (j = 0; j < count; ++j) {{
            const int k = coil[j], o = {pre}_o[k];
            const {real} dx = {pre}_cx[k] - px, dy = {pre}_cy[k] - py, dz = -pz;
            /* q = Rᵀ (c − p): the coil centre in translator axes */
            const {real} qx = dx * r00 + dy * r10 + dz * r20;
            const {real} qy = dx * r01 + dy * r11 + dz * r21;
            const {real} qz = dx * r02 + dy * r12 + dz * r22;
            const {real} u = o ? qy : qx, w = o ? qx : qy, gap = -qz;
            const {real} decay = {exp}({lit(-lam)} * gap);
            const {real} fpar = {lit(-k_)} * decay * {sin}({lit(kph)} * u);
            const {real} fz = {lit(kz)} * decay * {cos}({lit(kph)} * u);
            const {real} tq = (o ? -1 : 1) * ({lit(kt)} * decay * {sin}({lit(kph)} * w));
            /* the wave's axis: R's column o; Fz along R's column 2 */
            const {real} a0 = o ? r01 : r00, a1 = o ? r11 : r10, a2 = o ? r21 : r20;
            const {real} f0 = fpar * a0 + fz * r02, f1 = fpar * a1 + fz * r12;
            const {real} f2 = fpar * a2 + fz * r22;
            /* r = c − p_cm, p_cm = p + R (0, 0, h) */
            const {real} e0 = dx - {lit(h)} * r02, e1 = dy - {lit(h)} * r12;
            const {real} e2 = dz - {lit(h)} * r22;
            g[j] = f0;
            g[count + j] = f1;
            g[2 * count + j] = f2;
            g[3 * count + j] = tq * a0 + e1 * f2 - e2 * f1;
            g[4 * count + j] = tq * a1 + e2 * f0 - e0 * f2;
            g[5 * count + j] = tq * a2 + e0 * f1 - e1 * f0;
        }}
    }}
    return CB_OK;"""


def _largest_gap(schedule: Any) -> float:
    """The largest gap [m] ``schedule.contains`` covers at the stroke's centre, zero
    rotation: read off the schedule's own test, exactly (bisection over the doubles in
    (0, 1] m, whose bit patterns are ordered), so the C's bound is the Python one."""

    def covered(bits: int) -> bool:
        z = float(np.array(bits, dtype=np.int64).view(np.float64))
        return bool(schedule.contains(np.array([[0.0, 0.0, z, 0.0, 0.0, 0.0]]))[0])

    lo = int(np.array(5e-324).view(np.int64))
    hi = int(np.array(1.0).view(np.int64))
    if not covered(lo) or covered(hi):
        raise ProblemError("schedule: expected it to cover small gaps and not 1 m at the centre")
    while hi - lo > 1:  # covered(lo), not covered(hi)
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if covered(mid) else (lo, mid)
    return float(np.array(lo, dtype=np.int64).view(np.float64))


def _active_c(schedule: Any, t: CTarget, MAX_GAP: float) -> str:
    """The body of ``<prefix>_active``: the stroke, the raised cosine of every coil and
    the active set in index order padded with weight-0 coils (:func:`planar_schedule_c`)."""
    real, lit, pre = t.real, t.lit, t.prefix
    cos, fabs = t.fn("cos"), t.fn("fabs")
    model = schedule.model
    p = schedule.params
    n, a = model.n_coils, schedule.n_active
    (x0, x1), (y0, y1) = schedule.stroke
    lim, ramp = float(p.max_rotation), float(p.ramp)
    return f"""    const {real} px = pose[0], py = pose[1], pz = pose[2];
    {real} dall[{n}], r00 = 1, r01 = 0, r10 = 0, r11 = 1, r20 = 0, r21 = 0;
    int k, on = 0, off;
    if (!(px >= {lit(x0)} && px <= {lit(x1)} && py >= {lit(y0)} && py <= {lit(y1)}
          && pz > 0 && pz <= {lit(MAX_GAP)} && {fabs}(pose[3]) <= {lit(lim)}
          && {fabs}(pose[4]) <= {lit(lim)} && {fabs}(pose[5]) <= {lit(lim)}))
        return CB_OUTSIDE;
    if (!(pose[3] == 0 && pose[4] == 0 && pose[5] == 0)) {{
        const {real} cx = {cos}(pose[3]), sx = {t.fn("sin")}(pose[3]), cy = {cos}(pose[4]);
        const {real} sy = {t.fn("sin")}(pose[4]), cz = {cos}(pose[5]), sz = {t.fn("sin")}(pose[5]);
        r00 = cz * cy;
        r01 = cz * sy * sx - sz * cx;
        r10 = sz * cy;
        r11 = sz * sy * sx + cz * cx;
        r20 = -sy;
        r21 = cy * sx;
    }}
    /* the raised cosine of every coil: s = max(|qx| + hx, |qy| + hy) − (a/2 − m_e) */
    for (k = 0; k < {n}; ++k) {{
        const {real} dx = {pre}_cx[k] - px, dy = {pre}_cy[k] - py, dz = -pz;
        const {real} qx = r00 * dx + r10 * dy + r20 * dz, qy = r01 * dx + r11 * dy + r21 * dz;
        const {real} sa = {fabs}(qx) + {pre}_hx[k], sb = {fabs}(qy) + {pre}_hy[k];
        const {real} s = (sa > sb ? sa : sb) - {lit(schedule._inner)};
        dall[k] = s <= 0 ? 1 : (s >= {lit(ramp)} ? 0 : {lit(0.5)} + {lit(0.5)} * {cos}(s * {lit(math.pi / ramp)}));
        on += dall[k] > 0;
    }}
    if (on > {a}) return CB_DOMAIN;  /* impossible: n_active is the exact capacity */
    /* the coils with d > 0 in index order, then the lowest-numbered others (d = 0) */
    off = on;
    on = 0;
    for (k = 0; k < {n}; ++k) {{
        if (dall[k] > 0) {{
            coil[on] = k;
            d[on++] = dall[k];
        }} else if (off < {a}) {{
            coil[off] = k;
            d[off++] = 0;
        }}
    }}
    return CB_OK;"""


def _rank_check_c(schedule: Any, t: CTarget) -> str:
    """The body of ``<prefix>_check``: σ_min(S Γ D^½) >= sigma_floor as a Cholesky
    factorisation (:func:`planar_schedule_c`)."""
    real, lit = t.real, t.lit
    sqrt = t.fn("sqrt")
    scale = [float(v) for v in schedule._scale]
    return f"""    /* sigma_min(S Γ D^½) >= floor  <=>  S Γ D Γᵀ S − floor² I is positive definite */
    static const {real} sc[6] = {{{", ".join(lit(v) for v in scale)}}};
    {real} m[36], s;
    int r, c, q;
    (void)pose;
    for (r = 0; r < 6; ++r)
        for (c = 0; c <= r; ++c)
            m[r * 6 + c] = sc[r] * sc[c] * gram[r * 6 + c] - (r == c ? {lit(schedule.sigma_floor**2)} : 0);
    for (c = 0; c < 6; ++c) {{
        s = m[c * 6 + c];
        for (q = 0; q < c; ++q) s -= m[c * 6 + q] * m[c * 6 + q];
        if (!(s > 0)) return CB_SINGULAR;
        m[c * 6 + c] = {sqrt}(s);
        for (r = c + 1; r < 6; ++r) {{
            s = m[r * 6 + c];
            for (q = 0; q < c; ++q) s -= m[r * 6 + q] * m[c * 6 + q];
            m[r * 6 + c] = s / m[c * 6 + c];
        }}
    }}
    return CB_OK;"""


def planar_schedule_c(schedule: Any, t: CTarget) -> ScheduleC:
    """The C of :class:`~plants.maglev.planar.schedule.PlanarSchedule` (an
    :class:`allocator.emit.ScheduleC`): the raised cosine of every coil over the footprint,
    the coils with d > 0 in index order padded with the lowest-numbered others, the stroke,
    and its rank test σ_min(S Γ D^½) >= sigma_floor as the Cholesky factorisation of
    S Γ D Γᵀ S − floor² I (CB_SINGULAR where it fails: the Python test's first step; at
    σ_min within rounding of the floor the Python path's eigenvalue decides).

    Parameters
    ----------
    schedule : PlanarSchedule

    t : CTarget
        The real type of the C.

    Returns
    -------
    ScheduleC

    Notes
    -----
    The active set's C is :func:`_active_c`, the rank test's :func:`_rank_check_c`.
    """
    pre = t.prefix
    MAX_GAP = _largest_gap(schedule)
    model = schedule.model
    p = schedule.params
    n, a = model.n_coils, schedule.n_active
    (x0, x1), (y0, y1) = schedule.stroke
    lim = float(p.max_rotation)
    decls = "\n".join(
        [
            t.array(f"{pre}_cx", model.coil_positions[:, 0]),
            t.array(f"{pre}_cy", model.coil_positions[:, 1]),
            t.array(f"{pre}_hx", schedule._hx),
            t.array(f"{pre}_hy", schedule._hy),
        ]
    )
    active = _active_c(schedule, t, MAX_GAP)
    check = _rank_check_c(schedule, t)
    what = (
        f"PlanarSchedule: {a} active coils of {n} (raised cosine over the footprint, padded "
        f"with weight-0 coils), stroke px [{x0!r}, {x1!r}] m, py [{y0!r}, {y1!r}] m, "
        f"0 < pz <= {MAX_GAP!r} m, |r| <= {lim!r} rad; sigma_min floor {schedule.sigma_floor!r} N/A"
    )
    return ScheduleC(decls, active, what, check, sparse=True)
