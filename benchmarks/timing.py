"""A timeit-style harness: interleaved single-call timings, medians, p99 and ratios.

Every case is a callable ``f(j)`` that processes sample ``j`` of a prepared data set.
Cases are timed *interleaved* (sample j of every case, in rotating order, before sample
j + 1), so that frequency scaling, cache state and background load affect every case
alike and ratios are measured side by side. Data conversion happens before timing.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["Timing", "throughput", "time_interleaved", "time_warm_and_interleaved"]


@dataclass(frozen=True)
class Timing:
    """Per-call wall times of one case [s]."""

    name: str
    samples: np.ndarray

    @property
    def median_us(self) -> float:
        """Median per-call time [µs]."""
        return float(np.median(self.samples)) * 1e6

    @property
    def p99_us(self) -> float:
        """99th percentile [µs]."""
        return float(np.percentile(self.samples, 99)) * 1e6

    @property
    def max_us(self) -> float:
        """Largest single call [µs]."""
        return float(np.max(self.samples)) * 1e6

    def as_dict(self) -> dict[str, float | int]:
        """The figures for a results file."""
        return {
            "median_us": self.median_us,
            "p99_us": self.p99_us,
            "max_us": self.max_us,
            "samples": int(self.samples.size),
        }


def time_interleaved(
    cases: dict[str, Callable[[int], object]],
    n_samples: int,
    warmup: int = 50,
    block: int = 1,
) -> dict[str, Timing]:
    """Time each case on samples ``0..n_samples-1``, one call at a time, interleaved.

    ``block`` consecutive samples of one case run before the next case takes over
    (``block=1``: sample j of every case before sample j + 1), and the order of the
    cases rotates from block to block, so that no case always follows the same one.
    ``block=1`` charges each call the cache state its neighbours leave behind (a 1 ms
    cvxpy call between two 10 µs calls evicts most of their code and data); a larger
    block measures every case warm, as a tight loop over one call runs (the first
    call of each block, ``1/block`` of the samples, still runs cold). Blocks of a few
    milliseconds still share drift and frequency changes between the cases.

    The garbage collector is paused during timing (and run between warm-up and timing)
    so that a collection is not charged to whichever call it happens to interrupt.
    """
    if block < 1:
        raise ValueError(f"block: must be >= 1, got {block}")
    names = list(cases)
    funcs = [cases[n] for n in names]
    for j in range(min(warmup, n_samples)):
        for f in funcs:
            f(j)
    out = np.empty((len(funcs), n_samples))
    clock = time.perf_counter
    gc.collect()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for b, start in enumerate(range(0, n_samples, block)):
            stop = min(start + block, n_samples)
            shift = b % len(funcs)
            for c in range(len(funcs)):
                idx = (c + shift) % len(funcs)
                f = funcs[idx]
                row = out[idx]
                for j in range(start, stop):
                    t0 = clock()
                    f(j)
                    row[j] = clock() - t0
    finally:
        if was_enabled:
            gc.enable()
    return {n: Timing(n, out[i]) for i, n in enumerate(names)}


def time_warm_and_interleaved(
    cases: dict[str, Callable[[int], object]], n_samples: int, block: int, warmup: int = 50
) -> dict[str, dict[str, float | int]]:
    """Both modes of :func:`time_interleaved`: warm blocks and one call at a time.

    Per case: ``median_us``, ``p99_us``, ``max_us``, ``samples`` of the warm run
    (``block`` consecutive calls per case), and ``interleaved_median_us``,
    ``interleaved_p99_us`` of the run with ``block=1``.
    """
    warm = time_interleaved(cases, n_samples, warmup=warmup, block=block)
    cold = time_interleaved(cases, n_samples, warmup=0, block=1)
    out: dict[str, dict[str, float | int]] = {}
    for name, t in warm.items():
        out[name] = t.as_dict() | {
            "interleaved_median_us": cold[name].median_us,
            "interleaved_p99_us": cold[name].p99_us,
            "block": block,
        }
    return out


def throughput(fn: Callable[[], object], n_items: int, repeat: int = 5) -> float:
    """Items per second of ``fn`` (which processes ``n_items``), best of ``repeat``."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n_items / best
