"""Compiling the constrained C (:mod:`allocator.emit_limits`): the shared library and the
allocation counter.

:func:`write_sources`, :func:`build_constrained` (the generated file, coilbench's ctypes
helpers and DAQP's sources into one cached shared library) and :func:`count_allocations`
(a program linked with ``--wrap`` that counts the allocator calls of ``cbl_init`` and
``cbl_run``). Import them from :mod:`allocator.emit_limits`.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ._constrained_template import (
    _DAQP_FILES,
    DAQP_FLAGS,
    FLAGS,
    ConstrainedSource,
    daqp_sources,
)
from .arrays import FloatArray
from .errors import BackendNotFound, ProblemError

# ---- the compiled wrapper (tests and timing) ---------------------------------------------
_HELPER = r"""/* coilbench's ctypes helpers of the constrained C (not part of the export). */
#define _POSIX_C_SOURCE 199309L
#include <stddef.h>
#include <time.h>
#include "constrained.h"

size_t cbl_workspace_size(void) { return sizeof(cbl_workspace); }

/* cbl_run with each cbl_step timed in ns: CLOCK_MONOTONIC (wall), or with cpu != 0
   CLOCK_THREAD_CPUTIME_ID (the thread's CPU time: preemption excluded) */
long cbl_time_run(cbl_workspace *ws, long count, const double *poses, const double *w,
                  const double *nu, const double *prev0, double *cur, double *err,
                  int *status, long *iterations, double *ns, int cpu)
{
    long s, failed = 0;
    const double *prev = prev0;
    struct timespec t0, t1;
    const clockid_t clk = cpu ? CLOCK_THREAD_CPUTIME_ID : CLOCK_MONOTONIC;
    for (s = 0; s < count; ++s) {
        clock_gettime(clk, &t0);
        status[s] = cbl_step(ws, poses + CBL_P * s, w + CBL_M * s,
                             nu == NULL ? NULL : nu + CBL_M * s, prev, cur + CBL_N * s,
                             err + CBL_M * s, iterations + s);
        clock_gettime(clk, &t1);
        ns[s] = (double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec);
        if (status[s] == CB_OK || status[s] == CB_WRENCH_LIMITED)
            prev = cur + CBL_N * s;
        else
            ++failed;
    }
    return failed;
}
"""


def _compiler() -> str:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    raise BackendNotFound(
        "no C compiler found (cc, gcc or clang): install one, e.g. `apt install gcc`, "
        "or set $CC; the constrained C is still written by generate_constrained"
    )


def _cache() -> Path:
    env = os.environ.get("COILBENCH_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "coilbench"


def write_sources(src: ConstrainedSource, folder: Path) -> list[Path]:
    """Write the header and source into ``folder``; returns their paths.

    Parameters
    ----------
    src : ConstrainedSource
        What :func:`generate_constrained` made.
    folder : Path
        Where to write them (created with its parents if missing; files of the same
        names are overwritten).

    Returns
    -------
    list of Path
        The header's path and the source's, in that order.
    """
    folder.mkdir(parents=True, exist_ok=True)
    h, c = folder / src.header_name, folder / src.source_name
    h.write_text(src.header, encoding="utf-8")
    c.write_text(src.source, encoding="utf-8")
    return [h, c]


def build_constrained(src: ConstrainedSource, *, daqp_dir: Path | str | None = None) -> Path:
    """Compile ``src`` with DAQP's sources into a shared library in the user cache.

    The generated file is compiled with :data:`FLAGS` (warnings are errors), DAQP's
    files with :data:`DAQP_FLAGS`, each with only its folder and DAQP's ``include/`` on
    the include path. Once per hash of the sources, flags and compiler.

    Parameters
    ----------
    src : ConstrainedSource
        What :func:`generate_constrained` made.
    daqp_dir : Path or str or None, optional
        DAQP's sources (:func:`daqp_sources`; None: the vendored copy).

    Returns
    -------
    Path
        The shared library, ``constrained_<hash>.so`` in the user cache
        (``$COILBENCH_CACHE``, else ``$XDG_CACHE_HOME/coilbench`` or
        ``~/.cache/coilbench``).

    Raises
    ------
    DaqpSourcesMissing
        DAQP's sources are missing (before the compiler is looked for).
    BackendNotFound
        No C compiler.
    ProblemError
        The compiler failed (its messages attached).
    """
    root = daqp_sources(daqp_dir)
    cc = _compiler()
    files = [(root / "src" / f).read_bytes() for f in _DAQP_FILES]
    key = hashlib.sha256(
        b"\0".join(
            [
                src.header.encode(),
                src.source.encode(),
                _HELPER.encode(),
                *files,
                " ".join(FLAGS + DAQP_FLAGS).encode(),
                cc.encode(),
            ]
        )
    ).hexdigest()[:20]
    lib = _cache() / f"constrained_{key}.so"
    if lib.exists():
        return lib
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        t = Path(tmp)
        objs = _objects(src, t, root, cc, [_HELPER])
        out = t / "lib.so"
        done = subprocess.run(
            [cc, "-shared", "-o", str(out), *objs, "-lm"], capture_output=True, text=True
        )
        if done.returncode != 0:
            raise ProblemError(f"constrained C: linking failed:\n{done.stderr[-4000:]}")
        os.replace(out, lib)
    return lib


def _daqp_objects(root: Path, cc: str) -> list[str]:
    """DAQP's object files (:data:`DAQP_FLAGS`), compiled once into the user cache."""
    texts = [(root / "src" / f).read_bytes() for f in _DAQP_FILES]
    texts += [p.read_bytes() for p in sorted((root / "include").glob("*.h"))]
    key = hashlib.sha256(
        b"\0".join([*texts, " ".join(DAQP_FLAGS).encode(), cc.encode()])
    ).hexdigest()[:20]
    folder = _cache() / f"daqp_{key}"
    objs = [folder / (Path(f).stem + ".o") for f in _DAQP_FILES]
    if all(o.exists() for o in objs):
        return [str(o) for o in objs]
    folder.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder.parent) as tmp:
        t = Path(tmp)
        for f in _DAQP_FILES:
            _compile(
                cc, root / "src" / f, t / (Path(f).stem + ".o"), DAQP_FLAGS, [root / "include"]
            )
        if not folder.exists():
            try:
                os.replace(t, folder)  # atomic: a concurrent build finds all objects or none
            except OSError:
                pass  # another process put its copy first
            else:
                t.mkdir()  # (the context manager removes its folder)
    return [str(o) for o in objs]


