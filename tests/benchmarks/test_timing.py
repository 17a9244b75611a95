"""The benchmark timing harness: every case sees every sample once, in rotating order."""

from __future__ import annotations

import pytest

from benchmarks.timing import time_interleaved, time_warm_and_interleaved


def _recording(names: list[str]) -> tuple[dict[str, object], list[tuple[str, int]]]:
    calls: list[tuple[str, int]] = []

    def make(name: str) -> object:
        return lambda j: calls.append((name, j))

    return {n: make(n) for n in names}, calls


@pytest.mark.parametrize("block", [1, 3, 7, 50])
def test_every_case_sees_every_sample_once_in_blocks(block: int) -> None:
    cases, calls = _recording(["a", "b", "c"])
    times = time_interleaved(cases, 20, warmup=0, block=block)  # type: ignore[arg-type]
    for name in "abc":
        assert sorted(j for n, j in calls if n == name) == list(range(20))
        assert times[name].samples.shape == (20,)
        assert (times[name].samples > 0).all()
    # within a block one case runs its consecutive samples; blocks rotate the order
    size = min(block, 20)
    firsts = [calls[k][0] for k in range(0, len(calls), 3 * size)]
    assert len(set(firsts)) == min(3, len(firsts))
    run = [n for n, _ in calls[:size]]
    assert run == [run[0]] * size


def test_bad_block_is_an_error() -> None:
    with pytest.raises(ValueError, match="block"):
        time_interleaved({"a": lambda j: None}, 5, block=0)


def test_both_modes_are_reported() -> None:
    cases, calls = _recording(["a", "b"])
    out = time_warm_and_interleaved(cases, 10, block=5, warmup=2)  # type: ignore[arg-type]
    assert set(out) == {"a", "b"}
    assert {"median_us", "p99_us", "interleaved_median_us", "interleaved_p99_us"} <= set(out["a"])
    assert out["a"]["samples"] == 10 and out["a"]["block"] == 5
    assert len(calls) == 2 * (2 + 10 + 10)  # warm-up, warm run, interleaved run
