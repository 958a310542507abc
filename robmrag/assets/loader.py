"""Load an asset folder (procedural or real PartNet-Mobility) into an :class:`AssetInfo`."""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

import numpy as np

from robmrag.assets.categories import get_category
from robmrag.assets.model import AssetInfo, MovablePart
from robmrag.assets.urdf import Robot, Shape, UrdfParseError, parse_urdf
from robmrag.errors import AssetError

SEMANTIC_KINDS = ("hinge", "slider", "free", "static", "heavy")


def read_semantics(path: Path, link_names: set[str] | None = None) -> dict[str, tuple[str, str]]:
    """``semantics.txt``: ``link -> (kind, semantic)``; malformed lines raise :class:`AssetError`."""
    out: dict[str, tuple[str, str]] = {}
    for i, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        tok = line.split()
        if len(tok) < 3 or tok[1] not in SEMANTIC_KINDS:
            raise AssetError(
                f"{path}:{i}: expected '<link> <{'|'.join(SEMANTIC_KINDS)}> <semantic>', got {line.strip()!r}"
            )
        if link_names is not None and tok[0] not in link_names:
            raise AssetError(f"{path}:{i}: link {tok[0]!r} is not a <link> of mobility.urdf")
        out[tok[0]] = (tok[1], "_".join(tok[2:]))
    return out


def _semantics_from_mobility_v2(path: Path) -> dict[str, tuple[str, str]]:
    try:
        rows = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise AssetError(f"{path}: expected a JSON list of parts ({e})") from e
    out = {}
    for r in rows if isinstance(rows, list) else []:
        if isinstance(r, dict) and "id" in r:
            out[f"link_{r['id']}"] = (str(r.get("joint", "")), str(r.get("name", "part")).replace(" ", "_"))
    return out


@lru_cache(maxsize=512)
def _mesh_vertices(path: str) -> np.ndarray:
    import trimesh

    m = trimesh.load(path, force="mesh", process=False, skip_materials=True)
    return np.asarray(m.vertices, dtype=float)


def _find_mesh(root: Path, filename: str) -> Path | None:
    name = filename
    for prefix in ("package://", "file://"):
        if name.startswith(prefix):
            name = name[len(prefix):]
    cand = [root / name, Path(name)]
    for c in cand:
        if c.is_file():
            return c
    return None


def missing_meshes(robot: Robot, root: Path) -> list[str]:
    """The mesh files the URDF names (visual or collision) that are not in the folder."""
    return sorted({s.filename for lk in robot.links for s in lk.shapes
                   if s.kind == "mesh" and s.filename and _find_mesh(root, s.filename) is None})


def closed_bbox(robot: Robot, root: Path) -> tuple[np.ndarray, np.ndarray]:
    """The closed-state (lower limits) axis-aligned box of the object, meshes via trimesh."""
    missing: list[str] = []

    def mesh_loader(s: Shape) -> np.ndarray | None:
        p = _find_mesh(root, s.filename)
        if p is None:
            missing.append(s.filename)
            return None
        try:
            return _mesh_vertices(str(p)) * np.asarray(s.size)
        except Exception as e:  # noqa: BLE001 - any unreadable mesh is reported the same way
            raise AssetError(f"{p}: expected a mesh trimesh can read ({e})") from e

    lo, hi = robot.aabb(mesh_loader=mesh_loader, use="visual")
    if not np.all(np.isfinite(lo)):
        lo, hi = robot.aabb(mesh_loader=mesh_loader, use="collision")
    if not np.all(np.isfinite(lo)):
        raise AssetError(f"{root / 'mobility.urdf'}: expected visual or collision geometry (missing meshes: {missing[:5]})")
    return lo, hi


def load_robot(folder: str | Path) -> Robot:
    """The parsed ``mobility.urdf`` of an asset folder."""
    urdf = Path(folder) / "mobility.urdf"
    if not urdf.is_file():
        raise AssetError(f"{urdf}: missing; expected an asset folder with mobility.urdf (PartNet-Mobility layout)")
    try:
        return parse_urdf(urdf.read_text())
    except UrdfParseError as e:
        raise AssetError(f"{urdf}: {e}") from e


