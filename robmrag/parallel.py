"""Run independent tasks on long-lived worker processes, with progress.

Each worker process calls ``initializer`` once (e.g. to start one SAPIEN renderer, whose first
picture costs seconds) and then serves many tasks, across as many batches as the caller submits
to the same :class:`WorkerPool`. Results come back as ``(index, result)`` in completion order;
every task's result depends only on the task itself (its own seed), so results are the same
whatever the worker count and the backend. ``workers=1`` runs in the calling process. Each worker's
torch / OpenMP threads are capped at ``cpu_count // workers`` so that the workers do not
oversubscribe the cores.

Backends (``base.backend``):

- ``process`` (default): a local ``multiprocessing`` pool (spawn context: never fork a process
  that may hold a renderer).
- ``ray``: one Ray actor per worker (``num_cpus=1`` each), on the cluster at ``base.ray_address``
  or, when it is ``null``, on a local Ray instance started for the pool with ``workers`` CPUs
  (and shut down after it). Ray is an optional extra (``pip install -e .[ray]``); on a cluster
  every node needs this package installed (the task function is shipped by reference) and the
  data folder on a shared path.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, Generic, TypeVar

from robmrag.progress import Progress

T = TypeVar("T")
R = TypeVar("R")

_WORKER_FN: Callable[[Any], Any] | None = None


def threads_per_worker(workers: int) -> int:
    """Math-library threads for each of ``workers`` processes: the cores shared out, at least 1."""
    return max(1, (os.cpu_count() or 1) // max(workers, 1))


def cap_threads(n: int) -> None:
    """Limit this process's torch / OpenMP / BLAS threads to ``n`` (so workers do not
    oversubscribe the cores); a no-op for libraries not yet imported beyond the env vars."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(n)
    try:
        import torch

        torch.set_num_threads(n)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def _init_worker(fn: Callable[[Any], Any], initializer: Callable[..., None] | None,
                 initargs: tuple, threads: int | None = None) -> None:
    global _WORKER_FN
    _WORKER_FN = fn
    if threads is not None:
        cap_threads(threads)
    if initializer is not None:
        initializer(*initargs)


def _call(indexed: tuple[int, Any]) -> tuple[int, Any]:
    i, task = indexed
    assert _WORKER_FN is not None
    return i, _WORKER_FN(task)


#: ``base.backend`` values.
BACKENDS = ("process", "ray")


class _RayWorker:
    """The body of one Ray actor: the worker initialiser once, then tasks."""

    def __init__(self, fn: Callable[[Any], Any], initializer: Callable[..., None] | None,
                 initargs: tuple, threads: int) -> None:
        _init_worker(fn, initializer, initargs, threads)

    def run(self, indexed: tuple[int, Any]) -> tuple[int, Any]:
        return _call(indexed)


def import_ray() -> Any:
    """Import Ray, or say how to install it."""
    try:
        import ray
    except ImportError as e:
        raise ImportError("base.backend: 'ray' needs Ray installed: pip install -e '.[ray]' "
                          "(or use base.backend: process)") from e
    return ray


class WorkerPool(Generic[T, R]):
    """A pool of long-lived workers that all run ``fn``; use as a context manager.

    Args:
        fn: A module-level function (pickled by reference for the workers).
        workers: Worker processes (or Ray actors); 1 runs everything in the calling process.
        initializer: Called once per worker before its first task (here when ``workers == 1``).
        initargs: Arguments of ``initializer``.
        backend: ``process`` or ``ray`` (see the module docstring).
        ray_address: The Ray cluster to join (``None``: a local instance for this pool).
    """

    def __init__(self, fn: Callable[[T], R], workers: int = 1,
                 initializer: Callable[..., None] | None = None, initargs: tuple = (),
                 backend: str = "process", ray_address: str | None = None) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"base.backend: expected one of {', '.join(BACKENDS)}, "
                             f"got {backend!r}")
        self.fn, self.workers, self.initializer, self.initargs = fn, workers, initializer, initargs
        self.backend, self.ray_address = backend, ray_address
        self._pool: Any = None
        self._actors: list[Any] = []
        self._ray_started = False
        self._local_ready = False

    def __enter__(self) -> WorkerPool[T, R]:
        if self.workers > 1 and self.backend == "process":
            ctx = mp.get_context("spawn")  # never fork a process that may hold a renderer
            self._pool = ctx.Pool(self.workers, initializer=_init_worker,
                                  initargs=(self.fn, self.initializer, self.initargs,
                                            threads_per_worker(self.workers)))
        elif self.workers > 1:
            self._start_ray()
        return self

    def _start_ray(self) -> None:
        ray = import_ray()
        if not ray.is_initialized():
            if self.ray_address is None:
                # like a spawned process, a local actor sees the driver's import path
                env = {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
                ray.init(num_cpus=self.workers, include_dashboard=False, log_to_driver=True,
                         configure_logging=False, runtime_env={"env_vars": env})
            else:
                ray.init(address=self.ray_address, log_to_driver=True)
            self._ray_started = True
        actor = ray.remote(num_cpus=1)(_RayWorker)
        threads = (threads_per_worker(self.workers) if self.ray_address is None else 1)
        self._actors = [actor.remote(self.fn, self.initializer, self.initargs, threads)
                        for _ in range(self.workers)]

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.terminate() if exc[0] is not None else self._pool.close()
            self._pool.join()
            self._pool = None
        if self._actors:
            ray = import_ray()
            for a in self._actors:
                ray.kill(a)
            self._actors = []
        if self._ray_started:
            import_ray().shutdown()
            self._ray_started = False

    def _ray_results(self, tasks: list[Any]) -> Iterator[tuple[int, Any]]:
        """``(index, result)`` as Ray actors finish them, one task in flight per actor."""
        ray = import_ray()
        pending: dict[Any, Any] = {}
        it = iter(enumerate(tasks))
        for a in self._actors:
            nxt = next(it, None)
            if nxt is None:
                break
            pending[a.run.remote(nxt)] = a
        while pending:
            [ref], _ = ray.wait(list(pending), num_returns=1)
            a = pending.pop(ref)
            nxt = next(it, None)
            if nxt is not None:
                pending[a.run.remote(nxt)] = a
            yield ray.get(ref)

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
        if self._actors:
            results: Iterable[tuple[int, R]] = self._ray_results(tasks)
        elif self._pool is None:
            if not self._local_ready:
                _init_worker(self.fn, self.initializer, self.initargs)
                self._local_ready = True
            results = ((i, self.fn(t)) for i, t in enumerate(tasks))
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
    backend: str = "process",
    ray_address: str | None = None,
) -> Iterator[tuple[int, R]]:
    """One batch on a fresh :class:`WorkerPool`: yield ``(task_index, fn(task))`` as they finish."""
    tasks = list(tasks)
    with WorkerPool(fn, min(workers, max(len(tasks), 1)), initializer, initargs, backend,
                    ray_address) as pool:
        yield from pool.imap(tasks, label=label, unit=unit, interval=interval,
                             summarize=summarize)
