"""scripts/compare_runs.py: what counts as a reproduced result."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from tests.scripts import load_script

compare_runs = load_script("compare_runs")


def test_json_differences_set_wall_times_aside_and_keep_results() -> None:
    old = {"seconds": {"train": 60.1}, "loss_final": 0.5, "rows": [{"wall_s": 1.0, "ok": True}],
           "build": {"trial_s_mean": 0.4}, "rate": float("nan")}
    new = {"seconds": {"train": 71.9}, "loss_final": 0.5, "rows": [{"wall_s": 2.0, "ok": False}],
           "build": {"trial_s_mean": 0.5}, "rate": float("nan")}
    results, n_timing = compare_runs.json_differences(old, new)
    assert results == ["/rows[0]/ok: True -> False"] and n_timing == 3
    assert compare_runs.json_differences(old, old) == ([], 0)


def test_rows_equal_ignores_order_wall_times_and_fingerprints() -> None:
    a = [{"episode_id": "e1", "success@0.01": True, "wall_s": 0.3, "fingerprint": "aa",
          "refine_parts_ms": {"render": 12.0}},
         {"episode_id": "e2", "success@0.01": False, "wall_s": 0.2, "fingerprint": "aa"}]
    b = [{**a[1], "wall_s": 9.0, "fingerprint": "bb"},
         {**a[0], "refine_parts_ms": {"render": 30.0}, "fingerprint": "bb"}]
    text = lambda rows: "\n".join(json.dumps(r) for r in rows) + "\n"  # noqa: E731
    assert compare_runs.rows_equal(text(a), text(b))
    assert not compare_runs.rows_equal(text(a), text([{**b[0], "success@0.01": True}, b[1]]))
    assert not compare_runs.rows_equal(text(a), text(a[:1]))


def test_csv_differences_name_the_cell_outside_timing_columns() -> None:
    old = "method,ASR %,s/episode\nfull,42.5,1.76\nk-0,40.0,1.70\n"
    assert compare_runs.csv_differences(old, old.replace("1.76", "2.05")) == []
    assert compare_runs.csv_differences(old, old.replace("40.0", "37.5")) == [
        "row 2, ASR %: 40.0 -> 37.5"]
    assert compare_runs.csv_differences(old, old + "k-2,1.0,1.0\n")[0].startswith("header or shape")


def _cache_put(cache: Path, data: bytes, suffix: str = "") -> str:
    """Store ``data`` as DVC does (a directory's listing as ``<md5>.dir``); its cache key."""
    md5 = hashlib.md5(data).hexdigest() + suffix
    f = cache / "files" / "md5" / md5[:2] / md5[2:]
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_bytes(data)
    return md5


def test_compare_outputs_reads_the_old_run_from_the_dvc_cache(tmp_path: Path) -> None:
    cache, root = tmp_path / "cache", tmp_path / "run"
    out = root / "data" / "stage"
    out.mkdir(parents=True)
    rows_old = json.dumps({"episode_id": "e1", "ok": True, "wall_s": 0.1}) + "\n"
    np.savez(tmp_path / "old.npz", x=np.arange(4), fingerprint=np.array("old"))
    files_old = {"rows.jsonl": rows_old.encode(), "model.pt": b"weights",
                 "samples.npz": (tmp_path / "old.npz").read_bytes(), "config.json": b"[1, 2]"}
    listing = [{"relpath": k, "md5": _cache_put(cache, v)} for k, v in files_old.items()]
    old_lock = {"stages": {"s": {"outs": [{"path": "data/stage", "md5": _cache_put(
        cache, json.dumps(listing).encode(), ".dir")}]}}}
    (out / "rows.jsonl").write_text(rows_old.replace("0.1", "0.7"))
    (out / "model.pt").write_bytes(b"weights")
    np.savez(out / "samples.npz", x=np.arange(4), fingerprint=np.array("new"))
    (out / "config.json").write_bytes(b"[2, 1]")
    new_lock = {"stages": {"s": {"outs": [{"path": "data/stage", "md5": "ff" * 16 + ".dir"}]}}}
    assert compare_runs.compare_outputs(old_lock, new_lock, cache, root) == {
        "data/stage/config.json": "other bytes"}
    np.savez(out / "samples.npz", x=np.arange(5), fingerprint=np.array("new"))
    (out / "rows.jsonl").write_text(rows_old.replace("true", "false"))
    found = compare_runs.compare_outputs(old_lock, new_lock, cache, root)
    assert found["data/stage/samples.npz"] == "other arrays"
    assert found["data/stage/rows.jsonl"].startswith("other rows")
    assert compare_runs.compare_outputs(old_lock, old_lock, cache, root) == {}
    # a file that only the new run wrote (read from the folder: the new listing is not cached)
    (out / "extra.json").write_text("{}")
    assert compare_runs.compare_outputs(old_lock, new_lock, cache, root)[
        "data/stage/extra.json"] == "only in this run"
    new_listing = [*listing, {"relpath": "extra.json", "md5": "00" * 16}]  # and from the cache
    cached_lock = {"stages": {"s": {"outs": [{"path": "data/stage", "md5": _cache_put(
        cache, json.dumps(new_listing).encode(), ".dir")}]}}}
    (out / "extra.json").unlink()
    assert compare_runs.compare_outputs(old_lock, cached_lock, cache, root)[
        "data/stage/extra.json"] == "only in this run"
