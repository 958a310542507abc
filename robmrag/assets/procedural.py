"""Write one procedural instance as a PartNet-Mobility-style folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from robmrag.assets.categories import get_category
from robmrag.assets.generators import GENERATORS, ObjectModel, finalize
from robmrag.assets.model import AssetInfo
from robmrag.errors import AssetError

GENERATOR_NAME = "robmrag-procedural"


def _round(obj):
    """Round floats in a JSON-ready structure (stable, short meta.json)."""
    if isinstance(obj, float):
        return round(obj, 6)
    if isinstance(obj, (np.floating, np.integer)):
        return _round(obj.item())
    if isinstance(obj, dict):
        return {str(k): _round(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_round(v) for v in obj]
    return obj


def generate_model(category: str, seed: int) -> ObjectModel:
    """The normalised model of ``category`` for ``seed`` (no files written)."""
    cat = get_category(category)
    if category not in GENERATORS:
        raise AssetError(f"no procedural generator for category {category!r} (robmrag/assets/generators)")
    model = finalize(GENERATORS[category](np.random.default_rng(seed)))
    bad = [p.semantic for p in model.parts if p.semantic not in cat.parts]
    if bad or not model.parts:
        raise AssetError(
            f"generator {category!r} (seed {seed}): expected movable parts among {list(cat.parts)} "
            f"(robmrag/data/categories.yaml), got {[p.semantic for p in model.parts]}"
        )
    return model


def generate_asset(category: str, instance_id: str, seed: int, out_dir: str | Path) -> AssetInfo:
    """Generate one instance of ``category`` into the folder ``out_dir`` (created) and load it.

    Writes ``mobility.urdf``, ``meta.json`` and ``semantics.txt``; the same ``seed`` gives the
    same bytes.
    """
    from robmrag.assets.loader import load_asset

    model = generate_model(category, int(seed))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    robot = model.robot
    robot.name = f"{category}_{instance_id}"
    (out / "mobility.urdf").write_text(robot.to_urdf())
    lo, hi = robot.aabb()
    joints = {j.child: j for j in robot.joints}
    parts = []
    for p in model.parts:
        j = joints[p.link]
        parts.append({"link": p.link, "joint": p.joint, "semantic": p.semantic, "position": p.position,
                      "joint_type": j.type, "lower": j.lower, "upper": j.upper})
    meta = {
        "model_cat": category,
        "instance_id": str(instance_id),
        "seed": int(seed),
        "generator": GENERATOR_NAME,
        "bbox_diagonal": float(np.linalg.norm(hi - lo)),
        "bbox": [lo.tolist(), hi.tolist()],
        "n_links": len(robot.links),
        "parts": parts,
        "params": model.params,
    }
    (out / "meta.json").write_text(json.dumps(_round(meta), indent=2, sort_keys=True) + "\n")
    lines = [f"{link} {kind} {sem}" for link, (kind, sem) in model.semantics.items()]
    (out / "semantics.txt").write_text("\n".join(lines) + "\n")
    return load_asset(out)
