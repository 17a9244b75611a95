"""Entry points: :func:`allocate` and the persistent :class:`Allocator`."""

from __future__ import annotations

import time

import numpy as np

from .arrays import FloatArray
from .backends import Backend, SampleBackend, make_backend
from .backends._objectives import check_objective, check_support, solve_problem
from .backends._qp import QpBackend, check_sample_values
from .errors import ProblemError
from .problem import AllocationProblem, Limits, priority_fault
from .result import AllocationResult, problem_of

__all__ = ["MODES", "Allocator", "allocate"]

MODES = ("priority", "wls", "direction")


def _check_mode(mode: str, gamma: float) -> None:
    if not isinstance(mode, str) or mode not in MODES:
        raise ProblemError(f"mode: expected one of {MODES}, got {mode!r}")
    if isinstance(gamma, bool) or not isinstance(gamma, int | float | np.floating | np.integer):
        raise ProblemError(f"gamma: expected a finite float > 0, got {gamma!r}")
    if not (gamma > 0 and gamma < float("inf")):
        raise ProblemError(f"gamma: must be finite and > 0, got {gamma!r}")


_F64 = np.dtype(np.float64)
_perf = time.perf_counter
_NDARRAY = np.ndarray
_build = AllocationResult.build


def _good_priority(s: FloatArray, w: FloatArray) -> bool:
    """``s`` fits w, every entry is finite and > 0 and their ratio is representable
    (:func:`~allocator.problem.priority_fault`; checked on every call: no cache that a
    changed array could defeat)."""
    return s.ndim == 1 and priority_fault(s, w.shape[0] if w.ndim == 1 else -1) is None


def _as_f64(value: object, field: str) -> FloatArray:
    """``value`` as a float64 array (no copy when it is one); complex or text refused."""
    if type(value) is _NDARRAY and value.dtype is _F64:
        return value
    if np.iscomplexobj(value):  # type: ignore[arg-type]
        raise ProblemError(f"{field}: complex values are not accepted, got {value!r}")
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ProblemError(f"{field}: cannot convert {value!r} to a float array") from exc


