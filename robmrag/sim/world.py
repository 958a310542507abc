"""The SAPIEN world of an episode: scene, object, camera and a flying Panda-hand suction gripper.

One :class:`SimWorld` lives as long as its process. It draws with the process's only
``sapien.render.SapienRenderer`` (:func:`process_renderer`; the first picture costs seconds of
lighting set-up on lavapipe, paid once) and builds a fresh scene per episode (about 7 ms), so that an episode is a
pure function of its :class:`~robmrag.sim.types.EpisodeSpec` and action.

Gripper: the Franka Panda hand shipped by ``mani-skill`` (``hand.glb`` and two ``finger.glb``
visuals, the hand's convex collision mesh and the fingers' rubber-tip boxes) as **one rigid
kinematic body** with the fingers closed, scaled by ``gripper_scale`` (1.2 as in the ManipLLM
test). Frame: x forward, y left (finger opening axis), z up = the approach direction. It is moved
with ``set_kinematic_target`` every step along straight segments, so it follows its path exactly
and never fights the solver (the released hand is a 6-DoF virtual-joint robot tracking twists; a
kinematic body gives the same path without its controller lag or drift). Suction is a
``PhysxDriveComponent`` between the gripper and the touched part, linear stiffness only (rotation
free), anchored at the touch point; it is only created when scene contacts show the finger tips
touching that part (:meth:`SimWorld.touching`), never through the air.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from robmrag.assets.model import AssetInfo
from robmrag.sim.affordance import PartGeometry
from robmrag.sim.camera import camera_pose, render_observation
from robmrag.sim.config import SceneConfig
from robmrag.sim.types import EpisodeSpec, Observation

os.environ.setdefault("LP_NUM_THREADS", "1")  # lavapipe threads; set before the renderer starts

import sapien  # noqa: E402

JOINT_LIMIT_CLIP = 10.0
PARK_POSITION = (0.0, 0.0, -100.0)  # far below the object, out of every camera's view
# Finger-tip extremity of the closed hand along its z axis at scale 1 (URDF: finger joint origin
# 0.0584 + rubber-tip box centre 0.04525 + half height 0.00925).
HAND_TIP_LENGTH = 0.0584 + 0.04525 + 0.00925


def panda_dir() -> Path:
    """The ``mani_skill/assets/robots/panda`` folder."""
    import mani_skill

    return Path(mani_skill.__file__).parent / "assets" / "robots" / "panda"


_DOF_CACHE: dict[str, tuple[str, ...]] = {}
_RENDERER: sapien.render.SapienRenderer | None = None


def process_renderer() -> sapien.render.SapienRenderer:
    """The process's one ``SapienRenderer``, created on first use (about 0.1 s).

    It must exist before the process loads any URDF: SAPIEN's loader makes render materials, and
    where it has to create the Vulkan context for them itself, on an NVIDIA GPU machine, that
    fails with ``vk::createInstanceUnique: ErrorIncompatibleDriver``; a renderer made first
    picks the GPU (or lavapipe) and the loader uses its context.
    """
    global _RENDERER
    if _RENDERER is None:
        _RENDERER = sapien.render.SapienRenderer()
    return _RENDERER


def dof_joint_names(asset: AssetInfo) -> tuple[str, ...]:
    """The names of the asset's active joints in SAPIEN qpos order (loaded once per process)."""
    key = str(asset.urdf_path)
    if key not in _DOF_CACHE:
        process_renderer()  # before the URDF load (see process_renderer)
        scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
        loader = scene.create_urdf_loader()
        loader.fix_root_link = True
        builders, _, _ = loader.parse(key)
        if len(builders) != 1:
            raise RuntimeError(
                f"{asset.key}: {key} holds {len(builders)} articulations, expected 1"
            )
        for lb in builders[0].link_builders:
            lb.visual_records = []  # physics only: no render system needed
        art = builders[0].build()
        _DOF_CACHE[key] = tuple(j.name for j in art.get_active_joints())
    return _DOF_CACHE[key]


def _pose(p: np.ndarray, R: np.ndarray) -> sapien.Pose:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = R, p
    return sapien.Pose(m)


