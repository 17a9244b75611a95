"""The compiled constrained step via ctypes (:mod:`allocator.emit_limits`).

:class:`CompiledConstrained`, for tests and timing. Import it from
:mod:`allocator.emit_limits`.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import numpy as np

from ._constrained_build import build_constrained
from ._constrained_template import generate_constrained
from .arrays import FloatArray, IntArray
from .errors import ProblemError

_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)
_L = ctypes.POINTER(ctypes.c_long)


def _flat(v: object) -> np.ndarray:
    """``v`` as one row (1, size) of float64 (its shape is checked by the caller)."""
    return np.asarray(v, dtype=np.float64).reshape(1, -1)


def _ptr(a: np.ndarray | None, kind: type = _D) -> object:
    return None if a is None else a.ctypes.data_as(kind)


class CompiledConstrained:
    """The compiled constrained step of a plan (:func:`generate_constrained`), via ctypes.

    For tests and timing: one workspace (set up at construction) per object, so one
    object per thread. ``run`` carries the previous currents from sample to sample as
    :meth:`allocator.Plan.step` does (a sample with code 0 or 5 becomes the previous one).

    Parameters
    ----------
    plan : Plan
        A plan :func:`generate_constrained` accepts.
    daqp_dir : Path or str or None, optional
        DAQP's sources (:func:`daqp_sources`; None: the vendored copy).

    Raises
    ------
    ProblemError, UnsupportedLimit
        The plan has an option the C does not carry, the compiler failed, or
        ``cbl_init`` refused a workspace.
    DaqpSourcesMissing, BackendNotFound
        DAQP's sources are missing, or there is no C compiler.
    """

    def __init__(self, plan: object, *, daqp_dir: Path | str | None = None) -> None:
        self.source = generate_constrained(plan)
        self.library = build_constrained(self.source, daqp_dir=daqp_dir)
        lib = ctypes.CDLL(str(self.library))
        lib.cbl_workspace_size.restype = ctypes.c_size_t
        lib.cbl_init.argtypes = [ctypes.c_void_p]
        lib.cbl_free.argtypes = [ctypes.c_void_p]
        lib.cbl_step.argtypes = [ctypes.c_void_p, _D, _D, _D, _D, _D, _D, _L]
        run_args: list[Any] = [ctypes.c_void_p, ctypes.c_long, _D, _D, _D, _D, _D, _D, _I, _L]
        lib.cbl_run.argtypes = run_args
        lib.cbl_run.restype = ctypes.c_long
        lib.cbl_time_run.argtypes = [*run_args, _D, ctypes.c_int]
        lib.cbl_time_run.restype = ctypes.c_long
        self._lib = lib
        self._ws = ctypes.create_string_buffer(int(lib.cbl_workspace_size()))
        if lib.cbl_init(self._ws) != 0:
            raise ProblemError("constrained C: cbl_init failed (DAQP's setup refused a workspace)")
        self.n_coils, self.n_dof, self.pose_size = (
            self.source.n_coils,
            self.source.n_dof,
            self.source.pose_size,
        )

    def __del__(self) -> None:
        lib = getattr(self, "_lib", None)
        if lib is not None:
            lib.cbl_free(self._ws)

    def _rows(self, v: object, k: int, width: int, name: str) -> np.ndarray:
        a = np.ascontiguousarray(np.asarray(v, dtype=np.float64))
        if a.shape != (k, width):
            raise ProblemError(f"{name}: expected shape ({k}, {width}), got {a.shape}")
        return a

    def step(
        self, wrench: object, pose: object, velocity: object = None, previous: object = None
    ) -> tuple[int, FloatArray, FloatArray, int]:
        """One ``cbl_step``: (code, currents (n,), shortfall Γi − w (m,), DAQP iterations).

        Currents and shortfall are NaN unless the code is 0 or 5.

        Parameters
        ----------
        wrench : array_like, shape (m,)
            The demanded wrench [N, N·m].
        pose : array_like, shape (p,)
            The pose (SI: m, rad).
        velocity : array_like, shape (m,), optional
            The twist for the back-EMF :math:`\\Gamma^\\top\\nu` [m/s, rad/s]; None: 0.
        previous : array_like, shape (n,), optional
            The previous currents [A] of the slew window; None: no window this sample.

        Returns
        -------
        code : int
            The return code (:data:`CONSTRAINED_CODES`).
        currents : ndarray, shape (n,)
            The currents [A].
        shortfall : ndarray, shape (m,)
            :math:`\\Gamma i - w` [N, N·m].
        iterations : int
            DAQP's iterations.

        Raises
        ------
        ProblemError
            An argument of the wrong size, named.
        """
        n, m, p = self.n_coils, self.n_dof, self.pose_size
        w = self._rows(_flat(wrench), 1, m, "wrench")[0]
        pv = self._rows(_flat(pose), 1, p, "pose")[0]
        nu = None if velocity is None else self._rows(_flat(velocity), 1, m, "velocity")[0]
        prev = None if previous is None else self._rows(_flat(previous), 1, n, "previous")[0]
        cur, err = np.full(n, np.nan), np.full(m, np.nan)
        it = ctypes.c_long(0)
        code = self._lib.cbl_step(
            self._ws,
            _ptr(pv),
            _ptr(w),
            _ptr(nu),
            _ptr(prev),
            _ptr(cur),
            _ptr(err),
            ctypes.byref(it),
        )
        return int(code), cur, err, int(it.value)

    def run(
        self,
        wrenches: object,
        poses: object,
        velocities: object = None,
        previous: object = None,
        *,
        timed: bool = False,
        cpu: bool = False,
    ) -> tuple[FloatArray, FloatArray, IntArray, IntArray, FloatArray | None]:
        """``cbl_run`` over k samples: currents (k, n), shortfalls (k, m), codes (k,),
        DAQP iterations (k,) and, with ``timed``, each step's time [ns] (else None):
        wall time (``CLOCK_MONOTONIC``), or with ``cpu`` the thread's CPU time
        (``CLOCK_THREAD_CPUTIME_ID``: preemption excluded, each read a system call).

        Parameters
        ----------
        wrenches : array_like, shape (k, m)
            The demanded wrenches [N, N·m].
        poses : array_like, shape (k, p)
            The poses (SI: m, rad).
        velocities : array_like, shape (k, m), optional
            The twists for the back-EMF [m/s, rad/s]; None: 0.
        previous : array_like, shape (n,), optional
            The currents before the first sample [A]; None: no window on it.
        timed : bool, optional
            Time each step (``cbl_time_run``).
        cpu : bool, optional
            With ``timed``: thread CPU time instead of wall time.

        Returns
        -------
        currents : ndarray, shape (k, n)
            The currents [A] (NaN where the code is not 0 or 5).
        shortfalls : ndarray, shape (k, m)
            :math:`\\Gamma i - w` [N, N·m] (NaN where the code is not 0 or 5).
        codes : ndarray of int, shape (k,)
            The return codes (:data:`CONSTRAINED_CODES`).
        iterations : ndarray of int, shape (k,)
            DAQP's iterations per sample.
        times : ndarray, shape (k,), or None
            Each step's time [ns] with ``timed``, else None.

        Raises
        ------
        ProblemError
            An argument of the wrong shape, named.
        """
        w = np.ascontiguousarray(np.asarray(wrenches, dtype=np.float64))
        if w.ndim != 2 or w.shape[1] != self.n_dof:
            raise ProblemError(f"wrenches: expected shape (k, {self.n_dof}), got {w.shape}")
        k = w.shape[0]
        pv = self._rows(poses, k, self.pose_size, "poses")
        nu = None if velocities is None else self._rows(velocities, k, self.n_dof, "velocities")
        prev = None
        if previous is not None:
            prev = self._rows(_flat(previous), 1, self.n_coils, "previous")[0]
        cur = np.full((k, self.n_coils), np.nan)
        err = np.full((k, self.n_dof), np.nan)
        status = np.zeros(k, dtype=np.intc)
        iters = np.zeros(k, dtype=np.int_)
        args = [
            self._ws,
            k,
            _ptr(pv),
            _ptr(w),
            _ptr(nu),
            _ptr(prev),
            _ptr(cur),
            _ptr(err),
            _ptr(status, _I),
            _ptr(iters, _L),
        ]
        ns = None
        if timed:
            ns = np.zeros(k)
            self._lib.cbl_time_run(*args, _ptr(ns), int(cpu))
        else:
            self._lib.cbl_run(*args)
        return cur, err, status.astype(np.int64), iters.astype(np.int64), ns
