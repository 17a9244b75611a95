"""The true maglev actuator of seed 000: finite array, real coils.

The commutation model (:mod:`plants.maglev.actuator`) is the first harmonic of an infinite
array. This plant is what the load cell of section V would measure: a finite array, 3rd and
5th spatial harmonics, coils with a rectangular cross-section, and seeded manufacturing
tolerances (coil-centre offsets, amplifier offsets and gain errors).

Field model (2-D in x-z, translator frame, magnet underside at z = 0). The coil's long
sides have length :math:`\\ell = 4\\tau_n`, so every y-dependent wave of the 45°-rotated
2-D array integrates to zero over them (``shared/plant-parameters.md`` §2.2(3)); what
remains is an x-wave of pitch :math:`\\tau_n`, modelled as a Halbach-type magnetisation of
thickness :math:`h_m`, strong side down, truncated by the array window
:math:`|x| \\le L/2`:

.. math::

    M_z = \\Pi_L(x)\\sum_n a_n\\cos(n k_0 x), \\quad M_x = \\Pi_L(x)\\sum_n a_n\\sin(n k_0 x),
    \\qquad k_0 = \\pi/\\tau_n,\\; n \\in \\{1, 3, 5\\}.

Its magnetic charges (sheets :math:`\\pm M_z` and the volume charge :math:`-\\partial_x M_x`,
which includes the end faces) give below the array, with
:math:`\\hat f(k) = \\int f e^{-ikx}dx`,

.. math::

    \\hat B_z(k, z) = \\tfrac{\\mu_0}{2}(1 - e^{-|k|h_m})\\,e^{|k|z}\\,C(k), \\quad
    \\hat B_x = i\\,\\mathrm{sgn}(k)\\,\\hat B_z, \\quad
    C(k) = \\sum_n a_n L\\,\\mathrm{sinc}\\big((|k| - nk_0)L/2\\big).

For an infinite array this is :math:`B_z = \\sum_n \\mu_0 a_n (1 - e^{-nk_0h_m}) e^{nk_0 z}
\\cos nk_0x`; :math:`a_n` is set so that the underside amplitudes are :math:`B_1 h_n` and
the first harmonic reproduces the model's :math:`B_z`:
:math:`B_1 = B_z / (2 f_b f_h)`, :math:`f_b = \\mathrm{sinc}(k_0 c_w/2)`,
:math:`f_h = (1 - e^{-k_0 h_c})/(k_0 h_c)`.

Coil: two bundles of width :math:`c_w` and height :math:`h_c`, centres :math:`\\tau_n`
apart, :math:`N` turns; the Lorentz force on the translator (minus that on the coil),

.. math::

    F_x = -\\ell N i \\langle s, B_z\\rangle, \\quad F_z = \\ell N i \\langle s, B_x\\rangle,

is a convolution of the field with the coil's current distribution :math:`s` and is
evaluated for all coil positions at once by one inverse FFT per gap; the moment about the
coil's force point uses the first moments of :math:`s`. The three per-ampere functions of
(u, gap) are tabulated (u step 0.05 mm, gap step 0.1 mm) and interpolated linearly in u and
in gap after removing :math:`e^{-k_0 g}`. A rotation θ moves each coil's force point as in
the commutation model; the tilt of the coil within the field is neglected (second order).
"""

from __future__ import annotations

import copy
import functools
import math

import numpy as np

from allocator.arrays import FloatArray, as_float_array
from allocator.errors import ProblemError

from .geometry import coil_frame, stage_wrench
from .true_field import (
    MU0,
    CoilTable,
    _harmonics,
    coil_table,
    effective_force_depth,
    field_on_grid,
    underside_amplitude,
)
from .true_params import (
    ImperfectionDraw,
    Imperfections,
    Tolerances,
    TrueMaglevParameters,
    magnet_segments,
)

__all__ = [
    "MU0",
    "CoilTable",
    "TrueMaglevActuator",
    "coil_table",
    "effective_force_depth",
    "field_on_grid",
    "magnet_error_source",
    "magnet_error_table",
    "shape_basis",
    "shaped_tables",
    "underside_amplitude",
]


