"""Simulator tests on the fixture cabinet (one shared SimWorld; about half a minute)."""

from __future__ import annotations

import dataclasses
import hashlib
import math

import numpy as np
import pytest

pytestmark = pytest.mark.sim
pytest.importorskip("sapien")

from robmrag.sim.affordance import affordance_map  # noqa: E402
from robmrag.sim.camera import backproject, dir_cam_to_world  # noqa: E402
from robmrag.sim.config import EpisodeSamplingConfig, RolloutConfig  # noqa: E402
from robmrag.sim.episodes import accept_episode, sample_episode  # noqa: E402
from robmrag.sim.oracle import oracle_action  # noqa: E402
from robmrag.sim.rollout import rollout, run_episode  # noqa: E402
from robmrag.sim.types import CameraSpec, EpisodeSpec, PoseAction  # noqa: E402

FAST_AIA = dict(mode="aia", aia_step=0.1, aia_candidates=4, aia_probe_steps=60, aia_move_steps=300)


def _episode(asset, seed: int = 0, qpos=(0.0, 0.0), theta: float = 1.1 * math.pi) -> EpisodeSpec:
    cam = CameraSpec(theta=theta, phi=math.pi / 5, dist=5.0 * asset.bbox_diagonal / 2.0)
    return EpisodeSpec(
        f"fixture/{seed:03d}",
        asset.category,
        asset.instance_id,
        str(asset.root),
        1.0,
        tuple(qpos),
        cam,
        seed,
    )


def _oracle_for(world, link: str, seed: int):
    rng = np.random.default_rng(seed)

    def policy(obs):
        li = obs.link_names.index(link)
        return oracle_action(obs, [world.part_geometry(li)], rng)

    return policy


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def test_observation_is_consistent(world, cabinet) -> None:
    obs = world.reset(cabinet, _episode(cabinet))
    assert obs.rgb.dtype == np.uint8 and obs.rgb.shape == (336, 336, 3)
    assert (obs.rgb[~obs.object_mask] == 255).all()  # white background
    assert obs.object_mask.mean() > 0.1 and (obs.depth[~obs.object_mask] == 0).all()
    assert set(np.unique(obs.link_seg)) == {-1, 0, 1, 2}
    assert (obs.movable_mask == (obs.link_seg >= 1)).all()
    # back-projecting depth reproduces the rendered points
    rows, cols = np.nonzero(obs.object_mask)
    pts = backproject(rows, cols, obs.depth[rows, cols], obs.intrinsics)
    np.testing.assert_allclose(pts, obs.points_cam[rows, cols], atol=2e-3)
    # the drawer front faces -x and the top faces +z, as seen in the camera frame
    nw = dir_cam_to_world(obs.normals_cam, obs.cam2world)
    drawer = obs.link_seg == 1
    np.testing.assert_allclose(np.median(nw[drawer], axis=0), [-1, 0, 0], atol=1e-3)
    top = (obs.link_seg == 0) & (obs.points_world[..., 2] > 0.295)
    np.testing.assert_allclose(np.median(nw[top], axis=0), [0, 0, 1], atol=1e-3)
    # affordance: drawer all 1, door increasing away from its hinge
    aff = affordance_map(obs, [world.part_geometry(1), world.part_geometry(2)])
    assert (aff[drawer] == 1).all() and aff[obs.link_seg == 0].max() == 0
    door = obs.link_seg == 2
    far = obs.points_world[..., 1] < -0.3
    assert aff[door & far].mean() > 0.8 > 0.2 > aff[door & (obs.points_world[..., 1] > 0.3)].mean()


@pytest.mark.parametrize("link", ["drawer", "door"])
def test_oracle_pull_succeeds(world, cabinet, link) -> None:
    res = rollout(world, cabinet, _episode(cabinet), _oracle_for(world, link, 1), RolloutConfig())
    o = res.outcome
    assert o.failure is None, o.extra
    assert o.attached and o.contact_link == link and o.target_joint == f"{link}_joint"
    assert all(o.success.values())
    assert o.direction_dot > 0.5 and o.n_steps == 10000
    assert res.final_rgb is not None and res.final_rgb.shape == (336, 336, 3)


def test_off_object_pixel_fails(world, cabinet) -> None:
    o = run_episode(world, cabinet, _episode(cabinet), PoseAction((2.0, 2.0), (1, 0, 0), (0, 0, 1)))
    assert o.failure == "off_object" and not any(o.success.values()) and not o.attached


