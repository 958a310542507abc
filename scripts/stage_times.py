"""Where the wall time of a `dvc repro` goes, from its executed notebooks (papermill's own cell
timings), as a JSON file and a bar figure.

Every stage's executed notebook in ``reports/executed/`` carries papermill's start, end and
duration. This groups them by kind of work (the trained parts, the evaluations of the test set,
the rest), sums them, and gives the span from the first start to the last end (the repro's wall
time when the notebooks ran one after another, as `dvc repro` runs them), against a wall-time
budget (issue 14's 45 minutes on 2 cores).

    python scripts/stage_times.py reports/metrics/stage_times.json \
        --figure reports/figures/stage_times.png --budget-min 45
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
from pathlib import Path
from typing import Any

#: The kind of work of a stage (its notebook's name up to ``@``, without the number).
KINDS: dict[str, str] = {
    "assets": "data", "testset": "data", "kb": "data", "split": "data",
    "pretrain": "training", "finetune": "training", "learn": "training",
    "evaluate": "evaluation", "baseline": "evaluation", "ablate": "evaluation",
    "report": "report",
}


def _stage_of(name: str) -> str:
    """``38_learn@where2act`` -> ``learn``."""
    return name.split("_", 1)[1].split("@", 1)[0]


def _when(s: str) -> dt.datetime:
    return dt.datetime.fromisoformat(s.replace("Z", "+00:00"))


def notebook_times(executed: Path) -> list[dict[str, Any]]:
    """One row per executed notebook: its name, stage, kind, start, end and minutes.

    Raises:
        ValueError: a notebook without papermill's timing metadata (names the file) or of a
            stage that :data:`KINDS` does not know.
    """
    rows = []
    for f in sorted(executed.glob("*.ipynb")):
        pm = json.loads(f.read_text()).get("metadata", {}).get("papermill", {})
        if not all(pm.get(k) for k in ("start_time", "end_time", "duration")):
            raise ValueError(f"{f}: metadata.papermill lacks start_time, end_time or duration "
                             "(expected a notebook executed by papermill)")
        stage = _stage_of(f.stem)
        if stage not in KINDS:
            raise ValueError(f"{f}: stage {stage!r} is none of {sorted(KINDS)}")
        rows.append({"notebook": f.stem, "stage": stage, "kind": KINDS[stage],
                     "start": pm["start_time"], "end": pm["end_time"],
                     "minutes": round(float(pm["duration"]) / 60.0, 2)})
    if not rows:
        raise ValueError(f"{executed}: no executed notebooks (*.ipynb); run `dvc repro` first")
    return rows


def summarize(rows: list[dict[str, Any]], budget_min: float) -> dict[str, Any]:
    """Minutes per stage and per kind, their total, the span first start -> last end, and what
    is left of ``budget_min`` after the trained parts."""
    per_stage: dict[str, float] = {}
    per_kind: dict[str, float] = {}
    for r in rows:
        per_stage[r["stage"]] = per_stage.get(r["stage"], 0.0) + r["minutes"]
        per_kind[r["kind"]] = per_kind.get(r["kind"], 0.0) + r["minutes"]
    span = (max(_when(r["end"]) for r in rows)
            - min(_when(r["start"]) for r in rows)).total_seconds() / 60.0
    total = sum(per_kind.values())
    return {
        "notebooks": len(rows),
        "minutes_per_stage": {k: round(v, 1) for k, v in per_stage.items()},
        "minutes_per_kind": {k: round(v, 1) for k, v in per_kind.items()},
        "notebook_minutes_total": round(total, 1),
        "span_minutes": round(span, 1),
        "budget_minutes": budget_min,
        "budget_left_after_training_minutes": round(budget_min - per_kind.get("training", 0.0), 1),
    }


def figure(rows: list[dict[str, Any]], summary: dict[str, Any], path: Path) -> None:
    """Stacked bars: the whole repro by kind of work, then each kind by stage; the budget
    (of the whole repro) a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = ["data", "training", "evaluation", "report"]
    fig, ax = plt.subplots(figsize=(9, 4.2))
    left = 0.0
    for kind in kinds:  # the top bar: the whole repro, a segment per kind
        m = summary["minutes_per_kind"].get(kind, 0.0)
        ax.barh(len(kinds), m, left=left, color="0.6", edgecolor="white")
        if m >= 2.0:
            ax.text(left + m / 2, len(kinds), f"{kind}\n{m:.1f}", ha="center", va="center",
                    fontsize=7)
        left += m
    for i, kind in enumerate(kinds):
        left = 0.0
        stages = [(s, m) for s, m in summary["minutes_per_stage"].items() if KINDS[s] == kind]
        for s, m in sorted(stages, key=lambda x: -x[1]):
            ax.barh(i, m, left=left, edgecolor="white")
            if m >= 2.0:
                ax.text(left + m / 2, i, f"{s}\n{m:.1f}", ha="center", va="center", fontsize=7)
            left += m
    ax.axvline(summary["budget_minutes"], color="crimson", ls="--",
               label=f"budget {summary['budget_minutes']:g} min (whole repro)")
    ax.set_yticks(range(len(kinds) + 1), [*kinds, "whole repro"])
    ax.set_xlabel("notebook minutes")
    ax.set_title(f"dvc repro: {summary['notebook_minutes_total']:.1f} notebook minutes over "
                 f"{summary['notebooks']} stages, {summary['span_minutes']:.1f} min first start "
                 "to last end", fontsize=9)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--executed", type=Path, default=Path("reports/executed"))
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--budget-min", type=float, default=45.0)
    args = ap.parse_args(argv)
    rows = notebook_times(args.executed)
    summary = summarize(rows, args.budget_min)
    res = {"what": "papermill durations of the executed notebooks of the last dvc repro "
                   f"({args.executed})", "cpu_count": os.cpu_count(),
           "processor": platform.processor() or platform.machine(), **summary,
           "per_notebook": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    if args.figure:
        figure(rows, summary, args.figure)
    print(json.dumps({k: v for k, v in summary.items()}, indent=1))


if __name__ == "__main__":
    main()