class SimWorld:
    """A long-lived simulator: one renderer, one scene per episode.

    Args:
        scene_cfg: Physics and lighting.
        gripper_scale: Scale of the Panda hand.

    Attributes:
        scene: The current episode's scene (``None`` before :meth:`reset`).
        art: The object's articulation.
        links: Its link components, in SAPIEN order (``link_seg`` indexes these).
        link_names: Their names.
        movable: ``link index -> PartGeometry`` at load time (see :meth:`part_geometry`).
        episode: The current episode.
        settle_steps: Steps spent settling the current episode; ``settled`` whether it got still.
        n_steps: Physics steps taken since :meth:`reset` (settling excluded).
    """

    def __init__(self, scene_cfg: SceneConfig | None = None, gripper_scale: float = 1.2) -> None:
        self.cfg = scene_cfg or SceneConfig()
        self.gripper_scale = gripper_scale
        self.renderer = process_renderer()
        self.scene: sapien.Scene | None = None
        self.episode: EpisodeSpec | None = None
        self.asset: AssetInfo | None = None
        self.settle_steps = 0
        self.settled = False
        self.n_steps = 0
        self._suction: sapien.physx.PhysxDriveComponent | None = None

    # ----------------------------------------------------------------------------- building
    def _new_scene(self) -> sapien.Scene:
        c = self.cfg
        sapien.physx.set_scene_config(
            gravity=np.array([0.0, 0.0, c.gravity], dtype=np.float32),
            enable_pcm=False,
            bounce_threshold=2.0,
        )
        sapien.physx.set_body_config(
            solver_position_iterations=c.solver_position_iterations,
            solver_velocity_iterations=c.solver_velocity_iterations,
        )
        scene = sapien.Scene([sapien.physx.PhysxCpuSystem(), sapien.render.RenderSystem()])
        scene.set_timestep(c.timestep)
        return scene

    def _lights(self, scene: sapien.Scene) -> None:
        a = self.cfg.ambient
        scene.set_ambient_light([a, a, a])
        scene.add_directional_light([0, 1, -1], [0.5, 0.5, 0.5], shadow=False)
        for p in ((1, 2, 2), (1, -2, 2), (-1, 0, 1)):
            scene.add_point_light(p, [1.0, 1.0, 1.0], shadow=False)

    def _load_object(self, scene: sapien.Scene, asset: AssetInfo, scale: float) -> None:
        c = self.cfg
        loader = scene.create_urdf_loader()
        loader.fix_root_link = True
        loader.scale = float(scale)
        loader.set_material(c.static_friction, c.dynamic_friction, c.restitution)
        art = loader.load(str(asset.urdf_path))
        if art is None:
            raise RuntimeError(f"{asset.key}: SAPIEN could not load {asset.urdf_path}")
        self.art = art
        self.links = list(art.get_links())
        self.link_names = [lk.name for lk in self.links]
        self.joints = list(art.get_active_joints())
        self.joint_names = [j.name for j in self.joints]
        for j in self.joints:
            j.set_drive_properties(0.0, c.joint_damping)
        self.entity_to_link = {lk.entity.per_scene_id: i for i, lk in enumerate(self.links)}
        part_by_link = {p.link_name: p for p in asset.parts}
        self._movable_spec: dict[int, tuple[int, str]] = {}
        for d, j in enumerate(self.joints):
            child = j.get_child_link()
            li = self.link_names.index(child.name)
            if child.name in part_by_link or j.type in (
                "prismatic",
                "revolute",
                "revolute_unwrapped",
            ):
                jt = "prismatic" if j.type == "prismatic" else "revolute"
                self._movable_spec[li] = (d, jt)

    def _build_gripper(self, scene: sapien.Scene) -> None:
        s = self.gripper_scale
        mesh = panda_dir() / "franka_description" / "meshes"
        b = scene.create_actor_builder()
        b.add_visual_from_file(str(mesh / "visual" / "hand.glb"), scale=(s, s, s))
        b.add_convex_collision_from_file(
            str(mesh / "collision" / "hand.stl.convex.stl"), scale=(s, s, s)
        )
        z0 = 0.0584 * s
        for sign in (1.0, -1.0):
            q = [1.0, 0.0, 0.0, 0.0] if sign > 0 else [0.0, 0.0, 0.0, 1.0]  # right finger: z by pi
            b.add_visual_from_file(
                str(mesh / "visual" / "finger.glb"),
                pose=sapien.Pose([0, 0, z0], q),
                scale=(s, s, s),
            )
            b.add_box_collision(
                pose=sapien.Pose([0.0, sign * 7.58e-3 * s, z0 + 45.25e-3 * s]),
                half_size=(8.75e-3 * s, 7.6e-3 * s, 9.25e-3 * s),
            )
        b.set_initial_pose(sapien.Pose(list(PARK_POSITION)))
        self.gripper = b.build_kinematic(name="gripper")
        self.gripper_body = self.gripper.find_component_by_type(
            sapien.physx.PhysxRigidDynamicComponent
        )
        self.tip_length = HAND_TIP_LENGTH * s

    def reset(
        self, asset: AssetInfo, episode: EpisodeSpec, render: bool = True
    ) -> Observation | None:
        """Build the episode's scene, set its joint state, settle it and render the observation.

        Args:
            asset: The object.
            episode: The episode (scale, qpos, camera).
            render: Render and return the first observation.

        Returns:
            The observation (gripper parked out of view), or ``None`` when ``render`` is false.
        """
        self.scene = None  # drop the previous scene first
        self._suction = None
        scene = self._new_scene()
        self._lights(scene)
        self._load_object(scene, asset, episode.scale)
        if len(episode.qpos) != self.art.dof:
            raise ValueError(
                f"{episode.episode_id}: qpos has {len(episode.qpos)} values, "
                f"the articulation {self.art.dof} DoF"
            )
        self.art.set_qpos(np.asarray(episode.qpos, dtype=np.float32))
        self.art.set_qvel(np.zeros(self.art.dof, dtype=np.float32))
        self._build_gripper(scene)
        cs = episode.camera
        self.camera = scene.add_camera(
            "camera", cs.width, cs.height, math.radians(cs.fovy_deg), cs.near, cs.far
        )
        self.camera.entity.set_pose(sapien.Pose(camera_pose(cs)))
        self.scene, self.asset, self.episode = scene, asset, episode
        self.movable = {li: self.part_geometry(li) for li in self._movable_spec}
        self._settle()
        self.n_steps = 0
        return self.render() if render else None

    def _settle(self) -> None:
        c = self.cfg
        still, total = 0, 0
        while still < c.settle_still_steps and total < c.settle_max_steps:
            for _ in range(c.settle_check_every):
                self.scene.step()
            total += c.settle_check_every
            qv = self.art.get_qvel()
            still = (
                still + c.settle_check_every
                if (qv.size == 0 or np.abs(qv).max() < c.settle_qvel_tol)
                else 0
            )
        self.settle_steps, self.settled = total, still >= c.settle_still_steps

    # ----------------------------------------------------------------------------- queries
    def render(self) -> Observation:
        """Render the current state from the episode camera."""
        return render_observation(
            self.camera,
            self.episode.camera,
            self.entity_to_link,
            self.link_names,
            set(self._movable_spec),
        )

    def qpos(self) -> np.ndarray:
        """Joint positions (float64 copy)."""
        return np.asarray(self.art.get_qpos(), dtype=np.float64).copy()

    def link_pose(self, link_index: int) -> np.ndarray:
        """4x4 world pose of a link."""
        return self.links[link_index].entity_pose.to_transformation_matrix().astype(np.float64)

    def part_geometry(self, link_index: int) -> PartGeometry:
        """The joint of a movable link in the world, now."""
        d, jt = self._movable_spec[link_index]
        j = self.joints[d]
        m = j.get_global_pose().to_transformation_matrix()
        lim = np.clip(
            np.asarray(j.get_limits(), dtype=np.float64)[0], -JOINT_LIMIT_CLIP, JOINT_LIMIT_CLIP
        )
        return PartGeometry(
            link_index,
            self.link_names[link_index],
            j.name,
            jt,
            d,
            m[:3, 3].astype(np.float64),
            m[:3, 0].astype(np.float64),
            float(lim[0]),
            float(lim[1]),
        )

    def is_movable(self, link_index: int) -> bool:
        """Whether a link is the child of a 1-DoF joint."""
        return link_index in self._movable_spec

    # ----------------------------------------------------------------------------- gripper
    def gripper_pose(self) -> np.ndarray:
        """4x4 world pose of the hand (x forward, y left, z up = approach)."""
        return self.gripper.get_pose().to_transformation_matrix().astype(np.float64)

    def tip_point(self, pose: np.ndarray | None = None) -> np.ndarray:
        """World position of the closed finger tips' centre."""
        m = self.gripper_pose() if pose is None else pose
        return m[:3, 3] + self.tip_length * m[:3, 2]

    def teleport_gripper(self, position: np.ndarray, rotation: np.ndarray) -> None:
        """Place the hand at a pose at once (and make that its kinematic target)."""
        pose = _pose(position, rotation)
        self.gripper_body.set_kinematic_target(pose)
        self.gripper.set_pose(pose)

    def touching(self, link_index: int | None = None, tol: float = 0.002) -> np.ndarray | None:
        """Where the gripper touches the object (or one of its links), from the scene contacts.

        Args:
            link_index: Only contacts with this link; ``None`` for any object link.
            tol: Contact points with separation below this count as touching (m).

        Returns:
            The mean world position of the touching contact points, or ``None``.
        """
        want = {self.links[link_index]} if link_index is not None else set(self.links)
        pts = []
        for c in self.scene.get_contacts():
            b0, b1 = c.bodies
            if b0 is self.gripper_body:
                other = b1
            elif b1 is self.gripper_body:
                other = b0
            else:
                continue
            if other not in want:
                continue
            pts.extend(p.position for p in c.points if p.separation < tol)
        return np.mean(np.asarray(pts, dtype=np.float64), axis=0) if pts else None

    def move_gripper(
        self, target: np.ndarray, n_steps: int, guard_tol: float | None = None, guard_every: int = 5
    ) -> tuple[int, bool]:
        """Move the hand in a straight line (rotation kept) to ``target`` over ``n_steps`` steps.

        Args:
            target: Final hand-origin position (world).
            n_steps: Steps of the move.
            guard_tol: If given, stop at the first contact with the object whose separation is
                below this (a guarded move), checked every ``guard_every`` steps.
            guard_every: Contact check period in steps.

        Returns:
            ``(steps taken, stopped on contact)``.
        """
        m = self.gripper_pose()
        start = m[:3, 3].copy()
        q = sapien.Pose(m).q
        target = np.asarray(target, dtype=np.float64)
        body, step = self.gripper_body, self.scene.step
        for i in range(1, n_steps + 1):
            p = start + (target - start) * (i / n_steps)
            body.set_kinematic_target(sapien.Pose(p.astype(np.float32), q))
            step()
            if (
                guard_tol is not None
                and i % guard_every == 0
                and self.touching(None, guard_tol) is not None
            ):
                body.set_kinematic_target(sapien.Pose(p.astype(np.float32), q))
                self.n_steps += i
                return i, True
        self.n_steps += n_steps
        return n_steps, False

    def hold(self, n_steps: int) -> None:
        """Step with the hand held where it is."""
        step = self.scene.step
        for _ in range(n_steps):
            step()
        self.n_steps += n_steps

    def attach(self, link_index: int, point: np.ndarray, stiffness: float, damping: float) -> None:
        """Create the suction drive between the hand and a link, anchored at ``point`` (world).

        Linear x/y/z stiffness only (rotation free). The caller checks contact first.
        """
        g = self.gripper_pose()
        anchor = np.eye(4)
        anchor[:3, :3], anchor[:3, 3] = g[:3, :3], point
        pose_g = sapien.Pose(np.linalg.inv(g) @ anchor)
        pose_l = sapien.Pose(np.linalg.inv(self.link_pose(link_index)) @ anchor)
        drive = self.scene.create_drive(self.gripper_body, pose_g, self.links[link_index], pose_l)
        for f in (
            drive.set_drive_property_x,
            drive.set_drive_property_y,
            drive.set_drive_property_z,
        ):
            f(stiffness, damping)
        drive.set_drive_target(sapien.Pose())
        self._suction = drive
        for lk in self.links:
            lk.wake_up()

    @property
    def attached(self) -> bool:
        """Whether the suction drive exists."""
        return self._suction is not None

    def save_state(self) -> bytes:
        """Body state of the scene (``physx_system.pack``), for probing."""
        return self.scene.physx_system.pack()

    def restore_state(self, state: bytes, gripper_pose: np.ndarray) -> None:
        """Restore :meth:`save_state`'s state and the hand's kinematic target."""
        self.scene.physx_system.unpack(state)
        self.teleport_gripper(gripper_pose[:3, 3], gripper_pose[:3, :3])