def magnet_error_source(
    tp: TrueMaglevParameters, remanence: FloatArray, angle: FloatArray
) -> FloatArray:
    r"""The source spectrum of per-segment magnet errors (the array's own is :func:`_spectrum`).

    The array is cut into :math:`S` segments of width :math:`w = L/S` (two per pole
    pitch), segment :math:`j` centred at :math:`x_j` and magnetised along
    :math:`\psi_j = k_0 x_j` (from z towards x) with the magnitude
    :math:`M_0 = a_1/\mathrm{sinc}(1/4)` of a four-segment-per-period Halbach array of
    first harmonic :math:`a_1`. A remanence error :math:`\epsilon_j` and an angle error
    :math:`\phi_j` add

    .. math::

        \Delta M_x = M_0(\epsilon_j\sin\psi_j + \phi_j\cos\psi_j), \quad
        \Delta M_z = M_0(\epsilon_j\cos\psi_j - \phi_j\sin\psi_j)

    over the segment. A magnetisation uniform over the magnet height gives below the
    array :math:`\hat B_z = \tfrac{\mu_0}{2}(1 - e^{-|k|h_m})e^{|k|z}(\hat M_z +
    i\,\mathrm{sgn}(k)\hat M_x)` (its sheet and volume charges; for the nominal
    Halbach this is the :math:`C(k)` of the module docstring), so the error's source is

    .. math::

        \Delta C(k) = \sum_j w\,\mathrm{sinc}(kw/2)\,e^{-ikx_j}
                       (\Delta M_{z,j} + i\,\Delta M_{x,j}), \quad k \ge 0 .

    Parameters
    ----------
    tp : TrueMaglevParameters
        The device (magnet array, magnet height :math:`h_m`, FFT grid).
    remanence : ndarray, shape (S,)
        :math:`\epsilon_j`, the relative remanence error of each segment [-]
        (segment 0 at the array's −x end).
    angle : ndarray, shape (S,)
        :math:`\phi_j`, the magnetisation-angle error of each segment [rad].

    Returns
    -------
    ndarray of complex, shape (n_fft // 2 + 1,)
        :math:`\tfrac{\mu_0}{2}(1 - e^{-kh_m})\,\Delta C(k)` [T·m] on the wavenumbers
        :math:`k \ge 0` of the FFT grid (``n_fft = grid_span/grid_step``): the
        ``source`` of :class:`CoilTable`.

    Raises
    ------
    ProblemError
        ``remanence`` and ``angle`` not two finite 1-D arrays of one shape (S,).
    """
    rem = np.asarray(remanence, dtype=np.float64)
    ang = np.asarray(angle, dtype=np.float64)
    if (
        rem.ndim != 1
        or rem.shape != ang.shape
        or not (np.isfinite(rem).all() and np.isfinite(ang).all())
    ):
        raise ProblemError(
            f"magnet errors: expected two finite arrays of one shape (S,), got {rem.shape}, "
            f"{ang.shape}"
        )
    n_fft = round(tp.grid_span / tp.grid_step)
    k = np.asarray(2.0 * np.pi * np.fft.rfftfreq(n_fft, d=tp.grid_step), dtype=np.float64)
    k0 = math.pi / tp.base.tau_n
    length = tp.base.array_length
    w = length / rem.size
    xj = -0.5 * length + (np.arange(rem.size) + 0.5) * w
    m0 = _harmonics(tp)[0][1] / float(np.sinc(0.25))
    psi = k0 * xj
    dmx = m0 * (rem * np.sin(psi) + ang * np.cos(psi))
    dmz = m0 * (rem * np.cos(psi) - ang * np.sin(psi))
    c = np.zeros(k.size, dtype=np.complex128)
    for x, mx, mz in zip(xj, dmx, dmz, strict=True):
        if mx or mz:
            c += np.exp(-1j * k * x) * (mz + 1j * mx)
    c *= w * np.sinc(k * w / (2.0 * np.pi))
    return np.asarray(0.5 * MU0 * (1.0 - np.exp(-k * tp.magnet_height)) * c)


def magnet_error_table(
    tp: TrueMaglevParameters, remanence: FloatArray, angle: FloatArray
) -> FloatArray:
    """The change of the nominal coil's table (:attr:`CoilTable.flat` layout) by the
    magnet errors of :func:`magnet_error_source` (exact: the table is linear in the source).

    Parameters
    ----------
    tp : TrueMaglevParameters
        The device.
    remanence : ndarray, shape (S,)
        The relative remanence error of each segment [-].
    angle : ndarray, shape (S,)
        The magnetisation-angle error of each segment [rad].

    Returns
    -------
    ndarray, shape (3, gaps · u)
        The change of :math:`F_x, F_z` [N/A] and of the moment about the force point
        [N·m/A], stored times :math:`e^{k_0 g}` as the table is; added to the nominal
        :attr:`CoilTable.flat` it gives the table of the erroneous array.

    Raises
    ------
    ProblemError
        Malformed errors (from :func:`magnet_error_source`).
    """
    return CoilTable(tp, source=magnet_error_source(tp, remanence, angle)).flat