class Allocator:
    """A persistent allocator: solvers set up once, then reused.

    The QP backends keep one solver object per problem structure (form, number of
    active coils, ...), update its values on every call and warm-start it from the
    previous solution where the solver can. Use one ``Allocator`` per trajectory.

    Parameters
    ----------
    backend
        Registry name (see :func:`allocator.available_backends`).
    mode
        What to do with a demand the limits cannot meet. ``"priority"`` (exact, the
        default): solve the equality QP and, only when it is infeasible, minimise
        :math:`\\lVert S(\\Gamma i - w)\\rVert` within the limits and then the loss among
        those minimisers. ``"wls"``: always solve the single weighted least-squares
        problem :math:`\\min\\, \\gamma \\lVert S(\\Gamma i - w)\\rVert^2 + i^\\top D^{-1} i`
        within the limits (QCAT's ``wls``; its wrench error is of order
        :math:`1/\\gamma` even where the demand could be met). ``"direction"``
        (QCAT's ``dir_alloc``): the largest :math:`\\lambda \\in [0, 1]` with
        :math:`\\Gamma i = \\lambda w` within the limits (an LP), then the objective's
        optimum at :math:`\\lambda w`; ``extras["direction_scale"]`` is :math:`\\lambda`,
        and :math:`\\lambda < 1` is ``"wrench_limited"`` (Clarabel and cvxpy).
    gamma
        WLS weight :math:`\\gamma` (``mode="wls"``).
    objective
        ``"loss"`` (the default: :math:`\\sum_k i_k^2/d_k`, eq. 16 and the QP engine),
        ``"peak"`` (:math:`\\min \\max_k |i_k|`, then the least loss), ``"sparse"``
        (:math:`\\min \\sum_k |i_k|/d_k`, then the least loss) or ``"thermal"``
        (:math:`\\sum_k R_k(T_k)\\, i_k^2/d_k`, with :math:`R_{k,20}` from
        ``limits.resistance`` and the temperatures given to :meth:`solve`). See
        ``docs/constrained.md``, "Objectives".
    **settings
        Passed unchanged to the solver (over each backend's accurate defaults).
    """

    def __init__(
        self,
        backend: str = "closed-form",
        *,
        mode: str = "priority",
        gamma: float = 1e6,
        objective: str = "loss",
        **settings: object,
    ) -> None:
        _check_mode(mode, gamma)
        self.objective = check_objective(objective)
        self.mode = mode
        self.gamma = float(gamma)
        self.backend_name = backend
        self._backend: Backend = make_backend(backend, **settings)
        self._qp: QpBackend | None = self._backend if isinstance(self._backend, QpBackend) else None
        # the backend's per-sample entry, where it has one (see QpBackend.solve_sample)
        sample = self._backend.solve_sample if isinstance(self._backend, SampleBackend) else None
        if self._qp is not None and type(self._qp).solve_sample is QpBackend.solve_sample:
            sample = None  # the base class's: always "take the generic driver"
        self._sample = sample
        self._name = self._backend.name
        check_support(self._backend, objective, mode)
        #: not the default least loss in priority or WLS mode: the objectives' engine
        self._special = objective != "loss" or mode == "direction"
        self._unbounded: dict[int, tuple[FloatArray, FloatArray]] = {}
        self._ones: dict[int, FloatArray] = {}

    @property
    def backend(self) -> Backend:
        """The backend object (holds the persistent solver state)."""
        return self._backend

    def solve(
        self,
        problem: AllocationProblem,
        *,
        objective: str | None = None,
        temperatures: object = None,
    ) -> AllocationResult:
        """Solve one validated problem, reusing earlier set-ups.

        Parameters
        ----------
        problem
            The validated problem.
        objective
            This call's objective (``None``: the allocator's, see :class:`Allocator`).
        temperatures
            Coil temperatures :math:`T_k` [°C] (a scalar or one per coil) of
            ``objective="thermal"``: :math:`R_k = R_{k,20}(1 + \\alpha (T_k - 20))` with
            :math:`\\alpha` = 0.00393 /K (copper); ``None`` = 20 °C. Another objective
            refuses them (:class:`~allocator.ProblemError`).

        Returns
        -------
        AllocationResult
            The currents and the judge's status (never quietly clipped).

        Raises
        ------
        UnsupportedObjective
            The backend cannot solve the objective in this mode.
        ProblemError
            ``problem`` is not an :class:`~allocator.AllocationProblem`, or ``temperatures``
            with another objective than ``"thermal"``.
        """
        if type(problem) is not AllocationProblem and not isinstance(problem, AllocationProblem):
            raise ProblemError(f"problem: expected AllocationProblem, got {type(problem).__name__}")
        if self._special or objective is not None or temperatures is not None:
            obj = self.objective if objective is None else check_objective(objective)
            # (the least loss in priority or WLS mode without temperatures: the path below)
            if obj != "loss" or self.mode == "direction" or temperatures is not None:
                return solve_problem(
                    self._backend, problem, obj, temperatures, self.mode, self.gamma
                )
        sample = self._sample
        if sample is not None and self._qp is not None and self.mode == "priority":
            # (the closed form's own solve is as cheap, and one path keeps eq. 16's
            # round-off the same for every problem)
            lim = problem.limits
            if lim is None or lim.max_power is None:
                # the validated problem's values need no second look (check=False);
                # the sample path answers only a demand met within every bound
                t0 = _perf()
                lo = problem.lower if lim is not None else None
                hi = problem.upper if lim is not None else None
                out = sample(problem.effectiveness, problem.wrench, problem.weights, lo, hi, False)
                if out is not None:
                    return _build(
                        problem,
                        out[0],
                        "optimal",
                        self._name,
                        solve_time_s=_perf() - t0,
                        iterations=out[1],
                    )
        return self._backend.solve(problem, mode=self.mode, gamma=self.gamma)

    def _solve_special(
        self,
        effectiveness: FloatArray,
        wrench: FloatArray,
        weights: FloatArray,
        lower: FloatArray | None,
        upper: FloatArray | None,
        priority_weights: FloatArray | None,
    ) -> AllocationResult:
        """:meth:`solve_arrays` of an objective other than the loss or of
        ``mode="direction"``: the full problem validated, then :meth:`solve`."""
        # the objectives' engine validates the whole problem (no per-sample shortcut)
        given = not (lower is None and upper is None)
        return self.solve(
            AllocationProblem(
                effectiveness,
                wrench,
                weights,
                Limits(lower, upper) if given else None,
                priority_weights,
            )
        )

    def _bounds(
        self, lower: FloatArray | None, upper: FloatArray | None, n: int
    ) -> tuple[FloatArray, FloatArray]:
        """The bounds of :meth:`solve_arrays` as float64 arrays (cached ±inf where None)."""
        if lower is None or upper is None:
            inf = self._unbounded.get(n)
            if inf is None:
                inf = (np.full(n, -np.inf), np.full(n, np.inf))
                self._unbounded[n] = inf
            lo = inf[0] if lower is None else _as_f64(lower, "lower")
            hi = inf[1] if upper is None else _as_f64(upper, "upper")
        else:
            lo = _as_f64(lower, "lower")
            hi = _as_f64(upper, "upper")
        return lo, hi

    def _priority(self, priority_weights: FloatArray | None, m: int) -> FloatArray | None:
        """The checked priority weights of :meth:`solve_arrays` (None for S = I)."""
        if priority_weights is None:
            s = self._ones.get(m)
            if s is None:
                s = np.ones(m)
                self._ones[m] = s
            s_arg = None
        else:
            s = _as_f64(priority_weights, "priority_weights")
            fault = priority_fault(s, m) if s.ndim == 1 else f"got shape {s.shape}"
            if fault is not None:
                raise ProblemError(f"priority_weights: {fault}")
            s_arg = s
        return s_arg

    def solve_arrays(
        self,
        effectiveness: FloatArray,
        wrench: FloatArray,
        weights: FloatArray,
        lower: FloatArray | None = None,
        upper: FloatArray | None = None,
        priority_weights: FloatArray | None = None,
        *,
        check: bool = True,
    ) -> AllocationResult:
        """Per-sample fast path: plain arrays, cheap checks only.

        .. math::

            \\min_i \\; i^\\top D^{-1} i \\quad\\text{s.t.}\\quad \\Gamma i = w,\\;
            i_{lo} \\le i \\le i_{hi}

        Unlike :class:`~allocator.AllocationProblem` this neither copies nor fully
        validates: it checks the shapes, that Γ, w and d are finite (one sum each),
        that :math:`0 \\le d \\le 1` with some :math:`d_k > 0`, that
        :math:`i_{lo} \\le i_{hi}` (which also rejects NaN), and that coils with
        :math:`d_k = 0` admit 0. The arrays are referenced by the result's problem,
        so do not modify them while its residual properties are still needed. For the
        QP backends the result's ``problem.limits`` is ``None`` (its ``lower`` and
        ``upper`` hold the bounds). No ohmic-power limit here (use :meth:`solve`).

        With ``mode="priority"``, a backend with a per-sample entry
        solves the common sample with the value checks fused into the arrays it builds
        anyway, and the result's ``problem`` is built only when first read: DAQP
        (:meth:`~allocator.backends._qp.QpBackend.solve_sample`; both bounds given,
        every :math:`d_k > 0`, demand met) and the closed form (3 wrench components, the
        bounds, if any, respected). Everything else takes the generic driver.

        Parameters
        ----------
        effectiveness, wrench, weights
            :math:`\\Gamma` (m, n), :math:`w` (m,), :math:`d` (n,), float64 arrays.
        lower, upper
            Current bounds (n,) [A], ``-inf``/``+inf`` where unbounded; ``None`` = none.
        priority_weights
            :math:`s > 0` (m,), or ``None`` for :math:`S = I`.
        check
            ``False`` skips the value checks (not the shape checks), for callers
            that validated a whole trajectory's arrays at once: garbage in, garbage
            out. The judge still checks the currents that come out (a non-finite
            answer is ``"solver_failed"``), but a NaN in Γ or w is not reported as
            such.

        An allocator with another objective than the loss, or ``mode="direction"``,
        builds and validates the full :class:`~allocator.AllocationProblem` here and takes
        :meth:`solve` (no per-sample shortcut; ``"thermal"`` needs
        ``limits.resistance``, so use :meth:`solve` for it).

        Returns
        -------
        AllocationResult
            The currents and the judge's status.

        Raises
        ------
        ProblemError
            A check above fails (the message names the field).
        """
        if self._special:
            return self._solve_special(
                effectiveness, wrench, weights, lower, upper, priority_weights
            )
        t0 = _perf()
        gam = _as_f64(effectiveness, "effectiveness")
        w = _as_f64(wrench, "wrench")
        d = _as_f64(weights, "weights")
        sample = self._sample
        if sample is not None and self.mode == "priority":
            # S only weighs the wrench error of an unreachable demand: the sample path,
            # which returns only demands met, checks it and otherwise ignores it
            sw = None if priority_weights is None else _as_f64(priority_weights, "priority_weights")
            if sw is None or _good_priority(sw, w):
                lo = None if lower is None else _as_f64(lower, "lower")
                hi = None if upper is None else _as_f64(upper, "upper")
                out = sample(gam, w, d, lo, hi, check)
                if out is not None:
                    return _build(
                        lambda: problem_of(gam, w, d, lo, hi, sw),
                        out[0],
                        "optimal",
                        self._name,
                        solve_time_s=_perf() - t0,
                        iterations=out[1],
                    )
        shape = gam.shape
        if len(shape) != 2 or w.shape != shape[:1] or d.shape != shape[1:]:
            raise ProblemError(
                f"effectiveness/wrench/weights: shapes {gam.shape}, {w.shape}, {d.shape} "
                "do not fit (m, n), (m,), (n,)"
            )
        lo, hi = self._bounds(lower, upper, shape[1])
        if lo.shape != d.shape or hi.shape != d.shape:
            raise ProblemError(f"lower/upper: expected shape {d.shape}, got {lo.shape}, {hi.shape}")
        s_arg = self._priority(priority_weights, shape[0])
        qp = self._qp
        if qp is None:
            if check:
                check_sample_values(gam, w, d, lo, hi)
            given = not (lower is None and upper is None)
            return self._backend.solve(
                problem_of(gam, w, d, lo if given else None, hi if given else None, s_arg),
                mode=self.mode,
                gamma=self.gamma,
            )
        i, status, iters, msg, stages = qp.solve_core(
            gam, w, d, lo, hi, s_arg, None, self.mode, self.gamma, check=check
        )
        given = not (lower is None and upper is None)
        res = _build(
            lambda: problem_of(gam, w, d, lo if given else None, hi if given else None, s_arg),
            i,
            status,
            qp.name,
            solve_time_s=_perf() - t0,
            iterations=iters,
            message=msg,
        )
        if stages != 1:
            res.extras["stages"] = stages
        return res


