"""The true HPPA-like planar actuator: a finite array, harmonics and real coils.

The commutation model (:mod:`plants.maglev.planar.model`) is the first harmonic of an
infinite array acting on filament coils at the coil top, in the pose-aware form that
neglects each coil's own tilt and yaw. This plant is what the translator feels:

**Field** (translator frame :math:`(\\xi, \\eta, \\zeta)`, origin at the reference
point, :math:`\\zeta < 0` below the magnet face). The 45° quasi-Halbach array is, in coil
axes, the sum of two waves; each is written as the curl of a vector potential, with odd
spatial harmonics :math:`n \\in \\{1, 3, 5\\}` and the edge window :math:`W` of the
finite square array of side :math:`a`:

.. math::

    A_\\eta = \\sum_n \\frac{b_n}{n\\lambda} e^{n\\lambda\\zeta}\\sin(n\\lambda\\xi)\\,
              W(\\xi) W(\\eta), \\qquad
    A_\\xi = -\\sum_n \\frac{b_n}{n\\lambda} e^{n\\lambda\\zeta}\\sin(n\\lambda\\eta)\\,
              W(\\xi) W(\\eta),

    B = \\nabla \\times (A_\\xi, A_\\eta, 0), \\quad
    W(s) = \\tfrac12\\big[\\mathrm{erf}\\tfrac{a/2 - s}{w_e} +
                          \\mathrm{erf}\\tfrac{a/2 + s}{w_e}\\big],

so that :math:`B_\\xi = -\\sum_n b_n e^{n\\lambda\\zeta}\\sin(n\\lambda\\xi)\\,WW`,
:math:`B_z = \\sum_n b_n e^{n\\lambda\\zeta}[\\cos(n\\lambda\\xi) W(\\xi) +
\\sin(n\\lambda\\xi) W'(\\xi)/(n\\lambda)] W(\\eta) + (\\xi \\leftrightarrow \\eta)`.
:math:`b_n = h_n B_f/2`, :math:`h_1 = 1`, and the face amplitude
:math:`B_f = B_z^{eff}/(f_b f_h)` with the bundle and height factors
:math:`f_b = \\mathrm{sinc}(\\lambda c_w/2)`, :math:`f_h = (1 - e^{-\\lambda h_c})/(\\lambda
h_c)` of the nominal coil, so that the first harmonic of the infinite array over the
nominal bundles gives the model's force exactly. The field is divergence-free
everywhere (a curl), so the force and the back-EMF are reciprocal; inside the array
(:math:`W = 1`) it is also curl-free and equals the model's field plus its harmonics.
Within the edge zone (a few :math:`w_e` of the array's edge) it is not curl-free: the
window stands for the true end field of the array and is an estimate, not a solution of
magnetostatics.

**Coils.** Each coil is four straight bundles (two long sides of length :math:`\\ell_j`,
:math:`\\tau_n` apart, and two end bundles) of width :math:`c_{w,j}` and height
:math:`h_{c,j}` below the coil plane, centred at :math:`c_j + \\delta c_j`; per-coil
position, width, height and length deviations are drawn by :class:`PlanarTolerances`. The
per-ampere wrench on the translator about its centre of mass (world axes) is the Lorentz
integral

.. math::

    F = -N \\oint \\langle dl \\times B \\rangle, \\qquad
    T = -N \\oint \\langle (x - p_{cm}) \\times (dl \\times B) \\rangle,

averaged over the cross-section, by Gauss-Legendre quadrature in all three directions at
the full 6-DOF pose: every quadrature point is mapped into the translator frame by
:math:`R^\\top(x - p)`, so the coil's tilt and yaw in the field are in. The amplifiers are
those of the linear true plant (:class:`~plants.maglev.true_params.Tolerances`: actual
current :math:`i = g\\,i_{cmd} + o`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from scipy.special import erf

from allocator.arrays import FloatArray, as_float_array
from allocator.errors import ProblemError

from ..params import MaglevParameters
from ..true_params import Tolerances, TrueMaglevParameters
from .model import coil_layout, rotation_entries
from .params import PlanarParameters

__all__ = ["PlanarTolerances", "TruePlanarActuator", "TruePlanarParameters", "rotation"]

_LIN = TrueMaglevParameters()  # the linear true plant's spreads and harmonics

_SOURCES: dict[str, tuple[str, str]] = {
    "harmonic_3": ("-", "[ESTIMATE] the linear true plant's 3rd harmonic of the face Bz"),
    "harmonic_5": ("-", "[ESTIMATE] the linear true plant's 5th harmonic of the face Bz"),
    "edge_width": (
        "m",
        "[ESTIMATE] 3 mm: the end field of a magnet array falls over about the gap plus half a "
        "magnet height",
    ),
    "coil_offset_std": ("m", "[ESTIMATE] 0.15 mm (1σ) per axis, as the linear true plant"),
    "amp_offset_std": ("A", "[ESTIMATE] 20 mA (1σ), as the linear true plant"),
    "amp_gain_std": ("-", "[ESTIMATE] 1 % (1σ), as the linear true plant"),
    "width_std": ("-", "[ESTIMATE] 3 % (1σ) relative bundle-width deviation (winding)"),
    "height_std": ("-", "[ESTIMATE] 3 % (1σ) relative bundle-height deviation (potting)"),
    "length_std": ("m", "[ESTIMATE] 0.5 mm (1σ) effective long-side length deviation"),
    "n_along": (
        "-",
        "[CHOICE] Gauss points along a long side: flux-linkage reciprocity holds to 1e-5 (tests)",
    ),
    "n_end": ("-", "[CHOICE] Gauss points along an end bundle"),
    "n_width": ("-", "[CHOICE] Gauss points across a bundle"),
    "n_height": ("-", "[CHOICE] Gauss points over the coil height"),
}


@dataclass(frozen=True)
class TruePlanarParameters:
    """Parameters of the true planar actuator (SI units; sources in :meth:`table`).

    Parameters
    ----------
    base
        The data sheet shared with the model (:class:`PlanarParameters`).
    harmonic_3, harmonic_5
        Face-field harmonics relative to the first (signed).
    edge_width
        Width :math:`w_e` of the edge window [m]; ``math.inf`` is not allowed, use
        :meth:`infinite` for the infinite-array limit.
    coil_offset_std, amp_offset_std, amp_gain_std, width_std, height_std, length_std
        Spreads of the seeded tolerances.
    n_along, n_end, n_width, n_height
        Quadrature points.
    infinite_array
        True: :math:`W \\equiv 1` (the infinite-array limit, for tests).
    """

    base: PlanarParameters = field(default_factory=PlanarParameters)
    harmonic_3: float = _LIN.harmonic_3
    harmonic_5: float = _LIN.harmonic_5
    edge_width: float = 3e-3
    coil_offset_std: float = _LIN.coil_offset_std
    amp_offset_std: float = _LIN.amp_offset_std
    amp_gain_std: float = _LIN.amp_gain_std
    width_std: float = 0.03
    height_std: float = 0.03
    length_std: float = 0.5e-3
    n_along: int = 40
    n_end: int = 12
    n_width: int = 2
    n_height: int = 2
    infinite_array: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.base, PlanarParameters):
            raise ProblemError(
                f"TruePlanarParameters.base: expected PlanarParameters, got {self.base!r}"
            )
        for f in fields(self):
            if f.name in ("base", "infinite_array"):
                continue
            v = getattr(self, f.name)
            name = f"TruePlanarParameters.{f.name}"
            if f.name.startswith("n_"):
                if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                    raise ProblemError(f"{name}: expected an integer >= 1, got {v!r}")
                continue
            x = float(v)
            if not math.isfinite(x):
                raise ProblemError(f"{name}: must be finite, got {v!r}")
            if f.name.startswith("harmonic") and abs(x) >= 1.0:
                raise ProblemError(f"{name}: |h| must be < 1, got {x}")
            if f.name.endswith("_std") and x < 0.0:
                raise ProblemError(f"{name}: must be >= 0, got {x}")
            if f.name == "edge_width" and x <= 0.0:
                raise ProblemError(f"{name}: must be > 0, got {x}")
            object.__setattr__(self, f.name, x)

    def ideal(self) -> TruePlanarParameters:
        """The first harmonic of the infinite array, no tolerances: the model's physics.

        Returns
        -------
        TruePlanarParameters
        """
        from dataclasses import replace

        return replace(
            self,
            harmonic_3=0.0,
            harmonic_5=0.0,
            infinite_array=True,
            coil_offset_std=0.0,
            amp_offset_std=0.0,
            amp_gain_std=0.0,
            width_std=0.0,
            height_std=0.0,
            length_std=0.0,
        )

    @property
    def face_field(self) -> float:
        """First-harmonic face amplitude :math:`B_f = B_z^{eff}/(f_b f_h)` [T].

        :math:`f_b, f_h` are the bundle and height averages of the first harmonic as the
        plant's own quadrature computes them: :math:`f_h \\to (1 - e^{-\\lambda
        h_c})/(\\lambda h_c)`, and :math:`f_b` the mean over the filaments offset by
        :math:`w` of :math:`(1 + w/2\\tau_n)\\sin(\\lambda(\\tau_n/2 + w))` (a filament's
        long sides lengthen with it; ≈ sinc(λc_w/2)). So the first harmonic of the
        infinite array over the nominal coil gives the model's force to rounding.
        """
        p = self.base
        lam, tn = p.lam, p.tau_n
        xw, ww = np.polynomial.legendre.leggauss(self.n_width)
        xh, wh = np.polynomial.legendre.leggauss(self.n_height)
        off = 0.5 * p.bundle_width * xw
        # a filament offset outward by w has long sides 2(2τn + w) long at ±(τn/2 + w)
        f_b = float(np.sum(0.5 * ww * (1.0 + off / (2.0 * tn)) * np.sin(lam * (0.5 * tn + off))))
        f_h = float(np.sum(0.5 * wh * np.exp(-0.5 * lam * p.coil_height * (1.0 + xh))))
        return p.b_z / (f_b * f_h)

    def table(self) -> list[tuple[str, float, str, str]]:
        """(name, value, unit, source) of every own parameter.

        Returns
        -------
        list of tuple
        """
        out = []
        for f in fields(self):
            if f.name in ("base", "infinite_array"):
                continue
            unit, src = _SOURCES[f.name]
            out.append((f.name, float(getattr(self, f.name)), unit, src))
        out.append(("face_field", self.face_field, "T", "[DERIVED] Bz_eff/(f_b f_h)"))
        return out


@dataclass(frozen=True)
class PlanarTolerances:
    """The manufacturing tolerances of one planar actuator.

    Parameters
    ----------
    amplifiers
        Amplifier offsets and gains (and the x offsets of the coil centres), the linear
        true plant's :class:`~plants.maglev.true_params.Tolerances` for 84 coils.
    dy
        y offsets of the coil centres [m] (n,).
    width, height
        Relative bundle width and height (nominal 1) (n,).
    length
        Long-side length deviation [m] (n,).
    """

    amplifiers: Tolerances
    dy: FloatArray
    width: FloatArray
    height: FloatArray
    length: FloatArray

    @classmethod
    def draw(cls, params: TruePlanarParameters, seed: int) -> PlanarTolerances:
        """Seeded draws: the amplifiers by :meth:`Tolerances.draw` (the linear plant's
        mechanism, for 84 coils), the rest from a second stream of the same seed.

        Parameters
        ----------
        params : TruePlanarParameters
        seed : int

        Returns
        -------
        PlanarTolerances
        """
        n = params.base.n_coils
        lin = TrueMaglevParameters(
            base=MaglevParameters(n_coils=n),
            coil_offset_std=params.coil_offset_std,
            amp_offset_std=params.amp_offset_std,
            amp_gain_std=params.amp_gain_std,
        )
        amps = Tolerances.draw(lin, seed)
        rng = np.random.default_rng([seed, 1])
        return cls(
            amps,
            rng.normal(0.0, params.coil_offset_std, n),
            1.0 + rng.normal(0.0, params.width_std, n),
            1.0 + rng.normal(0.0, params.height_std, n),
            rng.normal(0.0, params.length_std, n),
        )

    @classmethod
    def none(cls, n: int) -> PlanarTolerances:
        """No tolerances.

        Parameters
        ----------
        n : int
            Coils.

        Returns
        -------
        PlanarTolerances
        """
        z = np.zeros(n)
        return cls(Tolerances.none(n), z, np.ones(n), np.ones(n), z.copy())

    @property
    def dx(self) -> FloatArray:
        """x offsets of the coil centres [m]."""
        return self.amplifiers.coil_offsets

    def __post_init__(self) -> None:
        n = self.amplifiers.coil_offsets.shape[0]
        for name in ("dy", "width", "height", "length"):
            a = as_float_array(getattr(self, name), f"PlanarTolerances.{name}", shape=(n,))
            object.__setattr__(self, name, a)
        if (self.width <= 0).any() or (self.height <= 0).any():
            raise ProblemError("PlanarTolerances.width, height: relative sizes must be > 0")


def rotation(rx: float, ry: float, rz: float) -> FloatArray:
    """:math:`R = R_z(r_z) R_y(r_y) R_x(r_x)` (3, 3), the model's convention.

    Parameters
    ----------
    rx, ry, rz : float
        [rad].

    Returns
    -------
    ndarray, shape (3, 3)
    """
    pose = np.array([[0.0, 0.0, 0.0, rx, ry, rz]])
    return np.array(rotation_entries(pose), dtype=np.float64).reshape(3, 3)


def _window(s: FloatArray, half: float, w: float) -> tuple[FloatArray, FloatArray]:
    """W(s) and W'(s) of the edge window (erf evaluated only within 6 w_e of an edge:
    beyond, W = 1 or 0 and W' = 0 to rounding)."""
    win = (np.abs(s) < half).astype(np.float64)
    dwin = np.zeros_like(s)
    zone = np.abs(np.abs(s) - half) < 6.0 * w
    if zone.any():
        sz = s[zone]
        a, b = (half - sz) / w, (half + sz) / w
        win[zone] = 0.5 * (erf(a) + erf(b))
        dwin[zone] = (np.exp(-b * b) - np.exp(-a * a)) / (w * math.sqrt(math.pi))
    return win, dwin


class TruePlanarActuator:
    """The "real" planar actuator (see the module docstring).

    Parameters
    ----------
    params
        :class:`TruePlanarParameters` (default: the data sheet's).
    tolerances
        :class:`PlanarTolerances`; ``None`` draws them with ``seed``.
    seed
        Seed of the draw (default 0).

    Notes
    -----
    Pose and wrench conventions of :class:`~plants.maglev.planar.PlanarMaglevActuator`:
    pose ``(px, py, pz, rx, ry, rz)`` of the reference point, wrench
    ``[Fx, Fy, Fz, Tx, Ty, Tz]`` about the centre of mass in world axes, per ampere of
    *actual* coil current.
    """

    def __init__(
        self,
        params: TruePlanarParameters | None = None,
        tolerances: PlanarTolerances | None = None,
        seed: int = 0,
    ) -> None:
        self.params = params if params is not None else TruePlanarParameters()
        p = self.params.base
        self.n_coils = n = p.n_coils
        self.tolerances = (
            tolerances if tolerances is not None else PlanarTolerances.draw(self.params, seed)
        )
        if self.tolerances.dx.shape != (n,):
            raise ProblemError(f"tolerances: expected {n} coils, got {self.tolerances.dx.shape}")
        nominal, self.coil_orientations = coil_layout(p)
        tol = self.tolerances
        self.coil_positions = nominal + np.column_stack([tol.dx, tol.dy])
        self._build_points()

    def _build_points(self) -> None:
        """Quadrature points (n, q, 3) in the stator frame, their dl (n, q, 3) and weights."""
        p, tp, tol = self.params.base, self.params, self.tolerances
        tn = p.tau_n
        n = self.n_coils
        gl = np.polynomial.legendre.leggauss
        xw, ww = gl(tp.n_width)
        xh, wh = gl(tp.n_height)
        pts_all, dl_all = [], []
        for j in range(n):
            cw = p.bundle_width * tol.width[j]
            hc = p.coil_height * tol.height[j]
            half_len = 2.0 * tn + 0.5 * tol.length[j]
            half_sep = 0.5 * tn
            pts, dls = [], []
            # one closed rectangular filament per cross-section point (offset w outward,
            # depth d), clockwise from above as the model's loop, in local (u across, v
            # along the long sides)
            for xw_i, ww_i in zip(xw, ww, strict=True):
                off = 0.5 * cw * xw_i
                hu, hv = half_sep + off, half_len + off
                corners = [(-hu, hv), (hu, hv), (hu, -hv), (-hu, -hv)]
                for xh_i, wh_i in zip(xh, wh, strict=True):
                    depth = 0.5 * hc * (1.0 + xh_i)
                    wcs = 0.25 * ww_i * wh_i  # the cross-section weights sum to 1
                    for k in range(4):
                        (u0, v0), (u1, v1) = corners[k], corners[(k + 1) % 4]
                        m = tp.n_along if u0 == u1 else tp.n_end
                        xs, ws = gl(m)
                        t = 0.5 + 0.5 * xs
                        seg = np.array([u1 - u0, v1 - v0, 0.0])
                        base = np.array([u0, v0, -depth])
                        pts.append(base[None, :] + t[:, None] * seg[None, :])
                        dls.append((wcs * 0.5 * ws)[:, None] * seg[None, :])
            pl = np.concatenate(pts)
            dl = np.concatenate(dls)
            if self.coil_orientations[j] == 1:  # long sides ∥ x: local (u, v) = (y, x)
                pl = pl[:, [1, 0, 2]] * np.array([1.0, 1.0, 1.0])
                dl = dl[:, [1, 0, 2]]
                # keep the loop's sense as the model's (a 90° turn, not a mirror)
                pl[:, 1] = -pl[:, 1]
                dl[:, 1] = -dl[:, 1]
            pl[:, 0] += self.coil_positions[j, 0]
            pl[:, 1] += self.coil_positions[j, 1]
            pts_all.append(pl)
            dl_all.append(dl)
        self._pts = np.stack(pts_all)  # (n, q, 3)
        self._dl = np.stack(dl_all)
        # the coil's reach: a coil farther than this (translator axes) from the array feels
        # W < 1e-8 of the field
        ext = np.abs(self._pts[:, :, :2] - self.coil_positions[:, None, :]).max(axis=1)
        self._ext = ext  # (n, 2) half extents
        self._reach = 0.5 * p.array_side + 4.0 * self.params.edge_width

    # ---- the field ------------------------------------------------------------------------
    def field(self, xi: FloatArray) -> FloatArray:
        """B (..., 3) [T] at translator-frame points xi (..., 3), ζ < 0 below the face.

        Parameters
        ----------
        xi : ndarray, shape (..., 3)
            Translator-frame points [m].

        Returns
        -------
        ndarray, shape (..., 3)
        """
        tp, p = self.params, self.params.base
        lam = p.lam
        x, y, z = xi[..., 0], xi[..., 1], xi[..., 2]
        if tp.infinite_array:
            wx = wy = np.ones_like(x)
            dwx = dwy = np.zeros_like(x)
        else:
            wx, dwx = _window(x, 0.5 * p.array_side, tp.edge_width)
            wy, dwy = _window(y, 0.5 * p.array_side, tp.edge_width)
        b1 = 0.5 * tp.face_field
        sx, cx = np.sin(lam * x), np.cos(lam * x)
        sy, cy = np.sin(lam * y), np.cos(lam * y)
        e1 = np.exp(lam * z)
        bx = np.zeros_like(x)
        by = np.zeros_like(x)
        bz = np.zeros_like(x)
        sxn, cxn, syn, cyn, en = sx, cx, sy, cy, e1
        s2x, c2x = 2.0 * sx * cx, cx * cx - sx * sx  # for the n -> n + 2 recursion
        s2y, c2y = 2.0 * sy * cy, cy * cy - sy * sy
        e2 = e1 * e1
        for n, h in ((1, 1.0), (3, tp.harmonic_3), (5, tp.harmonic_5)):
            if n > 1:  # sin/cos((n)λs) from (n − 2): angle addition with 2λs
                sxn, cxn = sxn * c2x + cxn * s2x, cxn * c2x - sxn * s2x
                syn, cyn = syn * c2y + cyn * s2y, cyn * c2y - syn * s2y
                en = en * e2
            if h == 0.0:
                continue
            a = b1 * h * en
            bx -= a * sxn * wx * wy
            by -= a * syn * wx * wy
            nl = n * lam
            bz += a * ((cxn * wx + sxn * dwx / nl) * wy + (cyn * wy + syn * dwy / nl) * wx)
        return np.stack([bx, by, bz], axis=-1)

    def vector_potential(self, xi: FloatArray) -> FloatArray:
        """A (..., 3) [T·m] at translator-frame points, :math:`B = \\nabla\\times A`
        (the module docstring's :math:`(A_\\xi, A_\\eta, 0)`).

        Parameters
        ----------
        xi : ndarray, shape (..., 3)
            Translator-frame points [m].

        Returns
        -------
        ndarray, shape (..., 3)
        """
        tp, p = self.params, self.params.base
        lam = p.lam
        x, y, z = xi[..., 0], xi[..., 1], xi[..., 2]
        if tp.infinite_array:
            ww = np.ones_like(x)
        else:
            ww = _window(x, 0.5 * p.array_side, tp.edge_width)[0]
            ww = ww * _window(y, 0.5 * p.array_side, tp.edge_width)[0]
        ax, ay = np.zeros_like(x), np.zeros_like(x)
        for n, h in ((1, 1.0), (3, tp.harmonic_3), (5, tp.harmonic_5)):
            if h == 0.0:
                continue
            a = 0.5 * tp.face_field * h / (n * lam) * np.exp(n * lam * z) * ww
            ay += a * np.sin(n * lam * x)
            ax -= a * np.sin(n * lam * y)
        return np.stack([ax, ay, np.zeros_like(x)], axis=-1)

    def flux_linkage(self, pose: object) -> FloatArray:
        """Flux linkage per coil (n,) [Wb]: :math:`N\\oint A\\cdot dl` averaged over the
        cross-section (Stokes: :math:`N\\iint B\\cdot n\\,dA`), every coil.

        Reciprocity: moving the translator rigidly along a twist :math:`\\nu` (about the
        centre of mass, world axes) changes it at the rate :math:`\\Gamma^\\top\\nu`.

        Parameters
        ----------
        pose : array_like, shape (6,)

        Returns
        -------
        ndarray, shape (n,)
        """
        q = as_float_array(pose, "pose", shape=(6,))
        rot = rotation(float(q[3]), float(q[4]), float(q[5]))
        a_w = self.vector_potential((self._pts - q[:3]) @ rot) @ rot.T
        return np.asarray(
            self.params.base.turns * np.einsum("nqk,nqk->n", a_w, self._dl), dtype=np.float64
        )

    # ---- Γ --------------------------------------------------------------------------------
    def effectiveness(self, pose: object) -> FloatArray:
        """True Γ (6, n) [N/A, N·m/A] at one pose (6,) (see the module docstring).

        Parameters
        ----------
        pose : array_like, shape (6,)

        Returns
        -------
        ndarray, shape (6, n)

        Raises
        ------
        ProblemError
            A pose that is not 6 finite values, or a gap ``pz <= 0``.
        """
        q = as_float_array(pose, "pose", shape=(6,))
        if not q[2] > 0:
            raise ProblemError(f"pose[2]: the gap pz must be > 0, got {q[2]}")
        rot = rotation(float(q[3]), float(q[4]), float(q[5]))
        p = q[:3]
        h = self.params.base.com_height
        p_cm = p + rot[:, 2] * h
        # coils within reach (translator axes)
        rel = (self.coil_positions - p[:2]) @ rot[:2, :2]  # ≈ Rᵀ(c − p) in xy
        near = ((np.abs(rel) - self._ext) < self._reach).all(axis=1)
        if self.params.infinite_array:
            near[:] = True
        idx = np.nonzero(near)[0]
        out = np.zeros((6, self.n_coils))
        if idx.size == 0:
            return out
        nq = self._pts.shape[1]
        pts = self._pts[idx].reshape(-1, 3)  # (a·q, 3), stator frame
        dl = self._dl[idx].reshape(-1, 3)
        xi = (pts - p) @ rot  # Rᵀ(x − p) as rows
        b_w = self.field(xi) @ rot.T  # back to world axes
        nt = -self.params.base.turns
        bx, by, bz = b_w[:, 0], b_w[:, 1], b_w[:, 2]
        lx, ly, lz = dl[:, 0], dl[:, 1], dl[:, 2]
        fx = nt * (ly * bz - lz * by)  # −N dl × B
        fy = nt * (lz * bx - lx * bz)
        fz = nt * (lx * by - ly * bx)
        rx_, ry_, rz_ = (pts - p_cm).T
        df = np.stack([fx, fy, fz, ry_ * fz - rz_ * fy, rz_ * fx - rx_ * fz, rx_ * fy - ry_ * fx])
        sums = df.reshape(6, idx.size, nq).sum(axis=2)  # (6, a)
        out[:, idx] = sums
        return out

    def effectiveness_many(self, poses: object) -> FloatArray:
        """True Γ (k, 6, n) at poses (k, 6).

        Parameters
        ----------
        poses : array_like, shape (k, 6)

        Returns
        -------
        ndarray, shape (k, 6, n)
        """
        q = as_float_array(poses, "poses", shape=(None, 6))
        return (
            np.stack([self.effectiveness(row) for row in q])
            if q.shape[0]
            else np.zeros((0, 6, self.n_coils))
        )

    def amplifier(self, commanded: object) -> FloatArray:
        """Actual currents (..., n) [A] for commands: :math:`i = g\\,i_{cmd} + o`.

        Parameters
        ----------
        commanded : array_like, shape (..., n)
            [A].

        Returns
        -------
        ndarray, shape (..., n)
        """
        i = np.asarray(commanded, dtype=np.float64)
        tol = self.tolerances.amplifiers
        return np.asarray(tol.amp_gains * i + tol.amp_offsets, dtype=np.float64)

    def wrench(self, commanded: object, pose: object) -> FloatArray:
        """True wrench (6,) of commanded currents (n,) at ``pose``, through the amplifiers.

        Parameters
        ----------
        commanded : array_like, shape (n,)
            [A].
        pose : array_like, shape (6,)

        Returns
        -------
        ndarray, shape (6,)
            [N, N·m].
        """
        i = as_float_array(commanded, "commanded", shape=(self.n_coils,))
        return np.asarray(self.effectiveness(pose) @ self.amplifier(i), dtype=np.float64)
