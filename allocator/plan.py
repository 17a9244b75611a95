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

import threading
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ._plan_checks import (
    check_active,
    check_active_one,
    check_commands,
    check_contains,
    check_correction,
    check_flag,
    check_gamma,
    check_model,
    check_overflow,
    check_schedule,
    float_list,
    float_pose,
    gamma_columns,
    pose_error,
    samples,
    vector,
)
from .api import Allocator
from .arrays import FloatArray, IntArray
from .backends._judge import CLOSED_FORM_WRENCH_RTOL, wrench_met_many
from .backends._objectives import check_objective, check_support, thermal_resistance
from .backends._objectives import solve_arrays as solve_objective_arrays
from .backends._qp import QpBackend
from .backends.closed_form import currents_and_error, met_unbounded, min_norm, solve_one, verdict
from .commutation import (
    CoilSchedule,
    DescribesMiss,
    EffectivenessModel,
    ScalarModel,
    ScalarSchedule,
    Stroke,
)
from .emit import KernelModel
from .errors import OutOfStroke, ProblemError, UnsupportedLimit, UnsupportedObjective
from .limits import WINDOW_RTOL, Amplifier, check_window, rl_step, slew_bounds, window_of
from .path import PathResult
from .problem import AllocationProblem, Limits, check_priority
from .result import AllocationResult, Status

if TYPE_CHECKING:
    from .emit import ClosedFormKernel

__all__ = ["Plan"]

_perf = time.perf_counter
_build = AllocationResult.build
_sample = AllocationResult._sample
_EMPTY: list[int] = []
_INF = float("inf")
_RTOL = CLOSED_FORM_WRENCH_RTOL
_NDARRAY = np.ndarray
_F64 = np.dtype(np.float64)
#: Samples per block of the vectorised closed form (its working set stays in cache).
_BLOCK = 4096
#: Samples from which an unbounded closed-form :meth:`Plan.run` takes the model's compiled
#: kernel when it offers one (below, the numpy path costs less than the call).
_COMPILED_MIN = 1024
#: Samples a plan runs through the numpy path before it builds a kernel that is not built
#: yet: the rent-or-buy rule. Measured here, a compile takes 0.27-0.37 s and numpy about
#: 2.2 µs a sample (2²⁰ samples in 2.3 s), so 2¹⁷ samples (~0.3 s of numpy) cost about
#: one compile: a plan never spends more than twice the best choice in hindsight, and a
#: plan used briefly (one build of a tolerance sweep, a few thousand samples) never waits
#: for the compiler.
_COMPILE_AFTER = 2**17
#: Checked coil sets a plan remembers for :meth:`Plan.step` (a raised-cosine scheme has
#: at most ``n_coils`` of them; a 2-D schedule more).
_SETS = 4096


