"""The asset library: every instance of the 30 categories with its train/test split, in one
``index.csv``.

Seen categories split their instances ``train_fraction`` / rest by a seeded shuffle (at least one
test instance each); unseen categories are test only (PROTOCOL.md 1.3). The same call with the same
seed writes the same bytes.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from robmrag.assets.categories import all_categories, get_category
from robmrag.assets.loader import load_asset
from robmrag.assets.model import AssetInfo
from robmrag.assets.procedural import generate_asset
from robmrag.errors import AssetError, ConfigError

INDEX_FILE = "index.csv"
COLUMNS = ["category", "instance_id", "split", "path", "source", "n_parts", "semantics"]


def instance_seed(seed: int, category_index: int, i: int) -> int:
    """The generator seed of instance ``i`` of a category (independent streams per category)."""
    return int(np.random.SeedSequence([int(seed), int(category_index), int(i)]).generate_state(1)[0])


def split_instances(ids: list[str], split: str, train_fraction: float, seed: int, category_index: int) -> dict[str, str]:
    """``instance_id -> train|test``: seen ones by a seeded shuffle, unseen all test."""
    if split == "unseen" or not ids:
        return {i: "test" for i in ids}
    order = sorted(ids)
    rng = np.random.default_rng([int(seed), int(category_index), 1])
    perm = [order[k] for k in rng.permutation(len(order))]
    n = len(perm)
    n_train = int(round(n * train_fraction))
    n_train = min(n_train, n - 1)  # at least one test instance
    return {i: ("train" if k < n_train else "test") for k, i in enumerate(perm)}


def _counts(instances_per_category: int | dict[str, int]) -> dict[str, int]:
    cats = [c.name for c in all_categories()]
    if isinstance(instances_per_category, int):
        if instances_per_category < 1:
            raise ConfigError("instances_per_category", "an integer >= 1", got=instances_per_category)
        return dict.fromkeys(cats, instances_per_category)
    for k in instances_per_category:
        get_category(k)
    return {c: int(instances_per_category.get(c, 0)) for c in cats}


def build_library(
    out_dir: str | Path,
    instances_per_category: int | dict[str, int],
    seed: int,
    train_fraction: float = 0.8,
    source: str = "procedural",
    partnet_root: str | Path | None = None,
) -> pd.DataFrame:
    """Build (or index) the asset library under ``out_dir`` and write ``out_dir/index.csv``.

    ``source="procedural"`` generates ``instances_per_category`` instances per category (an int, or
    a dict by category; missing categories get 0) into ``out_dir/<Category>/pgNNNN``.
    ``source="partnet-mobility"`` scans ``partnet_root`` for folders with ``meta.json`` whose
    ``model_cat`` is one of the 30 categories (``instances_per_category`` then caps the count per
    category, after sorting by id) and splits them the same way.
    """
    if not 0.0 < train_fraction < 1.0:
        raise ConfigError("train_fraction", "a number in (0, 1)", got=train_fraction)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    counts = _counts(instances_per_category)
    rows = []
    if source == "procedural":
        for cat in all_categories():
            infos = []
            for i in range(counts[cat.name]):
                iid = f"pg{i:04d}"
                infos.append(generate_asset(cat.name, iid, instance_seed(seed, cat.index, i), out / cat.name / iid))
            rows += _rows(infos, cat, train_fraction, seed, out)
    elif source == "partnet-mobility":
        if partnet_root is None or not Path(partnet_root).is_dir():
            raise ConfigError("partnet_root", "a folder of PartNet-Mobility assets (<id>/meta.json)", got=partnet_root)
        found: dict[str, list[AssetInfo]] = {}
        names = {c.name for c in all_categories()}
        for meta in sorted(Path(partnet_root).glob("*/meta.json")):
            try:
                cat = json.loads(meta.read_text()).get("model_cat")
            except (OSError, ValueError):
                continue
            if cat not in names:
                continue
            try:
                found.setdefault(cat, []).append(load_asset(meta.parent))
            except AssetError as e:
                warnings.warn(f"skipping {meta.parent}: {e}", stacklevel=2)
        for cat in all_categories():
            infos = sorted(found.get(cat.name, []), key=lambda a: (len(a.instance_id), a.instance_id))
            infos = infos[: counts[cat.name]]
            rows += _rows(infos, cat, train_fraction, seed, out)
    else:
        raise ConfigError("source", "procedural or partnet-mobility", got=source)
    df = pd.DataFrame(rows, columns=COLUMNS)
    df.to_csv(out / INDEX_FILE, index=False, lineterminator="\n")
    return df


def _rows(infos: list[AssetInfo], cat, train_fraction: float, seed: int, out: Path) -> list[dict]:
    splits = split_instances([a.instance_id for a in infos], cat.split, train_fraction, seed, cat.index)
    return [
        {
            "category": a.category,
            "instance_id": a.instance_id,
            "split": splits[a.instance_id],
            "path": Path(os.path.relpath(a.root, out)).as_posix(),
            "source": a.source,
            "n_parts": len(a.parts),
            "semantics": ";".join(p.semantic for p in a.parts),
        }
        for a in infos
    ]


def load_library(directory: str | Path) -> pd.DataFrame:
    """Read ``directory/index.csv`` (instance ids stay strings)."""
    path = Path(directory) / INDEX_FILE
    if not path.is_file():
        raise AssetError(f"{path}: missing; expected the library index written by build_library")
    df = pd.read_csv(path, dtype={"instance_id": str, "path": str, "semantics": str}, keep_default_na=False)
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise AssetError(f"{path}: expected columns {COLUMNS}, missing {missing}")
    return df


def iter_assets(df: pd.DataFrame, root: str | Path, split: str | None = None, category: str | None = None) -> Iterator[AssetInfo]:
    """The :class:`AssetInfo` of each row of ``df`` (paths relative to ``root``), optionally filtered."""
    sel = df
    if split is not None:
        sel = sel[sel["split"] == split]
    if category is not None:
        sel = sel[sel["category"] == category]
    for path in sel["path"]:
        yield load_asset(Path(root) / path)
