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
from robmrag.sim.oracle import oracle_action
from robmrag.sim.types import CameraSpec, EpisodeOutcome, EpisodeSpec, PoseAction


def _rel(path) -> str:
    """``path`` relative to the working directory (the project root) where possible."""
    from pathlib import Path

    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def sample_camera(asset: AssetInfo, rng: np.random.Generator, cfg: CameraConfig) -> CameraSpec:
    """A camera on the sphere around the object, distance scaled by its bbox diagonal."""
    theta = float(rng.uniform(*cfg.theta_range))
    phi = float(rng.uniform(*cfg.phi_range))
    dist = float(rng.uniform(*cfg.dist_range)) * asset.bbox_diagonal / cfg.reference_diagonal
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
    """Draw one episode of ``asset``: scale, joint state, camera and seed.

    Args:
        asset: The object.
        rng: Randomness.
        cfg: Sampling settings.
        episode_id: The id to give it.
        instruction: The task text.
        camera: Camera settings (default :class:`CameraConfig`).
        dof_names: Active joint names in SAPIEN order; loaded from the URDF when omitted.

    Returns:
        The episode (``target_link``/``oracle_pixel`` are filled by :func:`accept_episode`).
    """
    if dof_names is None:
        from robmrag.sim.world import dof_joint_names

        dof_names = dof_joint_names(asset)
    scale = float(rng.uniform(*cfg.scale_range))
    _, qpos = sample_qpos(asset, rng, cfg, scale, dof_names)
    cam = sample_camera(asset, rng, camera or CameraConfig())
    return EpisodeSpec(
        episode_id=episode_id,
        category=asset.category,
        instance_id=asset.instance_id,
        asset_dir=_rel(asset.root),
        scale=scale,
        qpos=qpos,
        camera=cam,
        seed=int(rng.integers(2**31 - 1)),
        instruction=instruction,
    )


def accepted(outcome: EpisodeOutcome, cfg: EpisodeSamplingConfig) -> bool:
    """The released acceptance test (collect_data.py): attached, ``direction_dot >
    accept_direction`` and (``dq > accept_delta`` or ``dq/range > accept_rel``)."""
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
        episode: The episode, with ``target_link`` and ``oracle_pixel`` of the last trial.
        action: The last oracle action (``None`` if no pixel qualified).
        outcome: The last trial's outcome.
        trials: Trials run.
    """

    accepted: bool
    episode: EpisodeSpec
    action: PoseAction | None
    outcome: EpisodeOutcome
    trials: int


def accept_episode(
    world,
    asset: AssetInfo,
    episode: EpisodeSpec,
    cfg: EpisodeSamplingConfig,
    rollout_cfg: RolloutConfig | None = None,
    rng: np.random.Generator | None = None,
) -> Acceptance:
    """Run the oracle pull (up to ``cfg.max_trials`` times) and apply the acceptance test.

    Args:
        world: A :class:`~robmrag.sim.world.SimWorld`.
        asset: The object.
        episode: The candidate episode.
        cfg: Sampling / acceptance settings.
        rollout_cfg: How the oracle pull is executed (default: released straight pull, no final
            render).
        rng: Oracle randomness (default: seeded from ``episode.seed``).
    """
    from robmrag.sim.rollout import rollout

    rcfg = rollout_cfg or RolloutConfig(render_final=False)
    rng = rng or np.random.default_rng(episode.seed + 7919)

    def policy(obs):
        parts = [world.part_geometry(li) for li in sorted(world.movable)]
        return oracle_action(
            obs, parts, rng, cfg.aff_threshold, cfg.normal_noise_mean, cfg.normal_noise_std
        )

    res, trials = None, 0
    while trials < cfg.max_trials:
        trials += 1
        res = rollout(world, asset, episode, policy, rcfg)
        if accepted(res.outcome, cfg):
            break
    assert res is not None
    ep = episode
    if res.action is not None:
        px = (int(round(res.action.contact_px[0])), int(round(res.action.contact_px[1])))
        ep = dataclasses.replace(episode, target_link=res.outcome.contact_link, oracle_pixel=px)
    return Acceptance(accepted(res.outcome, cfg), ep, res.action, res.outcome, trials)
