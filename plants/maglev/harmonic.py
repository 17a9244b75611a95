"""A harmonic effectiveness model of the maglev actuator: odd spatial harmonics per coil.

The first-harmonic model of seed 000 (eqs. 3-5, :class:`~plants.maglev.model.MaglevModel`)
plus optional odd harmonics :math:`n = 3, 5, \\dots`, each with its own amplitude and phase
per coil and per force component, and a position offset per coil. With the coil-local
coordinate :math:`u_k` and clearance :math:`g_k` of the force point
(:func:`~plants.maglev.geometry.coil_frame`) and :math:`\\lambda = \\pi/\\tau_n`, the force
on the translator per ampere in the translator frame is

.. math::

    F^t_{x,k} = -\\sum_n A^x_{kn}\\, e^{-n\\lambda g_k} \\sin(n\\lambda u_k + \\varphi^x_{kn}),
    \\qquad
    F^t_{z,k} = \\sum_n A^z_{kn}\\, e^{-n\\lambda g_k} \\cos(n\\lambda u_k + \\varphi^z_{kn}),

a point force at the force point (no couple), turned into the wrench about the centre of
mass by :func:`~plants.maglev.geometry.stage_wrench`. Harmonic :math:`n` of a field below
its source decays as :math:`e^{-n\\lambda g}`: that is physics, not a fitted parameter.
:meth:`HarmonicModel.nominal` (order 1, :math:`A^x = K_x`, :math:`A^z = K_z`, zero phases)
is exactly :class:`~plants.maglev.model.MaglevModel`; a test keeps them equal.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from allocator.arrays import FloatArray, IntArray
from allocator.emit import CTarget
from allocator.errors import ProblemError

from .model import GAMMA_FLOOR, PoseDomain, maglev_domain
from .params import MaglevParameters
from .profile import ProfileModel

__all__ = ["HarmonicModel"]


def _per_coil(value: object, name: str, shape: tuple[int, ...]) -> FloatArray:
    """A finite float array of ``shape`` (a read-only copy), or a ProblemError naming it."""
    a = np.array(value, dtype=np.float64) if not isinstance(value, str) else None
    if a is None or a.shape != shape or not np.isfinite(a).all():
        raise ProblemError(f"{name}: expected finite values of shape {shape}, got {value!r}")
    a.setflags(write=False)
    return a


class HarmonicModel(ProfileModel):
    """Γ from odd spatial harmonics per coil: an :class:`allocator.EffectivenessModel`.

    Parameters
    ----------
    params
        Device parameters (pitch, force depth, centre-of-mass height, coil pitch).
    orders
        Harmonic orders :math:`n`, odd and positive, without repeats (e.g. ``(1, 3, 5)``).
    amplitudes
        :math:`(A^x, A^z)` per coil and order [N/A at zero clearance], shape
        (n_coils, len(orders), 2).
    phases
        :math:`(\\varphi^x, \\varphi^z)` [rad], the same shape.
    coil_offsets
        Coil-centre offsets [m] from the nominal centres, shape (n_coils,); ``None`` = 0.

    Notes
    -----
    Pose ``(px, pz, theta)`` and wrench ``[Fx, Fz, Ty]`` per ampere as in
    :class:`~plants.maglev.model.MaglevModel`. The domain
    (:class:`~plants.maglev.profile.ProfileModel`): every finite ``px``,
    :math:`|\\theta| \\le 0.1`, :math:`0 < p_z \\le p_{z,max}` with
    :math:`p_{z,max} = \\max_n \\ln(A_n / \\text{floor}) / (n\\lambda)` (:math:`A_n` the
    largest amplitude of order :math:`n`: where the slowest-decaying term reaches
    :data:`~plants.maglev.model.GAMMA_FLOOR`), and the floor on the field at each pose.
    A model whose every amplitude is below the floor has no field (``ProblemError``).
    """

    def __init__(
        self,
        params: MaglevParameters,
        orders: tuple[int, ...],
        amplitudes: object,
        phases: object,
        coil_offsets: object = None,
    ) -> None:
        self._init_geometry(params, coil_offsets)
        n = self.n_coils
        ords = tuple(orders) if isinstance(orders, tuple | list) else None
        if (
            not ords
            or any(type(o) is not int or o < 1 or o % 2 == 0 for o in ords)
            or len(set(ords)) != len(ords)
        ):
            raise ProblemError(
                f"orders: expected distinct odd positive integers, e.g. (1, 3, 5), got {orders!r}"
            )
        self.orders: tuple[int, ...] = ords
        shape = (n, len(ords), 2)
        self.amplitudes = _per_coil(amplitudes, "amplitudes", shape)
        self.phases = _per_coil(phases, "phases", shape)
        lam = math.pi / params.tau_n
        self._lam = lam
        # the clearance at which the slowest-decaying term A e^{-nλ pz} reaches the floor
        amp = np.abs(self.amplitudes).max(axis=(0, 2))  # per order
        reach = [
            maglev_domain(float(a), o * lam).pz[1]
            for a, o in zip(amp, ords, strict=True)
            if a > GAMMA_FLOOR
        ]
        if not reach:
            maglev_domain(float(amp.max()), lam)  # raises: the model has no field
        self.set_domain(PoseDomain((0.0, max(reach))))
        # per coil: [(n·λ, A^x, φ^x, A^z, φ^z) per order] as floats for the one-pose path
        self._terms = [
            [
                (o * lam, *(float(v) for v in (a[j, 0], ph[j, 0], a[j, 1], ph[j, 1])))
                for j, o in enumerate(ords)
            ]
            for a, ph in zip(self.amplitudes, self.phases, strict=True)
        ]

    @classmethod
    def nominal(cls, params: MaglevParameters | None = None) -> HarmonicModel:
        """The first harmonic of seed 000 (eqs. 3-5): :class:`MaglevModel` as a harmonic model.

        Parameters
        ----------
        params : MaglevParameters, optional

        Returns
        -------
        HarmonicModel
        """
        p = params if params is not None else MaglevParameters()
        amp = np.zeros((p.n_coils, 1, 2))
        amp[:, 0, 0], amp[:, 0, 1] = p.k_x, p.k_z
        return cls(p, (1,), amp, np.zeros_like(amp))

    def __repr__(self) -> str:
        return f"HarmonicModel({self.n_coils} coils, orders {self.orders})"

    def _profile(self, u: FloatArray, gap: FloatArray, coils: IntArray) -> tuple[Any, Any, Any]:
        """The harmonic series, elementwise over coils (k, a); a point force (no couple)."""
        ftx = np.zeros(u.shape)
        ftz = np.zeros(u.shape)
        for j, o in enumerate(self.orders):
            decay = np.exp(-o * self._lam * gap)
            arg = o * self._lam * u
            a, ph = self.amplitudes[coils, j], self.phases[coils, j]
            ftx -= a[..., 0] * decay * np.sin(arg + ph[..., 0])
            ftz += a[..., 1] * decay * np.cos(arg + ph[..., 1])
        return ftx, ftz, 0.0

    def _profile_one(self, k: int, u: float, gap: float) -> tuple[float, float, float]:
        """The harmonic series of coil ``k`` on Python floats."""
        sin, cos, exp = math.sin, math.cos, math.exp
        ftx = ftz = 0.0
        for nl, ax, px_, az, pz_ in self._terms[k]:
            decay = exp(-nl * gap)
            ftx -= ax * decay * sin(nl * u + px_)
            ftz += az * decay * cos(nl * u + pz_)
        return ftx, ftz, 0.0

    def _emit_profile(self, target: CTarget) -> tuple[str, str]:
        """The harmonic series in C (:func:`plants.maglev.codegen.harmonic_profile_c`)."""
        from .codegen import harmonic_profile_c

        return harmonic_profile_c(self, target)
