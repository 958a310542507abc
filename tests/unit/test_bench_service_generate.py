"""scripts/bench_service_generate.py on CPU: every answer served once, at each replica count."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.scripts import ROOT


def test_every_replica_count_serves_every_answer_once(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    # a subprocess: the service and the pool spawn processes that import the script as __main__
    p = subprocess.run([sys.executable, "scripts/bench_service_generate.py", str(out),
                        "--untrained-size", "xs", "--params", "profiles/tiny.yaml",
                        "--workers", "2", "--requests", "2", "--replicas", "1", "2"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(out.read_text())
    assert res["checkpoint"].startswith("UNTRAINED embedded xs")
    assert set(res["replicas"]) == {"1", "2"}
    for n, run in res["replicas"].items():
        assert run["replicas"] == int(n) and run["answers_per_s"] > 0
        per = run["items_per_replica"]
        # 2 workers x 2 answers, and one warm-up answer per copy
        assert len(per) == int(n) and sum(per) == 2 * 2 + int(n), (n, per)
        assert run["generate"]["items"] == sum(per)
        assert 1 <= run["generate"]["batch_size_max"] <= 2  # never more than the workers


def test_an_adapter_is_refused_on_an_untrained_model(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "scripts/bench_service_generate.py",
                        str(tmp_path / "b.json"), "--untrained-size", "xs", "--adapter",
                        str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode != 0 and "--adapter goes with --checkpoint" in p.stderr
