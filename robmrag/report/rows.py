"""Reading the rows the evaluating stages wrote (what the report stage reads; no simulation,
no model): one run, or one per training seed.

- ``data/evaluate/<setting>[/seed<s>]/rows.jsonl`` (:func:`load_setting_rows`);
- ``data/ablate/<item>[/seed<s>]/rows.jsonl`` and ``data/baselines/<method>[/seed<s>]/`` (their
  ``summary.json`` beside), :func:`load_runs`.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd


def read_rows(path: str | Path) -> pd.DataFrame:
    """Episode rows of a ``rows.jsonl`` (header lines without ``episode_id`` are skipped)."""
    p = Path(path)
    if not p.exists():
        return pd.DataFrame()
    recs = []
    for line in p.read_text().splitlines():
        if not line.strip():
            continue
        try:
            r = json.loads(line)
        except json.JSONDecodeError:  # a line cut by a crash
            continue
        if "episode_id" in r:
            recs.append(r)
    return pd.DataFrame(recs)


def seed_dir(root: str | Path, seed: int) -> Path:
    """``<root>/seed<seed>`` (one run of a trained setting)."""
    return Path(root) / f"seed{int(seed)}"


def load_runs(folder: str | Path) -> pd.DataFrame:
    """A run's rows: ``rows.jsonl``, or one ``seed<s>/rows.jsonl`` per training seed (with a
    ``train_seed`` column)."""
    f = Path(folder)
    seeded = sorted(f.glob("seed*/rows.jsonl"), key=lambda p: int(p.parent.name[4:]))
    parts = [read_rows(p).assign(train_seed=int(p.parent.name[4:])) for p in seeded]
    parts = [p for p in parts if len(p)]
    if parts:
        return pd.concat(parts, ignore_index=True)
    return read_rows(f / "rows.jsonl")


def rows_path(data_dir: str | Path, setting: str, seed: int | None) -> Path:
    """``<data_dir>/evaluate/<setting>[/seed<s>]/rows.jsonl``."""
    base = Path(data_dir) / "evaluate" / setting
    return (base if seed is None else seed_dir(base, seed)) / "rows.jsonl"


def load_setting_rows(data_dir: str | Path, setting: str) -> pd.DataFrame:
    """Every row of a Table 1 setting: one run, or one per training seed."""
    return load_runs(Path(data_dir) / "evaluate" / setting)


def load_baseline(data_dir: str | Path, name: str) -> tuple[dict, pd.DataFrame]:
    """``(summary, rows)`` of a baseline that ran (``({}, empty)`` if it has not)."""
    f = Path(data_dir) / "baselines" / name
    sp = f / "summary.json"
    return (json.loads(sp.read_text()) if sp.is_file() else {}), load_runs(f)
