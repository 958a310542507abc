"""What varies from run to run when every result is the same, and where it is written.

Wall times and the order in which parallel workers finish differ between two runs that compute
identical results. If they sat in a stage's DVC outputs, every re-run would change the outputs'
hashes in ``dvc.lock`` and re-run every stage below, and two machines' ``dvc.lock`` could never be
compared. So the rule, kept here and in ``.dvcignore`` (:data:`DVCIGNORE_PATTERNS`, checked by a
test):

- a stage's resume log is ``trials.jsonl`` (rows in completion order, each with its wall time);
- wall times of a stage's products go to a sidecar named by :func:`timings_path`
  (``log.csv`` -> ``log.timings.csv``, ``features.json`` -> ``features.timings.json``).

DVC neither hashes nor caches such files: they stay in the working tree beside the outputs
(a resumed run reads its log; the reports read the sidecars), and a forced re-run that reproduces
every result leaves ``dvc.lock`` and the stages below it unchanged
(``tests/slow/test_pipeline_smoke.py``). Metrics and figures under ``reports/`` are not hashed for
the stages below either (``cache: false``, and no stage depends on a metrics file).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

#: The ``.dvcignore`` patterns that keep run-to-run variation out of DVC's hashes.
DVCIGNORE_PATTERNS = ("trials.jsonl", "*.timings.*")
#: Training-log columns that are wall times (written to the log's sidecar, not the log).
TIMING_COLUMNS = ("seconds",)


def timings_path(path: str | Path) -> Path:
    """The wall-time sidecar of ``path``: ``dir/log.csv`` -> ``dir/log.timings.csv``."""
    p = Path(path)
    return p.with_name(f"{p.stem}.timings{p.suffix}")


def write_log_csv(rows: Sequence[Mapping[str, Any]], path: str | Path,
                  timing_columns: Sequence[str] = TIMING_COLUMNS) -> Path:
    """Write log rows as CSV (the columns of the first row) with the wall-time columns moved
    to :func:`timings_path` (``step`` + those columns), so the log itself is reproducible. A
    log without wall-time columns removes the sidecar of an earlier log at the same path.

    Raises:
        ValueError: Wall-time columns but no ``step`` column to join them back on.

    Returns:
        The log's path.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    columns = list(rows[0]) if rows else ["step"]
    timed = [c for c in columns if c in timing_columns]
    if timed and "step" not in columns:
        raise ValueError(f"{p}: a log with wall-time columns {timed} needs a 'step' column "
                         f"to join them back on; its columns: {columns}")
    _write_csv(p, [c for c in columns if c not in timed], rows)
    side = timings_path(p)
    if timed:
        _write_csv(side, ["step", *timed], rows)
    else:
        side.unlink(missing_ok=True)
    return p


def _write_csv(path: Path, columns: list[str], rows: Sequence[Mapping[str, Any]]) -> None:
    with path.open("w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        wr.writeheader()
        wr.writerows(rows)


def read_log_csv(path: str | Path):  # type: ignore[no-untyped-def]
    """A log written by :func:`write_log_csv` as a DataFrame, its wall-time columns joined back
    from the sidecar where it exists (DVC does not restore sidecars on checkout)."""
    import pandas as pd

    p = Path(path)
    log = pd.read_csv(p)
    side = timings_path(p)
    if side.is_file():
        log = log.merge(pd.read_csv(side), on="step", how="left")
    return log


def write_json_with_timings(info: Mapping[str, Any], path: str | Path,
                            timing_keys: Sequence[str]) -> Path:
    """Write ``info`` as sorted, indented JSON without its ``timing_keys``, which go to
    :func:`timings_path` of ``path``. Returns the JSON's path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    kept = {k: v for k, v in info.items() if k not in timing_keys}
    p.write_text(json.dumps(kept, indent=2, sort_keys=True) + "\n")
    timed = {k: info[k] for k in timing_keys if k in info}
    if timed:
        timings_path(p).write_text(json.dumps(timed, indent=2, sort_keys=True) + "\n")
    return p
