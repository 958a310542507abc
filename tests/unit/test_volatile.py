"""Run-to-run variation stays out of DVC's hashes (robmrag/volatile.py and .dvcignore)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pathspec import PathSpec
from pathspec.patterns import GitWildMatchPattern

from robmrag.volatile import (
    DVCIGNORE_PATTERNS,
    read_log_csv,
    timings_path,
    write_json_with_timings,
    write_log_csv,
)

ROOT = Path(__file__).resolve().parents[2]


def _dvcignore() -> PathSpec:
    return PathSpec.from_lines(GitWildMatchPattern, (ROOT / ".dvcignore").read_text().splitlines())


def test_timings_path_names_a_sidecar() -> None:
    assert timings_path("data/pretrain/seed0/log.csv") == Path("data/pretrain/seed0/log.timings.csv")
    assert timings_path(Path("kb/features.json")) == Path("kb/features.timings.json")
    assert timings_path("d/log_adapter_noref.csv").name == "log_adapter_noref.timings.csv"


def test_dvcignore_lists_the_rule_and_matches_only_volatile_files() -> None:
    lines = {ln.strip() for ln in (ROOT / ".dvcignore").read_text().splitlines()}
    assert set(DVCIGNORE_PATTERNS) <= lines
    spec = _dvcignore()
    for volatile in ("data/kb/trials.jsonl", "data/testset/trials.jsonl",
                     str(timings_path("data/pretrain/seed1/log.csv")),
                     str(timings_path("data/finetune/seed0/log_adapter_noref.csv")),
                     str(timings_path("data/kb/features.json"))):
        assert spec.match_file(volatile), volatile
    for result in ("data/kb/features.json", "data/kb/index.parquet", "data/pretrain/seed0/log.csv",
                   "data/testset/episodes.jsonl", "data/evaluate/all/seed0/rows.jsonl",
                   "data/learned/where2act/seed0/model.pt", "data/kb/features/image_obs.npy"):
        assert not spec.match_file(result), result


def test_log_csv_is_the_same_bytes_whatever_the_wall_times(tmp_path: Path) -> None:
    rows = [{"step": i, "loss": 1.0 / (i + 1), "lr": 1e-3, "seconds": 0.1 * i} for i in range(4)]
    slow = [{**r, "seconds": r["seconds"] * 7 + 0.3} for r in rows]
    a, b = write_log_csv(rows, tmp_path / "a" / "log.csv"), write_log_csv(slow, tmp_path / "b" / "log.csv")
    assert a.read_bytes() == b.read_bytes()
    assert a.read_text().splitlines()[0] == "step,loss,lr"
    assert timings_path(a).read_text() != timings_path(b).read_text()
    back = read_log_csv(b)
    assert list(back.columns) == ["step", "loss", "lr", "seconds"]
    assert back.seconds.tolist() == pytest.approx([r["seconds"] for r in slow])
    timings_path(a).unlink()  # a checkout restores the log, not its sidecar
    assert list(read_log_csv(a).columns) == ["step", "loss", "lr"]


def test_log_without_timing_columns_has_no_sidecar(tmp_path: Path) -> None:
    p = write_log_csv([{"step": 0, "loss": 1.0}], tmp_path / "log.csv")
    assert not timings_path(p).exists() and p.read_text().startswith("step,loss")


def test_a_later_log_without_timings_removes_the_old_sidecar(tmp_path: Path) -> None:
    p = write_log_csv([{"step": 0, "loss": 1.0, "seconds": 0.5}], tmp_path / "log.csv")
    assert timings_path(p).is_file()
    write_log_csv([{"step": 0, "loss": 2.0}], p)
    assert not timings_path(p).exists()
    assert list(read_log_csv(p).columns) == ["step", "loss"]


def test_timings_without_a_step_column_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"log\.csv.*'step'"):
        write_log_csv([{"loss": 1.0, "seconds": 0.5}], tmp_path / "log.csv")


def test_json_timings_go_to_the_sidecar(tmp_path: Path) -> None:
    info = {"n": 3, "arrays": {"x": [1, 2]}, "timings_s": {"load": 0.25}}
    p = write_json_with_timings(info, tmp_path / "features.json", ("timings_s",))
    assert json.loads(p.read_text()) == {"n": 3, "arrays": {"x": [1, 2]}}
    assert json.loads(timings_path(p).read_text()) == {"timings_s": {"load": 0.25}}
    again = write_json_with_timings({**info, "timings_s": {"load": 9.0}}, tmp_path / "f2.json",
                                    ("timings_s",))
    assert again.read_bytes() == p.read_bytes()
