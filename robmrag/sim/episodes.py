"""Drawing replayable episodes and accepting them with the oracle (PROTOCOL 2.2, 2.3, 2.8).

Joint values in ``EpisodeSpec.qpos`` are what SAPIEN's ``set_qpos`` takes for the *scaled*
articulation: radians for revolute joints, metres for prismatic ones (SAPIEN's URDF loader scales
prismatic limits with the object, so a prismatic value is the URDF value times ``scale``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robmrag.assets.model import AssetInfo
from robmrag.sim.config import CameraConfig, EpisodeSamplingConfig, RolloutConfig
from robmrag.sim.types import CameraSpec, EpisodeOutcome, EpisodeSpec, Observation, PoseAction


def _rel(path) -> str:
    """``path`` relative to the working directory (the project root) where possible."""
    from pathlib import Path

    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def sample_camera(asset: AssetInfo, rng: np.random.Generator, cfg: CameraConfig) -> CameraSpec:
    """A camera on the sphere around the object, at a distance drawn from ``dist_range`` and
    scaled by ``(bbox diagonal / reference_diagonal) ** distance_exponent``."""
    theta = float(rng.uniform(*cfg.theta_range))
    phi = float(rng.uniform(*cfg.phi_range))
    dist = float(rng.uniform(*cfg.dist_range)) * (
        asset.bbox_diagonal / cfg.reference_diagonal) ** cfg.distance_exponent
    return CameraSpec(
        theta=theta,
        phi=phi,
        dist=dist,
        width=cfg.width,
        height=cfg.height,
        fovy_deg=cfg.fovy_deg,
        near=cfg.near,
        far=cfg.far,
    )


def sample_qpos(
    asset: AssetInfo,
    rng: np.random.Generator,
    cfg: EpisodeSamplingConfig,
    scale: float,
    dof_names: Sequence[str],
) -> tuple[str, tuple[float, ...]]:
    """The initial joint state: ``closed`` (all lower) with ``p_closed``, else per joint lower
    (``p_joint_lower``) or uniform in range (``random-closed-middle``).

    Returns:
        ``(state name, qpos in dof_names order)``; joints that are no movable part stay at 0.
    """
    parts = {p.joint_name: p for p in asset.parts}
    closed = bool(rng.random() < cfg.p_closed)
    q = []
    for name in dof_names:
        part = parts.get(name)
        if part is None:
            q.append(0.0)
            continue
        lo, hi = part.lower, part.upper
        v = lo if closed or rng.random() < cfg.p_joint_lower else float(rng.uniform(lo, hi))
        q.append(float(v * scale if part.joint_type == "prismatic" else v))
    return ("closed" if closed else "random-closed-middle"), tuple(q)


def sample_episode(
    asset: AssetInfo,
    rng: np.random.Generator,
    cfg: EpisodeSamplingConfig,
    episode_id: str,
    instruction: str = "",
    *,
    camera: CameraConfig | None = None,
    dof_names: Sequence[str] | None = None,
) -> EpisodeSpec:
    """Draw one episode of ``asset``: scale, joint state, camera, yaw and seed.

    Args:
        asset: The object.
        rng: Randomness.
        cfg: Sampling settings.
        episode_id: The id to give it.
        instruction: The task text.
        camera: Camera settings (default :class:`CameraConfig`).
        dof_names: Active joint names in SAPIEN order; loaded from the URDF when omitted.

    Returns:
        The episode (``target_link`` is chosen by :func:`choose_target`; ``oracle_pixel`` and
        ``oracle`` are filled by :func:`accept_episode`).
    """
    if dof_names is None:
        from robmrag.sim.world import dof_joint_names

        dof_names = dof_joint_names(asset)
    scale = float(rng.uniform(*cfg.scale_range))
    _, qpos = sample_qpos(asset, rng, cfg, scale, dof_names)
    cam = sample_camera(asset, rng, camera or CameraConfig())
    seed = int(rng.integers(2**31 - 1))
    # the yaw comes from a stream of its own, so that the other draws stay what they were
    yaw = float(np.random.default_rng([seed, 3]).uniform(*cfg.yaw_range))
    return EpisodeSpec(
        episode_id=episode_id,
        category=asset.category,
        instance_id=asset.instance_id,
        asset_dir=_rel(asset.root),
        scale=scale,
        qpos=qpos,
        camera=cam,
        seed=seed,
        instruction=instruction,
        yaw=yaw,
    )


def visible_parts(obs: Observation, movable: Sequence[int], min_pixels: int) -> list[int]:
    """Link indices of the movable parts showing at least ``min_pixels`` pixels, in order."""
    counts = np.bincount(obs.link_seg[obs.link_seg >= 0].ravel(), minlength=len(obs.link_names))
    return [li for li in sorted(movable) if counts[li] >= min_pixels]


def choose_target(obs: Observation, movable: Sequence[int], rng: np.random.Generator,
                  min_pixels: int) -> str | None:
    """The instructed part of an episode: a seeded draw among :func:`visible_parts` (``None``
    when no part shows enough of itself)."""
    vis = visible_parts(obs, movable, min_pixels)
    if not vis:
        return None
    return obs.link_names[vis[int(rng.integers(len(vis)))]]


def accepted(outcome: EpisodeOutcome, cfg: EpisodeSamplingConfig) -> bool:
    """The released acceptance test (collect_data.py), on the instructed part: attached,
    ``direction_dot > accept_direction`` and (``dq > accept_delta`` or ``dq/range >
    accept_rel``)."""
    return bool(
        outcome.attached
        and outcome.failure is None
        and outcome.direction_dot > cfg.accept_direction
        and (outcome.dq > cfg.accept_delta or outcome.dq_rel > cfg.accept_rel)
    )


@dataclass
class Acceptance:
    """The result of :func:`accept_episode`.

    Attributes:
        accepted: Whether an oracle pull passed the acceptance test.
        episode: The episode, with its instructed part (``target_link``) and the ``oracle`` and
            ``oracle_pixel`` of the pull that accepted it (of the last pull if none did).
        action: The last oracle action (``None`` if no pixel qualified).
        outcome: The last pull's outcome.
        trials: Pulls run.
        reason: Why it was rejected (``None`` if accepted): ``no_visible_part``, or the failure
            of the last oracle's pull (``no_pixel`` when it found no pixel;
            ``below_acceptance`` when the part moved, but less than the acceptance test asks).
        tries: One ``{"oracle", "failure", "dq"}`` per pull run.
        observation: The first observation.
        final_rgb: The frame after the last pull (``None`` unless the rollout rendered it).
    """

    accepted: bool
    episode: EpisodeSpec
    action: PoseAction | None
    outcome: EpisodeOutcome
    trials: int
    reason: str | None = None
    tries: list = dataclasses.field(default_factory=list)
    observation: Observation | None = None
    final_rgb: np.ndarray | None = None


def accept_episode(
    world,
    asset: AssetInfo,
    episode: EpisodeSpec,
    cfg: EpisodeSamplingConfig,
    rollout_cfg: RolloutConfig | None = None,
    rng: np.random.Generator | None = None,
    oracles: Sequence[str] | None = None,
) -> Acceptance:
    """Name the instructed part, then try the oracles on it until one passes the acceptance test.

    The part is drawn among the visible movable parts (:func:`choose_target`; the episode's own
    ``target_link`` is kept when it names one); each oracle of ``oracles`` (default
    ``cfg.oracles``) gets up to ``cfg.max_trials`` pulls. The episode is accepted when any pull
    opens the instructed part.

    Args:
        world: A :class:`~robmrag.sim.world.SimWorld`.
        asset: The object.
        episode: The candidate episode.
        cfg: Sampling / acceptance settings.
        rollout_cfg: How the pulls are executed (default: released straight pull, no final render).
        rng: Oracle randomness (default: seeded from ``episode.seed``).
        oracles: Strategy names of :data:`robmrag.sim.oracle.ORACLES`.
    """
    from robmrag.sim.oracle import ORACLES
    from robmrag.sim.rollout import rollout

    rcfg = rollout_cfg or RolloutConfig(render_final=False)
    rng = rng or np.random.default_rng(episode.seed + 7919)
    obs = world.reset(asset, episode)
    target = episode.target_link or choose_target(obs, list(world.movable), rng,
                                                  cfg.min_target_pixels)
    empty = EpisodeOutcome(success={}, attached=False, contact_link="", target_joint="", dq=0.0,
                           dq_rel=0.0, direction_dot=0.0, contact_disp=0.0,
                           failure="no_visible_part", n_steps=0)
    if target is None:
        return Acceptance(False, episode, None, empty, 0, "no_visible_part", [], obs)
    ep = dataclasses.replace(episode, target_link=target)
    tries: list[dict] = []
    res, action, name = None, None, ""
    for name in oracles or cfg.oracles:
        fn = ORACLES[name]

        def policy(o: Observation, fn=fn) -> PoseAction | None:
            parts = [world.part_geometry(li) for li in sorted(world.movable)]
            return fn(o, parts, rng, cfg, target)

        for _ in range(cfg.max_trials):
            res = rollout(world, asset, ep, policy, rcfg, fresh=obs if not tries else None)
            action = res.action
            failure = "no_pixel" if action is None else res.outcome.failure
            tries.append({"oracle": name, "failure": failure, "dq": round(res.outcome.dq, 5)})
            if accepted(res.outcome, cfg):
                px = (int(round(action.contact_px[0])), int(round(action.contact_px[1])))
                ep = dataclasses.replace(ep, oracle_pixel=px, oracle=name)
                return Acceptance(True, ep, action, res.outcome, len(tries), None, tries, obs,
                                  res.final_rgb)
    assert res is not None
    if action is not None:
        px = (int(round(action.contact_px[0])), int(round(action.contact_px[1])))
        ep = dataclasses.replace(ep, oracle_pixel=px, oracle=name)
    # no failure at the loosest delta, yet not the acceptance test: it moved, but too little
    reason = tries[-1]["failure"] or "below_acceptance"
    return Acceptance(False, ep, action, res.outcome, len(tries), reason, tries, obs,
                      res.final_rgb)
