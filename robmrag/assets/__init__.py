"""Articulated objects of the 30 RobMRAG categories: the category registry, procedural
generators, the PartNet-Mobility-compatible loader and the train/test library.

>>> from robmrag.assets import generate_asset, load_asset
>>> info = generate_asset("StorageFurniture", "pg0000", seed=0, out_dir="/tmp/a")  # doctest: +SKIP
"""

from robmrag.assets.categories import (
    Category,
    all_categories,
    category_names,
    get_category,
    released_seen_pool,
)
from robmrag.assets.generators import GENERATORS, register_generator
from robmrag.assets.instructions import make_instruction
from robmrag.assets.library import build_library, iter_assets, load_library
from robmrag.assets.loader import load_asset, part_position
from robmrag.assets.model import AssetInfo, MovablePart
from robmrag.assets.procedural import generate_asset, generate_model

__all__ = [
    "GENERATORS",
    "AssetInfo",
    "Category",
    "MovablePart",
    "all_categories",
    "build_library",
    "category_names",
    "generate_asset",
    "generate_model",
    "get_category",
    "iter_assets",
    "load_asset",
    "load_library",
    "make_instruction",
    "part_position",
    "register_generator",
    "released_seen_pool",
]
