"""The true plant's magnet field and its per-coil force table (:mod:`plants.maglev.true`).

The underside field of the finite Halbach array with its higher harmonics
(:func:`underside_amplitude`, :func:`field_on_grid`, :func:`effective_force_depth`) and
:class:`CoilTable`, the force and torque of one coil tabulated over its abscissa and gap
(:func:`coil_table`). Import them from :mod:`plants.maglev.true`.
"""

from __future__ import annotations

import array
import functools
import math

import numpy as np

from allocator.arrays import FloatArray
from allocator.errors import ProblemError

from .true_device import TrueMaglevParameters

__all__ = [
    "MU0",
    "CoilTable",
    "coil_table",
    "effective_force_depth",
    "field_on_grid",
    "underside_amplitude",
]

MU0 = 4e-7 * math.pi


def _harmonics(tp: TrueMaglevParameters) -> list[tuple[int, float]]:
    """Orders n and magnetisation amplitudes a_n [A/m] of the series."""
    p = tp.base
    k0 = math.pi / p.tau_n
    f_b = math.sin(k0 * tp.bundle_width / 2) / (k0 * tp.bundle_width / 2)
    f_h = (1.0 - math.exp(-k0 * tp.coil_height)) / (k0 * tp.coil_height)
    b1 = p.b_z / (2.0 * f_b * f_h)
    out = []
    for n, rel in ((1, 1.0), (3, tp.harmonic_3), (5, tp.harmonic_5)):
        if rel:
            out.append((n, b1 * rel / (MU0 * (1.0 - math.exp(-n * k0 * tp.magnet_height)))))
    return out


def underside_amplitude(tp: TrueMaglevParameters) -> float:
    """First-harmonic underside :math:`B_z` of the infinite array [T].

    Parameters
    ----------
    tp : TrueMaglevParameters

    Returns
    -------
    float
        [T].
    """
    k0 = math.pi / tp.base.tau_n
    n, a1 = _harmonics(tp)[0]
    return float(MU0 * a1 * (1.0 - math.exp(-n * k0 * tp.magnet_height)))


def effective_force_depth(tp: TrueMaglevParameters) -> float:
    """Depth of the first-harmonic force below the coil top [m].

    The point at which the force acts for the torque.

    The centroid of the :math:`e^{k_0 z}` force density over the coil height plus the couple
    of the vertical force density across each bundle (its x-moment, :math:`-R'(k_0)/R(k_0)`
    with :math:`R(k) = \\mathrm{sinc}(k c_w/2)`):

    .. math::

        f_{eff} = \\frac{1}{k_0} - \\frac{h_c e^{-k_0 h_c}}{1 - e^{-k_0 h_c}}
                  - \\frac{\\cos(k_0 c_w/2) - R(k_0)}{k_0 R(k_0)} .

    With the estimated 10.6 mm bundle the couple adds 1.45 mm to the 3.81 mm centroid; the
    commutation model's ``force_depth`` (5.26 mm) is this value.

    Parameters
    ----------
    tp : TrueMaglevParameters

    Returns
    -------
    float
        :math:`f_{eff}` [m].
    """
    k0 = math.pi / tp.base.tau_n
    hc, cw = tp.coil_height, tp.bundle_width
    centroid = 1.0 / k0 - hc * math.exp(-k0 * hc) / (1.0 - math.exp(-k0 * hc))
    r = math.sin(k0 * cw / 2) / (k0 * cw / 2)
    return centroid - (math.cos(k0 * cw / 2) - r) / (k0 * r)


def _spectrum(tp: TrueMaglevParameters) -> tuple[FloatArray, FloatArray, int]:
    """FFT wavenumbers k >= 0 and the source μ0/2 (1 − e^{−kh}) C(k)."""
    n_fft = round(tp.grid_span / tp.grid_step)
    k = np.asarray(2.0 * np.pi * np.fft.rfftfreq(n_fft, d=tp.grid_step), dtype=np.float64)
    length = tp.base.array_length
    k0 = math.pi / tp.base.tau_n
    c = np.zeros_like(k)
    for n, a in _harmonics(tp):
        c += a * length * np.sinc((k - n * k0) * length / (2.0 * np.pi))
    src = np.asarray(0.5 * MU0 * (1.0 - np.exp(-k * tp.magnet_height)) * c, dtype=np.float64)
    return k, src, n_fft


