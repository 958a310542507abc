"""scripts/rows_summary.py: the metrics of an evaluation's rows, finished or not."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.scripts import load_script

rows_summary = load_script("rows_summary")


def _row(i: int, ok: bool, category: str = "Door", **extra) -> dict:
    return {"episode_id": f"{category}/pg{i % 3:04d}/t{i:04d}", "category": category,
            "instance_id": f"pg{i % 3:04d}", "method": "m", "success@0.01": ok,
            "failure": None if ok else "slipped", "wall_s": 1.0 + i, "predict_ms": 10.0 * i,
            "retrieval_parts_ms": {"imd": float(i)}, **extra}


def _write(path: Path, rows: list[dict]) -> Path:
    path.write_text("\n".join([json.dumps({"fingerprint": "abc"})]
                              + [json.dumps(r) for r in rows]) + "\n")
    return path


def test_rows_are_summarized_and_paired_on_the_shared_episodes(tmp_path: Path) -> None:
    rows = [_row(i, i % 2 == 0, parse_ok=True) for i in range(6)]
    ref = [_row(i, True) for i in range(10)]  # the reference ran more episodes
    out = tmp_path / "s.json"
    log = tmp_path / "log"
    log.write_text("e: 3/10 (30%) 1.50 episode/s, elapsed 2s, ETA 5s\n"
                   "e: 6/10 (60%) 2.00 episode/s, elapsed 1.5min, ETA 2s | success 3/6\n")
    rows_summary.main([str(out), str(_write(tmp_path / "r.jsonl", rows)), "--reference",
                       str(_write(tmp_path / "ref.jsonl", ref)), "--log", str(log)])
    s = json.loads(out.read_text())
    assert s["n_episodes"] == 6 and s["episodes_per_category"] == {"Door": 6}
    assert s["failures"] == {"none": 3, "slipped": 3} and s["parse_rate"] == 1.0
    assert s["median_timings"]["wall_s"] == 3.5
    assert s["median_timings"]["retrieval_parts_ms"] == {"imd": 2.5}
    d = s["deltas"]["0.01"]
    assert d["pooled"]["all"]["sample_weighted"] == 0.5
    assert d["pooled"]["all"]["n_instances"] == 3
    assert d["reference_pooled_same_episodes"]["all"]["n"] == 6
    paired = d["paired_minus_reference"]
    assert paired["n_pairs"] == 6 and paired["diff"] == -50.0 and paired["worse"] == 3
    assert s["progress"] == {"done": 6, "total": 10, "episodes_per_s": 2.0, "elapsed_s": 90.0}


def test_a_line_that_is_not_a_row_is_an_error_naming_file_and_line(tmp_path: Path) -> None:
    bad = tmp_path / "r.jsonl"
    bad.write_text(json.dumps({"fingerprint": "abc"}) + "\n" + json.dumps({"what": 1}) + "\n")
    with pytest.raises(SystemExit, match=r"r.jsonl, line 2: expected an episode row"):
        rows_summary.read_rows(bad)
    bad.write_text("{not json\n")
    with pytest.raises(SystemExit, match=r"line 1: not JSON"):
        rows_summary.read_rows(bad)
