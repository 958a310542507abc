"""The bounded gripper, the parts' physics and success on the instructed part (fixture cabinet and
a few procedural instances; about half a minute)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

pytestmark = pytest.mark.sim
pytest.importorskip("sapien")

from robmrag.sim.config import RolloutConfig  # noqa: E402
from robmrag.sim.oracle import joint_action, opening_motion, oracle_action  # noqa: E402
from robmrag.sim.rollout import rollout, run_episode  # noqa: E402
from robmrag.sim.types import CameraSpec, EpisodeSpec  # noqa: E402

FAST = dict(render_final=False)


def _episode(asset, qpos=(0.0, 0.0), target: str = "", seed: int = 0) -> EpisodeSpec:
    cam = CameraSpec(theta=1.1 * math.pi, phi=math.pi / 5, dist=5.0 * asset.bbox_diagonal / 2.0)
    return EpisodeSpec(f"fixture/g{seed}", asset.category, asset.instance_id, str(asset.root), 1.0,
                       tuple(qpos), cam, seed, target_link=target)


def _oracle_on(world, link: str, seed: int = 1):
    rng = np.random.default_rng(seed)

    def policy(obs):
        return oracle_action(obs, [world.part_geometry(obs.link_names.index(link))], rng)

    return policy


def _with_part(asset, link: str, **changes):
    parts = tuple(dataclasses.replace(p, **changes) if p.link_name == link else p
                  for p in asset.parts)
    return dataclasses.replace(asset, parts=parts)


def test_parts_get_their_mass_and_friction(world, cabinet) -> None:
    heavy = _with_part(cabinet, "drawer", mass=7.5, friction=12.0)
    world.reset(heavy, _episode(heavy))
    drawer = world.links[world.link_names.index("drawer")]
    assert drawer.mass == pytest.approx(7.5, rel=1e-5)
    assert world.part_physics["drawer"].friction == pytest.approx(12.0)
    j = world.joints[world.joint_names.index("drawer_joint")]
    assert j.force_limit == pytest.approx(12.0, rel=1e-5) and j.stiffness == 0
    # a part with no stated physics gets the middle of data/physics.yaml's range
    world.reset(cabinet, _episode(cabinet))
    assert world.part_physics["drawer"].mass == pytest.approx(5.0)


@pytest.mark.parametrize("category, stays_open", [("Laptop", True), ("Box", False)])
def test_friction_holds_a_lid_or_lets_it_fall(world, tmp_path, category, stays_open) -> None:
    """A laptop hinge holds its lid where it is left; a box lid falls shut under its weight."""
    from robmrag.assets import generate_asset

    asset = generate_asset(category, "g0", 5, tmp_path / category)
    ep = dataclasses.replace(_episode(asset), qpos=(1.0,))
    world.reset(asset, ep, render=False)
    world.hold(1000)
    q = float(world.qpos()[0])
    assert (q > 0.95) if stays_open else (q < 0.2), q


def test_the_hand_is_stopped_by_what_it_pushes(world, cabinet) -> None:
    """Driven 15 cm into the cabinet's side, the force-limited hand stays at its surface."""
    world.reset(cabinet, _episode(cabinet), render=False)
    world.set_hand_drive(force_limit=70.0)
    down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # approach along -z, onto the top
    world.teleport_gripper(np.array([0.0, 0.0, 0.30 + 0.05 + world.tip_length]), down)
    world.move_gripper(np.array([0.0, 0.0, 0.30 - 0.15 + world.tip_length]), 600)
    world.hold(200)
    assert world.tip_point()[2] > 0.28  # the top's surface is at 0.30


def test_a_stiff_part_is_not_pulled_harder_than_the_cup_holds(world, cabinet) -> None:
    stiff = _with_part(cabinet, "drawer", friction=200.0)
    ep = _episode(stiff, target="drawer")
    follow = run_episode(world, stiff, ep, _oracle_on(world, "drawer"), RolloutConfig(**FAST))
    assert follow.attached and follow.failure == "no_motion" and follow.dq < 0.01
    straight = run_episode(world, stiff, ep, _oracle_on(world, "drawer"),
                           RolloutConfig(mode="straight", **FAST))
    assert straight.failure == "slipped", straight.extra
    assert straight.extra["slip"]["force_n"] >= 40.0 and straight.extra["slip"]["why"] == "force"


def test_a_straight_pull_peels_off_a_turning_door_and_follow_opens_it(world, cabinet) -> None:
    ep = _episode(cabinet, target="door")
    straight = run_episode(world, cabinet, ep, _oracle_on(world, "door", 2),
                           RolloutConfig(mode="straight", **FAST))
    assert "slip" in straight.extra and 0.05 < straight.dq < 0.7, (straight.dq, straight.extra)
    follow = run_episode(world, cabinet, ep, _oracle_on(world, "door", 2), RolloutConfig(**FAST))
    assert follow.failure is None and follow.dq > straight.dq
    assert follow.extra["follow_turn_deg"] > 5.0


def test_success_is_measured_on_the_instructed_part(world, cabinet) -> None:
    ep = _episode(cabinet, target="door")
    o = run_episode(world, cabinet, ep, _oracle_on(world, "drawer"), RolloutConfig(**FAST))
    assert o.failure == "wrong_part" and not any(o.success.values())
    assert o.contact_link == "drawer" and o.target_joint == "door_joint" and o.dq < 0.01
    assert o.extra["contact_dq"] > 0.05  # the drawer did open
    ok = run_episode(world, cabinet, dataclasses.replace(ep, target_link="drawer"),
                     _oracle_on(world, "drawer"), RolloutConfig(**FAST))
    assert ok.failure is None and ok.target_joint == "drawer_joint"


def test_joint_oracle_pulls_along_the_motion_at_the_largest_lever(world, cabinet) -> None:
    from robmrag.sim.affordance import affordance_map

    obs = world.reset(cabinet, _episode(cabinet))
    parts = [world.part_geometry(li) for li in sorted(world.movable)]
    act = joint_action(obs, parts, np.random.default_rng(0), "door")
    r, c = (int(x) for x in act.contact_px)
    door = parts[[p.link_name for p in parts].index("door")]
    assert obs.link_seg[r, c] == door.link_index
    assert affordance_map(obs, [door])[r, c] >= 0.9
    pull_w = obs.cam2world[:3, :3] @ -np.asarray(act.up_cam)
    assert pull_w @ opening_motion(door, obs.points_world[r, c]) == pytest.approx(1.0, abs=1e-5)
    res = rollout(world, cabinet, _episode(cabinet, target="door"), act, RolloutConfig(**FAST))
    assert res.outcome.failure is None


def test_yaw_turns_the_object(world, cabinet) -> None:
    a = world.reset(cabinet, _episode(cabinet), render=False)
    assert a is None
    p0 = world.part_geometry(world.link_names.index("door")).axis_origin
    world.reset(cabinet, dataclasses.replace(_episode(cabinet), yaw=0.3), render=False)
    p1 = world.part_geometry(world.link_names.index("door")).axis_origin
    rot = np.array([[math.cos(0.3), -math.sin(0.3)], [math.sin(0.3), math.cos(0.3)]])
    np.testing.assert_allclose(p1[:2], rot @ p0[:2], atol=1e-5)
