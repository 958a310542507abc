"""scripts/bench_service.py on CPU: the in-worker path, the one service and its replicas."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.scripts import ROOT


def test_every_replica_count_is_timed_and_every_query_is_served_once(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    # a subprocess: its pools spawn workers that import the script as __main__'s module
    p = subprocess.run([sys.executable, "scripts/bench_service.py", str(out), "--params",
                        "profiles/tiny.yaml", "--workers", "2", "--queries", "2",
                        "--replicas", "1", "2"], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(out.read_text())
    assert res["in_worker"]["queries_per_s"] > 0
    assert res["service"] == res["service_replicas"]["1"]
    for n, run in res["service_replicas"].items():
        assert run["replicas"] == int(n) and run["queries_per_s"] > 0
        for part in ("image", "dense"):
            per = run["items_per_replica"][part]
            # 2 workers x 2 queries, and one warm-up per copy
            assert len(per) == int(n) and sum(per) == 2 * 2 + int(n), (n, part, per)
            assert run["parts"][part]["items"] == sum(per)
