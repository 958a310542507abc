"""The simulation source of the KB: successful oracle pulls on TRAIN instances of SEEN categories.

One trial = one candidate record, a pure function of its seed (so the KB is the same whatever
the worker count):

1. draw an episode as the released collection does (:func:`robmrag.sim.episodes.sample_episode`:
   scale, joint state, yaw, camera on the sphere in front of the object) and its instructed
   part (:func:`robmrag.sim.episodes.choose_target`);
2. run the released oracle pull on that part (contact where the affordance is high, ``up =
   -normal`` plus the released noise, random forward orthogonal to up;
   :func:`robmrag.sim.oracle.oracle_action`) with the rollout settings, up to
   ``episodes.max_trials`` times, and keep it only if the acceptance test passes on that part
   (:func:`robmrag.sim.episodes.accepted`);
3. store the clean observation (RGB, depth, instance mask, intrinsics, cam2world), the
   completion frame ``F_suc`` (the frame after the pull), and the contact frame ``F_ctc``: the
   scene replayed and the hand placed at the contact pose (finger tips 4 mm off the surface at
   the contact point, rotation ``[forward, left, up]``), then rendered; the visible gripper
   pixels are counted and stored (``gripper_px``);
4. the instruction ``I_e`` (:func:`robmrag.assets.make_instruction`, with a position word when
   several visible parts share the target's semantic) and ``D_e = (d_u, d_f)`` in the camera
   frame, with the 2D arrow of the pull ``-d_u`` projected at the contact.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from robmrag.runlog import json_default
from robmrag.sim.world import SimWorld

#: Arrow length (pixels) of a pull parallel to the image plane, as a fraction of the image side.
ARROW_FRACTION = 0.18
#: Gap between the finger tips and the surface in the contact frame (m).
CONTACT_GAP = 0.004


@dataclass(frozen=True)
class LightStyle:
    """Scene lights of a rendering style (stand-ins); ``None`` in :class:`KBWorld` means the
    released lights.

    Attributes:
        ambient: RGB ambient light.
        directional: ``(direction, rgb colour)`` pairs of directional lights.
        points: ``(position, rgb colour)`` pairs of point lights.
    """

    ambient: tuple[float, float, float]
    directional: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = ()
    points: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = ()


class KBWorld(SimWorld):
    """A :class:`~robmrag.sim.world.SimWorld` whose lights can be restyled per episode.

    ``light_style = None`` keeps the released lights (simulation records); the stand-ins set a
    :class:`LightStyle` before :meth:`reset`. Physics is untouched.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.light_style: LightStyle | None = None

    def _lights(self, scene: Any) -> None:
        s = self.light_style
        if s is None:
            super()._lights(scene)
            return
        scene.set_ambient_light(list(s.ambient))
        for d, c in s.directional:
            scene.add_directional_light(list(d), list(c), shadow=False)
        for p, c in s.points:
            scene.add_point_light(list(p), list(c), shadow=False)


@dataclass(frozen=True)
class KBTrial:
    """One candidate record to draw and try.

    Attributes:
        source: ``sim``, ``robotic-standin`` or ``internet-standin``.
        category: Category.
        trial: Trial index within (source, category).
        asset_dir: The instance's folder.
        instance_id: Its id.
        asset_hash: Its content hash (leakage check).
        seed: Seed of everything random in the trial.
        kb_dir: The KB folder (images are written under ``kb_dir/images``).
        project_dir: What stored ``asset_dir`` paths are relative to.
    """

    source: str
    category: str
    trial: int
    asset_dir: str
    instance_id: str
    asset_hash: str
    seed: tuple[int, ...]
    kb_dir: str
    project_dir: str = "."

    @property
    def record_id(self) -> str:
        """``<source>/<Category>/<instance>/tNNNN``."""
        return f"{self.source}/{self.category}/{self.instance_id}/t{self.trial:04d}"


def file_stem(record_id: str) -> str:
    """File-name stem of a record (``/`` -> ``__``)."""
    return record_id.replace("/", "__")


def image_rel(source: str, category: str, record_id: str, kind: str, ext: str = "png") -> str:
    """A record file's path relative to the KB folder."""
    return f"images/{source}/{category or '_'}/{file_stem(record_id)}__{kind}.{ext}"


def save_png(kb_dir: Path, rel: str, arr: np.ndarray) -> str:
    """Write ``arr`` as PNG at ``kb_dir/rel``; returns ``rel``."""
    p = kb_dir / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr).save(p)
    return rel


