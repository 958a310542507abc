"""The ``assets`` stage: build the asset library, split it, render the gallery."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from robmrag.assets import build_library, category_names, iter_assets
from robmrag.assets.library import INDEX_FILE
from robmrag.config import Params
from robmrag.errors import AssetError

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


def _no_test_reason(P: Params, category: str) -> str:
    from robmrag.assets.released import categories_without

    if P.assets.split == "released" and categories_without("test", [category]):
        return "no test ids in the released split"
    return "no instance was given the test role (too few instances or families)"


def _write_report(path: Path, P: Params, index: pd.DataFrame | None, folders: list[dict],
                  no_test: dict[str, str]) -> None:
    """``reports/metrics/assets.json``: the library's counts, and for a PartNet-Mobility root
    every folder, loaded or skipped with its reason, with counts per category and reason."""
    out: dict = {"source": P.assets.source, "split": P.assets.split,
                 "categories_without_test_instances": no_test}
    if index is not None:
        out.update(n_instances=int(len(index)), n_train=int((index.split == "train").sum()),
                   n_test=int((index.split == "test").sum()),
                   n_categories=int(index.category.nunique()),
                   families=family_table(index).reset_index().to_dict("records"))
    if P.assets.split == "released":
        from robmrag.assets.released import provenance

        out["released_split_source"] = provenance()
    if folders:
        f = pd.DataFrame(folders)
        out["folders"] = folders
        out["folder_counts"] = {
            "loaded": int((f.status == "loaded").sum()),
            "skipped": int((f.status == "skipped").sum()),
            "skipped_by_reason": {str(k): int(v) for k, v in f[f.status == "skipped"].reason
                                  .map(lambda r: str(r).split(":")[0]).value_counts().items()},
            "loaded_per_category": {str(k): int(v) for k, v in
                                    f[f.status == "loaded"].category.value_counts().items()}}
        if index is not None:
            out["folder_counts"]["indexed_per_category"] = {
                c: {"train": int(((index.category == c) & (index.split == "train")).sum()),
                    "test": int(((index.category == c) & (index.split == "test")).sum())}
                for c in sorted(index.category.unique())}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2, sort_keys=True, default=str) + "\n")


def run_assets(P: Params) -> AssetsResult:
    """Build ``data/assets`` (+ ``index.csv``), ``reports/metrics/assets.json`` and the gallery."""
    out = assets_dir(P)
    wanted = list(P.assets.categories) or category_names()
    folders: list[dict] = []
    out_file = P.base.reports / METRICS_PATH
    try:
        index = build_library(
            out,
            instances_per_category={c: P.assets.instances_per_category for c in wanted},
            seed=P.base.seed,
            train_fraction=P.assets.train_fraction,
            source=P.assets.source,
            partnet_root=P.assets.partnet_root,
            split=P.assets.split,
            write_index=False,
            report_rows=folders,
        )
    except AssetError:
        if folders:  # the asset report says what was found, even when the stage stops
            _write_report(out_file, P, None, folders, {})
        raise
    counts = count_table(index)
    no_test = {c: _no_test_reason(P, c) for c in wanted
               if c not in counts.index or counts.loc[c, "test"] == 0}
    # under the released split a category with no released test id is reported, not an error
    stop = {c: r for c, r in no_test.items() if P.assets.split != "released"
            or not r.startswith("no test ids in the released split")}
    if stop:
        _write_report(out_file, P, index, folders, no_test)
        raise AssetError(
            f"assets: no test instances for categories {sorted(stop)} "
            f"({'; '.join(f'{c}: {r}' for c, r in sorted(stop.items()))}); select the "
            "categories that have them with assets.categories in params.yaml")
    index.to_csv(out / INDEX_FILE, index=False, lineterminator="\n")
    _write_report(out_file, P, index, folders, no_test)
    from robmrag.report.gallery import render_assets_gallery

    first: dict = {}
    for a in iter_assets(index, out):
        first.setdefault(a.category, a)
    gallery = render_assets_gallery([first[c] for c in category_names() if c in first], P,
                                    P.base.reports / GALLERY_PATH)
    return AssetsResult(index=index, counts=counts, gallery_path=gallery)
