"""scripts/bench_service_generate.py on CPU: every answer served once, at each replica count."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.scripts import ROOT, load_script

bench = load_script("bench_service_generate")


def test_every_replica_count_serves_every_answer_once(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    # a subprocess: the service and the pool spawn processes that import the script as __main__
    p = subprocess.run([sys.executable, "scripts/bench_service_generate.py", str(out),
                        "--untrained-size", "xs", "--params", "profiles/tiny.yaml",
                        "--workers", "2", "--requests", "2", "--replicas", "1", "2",
                        "--inprocess-repeats", "1"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(out.read_text())
    assert res["checkpoint"].startswith("UNTRAINED embedded xs")
    assert set(res["replicas"]) == {"1", "2"}
    for n, run in res["replicas"].items():
        assert run["replicas"] == int(n) and run["answers_per_s"] > 0
        per = run["items_per_replica"]
        # 2 workers x 2 answers; each copy's warm-up answer is left out
        assert len(per) == int(n) and sum(per) == 2 * 2, (n, per)
        assert run["generate"]["items"] == sum(per)
        assert 1 <= run["generate"]["batch_size_max"] <= 2  # never more than the workers
        by_size = run["call_ms_median_by_batch_size"]
        assert set(by_size) <= {"1", "2"} and all(ms > 0 for ms in by_size.values())
        assert 0 < run["wall_s_max"] <= run["window_s"]
    # the same part in process, at every batch size a copy reached, timed after each count (so
    # that a run stopped during a later count keeps the figures of the earlier ones)
    assert p.stdout.count("in process:") == 2, p.stdout
    reached = {k for run in res["replicas"].values() for k in run["call_ms_median_by_batch_size"]}
    inproc = res["inprocess"]
    assert set(inproc["call_ms_median_by_batch_size"]) == reached and inproc["repeats"] == 1
    assert all(ms > 0 for ms in inproc["call_ms_median_by_batch_size"].values())


def test_call_times_by_batch_size_are_medians_per_size() -> None:
    got = bench.call_ms_by_batch_size([1, 3, 1, 1, 3], [0.1, 0.5, 0.3, 0.2, 0.7])
    assert got == {"1": 200.0, "3": 600.0}


def test_served_samples_leave_out_each_copys_warm_up() -> None:
    class Copy:
        def __init__(self, sizes: list[int], call_s: list[float]) -> None:
            waits = [0.0] * sum(sizes)
            self.smp = {"generate": {"sizes": sizes, "call_s": call_s, "wait_s": waits,
                                     "max_batch": 16, "max_wait_s": 0.005}}

        def samples(self) -> dict:
            return self.smp

    a, b = Copy([1, 2, 3], [9.0, 0.2, 0.3]), Copy([1, 4], [8.0, 0.4])
    got, items = bench.served_samples([a, b], [1, 1])
    assert got["sizes"] == [2, 3, 4] and got["call_s"] == [0.2, 0.3, 0.4]
    assert len(got["wait_s"]) == 9 and got["max_batch"] == 16
    assert items == [5, 4]


def test_an_adapter_is_refused_on_an_untrained_model(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "scripts/bench_service_generate.py",
                        str(tmp_path / "b.json"), "--untrained-size", "xs", "--adapter",
                        str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode != 0 and "--adapter goes with --checkpoint" in p.stderr