def allocate(
    problem: AllocationProblem,
    backend: str = "closed-form",
    mode: str = "priority",
    gamma: float = 1e6,
    *,
    objective: str = "loss",
    temperatures: object = None,
    **settings: object,
) -> AllocationResult:
    """Solve one allocation problem.

    .. math::

        \\min_i \\; i^\\top D^{-1} i \\quad \\text{s.t.} \\quad \\Gamma i = w,
        \\; i_{lo} \\le i \\le i_{hi}, \\; \\textstyle\\sum_k R_k i_k^2 \\le P_{max}

    Parameters
    ----------
    problem
        The validated problem.
    backend
        Registry name; the default ``"closed-form"`` is eq. 16 (limits checked, not
        enforced).
    mode, gamma
        How a demand the limits cannot meet is handled (see :class:`Allocator`).
    objective, temperatures
        The objective (``"loss"``, ``"peak"``, ``"sparse"``, ``"thermal"``) and the coil
        temperatures [°C] of ``"thermal"`` (see :class:`Allocator` and
        :meth:`Allocator.solve`).
    **settings
        Solver settings, passed through unchanged.

    Returns
    -------
    AllocationResult
        ``status`` is ``"optimal"``, ``"wrench_limited"``, ``"limits_violated"``
        (closed form only) or ``"solver_failed"``.

    Raises
    ------
    UnsupportedObjective
        The backend cannot solve ``objective`` (or ``mode="direction"``).
    """
    alloc = Allocator(backend, mode=mode, gamma=gamma, objective=objective, **settings)
    return alloc.solve(problem, temperatures=temperatures)
