"""The robotic and Internet sources of the KB: an importer for REAL external cases, and the
embedded 2D-only STAND-INS that fill those sources where no real data is on disk.

Real external cases (importer)
==============================
A case folder holds images and one JSON file per case (any file name ending in ``.json``,
searched recursively, in sorted order). Paths inside a JSON are relative to that JSON's folder.
Keys (unknown keys are rejected, so typos are caught):

====================  ========  =============================================================
key                   required  value
====================  ========  =============================================================
``instruction``       yes       the task text, e.g. ``"lift the lid of the toilet"``
``image``             yes       the frame at contact (RGB image file; PNG/JPEG/...), without
                                annotation: it becomes the record's observation image
``contact``           yes       the 2D contact ``[row, col]`` in pixels of ``image``
                                (row 0 at the top)
``arrow``             one of    the 2D pull direction ``[d_row, d_col]`` (any non-zero length;
                      these     normalised), drawn with a default length of 18% of the image
``arrow_end``         two       or the arrow's end point ``[row, col]`` in pixels
``category``          no        one of the 30 categories (``robmrag/data/categories.yaml``), or
                                another CamelCase name, or ``null``
``object_name``       no*       the object's noun (``"toilet"``); *required when ``category``
                                is not one of the 30 (else its first name is used)
``semantic``          no        the part moved (``"lid"``)
``source``            no        ``"robotic"`` (robot or human-object interaction video, e.g.
                                HOI4D) or ``"internet"``; default: the importer's argument
``completion_image``  no        the frame after the task (F_suc)
``contact_image``     no        the contact frame as it should be shown (e.g. already
                                annotated); default: ``image`` with the arrow sketch drawn
``depth``             no        a ``.npy`` HxW float depth map in metres (along the viewing
                                axis), same size as ``image``; needs ``intrinsics``
``intrinsics``        no        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` or
                                ``{"fx": .., "fy": .., "cx": .., "cy": ..}`` in pixels
``origin``            no        where the case came from (dataset, video URL, frame), for citing
``license``           no        its licence
====================  ========  =============================================================

Errors (:class:`ExternalCaseError`) name the case file, the key and what was expected. Imported
records have ``standin = false`` and no 3D gripper directions (2D contact and arrow only).

Embedded stand-ins
==================
No real robotic or Internet data ships here, so the pipeline generates **stand-ins**, named as
such everywhere (sources ``robotic-standin`` and ``internet-standin``, ``standin = true``,
figure titles): 2D-only records of NEW procedural instances (ids ``ext-r####`` / ``ext-i####``,
generated into the KB folder with seeds of their own, never library instances), of categories
the simulation source lacks (unseen ones such as Toilet, Kettle, Faucet, WashingMachine) and
some seen ones, in a visibly different style:

- ``robotic-standin`` (stands in for HOI4D-like robot/human interaction footage): warm, dim
  lights; warm colour grading, sensor noise and slight blur; a wall-and-table background; a low,
  wide camera (fovy 50, elevation 10-25 deg); the contact frame shows the gripper at contact with
  a green arrow sketch;
- ``internet-standin`` (stands in for instructional videos and animations): flat bright light;
  posterised, hue-shifted colours with dark outlines; a pastel gradient background; a high,
  narrow camera (fovy 28, elevation 45-65 deg); the contact frame is the still with a red arrow
  sketch (no robot); the completion frame has the gripper removed.

The pull behind a stand-in is computed in simulation with the oracle (that is how its 2D
contact and arrow are known to be valid), but only 2D results are stored: no depth, intrinsics,
camera pose or 3D directions.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from robmrag.errors import RobMRAGError
from robmrag.kb.sim_source import (
    ARROW_FRACTION,
    KBTrial,
    LightStyle,
    file_stem,
    image_rel,
    instruction_for,
    oracle_pull,
    pull_arrow,
    rel_to,
    render_contact_frame,
    save_png,
)
from robmrag.kb.sketch import draw_arrow_sketch

# ============================================================================ stand-in styles


@dataclass(frozen=True)
class StandinStyle:
    """How a stand-in source looks.

    Attributes:
        name: Style label (stored in the record's metadata).
        lights: Scene lights.
        camera: Overrides of the ``camera`` section (fov, elevation, distance, azimuth).
        arrow_color: Colour of the arrow sketch.
        gripper_in_contact_frame: Whether F_ctc shows the gripper at contact (robot footage) or
            only the still with the sketch (Internet stills/animations).
        gripper_in_completion_frame: Whether F_suc keeps the gripper.
    """

    name: str
    lights: LightStyle
    camera: dict
    arrow_color: tuple[int, int, int]
    gripper_in_contact_frame: bool
    gripper_in_completion_frame: bool


STYLES: dict[str, StandinStyle] = {
    "robotic-standin": StandinStyle(
        name="warm-dim footage (robotic-data stand-in)",
        lights=LightStyle(
            ambient=(0.26, 0.22, 0.17),
            directional=(((0.6, -1.0, -0.5), (0.85, 0.62, 0.38)),),
            points=(((-1.5, 1.2, 1.6), (0.9, 0.6, 0.35)),),
        ),
        camera={"fovy_deg": 50.0, "theta_range": (0.75 * math.pi, 1.25 * math.pi),
                "phi_range": (0.17, 0.44), "dist_range": (3.4, 4.2)},
        arrow_color=(40, 215, 70),
        gripper_in_contact_frame=True,
        gripper_in_completion_frame=True,
    ),
    "internet-standin": StandinStyle(
        name="flat animation still (Internet-data stand-in)",
        lights=LightStyle(ambient=(0.78, 0.78, 0.78),
                          directional=(((0.0, 0.3, -1.0), (0.35, 0.35, 0.35)),)),
        camera={"fovy_deg": 28.0, "theta_range": (0.62 * math.pi, 1.38 * math.pi),
                "phi_range": (0.79, 1.13), "dist_range": (5.8, 6.8)},
        arrow_color=(225, 30, 30),
        gripper_in_contact_frame=False,
        gripper_in_completion_frame=False,
    ),
}
#: Instance-id prefix of each stand-in source (cannot collide with the library's ``pgNNNN``).
ID_PREFIX = {"robotic-standin": "ext-r", "internet-standin": "ext-i"}
_PASTELS = ((196, 222, 240), (246, 214, 222), (222, 240, 206), (250, 236, 200), (226, 214, 246))


def standin_seed(seed: int, source: str, category_index: int, i: int) -> int:
    """Generator seed of stand-in instance ``i`` (its own stream, not the library's)."""
    tag = 31 if source == "robotic-standin" else 32
    return int(np.random.SeedSequence([int(seed), 30, tag, int(category_index), int(i)])
               .generate_state(1)[0])


def generate_standin_assets(kb_dir: str | Path, source: str, category: str, n: int,
                            seed: int, families: list[str] | None = None) -> list[Any]:
    """Generate (or reuse, same bytes) the ``n`` stand-in instances of a category, built from
    ``families`` round-robin (``None``: any family, a seeded draw per instance; ``[]``: none).

    They live in ``kb_dir/standin_assets/<source>/<Category>/ext-r0000`` etc. The kb stage passes
    the families no test instance uses (:func:`robmrag.assets.library.standin_families`).
    """
    from robmrag.assets import generate_asset, get_category

    if families is not None and not families:
        return []
    out = []
    for i in range(n):
        iid = f"{ID_PREFIX[source]}{i:04d}"
        folder = Path(kb_dir) / "standin_assets" / source / category / iid
        fam = families[i % len(families)] if families else None
        out.append(generate_asset(category, iid, standin_seed(seed, source, get_category(
            category).index, i), folder, family=fam))
    return out


def _lowfreq(h: int, w: int, rng: np.random.Generator, cells: int = 6) -> np.ndarray:
    g = rng.normal(size=(cells, cells)).astype(np.float32)
    im = Image.fromarray(g).resize((w, h), Image.Resampling.BICUBIC)
    return np.asarray(im, dtype=np.float32)


def make_background(h: int, w: int, source: str, rng: np.random.Generator) -> np.ndarray:
    """The non-white background of a stand-in style (HxWx3 float in [0, 255])."""
    rows = np.arange(h, dtype=np.float32)[:, None]
    cols = np.arange(w, dtype=np.float32)[None, :]
    if source == "robotic-standin":
        wall = np.array([112, 104, 96], np.float32)
        table = np.array([138, 98, 64], np.float32)
        edge = h * rng.uniform(0.58, 0.7) + (cols - w / 2) * rng.uniform(-0.08, 0.08)
        t = 0.5 * (1.0 + np.tanh((rows - edge) / 4.0))
        bg = wall * (1 - t[..., None]) + table * t[..., None]
        bg += 10.0 * _lowfreq(h, w, rng)[..., None]
        grain = np.sin(cols * 0.9 + 3 * _lowfreq(h, w, rng)) * 4.0 * t
        return bg + grain[..., None]
    i, j = rng.choice(len(_PASTELS), size=2, replace=False)
    top, bottom = np.array(_PASTELS[i], np.float32), np.array(_PASTELS[j], np.float32)
    t = (rows / max(h - 1, 1))[..., None] * np.ones((1, w, 1), np.float32)
    bg = top * (1 - t) + bottom * t
    r = np.hypot((rows - h / 2) / h, (cols - w / 2) / w)
    return bg * (1.0 - 0.18 * r[..., None] ** 2)


def _hue_rotate(rgb: np.ndarray, angle: float) -> np.ndarray:
    """Rotate hues by ``angle`` rad (RGB-space rotation about the grey axis)."""
    c, s = math.cos(angle), math.sin(angle)
    k = 1.0 / 3.0
    sq = math.sqrt(k)
    m = np.array([
        [c + (1 - c) * k, k * (1 - c) - sq * s, k * (1 - c) + sq * s],
        [k * (1 - c) + sq * s, c + k * (1 - c), k * (1 - c) - sq * s],
        [k * (1 - c) - sq * s, k * (1 - c) + sq * s, c + k * (1 - c)],
    ], dtype=np.float32)
    return rgb @ m.T


def stylize(rgb: np.ndarray, depth: np.ndarray, object_mask: np.ndarray, source: str,
            seed: tuple[int, ...]) -> np.ndarray:
    """Restyle a rendered frame: background, colours, noise (same ``seed`` -> same background).

    Args:
        rgb: The render (white background).
        depth: Its depth (0 = background).
        object_mask: Object pixels.
        source: ``robotic-standin`` or ``internet-standin``.
        seed: Per-record seed (the three frames of a record share the background).
    """
    from PIL import ImageFilter

    h, w = depth.shape
    rng = np.random.default_rng(list(seed))
    bg = make_background(h, w, source, rng)
    fg = depth > 0
    x = rgb.astype(np.float32)
    if source == "robotic-standin":
        x = 255.0 * (x / 255.0) ** 1.12 * np.array([1.0, 0.88, 0.72], np.float32) * 0.92
        out = np.where(fg[..., None], x, bg)
        out = np.asarray(Image.fromarray(np.clip(out, 0, 255).astype(np.uint8))
                         .filter(ImageFilter.GaussianBlur(0.7)), dtype=np.float32)
        noise = np.random.default_rng([*seed, 9]).normal(0.0, 3.5, size=out.shape)
        out = out + noise.astype(np.float32)
    else:
        x = _hue_rotate(x, float(rng.uniform(0.6, 2.4) * (1 if rng.random() < 0.5 else -1)))
        grey = x.mean(axis=-1, keepdims=True)
        x = grey + 1.5 * (x - grey)
        x = np.round(np.clip(x, 0, 255) / 255.0 * 5.0) / 5.0 * 255.0  # posterise, 6 levels
        out = np.where(fg[..., None], x, bg)
        m = Image.fromarray((fg * 255).astype(np.uint8))
        ring = (np.asarray(m.filter(ImageFilter.MaxFilter(3))) > 0) & ~fg
        inner = fg & ~(np.asarray(m.filter(ImageFilter.MinFilter(3))) > 0)
        out[ring | inner] = (40, 34, 48)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def run_standin_trial(world: Any, P: Any, t: KBTrial) -> dict:
    """Draw, pull and (on success) store one 2D-only stand-in record.

    Returns:
        A log row as :func:`robmrag.kb.sim_source.run_sim_trial` gives, the ``record`` (on
        success) holding only 2D data.
    """
    from robmrag.assets import get_category, load_asset
    from robmrag.kb.schema import empty_row
    from robmrag.sim.episodes import sample_episode
    from robmrag.sim.world import dof_joint_names

    style = STYLES[t.source]
    kb = Path(t.kb_dir)
    rid = t.record_id
    row: dict[str, Any] = {"source": t.source, "category": t.category, "trial": t.trial,
                           "instance_id": t.instance_id, "accepted": False}
    asset = load_asset(t.asset_dir)
    rng = np.random.default_rng(list(t.seed))
    cam_cfg = dataclasses.replace(P.camera, **style.camera)
    ep = sample_episode(asset, rng, P.episodes, rid, camera=cam_cfg,
                        dof_names=dof_joint_names(asset))
    world.light_style = style.lights
    try:
        acc = oracle_pull(world, asset, ep, P, np.random.default_rng([*t.seed, 1]),
                          render_final=False)
        o = acc.outcome
        row.update(o.row_fields(), oracle_pulls=acc.trials)
        if not acc.accepted:
            row["failure"] = acc.reason or o.failure
            return row
        obs, act = acc.observation, acc.action
        d2, ratio, _ = pull_arrow(obs, act)
        if ratio < P.kb.standin_min_arrow_ratio:
            row.update(failure="arrow_foreshortened", arrow_ratio=ratio)
            return row
        if not style.gripper_in_completion_frame:
            from robmrag.sim.world import PARK_POSITION

            world.teleport_gripper(np.asarray(PARK_POSITION, dtype=np.float64), np.eye(3))
        fin = world.render()
        link = acc.episode.target_link
        text, semantic, where = instruction_for(obs, asset, link, t.category,
                                                np.random.default_rng([*t.seed, 2]))
        r, c = (int(round(float(x))) for x in act.contact_px)
        if style.gripper_in_contact_frame:
            ep2 = dataclasses.replace(acc.episode, instruction=text)
            ctc, _ = render_contact_frame(world, asset, ep2, act)
        else:
            ctc = obs
    finally:
        world.light_style = None
    look = (*t.seed, 3)
    obs_rgb = stylize(obs.rgb, obs.depth, obs.object_mask, t.source, look)
    ctc_rgb = stylize(ctc.rgb, ctc.depth, ctc.object_mask, t.source, look)
    suc_rgb = stylize(fin.rgb, fin.depth, fin.object_mask, t.source, look)
    side = min(obs.depth.shape)
    length = max(0.1 * side, ARROW_FRACTION * side * ratio)
    ctc_rgb = draw_arrow_sketch(ctc_rgb, (r, c), d2, length, np.random.default_rng([*t.seed, 4]),
                                color=style.arrow_color)
    meta = {
        "generator": "robmrag.kb.external stand-in (oracle pull in simulation; 2D results only)",
        "standin_of": "robotic data (HOI4D-like)" if t.source == "robotic-standin"
        else "Internet data (instructional videos / animations)",
        "style": style.name, "position": where, "arrow_ratio": round(ratio, 4),
        "fovy_deg": cam_cfg.fovy_deg,
    }
    rec = empty_row()
    rec.update(
        record_id=rid, source=t.source, standin=True, category=t.category,
        object_name=get_category(t.category).names[0], instance_id=t.instance_id,
        instruction=text, semantic=semantic, height=int(obs.rgb.shape[0]),
        width=int(obs.rgb.shape[1]), contact_row=r, contact_col=c,
        arrow_drow=float(d2[0]), arrow_dcol=float(d2[1]), arrow_len_px=float(length),
        meta_json=json.dumps(meta, sort_keys=True),
        image_obs=save_png(kb, image_rel(t.source, t.category, rid, "obs"), obs_rgb),
        image_ctc=save_png(kb, image_rel(t.source, t.category, rid, "ctc"), ctc_rgb),
        image_suc=save_png(kb, image_rel(t.source, t.category, rid, "suc"), suc_rgb),
        asset_dir=rel_to(asset.root, t.project_dir), asset_hash=t.asset_hash,
        origin=f"STAND-IN generated by robmrag ({style.name})",
    )
    row.update(accepted=True, record=rec)
    return row


# ============================================================================ real importer


class ExternalCaseError(RobMRAGError, ValueError):
    """An external case JSON is malformed: the message names the file, the key and what was
    expected."""

    def __init__(self, case_file: str | Path, key: str, expected: str, got: Any = None) -> None:
        self.case_file, self.key, self.expected, self.got = str(case_file), key, expected, got
        got_txt = "" if got is None else f" (got {got!r})"
        super().__init__(f"{case_file}: '{key}': expected {expected}{got_txt}")


_KEYS = {"instruction", "image", "contact", "arrow", "arrow_end", "category", "object_name",
         "semantic", "source", "completion_image", "contact_image", "depth", "intrinsics",
         "origin", "license"}
_CAMEL = re.compile(r"^[A-Z][A-Za-z0-9]*$")


@dataclass(frozen=True)
class ExternalCase:
    """One validated external case (paths resolved).

    Attributes:
        case_file: The JSON file.
        source: ``robotic`` or ``internet``.
        instruction: Task text.
        image: Frame at contact (becomes the observation image).
        height: Its height.
        width: Its width.
        contact: ``(row, col)``.
        arrow: Unit ``(d_row, d_col)``.
        arrow_len_px: Drawn length.
        category: Category or ''.
        object_name: Object noun.
        semantic: Part or ''.
        completion_image: F_suc file or ``None``.
        contact_image: F_ctc file as given, or ``None`` (then drawn).
        depth: Depth ``.npy`` or ``None``.
        intrinsics: ``(fx, fy, cx, cy)`` or ``None``.
        origin: Provenance text.
        license: Licence text.
    """

    case_file: Path
    source: str
    instruction: str
    image: Path
    height: int
    width: int
    contact: tuple[int, int]
    arrow: tuple[float, float]
    arrow_len_px: float
    category: str
    object_name: str
    semantic: str
    completion_image: Path | None
    contact_image: Path | None
    depth: Path | None
    intrinsics: tuple[float, float, float, float] | None
    origin: str
    license: str


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(float(v))


def _pair(f: Path, key: str, v: Any) -> tuple[float, float]:
    if not (isinstance(v, list | tuple) and len(v) == 2 and all(_num(x) for x in v)):
        raise ExternalCaseError(f, key, "a list of two numbers [row, col]", got=v)
    return float(v[0]), float(v[1])


def _image_file(f: Path, key: str, v: Any) -> tuple[Path, tuple[int, int]]:
    from PIL import UnidentifiedImageError

    if not isinstance(v, str) or not v:
        raise ExternalCaseError(f, key, "an image file name (relative to the JSON's folder)",
                                got=v)
    p = (f.parent / v).resolve()
    if not p.is_file():
        raise ExternalCaseError(f, key, f"an existing image file; {p} does not exist", got=v)
    try:
        with Image.open(p) as im:
            im.verify()
        with Image.open(p) as im:
            size = im.size
    except (UnidentifiedImageError, OSError, SyntaxError) as e:
        raise ExternalCaseError(f, key, f"a readable image; {p} is not ({e})", got=v) from None
    return p, (size[1], size[0])


def validate_case(case_file: str | Path, data: Any, default_source: str = "internet"
                  ) -> ExternalCase:
    """Validate one parsed case JSON.

    Args:
        case_file: The JSON file (for messages and relative paths).
        data: Its parsed content.
        default_source: Source when the case does not name one.

    Raises:
        ExternalCaseError: Naming the file, the key and what was expected.
    """
    from robmrag.assets import category_names, get_category

    f = Path(case_file)
    if not isinstance(data, Mapping):
        raise ExternalCaseError(f, "<top level>", "a JSON object with the case's keys",
                                got=type(data).__name__)
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise ExternalCaseError(f, unknown[0], f"one of the keys {sorted(_KEYS)}")
    for k in ("instruction", "image", "contact"):
        if k not in data:
            raise ExternalCaseError(f, k, "a value (required key is missing)")
    text = data["instruction"]
    if not isinstance(text, str) or not text.strip():
        raise ExternalCaseError(f, "instruction", "a non-empty task text", got=text)
    source = data.get("source", default_source)
    if source not in ("robotic", "internet"):
        raise ExternalCaseError(f, "source", "'robotic' or 'internet'", got=source)
    image, (h, w) = _image_file(f, "image", data["image"])
    r, c = _pair(f, "contact", data["contact"])
    if not (0 <= r < h and 0 <= c < w):
        raise ExternalCaseError(f, "contact", f"a pixel [row, col] inside the {h}x{w} image",
                                got=data["contact"])
    has_arrow, has_end = "arrow" in data, "arrow_end" in data
    if has_arrow == has_end:
        raise ExternalCaseError(f, "arrow", "exactly one of 'arrow' [d_row, d_col] or "
                                "'arrow_end' [row, col]",
                                got={k: data[k] for k in ("arrow", "arrow_end") if k in data})
    if has_arrow:
        dr, dc = _pair(f, "arrow", data["arrow"])
        length = 0.18 * min(h, w)
    else:
        er, ec = _pair(f, "arrow_end", data["arrow_end"])
        dr, dc = er - r, ec - c
        length = math.hypot(dr, dc)
    n = math.hypot(dr, dc)
    if n < 1e-6:
        raise ExternalCaseError(f, "arrow_end" if has_end else "arrow",
                                "a non-zero 2D direction", got=data.get("arrow", data.get(
                                    "arrow_end")))
    cat = data.get("category")
    if cat is not None and (not isinstance(cat, str) or not _CAMEL.match(cat)):
        raise ExternalCaseError(f, "category", f"null or a CamelCase name such as one of "
                                f"{category_names()[:4]}...", got=cat)
    cat = cat or ""
    name = data.get("object_name")
    if name is None:
        if cat not in category_names():
            raise ExternalCaseError(f, "object_name", "the object's noun (required when "
                                    "'category' is not one of the 30 categories)")
        name = get_category(cat).names[0]
    if not isinstance(name, str) or not name.strip():
        raise ExternalCaseError(f, "object_name", "a non-empty noun", got=name)
    semantic = data.get("semantic", "")
    if not isinstance(semantic, str):
        raise ExternalCaseError(f, "semantic", "a string such as 'lid'", got=semantic)
    opt_images: dict[str, Path | None] = {}
    for k in ("completion_image", "contact_image"):
        if data.get(k) is None:
            opt_images[k] = None
            continue
        p, size = _image_file(f, k, data[k])
        if size != (h, w):
            raise ExternalCaseError(f, k, f"an image of the same size as 'image' ({w}x{h})",
                                    got=f"{size[1]}x{size[0]}")
        opt_images[k] = p
    intr = None
    if data.get("intrinsics") is not None:
        K = data["intrinsics"]
        if isinstance(K, Mapping):
            if set(K) != {"fx", "fy", "cx", "cy"} or not all(_num(K[k]) for k in K):
                raise ExternalCaseError(f, "intrinsics", "{'fx', 'fy', 'cx', 'cy'} numbers", got=K)
            intr = (float(K["fx"]), float(K["fy"]), float(K["cx"]), float(K["cy"]))
        else:
            try:
                a = np.asarray(K, dtype=np.float64)
            except (TypeError, ValueError):
                a = np.zeros(0)
            if a.shape != (3, 3) or not np.isfinite(a).all() or a[0, 0] <= 0 or a[1, 1] <= 0:
                raise ExternalCaseError(f, "intrinsics", "a 3x3 matrix [[fx,0,cx],[0,fy,cy],"
                                        "[0,0,1]] with fx, fy > 0", got=K)
            intr = (float(a[0, 0]), float(a[1, 1]), float(a[0, 2]), float(a[1, 2]))
    depth = None
    if data.get("depth") is not None:
        v = data["depth"]
        p = (f.parent / str(v)).resolve()
        if not isinstance(v, str) or not p.is_file():
            raise ExternalCaseError(f, "depth", f"an existing .npy file ({p} does not exist)",
                                    got=v)
        try:
            d = np.load(p, allow_pickle=False, mmap_mode="r")
        except (OSError, ValueError) as e:
            raise ExternalCaseError(f, "depth", f"a .npy array ({e})", got=v) from None
        if d.shape != (h, w) or d.dtype.kind != "f":
            raise ExternalCaseError(f, "depth", f"an HxW float array of the image size {(h, w)}",
                                    got=f"shape {d.shape}, dtype {d.dtype}")
        if intr is None:
            raise ExternalCaseError(f, "intrinsics", "the camera intrinsics (required with "
                                    "'depth')")
        depth = p
    for k in ("origin", "license"):
        if k in data and not isinstance(data[k], str):
            raise ExternalCaseError(f, k, "a string", got=data[k])
    return ExternalCase(
        case_file=f, source=source, instruction=" ".join(text.split()), image=image, height=h,
        width=w, contact=(int(round(r)), int(round(c))), arrow=(dr / n, dc / n),
        arrow_len_px=float(length), category=cat, object_name=name.strip(), semantic=semantic,
        completion_image=opt_images["completion_image"],
        contact_image=opt_images["contact_image"], depth=depth, intrinsics=intr,
        origin=str(data.get("origin", f"external case {f.name}")),
        license=str(data.get("license", "")),
    )


def read_external_cases(case_dir: str | Path, default_source: str = "internet"
                        ) -> list[ExternalCase]:
    """Read and validate every ``*.json`` case under ``case_dir`` (sorted, recursive).

    Raises:
        FileNotFoundError: ``case_dir`` is not a folder.
        ExternalCaseError: The first malformed case (file, key, expectation).
    """
    root = Path(case_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: not a folder of external cases (kb.external_dir)")
    cases = []
    for f in sorted(root.rglob("*.json")):
        try:
            data = json.loads(f.read_text())
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise ExternalCaseError(f, "<file>", f"valid JSON ({e})") from None
        cases.append(validate_case(f, data, default_source))
    return cases


def import_external_cases(case_dir: str | Path, kb_dir: str | Path,
                          default_source: str = "internet") -> list[dict]:
    """Import real cases into the KB folder: copy their images, draw the arrow sketch on the
    contact frame where none is given, and return schema rows (``standin = false``, 2D only).

    Record ids are ``<source>/<case path without .json>``.

    Raises:
        ExternalCaseError: A malformed case (nothing is imported).
    """
    from robmrag.kb.schema import empty_row

    root = Path(case_dir)
    kb = Path(kb_dir)
    cases = read_external_cases(root, default_source)
    rows = []
    for case in cases:
        stem = case.case_file.relative_to(root).with_suffix("").as_posix()
        rid = f"{case.source}/{stem}"
        cat = case.category

        def rel(kind: str, ext: str = "png", rid: str = rid, cat: str = cat,
                source: str = case.source) -> str:
            return image_rel(source, cat, rid, kind, ext)

        obs = np.asarray(Image.open(case.image).convert("RGB"))
        if case.contact_image is not None:
            ctc = np.asarray(Image.open(case.contact_image).convert("RGB"))
        else:
            seed = list(np.frombuffer(rid.encode(), dtype=np.uint8)[:32].astype(int))
            ctc = draw_arrow_sketch(obs, case.contact, case.arrow, case.arrow_len_px,
                                    np.random.default_rng(seed))
        rec = empty_row()
        rec.update(
            record_id=rid, source=case.source, standin=False, category=cat,
            object_name=case.object_name, instance_id="", instruction=case.instruction,
            semantic=case.semantic, height=case.height, width=case.width,
            contact_row=case.contact[0], contact_col=case.contact[1],
            arrow_drow=case.arrow[0], arrow_dcol=case.arrow[1], arrow_len_px=case.arrow_len_px,
            meta_json=json.dumps({"case_file": case.case_file.name, "license": case.license,
                                  "annotated_contact_image": case.contact_image is not None},
                                 sort_keys=True),
            image_obs=save_png(kb, rel("obs"), obs), image_ctc=save_png(kb, rel("ctc"), ctc),
            origin=case.origin,
        )
        if case.completion_image is not None:
            suc = np.asarray(Image.open(case.completion_image).convert("RGB"))
            rec["image_suc"] = save_png(kb, rel("suc"), suc)
        if case.depth is not None and case.intrinsics is not None:
            dst = kb / rel("depth", "npy")
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(case.depth, dst)
            rec["image_depth"] = rel("depth", "npy")
        if case.intrinsics is not None:
            rec.update(fx=case.intrinsics[0], fy=case.intrinsics[1], cx=case.intrinsics[2],
                       cy=case.intrinsics[3])
        rows.append(rec)
    return rows


__all__ = [
    "ID_PREFIX",
    "STYLES",
    "ExternalCase",
    "ExternalCaseError",
    "StandinStyle",
    "file_stem",
    "generate_standin_assets",
    "import_external_cases",
    "make_background",
    "read_external_cases",
    "run_standin_trial",
    "standin_seed",
    "stylize",
    "validate_case",
]
