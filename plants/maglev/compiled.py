"""The generated commutation C, compiled by the system compiler and loaded through ctypes.

Any :class:`allocator.emit.CSource` (any model through the contract of
:mod:`allocator.emit`, any ``n_coils``, ``m`` and pose size, read from the source).
:func:`build` writes the source of :func:`allocator.emit.generate` into a user cache
folder keyed by the hash of the source, the flags and the compiler, compiles it there on
first use (never at install) with ``-std=c99 -O3 -Wall -Wextra -Werror -pedantic``, and
loads it. :class:`CompiledCommutation` calls it: :meth:`~CompiledCommutation.run` for a
batch (one C call), :meth:`~CompiledCommutation.step_into` for one sample through
preallocated buffers with no result object. Without a C compiler,
:class:`~allocator.errors.BackendNotFound` says how to install one.

The cache folder is ``$COILBENCH_CACHE``, else ``$XDG_CACHE_HOME/coilbench``, else
``~/.cache/coilbench``.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import weakref
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from allocator.arrays import FloatArray
from allocator.commutation import CoilSchedule, EffectivenessModel
from allocator.emit import RETURN_CODES, CSource, EmittableModel
from allocator.errors import (
    BackendNotFound,
    OutOfDomain,
    OutOfStroke,
    ProblemError,
    SingularProblem,
)

from .codegen import CDomain

__all__ = [
    "FLAGS",
    "CompiledCommutation",
    "build",
    "cache_dir",
    "closed_form_kernel",
    "compiler",
    "library_path",
    "raise_for",
]

#: Compiler flags: the strict set the generated code must pass, warnings as errors.
FLAGS = ("-std=c99", "-O3", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fPIC", "-shared")


def compiler() -> str | None:
    """The system C compiler (``$CC``, ``cc``, ``gcc`` or ``clang``), or None.

    Returns
    -------
    str or None
    """
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def cache_dir() -> Path:
    """The user cache folder of compiled kernels.

    Returns
    -------
    Path
        ``$COILBENCH_CACHE`` or the platform's user cache folder.
    """
    env = os.environ.get("COILBENCH_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "coilbench"


@functools.lru_cache(maxsize=8)
def _version(cc: str) -> str:
    return subprocess.run([cc, "--version"], capture_output=True, text=True).stdout


def _compiler() -> str:
    cc = compiler()
    if cc is None:
        raise BackendNotFound(
            "no C compiler found (cc, gcc or clang): install one, e.g. `apt install gcc`, "
            "or set CC; the generated source can still be written and compiled elsewhere"
        )
    return cc


def library_path(src: CSource) -> Path:
    """Where :func:`build` puts ``src``'s library (it may not exist yet).

    Parameters
    ----------
    src : CSource

    Returns
    -------
    Path
    """
    cc = _compiler()
    key = hashlib.sha256(
        "\0".join((src.header, src.source, " ".join(FLAGS), cc, _version(cc))).encode()
    ).hexdigest()[:24]
    return cache_dir() / f"commutation_{key}.so"


def build(src: CSource) -> Path:
    """Compile ``src`` into the cache (once per hash) and return the shared library.

    Parameters
    ----------
    src : CSource

    Returns
    -------
    Path
        The shared library.

    Raises
    ------
    ProblemError
        The compiler failed (its last output in the message) or none is found.
    """
    cc = _compiler()
    lib = library_path(src)
    folder = lib.parent
    if lib.exists():
        return lib
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        t = Path(tmp)
        stem = src.header_name[:-2]
        (t / src.header_name).write_text(src.header, encoding="utf-8")
        (t / f"{stem}.c").write_text(src.source, encoding="utf-8")
        out = t / "lib.so"
        done = subprocess.run(
            [cc, *FLAGS, "-o", str(out), str(t / f"{stem}.c"), "-lm"],
            capture_output=True,
            text=True,
        )
        if done.returncode != 0:
            raise ProblemError(f"generated C: {cc} failed:\n{done.stderr[-4000:]}")
        os.replace(out, lib)  # atomic: a concurrent build finds a whole library or none
    return lib


def _real(value: object, name: str) -> np.ndarray:
    """``value`` as an array of real numbers, or a ProblemError naming ``name``."""
    a = np.asarray(value) if not isinstance(value, str) else np.array(value)
    if a.dtype.kind not in "iuf":
        raise ProblemError(f"{name}: expected real numbers, got {a.dtype}")
    return a


def _nonfinite(values: np.ndarray, name: str, offset: int = 0) -> str | None:
    """The words of allocator's own check of a non-finite entry, or None."""
    bad = ~np.isfinite(values)
    if not bad.any():
        return None
    j = int(np.argmax(bad))
    v = float(values[j])
    what = "NaN" if math.isnan(v) else f"infinite value {v}"
    return f"{name}: {what} at index ({j + offset},)"


