"""The ``assets`` stage: build the asset library, split it, render the gallery."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from robmrag.assets import build_library, category_names, iter_assets
from robmrag.config import Params

GALLERY_PATH = Path("figures/assets_gallery.png")
METRICS_PATH = Path("metrics/assets.json")


@dataclass
class AssetsResult:
    """What the stage produced.

    Attributes:
        index: The library index (one row per instance).
        counts: Instances per category and split, in the RobMRAG category order.
        gallery_path: The gallery figure.
    """

    index: pd.DataFrame
    counts: pd.DataFrame
    gallery_path: Path


def assets_dir(P: Params) -> Path:
    """Where the asset library lives."""
    return Path(P.base.data_dir) / "assets"


def family_table(index: pd.DataFrame) -> pd.DataFrame:
    """Per category (RobMRAG order): its train families and its test families."""
    rows = []
    for c in [c for c in category_names() if c in set(index.category)]:
        sub = index[index.category == c]
        rows.append({"category": c,
                     "train_families": ", ".join(sorted(set(sub[sub.split == "train"].family))),
                     "test_families": ", ".join(sorted(set(sub[sub.split == "test"].family)))})
    return pd.DataFrame(rows).set_index("category") if rows else pd.DataFrame()


def count_table(index: pd.DataFrame) -> pd.DataFrame:
    """Instances per category (rows, RobMRAG order) and split (columns)."""
    counts = index.pivot_table(index="category", columns="split", values="instance_id",
                               aggfunc="count", fill_value=0)
    for col in ("train", "test"):
        if col not in counts:
            counts[col] = 0
    counts = counts.reindex([c for c in category_names() if c in counts.index])[["train", "test"]]
    from robmrag.assets.categories import get_category

    counts.insert(0, "split", [get_category(c).split for c in counts.index])
    return counts


def run_assets(P: Params) -> AssetsResult:
    """Build ``data/assets`` (+ ``index.csv``), ``reports/metrics/assets.json`` and the gallery."""
    out = assets_dir(P)
    wanted = list(P.assets.categories) or category_names()
    index = build_library(
        out,
        instances_per_category={c: P.assets.instances_per_category for c in wanted},
        seed=P.base.seed,
        train_fraction=P.assets.train_fraction,
        source=P.assets.source,
        partnet_root=P.assets.partnet_root,
        split=P.assets.split,
    )
    counts = count_table(index)
    missing = [c for c in wanted if c not in counts.index or counts.loc[c, "test"] == 0]
    if missing:
        raise RuntimeError(f"assets: no test instances for categories {missing}")
    out_file = P.base.reports / METRICS_PATH
    out_file.parent.mkdir(parents=True, exist_ok=True)
    out_file.write_text(json.dumps({
        "source": P.assets.source,
        "n_instances": int(len(index)),
        "n_train": int((index.split == "train").sum()),
        "n_test": int((index.split == "test").sum()),
        "n_categories": int(index.category.nunique()),
        "split": P.assets.split,
        "families": family_table(index).reset_index().to_dict("records"),
    }, indent=2, sort_keys=True) + "\n")
    from robmrag.report.gallery import render_assets_gallery

    first: dict = {}
    for a in iter_assets(index, out):
        first.setdefault(a.category, a)
    gallery = render_assets_gallery([first[c] for c in category_names() if c in first], P,
                                    P.base.reports / GALLERY_PATH)
    return AssetsResult(index=index, counts=counts, gallery_path=gallery)
