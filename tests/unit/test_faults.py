"""The worker pool survives its workers: killed, crashed and hung tasks, on both backends."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from robmrag.parallel import TaskFailure, WorkerPool

N_TASKS = 8
FAULTY = 3


def _faulty(task: tuple[int, str, str]) -> int:
    """``i * i``; task ``FAULTY`` misbehaves once (or always) as its mode says."""
    i, mode, marker_dir = task
    if i == FAULTY and mode != "ok":
        marker = Path(marker_dir) / f"{mode}-{i}"
        once = mode.endswith("_once")
        if not once or not marker.exists():
            marker.touch()
            if mode.startswith("exit"):
                os._exit(139)  # as a native segfault ends a process
            if mode.startswith("sigkill"):
                os.kill(os.getpid(), signal.SIGKILL)
            if mode.startswith("hang"):
                time.sleep(120)
    time.sleep(0.05)
    return i * i


def _failed_row(task: tuple[int, str, str], f: TaskFailure) -> dict:
    return {"index": task[0], "failure": f.kind, "detail": f.detail, "attempts": f.attempts}


def _run(backend: str, mode: str, tmp: Path, timeout: float | None = 4.0) -> tuple[dict, object]:
    tasks = [(i, mode, str(tmp)) for i in range(N_TASKS)]
    got: dict[int, object] = {}
    with WorkerPool(_faulty, 2, backend=backend, task_timeout=timeout, max_retries=2,
                    on_failure=_failed_row) as pool:
        for i, r in pool.imap(tasks):
            assert i not in got, f"task {i} came back twice"
            got[i] = r
        faults = pool.faults
    assert sorted(got) == list(range(N_TASKS)), "a task was lost"
    return got, faults


@pytest.fixture(scope="module")
def ray_session():
    ray = pytest.importorskip("ray")
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, configure_logging=False,
                 runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(
                     p for p in __import__("sys").path if p)}})
    yield ray
    if started:
        ray.shutdown()


def _backends(request) -> str:
    backend = request.param
    if backend == "ray":
        request.getfixturevalue("ray_session")
    return backend


@pytest.fixture(params=["process", "ray"])
def backend(request) -> str:
    return _backends(request)


@pytest.mark.parametrize("mode", ["exit_once", "sigkill_once", "hang_once"])
def test_a_worker_lost_mid_task_is_replaced_and_the_task_retried(backend, mode, tmp_path) -> None:
    got, faults = _run(backend, mode, tmp_path)
    assert got == {i: i * i for i in range(N_TASKS)}  # what an undisturbed run gives
    assert faults.retries >= 1 and faults.worker_deaths >= 1 and faults.restarts >= 1
    assert faults.crashed == faults.timeouts == 0


def test_a_task_that_always_kills_its_worker_becomes_a_crashed_row(backend, tmp_path) -> None:
    got, faults = _run(backend, "exit_always", tmp_path)
    bad = got.pop(FAULTY)
    assert bad["failure"] == "crashed" and bad["attempts"] == 3, bad
    if backend == "process":
        assert "exit 139" in bad["detail"], bad
    assert got == {i: i * i for i in range(N_TASKS) if i != FAULTY}
    assert faults.crashed == 1 and faults.retries >= 2


def test_a_task_that_always_hangs_becomes_a_timeout_row(backend, tmp_path) -> None:
    got, faults = _run(backend, "hang_always", tmp_path, timeout=3.0)
    bad = got.pop(FAULTY)
    assert bad["failure"] == "timeout" and bad["attempts"] == 2, bad
    assert got == {i: i * i for i in range(N_TASKS) if i != FAULTY}
    assert faults.timeouts == 1


class _RacedProcess:
    """A worker process as the pool sees it while the executor's own thread reaps it: its exit
    code reads ``None`` for the first ``hidden`` looks, as after losing the ``waitpid`` race."""

    def __init__(self, pid: int, code: int, hidden: int) -> None:
        self.pid, self.code, self.hidden = pid, code, hidden
        self.kills = 0

    @property
    def exitcode(self) -> int | None:
        if self.hidden > 0:
            self.hidden -= 1
            return None
        return self.code

    def kill(self) -> None:
        self.kills += 1

    def join(self, timeout: float | None = None) -> None:
        pass


@pytest.mark.parametrize("hidden", [0, 1, 3])
def test_a_dead_workers_exit_code_survives_the_reaping_race(hidden) -> None:
    dead = _RacedProcess(11, 139, hidden)
    terminated = _RacedProcess(12, -signal.SIGTERM, 0)  # the executor ended it after the death
    pool = WorkerPool(_faulty, 2)
    pool._procs = {1: dead, 2: terminated}
    codes = pool._kill_workers()
    assert codes == {11: 139, 12: None}
    assert terminated.kills == 0 and pool._procs == {}


def test_a_worker_this_kill_ended_is_not_counted_as_dead_on_its_own() -> None:
    alive = _RacedProcess(21, -signal.SIGKILL, 1)  # alive at the first look, then killed by us
    pool = WorkerPool(_faulty, 2)
    pool._procs = {1: alive}
    assert pool._kill_workers() == {21: None} and alive.kills == 1