def _domain_words(row: np.ndarray, src: CSource | None) -> str:
    """The message of a finite pose outside ``src``'s domain, in the model's words."""
    d = src.domain if src is not None and isinstance(src.domain, CDomain) else None
    x, z, th = (float(v) for v in row[:3])
    lo, hi = (0.0, math.inf) if d is None else (d.min_clearance, d.max_clearance)
    if not z > lo:
        return (
            f"pz: the mechanical clearance must be finite and > {lo:g} m, got {z} (the "
            f"model's domain is ({lo:g}, {hi:.6g}] m)"
        )
    if not z <= hi:
        return (
            f"pz: the mechanical clearance {z} m is beyond the model's domain ({lo:g}, {hi:.6g}] m"
        )
    if d is not None and not abs(th) <= d.max_theta:
        return f"theta: {th} rad is beyond the small-angle range |θ| <= {d.max_theta} rad"
    if d is not None and not d.px_min <= x <= d.px_max:
        return f"px: {x} m is outside the model's domain [{d.px_min:.6g}, {d.px_max:.6g}] m"
    return "pose: outside the model's domain"


def raise_for(code: int, n_active: int, inputs: object = None, src: CSource | None = None) -> None:
    """Map a nonzero return code to the library's typed error (the Python path's own).

    ``CB_OUTSIDE`` is :class:`~allocator.errors.OutOfStroke`, ``CB_SINGULAR``
    :class:`~allocator.errors.SingularProblem`, ``CB_DOMAIN`` the
    :class:`~allocator.ProblemError` of a non-finite input or the ``OutOfDomain`` of a pose
    outside the model's domain, ``CB_PEAK`` a :class:`~allocator.ProblemError`. With the sample's ``inputs`` = [px, pz, θ, Fx, Fz,
    Ty] (and the source, for its domain) the message names the offending field and value
    as the Python path does: ``pose`` or ``wrench`` for a non-finite entry, ``pz``,
    ``theta`` or ``px`` outside the domain or the stroke.

    Parameters
    ----------
    code : int
        The C return code (nonzero).
    n_active : int
        The scheme's active coils (for the message).
    inputs : array_like, optional
        The sample's ``[pose, wrench]``.
    src : CSource, optional
        The source (its domain).

    Raises
    ------
    OutOfStroke
        ``CB_OUTSIDE``.
    SingularProblem
        ``CB_SINGULAR``.
    OutOfDomain
        ``CB_DOMAIN`` for a pose outside the model's domain.
    ProblemError
        ``CB_DOMAIN`` for a non-finite input, ``CB_PEAK``, or an unknown code.
    """
    if isinstance(code, bool) or not isinstance(code, int | np.integer):
        raise ProblemError(f"code: expected an integer return code, got {code!r}")
    if not code:
        return
    name = RETURN_CODES.get(int(code), f"code {code}")
    p = 3 if src is None else src.pose_size
    size = 6 if src is None else src.pose_size + src.n_dof
    row = None if inputs is None else np.asarray(inputs, dtype=np.float64).reshape(-1)
    if row is not None and row.shape != (size,):
        raise ProblemError(f"inputs: expected the pose and the wrench ({size},), got {row.shape}")
    if code == 1:
        where = "" if row is None else f" {row[0] * 1e3:.6g} mm is"
        raise OutOfStroke(f"px:{where} outside the {n_active}-coil stroke ({name})")
    if code == 3:
        raise SingularProblem(
            f"effectiveness: Γ D Γᵀ is numerically singular ({name}, {n_active} coils)"
        )
    if code == 4 and row is not None:
        msg = _nonfinite(row[:p], "pose") or _nonfinite(row[p:], "wrench")
        if msg is not None:  # what allocator's own input check raises
            raise ProblemError(f"{msg} ({name}, {n_active} coils)")
        if p != 3 or not isinstance(src.domain if src is not None else None, CDomain | None):
            raise OutOfDomain(f"pose: {row[:p].tolist()} is outside the model's domain ({name})")
        raise OutOfDomain(f"{_domain_words(row, src)} ({name}, {n_active} coils)")
    if code == 4:
        raise OutOfDomain(
            f"pose, wrench: outside the model's domain: a non-finite input, or a pose outside "
            f"its clearance, angle or position bounds ({name}, {n_active} coils)"
        )
    raise ProblemError(f"compiled commutation: {name} ({n_active} coils)")


