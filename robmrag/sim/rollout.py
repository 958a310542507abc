"""Executing a pose action in an episode: straight pull (released) or active impedance adaptation.

The sequence (PROTOCOL 3.1, with the released step counts as defaults):

1. replay the episode (scene, scale, joint state, settle) and render the observation;
2. lift the contact pixel with its depth; the link under it is the contacted link (off the
   object: ``off_object``; a static link: ``not_movable``; both recorded as failed rows);
3. directions camera -> world, re-orthonormalised (``left = up x fwd``, ``fwd = left x up``);
   optionally the released privileged sign fix with the GT normal (off by default);
4. hand at ``p - start_dist * up``; hold; guarded approach towards ``p - contact_dist * up``
   stopping at first touch; hold; suction attaches only if the finger tips touch the contacted
   link (``no_contact`` otherwise, no pull);
5. pull by ``pull_dist - contact_dist`` (released 0.40 m) starting along ``-up``: straight (the
   released pull), ``follow`` (a compliant pull that re-aims along where the hand is let go and
   turns the hand with it, :meth:`~robmrag.sim.world.SimWorld.pull`; the paper applies active
   impedance control) or AIA (probing candidate directions, below), with the hand's
   force-limited drive and a cup that lets go above its breakaway load;
6. measure the **instructed part** (``EpisodeSpec.target_link``; the contacted link when the
   episode names none): ``dq`` of its joint, ``dq / range``, and the displacement of its point
   under the contact (the contact point itself when the contact is on it, else the part's
   visible pixel nearest the contact pixel) carried rigidly in its frame;
   ``direction_dot = -up_w . unit(disp)``. Contact on another movable part fails as
   ``wrong_part`` unless the instructed part moved as asked all the same.

Active impedance adaptation (not in any released code; the reconstruction of PROTOCOL 3.4): the
pull is cut into increments of ``aia_step``; before each, the current direction and
``aia_candidates`` directions at ``aia_cone_deg`` around it (evenly spaced, random phase from the
episode seed) are probed: save the physics state, move the hand by ``aia_step * c`` over
``aia_probe_steps``, score the anchor's displacement along ``c`` (compliance), restore. The best
candidate is executed over ``aia_move_steps``; the next direction blends it with the measured
anchor displacement (``aia_follow``). Success is measured against the initial ``-up``.
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from robmrag.assets.model import AssetInfo
from robmrag.sim.camera import backproject, cam_to_world, dir_cam_to_world
from robmrag.sim.config import RolloutConfig
from robmrag.sim.success import failure_reason, relative_motion, success_by_delta
from robmrag.sim.types import EpisodeOutcome, EpisodeSpec, Observation, PoseAction

ActionLike = PoseAction | Callable[[Observation], "PoseAction | None"] | None


@dataclass
class RolloutResult:
    """An outcome with the pictures of its episode.

    Attributes:
        outcome: The measured outcome.
        observation: The first observation (``None`` if the episode crashed before it).
        final_rgb: The frame after the pull (``None`` unless rendered).
        action: The action executed (after a callable policy ran).
    """

    outcome: EpisodeOutcome
    observation: Observation | None = None
    final_rgb: np.ndarray | None = None
    action: PoseAction | None = None
    timings: dict[str, float] = field(default_factory=dict)


def _failed(reason: str, cfg: RolloutConfig, n_steps: int = 0, **kw: object) -> EpisodeOutcome:
    extra = dict(kw.pop("extra", {}) or {})
    base = dict(
        attached=False,
        contact_link="",
        target_joint="",
        dq=0.0,
        dq_rel=0.0,
        direction_dot=0.0,
        contact_disp=0.0,
    )
    base.update(kw)
    return EpisodeOutcome(
        success={f"{d:g}": False for d in cfg.deltas},
        failure=reason,
        n_steps=n_steps,
        extra=extra,
        **base,
    )  # type: ignore[arg-type]


def _unit(v: np.ndarray) -> np.ndarray | None:
    v = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 and math.isfinite(n) else None


def gripper_frame(up_w: np.ndarray, fwd_w: np.ndarray) -> tuple[np.ndarray, bool]:
    """Rotation with columns ``[forward, left, up]``; ``True`` if forward had to be replaced.

    ``left = up x fwd``, ``fwd = left x up``; a forward parallel to up is replaced by the most
    orthogonal world axis.
    """
    left = np.cross(up_w, fwd_w)
    replaced = False
    if np.linalg.norm(left) < 1e-6:
        axis = np.eye(3)[int(np.argmin(np.abs(up_w)))]
        left, replaced = np.cross(up_w, axis), True
    left = left / np.linalg.norm(left)
    fwd = np.cross(left, up_w)
    return np.stack([fwd, left, up_w], axis=1), replaced


def _check_action(action: PoseAction, obs: Observation) -> str | None:
    try:
        r, c = (float(x) for x in action.contact_px)
        up = np.asarray(action.up_cam, dtype=np.float64).reshape(3)
        fwd = np.asarray(action.forward_cam, dtype=np.float64).reshape(3)
    except (TypeError, ValueError):
        return "unparseable action"
    if not (
        math.isfinite(r) and math.isfinite(c) and np.isfinite(up).all() and np.isfinite(fwd).all()
    ):
        return "non-finite action"
    h, w = obs.depth.shape
    if not (-0.5 <= r < h - 0.5 and -0.5 <= c < w - 0.5):
        return f"pixel {(r, c)} outside the {h}x{w} image"
    if _unit(up) is None:
        return "zero-length up direction"
    return None


def execute(
    world, obs: Observation, action: PoseAction, cfg: RolloutConfig, seed: int
) -> EpisodeOutcome:
    """Execute ``action`` in the world just reset to ``obs``'s episode. See the module docstring.

    Args:
        world: A :class:`~robmrag.sim.world.SimWorld` right after ``reset``.
        obs: The observation it returned.
        action: The action.
        cfg: Rollout settings.
        seed: Seed of the AIA probe phases.

    Returns:
        The outcome (failures included).
    """
    bad = _check_action(action, obs)
    if bad is not None:
        return _failed("bad_action", cfg, extra={"why": bad})
    r, c = (int(round(float(x))) for x in action.contact_px)
    li = int(obs.link_seg[r, c])
    if li < 0:
        return _failed("off_object", cfg, extra={"pixel": [r, c]})
    link = obs.link_names[li]
    if not world.is_movable(li):
        return _failed("not_movable", cfg, contact_link=link, extra={"pixel": [r, c]})
    ti = _target_index(world, obs, li)
    part = world.part_geometry(ti)
    R = obs.cam2world[:3, :3]
    p = cam_to_world(backproject(r, c, obs.depth[r, c], obs.intrinsics), obs.cam2world)
    p_target = p if ti == li else _nearest_point(obs, ti, (r, c))
    up_cam = _unit(np.asarray(action.up_cam, dtype=np.float64))
    extra: dict = {"pixel": [r, c]}
    if cfg.flip_with_gt_normal and float(up_cam @ obs.normals_cam[r, c]) > 0:
        up_cam, extra["flipped"] = -up_cam, True
    up_w = R @ up_cam
    rot, replaced = gripper_frame(
        up_w, dir_cam_to_world(np.asarray(action.forward_cam, float), obs.cam2world)
    )
    if replaced:
        extra["forward_replaced"] = True

    q_start = world.qpos()
    q0 = q_start[part.dof_index]
    p_local = np.linalg.inv(world.link_pose(ti)) @ np.append(p_target, 1.0)

    world.set_hand_drive(cfg.hand_stiffness, cfg.hand_force_limit, cfg.hand_rot_stiffness,
                         cfg.hand_torque_limit, cfg.hand_mass)
    world.teleport_gripper(p - cfg.start_dist * up_w, rot)
    world.hold(cfg.wait_steps)
    done, touched = world.move_gripper(
        p - cfg.contact_dist * up_w,
        cfg.approach_steps,
        guard_tol=cfg.contact_tol,
        guard_every=cfg.contact_check_every,
    )
    world.hold(cfg.approach_steps - done + cfg.contact_wait_steps)  # same step count as released
    touch = world.touching(li, cfg.contact_tol)
    extra["touched_any"] = bool(touched)
    if touch is not None:
        world.attach(li, touch, cfg.suction_stiffness, cfg.suction_damping,
                     cfg.suction_rot_stiffness, cfg.suction_break_force, cfg.suction_break_torque,
                     cfg.suction_check_every)
        extra["touch_point"] = [float(x) for x in touch]
        travel = cfg.pull_dist - cfg.contact_dist
        if cfg.mode == "aia":
            extra["aia"] = _aia_pull(world, li, -up_w, travel, cfg, seed)
        else:
            follow = cfg.mode == "follow"
            dirs = world.pull(-up_w, travel, cfg.pull_steps, cfg.follow_every if follow else 0,
                              max_load=cfg.follow_max_load * cfg.suction_break_force
                              if follow else math.inf)
            if len(dirs) > 1:
                extra["follow_turn_deg"] = round(math.degrees(math.acos(
                    max(-1.0, min(1.0, float(np.dot(dirs[0], dirs[-1])))))), 2)
        world.hold(cfg.post_pull_wait_steps)

    q_end = world.qpos()
    dq = abs(float(q_end[part.dof_index] - q0))
    dq_rel = relative_motion(dq, part.range)
    disp = (world.link_pose(ti) @ p_local)[:3] - p_target
    dlen = float(np.linalg.norm(disp))
    ddot = float(-up_w @ disp / dlen) if dlen > 1e-9 else 0.0
    attached = touch is not None
    if world.slip is not None:
        extra["slip"] = world.slip
    if ti != li:
        cd = world.part_geometry(li).dof_index
        extra["contact_dq"] = abs(float(q_end[cd] - q_start[cd]))
    kw = dict(
        rel_threshold=cfg.rel_threshold,
        direction_threshold=cfg.direction_threshold,
        attached=attached,
    )
    success = success_by_delta(dq, dq_rel, ddot, cfg.deltas, **kw)
    return EpisodeOutcome(
        success=success,
        attached=attached,
        contact_link=link,
        target_joint=part.joint_name,
        dq=dq,
        dq_rel=float(dq_rel),
        direction_dot=ddot,
        contact_disp=dlen,
        failure=failure_reason(dq, dq_rel, ddot, cfg.deltas, **kw, wrong_part=ti != li,
                               slipped=world.slip is not None),
        n_steps=world.n_steps,
        extra=extra,
    )


def _target_index(world, obs: Observation, contact_index: int) -> int:
    """The link index of the episode's instructed part (the contacted link if it names none or
    names a link that is not movable)."""
    ep = getattr(world, "episode", None)
    name = getattr(ep, "target_link", "") if ep is not None else ""
    if name and name in obs.link_names:
        i = obs.link_names.index(name)
        if world.is_movable(i):
            return i
    return contact_index


def _nearest_point(obs: Observation, link_index: int, px: tuple[int, int]) -> np.ndarray:
    """The world point of the link's visible pixel nearest ``px`` (its joint origin if the link
    is not visible, which then only serves to measure the joint)."""
    rows, cols = np.nonzero(obs.link_seg == link_index)
    if rows.size == 0:
        return np.asarray(obs.points_world[px], dtype=np.float64)
    k = int(np.argmin((rows - px[0]) ** 2 + (cols - px[1]) ** 2))
    return np.asarray(obs.points_world[rows[k], cols[k]], dtype=np.float64)


def _perp_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.eye(3)[int(np.argmin(np.abs(d)))]
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def _aia_pull(world, li: int, d0: np.ndarray, travel: float, cfg: RolloutConfig, seed: int) -> dict:
    """Closed-loop pull choosing, at every increment, the least-impedance probed direction."""
    rng = np.random.default_rng(seed)
    n_inc = max(1, math.ceil(travel / cfg.aia_step - 1e-9))
    step = travel / n_inc
    eps = math.tan(math.radians(cfg.aia_cone_deg))
    anchor_local = np.linalg.inv(world.link_pose(li)) @ np.append(world.tip_point(), 1.0)

    def anchor() -> np.ndarray:
        return (world.link_pose(li) @ anchor_local)[:3]

    d = d0.copy()
    trace: dict = {"dirs": [], "scores": [], "probe_steps": 0}
    for _ in range(n_inc):
        g = world.gripper_pose()
        e1, e2 = _perp_basis(d)
        phase = rng.uniform(0.0, 2 * math.pi)
        cands = [d] + [
            _unit(
                d
                + eps
                * (
                    math.cos(phase + 2 * math.pi * k / cfg.aia_candidates) * e1
                    + math.sin(phase + 2 * math.pi * k / cfg.aia_candidates) * e2
                )
            )
            for k in range(cfg.aia_candidates)
        ]
        scores = []
        if len(cands) > 1:
            state, a0 = world.save_state(), anchor()
            for cand in cands:
                world.move_gripper(g[:3, 3] + step * cand, cfg.aia_probe_steps)
                scores.append(float((anchor() - a0) @ cand) / step)
                world.restore_state(state, g)
            trace["probe_steps"] += len(cands) * cfg.aia_probe_steps
            best = cands[int(np.argmax(np.asarray(scores) - 1e-6 * np.arange(len(scores))))]
        else:
            best = d
        a0 = anchor()
        world.move_gripper(g[:3, 3] + step * best, cfg.aia_move_steps)
        moved = _unit(anchor() - a0)
        d = best if moved is None else _unit((1 - cfg.aia_follow) * best + cfg.aia_follow * moved)
        if d is None:
            d = best
        trace["dirs"].append([round(float(x), 4) for x in best])
        trace["scores"].append([round(s, 4) for s in scores])
    return trace


def rollout(
    world,
    asset: AssetInfo,
    episode: EpisodeSpec,
    action: ActionLike,
    cfg: RolloutConfig | None = None,
    fresh: Observation | None = None,
) -> RolloutResult:
    """Replay ``episode`` and execute ``action``; exceptions become ``failure="crash"`` rows.

    Args:
        world: A :class:`~robmrag.sim.world.SimWorld`.
        asset: The episode's object.
        episode: The episode.
        action: A :class:`PoseAction`, or a policy ``Observation -> PoseAction | None`` called
            on the first observation (``None`` means it gave no usable action: ``bad_action``).
        cfg: Rollout settings (default :class:`RolloutConfig`).
        fresh: The observation ``world.reset`` just returned for this very episode (nothing
            stepped since; only ``target_link`` may differ): the replay is skipped.

    Returns:
        The outcome, the observation, the final frame and the executed action.
    """
    cfg = cfg or RolloutConfig()
    res = RolloutResult(outcome=_failed("crash", cfg))
    t0 = time.perf_counter()
    try:
        if fresh is not None:
            world.episode = episode
            res.observation = fresh
        else:
            res.observation = world.reset(asset, episode)
        t1 = time.perf_counter()
        act = action(res.observation) if callable(action) else action
        res.action = act
        if act is None:
            res.outcome = _failed("bad_action", cfg, extra={"why": "no action"})
        else:
            res.outcome = execute(world, res.observation, act, cfg, episode.seed)
        t2 = time.perf_counter()
        if cfg.render_final:
            res.final_rgb = world.render().rgb
        t3 = time.perf_counter()
        res.timings = {"reset_s": t1 - t0, "execute_s": t2 - t1, "final_render_s": t3 - t2}
    except Exception as e:  # noqa: BLE001 -- every episode must give a row
        res.outcome = _failed(
            "crash",
            cfg,
            n_steps=getattr(world, "n_steps", 0),
            extra={"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc(limit=8)},
        )
    res.outcome.extra["wall_s"] = time.perf_counter() - t0
    res.outcome.extra.update({k: round(v, 6) for k, v in res.timings.items()})
    return res


def run_episode(
    world,
    asset: AssetInfo,
    episode: EpisodeSpec,
    action: ActionLike,
    cfg: RolloutConfig | None = None,
) -> EpisodeOutcome:
    """:func:`rollout`'s outcome only."""
    return rollout(world, asset, episode, action, cfg).outcome