def load_asset(folder: str | Path) -> AssetInfo:
    """Read an asset folder: ``mobility.urdf``, ``meta.json`` (``model_cat``), ``semantics.txt``.

    Works for procedural folders and real PartNet-Mobility ones. Movable parts are the child links
    of revolute, prismatic and continuous joints (continuous joints and infinite limits are
    clipped to +-10, as the released code does), in URDF joint order.
    """
    root = Path(folder)
    if not root.is_dir():
        raise AssetError(f"{root}: expected an asset folder (mobility.urdf, meta.json, semantics.txt)")
    robot = load_robot(root)
    urdf = root / "mobility.urdf"
    meta_path = root / "meta.json"
    if not meta_path.is_file():
        raise AssetError(f"{meta_path}: missing; expected a meta.json with 'model_cat'")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as e:
        raise AssetError(f"{meta_path}: expected JSON ({e})") from e
    if not isinstance(meta, dict) or "model_cat" not in meta:
        raise AssetError(f"{meta_path}: expected a JSON object with 'model_cat' (the category)")
    try:
        category = get_category(str(meta["model_cat"])).name
    except AssetError as e:
        raise AssetError(f"{meta_path}: 'model_cat': {e}") from e
    link_names = {lk.name for lk in robot.links}
    sem_path = root / "semantics.txt"
    if sem_path.is_file():
        sem = read_semantics(sem_path, link_names)
    elif (root / "mobility_v2.json").is_file():
        sem = _semantics_from_mobility_v2(root / "mobility_v2.json")
    else:
        sem = {}
    parts = []
    stated = {p["link"]: p for p in meta.get("parts", []) or [] if isinstance(p, dict) and "link" in p}
    for j in robot.joints:
        if not j.movable:
            continue
        lo, hi = j.clipped_limits()
        st = stated.get(j.child, {})
        parts.append(
            MovablePart(
                link_name=j.child,
                joint_name=j.name,
                joint_type="prismatic" if j.type == "prismatic" else "revolute",
                semantic=sem.get(j.child, ("", "part"))[1],
                lower=float(lo),
                upper=float(hi),
                friction=float(j.friction) if j.friction > 0 else None,
                mass=_positive(st.get("mass_kg")),
                drag=_positive(st.get("drag_ns_per_m"), allow_zero=True),
                lever=_positive(st.get("lever")),
            )
        )
    if not parts:
        kinds = sorted({j.type for j in robot.joints}) or ["none"]
        raise AssetError(
            f"{urdf}: expected at least one revolute, prismatic or continuous joint (a movable part); "
            f"found joint types {kinds}"
        )
    diag = meta.get("bbox_diagonal")
    if diag is None or not math.isfinite(float(diag)):
        lo, hi = closed_bbox(robot, root)
        diag = float(np.linalg.norm(hi - lo))
    source = "procedural" if meta.get("generator") == "robmrag-procedural" else "partnet-mobility"
    rest = {k: v for k, v in meta.items()}
    return AssetInfo(
        category=category,
        instance_id=str(meta.get("instance_id", root.name)),
        root=root,
        urdf_path=urdf,
        parts=tuple(parts),
        source=source,  # type: ignore[arg-type]
        bbox_diagonal=float(diag),
        meta=rest,
    )


def _positive(v: object, allow_zero: bool = False) -> float | None:
    """``v`` as a float when it is a finite number > 0 (>= 0 with ``allow_zero``), else None."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        return None
    return float(v) if (v > 0 or (allow_zero and v == 0)) else None


def part_position(asset: AssetInfo, link_name: str) -> str | None:
    """Where a part sits (``top``, ``left``, ...), as the procedural generator recorded it."""
    for p in asset.meta.get("parts", []) or []:
        if isinstance(p, dict) and p.get("link") == link_name:
            return p.get("position")
    return None