_POOL: ThreadPoolExecutor | None = None


def _pool(threads: int) -> ThreadPoolExecutor:
    """The process's worker threads for batch calls (ctypes releases the GIL in C)."""
    global _POOL
    if _POOL is None or _POOL._max_workers < threads:
        _POOL = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="coilbench-c")
    return _POOL


def _threads(threads: object) -> int:
    if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or threads < 1:
        raise ProblemError(f"threads: expected an integer >= 1, got {threads!r}")
    return int(threads)


def _split(
    fn: Callable[..., int], k: int, threads: int, arrays: list[tuple[np.ndarray, int]]
) -> None:
    """``fn(count, *pointers)`` over ``k`` samples in ``threads`` contiguous chunks, each
    chunk one C call on a worker thread (the GIL is released during the call)."""
    if threads == 1 or k < 2 * threads:
        fn(k, *(a.ctypes.data for a, _ in arrays))
        return
    bounds = np.linspace(0, k, threads + 1).astype(np.int64)

    def chunk(j: int) -> None:
        lo, hi = int(bounds[j]), int(bounds[j + 1])
        fn(hi - lo, *(a.ctypes.data + lo * row * a.itemsize for a, row in arrays))

    list(_pool(threads).map(chunk, range(threads)))


class CompiledCommutation:
    """One scheme's generated closed form, compiled and loaded.

    Parameters
    ----------
    src
        The generated code (:func:`allocator.emit.generate`); its ``n_coils``, ``n_dof``
        (m) and ``pose_size`` (p) size every array here.
    n_active
        The scheme to call.
    """

    def __init__(self, src: CSource, n_active: int) -> None:
        if not isinstance(src, CSource):
            raise ProblemError(f"src: expected a CSource (codegen.generate), got {src!r:.60}")
        if isinstance(n_active, bool) or n_active not in src.functions:
            raise ProblemError(
                f"n_active: the source has {sorted(src.functions)}, not {n_active!r}"
            )
        self.src = src
        self.path = build(src)
        self._lib = ctypes.CDLL(str(self.path))
        self.dtype = np.float64 if src.real == "double" else np.float32
        self.n_active = n_active
        ptr = ctypes.c_void_p
        self._one = self._lib[src.functions[n_active]]
        self._one.argtypes = (ptr, ptr, ptr)
        self._one.restype = ctypes.c_int
        self._batch = self._lib[src.batch_functions[n_active]]
        self._batch.argtypes = (ctypes.c_long, ptr, ptr, ptr, ptr)
        self._batch.restype = ctypes.c_int
        self.n_coils = src.n_coils
        self.n_dof = src.n_dof
        self.pose_size = src.pose_size

    def run(
        self, wrenches: FloatArray, poses: FloatArray, *, check: bool = False, threads: int = 1
    ) -> tuple[FloatArray, np.ndarray]:
        """Commands (k, n_coils) and return codes (k,) of k samples, in one C call per thread.

        Rows whose code is not 0 are NaN; with ``check`` the first such row raises its
        typed error instead (:func:`raise_for`, naming the sample). ``threads`` splits
        the batch into that many contiguous chunks, each one C call on its own thread.

        Parameters
        ----------
        wrenches : ndarray, shape (k, m)
        poses : ndarray, shape (k, p)
        check : bool, optional
            Raise the first failed sample's typed error.
        threads : int, optional
            Threads, each with one contiguous chunk.

        Returns
        -------
        commands : ndarray, shape (k, n_coils)
            [A]; NaN rows where the code is not 0.
        codes : ndarray of int, shape (k,)

        Raises
        ------
        ProblemError
            Arrays of the wrong shapes, or (``check``) the first failed sample's error
            (:func:`raise_for`: also :class:`~allocator.OutOfStroke`,
            :class:`~allocator.OutOfDomain`, :class:`~allocator.SingularProblem`).
        """
        nt = _threads(threads)
        p_, m_ = self.pose_size, self.n_dof
        w = np.ascontiguousarray(_real(wrenches, "wrenches"), dtype=self.dtype)
        p = np.ascontiguousarray(_real(poses, "poses"), dtype=self.dtype)
        k = p.shape[0] if p.ndim else 0
        if p.shape != (k, p_) or w.shape != (k, m_):
            raise ProblemError(
                f"poses, wrenches: expected (k, {p_}) and (k, {m_}), got {p.shape}, {w.shape}"
            )
        cmd = np.empty((k, self.n_coils), dtype=self.dtype)
        status = np.empty(k, dtype=np.intc)
        _split(self._batch, k, nt, [(p, p_), (w, m_), (cmd, self.n_coils), (status, 1)])
        if status.any():
            bad = status != 0
            cmd[bad] = np.nan
            if check:
                j = int(np.argmax(bad))
                try:
                    raise_for(int(status[j]), self.n_active, np.concatenate([p[j], w[j]]), self.src)
                except ProblemError as exc:
                    raise type(exc)(f"sample {j}: {exc}") from None
        return cmd, status

    def commutate(self, wrench: object, pose: object) -> np.ndarray:
        """The commands (n_coils,) of one sample, or the typed error of its code.

        ``pose`` (p,), ``wrench`` (m,); a code other than ``CB_OK`` raises what
        :func:`raise_for` says (the Python path's error for the same input).

        Parameters
        ----------
        wrench : array_like, shape (m,)
        pose : array_like, shape (p,)

        Returns
        -------
        ndarray, shape (n_coils,)
            The commands [A].

        Raises
        ------
        ProblemError
            Malformed input, or the sample's code (:func:`raise_for`).
        """
        w = np.asarray(_real(wrench, "wrench"), dtype=np.float64).reshape(-1)
        p = np.asarray(_real(pose, "pose"), dtype=np.float64).reshape(-1)
        if w.shape != (self.n_dof,) or p.shape != (self.pose_size,):
            raise ProblemError(
                f"pose, wrench: expected ({self.pose_size},) and ({self.n_dof},), got "
                f"{p.shape}, {w.shape}"
            )
        inputs = np.ascontiguousarray(np.concatenate([p, w]), dtype=self.dtype)
        out = np.zeros(self.n_coils, dtype=self.dtype)
        raise_for(self.step_into(inputs, out), self.n_active, inputs, self.src)
        return out

    def step_into(self, inputs: np.ndarray, out: np.ndarray) -> int:
        """One sample: ``inputs`` = [pose (p), wrench (m)], commands into ``out`` (n,).

        Both are preallocated contiguous arrays of this kernel's dtype; returns the C
        return code (``out`` is untouched unless 0). No checks, no result object: the
        low-level call of a real-time loop.

        Parameters
        ----------
        inputs : ndarray, shape (p + m,)
        out : ndarray, shape (n,)

        Returns
        -------
        int
            The C return code.
        """
        addr = inputs.ctypes.data
        return int(self._one(addr, addr + self.pose_size * inputs.itemsize, out.ctypes.data))


