"""A tabulated effectiveness model of the maglev actuator: wrench-per-ampere maps.

Lookup-table wrench models (Rovers 2012; Trakarnchaiyo & Khamesee 2023) replace the ideal
Γ by what was measured or computed. A map gives, per coil (or one map shared by all
coils), the translator-frame force :math:`(F^t_x, F^t_z)` [N/A] and the moment :math:`M`
about the coil's force point [N·m/A] on a grid over

* the coil-local coordinate :math:`u = c_k - p_x` of the force point (uniform step; the
  project's convention, :func:`~plants.maglev.geometry.coil_frame` at θ = 0), and
* the clearance :math:`g` (uniform step, at least two values).

:func:`~plants.maglev.geometry.stage_wrench` turns them into Γ about the centre of mass,
and θ enters through the geometry, as in every maglev model.

Interpolation. In :math:`u`, a not-a-knot cubic spline per clearance node (C², from
:class:`scipy.interpolate.CubicSpline`). In :math:`g`, the values times
:math:`e^{\\lambda g}` (which removes the first harmonic's decay) are interpolated by a
cubic Hermite with the finite-difference slopes of the nodes (Catmull-Rom inside,
one-sided at the ends): C¹, and exactly linear for a two-node map. The currents of eq. 16
are then continuous in the pose with continuous first derivatives.

Outside the grid. A clearance outside the map raises a :class:`~allocator.ProblemError`
naming ``pz``. A coordinate outside the :math:`u` range is zero force when the map says so
(``outside="zero"``: a map that extends past where the field vanishes), and otherwise a
:class:`~allocator.ProblemError` naming the coil (``outside="error"``: a measured map
knows nothing beyond its sweep).

File formats (:meth:`TabulatedModel.save`, :meth:`TabulatedModel.load`): ``.npz`` with the
arrays ``u`` [m], ``gaps`` [m], ``values`` (maps, 3, gaps, u) in [N/A, N/A, N·m/A],
``coil_offsets`` [m] and ``outside``; CSV with ``#`` header lines that name the units and
one row ``map, gap_m, u_m, fx_N_per_A, fz_N_per_A, moment_Nm_per_A`` per grid point,
written ``%.17g`` (round-trip exact). ``map`` is the coil index, or ``-1`` for a map shared
by all coils. :meth:`TabulatedModel.load` raises :class:`~allocator.ProblemError` naming
the file and the field for empty, truncated, corrupt or inconsistent content (a ``map``
column that is neither ``-1`` throughout nor the coil indices, a header field that is not
numbers, arrays of the wrong type); a file that cannot be opened keeps its ``OSError``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from allocator.arrays import FloatArray, IntArray
from allocator.commutation import CoilSchedule
from allocator.emit import ClosedFormKernel, CTarget
from allocator.errors import OutOfDomain, ProblemError

from . import tabulated_files
from .params import MaglevParameters
from .profile import ProfileModel
from .tabulated_files import CSV_COLUMNS
from .true import TrueMaglevActuator

__all__ = ["CSV_COLUMNS", "MAX_KERNEL_COEFFICIENTS", "MAX_MAP_VALUES", "TabulatedModel"]

_OUTSIDE = ("zero", "error")
#: The largest map (in spline coefficients) whose plans take a compiled kernel
#: (:meth:`TabulatedModel.closed_form_kernel`): 2¹⁸; the fitted map holds 4.6·10⁴.
MAX_KERNEL_COEFFICIENTS = 2**18
#: The largest map, in values (maps · 3 · gaps · coordinates): 2**22, whose spline
#: coefficients take 128 MiB. The oracle map of ``coilbench commutation`` holds 1.5e5
#: (2401 coordinates at 21 clearances); a fitted map at most 3e5 per clearance.
MAX_MAP_VALUES = 2**22
_SLACK = 1e-12  # [m] grid ends: round-off of a coordinate at the last node


def _check_size(values: int) -> None:
    """Refuse a map of more than :data:`MAX_MAP_VALUES` values before it is allocated."""
    if values > MAX_MAP_VALUES:
        raise ProblemError(
            f"u, gaps: the grid would need {values} map values, more than the "
            f"{MAX_MAP_VALUES} a map may hold (a coarser grid)"
        )


def _real(a: object, name: str) -> FloatArray:
    """``a`` as float64 if it holds real numbers (never complex, text, objects or booleans)."""
    raw = np.asarray(a) if not isinstance(a, str) else np.array(a)
    if raw.dtype.kind not in "iuf":
        raise ProblemError(f"{name}: expected real numbers, got {raw.dtype} {a!r:.80}")
    return np.array(raw, dtype=np.float64)


def _uniform(a: object, name: str, minimum: int) -> tuple[FloatArray, float]:
    """A finite, increasing, uniform grid of at least ``minimum`` nodes and its step."""
    g = _real(a, name)
    if g.ndim != 1 or g.size < minimum or not np.isfinite(g).all():
        raise ProblemError(f"{name}: expected >= {minimum} finite grid values, got {a!r}")
    step = np.diff(g)
    h = float((g[-1] - g[0]) / (g.size - 1))
    if not (step > 0).all() or np.abs(step - h).max() > 1e-9 * max(h, abs(g).max()):
        raise ProblemError(f"{name}: the grid must be increasing with a uniform step, got {g}")
    g.setflags(write=False)
    return g, h


class TabulatedModel(ProfileModel):
    """Γ from tabulated per-coil (or shared) maps: an :class:`allocator.EffectivenessModel`.

    Parameters
    ----------
    params
        Device parameters (pitch, force depth, centre-of-mass height).
    u
        Coil-local coordinates of the grid [m], uniform and increasing (>= 4 nodes).
    gaps
        Clearances of the grid [m], uniform and increasing (>= 2 nodes), > 0.
    values
        :math:`(F^t_x, F^t_z, M)` per ampere [N/A, N/A, N·m/A], shape
        (maps, 3, len(gaps), len(u)) with ``maps`` = 1 (shared) or ``n_coils``.
    coil_offsets
        Coil-centre offsets [m] from the nominal centres (where each coil's map sits),
        shape (n_coils,); ``None`` = 0.
    outside
        ``"zero"`` or ``"error"``: what a coordinate outside the ``u`` grid gives.

    Notes
    -----
    Pose ``(px, pz, theta)``, wrench ``[Fx, Fz, Ty]`` per ampere and the pose domain as in
    :class:`~plants.maglev.model.MaglevModel`.
    """

    def __init__(
        self,
        params: MaglevParameters,
        u: object,
        gaps: object,
        values: object,
        coil_offsets: object = None,
        outside: str = "error",
    ) -> None:
        if coil_offsets is not None:
            coil_offsets = _real(coil_offsets, "coil_offsets")
        self._init_geometry(params, coil_offsets)
        n = self.n_coils
        if not isinstance(outside, str) or outside not in _OUTSIDE:
            raise ProblemError(f"outside: expected one of {_OUTSIDE}, got {outside!r}")
        self.outside = outside
        self.u, self._du = _uniform(u, "u", 4)
        self.gaps, self._dg = _uniform(gaps, "gaps", 2)
        if not self.gaps[0] > 0:
            raise ProblemError(f"gaps: clearances must be > 0 m, got {self.gaps[0]}")
        want = f"(1 or {n}, 3, {self.gaps.size}, {self.u.size})"
        if isinstance(values, str):
            raise ProblemError(f"values: expected shape {want}, got the text {values!r:.40}")
        v = _real(values, "values")
        if (
            v.ndim != 4
            or v.shape[0] not in (1, n)
            or v.shape[1:] != (3, self.gaps.size, self.u.size)
        ):
            raise ProblemError(f"values: expected shape {want}, got {v.shape}")
        if v.size > MAX_MAP_VALUES:
            raise ProblemError(
                f"values: {v.size} map values {v.shape} exceed the {MAX_MAP_VALUES} a map may "
                "hold (its spline keeps four coefficients per value)"
            )
        if not np.isfinite(v).all():
            idx = tuple(int(i) for i in np.argwhere(~np.isfinite(v))[0])
            raise ProblemError(f"values{list(idx)}: must be finite, got {v[idx]}")
        v.setflags(write=False)
        self.values = v
        self._map = np.zeros(n, dtype=np.intp) if v.shape[0] == 1 else np.arange(n)
        self._lam = float(params.lam)
        # cubic-spline coefficients in u of values · e^{λ g}, per (map, gap node):
        # (maps, gaps, intervals, 3, 4), powers t³, t², t, 1 of t = u − u_i [m]
        scaled = v * np.exp(self._lam * self.gaps)[None, None, :, None]
        spline = CubicSpline(self.u, np.moveaxis(scaled, 3, 0), axis=0)
        self._coef = np.ascontiguousarray(np.transpose(spline.c, (2, 4, 1, 3, 0)))
        self._coef_t = np.ascontiguousarray(self._coef.reshape(-1, 12).T)
        self._rows: list[Any] | None = None  # the same coefficients as Python floats (lazily)
        # the grid as Python numbers for the one-pose path
        self._scalars = (
            float(self.gaps[0]),
            self._dg,
            int(self.gaps.size),
            float(self.u[0]),
            self._du,
            int(self.u.size),
            self._lam,
        )
        self._map_list = [int(i) for i in self._map]

    @property
    def shared(self) -> bool:
        """True when one map serves every coil."""
        return bool(self.values.shape[0] == 1)

    def __repr__(self) -> str:
        kind = "shared map" if self.shared else "per-coil maps"
        return (
            f"TabulatedModel({self.n_coils} coils, {kind}, u {self.u[0] * 1e3:.4g}.."
            f"{self.u[-1] * 1e3:.4g} mm, gaps {self.gaps[0] * 1e3:.4g}.."
            f"{self.gaps[-1] * 1e3:.4g} mm)"
        )

    # ---- interpolation -------------------------------------------------------------------
    def _gap_error(self, gap: float) -> OutOfDomain:
        lo, hi = self.gaps[0], self.gaps[-1]
        return OutOfDomain(
            f"pz: the coil clearance {gap * 1e3:.6g} mm is outside the map's "
            f"[{lo * 1e3:.6g}, {hi * 1e3:.6g}] mm"
        )

    def _u_error(self, coil: int, u: float) -> OutOfDomain:
        return OutOfDomain(
            f"px: coil {coil}'s coordinate u = c_k - px = {u * 1e3:.6g} mm is outside the "
            f"map's [{self.u[0] * 1e3:.6g}, {self.u[-1] * 1e3:.6g}] mm (outside='error')"
        )

    def lookup(self, u: FloatArray, gap: FloatArray, coils: IntArray) -> FloatArray:
        """Interpolated :math:`(F^t_x, F^t_z, M)` per ampere, shape (3, *u.shape).

        ``u``, ``gap`` [m] and ``coils`` broadcast to one shape.

        Parameters
        ----------
        u : ndarray
            Coil-local coordinates [m].
        gap : ndarray
            Clearances [m].
        coils : ndarray of int
            The coils (their maps; all 0 for a shared map).

        Returns
        -------
        ndarray, shape (3, *u.shape)

        Raises
        ------
        OutOfDomain
            With ``outside="error"``, a point beyond the map.
        """
        u, gap, coils = np.broadcast_arrays(u, gap, coils)
        g0, dg, ng = float(self.gaps[0]), self._dg, self.gaps.size
        fg = (gap - g0) / dg
        if not (fg.min() >= -_SLACK / dg and fg.max() <= ng - 1 + _SLACK / dg):
            raise self._gap_error(float(gap.flat[np.argmax((fg < 0) | (fg > ng - 1))]))
        u0, du, nu = float(self.u[0]), self._du, self.u.size
        fu = (u - u0) / du
        inside = (fu >= -_SLACK / du) & (fu <= nu - 1 + _SLACK / du)
        if self.outside == "error" and not inside.all():
            j = np.unravel_index(int(np.argmax(~inside)), inside.shape)
            raise self._u_error(int(coils[j]), float(u[j]))
        shape = u.shape
        fu, fg = fu.reshape(-1), fg.reshape(-1)
        iu = np.floor(fu).astype(np.intp)
        if not inside.all() or (iu > nu - 2).any() or (iu < 0).any():  # the grid's ends
            np.clip(fu, 0.0, nu - 1.0, out=fu)
            iu = np.minimum(np.floor(fu), nu - 2).astype(np.intp)
        t = fu - iu
        t *= du
        if ng == 2:  # one interval: linear in g
            np.clip(fg, 0.0, 1.0, out=fg)
            nodes: tuple[tuple[Any, Any], ...] = ((0, 1.0 - fg), (1, fg))
        else:
            # cubic Hermite in g with finite-difference slopes, as weights on 4 nodes
            np.clip(fg, 0.0, ng - 1.0, out=fg)
            jg = np.minimum(np.floor(fg), ng - 2).astype(np.intp)
            s = fg - jg
            s2, s3 = s * s, s * s * s
            h00, h01 = 2 * s3 - 3 * s2 + 1, -2 * s3 + 3 * s2
            h10, h11 = s3 - 2 * s2 + s, s3 - s2
            jm, jp = np.maximum(jg - 1, 0), np.minimum(jg + 2, ng - 1)
            a, b = h10 / (jg + 1 - jm), h11 / (jp - jg)
            nodes = ((jm, -a), (jg, h00 - b), (jg + 1, h01 + a), (jp, b))
        # one row of 12 coefficients per (map, gap node, interval): gathered per column
        base = iu if self.shared else self._map[coils.reshape(-1)] * (ng * (nu - 1)) + iu
        rows = self._coef_t
        take = np.take
        out = np.zeros((3, t.size))
        for node, weight in nodes:
            idx = base + node * (nu - 1)
            for r in range(3):
                c0, c1, c2, c3 = (take(rows[4 * r + q], idx) for q in range(4))
                c0 *= t
                c0 += c1
                c0 *= t
                c0 += c2
                c0 *= t
                c0 += c3
                c0 *= weight
                out[r] += c0
        out = out.reshape(3, *shape)
        out *= np.exp(-self._lam * gap)
        if self.outside == "zero":
            out *= inside
        return out

    def _lookup_one(self, k: int, u: float, gap: float) -> tuple[float, float, float]:
        """:meth:`lookup` of one coil on Python floats (the same interpolation).

        Within the grid's round-off slack at its ends the end interval's polynomial is
        evaluated a hair outside it, as the array path clips to the same value.
        """
        rows = self._rows
        if rows is None:
            rows = self._rows = self._coef.reshape(*self._coef.shape[:3], 12).tolist()
        g0, dg, ng, u0, du, nu, lam = self._scalars
        fg = (gap - g0) / dg
        if not (-_SLACK / dg <= fg <= ng - 1 + _SLACK / dg):
            raise self._gap_error(gap)
        fu = (u - u0) / du
        if not (-_SLACK / du <= fu <= nu - 1 + _SLACK / du):
            if self.outside == "error":
                raise self._u_error(k, u)
            return 0.0, 0.0, 0.0
        iu = int(fu)  # truncation: 0 for the slack below the first node
        if iu > nu - 2:
            iu = nu - 2
        t = (fu - iu) * du
        m = rows[self._map_list[k]]
        e = math.exp(-lam * gap)
        if ng == 2:  # linear in g between the two nodes
            a, b = m[0][iu], m[1][iu]
            x0 = ((a[0] * t + a[1]) * t + a[2]) * t + a[3]
            x1 = ((b[0] * t + b[1]) * t + b[2]) * t + b[3]
            z0 = ((a[4] * t + a[5]) * t + a[6]) * t + a[7]
            z1 = ((b[4] * t + b[5]) * t + b[6]) * t + b[7]
            m0 = ((a[8] * t + a[9]) * t + a[10]) * t + a[11]
            m1 = ((b[8] * t + b[9]) * t + b[10]) * t + b[11]
            return (x0 + fg * (x1 - x0)) * e, (z0 + fg * (z1 - z0)) * e, (m0 + fg * (m1 - m0)) * e
        jg = min(max(math.floor(fg), 0), ng - 2)
        s = min(max(fg, 0.0), ng - 1.0) - jg
        s2, s3 = s * s, s * s * s
        jm, jp = max(jg - 1, 0), min(jg + 2, ng - 1)
        wa, wb = (s3 - 2 * s2 + s) / (jg + 1 - jm), (s3 - s2) / (jp - jg)
        nodes = (
            (jm, -wa),
            (jg, 2 * s3 - 3 * s2 + 1 - wb),
            (jg + 1, 3 * s2 - 2 * s3 + wa),
            (jp, wb),
        )
        fx = fz = mo = 0.0
        for node, w in nodes:
            c = m[node][iu]
            fx += w * (((c[0] * t + c[1]) * t + c[2]) * t + c[3])
            fz += w * (((c[4] * t + c[5]) * t + c[6]) * t + c[7])
            mo += w * (((c[8] * t + c[9]) * t + c[10]) * t + c[11])
        return fx * e, fz * e, mo * e

    def _profile(self, u: FloatArray, gap: FloatArray, coils: IntArray) -> tuple[Any, Any, Any]:
        """The interpolated map (:meth:`lookup`)."""
        ftx, ftz, mom = self.lookup(u, gap, coils)
        return ftx, ftz, mom

    def _profile_one(self, k: int, u: float, gap: float) -> tuple[float, float, float]:
        """The interpolated map on floats (:meth:`_lookup_one`)."""
        return self._lookup_one(k, u, gap)

    def closed_form_kernel(
        self, schedule: CoilSchedule, *, build: bool = True
    ) -> ClosedFormKernel | None:
        """The compiled closed form for :meth:`allocator.Plan.run`, or None; also None for
        a map of more than :data:`MAX_KERNEL_COEFFICIENTS` spline coefficients.

        The plan builds a kernel once it has run 2¹⁷ samples through numpy, the samples a
        0.3 s compile is worth; a large map compiles for far longer (the oracle map of
        ``coilbench commutation``, 6.0·10⁵ coefficients, a 13 MB source: 0.9 s to generate
        and 7.2 s to compile here, against 0.14 s and 0.54 s for the fitted map's 4.6·10⁴),
        so its plans keep the numpy path. Such a map still
        exports as C (:func:`allocator.emit.generate`).

        Parameters
        ----------
        schedule : object
            The plan's schedule.
        build : bool, optional
            Compile when no cached kernel exists.

        Returns
        -------
        ClosedFormKernel or None
        """
        if self._coef.size > MAX_KERNEL_COEFFICIENTS:
            return None
        return super().closed_form_kernel(schedule, build=build)

    def _emit_profile(self, target: CTarget) -> tuple[str, str]:
        """The map in C: its spline coefficients as ``static const`` arrays, the same
        interpolation as :meth:`lookup` (:func:`plants.maglev.codegen.tabulated_profile_c`)."""
        from .codegen import tabulated_profile_c

        return tabulated_profile_c(self, target, _SLACK)

    # ---- construction from other sources -------------------------------------------------
    @classmethod
    def from_model(
        cls,
        model: Any,
        u: object,
        gaps: object,
        *,
        coil: int | None = None,
        outside: str = "zero",
    ) -> TabulatedModel:
        """Tabulate another maglev model's per-coil profile at θ = 0.

        ``model`` is any maglev effectiveness model (``params``, ``coil_centres``); the
        map of ``coil`` (default: one map per coil) is read from its Γ at the poses that
        put the coil's force point at each ``(u, gap)``; the coil offsets are the model's
        (a shared map sits at every coil's centre).

        Parameters
        ----------
        model : object
            A maglev effectiveness model.
        u : array_like
            Uniform coil-local coordinates [m].
        gaps : array_like
            Uniform clearances [m].
        coil : int, optional
            Tabulate this coil only, as a shared map.
        outside : {"zero", "error"}, optional
            Beyond the map: zero force, or :class:`~allocator.OutOfDomain`.

        Returns
        -------
        TabulatedModel

        Raises
        ------
        ProblemError
            A grid that is not uniform or too large, or an unknown coil.
        """
        params = getattr(model, "params", None)
        if not isinstance(params, MaglevParameters) or not hasattr(model, "coil_centres"):
            raise ProblemError(
                f"model: expected a maglev effectiveness model (params, coil_centres), got "
                f"{type(model).__name__}"
            )
        uu, _ = _uniform(u, "u", 4)
        gg, _ = _uniform(gaps, "gaps", 2)
        n = int(params.n_coils)
        if coil is not None and (
            isinstance(coil, bool) or not isinstance(coil, int | np.integer) or not 0 <= coil < n
        ):
            raise ProblemError(f"coil: expected a coil index 0..{n - 1} or None, got {coil!r}")
        ks = range(n) if coil is None else (int(coil),)
        f, h = float(params.force_depth), float(params.com_height)
        _check_size(len(ks) * 3 * gg.size * uu.size)
        values = np.empty((len(ks), 3, gg.size, uu.size))
        for m, k in enumerate(ks):
            for j, g in enumerate(gg):
                x = float(model.coil_centres[k]) - uu
                poses = np.stack([x, np.full_like(x, g), np.zeros_like(x)], axis=1)
                gam = model.effectiveness(poses, np.full((x.size, 1), k))[:, :, 0]
                fx, fz = gam[:, 0], gam[:, 1]
                # θ = 0: Ty = M + (−f − (g + h)) Fx − u Fz
                values[m, :, j] = (fx, fz, gam[:, 2] + (f + g + h) * fx + uu * fz)
        return cls(params, uu, gg, values, model.coil_offsets, outside)

    @classmethod
    def from_field(cls, plant: TrueMaglevActuator, u: object, gaps: object) -> TabulatedModel:
        """The true plant's field as a shared map, at the plant's true coil centres.

        What a perfect measurement would give (the "oracle" of ``coilbench commutation``):
        :math:`(F^t_x, F^t_z, M)` per ampere of coil current from the plant's coil table
        at each ``(u, gap)``, zero beyond its ``u`` range. The plant's amplifier errors are
        not in the map; correct them with ``correction=(g, o)``.

        Parameters
        ----------
        plant : TrueMaglevActuator
        u : array_like
            Uniform coil-local coordinates [m].
        gaps : array_like
            Uniform clearances [m].

        Returns
        -------
        TabulatedModel

        Raises
        ------
        ProblemError
            A grid that is not uniform or too large.
        """
        if not isinstance(plant, TrueMaglevActuator):
            raise ProblemError(f"plant: expected TrueMaglevActuator, got {type(plant).__name__}")
        uu, _ = _uniform(u, "u", 4)
        gg, _ = _uniform(gaps, "gaps", 2)
        _check_size(3 * gg.size * uu.size)
        grid_u, grid_g = np.meshgrid(uu, gg)  # (gaps, u)
        values = plant.table.lookup(grid_u, grid_g)[None]  # (1, 3, gaps, u)
        return cls(plant.params.base, uu, gg, values, plant.tolerances.coil_offsets, "zero")

    # ---- files (plants.maglev.tabulated_files) -------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the map as ``.npz`` or ``.csv`` (by the suffix), atomically.

        Parameters
        ----------
        path : str or os.PathLike

        Returns
        -------
        Path

        Raises
        ------
        ProblemError
            A suffix other than ``.npz`` or ``.csv``.
        """
        return tabulated_files.save(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike[str], params: MaglevParameters) -> TabulatedModel:
        """Read a map written by :meth:`save` (``.npz`` or ``.csv``).

        Content that is not such a map (empty, truncated, corrupt, a field missing, of the
        wrong type or inconsistent with the others or with ``params``) raises
        :class:`~allocator.ProblemError` naming the file and the field; a file that
        cannot be opened, the :class:`OSError`.

        Parameters
        ----------
        path : str or os.PathLike
        params : MaglevParameters
            The device the map belongs to.

        Returns
        -------
        TabulatedModel

        Raises
        ------
        ProblemError
            See above.
        OSError
            The file cannot be opened.
        """
        return tabulated_files.load(cls, path, params)
