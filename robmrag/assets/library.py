"""The asset library: every instance of the 30 categories with its train/test split, in one
``index.csv``.

Unseen categories are test only (PROTOCOL.md 1.3). A seen category keeps
``round(n * train_fraction)`` instances for training (the KB and fine-tuning) and the rest, at
least one, for test. How they are told apart is the split (``assets.split``):

- ``disjoint`` (the default): **whole structural families are held out.** Each procedural
  generator builds several families (:mod:`robmrag.assets.generators`: handle kinds, hinge sides,
  door / drawer / lid layouts, or bands of proportions disjoint from the other families' bands).
  A seeded draw picks ``max(1, round(k * (1 - train_fraction)))`` of a seen category's ``k``
  families for test (at least one stays for training); test instances are built from those
  families only, train instances from the others, round-robin. So no test instance has a KB
  instance of its family. For an unseen category with three or more families, one family (a
  seeded draw) is built by no test instance: the robotic / Internet stand-ins of that category
  come from it (:func:`standin_families`), never from a family the test set uses.
- ``fraction``: the released practice, a seeded shuffle of instances whose families are drawn
  independently (train and test instances may share a family).
- ``released`` (PartNet-Mobility folders only): the ids of the released train / test lists
  (:mod:`robmrag.assets.released`); a category with no test id there (Toaster) is reported, never
  silently empty.

A PartNet-Mobility root is scanned folder by folder (:func:`scan_partnet`): every folder is
loaded or skipped with its reason (no ``meta.json``, a ``model_cat`` that is not one of the 30,
a category not selected, missing meshes, no movable joint, not in the released split, ...), which
the assets stage writes as its report.

The same call with the same seed writes the same bytes.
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
COLUMNS = ["category", "instance_id", "split", "path", "source", "n_parts", "semantics", "family"]
SPLITS = ("disjoint", "fraction", "released")


def scan_partnet(root: str | Path, categories: list[str] | None = None,
                 split: str = "disjoint") -> tuple[dict[str, list[AssetInfo]], list[dict],
                                                   dict[str, str]]:
    """Every folder of a PartNet-Mobility root, loaded or skipped with its reason.

    Args:
        root: The folder of ``<id>/`` model folders.
        categories: The categories wanted (``None``: the 30).
        split: ``released`` also skips ids that are not in the released lists (and an unseen
            category's train ids), and returns each kept id's role.

    Returns:
        ``(loaded per category, one report row per folder, released roles by instance id)``.
        A report row has ``folder``, ``status`` (``loaded`` / ``skipped``), ``reason``,
        ``category``, ``instance_id`` and ``notes`` (e.g. no ``semantics.txt``).
    """
    from robmrag.assets.loader import load_robot, missing_meshes

    known = {c.name for c in all_categories()}
    wanted = set(categories or known)
    found: dict[str, list[AssetInfo]] = {}
    report: list[dict] = []
    roles: dict[str, str] = {}
    unknown: set[str] = set()
    for folder in sorted(p for p in Path(root).iterdir() if p.is_dir()):
        row: dict = {"folder": folder.name, "status": "skipped", "reason": None,
                     "category": None, "instance_id": folder.name, "notes": []}
        report.append(row)
        meta = folder / "meta.json"
        if not meta.is_file():
            row["reason"] = "no meta.json"
            continue
        try:
            cat = json.loads(meta.read_text()).get("model_cat")
        except (OSError, ValueError, AttributeError) as e:
            row["reason"] = f"meta.json unreadable: {e}"
            continue
        row["category"] = cat
        if cat not in known:
            unknown.add(str(cat))
            row["reason"] = f"model_cat {cat!r} is not one of the 30 categories"
            continue
        if cat not in wanted:
            row["reason"] = "category not selected (assets.categories)"
            continue
        if split == "released":
            from robmrag.assets.released import released_role

            role, why = released_role(folder.name, cat, get_category(cat).split)
            if role is None:
                row["reason"] = f"released split: {why}"
                continue
        try:
            missing = missing_meshes(load_robot(folder), folder)
            if missing:
                row["reason"] = (f"missing meshes: {', '.join(missing[:4])}"
                                 + (f" (+{len(missing) - 4} more)" if len(missing) > 4 else ""))
                continue
            info = load_asset(folder)
        except AssetError as e:
            row["reason"] = str(e).replace(str(folder), folder.name)
            continue
        if not (folder / "semantics.txt").is_file():
            row["notes"].append("no semantics.txt: every part is labelled 'part'")
        row.update(status="loaded", instance_id=info.instance_id)
        found.setdefault(cat, []).append(info)
        if split == "released":
            roles[info.instance_id] = role  # type: ignore[assignment]
    if unknown:
        warnings.warn(f"assets: {Path(root)}: folders of model_cat {sorted(unknown)} skipped: "
                      f"not among the 30 categories {sorted(known)}", stacklevel=2)
    return found, report, roles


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


def n_test_instances(n: int, train_fraction: float) -> int:
    """Test instances of a seen category with ``n >= 2`` instances: ``n - round(n * train_fraction)``,
    at least one and at most ``n - 1``."""
    return min(n - 1, max(1, n - int(round(n * train_fraction))))


def family_plan(category: str, n: int, split: str, train_fraction: float, seed: int
                ) -> list[tuple[str, str]]:
    """``(family, train|test)`` of instances ``0 .. n-1`` of a procedural category.

    ``disjoint``: the test instances (seeded positions) are built from the held-out test
    families, the train instances from the others, each round-robin. ``fraction``: the split
    of :func:`split_instances`, every family a seeded draw per instance.
    """
    from robmrag.assets.procedural import default_family, families

    cat = get_category(category)
    if split == "fraction":
        ids = [f"pg{i:04d}" for i in range(n)]
        roles = split_instances(ids, cat.split, train_fraction, seed, cat.index)
        return [(default_family(category, instance_seed(seed, cat.index, i)), roles[iid])
                for i, iid in enumerate(ids)]
    if split != "disjoint":
        raise ConfigError("assets.split", f"one of {SPLITS}", got=split)
    fams = list(families(category))
    rng = np.random.default_rng([int(seed), int(cat.index), 5])
    order = [fams[k] for k in rng.permutation(len(fams))]
    if cat.split == "unseen":
        test_fams = order[1:] if len(order) >= 3 else order  # order[0]: the stand-ins' family
        return [(test_fams[i % len(test_fams)], "test") for i in range(n)]
    if len(fams) < 2:
        raise AssetError(f"{category}: the disjoint split needs at least 2 families, its generator "
                         f"has {fams}; use assets.split: fraction")
    k_test = min(len(fams) - 1, max(1, int(round(len(fams) * (1 - train_fraction)))))
    test_fams, train_fams = order[:k_test], order[k_test:]
    n_test = n_test_instances(n, train_fraction) if n > 1 else n  # a lone instance is a test one
    roles = ["test"] * n_test + ["train"] * (n - n_test)
    roles = [roles[k] for k in rng.permutation(n)]
    out, seen = [], {"test": 0, "train": 0}
    for role in roles:
        pool = test_fams if role == "test" else train_fams
        out.append((pool[seen[role] % len(pool)], role))
        seen[role] += 1
    return out


def standin_families(library: pd.DataFrame, category: str) -> list[str]:
    """The families a stand-in of ``category`` may be built from: those no test instance of the
    library uses (empty: the category gets no stand-ins, its queries go cross-category)."""
    from robmrag.assets.procedural import families

    used = set(library[(library.category == category) & (library.split == "test")].family)
    return [f for f in families(category) if f not in used]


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
    split: str = "disjoint",
    write_index: bool = True,
    report_rows: list[dict] | None = None,
) -> pd.DataFrame:
    """Build (or index) the asset library under ``out_dir`` and write ``out_dir/index.csv``.

    ``source="procedural"`` generates ``instances_per_category`` instances per category (an int, or
    a dict by category; missing categories get 0) into ``out_dir/<Category>/pgNNNN``, families
    and train/test roles by ``split`` (:func:`family_plan`).
    ``source="partnet-mobility"`` scans ``partnet_root`` for folders with ``meta.json`` whose
    ``model_cat`` is one of the 30 categories (``instances_per_category`` then caps the count per
    category, after sorting by id) and splits them the same way, or by the released ids
    (``split="released"``); every folder's fate goes into ``report_rows`` (:func:`scan_partnet`),
    and a library lacking wanted categories raises before the index is written
    (:func:`check_partial`). ``write_index=False`` leaves ``index.csv`` to the caller (who
    validates first).
    """
    if split == "released" and source != "partnet-mobility":
        raise ConfigError("assets.split", "disjoint or fraction for procedural objects (the "
                          "released split names PartNet-Mobility ids)", got=split)
    if not 0.0 < train_fraction < 1.0:
        raise ConfigError("train_fraction", "a number in (0, 1)", got=train_fraction)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    counts = _counts(instances_per_category)
    rows = []
    if source == "procedural":
        for cat in all_categories():
            plan = family_plan(cat.name, counts[cat.name], split, train_fraction, seed)
            infos, roles = [], {}
            for i, (family, role) in enumerate(plan):
                iid = f"pg{i:04d}"
                infos.append(generate_asset(cat.name, iid, instance_seed(seed, cat.index, i),
                                            out / cat.name / iid, family=family))
                roles[iid] = role
            rows += _rows(infos, cat, train_fraction, seed, out, roles)
    elif source == "partnet-mobility":
        if partnet_root is None or not Path(partnet_root).is_dir():
            raise ConfigError("partnet_root", "a folder of PartNet-Mobility assets (<id>/meta.json)", got=partnet_root)
        wanted = [c for c, n in counts.items() if n > 0]
        found, report, released = scan_partnet(partnet_root, wanted, split)
        if report_rows is not None:  # before any check raises: the caller reports them
            report_rows.extend(report)
        check_partial(partnet_root, wanted, found)
        for cat in all_categories():
            infos = sorted(found.get(cat.name, []), key=lambda a: (len(a.instance_id), a.instance_id))
            infos = infos[: counts[cat.name]]
            rows += _rows(infos, cat, train_fraction, seed, out,
                          {a.instance_id: released[a.instance_id] for a in infos}
                          if split == "released" else None)
    else:
        raise ConfigError("source", "procedural or partnet-mobility", got=source)
    df = pd.DataFrame(rows, columns=COLUMNS)
    if write_index:
        df.to_csv(out / INDEX_FILE, index=False, lineterminator="\n")
    return df


def check_partial(root: str | Path, wanted: list[str], found: dict[str, list[AssetInfo]]) -> None:
    """A library that lacks wanted categories is an error that says which it found, which it
    lacks, and that ``assets.categories`` selects a subset (raised before anything is written).
    """
    lacking = [c for c in wanted if not found.get(c)]
    if not lacking:
        return
    have = [c for c in wanted if found.get(c)]
    hint = (f"set assets.categories in params.yaml to the categories you have, e.g. "
            f"assets.categories: [{', '.join(have)}]" if have else
            "no folder loaded: see the reasons of reports/metrics/assets.json's folders")
    raise AssetError(f"assets: {Path(root)} holds instances of {len(have)} of the "
                     f"{len(wanted)} wanted categories; found {have}, lacking {lacking}. To use "
                     f"a partial library, {hint}.")


def _rows(infos: list[AssetInfo], cat, train_fraction: float, seed: int, out: Path,
          roles: dict[str, str] | None = None) -> list[dict]:
    splits = roles if roles is not None else split_instances(
        [a.instance_id for a in infos], cat.split, train_fraction, seed, cat.index)
    return [
        {
            "category": a.category,
            "instance_id": a.instance_id,
            "split": splits[a.instance_id],
            "path": Path(os.path.relpath(a.root, out)).as_posix(),
            "source": a.source,
            "n_parts": len(a.parts),
            "semantics": ";".join(p.semantic for p in a.parts),
            "family": a.family,
        }
        for a in infos
    ]


def load_library(directory: str | Path) -> pd.DataFrame:
    """Read ``directory/index.csv`` (instance ids stay strings)."""
    path = Path(directory) / INDEX_FILE
    if not path.is_file():
        raise AssetError(f"{path}: missing; expected the library index written by build_library")
    df = pd.read_csv(path, dtype={"instance_id": str, "path": str, "semantics": str, "family": str},
                     keep_default_na=False)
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