def test_static_link_and_bad_actions_are_rows(world, cabinet) -> None:
    obs = world.reset(cabinet, _episode(cabinet))
    r, c = (int(x[0]) for x in np.nonzero(obs.link_seg == 0))
    o = run_episode(world, cabinet, _episode(cabinet), PoseAction((r, c), (1, 0, 0), (0, 0, 1)))
    assert o.failure == "not_movable" and o.contact_link == "base"
    o = run_episode(
        world, cabinet, _episode(cabinet), PoseAction((400.0, 3.0), (1, 0, 0), (0, 0, 1))
    )
    assert o.failure == "bad_action"
    o = run_episode(world, cabinet, _episode(cabinet), PoseAction((100, 100), (0, 0, 0), (0, 0, 1)))
    assert o.failure == "bad_action"
    bad = dataclasses.replace(cabinet, urdf_path=cabinet.root / "missing.urdf")
    o = run_episode(world, bad, _episode(cabinet), PoseAction((100, 100), (1, 0, 0), (0, 0, 1)))
    assert o.failure == "crash" and "error" in o.extra


def test_stopping_short_does_not_attach(world, cabinet) -> None:
    cfg = RolloutConfig(start_dist=0.40, contact_dist=0.30, pull_dist=0.70, render_final=False)
    o = run_episode(world, cabinet, _episode(cabinet), _oracle_for(world, "drawer", 1), cfg)
    assert o.failure == "no_contact" and not o.attached and o.dq < 1e-4


def test_straight_and_aia_both_run(world, cabinet) -> None:
    ep = _episode(cabinet, qpos=(0.0, 0.3))
    straight = run_episode(
        world, cabinet, ep, _oracle_for(world, "door", 2), RolloutConfig(render_final=False)
    )
    aia = run_episode(
        world,
        cabinet,
        ep,
        _oracle_for(world, "door", 2),
        RolloutConfig(render_final=False, **FAST_AIA),
    )
    assert straight.failure is None and aia.failure is None, (straight.extra, aia.extra)
    assert len(aia.extra["aia"]["dirs"]) == 4 and aia.extra["aia"]["probe_steps"] > 0
    assert aia.n_steps > straight.n_steps
    assert aia.dq > 0.1 and straight.dq > 0.1


def test_fresh_worlds_are_deterministic(world, cabinet) -> None:
    from robmrag.sim.world import SimWorld

    ep = _episode(cabinet, seed=3, qpos=(0.1, 0.2), theta=0.9 * math.pi)
    runs = []
    for w in (SimWorld(), SimWorld()):
        res = rollout(w, cabinet, ep, _oracle_for(w, "door", 5), RolloutConfig(**FAST_AIA))
        obs = res.observation
        runs.append(
            (
                _digest(obs.rgb, obs.depth, obs.points_cam, obs.normals_cam, obs.link_seg),
                _digest(res.final_rgb),
                res.outcome.success,
                res.outcome.dq,
                res.outcome.direction_dot,
                res.outcome.n_steps,
            )
        )
    assert runs[0] == runs[1]


def test_sample_and_accept_episode(world, cabinet) -> None:
    cfg = EpisodeSamplingConfig()
    a = sample_episode(cabinet, np.random.default_rng(4), cfg, "fixture/s0", "pull open the drawer")
    b = sample_episode(cabinet, np.random.default_rng(4), cfg, "fixture/s0", "pull open the drawer")
    assert a == b and 0.7 <= a.scale <= 1.2 and len(a.qpos) == 2
    assert 0.7 * math.pi <= a.camera.theta <= 1.3 * math.pi
    assert math.pi / 6 <= a.camera.phi <= math.pi / 3
    assert 4.5 <= a.camera.dist <= 5.5  # the released fixed distance range (distance_exponent 0)
    assert -0.35 <= a.yaw <= 0.35
    assert EpisodeSpec.from_dict(a.to_dict()) == a
    acc = accept_episode(world, cabinet, _episode(cabinet), dataclasses.replace(cfg, max_trials=3))
    assert acc.accepted and acc.episode.target_link in ("drawer", "door")
    assert acc.episode.oracle_pixel != (-1, -1) and acc.episode.oracle in cfg.oracles
    assert acc.tries[-1]["oracle"] == acc.episode.oracle and acc.reason is None
    # the contact of the accepting pull is on the instructed part
    assert acc.outcome.contact_link == acc.episode.target_link


def test_urdf_load_comes_after_the_process_renderer(cabinet) -> None:
    """dof_joint_names in a fresh process makes the renderer first, and SimWorld shares it (a URDF
    load that makes the Vulkan context itself fails on NVIDIA machines)."""
    import subprocess
    import sys

    code = (
        "import pickle, sys\n"
        "from robmrag.sim import world as W\n"
        "asset = pickle.loads(sys.stdin.buffer.read())\n"
        "assert W._RENDERER is None\n"
        "names = W.dof_joint_names(asset)\n"
        "first = W._RENDERER\n"
        "assert first is not None\n"
        "assert W.SimWorld().renderer is first\n"
        "print(','.join(names))\n"
    )
    import pickle

    out = subprocess.run([sys.executable, "-c", code], input=pickle.dumps(cabinet),
                         capture_output=True, timeout=120)
    assert out.returncode == 0, out.stderr.decode()[-2000:]
    assert set(out.stdout.decode().strip().split(",")) == {"drawer_joint", "door_joint"}