def _compile(cc: str, path: Path, obj: Path, flags: tuple[str, ...], inc: list[Path]) -> None:
    done = subprocess.run(
        [cc, *flags, *(f"-I{i}" for i in inc), "-c", str(path), "-o", str(obj)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        raise ProblemError(f"constrained C: {cc} failed on {path.name}:\n{done.stderr[-4000:]}")


def _objects(src: ConstrainedSource, t: Path, root: Path, cc: str, extra: list[str]) -> list[str]:
    """Compile the generated file and the ``extra`` C texts in ``t``; with DAQP's objects."""
    write_sources(src, t)
    paths = [t / src.source_name]
    for j, text in enumerate(extra):
        (t / f"extra{j}.c").write_text(text, encoding="utf-8")
        paths.append(t / f"extra{j}.c")
    objs = []
    for path in paths:
        obj = t / (path.stem + ".o")
        _compile(cc, path, obj, FLAGS, [t, root / "include"])
        objs.append(str(obj))
    return objs + _daqp_objects(root, cc)


_COUNTER = r"""/* counts the allocator calls of cbl_init and of cbl_run (linked with --wrap) */
#include <stdio.h>
#include <stdlib.h>
#include "constrained.h"
static long n_calls = 0;
void *__real_malloc(size_t s);
void *__real_calloc(size_t n, size_t s);
void *__real_realloc(void *p, size_t s);
void __real_free(void *p);
void *__wrap_malloc(size_t s) { ++n_calls; return __real_malloc(s); }
void *__wrap_calloc(size_t n, size_t s) { ++n_calls; return __real_calloc(n, s); }
void *__wrap_realloc(void *p, size_t s) { ++n_calls; return __real_realloc(p, s); }
void __wrap_free(void *p) { ++n_calls; __real_free(p); }
static cbl_workspace ws;
int main(int argc, char **argv)
{
    long k, a0, a_init, a_run, it_max = 0, s;
    double *buf, *cur, *err;
    int *status;
    long *iters;
    FILE *f;
    if (argc != 2 || (f = fopen(argv[1], "rb")) == NULL) return 2;
    if (fread(&k, sizeof k, 1, f) != 1) return 2;
    buf = __real_malloc(sizeof(double) * (size_t)k * (CBL_P + 2 * CBL_M) + sizeof(double) * CBL_N);
    cur = __real_malloc(sizeof(double) * (size_t)k * CBL_N);
    err = __real_malloc(sizeof(double) * (size_t)k * CBL_M);
    status = __real_malloc(sizeof(int) * (size_t)k);
    iters = __real_malloc(sizeof(long) * (size_t)k);
    if (fread(buf, sizeof(double), (size_t)k * (CBL_P + 2 * CBL_M) + CBL_N, f) !=
        (size_t)k * (CBL_P + 2 * CBL_M) + CBL_N) return 2;
    fclose(f);
    a0 = n_calls;
    if (cbl_init(&ws) != CB_OK) return 3;
    a_init = n_calls - a0;
    a0 = n_calls;
    cbl_run(&ws, k, buf, buf + k * CBL_P, buf + k * (CBL_P + CBL_M),
            buf + k * (CBL_P + 2 * CBL_M), cur, err, status, iters);
    a_run = n_calls - a0;
    for (s = 0; s < k; ++s)
        if (iters[s] > it_max) it_max = iters[s];
    printf("%ld %ld %ld\n", a_init, a_run, it_max);
    cbl_free(&ws);
    return 0;
}
"""


def count_allocations(
    src: ConstrainedSource,
    wrenches: FloatArray,
    poses: FloatArray,
    velocities: FloatArray,
    previous: FloatArray,
    *,
    daqp_dir: Path | str | None = None,
) -> dict[str, int] | None:
    """Allocator calls of ``cbl_init`` and of a ``cbl_run`` over the samples given.

    Links a small program whose ``malloc``/``calloc``/``realloc``/``free`` are wrapped
    by the GNU linker (``-Wl,--wrap=...``, no LD_PRELOAD): every call from DAQP or the
    generated code is counted.

    Parameters
    ----------
    src : ConstrainedSource
        What :func:`generate_constrained` made.
    wrenches : ndarray, shape (k, m)
        The demanded wrenches [N, N·m].
    poses : ndarray, shape (k, p)
        The poses (SI: m, rad).
    velocities : ndarray, shape (k, m)
        The twists for the back-EMF :math:`\\Gamma^\\top\\nu` [m/s, rad/s].
    previous : ndarray, shape (n,)
        The currents before the first sample [A].
    daqp_dir : Path or str or None, optional
        DAQP's sources (:func:`daqp_sources`; None: the vendored copy).

    Returns
    -------
    dict of str to int, or None
        ``{"init": ..., "run": ..., "max_iterations": ...}``: the allocator calls of
        ``cbl_init``, those of the ``cbl_run`` over the k samples, and the most DAQP
        iterations of one sample; None where the program does not link (a linker
        without ``--wrap``: not GNU ld).

    Raises
    ------
    DaqpSourcesMissing
        DAQP's sources are missing.
    BackendNotFound
        No C compiler.
    ProblemError
        A compile step failed, or the counting program exited with an error.
    """
    root = daqp_sources(daqp_dir)
    cc = _compiler()
    k = int(np.asarray(wrenches).shape[0])
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        objs = _objects(src, t, root, cc, [])
        main = t / "counter.c"
        main.write_text(_COUNTER, encoding="utf-8")
        exe = t / "counter"
        wrap = ",".join(f"--wrap={f}" for f in ("malloc", "calloc", "realloc", "free"))
        done = subprocess.run(
            [
                cc,
                "-std=c99",
                "-O2",
                f"-I{t}",
                f"-I{root / 'include'}",
                str(main),
                *objs,
                f"-Wl,{wrap}",
                "-lm",
                "-o",
                str(exe),
            ],
            capture_output=True,
            text=True,
        )
        if done.returncode != 0:
            return None
        data = t / "samples.bin"
        with open(data, "wb") as f:
            f.write(np.int64(k).tobytes())
            for a in (poses, wrenches, velocities):
                f.write(np.ascontiguousarray(a, dtype=np.float64).tobytes())
            f.write(np.ascontiguousarray(previous, dtype=np.float64).tobytes())
        res = subprocess.run([str(exe), str(data)], capture_output=True, text=True, timeout=600)
        if res.returncode != 0:
            raise ProblemError(f"constrained C: the allocation counter exited {res.returncode}")
        a_init, a_run, it_max = (int(v) for v in res.stdout.split())
    return {"init": a_init, "run": a_run, "max_iterations": it_max}
