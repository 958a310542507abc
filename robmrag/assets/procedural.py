"""Write one procedural instance as a PartNet-Mobility-style folder."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from robmrag.assets.categories import get_category
from robmrag.assets.generators import FAMILIES, GENERATORS, ObjectModel, finalize
from robmrag.assets.model import AssetInfo
from robmrag.assets.physics import PartPhysics, draw_physics, lever_arm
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


def families(category: str) -> tuple[str, ...]:
    """The structural families the generator of ``category`` builds (in a fixed order)."""
    if category not in FAMILIES:
        raise AssetError(f"no procedural generator for category {category!r} (robmrag/assets/generators)")
    return FAMILIES[category]


def default_family(category: str, seed: int) -> str:
    """The family an instance gets when its caller names none (a seeded draw)."""
    fams = families(category)
    return fams[int(np.random.default_rng([int(seed), 11]).integers(len(fams)))]


def generate_model(category: str, seed: int, family: str | None = None) -> ObjectModel:
    """The normalised model of ``category`` for ``seed`` and ``family`` (no files written).

    The joints carry the parts' friction (drawn from ``data/physics.yaml`` by a stream of its
    own, so that the shape draws do not depend on the physics table); ``params`` hold the family
    and, per part, its mass, drag and lever (``params["physics"]``).
    """
    cat = get_category(category)
    fams = families(category)
    family = family if family is not None else default_family(category, seed)
    if family not in fams:
        raise AssetError(f"generator {category!r}: unknown family {family!r}; expected one of {list(fams)}")
    model = finalize(GENERATORS[category](np.random.default_rng(seed), family))
    bad = [p.semantic for p in model.parts if p.semantic not in cat.parts]
    if bad or not model.parts:
        raise AssetError(
            f"generator {category!r} (seed {seed}): expected movable parts among {list(cat.parts)} "
            f"(robmrag/data/categories.yaml), got {[p.semantic for p in model.parts]}"
        )
    return _with_physics(category, model, np.random.default_rng([int(seed), 7]))


def _with_physics(category: str, model: ObjectModel, rng: np.random.Generator) -> ObjectModel:
    """Draw each part's physics; write the friction into its joint."""
    robot = model.robot
    joints = {j.name: j for j in robot.joints}
    drawn: dict[str, tuple[PartPhysics, float]] = {}
    for p in model.parts:
        j = joints[p.joint]
        lever = lever_arm(robot, j) if j.type != "prismatic" else 1.0
        drawn[p.joint] = (draw_physics(category, p.semantic, j.type, lever, rng), lever)
    robot.joints = [replace(j, friction=drawn[j.name][0].friction) if j.name in drawn else j
                    for j in robot.joints]
    params = dict(model.params)
    params["physics"] = {name: {"mass_kg": ph.mass, "drag_ns_per_m": ph.drag, "lever": round(lev, 5)}
                         for name, (ph, lev) in drawn.items()}
    params.update(shape_descriptors(robot, model.parts))
    return ObjectModel(robot, model.semantics, model.parts, params)


def shape_descriptors(robot, parts) -> dict:
    """Generic descriptors of an object's shape beside its generator's own parameters (what the
    split report's distance compares, :mod:`robmrag.assets.similarity`): the closed extents, the
    movable structure (``semantic:joint type`` of each part) and the layout of its parts (each
    part's box centre and size in units of the object's box, parts ordered by semantic, then top
    to bottom and left to right), so that two families with the same parameters but their parts
    elsewhere (a row of drawers under a tabletop, a pedestal of drawers) differ."""
    lo, hi = robot.aabb()
    ext = np.maximum(hi - lo, 1e-9)
    joints = {j.name: j for j in robot.joints}
    poses = robot.link_poses()
    boxes = []
    for p in parts:
        link = robot.link(p.link)
        plo, phi = np.full(3, np.inf), np.full(3, -np.inf)
        for sh in link.shapes:
            if sh.kind == "mesh":
                continue
            from robmrag.assets.urdf import transform

            T = poses[p.link] @ transform(sh.xyz, sh.rpy)
            h = sh.half_extents_world(T[:3, :3])
            plo, phi = np.minimum(plo, T[:3, 3] - h), np.maximum(phi, T[:3, 3] + h)
        if not np.all(np.isfinite(plo)):
            continue
        c, size = ((plo + phi) / 2 - lo) / ext, (phi - plo) / ext
        boxes.append((p.semantic, -round(float(c[2]), 3), -round(float(c[1]), 3), c, size))
    boxes.sort(key=lambda b: b[:3])
    layout = [round(float(v), 4) for *_, c, size in boxes for v in (*c, *size)]
    return {"extent": [round(float(x), 4) for x in hi - lo],
            "structure": sorted(f"{p.semantic}:{joints[p.joint].type}" for p in parts),
            "part_layout": layout}


def generate_asset(category: str, instance_id: str, seed: int, out_dir: str | Path,
                   family: str | None = None) -> AssetInfo:
    """Generate one instance of ``category`` (of ``family``; a seeded draw when ``None``) into the
    folder ``out_dir`` (created) and load it.

    Writes ``mobility.urdf``, ``meta.json`` and ``semantics.txt``; the same ``seed`` and family
    give the same bytes.
    """
    from robmrag.assets.loader import load_asset

    model = generate_model(category, int(seed), family)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    robot = model.robot
    robot.name = f"{category}_{instance_id}"
    (out / "mobility.urdf").write_text(robot.to_urdf())
    lo, hi = robot.aabb()
    joints = {j.child: j for j in robot.joints}
    parts = []
    physics = model.params.get("physics", {})
    for p in model.parts:
        j = joints[p.link]
        parts.append({"link": p.link, "joint": p.joint, "semantic": p.semantic, "position": p.position,
                      "joint_type": j.type, "lower": j.lower, "upper": j.upper,
                      "friction": j.friction, **physics.get(p.joint, {})})
    meta = {
        "model_cat": category,
        "instance_id": str(instance_id),
        "seed": int(seed),
        "generator": GENERATOR_NAME,
        "family": model.params.get("family", ""),
        "bbox_diagonal": float(np.linalg.norm(hi - lo)),
        "bbox": [lo.tolist(), hi.tolist()],
        "n_links": len(robot.links),
        "parts": parts,
        "params": {k: v for k, v in model.params.items() if k != "physics"},
    }
    (out / "meta.json").write_text(json.dumps(_round(meta), indent=2, sort_keys=True) + "\n")
    lines = [f"{link} {kind} {sem}" for link, (kind, sem) in model.semantics.items()]
    (out / "semantics.txt").write_text("\n".join(lines) + "\n")
    return load_asset(out)
