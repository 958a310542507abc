"""The ``baseline@<method>`` stages: a registered baseline on Table 1's test episodes.

Each stage evaluates one method of ``baselines.methods`` (:mod:`robmrag.methods`) on the frozen
test episodes (or the seeded subset ``baselines.episodes_per_category``; the same subset for
every baseline) through :func:`robmrag.evaluate.runner.evaluate`: one row per episode, failures
included, resumable. A trained baseline runs once per training seed. Writes
``data/baselines/<method>[/seed<s>]/rows.jsonl``, ``data/baselines/<method>/summary.json`` (what
it is, what it stands in for and how it differs, its setting) and
``reports/metrics/baseline_<method>.json``; the ``report`` stage puts it in Table 1.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from robmrag.config import testset_dir
from robmrag.evaluate.method import MethodSpec
from robmrag.evaluate.metrics import pooled, summarize
from robmrag.evaluate.runner import evaluate, load_episodes


@dataclass
class BaselineResult:
    """What the stage produced.

    Attributes:
        summary: What ran (method, its description, setting, subset, seeds).
        rows: One row per episode (per seed for a trained baseline).
        pooled: Seen / unseen / all pooled ASR at the smallest delta (the first seed's).
        metrics_path: The metrics JSON.
    """

    summary: dict
    rows: pd.DataFrame
    pooled: pd.DataFrame
    metrics_path: Path


def baseline_dir(P: Any, name: str) -> Path:
    """``<data_dir>/baselines/<name>``."""
    return Path(P.base.data_dir) / "baselines" / name


def run_baseline(P: Any, name: str) -> BaselineResult:
    """Evaluate one baseline and write its rows, summary and metrics."""
    from robmrag.methods import get_method, method_fingerprint
    from robmrag.report.rows import seed_dir
    from robmrag.stages.ablate import subset_episodes
    from robmrag.stages.evaluate import seeded_summary

    B = P.baselines
    if name not in B.methods:
        raise ValueError(f"baseline {name!r} is not in baselines.methods {list(B.methods)}")
    entry = get_method(name)
    out = baseline_dir(P, name)
    out.mkdir(parents=True, exist_ok=True)
    eps = subset_episodes(load_episodes(testset_dir(P)), B.episodes_per_category, B.subset_seed)
    seeds: list[int | None] = ([int(s) for s in P.base.train_seeds] if entry.trained
                               else [None])
    setting = "trained" if entry.trained else "zero_shot"
    parts = []
    for s in seeds:
        spec = MethodSpec(name=name, method=name, options=dict(B.options.get(name, {})), seed=s)
        where = out if s is None else seed_dir(out, s)
        r = evaluate(P, spec, eps, where, setting, workers=B.workers,
                     extra_fingerprint=f"baseline:{method_fingerprint(P, spec, s)}")
        parts.append(r if s is None else r.assign(train_seed=s))
    rows = pd.concat(parts, ignore_index=True)
    summary = {
        "method": name, "summary": entry.summary, "stands_in_for": entry.stands_in_for,
        "differs": entry.differs, "setting": setting, "trained": entry.trained,
        "train_seeds": [s for s in seeds if s is not None],
        "episodes_per_category": B.episodes_per_category, "subset_seed": B.subset_seed,
        "n_episodes": int(len(parts[0])), "profile": P.base.profile,
        "options": dict(B.options.get(name, {})),
        "backends": rows.backends.iloc[0] if "backends" in rows and len(rows) else {},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True,
                                                 default=str) + "\n")
    metrics = dict(summary)
    if seeds == [None]:
        metrics.update(summarize(rows, P.rollout.deltas, n_boot=B.n_boot))
    else:
        metrics.update(seeded_summary(parts, seeds, P.rollout.deltas, B.n_boot))
    mpath = P.base.reports / "metrics" / f"baseline_{name}.json"
    mpath.parent.mkdir(parents=True, exist_ok=True)
    mpath.write_text(json.dumps(metrics, indent=2, sort_keys=True, default=str) + "\n")
    pool = pd.DataFrame(pooled(parts[0], min(P.rollout.deltas), n_boot=B.n_boot)).T
    return BaselineResult(summary, rows, pool, mpath)
