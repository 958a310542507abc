"""One metrics JSON from an evaluation's episode rows, finished or not.

An evaluation writes every episode's row to ``<setting>/rows.jsonl`` as it finishes, so the rows of
one stopped by a device call's time limit are still there when its stage JSON
(``scripts/paper_slice.py``) is not. This summarizes them: the episodes and categories covered,
the per-part medians, the failure counts, the pooled success with intervals clustered by
instance, and, given another evaluation's rows (``--reference``), the paired difference on the
episodes both ran and the reference's own success on those episodes. With ``--log`` (the
evaluation's progress lines) it adds the last progress line's count, rate and elapsed time.
Usage (from the repository root)::

    python scripts/rows_summary.py OUT.json ROWS.jsonl [--reference ROWS.jsonl] [--log LOG]
        [--deltas 0.01 ...] [--what TEXT]
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

#: Per-episode timing columns of a row (ms, but ``wall_s``), reported as medians.
TIMINGS = ("wall_s", "predict_ms", "retrieval_ms", "refine_total_ms", "generate_ms")
#: Columns of a row holding dicts of part timings (ms), reported as per-part medians.
PART_TIMINGS = ("retrieval_parts_ms", "refine_parts_ms")
_PROGRESS = re.compile(r"(\d+)/(\d+) \(\d+%\) ([\d.]+) episode/s, elapsed ([\d.]+)(s|min|h)")


def read_rows(path: Path) -> pd.DataFrame:
    """The episode rows of ``path`` (its fingerprint header line skipped)."""
    rows = []
    for i, line in enumerate(Path(path).read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            raise SystemExit(f"rows_summary: {path}, line {i}: not JSON ({e})") from e
        if "episode_id" in row:
            rows.append(row)
        elif set(row) != {"fingerprint"}:
            raise SystemExit(f"rows_summary: {path}, line {i}: expected an episode row "
                             f"(with episode_id) or the fingerprint header, got keys {sorted(row)}")
    if not rows:
        raise SystemExit(f"rows_summary: {path}: no episode rows")
    return pd.DataFrame(rows)


def last_progress(log: str) -> dict[str, Any] | None:
    """The last evaluation progress line of ``log``: done, total, rate and elapsed seconds."""
    hits = _PROGRESS.findall(log)
    if not hits:
        return None
    done, total, rate, elapsed, unit = hits[-1]
    scale = {"s": 1.0, "min": 60.0, "h": 3600.0}[unit]
    return {"done": int(done), "total": int(total), "episodes_per_s": float(rate),
            "elapsed_s": round(float(elapsed) * scale, 1)}


def _medians(rows: pd.DataFrame) -> dict[str, Any]:
    out: dict[str, Any] = {c: round(float(rows[c].median()), 2) for c in TIMINGS if c in rows}
    for col in PART_TIMINGS:
        if col in rows:
            parts = pd.DataFrame([p for p in rows[col] if isinstance(p, dict)])
            if len(parts):
                out[col] = {k: round(float(parts[k].median()), 2) for k in sorted(parts)}
    return out


def summarize(rows: pd.DataFrame, reference: pd.DataFrame | None = None,
              deltas: tuple[float, ...] = (0.01,), n_boot: int = 1000) -> dict[str, Any]:
    """The summary of ``rows`` (module docstring); ``reference`` adds the paired comparison."""
    from robmrag.evaluate.metrics import paired_difference, pooled

    out: dict[str, Any] = {
        "n_episodes": int(len(rows)),
        "methods": sorted(rows["method"].unique()) if "method" in rows else [],
        "episodes_per_category": {str(k): int(v) for k, v in
                                  rows.category.value_counts().sort_index().items()},
        "failures": {str(k): int(v) for k, v in
                     rows.failure.fillna("none").value_counts().sort_index().items()},
        "median_timings": _medians(rows),
        "deltas": {},
    }
    if "parse_ok" in rows:
        out["parse_rate"] = float(np.mean(rows.parse_ok.fillna(False).astype(bool)))
    shared = None if reference is None else reference[reference.episode_id.isin(rows.episode_id)]
    for d in deltas:
        entry: dict[str, Any] = {"pooled": pooled(rows, d, n_boot=n_boot)}
        if shared is not None:
            entry["reference_pooled_same_episodes"] = pooled(shared, d, n_boot=n_boot)
            entry["paired_minus_reference"] = paired_difference(rows, reference, d, n_boot=n_boot)
        out["deltas"][f"{d:g}"] = entry
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("rows", type=Path)
    ap.add_argument("--reference", type=Path, help="another evaluation's rows.jsonl to pair with")
    ap.add_argument("--log", type=Path, help="the evaluation's progress log")
    ap.add_argument("--deltas", type=float, nargs="+", default=[0.01])
    ap.add_argument("--what", default="")
    args = ap.parse_args(argv)
    rows = read_rows(args.rows)
    reference = read_rows(args.reference) if args.reference else None
    summary = {"what": args.what, "rows": str(args.rows),
               **({"reference": str(args.reference)} if args.reference else {}),
               **summarize(rows, reference, tuple(args.deltas))}
    if args.log:
        summary["progress"] = last_progress(args.log.read_text(errors="replace"))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2) + "\n")
    print(f"rows_summary: {len(rows)} episodes -> {args.out}")


if __name__ == "__main__":
    main()
