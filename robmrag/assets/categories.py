"""The category registry: the 30 RobMRAG categories and the seen/unseen split.

Everything comes from one data file, ``robmrag/data/categories.yaml``; nothing else in the
package lists categories.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Literal

import yaml

from robmrag.errors import AssetError

Split = Literal["seen", "unseen"]
CATEGORIES_FILE = "robmrag/data/categories.yaml"


@dataclass(frozen=True)
class Category:
    """One object category.

    Attributes:
        name: The PartNet-Mobility category name, e.g. ``StorageFurniture``.
        split: ``seen`` (train and test instances) or ``unseen`` (test instances only).
        names: Nouns people use for it; the first is the canonical one.
        parts: Semantics of the movable parts its generator makes, e.g. ``("drawer", "door")``.
        index: Position in the RobMRAG order (0..29).
    """

    name: str
    split: Split
    names: tuple[str, ...]
    parts: tuple[str, ...]
    index: int


@lru_cache(maxsize=1)
def _load() -> tuple[tuple[Category, ...], tuple[str, ...]]:
    try:
        text = resources.files("robmrag").joinpath("data/categories.yaml").read_text()
    except (NotADirectoryError, FileNotFoundError, TypeError):
        # an editable install made before robmrag/__init__.py existed maps robmrag as a namespace
        # package, which importlib.resources cannot read; the file sits beside this package anyway
        text = (Path(__file__).resolve().parents[1] / "data" / "categories.yaml").read_text()
    raw = yaml.safe_load(text)
    cats = []
    for i, row in enumerate(raw["categories"]):
        if row["split"] not in ("seen", "unseen"):
            raise AssetError(f"{CATEGORIES_FILE}: categories[{i}].split: expected seen|unseen")
        cats.append(
            Category(row["name"], row["split"], tuple(row["names"]), tuple(row["parts"]), i)
        )
    extra = tuple(raw.get("pooling", {}).get("released_seen_extra", []))
    return tuple(cats), extra


def all_categories() -> tuple[Category, ...]:
    """All 30 categories in the RobMRAG order (20 seen, then 10 unseen)."""
    return _load()[0]


def category_names(split: Split | None = None) -> list[str]:
    """Category names in the RobMRAG order, optionally of one split."""
    return [c.name for c in all_categories() if split is None or c.split == split]


def get_category(name: str) -> Category:
    """Look a category up by name; an unknown name raises :class:`AssetError` listing the known ones."""
    for c in all_categories():
        if c.name == name:
            return c
    raise AssetError(
        f"unknown category {name!r}: expected one of {', '.join(category_names())} "
        f"(from {CATEGORIES_FILE})"
    )


def released_seen_pool() -> list[str]:
    """Categories the released aggregation pools as "seen": the 20 seen ones plus Printer."""
    return category_names("seen") + list(_load()[1])