#: Relative central-difference step of the shape derivatives of :func:`shape_basis`.
SHAPE_STEP = 0.02


@functools.lru_cache(maxsize=4)
def shape_basis(tp: TrueMaglevParameters) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    r"""The nominal coil table and its derivatives in the coil's shape, as flat arrays.

    Returns ``(T, dT/d ln c_w, dT/d ln h_c, dT/d b)`` (each (3, gaps·u), the layout of
    :attr:`CoilTable.flat`), by central differences of step :data:`SHAPE_STEP` (of the
    bundle width and height, and of τn for the pitch b). The magnet array is the
    nominal one in every build; only the coil's current distribution changes. A coil
    with relative errors :math:`(\epsilon_w, \epsilon_h, \epsilon_\ell)` and pitch error
    :math:`\Delta b` then has the table
    :math:`(1 + \epsilon_\ell)(T + \epsilon_w T_w + \epsilon_h T_h + \Delta b\,T_b)`,
    exact to first order (the linear combination keeps a draw cheap: no FFT per coil).
    Six builds of about 0.15 s each, cached per parameter set.
    """
    p = tp.base
    hc, cw, b, ell = tp.coil_height, tp.bundle_width, p.tau_n, tp.active_length
    h = SHAPE_STEP

    def flat(c: tuple[float, float, float, float]) -> FloatArray:
        return CoilTable(tp, c).flat

    t0 = coil_table(tp).flat
    dw = (flat((hc, cw * (1 + h), b, ell)) - flat((hc, cw * (1 - h), b, ell))) / (2 * h)
    dh = (flat((hc * (1 + h), cw, b, ell)) - flat((hc * (1 - h), cw, b, ell))) / (2 * h)
    db = (flat((hc, cw, b * (1 + h), ell)) - flat((hc, cw, b * (1 - h), ell))) / (2 * h * b)
    return t0, dw, dh, db


def shaped_tables(tp: TrueMaglevParameters, shape: FloatArray) -> list[CoilTable]:
    """One :class:`CoilTable` per coil for per-coil shape errors ``shape`` (N, 4).

    Columns: relative bundle width, relative coil height, relative effective length,
    pitch error [m] (:attr:`~plants.maglev.true_params.ImperfectionDraw.shape`); the
    tables are :func:`shape_basis`'s linear combinations.

    Parameters
    ----------
    tp : TrueMaglevParameters
    shape : ndarray, shape (N, 4)
        The per-coil shape errors.

    Returns
    -------
    list of CoilTable
    """
    t0, dw, dh, db = shape_basis(tp)
    base = coil_table(tp)
    out = []
    for ew, eh, el, eb in np.asarray(shape, dtype=np.float64):
        t = copy.copy(base)
        t.flat = np.asarray((1.0 + el) * (t0 + ew * dw + eh * dh + eb * db))
        t._columns = None
        out.append(t)
    return out


