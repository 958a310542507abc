"""scripts/slice_summary.py: one metrics JSON from a GPU slice's call files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.scripts import load_script

slice_summary = load_script("slice_summary")

HW = {"cpu_count": 16, "cuda": True, "gpu": "NVIDIA H100 80GB HBM3"}


def _call(stages: dict, hardware: dict | None = None, **overrides: str) -> dict:
    return {"hardware": hardware or {"cpu_count": 16, "cuda": False},
            "overrides": overrides, "stages": stages}


def test_a_resumed_evaluation_sums_its_calls_and_says_so() -> None:
    calls = [_call({"assets": {"wall_s": 10.0, "instances": 1200},
                    "kb": {"wall_s": 150.0, "error": "TimeoutExpired"}}, HW, **{"a.b": "1"}),
             _call({"kb": {"wall_s": 60.5, "records": 3200},
                    "evaluate": {"wall_s": 100.0, "episodes": 1500}}, **{"c": "2"}),
             _call({"evaluate": {"wall_s": 40.0, "episodes": 2100,
                                 "timings": {"predict_ms": 300.0}}})]
    s = slice_summary.summarize(calls, "a slice")
    assert s["hardware"] == HW and s["overrides"] == {"a.b": "1", "c": "2"}
    kb = s["stages"]["kb"]
    # a later call's finished stage replaces the earlier call's error; both walls count
    assert kb["wall_s"] == 210.5 and kb["calls"] == 2 and kb["records"] == 3200
    ev = s["stages"]["evaluate"]
    assert ev["wall_s_per_call"] == {"call2": 100.0, "call3": 40.0}
    assert s["zero_shot_2100_wall_s"] == 140.0 and "over 2 calls" in s["zero_shot_wall_note"]
    assert s["zero_shot_per_part_ms_median"] == {"predict_ms": 300.0}
    assert kb["earlier_errors"] == ["TimeoutExpired"] and "error" not in kb
    assert "errors" not in s  # no stage's last call failed
    assert "all_2100_wall_s" not in s


def test_an_evaluation_of_one_call_and_the_command_line(tmp_path: Path) -> None:
    f = tmp_path / "call2.json"
    f.write_text(json.dumps(_call({"evaluate_all": {"wall_s": 300.0, "episodes": 2100}}, HW)))
    out = tmp_path / "out.json"
    assert slice_summary.main([str(out), str(f), "--what", "x"]) == 0
    s = json.loads(out.read_text())
    assert s["all_2100_wall_s"] == 300.0 and "in one call" in s["all_wall_note"]
    f.write_text(json.dumps(_call({"evaluate": {"wall_s": 5.0, "error": "RuntimeError: x"}})))
    assert slice_summary.main([str(out), str(f)]) == 0
    s = json.loads(out.read_text())
    assert s["errors"] == {"evaluate": "RuntimeError: x"} and "zero_shot_wall_note" not in s
    with pytest.raises(SystemExit, match="no such call file"):
        slice_summary.main([str(out), str(tmp_path / "missing.json")])
    with pytest.raises(ValueError, match="no call files"):
        slice_summary.summarize([])
