"""The commutation engine: one :class:`Plan` per actuator model, coil schedule and backend.

At each sample the schedule names the active coils :math:`A(p)` and their weights
:math:`d_A(p)`, the model gives their :math:`\\Gamma_A(p)`, and the plan solves

.. math::

    \\min_{i_A} \\; i_A^\\top D_A^{-1} i_A \\quad\\text{s.t.}\\quad
    \\Gamma_A(p)\\, i_A = w, \\quad i_{lo,A} \\le i_A \\le i_{hi,A}

(every other coil carries 0). The box is the intersection of a ready
:class:`~allocator.Limits` box, the amplifier's peak current scaled by the fading
weight, :math:`|i_k| \\le d_k i_{peak,k}` (so the attainable wrench set shrinks
continuously at a switch), and, from the previous currents, the R-L voltage-slew window
of :func:`allocator.limits.slew_window` with back-EMF :math:`e = \\Gamma^\\top \\nu`.
Where that window forbids a coil outside the active set to reach 0 within the sample,
the coil joins the problem pinned at the window's edge nearest to 0
(:func:`allocator.limits.slew_bounds`; ``extras["forced_coils"]``).

Everything structural is validated once, at construction; a sample checks only its own
values. :meth:`Plan.run` evaluates the schedule and the model for all samples at once
and, without limits, solves eq. 16 vectorised; with limits it runs exactly the steps of
:meth:`Plan.step`, in order, carrying the slew window and the solver's warm start.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import cast

import numpy as np

from ._plan_bounds import _Bounds
from ._plan_checks import (
    check_active,
    check_commands,
    check_contains,
    check_correction,
    check_gamma,
    check_model,
    check_overflow,
    check_schedule,
    gamma_columns,
    pose_error,
    samples,
    vector,
)
from ._plan_kernel import _COMPILED_MIN, _KernelPolicy
from ._plan_solve import _Solve
from ._plan_step import _OnePose
from .api import Allocator
from .arrays import FloatArray, IntArray
from .backends._judge import CLOSED_FORM_WRENCH_RTOL, wrench_met_many
from .backends._qp import QpBackend
from .backends.closed_form import currents_and_error, min_norm
from .commutation import (
    CoilSchedule,
    DescribesMiss,
    EffectivenessModel,
    ScalarModel,
    ScalarSchedule,
    Stroke,
)
from .errors import OutOfStroke, ProblemError, UnsupportedObjective
from .limits import Amplifier
from .path import PathResult
from .problem import AllocationProblem, Limits, check_priority
from .result import AllocationResult

__all__ = ["Plan"]

_perf = time.perf_counter
_build = AllocationResult.build
_EMPTY: list[int] = []
_INF = float("inf")
#: Samples per block of the vectorised closed form (its working set stays in cache).
_BLOCK = 4096


class Plan(_KernelPolicy, _OnePose, _Bounds, _Solve):
    """Commutation of one model with one coil schedule and one backend.

    Parameters
    ----------
    model
        An :class:`~allocator.commutation.EffectivenessModel` (``n_coils``, ``n_dof``,
        ``pose_size``, ``effectiveness(poses, coils)``).
    schedule
        A :class:`~allocator.commutation.CoilSchedule` (``n_active``, ``stroke``,
        ``contains(poses)``, ``active(poses)``) over the model's coils.
    backend
        Registry name (:func:`allocator.available_backends`); the default
        ``"closed-form"`` is eq. 16, which checks limits but never enforces them.
    limits
        A ready :class:`~allocator.Limits` box for all ``n_coils`` (its ohmic-power
        cone, if any, needs a cone backend). It must admit 0 for every coil, since a
        coil outside the active set carries 0.
    amplifier
        An :class:`~allocator.limits.Amplifier` of all coils: the peak box, and with
        ``dt`` the voltage-slew window.
    dt
        Sample time [s] of the slew window; ``None`` = no slew window.
    mode, gamma
        Handling of a demand the limits cannot meet (see :class:`allocator.Allocator`).
    priority_weights
        :math:`s > 0` (m,) of the wrench error :math:`\\lVert S(\\Gamma i - w)\\rVert`;
        ``None`` = ones.
    correction
        ``(gain (n_coils,), offset (n_coils,))`` of the amplifiers: results also carry
        the commands :math:`(i - \\text{offset}) / \\text{gain}` as ``commanded``, while
        ``currents``, the wrench error and every limit stay physical.
    settings
        Solver settings (a mapping) for the backend; an unknown key is a
        :class:`TypeError`.
    objective
        ``"loss"`` (default), ``"peak"``, ``"sparse"`` or ``"thermal"`` (see
        :class:`allocator.Allocator`); :meth:`step` and :meth:`run` may override it per
        call. Any objective but the loss, and ``mode="direction"``, take the objectives'
        engine sample by sample (never the compiled kernel); :meth:`table` refuses them.

    Raises
    ------
    ProblemError
        A model, schedule or option that does not fit (the message names it).
    UnsupportedLimit
        An ohmic-power cone on a backend that cannot take it.
    UnsupportedObjective
        An objective or ``mode="direction"`` the backend cannot solve.
    BackendNotFound
        An unknown backend, or its package is missing.
    """

    def __init__(
        self,
        model: EffectivenessModel,
        schedule: CoilSchedule,
        backend: str = "closed-form",
        *,
        limits: Limits | None = None,
        amplifier: Amplifier | None = None,
        dt: float | None = None,
        mode: str = "priority",
        gamma: float = 1e6,
        priority_weights: object = None,
        correction: object = None,
        settings: Mapping[str, object] | None = None,
        objective: str = "loss",
    ) -> None:
        n, m, p = check_model(model)
        self.model, self.schedule = model, schedule
        self.n_active = check_schedule(schedule, n)
        self.n_coils, self.n_dof, self.pose_size = n, m, p
        if settings is not None and not isinstance(settings, Mapping):
            raise ProblemError(f"settings: expected a mapping, got {type(settings).__name__}")
        self.allocator = Allocator(
            backend, mode=mode, gamma=gamma, objective=objective, **dict(settings or {})
        )
        self.objective = self.allocator.objective
        self.backend = self.allocator.backend_name
        qp = self.allocator.backend
        self._qp: QpBackend | None = qp if isinstance(qp, QpBackend) else None
        self._sample = self.allocator._sample if self._qp is not None else None
        self.mode, self.gamma = self.allocator.mode, self.allocator.gamma
        self._special = self.allocator._special
        self._s = check_priority(priority_weights, m)
        self._s_arg = None if priority_weights is None else self._s
        self.limits, self.amplifier = limits, amplifier
        self._lo, self._hi, self._power = self._check_limits(limits, n)
        self._inf = (np.full(n, -np.inf), np.full(n, np.inf))
        self._peak: FloatArray | None = None
        self.dt: float | None = None
        if amplifier is not None:
            self._check_amplifier(amplifier, n, dt)
        elif dt is not None:
            raise ProblemError("dt: the slew window needs amplifier=Amplifier(...)")
        self._bounded = limits is not None or amplifier is not None
        self._compiled: bool | None = None
        self._reset_kernel()
        self.correction = check_correction(correction, n)
        # |(i - o)/g| <= (max|i| + max|o|)/min g < 1e300 when max|i| < _cmd_safe [A]
        self._cmd_safe = 0.0
        if self.correction is not None:
            gmin = float(self.correction[0].min())
            room = 1e300 * gmin - float(np.abs(self.correction[1]).max())
            self._cmd_safe = max(0.0, min(room, 1e150))  # its square stays finite
        self._all = np.arange(n)
        self._prev: FloatArray | None = None
        self._sets: dict[tuple[int, ...], tuple[int, ...]] = {}
        # one-pose forms of the model and schedule (the same formulas on floats)
        self._scalar = isinstance(model, ScalarModel) and isinstance(schedule, ScalarSchedule)
        self._pm = cast(ScalarModel, model)  # both used only when self._scalar
        self._ps = cast(ScalarSchedule, schedule)
        # an unbounded closed-form sample (the compiled kernel's one-sample call, when the
        # plan holds the kernel); of 3 components: solve_one on floats
        self._free = not self._bounded and self._qp is None
        self._free3 = self._free and self._scalar and m == 3

    # ---- state ---------------------------------------------------------------------------
    @property
    def previous(self) -> FloatArray | None:
        """The currents of the last finite step (all coils), or ``None``: a copy."""
        return None if self._prev is None else self._prev.copy()

    def reset(self, currents: object = None) -> None:
        """Forget the previous currents (``None``: no slew window at the next step), or set
        them (all ``n_coils``, finite).

        Parameters
        ----------
        currents : array_like, optional
            The currents [A] of all ``n_coils`` to take as the previous sample's.

        Raises
        ------
        ProblemError
            ``currents`` of another shape or not finite.
        """
        self._prev = None if currents is None else vector(currents, "currents", self.n_coils)

    @property
    def stroke(self) -> Stroke:
        """The schedule's stroke (see :class:`~allocator.commutation.CoilSchedule`)."""
        return self.schedule.stroke

    # ---- geometry ------------------------------------------------------------------------
    def _locate(self, poses: FloatArray) -> tuple[IntArray, FloatArray]:
        """Checked poses (k, p) -> active coils (k, a) and weights (k, a)."""
        k = poses.shape[0]
        inside = check_contains(self.schedule.contains(poses), k)
        if not inside.all():
            j = int(np.argmax(~inside))
            if isinstance(self.schedule, DescribesMiss):
                msg: object = self.schedule.describe_miss(poses, j)
                if not isinstance(msg, str):
                    raise ProblemError(
                        f"schedule.describe_miss: expected a message (str), got "
                        f"{type(msg).__name__}"
                    )
                raise OutOfStroke(msg)
            raise OutOfStroke(pose_error(poses, j, self.schedule.stroke))
        return check_active(self.schedule.active(poses), k, self.n_active, self.n_coils)

    def _gamma(self, poses: FloatArray, coils: IntArray) -> FloatArray:
        gam = self.model.effectiveness(poses, coils)
        return check_gamma(gam, (poses.shape[0], self.n_dof, coils.shape[1]))

    def _gamma1(self, pv: FloatArray, coils: IntArray) -> FloatArray:
        """Γ (m, a) of one pose (p,) (the model's one-pose form where it has one)."""
        if self._scalar:
            cols = self._pm.effectiveness_at(tuple(pv.tolist()), tuple(coils.tolist()))
            return gamma_columns(cols, coils.shape[0], self.n_dof)
        return self._gamma(pv.reshape(1, -1), coils[None, :])[0]

    # ---- one sample ----------------------------------------------------------------------
    def step(
        self,
        wrench: object,
        pose: object,
        velocity: object = None,
        *,
        objective: str | None = None,
        temperatures: object = None,
    ) -> AllocationResult:
        """Currents of all coils for one sample; keeps them for the next slew window.

        Parameters
        ----------
        wrench
            Demanded wrench (m,).
        pose
            Pose (p,); it must lie in the schedule (:class:`~allocator.OutOfStroke`).
        velocity
            Twist (m,) matching the wrench, for the back-EMF :math:`\\Gamma^\\top \\nu`;
            ``None`` = 0.
        objective
            This sample's objective (``None``: the plan's).
        temperatures
            Coil temperatures [°C] of all ``n_coils`` (or a scalar) for
            ``objective="thermal"``, with :math:`R_{k,20}` from ``limits.resistance``.

        Returns
        -------
        AllocationResult
            Over all ``n_coils`` (coils outside the active set exactly 0, except where
            the slew window forbids it: ``extras["forced_coils"]``); its ``problem``
            (the full problem) is built when first read. A result whose currents are
            not finite does not become the previous currents.

        Raises
        ------
        ProblemError
            A malformed wrench, pose, velocity or temperatures (named), or an objective the
            backend does not offer.
        OutOfStroke
            The pose is outside the schedule.

        Notes
        -----
        Where the model and the schedule offer their one-pose forms
        (``effectiveness_at``, ``contains_at``, ``active_at``: the same formulas on
        Python floats), the sample is evaluated with them, and an unbounded closed-form
        3-DOF sample is solved by :func:`~allocator.backends.closed_form.solve_one`;
        everything else goes through the vectorised code with k = 1.
        """
        t0 = _perf()
        nu = None if velocity is None else vector(velocity, "velocity", self.n_dof)
        k1 = self._k1  # the compiled one-sample call (an unbounded closed-form plan)
        if k1 is not None and objective is None and temperatures is None:
            res = self._step_compiled(k1, wrench, pose, t0)
            if res is not None:
                return res
        if self._special or objective is not None or temperatures is not None:
            spec = self._objective_of(objective, temperatures)
            if spec is not None:
                w = vector(wrench, "wrench", self.n_dof)
                pv = vector(pose, "pose", self.pose_size)
                coils, d = self._locate(pv.reshape(1, -1))
                return self._sample_step(w, pv, nu, coils[0], d[0], None, t0, spec)[0]
        if (  # the compile policy
            self._free
            and not self._kernel_final
            and k1 is None
            and objective is None
            and temperatures is None
        ):
            k1 = self._step_kernel()
            if k1 is not None:
                res = self._step_compiled(k1, wrench, pose, t0)
                if res is not None:
                    return res
        if not self._scalar:
            w = vector(wrench, "wrench", self.n_dof)
            pv = vector(pose, "pose", self.pose_size)
            coils, d = self._locate(pv.reshape(1, -1))
            return self._sample_step(w, pv, nu, coils[0], d[0], None, t0)[0]
        return self._step_floats(wrench, pose, nu, t0)

    def _sample_step(
        self,
        w: FloatArray,
        pv: FloatArray,
        nu: FloatArray | None,
        coils: IntArray,
        d: FloatArray,
        gam: FloatArray | None,
        t0: float,
        spec: tuple[str, FloatArray | None] | None = None,
    ) -> tuple[AllocationResult, FloatArray, IntArray]:
        """One step of a checked sample (``gam``: Γ of ``coils``, or ``None``).

        Returns the result and the Γ and coils of the problem solved."""
        n = self.n_coils
        prev = self._prev
        slew = self.dt is not None and prev is not None
        moving = nu is not None and bool(nu.any())
        g_all = None
        if slew and moving:  # the back-EMF of every coil decides whether it can stay at 0
            g_all = self._gamma1(pv, self._all)
            gam = g_all[:, coils]
        elif gam is None:
            gam = self._gamma1(pv, coils)
        overrides = forced = _EMPTY
        lo: FloatArray | None
        hi: FloatArray | None
        box: tuple[FloatArray, FloatArray, FloatArray] | None
        if slew:
            assert prev is not None
            coils, gam, d, lo, hi, box, overrides, forced = self._slew_box(
                prev, pv, nu, coils, d, gam, g_all
            )
        else:
            lo, hi = self._box(coils, d)
            box = None
        if spec is None:
            i_a, status, iters, msg, extras = self._solve(gam, w, d, lo, hi, coils)
        else:
            i_a, status, iters, msg, extras = self._solve_objective(gam, w, d, lo, hi, coils, spec)
        cur = np.zeros(n)
        cur[coils] = i_a
        if overrides:
            extras["slew_overrides"] = overrides
            note = f"slew window overrides the other bounds of coils {overrides}"
            msg = f"{msg}; {note}" if msg else note
        if forced:
            extras["forced_coils"] = forced
        if cur.dot(cur) < _INF or np.isfinite(cur).all():  # (a dot product: the common case)
            self._prev = cur.copy()  # the result's array may be changed by its user
        res = _build(
            lambda: self._problem(w, pv, coils, d, box),
            cur,
            status,
            self.backend,
            solve_time_s=_perf() - t0,
            iterations=iters,
            message=msg,
            extras=extras,
            commanded=self._commanded(cur),
        )
        return res, gam, coils

    def _commanded(self, cur: FloatArray) -> FloatArray | None:
        """The commands ``(i - offset) / gain``; finite wherever the currents are.

        ``max |i|`` below :attr:`_cmd_safe` proves that no command can overflow (one
        sample: ``‖i‖₂`` by a dot product; many: a min and a max, no BLAS call, whose
        threads cost more than the sum on a busy machine); only other currents (huge,
        or not finite) take the full check."""
        corr = self.correction
        if corr is None:
            return None
        safe = self._cmd_safe
        if cur.ndim == 1:
            fits = cur.dot(cur) < safe * safe
        else:
            fits = -safe < float(cur.min()) and float(cur.max()) < safe
        if fits:
            return (cur - corr[1]) / corr[0]
        with np.errstate(over="ignore", invalid="ignore"):
            cmd = (cur - corr[1]) / corr[0]
        return check_commands(cmd, cur)

    def _problem(
        self,
        w: FloatArray,
        pv: FloatArray,
        coils: IntArray,
        d: FloatArray,
        box: tuple[FloatArray, FloatArray, FloatArray] | None,
    ) -> AllocationProblem:
        """The full problem (all coils) of one step, as solved."""
        n = self.n_coils
        gam = self._gamma1(pv, self._all)
        if box is None:
            d_full = np.zeros(n)
            d_full[coils] = d
            lo, hi = self._box(slice(None), d_full)
        else:
            lo, hi, d_full = box
        lim = self.limits
        if lim is not None and lim.max_power is not None:
            limits: Limits | None = Limits(lo, hi, lim.resistance, lim.max_power)
        elif lim is not None and lim.resistance is not None:
            limits = Limits(lo, hi, lim.resistance)  # R_k,20 of objective="thermal"
        elif lo is not None and hi is not None and (np.isfinite(lo).any() or np.isfinite(hi).any()):
            limits = Limits(lo, hi)
        else:
            limits = None
        return AllocationProblem(gam, w, d_full, limits=limits, priority_weights=self._s)

    # ---- many samples ----------------------------------------------------------------------
    def run(
        self,
        wrenches: object,
        poses: object,
        velocities: object = None,
        *,
        objective: str | None = None,
        temperatures: object = None,
    ) -> PathResult:
        """:meth:`step` over k samples in order, from the current previous currents.

        The poses are checked and located, and the model evaluated, for all samples at
        once. Without limits the closed form is solved vectorised (no loop in Python);
        with limits each sample is exactly :meth:`step` (slew window and warm start
        carried), and the plan's previous currents are those of the last finite sample.

        Parameters
        ----------
        wrenches
            (k, m) demanded wrenches.
        poses
            (k, p) poses, each in the schedule.
        velocities
            (k, m) twists for the back-EMF, or ``None`` (0).
        objective, temperatures
            As in :meth:`step` (the temperatures held for the whole run).

        Returns
        -------
        PathResult
            Currents (k, n_coils), status, wrench error, iterations and commands per sample.
        """
        t0 = _perf()
        w = samples(wrenches, "wrenches", None, self.n_dof)
        k = w.shape[0]
        poses_k = samples(poses, "poses", k, self.pose_size)
        nus = None if velocities is None else samples(velocities, "velocities", k, self.n_dof)
        spec = None
        if self._special or objective is not None or temperatures is not None:
            spec = self._objective_of(objective, temperatures)
        if spec is None and not self._bounded and self._qp is None:
            if k >= _COMPILED_MIN and not (self._kernel_final and self._kernel is None):
                done = self._run_compiled(w, poses_k, t0)
                if done is not None:
                    return done
            coils, d = self._locate(poses_k)
            return self._run_closed_form(w, poses_k, coils, d, t0)
        coils, d = self._locate(poses_k)
        gam = self._gamma(poses_k, coils)
        n = self.n_coils
        cur = np.zeros((k, n))
        err = np.zeros((k, self.n_dof))
        status = np.empty(k, dtype=object)
        iters = np.full(k, -1, dtype=np.int64)
        messages: list[str] = []
        for j in range(k):
            nu = None if nus is None else nus[j]
            res, g_used, c_used = self._sample_step(
                w[j], poses_k[j], nu, coils[j], d[j], gam[j], _perf(), spec
            )
            cur[j] = res.currents
            err[j] = g_used @ res.currents[c_used] - w[j]
            status[j] = res.status
            iters[j] = -1 if res.iterations is None else res.iterations
            messages.append(res.message)
        return PathResult.from_arrays(
            cur, status.astype(str), err, iters, self._commanded(cur), messages, _perf() - t0
        )

    def _run_closed_form(
        self, w: FloatArray, poses: FloatArray, coils: IntArray, d: FloatArray, t0: float
    ) -> PathResult:
        """Eq. 16 for every sample, vectorised, in blocks that stay in cache."""
        k, n = w.shape[0], self.n_coils
        cur = np.zeros((k, n))
        err = np.empty((k, self.n_dof))
        met = np.empty(k, dtype=bool)
        for start in range(0, k, _BLOCK):
            sl = slice(start, start + _BLOCK)
            gam = self._gamma(poses[sl], coils[sl])
            i_a, e = currents_and_error(gam, d[sl], w[sl])
            flat = cur[sl].reshape(-1)  # a view: rows of cur are contiguous
            flat[coils[sl] + n * np.arange(i_a.shape[0])[:, None]] = i_a
            err[sl] = e
            met[sl] = wrench_met_many(gam, w[sl], i_a, e, CLOSED_FORM_WRENCH_RTOL)
        if met.all():
            status = np.full(k, "optimal")
            msgs: list[str] = [""] * k
        else:
            check_overflow(cur, err, w)  # a demand beyond float64 is not a status
            status = np.where(met, "optimal", "solver_failed")
            bad = "eq. 16 misses the demand: Γ D Γᵀ ill-conditioned"
            msgs = ["" if ok else bad for ok in met.tolist()]
        iters = np.full(k, -1, dtype=np.int64)
        return PathResult.from_arrays(
            cur, status, err, iters, self._commanded(cur), msgs, _perf() - t0
        )

    # ---- tables -----------------------------------------------------------------------------
    def table(self, poses: object) -> FloatArray:
        """The closed form's commutation matrix :math:`T(p)` (k, n_coils, m): :math:`i = T(p)\\,w`.

        .. math:: T_A(p) = D_A \\Gamma_A^\\top (\\Gamma_A D_A \\Gamma_A^\\top)^{-1}

        on the active coils, 0 on the others (no limits, no correction: the commands
        of a corrected plan are :math:`(T w - \\text{offset}) / \\text{gain}`).

        Parameters
        ----------
        poses : array_like, shape (k, p)
            Poses in the schedule.

        Returns
        -------
        ndarray, shape (k, n_coils, m)
            :math:`T(p)` per pose.

        Raises
        ------
        UnsupportedObjective
            A plan with limits or another objective than the loss (its currents are not
            linear in the wrench).
        """
        if self.allocator._special:
            raise UnsupportedObjective(
                f"Plan.table: the commutation matrix is eq. 16's least loss; objective="
                f"{self.objective!r}, mode={self.mode!r} has none"
            )
        poses_k = samples(poses, "poses", None, self.pose_size)
        k, m = poses_k.shape[0], self.n_dof
        coils, d = self._locate(poses_k)
        gam = self._gamma(poses_k, coils)
        t_a = min_norm(gam, d, np.broadcast_to(np.eye(m), (k, m, m)))
        out = np.zeros((k, self.n_coils, m))
        np.put_along_axis(out, coils[:, :, None], t_a, axis=1)
        return out
