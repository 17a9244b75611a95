"""The compile policy of :class:`allocator.Plan`: when it takes the model's compiled kernel.

:meth:`Plan.run <allocator.Plan.run>` of an unbounded closed-form plan may hand all its
samples to the model's compiled closed form (:class:`allocator.emit.ClosedFormKernel`),
and :meth:`Plan.step <allocator.Plan.step>` of such a plan (any number of components) its
``step_into``. The rent-or-buy rule of :data:`_COMPILE_AFTER` decides when a kernel not
built yet is built; every answer of a kernel is checked (shape, code, the judge's wrench
test, finite currents) and anything it did not solve goes to the numpy path.
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from .arrays import FloatArray, IntArray
from .backends._judge import CLOSED_FORM_WRENCH_RTOL
from .commutation import CoilSchedule, EffectivenessModel, ScalarSchedule
from .emit import KernelModel
from .errors import ProblemError
from .path import PathResult
from .problem import AllocationProblem
from .result import AllocationResult

if TYPE_CHECKING:
    from collections.abc import Callable

    from .emit import ClosedFormKernel

_perf = time.perf_counter
_sample = AllocationResult._sample
_INF = float("inf")
_RTOL = CLOSED_FORM_WRENCH_RTOL
_NDARRAY = np.ndarray
_F64 = np.dtype(np.float64)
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


class _KernelPolicy:
    """The compiled-kernel part of :class:`allocator.Plan` (a mixin of it): the
    :attr:`compiled` policy, the kernel's lookup and build, its checked answers, and the
    buffers of the one-sample compiled step."""

    # set by Plan.__init__ (declared here for the type checker)
    model: EffectivenessModel
    schedule: CoilSchedule
    n_coils: int
    n_dof: int
    pose_size: int
    backend: str
    correction: tuple[FloatArray, FloatArray] | None
    _free: bool
    _scalar: bool
    _special: bool
    _prev: FloatArray | None
    _ps: ScalarSchedule
    _compiled: bool | None
    _commanded: Callable[[FloatArray], FloatArray | None]
    _active_one: Callable[[Any], tuple[tuple[int, ...], list[float]]]
    _problem: Callable[..., AllocationProblem]
    _locate: Callable[[FloatArray], tuple[IntArray, FloatArray]]

    @property
    def compiled(self) -> bool | None:
        """Whether :meth:`run` may take the model's compiled kernel.

        ``None`` (default): a kernel already built (in the user cache) is taken from the
        first unbounded closed-form run of 1024 samples or more; one not built yet is
        built once this plan has run 2¹⁷ samples through numpy (about what a compile
        costs), so a plan used briefly never waits for the compiler. ``True``: built at
        the first such run. ``False``: always the numpy path, whose results do not depend
        on a compiler or the cache, to the last bit. The two paths agree to ~1e-15.

        :meth:`step` of an unbounded closed-form plan takes the kernel's one-sample call
        (``step_into``) once the plan holds the kernel: with ``True`` built at the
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

    def _step_compiled(self, k1: Any, wrench: Any, pose: Any, t0: float) -> AllocationResult | None:
        r"""An unbounded closed-form step through the compiled kernel's one-sample call,
        or None to take the numpy path (which then checks, words and judges).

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
        for value, size in ((pose, p), (wrench, self.n_dof)):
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
            errs = err_b.tolist()
            cur = cur_b.copy()
        finally:
            lock.release()
        wl, pt = vals[p:], tuple(vals[:p])
        if len(errs) == 3:  # (written out: the 3-DOF step's common case)
            e0, e1, e2 = errs
            w0, w1, w2 = wl
            if not max(abs(e0), abs(e1), abs(e2)) <= _RTOL * max(abs(w0), abs(w1), abs(w2)):
                return None
        else:
            tol = _RTOL * max(abs(v) for v in wl)
            for e in errs:  # (a NaN fails the test)
                if not abs(e) <= tol:
                    return None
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
        if not self._scalar:  # (no one-pose forms: the vectorised schedule)
            coils, d = self._locate(np.array([pt]))
            return self._problem(np.array(wl), np.array(pt), coils[0], d[0], None)
        c_t, d_l = self._active_one(self._ps.active_at(pt))
        return self._problem(np.array(wl), np.array(pt), np.array(c_t), np.array(d_l), None)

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
        if k1 is not None and self._free and not self._special:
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
