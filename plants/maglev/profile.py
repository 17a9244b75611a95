"""The common face of the maglev models that are a per-coil force profile on one geometry.

A :class:`ProfileModel` supplies only the profile: the translator-frame force
:math:`(F^t_x, F^t_z)` per ampere and its moment :math:`M` about the coil's force point, as
functions of the coil-local coordinate :math:`u` and clearance :math:`g` of
:func:`~plants.maglev.geometry.coil_frame`, vectorised (:meth:`ProfileModel._profile`) and
on floats (:meth:`ProfileModel._profile_one`). Everything else, the pose checks, the
geometry and Γ about the centre of mass (:func:`~plants.maglev.geometry.stage_wrench`), is
here once, for :class:`~plants.maglev.harmonic.HarmonicModel` and
:class:`~plants.maglev.tabulated.TabulatedModel`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from allocator.arrays import FloatArray, IntArray
from allocator.commutation import CoilSchedule
from allocator.emit import ClosedFormKernel, CTarget, ModelC
from allocator.errors import ProblemError

from .geometry import coil_frame, stage_wrench
from .model import PoseDomain
from .params import MaglevParameters

__all__ = ["ProfileModel"]


class ProfileModel:
    """Γ from a per-coil profile on the maglev geometry (an :class:`allocator.EffectivenessModel`).

    Subclasses call :meth:`_init_geometry` and implement :meth:`_profile` and
    :meth:`_profile_one`. Pose ``(px, pz, theta)`` and wrench ``[Fx, Fz, Ty]`` per ampere
    as in :class:`~plants.maglev.model.MaglevModel`.

    The domain (:attr:`domain`, a :class:`~plants.maglev.model.PoseDomain`): every finite
    ``px``, :math:`|\\theta| \\le` :data:`~plants.maglev.model.MAX_THETA`, the clearance
    bounds the subclass sets (default :math:`0 < p_z`), and the floor: at every pose, the
    field of the coils evaluated, :math:`(\\sum_k F^{t\\,2}_{x,k} + F^{t\\,2}_{z,k})^{1/2}` per
    ampere, must reach
    :data:`~plants.maglev.model.GAMMA_FLOOR` (a field that is data can vanish anywhere,
    e.g. off a map with ``outside="zero"``), else :class:`~allocator.OutOfDomain`.
    """

    n_dof = 3
    pose_size = 3
    params: MaglevParameters
    n_coils: int
    coil_offsets: FloatArray
    coil_centres: FloatArray

    def _init_geometry(self, params: object, coil_offsets: object) -> None:
        """Set ``params``, ``n_coils``, the coil offsets and centres (checked)."""
        if not isinstance(params, MaglevParameters):
            raise ProblemError(f"params: expected MaglevParameters, got {type(params).__name__}")
        self.params = params
        self.n_coils = n = int(params.n_coils)
        offsets = np.zeros(n) if coil_offsets is None else coil_offsets
        off = np.array(offsets, dtype=np.float64) if not isinstance(offsets, str) else None
        if off is None or off.shape != (n,) or not np.isfinite(off).all():
            raise ProblemError(f"coil_offsets: expected {n} finite values [m], got {offsets!r}")
        off.setflags(write=False)
        self.coil_offsets = off
        nominal = (np.arange(n) - (n - 1) / 2) * params.coil_pitch
        self.coil_centres = nominal + off
        self.coil_centres.setflags(write=False)
        self._centre_list = [float(c) for c in self.coil_centres]
        self._consts = (float(params.force_depth), float(params.com_height))
        self.set_domain(PoseDomain((0.0, math.inf)))

    def set_domain(self, domain: PoseDomain) -> None:
        """Set :attr:`domain` (a subclass's clearance bounds; the floor is checked here).

        Parameters
        ----------
        domain : PoseDomain
        """
        self.domain = domain
        self._bounds = (domain.pz[0], domain.pz[1], domain.theta_max, domain.gamma_floor)

    def _profile(self, u: FloatArray, gap: FloatArray, coils: IntArray) -> tuple[Any, Any, Any]:
        """``(F^t_x, F^t_z, M)`` per ampere of ``coils`` at ``(u, gap)``, elementwise."""
        raise NotImplementedError

    def _profile_one(self, k: int, u: float, gap: float) -> tuple[float, float, float]:
        """:meth:`_profile` of coil ``k`` on Python floats (the same formula)."""
        raise NotImplementedError

    def _emit_profile(self, target: CTarget) -> tuple[str, str]:
        """The C of :meth:`_profile` (declarations, body of ``<prefix>_profile``, see
        :func:`plants.maglev.codegen.profile_c`)."""
        raise NotImplementedError

    def emit_c(self, target: CTarget) -> ModelC:
        """The C of Γ and of the domain test (:class:`allocator.emit.EmittableModel`): the
        geometry and the floor here (:func:`plants.maglev.codegen.profile_c`), the profile
        from the subclass (:meth:`_emit_profile`).

        Parameters
        ----------
        target : CTarget

        Returns
        -------
        ModelC
        """
        from .codegen import profile_c

        what = (
            f"{self!r}, centres {self.coil_centres.tolist()} m. pose = (px [m], pz [m], "
            "theta [rad]), w = (Fx [N], Fz [N], Ty [N m])"
        )
        return profile_c(self, target, self._emit_profile(target), what)

    def closed_form_kernel(
        self, schedule: CoilSchedule, *, build: bool = True
    ) -> ClosedFormKernel | None:
        """The compiled closed form on ``schedule`` for :meth:`allocator.Plan.run`, or None
        (:func:`plants.maglev.compiled.closed_form_kernel`: the C of :meth:`emit_c`).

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
        from .compiled import closed_form_kernel

        return closed_form_kernel(self, schedule, build=build)

    def check_poses(self, poses: FloatArray) -> None:
        """Raise :class:`~allocator.OutOfDomain` unless every pose (k, 3) is within the
        bounds of :attr:`domain`.

        Parameters
        ----------
        poses : ndarray, shape (k, 3)
            Poses :math:`(p_x, p_z, \\theta)` [m, m, rad].

        Raises
        ------
        OutOfDomain
            Naming the first pose outside.
        """
        self.domain.check(poses)

    def effectiveness(self, poses: FloatArray, coils: IntArray) -> FloatArray:
        """Γ (k, 3, a) of coils (k, a) at poses (k, 3).

        Parameters
        ----------
        poses : ndarray, shape (k, 3)
            Poses :math:`(p_x, p_z, \\theta)` [m, m, rad].

        coils : ndarray of int, shape (k, a)

        Returns
        -------
        ndarray, shape (k, 3, a)
        """
        self.check_poses(poses)
        x, z, th = poses[:, 0:1], poses[:, 1:2], poses[:, 2:3]
        ct, st = np.cos(th), np.sin(th)
        c = self.coil_centres[coils]
        f, h = self._consts
        u, gap = coil_frame(x, z, ct, st, c, f)
        ftx, ftz, mom = self._profile(u, gap, coils)
        field = ftx * ftx
        field += ftz * ftz
        field = field.sum(axis=1) if field.ndim == 2 else field.reshape(-1)
        if not (field >= self._bounds[3] ** 2).all():
            self.domain.check_floor(np.sqrt(field), poses, coils)
        return np.stack(stage_wrench(ftx, ftz, mom, x, z, ct, st, c, f, h), axis=1)

    def effectiveness_at(
        self, pose: tuple[float, ...], coils: tuple[int, ...]
    ) -> list[tuple[float, float, float]]:
        """Γ of one pose as Python floats: one ``(Fx, Fz, Ty)`` per coil (the same formula).

        Parameters
        ----------
        pose : tuple of float
            :math:`(p_x, p_z, \\theta)`.
        coils : tuple of int

        Returns
        -------
        list of tuple of float
        """
        x, z, th = pose
        zlo, zhi, tmax, floor = self._bounds
        if not (zlo < z <= zhi and -tmax <= th <= tmax and x - x == 0.0):
            self.domain.check_one(x, z, th)
        ct, st = math.cos(th), math.sin(th)
        f, h = self._consts
        centres = self._centre_list
        profile = self._profile_one
        out: list[Any] = []
        field = 0.0
        for k in coils:
            c = centres[k]
            u, gap = coil_frame(x, z, ct, st, c, f)
            ftx, ftz, mom = profile(k, u, gap)
            field += ftx * ftx + ftz * ftz
            out.append(stage_wrench(ftx, ftz, mom, x, z, ct, st, c, f, h))
        if not field >= floor * floor:
            self.domain.check_floor([math.sqrt(field)], [pose], list(coils))
        return out
