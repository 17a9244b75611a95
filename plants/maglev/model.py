"""The commutation model Γ(px, pz, θ) of the linear maglev actuator (seed 000, eqs. 3-6).

Single-coil model (eqs. 3-5) with the translator angle θ: coil ``k`` at :math:`c_k`,
translator reference point O (the magnet underside below the centre of mass) at
:math:`(p_x, p_z)` above the coil tops, rotated by θ about y. The coil's force point P_k
lies ``f = force_depth`` below its top; in the translator frame it sits at
:math:`(u_k, -(g_k + f))` with

.. math::

    u_k = \\cos\\theta\\,(c_k - p_x) + \\sin\\theta\\,(p_z + f), \\qquad
    g_k = \\cos\\theta\\,(p_z + f) - \\sin\\theta\\,(c_k - p_x) - f,

and the force on the translator is, in that frame,

.. math::

    F^t_k = i_k\\,e^{-\\lambda g_k}
    \\begin{bmatrix} K_x \\sin(-\\pi u_k/\\tau_n) \\\\ K_z \\cos(\\pi u_k/\\tau_n)\\end{bmatrix},
    \\qquad K_x = 4NB_z\\tau_n,\\; K_z = 4\\sqrt2 NB_{xy}\\tau_n .

Rotated back to the coil frame, :math:`F = R(\\theta) F^t`, it acts at the coil's force
plane (``force_depth`` below the coil top), so the torque about the centre of mass is
:math:`T_y = r_z F_x - r_x F_z`. At θ = 0 this is exactly eqs. 3-4 with the torque arm
``force_depth + pz + com_height``. The model derives from the flux linkage
:meth:`MaglevModel.flux_linkage` (virtual work), so force, torque and back-EMF are
mutually consistent for any θ.

At θ = 0 with nominal coil centres the coils sit exactly 270° apart electrically
(pitch :math:`3/2\\,\\tau_n`), so every force entry is :math:`\\pm K e^{-\\lambda p_z}\\sin\\varphi`
or :math:`\\pm K e^{-\\lambda p_z}\\cos\\varphi` of one angle φ: :meth:`MaglevModel.effectiveness`
then evaluates two trigonometric functions per pose. That is the same formula with
:math:`\\cos\\theta = 1`, :math:`\\sin\\theta = 0` and :math:`\\varphi_k = \\varphi_0 - 3\\pi k/2`
(tested equal to the general branch and to the gradient of the flux linkage).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from allocator.arrays import BoolArray, FloatArray, IntArray
from allocator.commutation import CoilSchedule
from allocator.emit import ClosedFormKernel, CTarget, ModelC
from allocator.errors import OutOfDomain, ProblemError

from .first_harmonic import wave_force
from .geometry import coil_frame, stage_wrench
from .params import MaglevParameters

__all__ = ["GAMMA_FLOOR", "MAX_THETA", "MaglevModel", "PoseDomain", "maglev_domain"]

#: Largest |θ| [rad] of the model (the small-angle range of the paper's set-up).
MAX_THETA = 0.1

#: Floor on the field of a maglev model [N/A]: at a pose where the forces per ampere of
#: the coils asked for (their norm) are below it, the field has fallen away (a pose metres
#: away, or off a map that ends in zeros). One newton there needs a megaampere, five
#: orders beyond the actuator's 10 A amplifiers, and Γ D Γᵀ (∝ Γ²) sinks towards the
#: round-off of the model: not a commutation problem, so an :class:`~allocator.OutOfDomain`
#: rather than a status.
GAMMA_FLOOR = 1e-6

# (sin, cos) of φ − 3π/2·j in terms of (sin φ, cos φ): period 4 in j
_QUAD = np.array(
    [((1, 0), (0, 1)), ((0, 1), (-1, 0)), ((-1, 0), (0, -1)), ((0, -1), (1, 0))], dtype=np.float64
)
_INF = math.inf


@dataclass(frozen=True)
class PoseDomain:
    r"""The valid poses of a maglev effectiveness model: its one domain rule.

    A pose ``(px, pz, theta)`` is in the domain when

    .. math::

        p_{x,min} \le p_x \le p_{x,max}, \qquad p_{z,min} < p_z \le p_{z,max},
        \qquad |\theta| \le \theta_{max},

    all finite, and (for the models whose field is data: harmonic, tabulated) where the
    field of the coils evaluated, the norm of their translator-frame forces per ampere
    :math:`(\sum_k F^{t\,2}_{x,k} + F^{t\,2}_{z,k})^{1/2}`, reaches ``gamma_floor``. Outside it every path (``effectiveness``, ``effectiveness_at``,
    :class:`allocator.Plan`'s ``step``, ``run`` and ``table``, ``commutate`` and
    ``commutate_trajectory``) raises :class:`~allocator.OutOfDomain`; the generated C
    returns ``CB_DOMAIN``.

    Attributes
    ----------
    pz
        ``(pz_min, pz_max)`` [m]: the clearance bounds, the lower one open (a clearance
        must be > ``pz_min``, 0 for every model here).
    theta_max
        Largest :math:`|\theta|` [rad].
    gamma_floor
        Floor on the field [N/A] (:data:`GAMMA_FLOOR`).
    px
        ``(px_min, px_max)`` [m], closed. The models here are infinite periodic arrays,
        defined for every finite ``px``: ``(-inf, inf)``, and the stroke of the
        commutation scheme bounds where they are commutated
        (:class:`~allocator.OutOfStroke`, ``CB_OUTSIDE``).
    """

    pz: tuple[float, float]
    theta_max: float = MAX_THETA
    gamma_floor: float = GAMMA_FLOOR
    px: tuple[float, float] = (-_INF, _INF)

    def contains(self, poses: FloatArray) -> BoolArray:
        """True (k,) where a pose (k, 3) is in the domain's bounds (NaN: False).

        The floor on the field is a property of Γ, checked where Γ is evaluated.

        Parameters
        ----------
        poses : ndarray, shape (k, 3)
            Poses :math:`(p_x, p_z, \\theta)` [m, m, rad].

        Returns
        -------
        ndarray of bool, shape (k,)
        """
        x, z, th = poses[:, 0], poses[:, 1], poses[:, 2]
        lo, hi = self.pz
        ok = (z > lo) & (z <= hi) & (np.abs(th) <= self.theta_max)
        return np.asarray(ok & (x >= self.px[0]) & (x <= self.px[1]) & np.isfinite(x))

    def check(self, poses: FloatArray) -> None:
        """Raise :class:`~allocator.OutOfDomain` naming the first pose (k, 3) outside.

        Parameters
        ----------
        poses : ndarray, shape (k, 3)
            Poses :math:`(p_x, p_z, \\theta)` [m, m, rad].

        Raises
        ------
        OutOfDomain
            Naming the pose, the bound it breaks and its index.
        """
        x, z, th = poses[:, 0], poses[:, 1], poses[:, 2]
        lo, hi = self.pz
        ok = (z > lo) & (z <= hi) & (np.abs(th) <= self.theta_max)
        tot = float(x.sum())
        if not ok.all() or not tot - tot == 0.0 or self.px != (-_INF, _INF):
            bad = ~self.contains(poses)
            if bad.any():
                j = int(np.argmax(bad))
                self.check_one(
                    float(x[j]), float(z[j]), float(th[j]), None if poses.shape[0] == 1 else j
                )

    def check_one(self, x: float, z: float, th: float, j: int | None = None) -> None:
        """:meth:`check` of one pose given as floats (``j``: its index in a batch).

        Parameters
        ----------
        x, z, th : float
            :math:`p_x, p_z, \\theta` [m, m, rad].
        j : int, optional
            Its index in a batch (for the message).

        Raises
        ------
        OutOfDomain
            The pose is outside (NaN included).
        """
        idx = "" if j is None else f"[{j}]"
        lo, hi = self.pz
        if not lo < z <= hi:
            if not z > lo:
                raise OutOfDomain(
                    f"pz{idx}: the mechanical clearance must be finite and > {lo:g} m, got {z} "
                    f"(the model's domain is ({lo:g}, {hi:.6g}] m)"
                )
            raise OutOfDomain(
                f"pz{idx}: the mechanical clearance {z} m is beyond the model's domain "
                f"({lo:g}, {hi:.6g}] m: there its field is below {self.gamma_floor:g} N/A"
            )
        if not abs(th) <= self.theta_max:
            raise OutOfDomain(
                f"theta{idx}: {th} rad is beyond the small-angle range |θ| <= {self.theta_max} rad"
            )
        if not self.px[0] <= x <= self.px[1] or not math.isfinite(x):
            raise OutOfDomain(
                f"px{idx}: {x} m is outside the model's domain [{self.px[0]:.6g}, "
                f"{self.px[1]:.6g}] m (it must be finite)"
            )

    def check_floor(self, field: Any, poses: Any, coils: Any) -> None:
        """Raise :class:`~allocator.OutOfDomain` where ``field`` (k,), the field of the coils
        evaluated at each pose (the norm of their forces per ampere), is below
        :attr:`gamma_floor`.

        Parameters
        ----------
        field : ndarray, shape (k,)
            The field of the active coils at each pose (the norm of their forces per ampere)
            [N/A].
        poses : ndarray, shape (k, 3)
            The poses (for the message).
        coils : ndarray of int
            The active coils (for the message).

        Raises
        ------
        OutOfDomain
            Naming the first pose where the field is below the floor.
        """
        low = ~(np.asarray(field) >= self.gamma_floor)
        if low.any():
            j = int(np.argmax(low))
            pose = [float(v) for v in np.asarray(poses).reshape(-1, 3)[j]]
            cs = np.asarray(coils)
            cs = cs[j] if cs.ndim == 2 else cs
            raise OutOfDomain(
                f"pose{'' if low.size == 1 else f'[{j}]'}: {pose} is outside the model's domain: "
                f"the field has fallen away: the forces per ampere of coils "
                f"{cs.tolist()} have the norm {float(np.asarray(field).reshape(-1)[j]):.3g} N/A, below "
                f"the floor {self.gamma_floor:g} N/A"
            )


def maglev_domain(amplitude: float, decay: float) -> PoseDomain:
    r"""The domain of a field :math:`A e^{-\kappa p_z}` (``amplitude`` A [N/A], ``decay``
    κ [1/m]): it reaches the floor at :math:`p_{z,max} = \ln(A / \text{floor}) / \kappa`.

    Parameters
    ----------
    amplitude : float
        :math:`A` [N/A], > 0.
    decay : float
        :math:`\kappa` [1/m], > 0.

    Returns
    -------
    PoseDomain

    Raises
    ------
    ProblemError
        ``amplitude`` or ``decay`` not finite and > 0.
    """
    if not amplitude > GAMMA_FLOOR:
        raise ProblemError(
            f"amplitudes: the largest field constant {amplitude} N/A is below the floor "
            f"{GAMMA_FLOOR:g} N/A: the model has no field"
        )
    return PoseDomain((0.0, math.log(amplitude / GAMMA_FLOOR) / decay))


class MaglevModel:
    """Γ of the maglev actuator: an :class:`allocator.EffectivenessModel`.

    Parameters
    ----------
    params
        Device parameters (:class:`~plants.maglev.params.MaglevParameters`).
    coil_offsets
        Per-coil corrections of the coil centres [m] (section V's calibration), shape
        (n_coils,), finite; ``None`` = nominal.

    Notes
    -----
    Pose ``(px, pz, theta)``: position along the coils [m] (origin between the two
    middle coils), mechanical clearance [m], angle about y [rad]. Wrench
    ``[Fx, Fz, Ty]`` [N, N, N·m] about the centre of mass, per ampere.

    The domain (:attr:`domain`, a :class:`PoseDomain`): every finite ``px``,
    :math:`0 < p_z \\le p_{z,max}` and :math:`|\\theta| \\le` :data:`MAX_THETA`. The field's
    amplitude :math:`K e^{-\\lambda p_z}` (:math:`K = \\max(K_x, K_z)`) reaches the floor
    :data:`GAMMA_FLOOR` at :math:`p_{z,max} = \\ln(K/\\text{floor})/\\lambda` (107.6 mm for
    the default parameters): the floor on Γ of this model is that clearance bound, as
    its amplitude is known in closed form.
    """

    n_dof = 3
    pose_size = 3
    #: Largest |θ| of the model [rad] (:data:`MAX_THETA`).
    max_theta = MAX_THETA

    def __init__(self, params: MaglevParameters, coil_offsets: FloatArray | None = None) -> None:
        self.params = params
        self.n_coils = n = int(params.n_coils)
        #: The valid poses (:class:`PoseDomain`): the model's one domain rule.
        self.domain = maglev_domain(max(abs(params.k_x), abs(params.k_z)), params.lam)
        self._zmax = self.domain.pz[1]
        nominal = (np.arange(n) - (n - 1) / 2) * params.coil_pitch
        offsets = np.zeros(n) if coil_offsets is None else np.asarray(coil_offsets, np.float64)
        if offsets.shape != (n,) or not np.isfinite(offsets).all():
            raise ProblemError(f"coil_offsets: expected {n} finite values [m], got {offsets!r}")
        self.coil_offsets = offsets.copy()
        self.coil_centres: FloatArray = nominal + self.coil_offsets
        for arr in (self.coil_offsets, self.coil_centres):
            arr.setflags(write=False)
        self._centre_list = [float(c) for c in self.coil_centres]
        # the constants of _columns, read once (the parameters derive them on access)
        self._consts = (
            float(params.force_depth),
            float(params.com_height),
            float(params.lam),
            math.pi / params.tau_n,
            float(params.k_x),
            float(params.k_z),
        )
        # per coil k: Fx and Fz per ampere in terms of (sin φ, cos φ), φ = φ_0 at coil 0,
        # with the force constants folded in (the rows of _QUAD for k mod 4)
        q = _QUAD[np.arange(n) % 4]
        self._quad = (
            params.k_x * q[:, 0, 0],
            params.k_x * q[:, 0, 1],
            params.k_z * q[:, 1, 0],
            params.k_z * q[:, 1, 1],
        )
        # the two-trig structure: nominal centres at a pitch of exactly 3/2 τn
        self._periodic = bool(
            not self.coil_offsets.any() and params.coil_pitch == 1.5 * params.tau_n
        )

    def __repr__(self) -> str:
        kind = "nominal" if not self.coil_offsets.any() else "calibrated"
        return f"MaglevModel({self.n_coils} coils, {kind} centres)"

    # ---- the pose domain (the one copy of the maglev pose checks) -----------------------
    def check_poses(self, poses: FloatArray) -> None:
        """Raise :class:`~allocator.OutOfDomain` unless every pose (k, 3) is in
        :attr:`domain`.

        Parameters
        ----------
        poses : ndarray, shape (k, 3)
            Poses :math:`(p_x, p_z, \\theta)` [m, m, rad].

        Raises
        ------
        OutOfDomain
            Naming the first pose outside (:meth:`PoseDomain.check`).
        """
        self.domain.check(poses)

    # ---- Γ ------------------------------------------------------------------------------
    def effectiveness(self, poses: FloatArray, coils: IntArray) -> FloatArray:
        """Γ (k, 3, a) of coils (k, a) at poses (k, 3) (see the module docstring).

        Evaluated in the layout (3, a, k), where every operation is a contiguous vector
        over the poses, and returned as a (k, 3, a) view of it.

        Parameters
        ----------
        poses : ndarray, shape (k, 3)
            Poses :math:`(p_x, p_z, \\theta)` [m, m, rad].

        coils : ndarray of int, shape (k, a)
            The coils (0-based) per pose.

        Returns
        -------
        ndarray, shape (k, 3, a)
            :math:`(F_x, F_z, T_y)` per ampere [N/A, N/A, N·m/A] of each coil.

        Raises
        ------
        OutOfDomain
            A pose outside :attr:`domain`.
        """
        self.check_poses(poses)
        p = self.params
        x, z, th = np.ascontiguousarray(poses.T)  # (k,) each, contiguous
        ct_ = np.ascontiguousarray(coils.T)  # (a, k)
        c = self.coil_centres[ct_]
        out = np.empty((3, ct_.shape[0], ct_.shape[1]))
        if self._periodic and not th.any():
            # θ = 0, nominal centres: φ_k = φ_0 − 3πk/2, two trig functions per pose
            amp = np.exp(-p.lam * z)
            phi = (np.pi / p.tau_n) * (x - self.coil_centres[0])
            s_, c_ = amp * np.sin(phi), amp * np.cos(phi)  # (k,)
            qxs, qxc, qzs, qzc = self._quad  # per coil: (sin, cos) of φ_k in (sin φ, cos φ)
            gx = np.multiply(qxs[ct_], s_, out=out[0])
            gx += qxc[ct_] * c_
            gz = np.multiply(qzs[ct_], s_, out=out[1])
            gz += qzc[ct_] * c_
            np.multiply(x - c, gz, out=out[2])
            out[2] -= (p.force_depth + z + p.com_height) * gx
        else:
            out[0], out[1], out[2] = self._columns(
                x, z, np.cos(th), np.sin(th), c, np.sin, np.cos, np.exp
            )
        return out.transpose(2, 0, 1)

    def effectiveness_at(
        self, pose: tuple[float, ...], coils: tuple[int, ...]
    ) -> list[tuple[float, float, float]]:
        """Γ of one pose as Python floats: one ``(Fx, Fz, Ty)`` column per coil.

        The same formula as :meth:`effectiveness` (:meth:`_columns`, evaluated on floats
        with :mod:`math`); :class:`allocator.Plan` uses it for one sample, where numpy's
        per-call overhead would dominate. ``pose`` is finite.

        Parameters
        ----------
        pose : tuple of float
            :math:`(p_x, p_z, \\theta)` [m, m, rad].
        coils : tuple of int
            The coils (0-based).

        Returns
        -------
        list of tuple of float
            :math:`(F_x, F_z, T_y)` per ampere of each coil.

        Raises
        ------
        OutOfDomain
            The pose is outside :attr:`domain`.
        """
        x, z, th = pose
        if not (0.0 < z <= self._zmax and -MAX_THETA <= th <= MAX_THETA and x - x == 0.0):
            self.domain.check_one(x, z, th)
        ct, st = math.cos(th), math.sin(th)
        centres = self._centre_list
        sin, cos, exp = math.sin, math.cos, math.exp
        if type(self)._columns is not MaglevModel._columns:  # a subclass's own formula
            cols = self._columns
            return [cols(x, z, ct, st, centres[k], sin, cos, exp) for k in coils]
        # _columns written out on floats (coil_frame, wave_force, stage_wrench), the same
        # operations in the same order, so bit for bit its values; what does not depend
        # on the coil is computed once per pose (negation and hoisting are exact)
        f, h, lam, k_phase, kx, kz = self._consts
        depth = z + f
        nkx, nlam = -kx, -lam
        arm_z = -f - (z + ct * h)
        arm_x = x + st * h
        out = []
        for k in coils:
            c = centres[k]
            dx = c - x
            u = ct * dx + st * depth
            gap = ct * depth - st * dx - f
            decay = exp(nlam * gap)
            phase = k_phase * u
            ftx = nkx * decay * sin(phase)
            ftz = kz * decay * cos(phase)
            gx = ct * ftx + st * ftz
            gz = ct * ftz - st * ftx
            out.append((gx, gz, arm_z * gx - (c - arm_x) * gz + 0.0))
        return out

    def _columns(
        self, x: Any, z: Any, ct: Any, st: Any, c: Any, sin: Any, cos: Any, exp: Any
    ) -> tuple[Any, Any, Any]:
        """``(Fx, Fz, Ty)`` per ampere of coils at centres ``c``: the model's one formula.

        Elementwise only, so that it runs on numpy arrays (poses (k, 1) against coils
        (k, a)) and on Python floats (one coil) alike; ``ct, st`` are cos θ and sin θ.
        """
        f, h, lam, k_phase, kx, kz = self._consts
        u, gap = coil_frame(x, z, ct, st, c, f)
        ftx, ftz = wave_force(u, gap, kx, kz, lam, k_phase, sin, cos, exp)
        return stage_wrench(ftx, ftz, 0.0, x, z, ct, st, c, f, h)

    def emit_c(self, target: CTarget) -> ModelC:
        """The C of Γ and of the domain test (:class:`allocator.emit.EmittableModel`):
        :func:`plants.maglev.codegen.maglev_c`, the same formulas as :meth:`effectiveness`.

        Parameters
        ----------
        target : CTarget
            The real type of the C.

        Returns
        -------
        ModelC
        """
        from .codegen import maglev_c

        return maglev_c(self, target)

    def closed_form_kernel(
        self, schedule: CoilSchedule, *, build: bool = True
    ) -> ClosedFormKernel | None:
        """The compiled closed form on ``schedule`` for :meth:`allocator.Plan.run`, or None.

        The generated C of :mod:`plants.maglev.codegen` (the same formulas), built into
        the user cache when ``build`` (:func:`plants.maglev.compiled.closed_form_kernel`);
        None without a C compiler, for a foreign schedule, with ``COILBENCH_NO_COMPILE``
        set, or (``build=False``) when it is not built yet.

        The C checks the model's :attr:`domain` itself (:func:`plants.maglev.codegen.domain`)
        and answers ``CB_DOMAIN`` (4) outside it, so that the plan's numpy path raises the
        domain's :class:`~allocator.OutOfDomain` there, as every other path does.

        Parameters
        ----------
        schedule : object
            The plan's schedule (a :class:`~allocator.CommutationScheme` of this model).
        build : bool, optional
            Compile when no cached kernel exists.

        Returns
        -------
        ClosedFormKernel or None
        """
        from .compiled import closed_form_kernel

        return closed_form_kernel(self, schedule, build=build)

    def flux_linkage(self, poses: FloatArray) -> FloatArray:
        r"""Flux linkage per coil [Wb] at poses (k, 3), shape (k, n_coils).

        .. math:: \Lambda_k = -\frac{\tau_n}{\pi} K e^{-\lambda g_k}\cos(\pi u_k/\tau_n)

        Its gradient with respect to (px, pz, θ) is the force and torque (about the
        reference point O) per ampere, and its time derivative the back-EMF
        (reciprocity). Requires :math:`K_x = K_z` (a pure first harmonic).

        Parameters
        ----------
        poses : ndarray, shape (k, 3)
            Poses :math:`(p_x, p_z, \theta)` [m, m, rad].

        Returns
        -------
        ndarray, shape (k, n_coils)
            :math:`\Lambda_k` [Wb] of every coil.

        Raises
        ------
        OutOfDomain
            A pose outside :attr:`domain`.
        """
        self.check_poses(poses)
        p = self.params
        x, z, th = poses[:, 0:1], poses[:, 1:2], poses[:, 2:3]
        u, gap = coil_frame(x, z, np.cos(th), np.sin(th), self.coil_centres[None, :], p.force_depth)
        return -(p.tau_n / np.pi) * p.k_x * np.exp(-p.lam * gap) * np.cos(np.pi * u / p.tau_n)