def field_on_grid(tp: TrueMaglevParameters, z: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Field (x, Bx, Bz) at height ``z`` < 0 on the FFT grid.

    Units m, T, T.

    Parameters
    ----------
    tp : TrueMaglevParameters
    z : float
        Height [m], < 0 (below the magnet underside).

    Returns
    -------
    x, bx, bz : ndarray
        Grid positions [m] and flux densities [T].

    Raises
    ------
    ProblemError
        ``z >= 0``.
    """
    if not z < 0:
        raise ProblemError(f"z: the field is evaluated below the array (z < 0), got {z}")
    k, src, n_fft = _spectrum(tp)
    bz_hat = src * np.exp(k * z)
    bz = np.fft.fftshift(np.fft.irfft(bz_hat, n=n_fft)) / tp.grid_step
    bx = np.fft.fftshift(np.fft.irfft(1j * bz_hat, n=n_fft)) / tp.grid_step
    x = (np.arange(n_fft, dtype=np.float64) - n_fft // 2) * tp.grid_step
    return x, bx, bz


class CoilTable:
    """Tabulated per-ampere force and moment of one coil.

    A function of (u, gap).

    ``u`` is the coil's force-point abscissa in the translator frame (coil centre minus
    array centre) and ``gap`` the clearance of the coil top below the magnet underside.
    Values are the translator-frame :math:`F_x, F_z` [N/A] and the moment about the force
    point [N·m/A], stored multiplied by :math:`e^{k_0 g}`.

    Parameters
    ----------
    tp : TrueMaglevParameters
        The device (magnet array, coil geometry, table grid).
    coil : tuple of 4 float, optional
        This coil's geometry, absolute, all [m]: coil height :math:`h_c`, bundle width
        :math:`c_w`, span :math:`b` of the current distribution (nominally
        :math:`\\tau_n`) and effective length :math:`\\ell` (default: the nominal coil,
        ``(tp.coil_height, tp.bundle_width, tp.base.tau_n, tp.active_length)``).
    source : ndarray, optional
        The magnetisation's source spectrum on the FFT grid (shape
        ``(n_fft // 2 + 1,)``, [T·m], complex allowed) in place of the nominal array's
        (:func:`magnet_error_source` gives the one of the magnet errors; the table is
        linear in it); default: the nominal array.
    """

    def __init__(
        self,
        tp: TrueMaglevParameters,
        coil: tuple[float, float, float, float] | None = None,
        source: FloatArray | None = None,
    ) -> None:
        p = tp.base
        self.k0 = math.pi / p.tau_n
        self.du = tp.grid_step
        self.gaps = np.arange(tp.gap_min, tp.gap_max + 0.5 * tp.gap_step, tp.gap_step)
        self.dg = tp.gap_step
        k, src, n_fft = _spectrum(tp)
        if source is not None:  # another magnetisation (a perturbation: the table is linear in it)
            src = source
        hc, cw, b, ell = (
            (tp.coil_height, tp.bundle_width, p.tau_n, tp.active_length) if coil is None else coil
        )
        scale = ell * p.turns
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.sinc(k * cw / (2.0 * np.pi))
            dr = np.where(k > 0, (np.cos(k * cw / 2.0) - r) / k, 0.0)
            height = np.where(k > 0, (1.0 - np.exp(-k * hc)) / (k * hc), 1.0)
            moment = np.where(
                k > 0,
                (-1.0 / k**2 + np.exp(-k * hc) * (hc / k + 1.0 / k**2)) / hc,
                -hc / 2.0,
            )
        s_hat = 2j * np.sin(k * b / 2.0) * r  # FT of the coil current distribution s
        s1_hat = -b * r * np.cos(k * b / 2.0) - 2.0 * dr * np.sin(k * b / 2.0)  # of x·s(x)
        n_half = round(tp.table_half_width / self.du)
        mid = n_fft // 2
        keep = slice(mid - n_half, mid + n_half + 1)
        self.u0 = -n_half * self.du
        self.n_u = 2 * n_half + 1
        tables = np.empty((3, self.gaps.size, self.n_u))
        f = p.force_depth
        for j, g in enumerate(self.gaps):
            decay = np.exp(-k * g)
            base = src * decay * np.conj(s_hat)
            fx = -scale * base * height
            fz = scale * 1j * base * height
            mt = -scale * (
                src * decay * moment * np.conj(s_hat) + 1j * src * decay * height * s1_hat
            )
            rows = [np.fft.fftshift(np.fft.irfft(q, n=n_fft))[keep] / self.du for q in (fx, fz, mt)]
            rows[2] = rows[2] + f * rows[0]  # moment about the force point, f below the top
            tables[:, j, :] = np.asarray(rows) * math.exp(self.k0 * g)
        self.flat = tables.reshape(3, -1)
        self._columns: tuple[array.array[float], ...] | None = None  # for lookup_one
        self._one = (
            float(self.gaps[0]),
            float(self.gaps[-1]),
            float(self.u0),
            float(self.du),
            float(self.dg),
            float(self.k0),
            int(self.n_u),
            int(self.gaps.size),
        )

    def lookup(self, u: FloatArray, gap: FloatArray) -> FloatArray:
        """Bilinear lookup of Fx, Fz [N/A] and moment [N·m/A].

        Returns shape (3, *u.shape).

        Parameters
        ----------
        u : ndarray
            Force-point abscissae [m].
        gap : ndarray
            Clearances [m], same shape.

        Returns
        -------
        ndarray, shape (3, *u.shape)

        Raises
        ------
        ProblemError
            A clearance outside the table's range (naming it).
        """
        lo, hi = self.gaps[0], self.gaps[-1]
        if not (gap.min() >= lo - 1e-12 and gap.max() <= hi + 1e-12):
            v = float(gap.min() if gap.min() < lo else gap.max())
            raise ProblemError(
                f"gap: {v * 1e3:.4g} mm is outside the true plant's table "
                f"[{lo * 1e3:.4g}, {hi * 1e3:.4g}] mm (pz, θ out of range?)"
            )
        fu = (u - self.u0) / self.du
        inside = (fu >= 0) & (fu <= self.n_u - 1)
        iu = np.minimum(np.maximum(fu, 0.0), self.n_u - 2.0).astype(np.intp)
        tu = np.minimum(np.maximum(fu - iu, 0.0), 1.0)
        fg = (gap - lo) / self.dg
        ig = np.minimum(np.maximum(fg, 0.0), self.gaps.size - 2.0).astype(np.intp)
        tg = fg - ig
        idx = ig * self.n_u + iu
        t = self.flat
        a = t[:, idx]
        b = t[:, idx + 1]
        c = t[:, idx + self.n_u]
        d = t[:, idx + self.n_u + 1]
        v0 = a + (b - a) * tu
        v1 = c + (d - c) * tu
        out = (v0 + (v1 - v0) * tg) * (np.exp(-self.k0 * gap) * inside)
        return np.asarray(out, dtype=np.float64)

    def lookup_one(self, u: float, gap: float) -> tuple[float, float, float]:
        """:meth:`lookup` of one coil on Python floats (the same bilinear formula).

        Parameters
        ----------
        u, gap : float
            Abscissa and clearance [m] (inside the table).

        Returns
        -------
        fx, fz, moment : float
        """
        cols = self._columns
        if cols is None:
            cols = self._columns = tuple(array.array("d", row) for row in self.flat)
        lo, hi, u0, du, dg, k0, n_u, n_g = self._one
        if not lo - 1e-12 <= gap <= hi + 1e-12:
            self.lookup(np.array([u]), np.array([gap]))  # raises the array path's error
        fu = (u - u0) / du
        if not 0.0 <= fu <= n_u - 1:
            return 0.0, 0.0, 0.0
        iu = int(fu) if fu < n_u - 2 else n_u - 2
        tu = fu - iu
        fg = (gap - lo) / dg
        ig = int(fg) if 0.0 <= fg < n_g - 2 else (0 if fg < 0.0 else n_g - 2)
        tg = fg - ig
        i0 = ig * n_u + iu
        i1 = i0 + n_u
        e = math.exp(-k0 * gap)
        x, z, m = cols
        a, b, c, d = x[i0], x[i0 + 1], x[i1], x[i1 + 1]
        v0, v1 = a + (b - a) * tu, c + (d - c) * tu
        fx = (v0 + (v1 - v0) * tg) * e
        a, b, c, d = z[i0], z[i0 + 1], z[i1], z[i1 + 1]
        v0, v1 = a + (b - a) * tu, c + (d - c) * tu
        fz = (v0 + (v1 - v0) * tg) * e
        a, b, c, d = m[i0], m[i0 + 1], m[i1], m[i1 + 1]
        v0, v1 = a + (b - a) * tu, c + (d - c) * tu
        return fx, fz, (v0 + (v1 - v0) * tg) * e


@functools.lru_cache(maxsize=8)
def coil_table(tp: TrueMaglevParameters) -> CoilTable:
    """The cached coil table of a parameter set (0.15 s to build)."""
    return CoilTable(tp)
