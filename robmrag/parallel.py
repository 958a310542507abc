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

**A run survives its workers.** A worker process that dies (a native crash of PhysX or Vulkan, an
``os._exit``, a kill) breaks ``concurrent.futures``' pool (``BrokenProcessPool``) or Ray's actor
(``RayActorError``); a task running past ``task_timeout`` seconds (from its submission; a fresh
worker's start-up included) ends its worker. Either way the pool starts new workers (their
initializer runs again) and retries the task: after a crash that several tasks were in flight
for, those tasks are run one at a time until the one that kills its worker is known. A task
that killed its worker ``1 + max_retries`` times comes back as a :class:`TaskFailure`
(``crashed``, with the exit code or signal), one that timed out twice as ``timeout``; the caller's
``on_failure`` turns it into a failed row and the stage goes on. Every other result comes once,
and equals an undisturbed run's. The progress line counts retries, crashes and timeouts.
"""

from __future__ import annotations

import collections
import multiprocessing as mp
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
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
    oversubscribe the cores).

    The ``*_NUM_THREADS`` variables size the pools of libraries loaded from now on; the pools of
    those already loaded are capped through threadpoolctl. That second part matters: OpenBLAS
    sizes its pool, one thread per core, when numpy is imported, and a worker's task module has
    imported numpy before its initializer runs (on 16 cores each of 16 workers held a 16-thread
    pool; at 2 torch threads the IMD scorer took 120 ms with it and 47 ms capped to 1).
    """
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(n)
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=n)  # not as a context: the limits stay for the process's life
    try:
        import torch

        torch.set_num_threads(n)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


_STARTED: Any = None


def _init_worker(fn: Callable[[Any], Any], initializer: Callable[..., None] | None,
                 initargs: tuple, threads: int | None = None, started: Any = None) -> None:
    global _WORKER_FN, _STARTED
    _WORKER_FN = fn
    _STARTED = started
    if threads is not None:
        cap_threads(threads)
    if initializer is not None:
        initializer(*initargs)


def _call(indexed: tuple[int, Any]) -> tuple[int, Any]:
    i, task = indexed
    assert _WORKER_FN is not None
    if _STARTED is not None:  # tell the pool which worker runs which task, and from when
        _STARTED.put((i, os.getpid()))
    return i, _WORKER_FN(task)


#: ``base.backend`` values.
BACKENDS = ("process", "ray")
#: Seconds between checks of the running tasks' time limits.
POLL_S = 0.5


@dataclass(frozen=True)
class TaskFailure:
    """A task that did not give a result: its worker died every time it ran it (``crashed``),
    or it ran past the time limit twice (``timeout``).

    Attributes:
        kind: ``crashed`` or ``timeout``.
        detail: The exit code or signal of the worker, or the time limit.
        attempts: Times the task was run.
    """

    kind: str
    detail: str
    attempts: int


@dataclass
class FaultCounts:
    """What a pool survived so far (for progress lines and benches).

    Attributes:
        retries: Tasks run again after their worker died or timed out.
        crashed: Tasks given up as ``crashed``.
        timeouts: Tasks given up as ``timeout``.
        worker_deaths: Worker processes (or actors) lost.
        restarts: Times new workers were started.
        exit_codes: Exit codes / signals of the lost workers.
    """

    retries: int = 0
    crashed: int = 0
    timeouts: int = 0
    worker_deaths: int = 0
    restarts: int = 0
    exit_codes: list[str] = field(default_factory=list)

    def line(self) -> str:
        """`` | retries 2, crashed 1`` for a progress line ('' when nothing happened)."""
        parts = [f"{k} {v}" for k, v in (("retries", self.retries), ("crashed", self.crashed),
                                          ("timeouts", self.timeouts)) if v]
        return (" | " + ", ".join(parts)) if parts else ""


def _exit_label(code: int | None) -> str:
    """``exit 139`` or ``signal SIGKILL`` (``unknown`` when the code is not known)."""
    if code is None:
        return "unknown"
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit {code}"


#: Seconds to wait for a killed or dead worker process to be reaped.
REAP_S = 2.0


def reaped_exitcode(p: Any, timeout: float = REAP_S) -> int | None:
    """The exit code of process ``p`` once it is reaped (``None`` if it is still not after
    ``timeout`` seconds). Another thread may be joining the same process: its ``waitpid`` can
    win the race, and ``p.exitcode`` then reads ``None`` until that thread stores the code."""
    p.join(timeout)
    deadline = time.monotonic() + timeout
    while p.exitcode is None and time.monotonic() < deadline:
        time.sleep(0.01)
    return p.exitcode