class _EngineKernel:
    """The ``<p>_run`` batch of one scheme: what :meth:`allocator.Plan.run` calls."""

    def __init__(
        self, lib: ctypes.CDLL, name: str, n_coils: int, n_dof: int = 3, pose_size: int = 3
    ) -> None:
        ptr = ctypes.c_void_p
        self._fn = lib[name]
        self._fn.argtypes = (ctypes.c_long, ptr, ptr, ptr, ptr, ptr)
        self._fn.restype = ctypes.c_int
        self.n_coils = n_coils
        self.n_dof = n_dof
        self.pose_size = pose_size
        #: Threads per call (contiguous chunks, one C call each, the GIL released).
        self.threads = 1
        # step_into's last buffers, their addresses and its own status word, in one
        # tuple (read once per call: a consistent set even when threads share the kernel)
        self._bound: tuple[object, ...] = (None, None, None, 0, 0, 0, 0, None, 0)

    def __call__(
        self, wrenches: FloatArray, poses: FloatArray
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """Currents (k, n), wrench errors (k, m) and return codes (k,) of k samples.

        A failed sample's rows are not written (their code says why)."""
        w = np.ascontiguousarray(wrenches, dtype=np.float64)
        p = np.ascontiguousarray(poses, dtype=np.float64)
        k = p.shape[0]
        cur = np.empty((k, self.n_coils))
        err = np.empty((k, self.n_dof))
        status = np.empty(k, dtype=np.intc)
        _split(
            self._fn,
            k,
            self.threads,
            [
                (p, self.pose_size),
                (w, self.n_dof),
                (cur, self.n_coils),
                (err, self.n_dof),
                (status, 1),
            ],
        )
        return cur, err, status

    def step_into(self, inputs: FloatArray, currents: FloatArray, error: FloatArray) -> int:
        """One sample: ``inputs`` = [pose (p), wrench (m)], currents (n) and the wrench
        error (m) into the preallocated ``currents`` and ``error``; the return code.

        The ``<p>_run`` of one sample (the same C as :meth:`__call__`). The buffers must be
        contiguous float64 arrays of those sizes (checked when they change, not per call:
        their addresses are kept for the next call with the same buffers); ``currents``
        and ``error`` are written only with code 0.
        """
        b = self._bound
        if b[0] is not inputs or b[1] is not currents or b[2] is not error:
            b = self._bind(inputs, currents, error)
        status: ctypes.c_int = b[7]  # type: ignore[assignment]
        self._fn(1, b[3], b[4], b[5], b[6], b[8])
        return status.value

    def _bind(
        self, inputs: FloatArray, currents: FloatArray, error: FloatArray
    ) -> tuple[object, ...]:
        """Check step_into's buffers and keep their addresses."""
        for name, arr, size in (
            ("inputs", inputs, self.pose_size + self.n_dof),
            ("currents", currents, self.n_coils),
            ("error", error, self.n_dof),
        ):
            if (
                not isinstance(arr, np.ndarray)
                or arr.dtype != np.float64
                or arr.shape != (size,)
                or not arr.flags.c_contiguous
                or not arr.flags.writeable
            ):
                raise ProblemError(
                    f"step_into: {name} must be a writeable contiguous float64 array "
                    f"({size},), got {arr!r:.60}"
                )
        status = ctypes.c_int(0)
        a = inputs.ctypes.data
        b = (
            inputs,
            currents,
            error,
            a,
            a + self.pose_size * inputs.itemsize,
            currents.ctypes.data,
            error.ctypes.data,
            status,
            ctypes.addressof(status),
        )
        self._bound = b
        return b


_KERNELS: dict[str, _EngineKernel | None] = {}
#: The source of each (model, schedule) already generated: a plan's cache lookup costs a
#: generation otherwise (0.14 s for the fitted map's 4.6·10⁴ coefficients, measured here). Weak in the
#: model: a model's parameters are read-only, and a model that is gone is forgotten.
_SOURCES: weakref.WeakKeyDictionary[EmittableModel, dict[CoilSchedule, CSource]] = (
    weakref.WeakKeyDictionary()
)
_build = build  # closed_form_kernel's ``build`` flag shadows the function


def closed_form_kernel(
    model: EffectivenessModel, schedule: CoilSchedule, *, build: bool = True
) -> _EngineKernel | None:
    """The compiled closed form of ``model`` on ``schedule`` for :meth:`allocator.Plan.run`.

    Any :class:`allocator.emit.EmittableModel` on a schedule :func:`allocator.emit.schedule_c`
    emits (a :class:`allocator.CommutationScheme` of its coils, an
    :class:`allocator.emit.EmittableSchedule`, or one the model emits itself). ``None`` when it
    cannot be had: no C compiler, a schedule that cannot be emitted,
    ``COILBENCH_NO_COMPILE`` set (the numpy path then runs), or, with ``build=False``, a
    library not in the cache yet. Built once per parameter set (the source's hash) and
    kept for the process.

    Parameters
    ----------
    model : object
        An :class:`allocator.emit.EmittableModel`.
    schedule : object
    build : bool, optional
        Compile when the library is not in the cache.

    Returns
    -------
    ClosedFormKernel or None
    """
    from allocator.emit import CTarget, generate, schedule_c

    if os.environ.get("COILBENCH_NO_COMPILE") or compiler() is None:
        return None
    if not isinstance(model, EmittableModel):
        return None
    if schedule_c(model, schedule, CTarget("double", "cb_probe")) is None:
        return None
    try:
        per_model = _SOURCES.setdefault(model, {})
    except TypeError:  # a model that cannot be weakly referenced: generate every time
        per_model = {}
    try:
        src = per_model.get(schedule)
    except TypeError:  # an unhashable schedule
        src, per_model = None, {}
    if src is None:
        src = generate(model, [schedule], peak=1e300)  # _run has no peak check
        try:
            per_model[schedule] = src
        except TypeError:
            pass
    if src.digest not in _KERNELS:
        if not build and not library_path(src).exists():
            return None
        try:
            lib = ctypes.CDLL(str(_build(src)))
        except (BackendNotFound, ProblemError, OSError):
            _KERNELS[src.digest] = None
        else:
            name = src.run_functions[schedule.n_active]
            _KERNELS[src.digest] = _EngineKernel(lib, name, src.n_coils, src.n_dof, src.pose_size)
    return _KERNELS[src.digest]