class TrueMaglevActuator:
    """The "measured" actuator: finite array, harmonics, tolerances.

    Parameters
    ----------
    params
        True-plant parameters (:class:`~plants.maglev.true_params.TrueMaglevParameters`).
    tolerances
        Coil offsets and amplifier errors; ``None`` draws them with ``seed``.
    seed
        Seed for :meth:`Tolerances.draw` when ``tolerances`` is None (default 0), and
        for :meth:`ImperfectionDraw.draw` when ``imperfections`` are spreads.
    imperfections
        What no model contains (docs/true_plant.md): ``None`` (default) for none, the in-family
        plant; :class:`~plants.maglev.true_params.Imperfections` spreads drawn with
        ``seed``; or a given :class:`~plants.maglev.true_params.ImperfectionDraw`. The
        coil shapes and the amplifier drift act on the actuator; the load cell, the
        clearance reference, the sweep axis and its tilt act only on what
        :mod:`~plants.maglev.measurement` and :mod:`~plants.maglev.calibration` read
        (:attr:`lab`).

    Notes
    -----
    Same pose and wrench conventions as :class:`~plants.maglev.actuator.LinearMaglevActuator`.
    :meth:`effectiveness_many` is the true Γ per ampere of *actual* coil current;
    :meth:`amplifier` maps commanded to actual currents, :math:`i = g\\,i_{cmd} + o`.
    """

    name = "maglev_true"

    def __init__(
        self,
        params: TrueMaglevParameters | None = None,
        tolerances: Tolerances | None = None,
        seed: int = 0,
        imperfections: Imperfections | ImperfectionDraw | None = None,
    ) -> None:
        self.params = params if params is not None else TrueMaglevParameters()
        n = self.params.base.n_coils
        self.tolerances = (
            tolerances if tolerances is not None else Tolerances.draw(self.params, seed)
        )
        if self.tolerances.coil_offsets.shape != (n,):
            raise ProblemError(
                f"tolerances: expected {n} coils, got {self.tolerances.coil_offsets.shape}"
            )
        self.nominal_centres: FloatArray = (
            np.arange(n, dtype=np.float64) - (n - 1) / 2
        ) * self.params.base.coil_pitch
        self.coil_centres: FloatArray = self.nominal_centres + self.tolerances.coil_offsets
        self.table = coil_table(self.params)
        if isinstance(imperfections, Imperfections):
            imperfections = ImperfectionDraw.draw(
                imperfections, n, seed, segments=magnet_segments(self.params)
            )
        elif imperfections is not None and not isinstance(imperfections, ImperfectionDraw):
            raise ProblemError(
                f"imperfections: expected Imperfections, ImperfectionDraw or None, got "
                f"{type(imperfections).__name__}"
            )
        #: The drawn imperfections (None: the in-family plant).
        self.lab: ImperfectionDraw | None = imperfections
        #: Per-coil tables when the coil shapes differ (None: every coil uses :attr:`table`).
        self.tables: list[CoilTable] | None = None
        if imperfections is not None and np.any(imperfections.shape != 0):
            if imperfections.shape.shape != (n, 4):
                raise ProblemError(
                    f"imperfections.shape: expected ({n}, 4), got {imperfections.shape.shape}"
                )
            self.tables = shaped_tables(self.params, imperfections.shape)
        if imperfections is not None and (
            np.any(imperfections.magnet_remanence) or np.any(imperfections.magnet_angle)
        ):
            # the array's errors move with it: every coil sees the same change of its table
            # (to first order; the product with a coil's shape error is second order)
            delta = magnet_error_table(
                self.params, imperfections.magnet_remanence, imperfections.magnet_angle
            )

            def moved(t: CoilTable) -> CoilTable:
                c = copy.copy(t)
                c.flat = np.asarray(t.flat + delta)
                c._columns = None
                return c

            self.tables = (
                [moved(self.table)] * n if self.tables is None else [moved(t) for t in self.tables]
            )
        #: Γ in operation over Γ during the sweeps (the magnets' temperature), else 1.
        self.remanence_scale = 1.0 if imperfections is None else imperfections.remanence_scale
        self._centre_list = [float(c) for c in self.coil_centres]
        self._geometry = (float(self.params.base.force_depth), float(self.params.base.com_height))

    @property
    def n_coils(self) -> int:
        """Number of coils."""
        return int(self.params.base.n_coils)

    def effectiveness_many(
        self, px: object, pz: object, theta: object = 0.0, *, at_calibration: bool = False
    ) -> FloatArray:
        """True Γ for k poses, shape (k, 3, N).

        Per ampere of actual coil current, in operation: times :attr:`remanence_scale`
        (the magnets' temperature, docs/true_plant.md), unless ``at_calibration`` (the
        lab's sweeps, at the reference temperature).

        Parameters
        ----------
        px, pz, theta : float or array_like
            Position [m], mechanical clearance [m] and angle [rad] (arrays broadcast).
        at_calibration : bool, optional
            The lab's sweeps, at the reference temperature (no remanence drift).

        Returns
        -------
        ndarray, shape (k, 3, N)
        """
        x, z, th = np.broadcast_arrays(
            np.asarray(px, dtype=np.float64).reshape(-1),
            np.asarray(pz, dtype=np.float64).reshape(-1),
            np.asarray(theta, dtype=np.float64).reshape(-1),
        )
        p = self.params.base
        f = p.force_depth
        cth, sth = np.cos(th)[:, None], np.sin(th)[:, None]
        x1, z1, c = x[:, None], z[:, None], self.coil_centres[None, :]
        u, gap = coil_frame(x1, z1, cth, sth, c, f)
        if self.tables is None:
            ftx, ftz, mom = self.table.lookup(u, gap)
        else:
            ftx, ftz, mom = np.stack(
                [t.lookup(u[:, k], gap[:, k]) for k, t in enumerate(self.tables)], axis=-1
            )
        out = np.stack(stage_wrench(ftx, ftz, mom, x1, z1, cth, sth, c, f, p.com_height), axis=1)
        if self.remanence_scale != 1.0 and not at_calibration:
            out = out * self.remanence_scale
        return np.asarray(out, dtype=np.float64)

    def effectiveness_one(self, px: float, pz: float, theta: float) -> FloatArray:
        """True Γ (3, N) at one pose.

        The same as :meth:`effectiveness_many`, with less overhead.

        Parameters
        ----------
        px, pz, theta : float
            Position [m], mechanical clearance [m] and angle [rad].

        Returns
        -------
        ndarray, shape (3, N)
        """
        f, h = self._geometry
        cth, sth = math.cos(theta), math.sin(theta)
        lookups = (
            [self.table.lookup_one] * len(self._centre_list)
            if self.tables is None
            else [t.lookup_one for t in self.tables]
        )
        cols = []
        for c, lookup in zip(self._centre_list, lookups, strict=True):
            u, gap = coil_frame(px, pz, cth, sth, c, f)
            ftx, ftz, mom = lookup(u, gap)
            cols.append(stage_wrench(ftx, ftz, mom, px, pz, cth, sth, c, f, h))
        if self.remanence_scale != 1.0:
            return np.array(cols).T * self.remanence_scale
        return np.array(cols).T

    def amplifier(self, commanded: object) -> FloatArray:
        """Actual coil currents for commands (..., N) [A].

        :math:`i_k = g_k i_{k,cmd} + o_k`.

        Parameters
        ----------
        commanded : array_like, shape (..., N)
            Commanded currents [A].

        Returns
        -------
        ndarray, shape (..., N)
            Actual currents [A].
        """
        i = np.asarray(commanded, dtype=np.float64)
        tol = self.tolerances
        if self.lab is not None and (
            self.lab.amp_gain_drift.any() or self.lab.amp_offset_drift.any()
        ):
            gain = tol.amp_gains + self.lab.amp_gain_drift
            return np.asarray(gain * i + tol.amp_offsets + self.lab.amp_offset_drift)
        return np.asarray(tol.amp_gains * i + tol.amp_offsets, dtype=np.float64)

    def amplifier_at_calibration(self, commanded: object) -> FloatArray:
        """Actual coil currents during the lab's sweeps (before the amplifier drift) [A].

        :math:`i_k = g_k i_{k,cmd} + o_k`: :meth:`amplifier` without the drift of
        :attr:`lab`; what :mod:`~plants.maglev.measurement` and
        :mod:`~plants.maglev.calibration` see.

        Parameters
        ----------
        commanded : array_like, shape (..., N)
            Commanded currents [A].

        Returns
        -------
        ndarray, shape (..., N)
        """
        i = np.asarray(commanded, dtype=np.float64)
        tol = self.tolerances
        return np.asarray(tol.amp_gains * i + tol.amp_offsets, dtype=np.float64)

    def wrench_many(
        self, commanded: object, px: object, pz: object, theta: object = 0.0
    ) -> FloatArray:
        """True wrench (k, 3) for commanded currents (k, N).

        Through the static amplifier model.

        Parameters
        ----------
        commanded : array_like, shape (k, N)
            Commanded currents [A].
        px, pz, theta : float or array_like
            The poses (arrays broadcast to k).

        Returns
        -------
        ndarray, shape (k, 3)
            :math:`\\Gamma_{true}(p)\\,(g\\,i_{cmd} + o)` [N, N, N·m].
        """
        i = as_float_array(commanded, "commanded", shape=(None, self.n_coils))
        gam = self.effectiveness_many(px, pz, theta)
        return np.asarray(np.einsum("kmn,kn->km", gam, self.amplifier(i)), dtype=np.float64)

    def back_emf(self, gamma: FloatArray, twist: FloatArray) -> FloatArray:
        """Back-EMF per coil [V] (reciprocity).

        :math:`e = \\Gamma^T [v_x, v_z, \\omega_y]`.

        Parameters
        ----------
        gamma : ndarray, shape (3, N)
            The true Γ at the pose [N/A, N/A, N·m/A].
        twist : ndarray, shape (3,)
            :math:`[v_x, v_z, \\omega_y]` [m/s, m/s, rad/s].

        Returns
        -------
        ndarray, shape (N,)
            [V].
        """
        return np.asarray(np.einsum("...mn,...m->...n", gamma, twist), dtype=np.float64)