# ----------------------------------------------------------------------------- shared pieces
def oracle_pull(world: SimWorld, asset: Any, episode: Any, P: Any, rng: np.random.Generator,
                render_final: bool) -> Any:
    """Name the instructed part and run the released oracle pull on it, up to
    ``episodes.max_trials`` times (:func:`robmrag.sim.episodes.accept_episode` with the
    ``normal`` oracle only: the KB is collected the released way).

    Returns:
        The :class:`~robmrag.sim.episodes.Acceptance`.
    """
    from robmrag.sim.episodes import accept_episode

    rcfg = dataclasses.replace(P.rollout, render_final=render_final)
    return accept_episode(world, asset, episode, P.episodes, rcfg, rng, oracles=("normal",))


def contact_pose(obs: Any, action: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World contact point, world up and the hand rotation of an action (as the rollout does).

    Returns:
        ``(p, up_w, R)``, ``R`` with columns ``[forward, left, up]``.
    """
    from robmrag.sim.camera import backproject, cam_to_world, dir_cam_to_world
    from robmrag.sim.rollout import gripper_frame

    r, c = (int(round(float(x))) for x in action.contact_px)
    p = cam_to_world(backproject(r, c, obs.depth[r, c], obs.intrinsics), obs.cam2world)
    up = np.asarray(action.up_cam, dtype=np.float64)
    up_w = obs.cam2world[:3, :3] @ (up / np.linalg.norm(up))
    rot, _ = gripper_frame(up_w, dir_cam_to_world(np.asarray(action.forward_cam, float),
                                                  obs.cam2world))
    return p, up_w, rot


def render_contact_frame(world: SimWorld, asset: Any, episode: Any, action: Any) -> tuple[Any, int]:
    """Replay the episode and render it with the hand at the contact pose.

    Returns:
        ``(observation with the gripper, gripper pixels visible)``.
    """
    obs = world.reset(asset, episode)
    p, up_w, rot = contact_pose(obs, action)
    world.teleport_gripper(p - (world.tip_length + CONTACT_GAP) * up_w, rot)
    o = world.render()
    return o, gripper_pixels(o)


def gripper_pixels(obs: Any) -> int:
    """Pixels showing something that is neither background nor the object (the gripper)."""
    return int(((obs.depth > 0) & (obs.link_seg < 0)).sum())


def pull_arrow(obs: Any, action: Any) -> tuple[tuple[float, float], float, float]:
    """The 2D arrow of the pull ``-d_u`` at the contact.

    Returns:
        ``((d_row, d_col), foreshortening ratio, arrow length in pixels)``; a pull pointing
        straight at the camera gets direction ``(1, 0)`` and length 0.
    """
    from robmrag.kb.sketch import projected_arrow

    r, c = (int(round(float(x))) for x in action.contact_px)
    d, ratio = projected_arrow((r, c), float(obs.depth[r, c]), obs.intrinsics,
                               -np.asarray(action.up_cam, dtype=np.float64))
    if ratio <= 0.0:
        return (1.0, 0.0), 0.0, 0.0
    side = min(obs.depth.shape)
    return d, ratio, ARROW_FRACTION * side * ratio


def instruction_for(obs: Any, asset: Any, link: str, category: str,
                    rng: np.random.Generator) -> tuple[str, str, str | None]:
    """``(instruction, semantic, position word)`` for pulling ``link``."""
    from robmrag.assets import make_instruction
    from robmrag.assets.instructions import part_joint_type
    from robmrag.stages.testset import position_word

    part = asset.part(link)
    where = position_word(obs, asset, link)
    return (make_instruction(category, part.semantic, rng, position=where,
                             joint_type=part_joint_type(asset, part)), part.semantic, where)


def rel_to(path: str | Path, base: str | Path) -> str:
    """``path`` relative to ``base`` when inside it, else absolute (POSIX)."""
    p, b = Path(path).resolve(), Path(base).resolve()
    try:
        return p.relative_to(b).as_posix()
    except ValueError:
        return p.as_posix()



# ----------------------------------------------------------------------------- the sim trial
def run_sim_trial(world: SimWorld, P: Any, t: KBTrial) -> dict:
    """Draw, pull and (on success) store one simulation record.

    Returns:
        A log row: ``accepted``, the failure and outcome numbers, and on success ``record`` (a
        schema row, :mod:`robmrag.kb.schema`) whose files are already written.
    """
    from robmrag.assets import get_category, load_asset
    from robmrag.kb.schema import empty_row
    from robmrag.sim.episodes import sample_episode
    from robmrag.sim.world import dof_joint_names

    kb = Path(t.kb_dir)
    rid = t.record_id
    row: dict[str, Any] = {"source": t.source, "category": t.category, "trial": t.trial,
                           "instance_id": t.instance_id, "accepted": False}
    asset = load_asset(t.asset_dir)
    rng = np.random.default_rng(list(t.seed))
    ep = sample_episode(asset, rng, P.episodes, rid, camera=P.camera,
                        dof_names=dof_joint_names(asset))
    acc = oracle_pull(world, asset, ep, P, np.random.default_rng([*t.seed, 1]), render_final=True)
    o, pulls = acc.outcome, acc.trials
    row.update(o.row_fields(), oracle_pulls=pulls)
    if not acc.accepted:
        row["failure"] = acc.reason or o.failure
        return row
    obs, act = acc.observation, acc.action
    link = acc.episode.target_link
    text, semantic, where = instruction_for(obs, asset, link, t.category,
                                            np.random.default_rng([*t.seed, 2]))
    r, c = (int(round(float(x))) for x in act.contact_px)
    ep = dataclasses.replace(acc.episode, instruction=text)
    ctc, gpx = render_contact_frame(world, asset, ep, act)
    d2, ratio, alen = pull_arrow(obs, act)
    part = asset.part(link)
    K = obs.intrinsics
    files = {
        "image_obs": save_png(kb, image_rel(t.source, t.category, rid, "obs"), obs.rgb),
        "image_ctc": save_png(kb, image_rel(t.source, t.category, rid, "ctc"), ctc.rgb),
        "image_suc": save_png(kb, image_rel(t.source, t.category, rid, "suc"), acc.final_rgb),
        "image_mask": save_png(kb, image_rel(t.source, t.category, rid, "mask"),
                               (obs.object_mask * 255).astype(np.uint8)),
    }
    depth_rel = image_rel(t.source, t.category, rid, "depth", "npy")
    (kb / depth_rel).parent.mkdir(parents=True, exist_ok=True)
    np.save(kb / depth_rel, obs.depth.astype(P.kb.depth_dtype))
    cam = ep.camera
    meta = {
        "generator": "robmrag.kb.sim_source (oracle pull, released acceptance test)",
        "asset_source": asset.source, "bbox_diagonal": asset.bbox_diagonal, "scale": ep.scale,
        "position": where, "joint_range": [part.lower, part.upper],
        "parts": [p.semantic for p in asset.parts], "oracle_pulls": pulls,
        "arrow_ratio": round(ratio, 4), "touch_point": o.extra.get("touch_point"),
        "camera": {"theta": cam.theta, "phi": cam.phi, "dist": cam.dist,
                   "fovy_deg": cam.fovy_deg}, "yaw": ep.yaw, "family": asset.family,
        "object_name_choices": list(get_category(t.category).names),
    }
    rec = empty_row()
    rec.update(
        record_id=rid, source="sim", standin=False, category=t.category,
        object_name=get_category(t.category).names[0], instance_id=t.instance_id,
        instruction=text, semantic=semantic, height=int(obs.rgb.shape[0]),
        width=int(obs.rgb.shape[1]), contact_row=r, contact_col=c,
        arrow_drow=float(d2[0]), arrow_dcol=float(d2[1]), arrow_len_px=float(alen),
        meta_json=json.dumps(meta, sort_keys=True, default=json_default),
        asset_dir=rel_to(asset.root, t.project_dir), asset_hash=t.asset_hash,
        origin="simulation (SAPIEN, oracle pull)",
        up_x=float(act.up_cam[0]), up_y=float(act.up_cam[1]), up_z=float(act.up_cam[2]),
        fwd_x=float(act.forward_cam[0]), fwd_y=float(act.forward_cam[1]),
        fwd_z=float(act.forward_cam[2]),
        cam2world=[float(x) for x in obs.cam2world.ravel()], link_name=link,
        joint_name=o.target_joint, joint_type=part.joint_type, dq=float(o.dq),
        dq_rel=float(o.dq_rel), direction_dot=float(o.direction_dot), gripper_px=gpx,
        episode_json=json.dumps(ep.to_dict(), sort_keys=True, default=json_default),
        image_depth=depth_rel, fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]),
        cy=float(K[1, 2]), **files,
    )
    fwd = np.asarray(act.forward_cam, dtype=np.float64)
    up = np.asarray(act.up_cam, dtype=np.float64)
    if abs(float(up @ fwd)) > 1e-6 or not math.isclose(float(np.linalg.norm(fwd)), 1.0,
                                                        abs_tol=1e-6):
        fwd = fwd - (fwd @ up) * up
        fwd /= np.linalg.norm(fwd)
        rec.update(fwd_x=float(fwd[0]), fwd_y=float(fwd[1]), fwd_z=float(fwd[2]))
    row.update(accepted=True, record=rec, gripper_px=gpx)
    return row
