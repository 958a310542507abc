"""Dynamic batching (robmrag.serve.batching): concurrent single calls served in batches."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from robmrag.serve.batching import (
    BatchedEncoder,
    DynamicBatcher,
    batch_invariant,
    batch_stats,
)


def _square_slowly(calls: list[int]):
    def fn(items: list[int]) -> list[int]:
        calls.append(len(items))
        time.sleep(0.02)  # long enough that concurrent callers queue up behind a call
        return [x * x for x in items]
    return fn


def _from_threads(call, items: list, n_threads: int = 8) -> dict:
    out: dict = {}
    barrier = threading.Barrier(n_threads)

    def run(chunk: list) -> None:
        barrier.wait()
        for x in chunk:
            out[x] = call(x)

    threads = [threading.Thread(target=run, args=(items[i::n_threads],))
               for i in range(n_threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return out


def test_concurrent_callers_get_their_own_results_in_bounded_batches() -> None:
    calls: list[int] = []
    with DynamicBatcher(_square_slowly(calls), max_batch=4, max_wait_s=0.01) as b:
        out = _from_threads(b, list(range(40)))
        stats = b.stats()
    assert out == {x: x * x for x in range(40)}
    assert max(calls) <= 4 and max(calls) > 1, calls  # batches formed, never above max_batch
    assert stats["items"] == 40 and stats["batches"] == len(calls)
    assert sum(k * v for k, v in stats["batch_size_histogram"].items()) == 40
    assert stats["batch_size_max"] == max(calls) and stats["call_ms_median"] >= 20.0
    smp = b.samples()  # what the stats summarise, and what replicas' stats are merged from
    assert smp["sizes"] == calls and len(smp["wait_s"]) == 40
    assert batch_stats(b.name, **smp) == stats


def test_a_lone_caller_waits_at_most_max_wait() -> None:
    with DynamicBatcher(lambda xs: [x + 1 for x in xs], max_batch=64, max_wait_s=0.05) as b:
        t0 = time.perf_counter()
        assert b(1) == 2
        assert time.perf_counter() - t0 < 1.0
    assert b.stats()["batch_size_histogram"] == {1: 1}


def test_failures_reach_every_caller_of_the_batch() -> None:
    def boom(items: list[int]) -> list[int]:
        raise ValueError(f"bad batch of {len(items)}")

    with DynamicBatcher(boom, max_batch=8, max_wait_s=0.05) as b:
        futures = [b.submit(i) for i in range(3)]
        for f in futures:
            with pytest.raises(ValueError, match="bad batch of 3"):
                f.result(5)
    with DynamicBatcher(lambda xs: xs[:-1], max_batch=8, max_wait_s=0.05, name="short") as b:
        futures = [b.submit(i) for i in range(2)]
        for f in futures:
            with pytest.raises(RuntimeError, match=r"short: .* 1 results for 2 items"):
                f.result(5)


def test_close_serves_what_is_queued_then_refuses() -> None:
    b = DynamicBatcher(lambda xs: [2 * x for x in xs], max_batch=2, max_wait_s=0.2)
    futures = [b.submit(i) for i in range(5)]
    b.close()
    assert [f.result(5) for f in futures] == [0, 2, 4, 6, 8]
    with pytest.raises(RuntimeError, match="closed"):
        b.submit(1)
    with pytest.raises(ValueError, match="max_batch"):
        DynamicBatcher(lambda xs: xs, max_batch=0)


class _MeanColour:
    """A deterministic stand-in encoder: one row (the image's mean colour) per image."""

    dim = 3

    def __init__(self) -> None:
        self.calls: list[int] = []

    def encode(self, images):
        self.calls.append(len(images))
        time.sleep(0.01)
        return np.stack([np.asarray(im, dtype=np.float64).mean(axis=(0, 1)) for im in images])

    def describe(self) -> str:
        return "mean colour"


def test_batched_encoder_gives_the_encoders_rows() -> None:
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (8, 8, 3), dtype=np.uint8) for _ in range(24)]
    enc = _MeanColour()
    direct = enc.encode(images)
    wrapped = BatchedEncoder(enc, max_batch=8, max_wait_s=0.01)
    try:
        assert wrapped.describe() == "mean colour" and wrapped.dim == 3
        rows = _from_threads(lambda i: wrapped.encode([images[i]])[0], list(range(24)))
        assert np.array_equal(np.stack([rows[i] for i in range(24)]), direct)
        assert np.array_equal(wrapped.encode(images[:5]), direct[:5])
        assert max(enc.calls[1:]) > 1  # the threads' single images were batched
    finally:
        wrapped.close()


def test_batch_invariance_check_tells_apart_per_item_and_batch_dependent_functions() -> None:
    items = [np.full(4, float(i)) for i in range(6)]
    assert batch_invariant(lambda xs: [x * 3.0 for x in xs], items, 4)
    assert not batch_invariant(lambda xs: [x - np.mean(xs) for x in xs], items, 4)
