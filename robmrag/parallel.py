"""Run independent tasks on long-lived worker processes, with progress.

Each worker process calls ``initializer`` once (e.g. to start one SAPIEN renderer, whose first
picture costs seconds) and then serves many tasks. Results come back as ``(index, result)`` in
completion order; every task's result depends only on the task itself (its own seed), so results
are the same whatever the worker count. ``workers=1`` runs in the calling process.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, TypeVar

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
    """Yield ``(task_index, fn(task))`` for every task, as they finish.

    Args:
        fn: A module-level function (it is pickled by reference for the workers).
        tasks: The tasks; each must be picklable.
        workers: Worker processes; 1 runs everything here.
        initializer: Called once per worker before its first task (and here when workers=1).
        initargs: Arguments of ``initializer``.
        label: If given, print progress lines (done/total, rate, ETA) under this label.
        unit: Unit for the rate in the progress line.
        interval: Seconds between progress lines.
        summarize: Optional function of the results so far, appended to each progress line.
    """
    tasks = list(tasks)
    prog = Progress(len(tasks), label, interval=interval, unit=unit) if label else None
    done: list[R] = []

    def tick(r: R) -> None:
        if prog is not None:
            done.append(r)
            prog.update(1, summarize(done) if summarize else "")

    if workers <= 1 or len(tasks) <= 1:
        _init_worker(fn, initializer, initargs)
        for i, t in enumerate(tasks):
            r = fn(t)
            tick(r)
            yield i, r
        return
    ctx = mp.get_context("spawn")  # never fork a process that may hold a Vulkan renderer
    with ctx.Pool(min(workers, len(tasks)), initializer=_init_worker,
                  initargs=(fn, initializer, initargs)) as pool:
        for i, r in pool.imap_unordered(_call, list(enumerate(tasks)), chunksize=1):
            tick(r)
            yield i, r