class _RayWorker:
    """The body of one Ray actor: the worker initialiser once, then tasks."""

    def __init__(self, fn: Callable[[Any], Any], initializer: Callable[..., None] | None,
                 initargs: tuple, threads: int) -> None:
        _init_worker(fn, initializer, initargs, threads)

    def run(self, indexed: tuple[int, Any]) -> tuple[int, Any]:
        return _call(indexed)

    def ready(self) -> int:
        """The actor's process id, once its initializer has run."""
        return os.getpid()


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
        workers: Worker processes (or Ray actors); 1 runs everything in the calling process
            (which then has no worker to lose: nothing is retried or timed out).
        initializer: Called once per worker before its first task (here when ``workers == 1``).
        initargs: Arguments of ``initializer``.
        backend: ``process`` or ``ray`` (see the module docstring).
        ray_address: The Ray cluster to join (``None``: a local instance for this pool).
        task_timeout: Seconds a task may run (from its submission) before its worker is ended
            (``None``: no limit).
        max_retries: Times a task whose worker died is run again before it is given up as
            ``crashed`` (a timed-out task is run again once).
        on_failure: Turns a given-up task and its :class:`TaskFailure` into the result yielded
            for it (default: the :class:`TaskFailure` itself).

    Attributes:
        faults: What the pool survived (:class:`FaultCounts`).
    """

    def __init__(self, fn: Callable[[T], R], workers: int = 1,
                 initializer: Callable[..., None] | None = None, initargs: tuple = (),
                 backend: str = "process", ray_address: str | None = None,
                 task_timeout: float | None = None, max_retries: int = 2,
                 on_failure: Callable[[T, TaskFailure], R] | None = None) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"base.backend: expected one of {', '.join(BACKENDS)}, "
                             f"got {backend!r}")
        self.fn, self.workers, self.initializer, self.initargs = fn, workers, initializer, initargs
        self.backend, self.ray_address = backend, ray_address
        self.task_timeout, self.max_retries, self.on_failure = task_timeout, max_retries, on_failure
        self.faults = FaultCounts()
        self._pool: Any = None
        self._procs: dict[int, Any] = {}
        self._actors: list[Any] = []
        self._ray_started = False
        self._local_ready = False

    def _new_executor(self) -> ProcessPoolExecutor:
        ctx = mp.get_context("spawn")  # never fork a process that may hold a renderer
        self._started = ctx.Queue()
        return ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_init_worker,
                                   initargs=(self.fn, self.initializer, self.initargs,
                                             threads_per_worker(self.workers), self._started))

    def worker_pids(self) -> list[int]:
        """The process ids of the live workers (process backend; empty otherwise)."""
        procs = getattr(self._pool, "_processes", None) or {}
        return [p.pid for p in procs.values() if p.is_alive()]

    def __enter__(self) -> WorkerPool[T, R]:
        if self.workers > 1 and self.backend == "process":
            self._pool = self._new_executor()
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
        actors = [self._new_actor(wait=False) for _ in range(self.workers)]
        ray.get([a.ready.remote() for a in actors])  # initializers run in parallel
        self._actors = actors

    def _new_actor(self, wait: bool = True) -> Any:
        """A new actor; with ``wait``, once its initializer has run (a task's time limit then
        counts from its submission)."""
        ray = import_ray()
        actor = ray.remote(num_cpus=1)(_RayWorker)
        threads = (threads_per_worker(self.workers) if self.ray_address is None else 1)
        a = actor.remote(self.fn, self.initializer, self.initargs, threads)
        if wait:
            ray.get(a.ready.remote())
        return a

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            if exc[0] is not None:
                self._kill_workers()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._actors:
            ray = import_ray()
            for a in self._actors:
                ray.kill(a)
            self._actors = []
        if self._ray_started:
            import_ray().shutdown()
            self._ray_started = False

    def _kill_workers(self) -> dict[int, int | None]:
        """Kill every worker process of the executor; the exit codes of those that had died on
        their own, by pid (``None`` for the others: those this kill ended, and those the
        executor terminated itself after a death, with SIGTERM).

        A dead worker's code is read once the process is reaped, not at the first look: the
        executor's own thread reaps its processes as it breaks, and a look that falls between
        its ``waitpid`` and its storing of the code reads ``None``. That is the likely cause of
        a CI run of 2026-12-24 that gave up a task as ``worker unknown`` where the worker had
        exited with 139 (not reproduced here: 25 runs under load gave the code every time).
        """
        procs = {**self._procs, **(getattr(self._pool, "_processes", None) or {})}
        killed: set[int] = set()
        for p in procs.values():
            if p.exitcode is None:  # alive, or being reaped by the executor this instant
                p.kill()
                killed.add(p.pid)
        codes: dict[int, int | None] = {}
        for p in procs.values():
            code = reaped_exitcode(p)
            ours = code in (None, -signal.SIGTERM) or (p.pid in killed and code == -signal.SIGKILL)
            codes[p.pid] = None if ours else code
        self._procs = {}
        return codes

    def _give_up(self, task: Any, failure: TaskFailure) -> Any:
        if failure.kind == "crashed":
            self.faults.crashed += 1
        else:
            self.faults.timeouts += 1
        return self.on_failure(task, failure) if self.on_failure is not None else failure

    def _process_results(self, tasks: list[Any]) -> Iterator[tuple[int, Any]]:
        """``(index, result)`` as the executor's workers finish them, surviving dead and hung
        workers (see the module docstring). Each worker reports which task it starts (its pid),
        so a task's time limit counts from its start and a dead worker's task is known; a crash
        whose task cannot be told (its start not yet reported) has its in-flight tasks run one
        at a time until it can."""
        import queue as queue_mod

        queue = collections.deque(range(len(tasks)))
        suspects: collections.deque[int] = collections.deque()
        crashes: dict[int, int] = {}
        timeouts: dict[int, int] = {}
        pending: dict[Any, int] = {}
        started: dict[int, tuple[int, float]] = {}  # task -> (worker pid, start)
        codes_seen: dict[int, int] = {}  # task -> the last known exit code of its worker
        while queue or suspects or pending:
            room = (1 if suspects else self.workers) - len(pending)
            broken = False
            while room > 0 and (suspects or queue):
                src = suspects if suspects else queue
                i = src.popleft()
                try:
                    pending[self._pool.submit(_call, (i, tasks[i]))] = i
                except BrokenProcessPool:  # a worker died between tasks
                    src.appendleft(i)
                    broken = True
                    break
                room -= 1
            # the executor starts its processes on submission and forgets them once broken:
            # keep them, to read a dead worker's exit code
            self._procs.update(getattr(self._pool, "_processes", None) or {})
            done, _ = wait(list(pending), timeout=POLL_S, return_when=FIRST_COMPLETED)
            while True:
                try:
                    j, pid = self._started.get_nowait()
                except (queue_mod.Empty, OSError, ValueError):
                    break
                started[j] = (pid, time.monotonic())
            for f in done:
                try:
                    j, r = f.result()
                except BrokenProcessPool:
                    broken = True
                    continue
                pending.pop(f)
                started.pop(j, None)
                yield j, r
            now = time.monotonic()
            in_flight = list(pending.values())
            hung = [i for i in in_flight if self.task_timeout is not None and i in started
                    and now - started[i][1] > self.task_timeout]
            if not broken and not hung:
                continue
            codes = self._kill_workers()
            dead = {pid: c for pid, c in codes.items() if c is not None}
            self.faults.worker_deaths += max(len(dead), 1) if broken else len(hung)
            self.faults.exit_codes += [_exit_label(c) for c in dead.values()]
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = self._new_executor()
            self.faults.restarts += 1
            pending.clear()
            culprits = {i for i in in_flight if i in started and started[i][0] in dead}
            unknown = broken and not culprits
            for i in in_flight:
                code = dead.get(started[i][0]) if i in started else None
                started.pop(i, None)
                if i in hung:
                    timeouts[i] = timeouts.get(i, 0) + 1
                    if timeouts[i] > 1:
                        yield i, self._give_up(tasks[i], TaskFailure(
                            "timeout", f"ran past {self.task_timeout:g} s",
                            timeouts[i] + crashes.get(i, 0)))
                        continue
                    self.faults.retries += 1
                    queue.appendleft(i)
                elif i in culprits or (unknown and len(in_flight) == 1):
                    crashes[i] = crashes.get(i, 0) + 1
                    code = code if code is not None else next(iter(dead.values()), None)
                    if code is not None:
                        codes_seen[i] = code
                    if crashes[i] > self.max_retries:
                        label = _exit_label(codes_seen.get(i))
                        yield i, self._give_up(tasks[i], TaskFailure(
                            "crashed", f"worker {label}", crashes[i] + timeouts.get(i, 0)))
                        continue
                    self.faults.retries += 1
                    queue.appendleft(i)
                elif unknown:  # several were in flight, none known to have died: one at a time
                    self.faults.retries += 1
                    suspects.append(i)
                else:  # innocent: in flight beside the one that died or hung
                    queue.appendleft(i)

    def _ray_results(self, tasks: list[Any]) -> Iterator[tuple[int, Any]]:
        """``(index, result)`` as Ray actors finish them, one task in flight per actor; a dead
        actor (``RayActorError``) or one past the time limit is replaced by a new one and its
        task retried (see the module docstring)."""
        ray = import_ray()
        from ray.exceptions import RayActorError

        queue = collections.deque(range(len(tasks)))
        crashes: dict[int, int] = {}
        timeouts: dict[int, int] = {}
        pending: dict[Any, tuple[int, int, float]] = {}  # ref -> (task, actor slot, start)
        free = list(range(len(self._actors)))
        while queue or pending:
            while free and queue:
                slot, i = free.pop(0), queue.popleft()
                ref = self._actors[slot].run.remote((i, tasks[i]))
                pending[ref] = (i, slot, time.monotonic())
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
            lost: list[tuple[int, int, str]] = []  # (task, slot, why)
            for ref in ready:
                i, slot, _t0 = pending.pop(ref)
                try:
                    j, r = ray.get(ref)
                except RayActorError:
                    lost.append((i, slot, "crashed"))
                    continue
                free.append(slot)
                yield j, r
            if self.task_timeout is not None:
                for ref, (i, slot, t0) in list(pending.items()):
                    if time.monotonic() - t0 > self.task_timeout:
                        pending.pop(ref)
                        ray.kill(self._actors[slot])
                        lost.append((i, slot, "timeout"))
            for i, slot, why in lost:
                self.faults.worker_deaths += 1
                self.faults.exit_codes.append("actor died" if why == "crashed" else "killed")
                self._actors[slot] = self._new_actor()
                self.faults.restarts += 1
                free.append(slot)
                count = crashes if why == "crashed" else timeouts
                count[i] = count.get(i, 0) + 1
                limit = self.max_retries if why == "crashed" else 1
                if count[i] > limit:
                    detail = ("worker actor died" if why == "crashed"
                              else f"ran past {self.task_timeout:g} s")
                    yield i, self._give_up(tasks[i], TaskFailure(why, detail, count[i]))
                else:
                    self.faults.retries += 1
                    queue.appendleft(i)

    def imap(self, tasks: Sequence[T] | Iterable[T], label: str | None = None, unit: str = "task",
             interval: float = 10.0, summarize: Callable[[list[R]], str] | None = None
             ) -> Iterator[tuple[int, R]]:
        """Yield ``(task_index, fn(task))`` for every task, as they finish (a given-up task's
        ``on_failure`` result in its place).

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
            results = self._process_results(tasks)
        for i, r in results:
            if prog is not None:
                done.append(r)
                prog.update(1, (summarize(done) if summarize else "") + self.faults.line())
            yield i, r


def pool_options(base: Any) -> dict[str, Any]:
    """The :class:`WorkerPool` keyword arguments the ``base`` section sets (backend, Ray address,
    task time limit and retries)."""
    return {"backend": base.backend, "ray_address": base.ray_address,
            "task_timeout": base.task_timeout_s, "max_retries": base.task_retries}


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
    task_timeout: float | None = None,
    max_retries: int = 2,
    on_failure: Callable[[T, TaskFailure], R] | None = None,
) -> Iterator[tuple[int, R]]:
    """One batch on a fresh :class:`WorkerPool`: yield ``(task_index, fn(task))`` as they finish."""
    tasks = list(tasks)
    with WorkerPool(fn, min(workers, max(len(tasks), 1)), initializer, initargs, backend,
                    ray_address, task_timeout, max_retries, on_failure) as pool:
        yield from pool.imap(tasks, label=label, unit=unit, interval=interval,
                             summarize=summarize)
