"""Run independent tasks on long-lived worker processes, with progress.

Each worker process calls ``initializer`` once (e.g. to start one SAPIEN renderer, whose first
picture costs seconds) and then serves many tasks, across as many batches as the caller submits
to the same :class:`WorkerPool`. Results come back as ``(index, result)`` in completion order;
every task's result depends only on the task itself (its own seed), so results are the same
whatever the worker count. ``workers=1`` runs in the calling process.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, Generic, TypeVar

from robmrag.progress import Progress

T = TypeVar("T")
R = TypeVar("R")

_WORKER_FN: Callable[[Any], Any] | None = None


def _init_worker(fn: Callable[[Any], Any], initializer: Callable[..., None] | None,
                 initargs: tuple) -> None:
    global _WORKER_FN
    _WORKER_FN = fn
    if initializer is not None:
        initializer(*initargs)


def _call(indexed: tuple[int, Any]) -> tuple[int, Any]:
    i, task = indexed
    assert _WORKER_FN is not None
    return i, _WORKER_FN(task)


class WorkerPool(Generic[T, R]):
    """A pool of long-lived workers that all run ``fn``; use as a context manager.

    Args:
        fn: A module-level function (pickled by reference for the workers).
        workers: Worker processes; 1 runs everything in the calling process.
        initializer: Called once per worker before its first task (here when ``workers == 1``).
        initargs: Arguments of ``initializer``.
    """

    def __init__(self, fn: Callable[[T], R], workers: int = 1,
                 initializer: Callable[..., None] | None = None, initargs: tuple = ()) -> None:
        self.fn, self.workers, self.initializer, self.initargs = fn, workers, initializer, initargs
        self._pool: Any = None
        self._local_ready = False

    def __enter__(self) -> WorkerPool[T, R]:
        if self.workers > 1:
            ctx = mp.get_context("spawn")  # never fork a process that may hold a renderer
            self._pool = ctx.Pool(self.workers, initializer=_init_worker,
                                  initargs=(self.fn, self.initializer, self.initargs))
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.terminate() if exc[0] is not None else self._pool.close()
            self._pool.join()
            self._pool = None

    def imap(self, tasks: Sequence[T] | Iterable[T], label: str | None = None, unit: str = "task",
             interval: float = 10.0, summarize: Callable[[list[R]], str] | None = None
             ) -> Iterator[tuple[int, R]]:
        """Yield ``(task_index, fn(task))`` for every task, as they finish.

        Args:
            tasks: The tasks; each must be picklable.
            label: If given, print progress lines (done/total, rate, ETA) under this label.
            unit: Unit for the rate in the progress line.
            interval: Seconds between progress lines.
            summarize: Optional function of the results so far, appended to each progress line.
        """
        tasks = list(tasks)
        prog = Progress(len(tasks), label, interval=interval, unit=unit) if label else None
        done: list[R] = []
        if self._pool is None:
            if not self._local_ready:
                _init_worker(self.fn, self.initializer, self.initargs)
                self._local_ready = True
            results: Iterable[tuple[int, R]] = ((i, self.fn(t)) for i, t in enumerate(tasks))
        else:
            results = self._pool.imap_unordered(_call, list(enumerate(tasks)), chunksize=1)
        for i, r in results:
            if prog is not None:
                done.append(r)
                prog.update(1, summarize(done) if summarize else "")
            yield i, r


def run_tasks(
    fn: Callable[[T], R],
    tasks: Sequence[T] | Iterable[T],
    workers: int = 1,
    initializer: Callable[..., None] | None = None,
    initargs: tuple = (),
    label: str | None = None,
    unit: str = "task",
    interval: float = 10.0,
    summarize: Callable[[list[R]], str] | None = None,
) -> Iterator[tuple[int, R]]:
    """One batch on a fresh :class:`WorkerPool`: yield ``(task_index, fn(task))`` as they finish."""
    tasks = list(tasks)
    with WorkerPool(fn, min(workers, max(len(tasks), 1)), initializer, initargs) as pool:
        yield from pool.imap(tasks, label=label, unit=unit, interval=interval,
                             summarize=summarize)
