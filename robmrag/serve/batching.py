"""Dynamic batching: concurrent single-item calls served by one batched function.

The building block of an inference service (issue 16, item 1): simulation workers send one query
each; the neural parts (query encoders, refinement views, the generator) are worth running on a
batch. :class:`DynamicBatcher` collects the items that callers submit from any number of threads,
waits at most ``max_wait_s`` after the first item of a batch for more (up to ``max_batch``),
calls the batched function once and hands each caller its own result. Its
:meth:`DynamicBatcher.stats` say what batch sizes were reached and how long the calls took, the
figures a service reports per part.

:class:`BatchedEncoder` puts an encoder of :mod:`robmrag.encoders` (``encode(batch)`` or
``features(batch)``, one row per input) behind a batcher with the same interface, so that a
method can use it unchanged.

Whether a batched call gives exactly the rows of single calls depends on the function: a
convolution or matrix product may round differently at another batch size.
:func:`batch_invariant` checks that for a given function and inputs; a service that must give
the in-worker path's rows uses it in its tests.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class _Pending:
    item: Any
    future: Future = field(default_factory=Future)
    t_submit: float = field(default_factory=time.perf_counter)


class DynamicBatcher:
    """Serve single-item calls of ``fn`` in batches (module docstring).

    Args:
        fn: Takes a list of items, returns a sequence of as many results, in order.
        max_batch: The most items of one call of ``fn``.
        max_wait_s: How long a batch waits for more items after its first one arrived.
        name: A label for :meth:`stats`.

    A call of ``fn`` that raises fails every item of its batch with that exception; one that
    returns a wrong number of results fails them with a ``RuntimeError`` naming the counts.
    """

    def __init__(self, fn: Callable[[list[Any]], Sequence[Any]], max_batch: int = 16,
                 max_wait_s: float = 0.005, name: str = "batcher") -> None:
        if max_batch < 1:
            raise ValueError(f"{name}: max_batch must be >= 1, got {max_batch}")
        if max_wait_s < 0:
            raise ValueError(f"{name}: max_wait_s must be >= 0, got {max_wait_s}")
        self.fn, self.max_batch, self.max_wait_s, self.name = fn, max_batch, max_wait_s, name
        self._queue: list[_Pending] = []
        self._cv = threading.Condition()
        self._closed = False
        self._sizes: list[int] = []
        self._call_s: list[float] = []
        self._wait_s: list[float] = []
        self._thread = threading.Thread(target=self._loop, name=f"{name}-loop", daemon=True)
        self._thread.start()

    def submit(self, item: Any) -> Future:
        """Queue one item; its result (or exception) arrives in the returned future."""
        p = _Pending(item)
        with self._cv:
            if self._closed:
                raise RuntimeError(f"{self.name}: closed")
            self._queue.append(p)
            self._cv.notify_all()
        return p.future

    def __call__(self, item: Any, timeout: float | None = None) -> Any:
        """One item's result, blocking until its batch has run."""
        return self.submit(item).result(timeout)

    def _take(self) -> list[_Pending]:
        with self._cv:
            while not self._queue and not self._closed:
                self._cv.wait()
            if not self._queue:
                return []
            deadline = self._queue[0].t_submit + self.max_wait_s
            while len(self._queue) < self.max_batch and not self._closed:
                left = deadline - time.perf_counter()
                if left <= 0:
                    break
                self._cv.wait(left)
            batch, self._queue = self._queue[:self.max_batch], self._queue[self.max_batch:]
            return batch

    def _loop(self) -> None:
        while True:
            batch = self._take()
            if not batch:
                return
            t0 = time.perf_counter()
            try:
                out = list(self.fn([p.item for p in batch]))
                if len(out) != len(batch):
                    raise RuntimeError(f"{self.name}: the batched function returned {len(out)} "
                                       f"results for {len(batch)} items")
            except BaseException as e:  # noqa: BLE001 -- every caller of the batch gets it
                for p in batch:
                    p.future.set_exception(e)
            else:
                for p, r in zip(batch, out, strict=True):
                    p.future.set_result(r)
            t1 = time.perf_counter()
            with self._cv:
                self._sizes.append(len(batch))
                self._call_s.append(t1 - t0)
                self._wait_s.extend(t0 - p.t_submit for p in batch)

    def close(self) -> None:
        """Run what is queued, then stop the loop (later submissions raise)."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join()

    def __enter__(self) -> DynamicBatcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def samples(self) -> dict[str, Any]:
        """What :meth:`stats` summarises, unsummarised: every batch's size and call time, every
        item's queueing time (s), and the batcher's settings (:func:`batch_stats` of several
        batchers' samples, concatenated, summarises them together)."""
        with self._cv:
            return {"sizes": list(self._sizes), "call_s": list(self._call_s),
                    "wait_s": list(self._wait_s), "max_batch": self.max_batch,
                    "max_wait_s": self.max_wait_s}

    def stats(self) -> dict[str, Any]:
        """Batches run, items served, the batch-size histogram and median, and the median call
        and queueing times (ms): :func:`batch_stats` of :meth:`samples`."""
        return batch_stats(self.name, **self.samples())


def batch_stats(name: str, sizes: Sequence[int], call_s: Sequence[float],
                wait_s: Sequence[float], max_batch: int, max_wait_s: float) -> dict[str, Any]:
    """The summary of a part's batches (:meth:`DynamicBatcher.stats`; the one rule for one
    batcher and for the replicas of a part together)."""
    hist: dict[int, int] = {}
    for s in sizes:
        hist[int(s)] = hist.get(int(s), 0) + 1
    med = (lambda xs: float(np.median(xs)) if len(xs) else None)  # noqa: E731
    return {"name": name, "batches": len(sizes), "items": int(sum(sizes)),
            "batch_size_histogram": dict(sorted(hist.items())),
            "batch_size_median": med(sizes), "batch_size_max": max(sizes) if len(sizes) else None,
            "call_ms_median": None if not len(call_s) else round(1e3 * med(call_s), 3),
            "queue_ms_median": None if not len(wait_s) else round(1e3 * med(wait_s), 3),
            "max_batch": max_batch, "max_wait_ms": 1e3 * max_wait_s}


class BatchedEncoder:
    """An encoder of :mod:`robmrag.encoders` behind a :class:`DynamicBatcher`: calls of its
    batch method (``encode`` of the text and image encoders, ``features`` of the dense ones)
    with a few inputs from many threads become few calls of the wrapped encoder's.

    Every other attribute is the wrapped encoder's (``describe``, ``dim``...).

    Args:
        encoder: The encoder; ``getattr(encoder, method)(batch)`` gives one row per input.
        method: The name of that batch method.
    """

    def __init__(self, encoder: Any, method: str = "encode", max_batch: int = 16,
                 max_wait_s: float = 0.005, name: str | None = None) -> None:
        self.encoder, self.method = encoder, method
        fn = getattr(encoder, method)
        self.batcher = DynamicBatcher(lambda items: list(fn(items)), max_batch, max_wait_s,
                                      name or f"{type(encoder).__name__}.{method}")

    def batched(self, inputs: Sequence[Any]) -> np.ndarray:
        """One row per input, as the wrapped encoder's batch method gives them."""
        futures = [self.batcher.submit(x) for x in inputs]
        return np.stack([f.result() for f in futures])

    def close(self) -> None:
        """Stop the batcher (see :meth:`DynamicBatcher.close`)."""
        self.batcher.close()

    def __getattr__(self, name: str) -> Any:
        if name == self.__dict__.get("method"):
            return self.batched
        return getattr(self.__dict__["encoder"], name)


def batch_invariant(fn: Callable[[list[Any]], Sequence[Any]], items: Sequence[Any],
                    batch_size: int) -> bool:
    """Whether ``fn`` gives every item the same result bit for bit alone and in batches of
    ``batch_size`` (the condition for a batching service to reproduce single calls' rows)."""
    alone = [np.asarray(fn([x])[0]) for x in items]
    batched: list[np.ndarray] = []
    for i in range(0, len(items), batch_size):
        batched += [np.asarray(r) for r in fn(list(items[i:i + batch_size]))]
    return all(a.shape == b.shape and np.array_equal(a, b) for a, b in zip(alone, batched,
                                                                            strict=True))
