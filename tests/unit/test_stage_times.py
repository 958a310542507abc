"""scripts/stage_times.py: the wall-time breakdown of a repro from its executed notebooks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.scripts import load_script

stage_times = load_script("stage_times")


def _notebook(folder: Path, name: str, start: str, end: str, seconds: float) -> None:
    meta = {"papermill": {"start_time": start, "end_time": end, "duration": seconds}}
    (folder / f"{name}.ipynb").write_text(json.dumps({"metadata": meta, "cells": []}))


def test_minutes_are_summed_per_stage_and_kind_and_the_span_runs_first_start_to_last_end(
        tmp_path: Path) -> None:
    _notebook(tmp_path, "10_assets", "2026-01-01T00:00:00Z", "2026-01-01T00:01:00Z", 60)
    _notebook(tmp_path, "38_learn@where2act", "2026-01-01T00:01:00Z", "2026-01-01T00:11:00Z", 600)
    _notebook(tmp_path, "38_learn@flowbot3d", "2026-01-01T00:11:00Z", "2026-01-01T00:17:00Z", 360)
    _notebook(tmp_path, "50_ablate@k-0", "2026-01-01T00:20:00Z", "2026-01-01T00:22:00Z", 120)
    rows = stage_times.notebook_times(tmp_path)
    s = stage_times.summarize(rows, budget_min=45.0)
    assert s["minutes_per_stage"] == {"assets": 1.0, "learn": 16.0, "ablate": 2.0}
    assert s["minutes_per_kind"] == {"data": 1.0, "training": 16.0, "evaluation": 2.0}
    assert s["notebook_minutes_total"] == 19.0
    assert s["span_minutes"] == 22.0  # the 3-minute gap between notebooks counts
    assert s["budget_left_after_training_minutes"] == 29.0
    stage_times.figure(rows, s, tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 1000


def test_a_notebook_without_papermill_timings_or_of_an_unknown_stage_is_named(
        tmp_path: Path) -> None:
    (tmp_path / "10_assets.ipynb").write_text(json.dumps({"metadata": {}, "cells": []}))
    with pytest.raises(ValueError, match="10_assets.ipynb.*papermill"):
        stage_times.notebook_times(tmp_path)
    (tmp_path / "10_assets.ipynb").unlink()
    _notebook(tmp_path, "60_other", "2026-01-01T00:00:00Z", "2026-01-01T00:01:00Z", 60)
    with pytest.raises(ValueError, match="60_other.ipynb.*'other'"):
        stage_times.notebook_times(tmp_path)
    with pytest.raises(ValueError, match="no executed notebooks"):
        stage_times.notebook_times(tmp_path / "empty")