class Plan:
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
        # an unbounded closed-form 3-DOF sample: solve_one on floats
        self._free3 = self._scalar and not self._bounded and self._qp is None and m == 3

    # ---- construction checks -------------------------------------------------------------
    def _check_limits(
        self, limits: Limits | None, n: int
    ) -> tuple[FloatArray | None, FloatArray | None, tuple[FloatArray, float] | None]:
        if limits is None:
            return None, None, None
        if not isinstance(limits, Limits):
            raise ProblemError(f"limits: expected allocator.Limits, got {type(limits).__name__}")
        lo, hi = limits.box(n)
        bad = (lo > 0.0) | (hi < 0.0)
        if bad.any():
            k = int(np.argmax(bad))
            raise ProblemError(
                f"limits: coil {k} has bounds [{lo[k]}, {hi[k]}] that exclude 0, but a coil "
                "outside the active set carries 0"
            )
        power = None
        if limits.max_power is not None:
            if self._qp is None or not self._qp.cones:
                raise UnsupportedLimit(
                    f"limits.max_power: backend {self.backend!r} cannot take the ohmic-power "
                    "cone Σ R_k i_k² ≤ P_max; use 'clarabel' or 'cvxpy'"
                )
            r = np.broadcast_to(np.asarray(limits.resistance, dtype=np.float64), (n,))
            power = (np.array(r), float(limits.max_power))
        return lo, hi, power

    def _check_amplifier(self, amp: Amplifier, n: int, dt: float | None) -> None:
        if not isinstance(amp, Amplifier):
            raise ProblemError(f"amplifier: expected allocator.limits.Amplifier, got {amp!r}")
        vals = {}
        for name, arr in (
            ("peak_current", amp.peak_current),
            ("supply_voltage", amp.supply_voltage),
            ("resistance", amp.resistance),
            ("inductance", amp.inductance),
        ):
            if arr.ndim == 1 and arr.shape != (n,):
                raise ProblemError(
                    f"amplifier.{name}: expected a scalar or {n} entries, got shape {arr.shape}"
                )
            vals[name] = np.broadcast_to(arr, (n,)).astype(np.float64)
        self._peak = vals["peak_current"]
        # every peak finite: d·peak is 0 at d = 0 without the inf·0 guard of _box
        self._peak_finite = bool(np.isfinite(self._peak).all())
        if dt is None:
            return
        if isinstance(dt, bool) or not isinstance(dt, int | float | np.floating | np.integer):
            raise ProblemError(f"dt: expected a sample time in s, got {dt!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ProblemError(f"dt: must be finite and > 0, got {dt}")
        self.dt = float(dt)
        self._a, self._g = rl_step(vals["resistance"], vals["inductance"], self.dt)
        self._gv = self._g * vals["supply_voltage"]
        # the window's width 2gV and the round-off it may lose (limits.check_window)
        self._gv2 = 2.0 * self._gv
        self._gv_tol = WINDOW_RTOL * self._gv2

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
    def compiled(self) -> bool | None:
        """Whether :meth:`run` may take the model's compiled kernel.

        ``None`` (default): a kernel already built (in the user cache) is taken from the
        first unbounded closed-form run of 1024 samples or more; one not built yet is
        built once this plan has run 2¹⁷ samples through numpy (about what a compile
        costs), so a plan used briefly never waits for the compiler. ``True``: built at
        the first such run. ``False``: always the numpy path, whose results do not depend
        on a compiler or the cache, to the last bit. The two paths agree to ~1e-15.

        :meth:`step` of an unbounded closed-form 3-DOF plan takes the kernel's one-sample
        call (``step_into``) once the plan holds the kernel: with ``True`` built at the
        first step; with ``None`` the one a :meth:`run` took, else one already in the
        cache, looked up once after 1024 steps (a step never compiles under ``None``).
        """
        return self._compiled

    @compiled.setter
    def compiled(self, value: bool | None) -> None:
        if value is not None and not isinstance(value, bool):
            raise ProblemError(f"compiled: expected True, False or None, got {value!r}")
        self._compiled = value
        self._reset_kernel()

    def _reset_kernel(self) -> None:
        self._kernel: ClosedFormKernel | None = None  # the model's compiled closed form
        self._kernel_final = self._compiled is False
        self._kernel_checked = False  # the cache has been looked at (without building)
        self._cold = 0  # samples run through numpy while no kernel was built
        self._k1: Any = None  # the kernel's one-sample step_into, once the plan holds it
        self._steps = 0  # steps taken while the plan holds no kernel (the cache lookup)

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

    def _active_one(self, answer: Any) -> tuple[tuple[int, ...], list[float]]:
        """``schedule.active_at``'s answer, checked in full; its coil set remembered."""
        try:
            coils, d = answer
        except (TypeError, ValueError):
            raise ProblemError(
                f"schedule.active_at: expected (coils, weights), got {type(answer).__name__}"
            ) from None
        c_ok, d_ok = check_active_one(coils, d, self.n_active, self.n_coils)
        known = self._sets
        if len(known) >= _SETS:
            known.clear()
        known[c_ok] = c_ok
        return c_ok, d_ok

    def _box(
        self, coils: IntArray | slice, d: FloatArray
    ) -> tuple[FloatArray | None, FloatArray | None]:
        """The limits box met with the weighted peak box, of ``coils`` (the one copy)."""
        lo = None if self._lo is None else self._lo[coils]
        hi = None if self._hi is None else self._hi[coils]
        if self._peak is None:
            return lo, hi
        if self._peak_finite:
            cap = d * self._peak[coils]
        else:
            with np.errstate(invalid="ignore"):  # inf·0 at d = 0 is 0, as peak_limits has it
                cap = np.where(d == 0.0, 0.0, d * self._peak[coils])
        if lo is None or hi is None:
            return -cap, cap
        return np.maximum(lo, -cap), np.minimum(hi, cap)

    # ---- one sample ----------------------------------------------------------------------
    def _objective_of(
        self, objective: str | None, temperatures: object
    ) -> tuple[str, FloatArray | None] | None:
        """``None`` for the default least-loss path, else the objective and
        :math:`R_k(T_k)` [Ω] of all coils (``"thermal"``)."""
        obj = self.objective if objective is None else check_objective(objective)
        if obj == "loss" and self.mode != "direction" and temperatures is None:
            return None
        check_support(self.allocator.backend, obj, self.mode)
        if obj != "thermal":
            if temperatures is not None:
                raise ProblemError(
                    f"temperatures: only objective='thermal' uses them (objective={obj!r})"
                )
            return obj, None
        res = None if self.limits is None else self.limits.resistance
        return obj, thermal_resistance(res, temperatures, self.n_coils)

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
        k1 = self._k1  # the compiled one-sample call (an unbounded closed-form 3-DOF plan)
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
        if not self._scalar:
            w = vector(wrench, "wrench", self.n_dof)
            pv = vector(pose, "pose", self.pose_size)
            coils, d = self._locate(pv.reshape(1, -1))
            return self._sample_step(w, pv, nu, coils[0], d[0], None, t0)[0]
        if self._free3 and not self._kernel_final and k1 is None:  # the compile policy
            k1 = self._step_kernel()
            if k1 is not None:
                res = self._step_compiled(k1, wrench, pose, t0)
                if res is not None:
                    return res
        # one-pose forms: Python floats until the currents (see the Notes)
        wl = float_list(wrench, self.n_dof)
        if wl is None:  # not float64 (m,) or m floats, all finite: the full check
            wl = vector(wrench, "wrench", self.n_dof).tolist()
        pt = float_pose(pose, self.pose_size)
        if pt is None:
            pt = tuple(vector(pose, "pose", self.pose_size).tolist())
        inside = self._ps.contains_at(pt)
        if inside is not True and not check_flag(inside, "schedule.contains_at"):
            self._locate(np.array([pt]))  # raises OutOfStroke with the schedule's message
            raise ProblemError(
                f"schedule.contains_at: says pose {list(pt)} is outside, "
                "schedule.contains says inside"
            )
        # the schedule's answer: a coil set seen before is found in a table of checked
        # sets (one lookup; the table's tuple is used, so only checked integers index the
        # currents); the weights take a min, a max and a sum (NaN fails the sum)
        answer = self._ps.active_at(pt)
        c_t = None
        try:
            c_in, d_l = answer
            c_t = self._sets.get(c_in)
            if c_t is not None:
                tot = sum(d_l)
                if (
                    len(d_l) != self.n_active
                    or not (0.0 <= min(d_l) and max(d_l) <= 1.0 and tot == tot)
                    or isinstance(tot, complex)
                ):
                    c_t = None
        except (TypeError, ValueError):  # not two sequences, or not numbers: named below
            c_t = None
        if c_t is None:
            c_t, d_l = self._active_one(answer)
        cols = self._pm.effectiveness_at(pt, c_t)
        if self._free3:
            try:
                i = solve_one(cols, d_l, wl)
            except (TypeError, ValueError):  # not a columns of 3 numbers: named below
                gamma_columns(cols, len(c_t), 3)
                raise
            if i is not None and type(i[0]) is float:  # complex Γ: named below
                cur_l = [0.0] * self.n_coils
                for k, v in zip(c_t, i, strict=True):
                    cur_l[k] = v
                cur = np.array(cur_l)
                self._prev = cur.copy()  # its own array: the result's may be changed
                return _sample(
                    lambda: self._problem(
                        np.array(wl), np.array(pt), np.array(c_t), np.array(d_l), None
                    ),
                    cur,
                    "optimal",
                    self.backend,
                    _perf() - t0,
                    None if self.correction is None else self._commanded(cur),
                )
        gam = gamma_columns(cols, len(c_t), self.n_dof)
        return self._sample_step(
            np.array(wl), np.array(pt), nu, np.array(c_t), np.array(d_l, dtype=np.float64), gam, t0
        )[0]

    def _step_compiled(self, k1: Any, wrench: Any, pose: Any, t0: float) -> AllocationResult | None:
        r"""An unbounded closed-form 3-DOF step through the compiled kernel's one-sample
        call, or None to take the numpy path (which then checks, words and judges).

        The same checks as the numpy path: the wrench and pose as m and p finite floats
        (anything else: None, and the full check runs); the kernel's code 0 (else None:
        outside the stroke or the model's domain, a singular Γ D Γᵀ); the judge's common
        test :math:`\lVert\Gamma i - w\rVert_\infty \le \epsilon \lVert w\rVert_\infty`
        on the kernel's wrench error (NaN fails it; else None); finite currents (else the
        kernel is at fault: :class:`~allocator.ProblemError`).
        """
        p = self.pose_size
        # float64 arrays of the right size, or tuples/lists of floats, copied into the
        # kernel's input buffer; anything else is for the full check. The generated code
        # tests the finiteness (CB_DOMAIN: the numpy path then names the entry).
        value: Any
        for value, size in ((pose, p), (wrench, 3)):
            tp = type(value)
            if tp is _NDARRAY:
                if value.dtype is not _F64 or value.shape != (size,):
                    return None
            elif tp is tuple or tp is list:
                if len(value) != size:
                    return None
                for v in value:
                    if type(v) is not float:
                        return None
            else:
                return None
        # the buffers are the plan's: a step of another thread in them (the C call
        # releases the GIL) sends this one to the numpy path rather than wait or mix
        lock = self._k1_lock
        if not lock.acquire(False):
            return None
        try:
            inputs, cur_b, err_b = self._k1_bufs
            inputs[:p] = pose
            inputs[p:] = wrench
            code = k1(inputs, cur_b, err_b)
            if code != 0:
                return None
            vals = inputs.tolist()
            e0, e1, e2 = err_b.tolist()
            cur = cur_b.copy()
        finally:
            lock.release()
        w0, w1, w2 = vals[p:]
        if not max(abs(e0), abs(e1), abs(e2)) <= _RTOL * max(abs(w0), abs(w1), abs(w2)):
            return None
        wl, pt = vals[p:], tuple(vals[:p])
        if not cur.dot(cur) < _INF and not np.isfinite(cur).all():
            raise ProblemError(
                f"model.closed_form_kernel: step_into gave non-finite currents with code 0 "
                f"at pose {list(pt)}"
            )
        self._prev = cur.copy()  # its own array: the result's may be changed
        return _sample(
            lambda: self._problem_at(wl, pt),
            cur,
            "optimal",
            self.backend,
            _perf() - t0,
            None if self.correction is None else self._commanded(cur),
        )

    def _problem_at(self, wl: list[float], pt: tuple[float, ...]) -> AllocationProblem:
        """The problem of an unbounded one-pose sample (a compiled step's, built lazily)."""
        c_t, d_l = self._active_one(self._ps.active_at(pt))
        return self._problem(np.array(wl), np.array(pt), np.array(c_t), np.array(d_l), None)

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
        if slew:
            assert prev is not None
            d_full = np.zeros(n)
            d_full[coils] = d
            lo_f, hi_f = self._box(slice(None), d_full)
            assert lo_f is not None and hi_f is not None
            emf = 0.0 if g_all is None or nu is None else nu @ g_all
            slo, shi = window_of(self._a, self._g, self._gv, prev, emf)
            if not (np.abs(shi - slo - self._gv2) <= self._gv_tol).all():
                check_window(slo, shi, self._gv, prev, np.broadcast_to(emf, prev.shape))
            lo_f, hi_f, d_full, overrides, forced = slew_bounds(lo_f, hi_f, slo, shi, d_full)
            if forced:
                coils = np.union1d(coils, forced)
                gam = g_all[:, coils] if g_all is not None else self._gamma1(pv, coils)
            d = d_full[coils]
            lo: FloatArray | None = lo_f[coils]
            hi: FloatArray | None = hi_f[coils]
            box: tuple[FloatArray, FloatArray, FloatArray] | None = (lo_f, hi_f, d_full)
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

    def _solve(
        self,
        gam: FloatArray,
        w: FloatArray,
        d: FloatArray,
        lo: FloatArray | None,
        hi: FloatArray | None,
        coils: IntArray,
    ) -> tuple[FloatArray, Status, int | None, str, dict[str, Any]]:
        """The backend's kernel on the active coils' problem (statuses by the judge)."""
        qp = self._qp
        power = None if self._power is None else (self._power[0][coils], self._power[1])
        if qp is None:  # eq. 16; limits checked, not enforced
            i = min_norm(gam[None], d[None], w[None, :, None])[0, :, 0]
            if lo is None and hi is None and power is None and met_unbounded(gam, w, d, i):
                return i, "optimal", None, "", {}
            a = d.shape[0]
            lo_c = self._inf[0][:a] if lo is None else lo
            hi_c = self._inf[1][:a] if hi is None else hi
            status, msg = verdict(gam, w, d, lo_c, hi_c, i, power)
            return i, status, None, msg, {}
        a = d.shape[0]
        lo = self._inf[0][:a] if lo is None else lo
        hi = self._inf[1][:a] if hi is None else hi
        sample = self._sample
        if sample is not None and power is None and self.mode == "priority":
            out = sample(gam, w, d, lo, hi, False)
            if out is not None:
                return out[0], "optimal", out[1], "", {}
        i, status, iters, msg, stages = qp.solve_core(
            gam, w, d, lo, hi, self._s_arg, power, self.mode, self.gamma
        )
        return i, status, iters, msg, ({"stages": stages} if stages != 1 else {})

    def _solve_objective(
        self,
        gam: FloatArray,
        w: FloatArray,
        d: FloatArray,
        lo: FloatArray | None,
        hi: FloatArray | None,
        coils: IntArray,
        spec: tuple[str, FloatArray | None],
    ) -> tuple[FloatArray, Status, int | None, str, dict[str, Any]]:
        """The objectives' engine on the active coils' problem (statuses by the judge)."""
        obj, r_all = spec
        power = None if self._power is None else (self._power[0][coils], self._power[1])
        a = d.shape[0]
        lo = self._inf[0][:a] if lo is None else lo
        hi = self._inf[1][:a] if hi is None else hi
        r_t = None if r_all is None else r_all[coils]
        out = solve_objective_arrays(
            self.allocator.backend,
            gam,
            w,
            d,
            lo,
            hi,
            self._s_arg,
            power,
            self.mode,
            self.gamma,
            obj,
            r_t,
        )
        out[4]["objective"] = obj
        return out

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

    def _compiled_kernel(self, build: bool = True) -> ClosedFormKernel | None:
        """The model's compiled closed form on this schedule (or None), building it if
        ``build``; final once found or once a build was tried.

        A model may offer ``closed_form_kernel(schedule, *, build)``
        (:class:`allocator.emit.KernelModel`): a callable (:class:`allocator.emit.ClosedFormKernel`)
        ``(w (k, m), poses (k, p)) -> (currents (k, n), wrench error (k, m), codes (k,))``
        that evaluates the same eq. 16, code 0 where it did; with ``build=False`` it
        returns None rather than compile one that is not built yet.
        """
        if self._kernel_final:
            return self._kernel
        model = self.model
        offers = isinstance(model, KernelModel)
        kern: object = None
        if isinstance(model, KernelModel):  # its exceptions propagate: no silent fallback
            kern = model.closed_form_kernel(self.schedule, build=build)
            if kern is not None and not callable(kern):
                raise ProblemError(
                    "model.closed_form_kernel: expected a callable (w, poses) -> (currents, "
                    f"wrench error, codes) or None, got {type(kern).__name__}"
                )
        self._kernel = cast("ClosedFormKernel | None", kern)
        self._kernel_final = kern is not None or build or not offers
        k1 = getattr(kern, "step_into", None)
        if k1 is not None and not callable(k1):
            raise ProblemError(
                "model.closed_form_kernel: the kernel's step_into must be a callable "
                f"(inputs, currents, error) -> code, got {type(k1).__name__}"
            )
        if k1 is not None and self._free3 and not self._special:
            n, m, p = self.n_coils, self.n_dof, self.pose_size
            self._k1_bufs = (np.zeros(p + m), np.zeros(n), np.zeros(m))
            self._k1_lock = threading.Lock()
            self._k1 = k1
        return self._kernel

    def _step_kernel(self) -> Any:
        """The kernel's ``step_into`` for :meth:`step` under the :attr:`compiled` policy,
        or None: with ``True`` built at the first step; with ``None`` the kernel the plan
        holds (from a :meth:`run`), else one already in the cache, looked up once after
        :data:`_COMPILED_MIN` steps; a step never compiles under ``None``."""
        if self._kernel_final:
            return self._k1
        if self._compiled is True:
            self._compiled_kernel(build=True)
            return self._k1
        self._steps += 1
        if self._steps >= _COMPILED_MIN and not self._kernel_checked:
            self._kernel_checked = True
            self._compiled_kernel(build=False)
        return self._k1

    def _kernel_for(self, k: int) -> ClosedFormKernel | None:
        """The kernel for a run of ``k`` samples under the :attr:`compiled` policy."""
        if self._kernel_final:
            return self._kernel
        if self._compiled is True or self._cold + k >= _COMPILE_AFTER:
            return self._compiled_kernel(build=True)
        if not self._kernel_checked:
            self._kernel_checked = True
            kern = self._compiled_kernel(build=False)
            if kern is not None:
                return kern
        self._cold += k
        return None

    def _run_compiled(self, w: FloatArray, poses: FloatArray, t0: float) -> PathResult | None:
        """:meth:`run` through the compiled kernel, or None to take the numpy path.

        Any sample the kernel did not solve (a pose outside the stroke or the model's
        domain, a singular Γ D Γᵀ) or whose wrench error misses the judge's common test
        sends the whole call to the numpy path, which words the error or the status.
        """
        kern = self._kernel_for(w.shape[0])
        if kern is None:
            return None
        cur, err, codes = _kernel_answer(kern(w, poses), w.shape[0], self.n_coils, self.n_dof)
        if codes.any():
            return None
        total = float(cur.sum())
        if not total - total == 0.0 and not np.isfinite(cur).all():
            j = int(np.argmax(~np.isfinite(cur).all(axis=1)))
            raise ProblemError(
                f"model.closed_form_kernel: non-finite currents at sample {j} with code 0"
            )
        a = np.abs(err.T)  # rows of the long axis: elementwise maxima, not a short reduce
        b = np.abs(w.T)
        e = np.maximum(np.maximum(a[0], a[1]), a[2]) if a.shape[0] == 3 else a.max(axis=0)
        wmax = np.maximum(np.maximum(b[0], b[1]), b[2]) if b.shape[0] == 3 else b.max(axis=0)
        if not (e <= CLOSED_FORM_WRENCH_RTOL * wmax).all():
            return None
        k = w.shape[0]
        return PathResult.from_arrays(
            cur,
            np.full(k, "optimal"),
            err,
            np.full(k, -1, dtype=np.int64),
            self._commanded(cur),
            [""] * k,
            _perf() - t0,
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


def _kernel_answer(out: Any, k: int, n: int, m: int) -> tuple[FloatArray, FloatArray, Any]:
    """A compiled kernel's ``(currents (k, n), wrench error (k, m), codes (k,))``,
    checked: float64 arrays of those shapes and integer codes (structure only; the
    values are checked by the caller)."""
    member = "model.closed_form_kernel"
    if not isinstance(out, tuple) or len(out) != 3:
        raise ProblemError(
            f"{member}: the kernel returned {type(out).__name__}, expected (currents, "
            "wrench error, codes)"
        )
    cur, err, codes = out
    for name, arr, shape, kinds in (
        ("currents", cur, (k, n), "d"),
        ("wrench error", err, (k, m), "d"),
        ("codes", codes, (k,), "bhilqBHILQ"),
    ):
        if not isinstance(arr, np.ndarray) or arr.shape != shape or arr.dtype.char not in kinds:
            got = (
                f"{arr.dtype} of shape {arr.shape}"
                if isinstance(arr, np.ndarray)
                else type(arr).__name__
            )
            raise ProblemError(f"{member}: {name} must be an array {shape}, got {got}")
    return cur, err, codes
