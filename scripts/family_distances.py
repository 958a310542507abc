"""How close instances of different families come by shape parameters, per category.

The kb and split stages fail when a test instance has a KB instance closer than
``kb.twin_threshold`` by :func:`robmrag.assets.similarity.param_distance`. The disjoint split
keeps whole families out of the KB, so a test instance's nearest KB instance is always of another
family; this script shows, per category, how near the distance lets two families come:

- ``min_cross_family``: the smallest distance between two instances of different families (any
  splits), and the named parameters that contribute most to it
  (:func:`robmrag.assets.similarity.named_terms`: their mean is the distance);
- ``test_vs_kb_min`` / ``test_vs_kb_below``: each test instance's nearest KB candidate (every
  train instance, and the stand-ins under ``KB_DIR/standin_assets``) by the kb stage's rule
  (:func:`robmrag.assets.similarity.nearest`), its minimum and how many fall below the threshold
  (the kb stage compares with the instances its KB holds, all of them only in a large KB);
- ``min_cross_family_entry_mean``: the same minimum by the rule before it weighed named
  parameters equally (the mean over flattened entries, which let a long list outweigh the rest),
  for comparison.

Usage (from the repository root)::

    python scripts/family_distances.py OUT.json ASSETS_DIR [--kb KB_DIR] [--threshold 0.1]

``ASSETS_DIR`` is an assets stage's output (``index.csv`` and ``<Category>/<id>/meta.json``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from robmrag.assets.similarity import (
    flatten_params,
    named_terms,
    nearest,
    param_distance,
    parameter_ranges,
    parameter_terms,
)
from robmrag.kb.split_report import _params as asset_params  # the split report's reader


def entry_mean(a: Mapping[str, Any], b: Mapping[str, Any], ranges: Mapping[str, float]) -> float:
    """The rule before named parameters weighed the same: the mean over flattened entries."""
    terms = parameter_terms(a, b, ranges)
    return sum(terms.values()) / len(terms) if terms else math.nan


def category_report(instances: Mapping[str, dict[str, Any]], threshold: float) -> dict[str, Any]:
    """The report of one category; ``instances``: key -> {params, family, role} with role
    ``test``, ``train`` or ``standin``."""
    flat = {k: flatten_params(v["params"]) for k, v in instances.items()}
    ranges = parameter_ranges(list(flat.values()))
    best: tuple[float, str, str] = (math.inf, "", "")
    best_entry_mean = math.inf
    for a, b in itertools.combinations(sorted(flat), 2):
        if instances[a]["family"] == instances[b]["family"]:
            continue
        d = param_distance(flat[a], flat[b], ranges)
        best = min(best, (d, a, b))
        best_entry_mean = min(best_entry_mean, entry_mean(flat[a], flat[b], ranges))
    test = {k: v["params"] for k, v in instances.items() if v["role"] == "test"}
    pool = {k: v["params"] for k, v in instances.items() if v["role"] != "test"}
    near = nearest(test, pool) if test and pool else {}
    dists = [d for _, d in near.values() if math.isfinite(d)]
    out: dict[str, Any] = {
        "instances": len(instances),
        "families": sorted({v["family"] for v in instances.values()}),
        "test_vs_kb_min": round(min(dists), 4) if dists else None,
        "test_vs_kb_below": sorted(f"{k}: {j} at {d:.4f}" for k, (j, d) in near.items()
                                   if math.isfinite(d) and d < threshold)}
    if math.isfinite(best[0]):
        d, a, b = best
        terms = named_terms(parameter_terms(flat[a], flat[b], ranges))
        out["min_cross_family"] = {
            "distance": round(d, 4), "pair": [f"{a} ({instances[a]['family']})",
                                              f"{b} ({instances[b]['family']})"],
            "n_params": len(terms),
            "largest_terms": {k: round(v, 3) for k, v in
                              sorted(terms.items(), key=lambda kv: (-kv[1], kv[0]))[:4]}}
        out["min_cross_family_entry_mean"] = round(best_entry_mean, 4)
    return out


def collect(assets_dir: Path, kb_dir: Path | None) -> dict[str, dict[str, dict[str, Any]]]:
    """Per category, every instance's params, family and role (from ``index.csv`` and the
    stand-ins' folders)."""
    index_file = assets_dir / "index.csv"
    if not index_file.is_file():
        raise SystemExit(f"family_distances: {index_file}: no such file (an assets stage's output "
                         "was expected)")
    index = pd.read_csv(index_file)
    cats: dict[str, dict[str, dict[str, Any]]] = defaultdict(dict)
    for row in index.itertuples():
        params = asset_params(assets_dir / str(row.path))  # an absolute path stays itself
        cats[row.category][str(row.instance_id)] = {"params": params, "family": row.family,
                                                    "role": row.split}
    if kb_dir is not None:
        for meta in sorted(Path(kb_dir).glob("standin_assets/*/*/*/meta.json")):
            folder = meta.parent
            params = asset_params(folder)
            cats[folder.parent.name][folder.name] = {"params": params,
                                                     "family": (params or {}).get("family"),
                                                     "role": "standin"}
    return cats


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("assets_dir", type=Path)
    ap.add_argument("--kb", type=Path, default=None, help="a kb stage's folder (its stand-ins)")
    ap.add_argument("--threshold", type=float, default=0.1, help="kb.twin_threshold")
    a = ap.parse_args(argv)
    command = " ".join(["python scripts/family_distances.py",
                        *(sys.argv[1:] if argv is None else argv)])
    cats = collect(a.assets_dir, a.kb)
    report = {c: category_report(v, a.threshold) for c, v in sorted(cats.items())}
    below = {c: r["test_vs_kb_below"] for c, r in report.items() if r["test_vs_kb_below"]}
    a.out.write_text(json.dumps({"command": command, "assets_dir": str(a.assets_dir),
                                 "kb_dir": str(a.kb),
                                 "threshold": a.threshold, "test_vs_kb_below": below,
                                 "categories": report}, indent=1) + "\n")
    for c, r in sorted(report.items(), key=lambda kv: kv[1].get("min_cross_family", {})
                       .get("distance", math.inf)):
        m = r.get("min_cross_family", {})
        print(f"{c:18s} {r['instances']:3d} instances, {len(r['families'])} families: min "
              f"cross-family {m.get('distance', float('nan')):.3f} (entry mean "
              f"{r.get('min_cross_family_entry_mean', float('nan')):.3f}), test vs KB min "
              f"{r['test_vs_kb_min']}, below {a.threshold}: {len(r['test_vs_kb_below'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
