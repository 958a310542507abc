"""The KB record schema: one row per manipulation case K_e = (I_e, F_ctc, F_suc, p_e, D_e).

Every record has the 2D part: the instruction ``I_e``, the observation image, the contact frame
``F_ctc``, optionally the completion frame ``F_suc``, the contact pixel ``p_e = (row, col)`` and
a 2D pull arrow in the image (unit ``(d_row, d_col)`` and a length in pixels). Simulation records
also hold the 3D part: ``D_e = (d_u, d_f)`` (gripper up and forward directions, camera frame: x
forward, y left, z up; see :mod:`robmrag.sim.camera`), depth, instance mask, intrinsics,
``cam2world``, the replayable :class:`~robmrag.sim.types.EpisodeSpec` and the pull's outcome.

Column groups (:data:`COLUMNS`):

- ``common``: required and non-null for every source;
- ``optional``: may be null anywhere (``image_suc``, asset folder and content hash, origin);
- ``sim``: required for ``source == "sim"``, **null for every 2D-only source**;
- ``camera``: required for ``sim``, null for the stand-ins, optional for real external cases
  (a case may come with depth and intrinsics).

Sources (:data:`SOURCES`): ``sim``; the embedded stand-ins ``robotic-standin`` and
``internet-standin`` (``standin`` is true: simulated data in another style standing in for real
robotic and Internet data, never to be reported as real); real imported cases ``robotic`` and
``internet``. Paths are relative to the KB folder. The schema version lives in the Parquet
file's key-value metadata (:data:`VERSION_KEY`); :func:`check_version` rejects other versions.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robmrag.errors import RobMRAGError

#: Version of this schema; bump it whenever a column changes meaning or type.
SCHEMA_VERSION = 1
#: Key of the schema version in the Parquet key-value metadata.
VERSION_KEY = "robmrag.kb.schema_version"

SIM_SOURCE = "sim"
STANDIN_SOURCES = ("robotic-standin", "internet-standin")
REAL_EXTERNAL_SOURCES = ("robotic", "internet")
SOURCES = (SIM_SOURCE, *STANDIN_SOURCES, *REAL_EXTERNAL_SOURCES)
#: The image kinds of a record and the column holding each path.
IMAGE_COLUMNS = {"obs": "image_obs", "ctc": "image_ctc", "suc": "image_suc",
                 "mask": "image_mask", "depth": "image_depth"}


class KBSchemaError(RobMRAGError, ValueError):
    """A KB index or record does not follow the schema (the message names record and column)."""


class KBVersionError(KBSchemaError):
    """The KB was written with another schema version."""


class KBImageError(RobMRAGError, OSError):
    """An image (or depth map) of a record is missing or cannot be read."""


@dataclass(frozen=True)
class Column:
    """One column: its group, Python/Arrow type and a description.

    Attributes:
        name: Column name.
        group: ``common``, ``optional``, ``sim`` or ``camera`` (see the module docstring).
        kind: ``str``, ``int``, ``float``, ``bool`` or ``floats16`` (a list of 16 floats).
        doc: What it holds.
    """

    name: str
    group: str
    kind: str
    doc: str


COLUMNS: tuple[Column, ...] = (
    Column("record_id", "common", "str", "unique id, e.g. sim/Door/pg0003/t0004"),
    Column("source", "common", "str", f"one of {SOURCES}"),
    Column("standin", "common", "bool", "true for the embedded stand-ins of real data"),
    Column("category", "common", "str", "category name ('' when an external case has none)"),
    Column("object_name", "common", "str", "the object's noun, e.g. 'cabinet' (text retrieval)"),
    Column("instance_id", "common", "str", "asset instance id ('' for real external cases)"),
    Column("instruction", "common", "str", "the task text I_e"),
    Column("semantic", "common", "str", "the manipulated part, e.g. 'drawer' ('' if unknown)"),
    Column("height", "common", "int", "image height in pixels"),
    Column("width", "common", "int", "image width in pixels"),
    Column("contact_row", "common", "int", "p_e row (pixel of the observation)"),
    Column("contact_col", "common", "int", "p_e column"),
    Column("arrow_drow", "common", "float", "2D pull direction in the image, row component (unit)"),
    Column("arrow_dcol", "common", "float", "2D pull direction, column component (unit)"),
    Column("arrow_len_px", "common", "float", "length of the drawn arrow in pixels"),
    Column("image_obs", "common", "str", "observation image (PNG; clean, no annotation)"),
    Column("image_ctc", "common", "str", "contact frame F_ctc (gripper at contact, or a sketch)"),
    Column("meta_json", "common", "str", "JSON object: object/part/style metadata"),
    Column("image_suc", "optional", "str", "completion frame F_suc (null if none)"),
    Column("asset_dir", "optional", "str", "asset folder (project-relative; null if none)"),
    Column("asset_hash", "optional", "str", "content hash of the asset (leakage check)"),
    Column("origin", "optional", "str", "where the case came from (generator or case file)"),
    Column("up_x", "sim", "float", "d_u: gripper up (approach, into the surface), camera x"),
    Column("up_y", "sim", "float", "d_u camera y"),
    Column("up_z", "sim", "float", "d_u camera z"),
    Column("fwd_x", "sim", "float", "d_f: gripper forward, camera x"),
    Column("fwd_y", "sim", "float", "d_f camera y"),
    Column("fwd_z", "sim", "float", "d_f camera z"),
    Column("cam2world", "sim", "floats16", "4x4 camera-to-world pose, row-major"),
    Column("link_name", "sim", "str", "the pulled link"),
    Column("joint_name", "sim", "str", "its joint"),
    Column("joint_type", "sim", "str", "revolute or prismatic"),
    Column("dq", "sim", "float", "target joint displacement of the pull (rad or m)"),
    Column("dq_rel", "sim", "float", "dq / joint range"),
    Column("direction_dot", "sim", "float", "-up_world . unit(contact displacement)"),
    Column("gripper_px", "sim", "int", "pixels of the gripper visible in F_ctc"),
    Column("episode_json", "sim", "str", "the replayable EpisodeSpec (JSON)"),
    Column("image_depth", "camera", "str", "depth .npy (metres along camera x, 0 off-object)"),
    Column("image_mask", "camera", "str", "instance mask PNG (255 = object)"),
    Column("fx", "camera", "float", "intrinsics fx (pixels)"),
    Column("fy", "camera", "float", "intrinsics fy"),
    Column("cx", "camera", "float", "intrinsics cx"),
    Column("cy", "camera", "float", "intrinsics cy"),
)
COLUMN_NAMES = tuple(c.name for c in COLUMNS)
_BY_NAME = {c.name: c for c in COLUMNS}
_KIND_TEXT = {"str": "a string", "int": "an integer", "float": "a finite number",
              "bool": "true or false", "floats16": "a list of 16 finite numbers"}


def arrow_schema() -> Any:
    """The ``pyarrow`` schema of ``index.parquet`` (with the version in its metadata)."""
    import pyarrow as pa

    types = {"str": pa.string(), "int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(),
             "floats16": pa.list_(pa.float64())}
    return pa.schema([pa.field(c.name, types[c.kind], nullable=c.group != "common")
                      for c in COLUMNS], metadata={VERSION_KEY: str(SCHEMA_VERSION)})


def _ok(kind: str, v: Any) -> bool:
    if kind == "str":
        return isinstance(v, str)
    if kind == "bool":
        return isinstance(v, bool | np.bool_)
    if kind == "int":
        return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)
    if kind == "float":
        return (isinstance(v, int | float | np.integer | np.floating)
                and not isinstance(v, bool | np.bool_) and math.isfinite(float(v)))
    if kind == "floats16":
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            return False
        return a.shape == (16,) and bool(np.isfinite(a).all())
    raise AssertionError(kind)


def _is_null(v: Any) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def _required_groups(source: str) -> tuple[set[str], set[str]]:
    """(groups that must be non-null, groups that must be null) for ``source``."""
    if source == SIM_SOURCE:
        return {"common", "sim", "camera"}, set()
    if source in STANDIN_SOURCES:
        return {"common"}, {"sim", "camera"}
    return {"common"}, {"sim"}


def validate_record(row: Mapping[str, Any], where: str = "KB", i: int | None = None) -> None:
    """Check one row against the schema.

    Args:
        row: Column -> value.
        where: What to name in errors (a file).
        i: Row number, for the message.

    Raises:
        KBSchemaError: Naming the record, its source, the column and what was expected.
    """
    rid = row.get("record_id", "?")
    src = row.get("source")
    head = f"{where}: record {rid!r}" + (f" (row {i})" if i is not None else "")
    missing = [c for c in COLUMN_NAMES if c not in row]
    if missing:
        raise KBSchemaError(f"{head}: missing columns {missing}")
    unknown = sorted(set(row) - set(COLUMN_NAMES))
    if unknown:
        raise KBSchemaError(f"{head}: unknown columns {unknown}; expected only {list(COLUMN_NAMES)}")
    if src not in SOURCES:
        raise KBSchemaError(f"{head}: column 'source': expected one of {list(SOURCES)}, got {src!r}")
    head = f"{head}, source {src!r}"
    must, must_not = _required_groups(src)
    for c in COLUMNS:
        v = row[c.name]
        if _is_null(v):
            if c.group in must:
                raise KBSchemaError(
                    f"{head}: column {c.name!r} ({c.doc}): required for this source, got null")
            continue
        if c.group in must_not:
            raise KBSchemaError(
                f"{head}: column {c.name!r}: expected null (a 2D-only source has no "
                f"{'3D pull data' if c.group == 'sim' else 'depth/intrinsics'}), got {v!r}")
        if not _ok(c.kind, v):
            raise KBSchemaError(
                f"{head}: column {c.name!r}: expected {_KIND_TEXT[c.kind]}, got {v!r}")
    intr = [_is_null(row[k]) for k in ("fx", "fy", "cx", "cy")]
    if any(intr) and not all(intr):
        raise KBSchemaError(f"{head}: columns 'fx'/'fy'/'cx'/'cy': expected all four intrinsics "
                            "or none")
    if not _is_null(row["image_depth"]) and all(intr):
        raise KBSchemaError(f"{head}: column 'image_depth': a depth map needs the intrinsics "
                            "(fx, fy, cx, cy) to be lifted to 3D; got none")
    if bool(row["standin"]) != (src in STANDIN_SOURCES):
        raise KBSchemaError(
            f"{head}: column 'standin': expected {src in STANDIN_SOURCES} for this source")
    if not row["instruction"].strip():
        raise KBSchemaError(f"{head}: column 'instruction': expected a non-empty task text")
    if not row["image_obs"] or not row["image_ctc"]:
        raise KBSchemaError(f"{head}: columns 'image_obs'/'image_ctc': expected file paths")
    h, w = int(row["height"]), int(row["width"])
    if h < 1 or w < 1:
        raise KBSchemaError(f"{head}: columns 'height'/'width': expected >= 1, got {(h, w)}")
    r, c = int(row["contact_row"]), int(row["contact_col"])
    if not (0 <= r < h and 0 <= c < w):
        raise KBSchemaError(f"{head}: columns 'contact_row'/'contact_col': expected a pixel "
                            f"inside the {h}x{w} image, got {(r, c)}")
    n = math.hypot(float(row["arrow_drow"]), float(row["arrow_dcol"]))
    if abs(n - 1.0) > 1e-3:
        raise KBSchemaError(f"{head}: columns 'arrow_drow'/'arrow_dcol': expected a unit 2D "
                            f"vector, got length {n:.4f}")
    if src == SIM_SOURCE:
        for name in ("up", "fwd"):
            v = np.array([row[f"{name}_{a}"] for a in "xyz"], dtype=np.float64)
            if abs(np.linalg.norm(v) - 1.0) > 1e-3:
                raise KBSchemaError(f"{head}: columns '{name}_x/y/z': expected a unit 3D vector, "
                                    f"got length {np.linalg.norm(v):.4f}")
    try:
        meta = json.loads(row["meta_json"])
    except ValueError as e:
        raise KBSchemaError(f"{head}: column 'meta_json': expected a JSON object ({e})") from None
    if not isinstance(meta, dict):
        raise KBSchemaError(f"{head}: column 'meta_json': expected a JSON object, got {meta!r}")


def validate_records(rows: Sequence[Mapping[str, Any]], where: str = "KB") -> None:
    """Validate every row and the uniqueness of ``record_id``.

    Raises:
        KBSchemaError: The first problem found.
    """
    seen: dict[str, int] = {}
    for i, row in enumerate(rows):
        validate_record(row, where, i)
        rid = row["record_id"]
        if rid in seen:
            raise KBSchemaError(f"{where}: record {rid!r} (row {i}): duplicate record_id "
                                f"(first at row {seen[rid]})")
        seen[rid] = i


def check_version(metadata: Mapping[bytes, bytes] | None, where: str) -> int:
    """The schema version of a Parquet file's metadata; any other version than ours raises.

    Raises:
        KBVersionError: Older, newer or missing version, with what to do.
    """
    raw = (metadata or {}).get(VERSION_KEY.encode())
    got = int(raw) if raw is not None and raw.decode().isdigit() else None
    if got != SCHEMA_VERSION:
        what = "no schema version" if got is None else f"KB schema version {got}"
        hint = ("older than this robmrag" if got is not None and got < SCHEMA_VERSION else
                "not what this robmrag reads")
        raise KBVersionError(
            f"{where}: written with {what} ({hint}); this robmrag reads version "
            f"{SCHEMA_VERSION}. Rebuild the KB: `dvc repro kb` (or `python -m robmrag.nb kb`)")
    return got


def check_table_schema(schema: Any, where: str) -> None:
    """Check an Arrow schema read from disk: every column present with its type.

    Raises:
        KBSchemaError: Naming the missing column or the column of the wrong type.
    """
    want = arrow_schema()
    names = set(schema.names)
    missing = [n for n in want.names if n not in names]
    if missing:
        raise KBSchemaError(f"{where}: missing required columns {missing}")
    for f in want:
        got = schema.field(f.name).type
        if got != f.type and not (str(f.type) == "string" and str(got) == "large_string"):
            raise KBSchemaError(f"{where}: column {f.name!r}: expected dtype {f.type}, got {got}")


# ----------------------------------------------------------------------------- typed view
@dataclass(frozen=True)
class KBRecord:
    """One knowledge-base case, typed (a row of ``index.parquet``).

    Attributes:
        record_id: Unique id.
        source: One of :data:`SOURCES`.
        standin: Whether it is an embedded stand-in of real data.
        category: Category ('' if unknown).
        object_name: The object's noun.
        instance_id: Asset instance ('' for real external cases).
        instruction: I_e.
        semantic: Manipulated part ('' if unknown).
        height: Image height.
        width: Image width.
        contact_px: p_e = (row, col).
        arrow: Unit 2D pull direction (d_row, d_col) in the image.
        arrow_len_px: Length of the drawn arrow.
        images: ``kind -> path relative to the KB folder`` for the kinds present
            (``obs``, ``ctc``, ``suc``, ``mask``, ``depth``).
        meta: Object/part/style metadata.
        up_cam: d_u in the camera frame (sim only, else ``None``).
        forward_cam: d_f in the camera frame (sim only).
        intrinsics: 3x3 pinhole matrix, where known.
        cam2world: 4x4 camera pose (sim only).
        link_name: Pulled link (sim only).
        joint_name: Its joint (sim only).
        joint_type: ``revolute``/``prismatic`` (sim only).
        dq: Joint displacement of the pull (sim only).
        dq_rel: ``dq / range`` (sim only).
        direction_dot: Pull direction agreement (sim only).
        gripper_px: Gripper pixels visible in F_ctc (sim only).
        episode: The replayable episode (sim only).
        asset_dir: Asset folder (project-relative), if any.
        asset_hash: Asset content hash, if any.
        origin: Provenance text, if any.
    """

    record_id: str
    source: str
    standin: bool
    category: str
    object_name: str
    instance_id: str
    instruction: str
    semantic: str
    height: int
    width: int
    contact_px: tuple[int, int]
    arrow: tuple[float, float]
    arrow_len_px: float
    images: dict[str, str] = field(compare=False)
    meta: dict = field(compare=False)
    up_cam: tuple[float, float, float] | None = None
    forward_cam: tuple[float, float, float] | None = None
    intrinsics: np.ndarray | None = field(default=None, compare=False)
    cam2world: np.ndarray | None = field(default=None, compare=False)
    link_name: str | None = None
    joint_name: str | None = None
    joint_type: str | None = None
    dq: float | None = None
    dq_rel: float | None = None
    direction_dot: float | None = None
    gripper_px: int | None = None
    episode: Any = field(default=None, compare=False)
    asset_dir: str | None = None
    asset_hash: str | None = None
    origin: str | None = None

    @property
    def has_3d(self) -> bool:
        """Whether the record has the 3D pull ``D_e`` (simulation records)."""
        return self.up_cam is not None

    @property
    def key(self) -> str:
        """``<category>/<instance_id>`` (the asset key; '' parts for external cases)."""
        return f"{self.category}/{self.instance_id}"

    def pose_action(self) -> Any:
        """The record's pull as a :class:`~robmrag.sim.types.PoseAction` (sim records only).

        Raises:
            KBSchemaError: The record is 2D-only.
        """
        from robmrag.sim.types import PoseAction

        if self.up_cam is None or self.forward_cam is None:
            raise KBSchemaError(f"record {self.record_id!r} (source {self.source!r}) is 2D-only: "
                                "it has no 3D gripper directions")
        return PoseAction((float(self.contact_px[0]), float(self.contact_px[1])),
                          self.up_cam, self.forward_cam)

    @classmethod
    def from_row(cls, row: Mapping[str, Any]) -> KBRecord:
        """Build from a validated row."""
        def opt(name: str) -> Any:
            v = row.get(name)
            return None if _is_null(v) else v

        def vec(prefix: str) -> tuple[float, float, float] | None:
            vals = [opt(f"{prefix}_{a}") for a in "xyz"]
            return None if any(v is None for v in vals) else tuple(float(v) for v in vals)

        K = None
        if opt("fx") is not None:
            K = np.array([[row["fx"], 0.0, row["cx"]], [0.0, row["fy"], row["cy"]],
                          [0.0, 0.0, 1.0]], dtype=np.float64)
        c2w = opt("cam2world")
        c2w = None if c2w is None else np.asarray(c2w, dtype=np.float64).reshape(4, 4)
        ep = opt("episode_json")
        if ep is not None:
            from robmrag.sim.types import EpisodeSpec

            ep = EpisodeSpec.from_dict(json.loads(ep))
        images = {k: str(row[c]) for k, c in IMAGE_COLUMNS.items() if opt(c)}

        def num(name: str, tp: type) -> Any:
            v = opt(name)
            return None if v is None else tp(v)

        return cls(
            record_id=str(row["record_id"]), source=str(row["source"]),
            standin=bool(row["standin"]), category=str(row["category"]),
            object_name=str(row["object_name"]), instance_id=str(row["instance_id"]),
            instruction=str(row["instruction"]), semantic=str(row["semantic"]),
            height=int(row["height"]), width=int(row["width"]),
            contact_px=(int(row["contact_row"]), int(row["contact_col"])),
            arrow=(float(row["arrow_drow"]), float(row["arrow_dcol"])),
            arrow_len_px=float(row["arrow_len_px"]), images=images,
            meta=json.loads(row["meta_json"]), up_cam=vec("up"), forward_cam=vec("fwd"),
            intrinsics=K, cam2world=c2w, link_name=opt("link_name"),
            joint_name=opt("joint_name"), joint_type=opt("joint_type"),
            dq=num("dq", float), dq_rel=num("dq_rel", float),
            direction_dot=num("direction_dot", float), gripper_px=num("gripper_px", int),
            episode=ep, asset_dir=opt("asset_dir"), asset_hash=opt("asset_hash"),
            origin=opt("origin"),
        )


def empty_row() -> dict[str, Any]:
    """A row with every column null (fill it, then :func:`validate_record`)."""
    return dict.fromkeys(COLUMN_NAMES)


def describe_columns(groups: Iterable[str] | None = None) -> str:
    """The schema as Markdown lines ``- name (group, kind): doc`` (for docs and reports)."""
    g = set(groups) if groups is not None else None
    return "\n".join(f"- `{c.name}` ({c.group}, {c.kind}): {c.doc}" for c in COLUMNS
                     if g is None or c.group in g)
