"""The SAPIEN world of an episode: scene, object, camera and a flying Panda-hand suction gripper.

One :class:`SimWorld` lives as long as its process. It draws with the process's only
``sapien.render.SapienRenderer`` (:func:`process_renderer`; the first picture costs seconds of
lighting set-up on lavapipe, paid once) and builds a fresh scene per episode (about 7 ms), so that an episode is a
pure function of its :class:`~robmrag.sim.types.EpisodeSpec` and action.

Gripper: the Franka Panda hand shipped by ``mani-skill`` (``hand.glb`` and two ``finger.glb``
visuals, the hand's convex collision mesh and the fingers' rubber-tip boxes) as **one rigid
body** with the fingers closed, scaled by ``gripper_scale`` (1.2 as in the ManipLLM test). Frame:
x forward, y left (finger opening axis), z up = the approach direction. Gravity is off (an arm
carries it) and a **force-limited drive** pulls it toward a target that moves along straight
segments every step (:meth:`SimWorld.set_hand_drive`: a Cartesian impedance of bounded force and
torque, as a Franka arm holds a hand), so it can be stopped by what it pushes against.

Suction is a ``PhysxDriveComponent`` between the hand and the touched part, anchored at the
touch point: a cup of finite linear and tilt stiffness that **lets go** when the load on it
exceeds its breakaway force or torque (:meth:`SimWorld.attach`; the release is recorded in
:attr:`SimWorld.slip`). It is only created when scene contacts show the finger tips touching
that part (:meth:`SimWorld.touching`), never through the air.

Objects: every movable part gets the mass, Coulomb friction and drag its asset states
(:mod:`robmrag.assets.physics`), scaled to the episode; friction is a zero-stiffness joint drive
whose force saturates at the friction (a part stays put under a load below it, and slides at
once above it).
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

from robmrag.assets.physics import PartPhysics, default_physics  # noqa: E402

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


def smoothstep(t):
    """``3 t^2 - 2 t^3`` (a number or an array): 0 at 0, 1 at 1, zero speed at both ends."""
    return t * t * (3.0 - 2.0 * t)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b`` (3x3)."""
    v = np.cross(a, b)
    c = float(a @ b)
    s = float(np.linalg.norm(v))
    if s < 1e-9:
        return np.eye(3)
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def _rotation_angle(R: np.ndarray) -> float:
    """The angle of a rotation matrix (rad)."""
    return math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0)))


def part_physics(asset: AssetInfo, part, scale: float) -> PartPhysics:
    """A part's mass, friction and drag in an episode at ``scale``: what its asset states, the
    middle of ``data/physics.yaml``'s range where it states nothing (a real PartNet folder; a
    hinge's lever then taken as a quarter of the object's diagonal)."""
    lever = part.lever or 0.25 * asset.bbox_diagonal
    d = default_physics(asset.category, part.semantic, part.joint_type, lever)
    ph = PartPhysics(part.mass if part.mass is not None else d.mass,
                     part.friction if part.friction is not None else d.friction,
                     part.drag if part.drag is not None else d.drag)
    return ph.at_scale(part.joint_type, scale)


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
        self.slip: dict | None = None
        self.part_physics: dict[str, PartPhysics] = {}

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
        self.entity_to_link = {lk.entity.per_scene_id: i for i, lk in enumerate(self.links)}
        part_by_link = {p.link_name: p for p in asset.parts}
        self.part_physics = {}
        for j in self.joints:
            child = j.get_child_link()
            part = part_by_link.get(child.name)
            if part is None:
                continue
            ph = part_physics(asset, part, scale)
            self.part_physics[part.link_name] = ph
            m0 = float(child.mass)
            if m0 > 0:
                child.set_mass(ph.mass)
                child.set_inertia(np.asarray(child.inertia, dtype=np.float32) * (ph.mass / m0))
            child.set_linear_damping(ph.drag / ph.mass)
            # Coulomb friction: a zero-stiffness drive whose force saturates at the friction; below
            # the slip speed at the handle it is a stiff damper, so a part under a smaller load
            # creeps slower than that
            lever = (part.lever or 0.25 * asset.bbox_diagonal) * scale
            v_joint = c.friction_slip_speed / (lever if part.joint_type != "prismatic" else 1.0)
            if ph.friction > 0:
                j.set_drive_properties(0.0, ph.friction / v_joint, ph.friction)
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
        self.gripper = b.build(name="gripper")
        body = self.gripper.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        body.disable_gravity = True
        self.gripper_body = body
        self._hand_inertia = np.asarray(body.inertia, dtype=np.float64) / float(body.mass)
        self.tip_length = HAND_TIP_LENGTH * s
        self._hand_drive = scene.create_drive(None, sapien.Pose(), body, sapien.Pose())
        self._target = sapien.Pose(list(PARK_POSITION))
        self.set_hand_drive()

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
        self.slip = None
        scene = self._new_scene()
        self._lights(scene)
        self._load_object(scene, asset, episode.scale)
        if episode.yaw:
            half = 0.5 * float(episode.yaw)
            self.art.set_root_pose(sapien.Pose([0.0, 0.0, 0.0], [math.cos(half), 0.0, 0.0, math.sin(half)]))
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

    def set_hand_drive(self, stiffness: float = 2000.0, force_limit: float = 70.0,
                       rot_stiffness: float = 50.0, torque_limit: float = 12.0,
                       mass: float = 1.0) -> None:
        """The hand's impedance: linear stiffness (N/m) and force limit (N), rotational stiffness
        (N*m/rad) and torque limit (N*m), critically damped for a hand of ``mass`` kg."""
        body = self.gripper_body
        body.set_mass(float(mass))
        inertia = self._hand_inertia * float(mass)
        body.set_inertia(inertia.astype(np.float32))
        c = 2.0 * math.sqrt(stiffness * mass)
        d = self._hand_drive
        for f in (d.set_drive_property_x, d.set_drive_property_y, d.set_drive_property_z):
            f(float(stiffness), c, float(force_limit))
        cr = 2.0 * math.sqrt(rot_stiffness * float(np.max(inertia)))
        d.set_drive_property_slerp(float(rot_stiffness), cr, float(torque_limit))

    def teleport_gripper(self, position: np.ndarray, rotation: np.ndarray) -> None:
        """Place the hand at a pose at once, at rest, and make that its drive target."""
        pose = _pose(position, rotation)
        self.gripper.set_pose(pose)
        self.gripper_body.set_linear_velocity(np.zeros(3, dtype=np.float32))
        self.gripper_body.set_angular_velocity(np.zeros(3, dtype=np.float32))
        self._target = pose
        self._hand_drive.set_drive_target(pose)

    def hand_target(self) -> np.ndarray:
        """4x4 pose the hand's drive pulls it toward."""
        return self._target.to_transformation_matrix().astype(np.float64)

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
        """Move the hand in a straight line (rotation kept) to ``target`` over ``n_steps`` steps,
        with a smooth speed profile (:func:`smoothstep`: at rest at both ends, as an arm's
        trajectory generator moves; a step in velocity would jerk what the cup holds).

        Args:
            target: Final hand-origin position (world).
            n_steps: Steps of the move.
            guard_tol: If given, stop at the first contact with the object whose separation is
                below this (a guarded move), checked every ``guard_every`` steps.
            guard_every: Contact check period in steps.

        The drive target moves along the segment from where it is now; the hand follows it as
        far as its force limit allows.

        Returns:
            ``(steps taken, stopped on contact)``.
        """
        start = self._target.p.astype(np.float64)
        q = self._target.q
        target = np.asarray(target, dtype=np.float64)
        drive, step = self._hand_drive, self.scene.step
        check = self._suction_every
        for i in range(1, n_steps + 1):
            p = start + (target - start) * smoothstep(i / n_steps)
            self._target = sapien.Pose(p.astype(np.float32), q)
            drive.set_drive_target(self._target)
            step()
            if self._suction is not None and i % check == 0:
                self._check_suction()
            if (
                guard_tol is not None
                and i % guard_every == 0
                and self.touching(None, guard_tol) is not None
            ):
                self.n_steps += i
                return i, True
        self.n_steps += n_steps
        return n_steps, False

    def pull(self, direction: np.ndarray, travel: float, n_steps: int, follow_every: int = 0,
             follow_min_move: float = 0.01, max_load: float = math.inf) -> list[list[float]]:
        """Pull the hand ``travel`` metres, starting along ``direction``, over ``n_steps`` steps
        (smooth speed profile).

        ``follow_every = 0``: a straight line (the released pull). Otherwise a compliant pull that
        follows the part, as an impedance-controlled arm does: checked every ``follow_every``
        steps, once the hand has moved ``follow_min_move`` metres since the last re-aim the rest
        of the path is re-aimed along that displacement (where the part let it go; a shorter one
        is too noisy to tell a direction), the drive target keeps only its lead along the new
        direction (its sideways pull is dropped), and the hand's target orientation turns by the
        rotation from the old direction to the new one, so that a hinged part's cup is not
        twisted off. While the cup's load (checked with the cup) is above ``max_load`` newtons
        the path does not advance and the target's lead is shortened to bring the load back to
        it: the arm does not pull harder than its cup can hold, so a part too stiff for it stays
        where it is (and a part at the end of its travel stays held). Only the hand's own pose
        and the cup's load are measured, nothing of the object.

        Returns:
            The directions used, one per segment.
        """
        d = np.asarray(direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        drive, step = self._hand_drive, self.scene.step
        check = self._suction_every
        m = self.hand_target()
        R = m[:3, :3]
        tip = m[:3, 3] + self.tip_length * R[:, 2]  # the targets are kept for the cup (the tips)
        q = [float(x) for x in self._target.q]
        # the path's increments (smooth speed profile) and the hand origin's offset from its tips,
        # as plain floats: this loop runs every physics step
        ds = np.diff(travel * smoothstep(np.arange(n_steps + 1) / n_steps)).tolist()
        tx, ty, tz = (float(v) for v in tip)
        dx, dy, dz = (float(v) for v in d)
        ox, oy, oz = (float(v) for v in self.tip_length * R[:, 2])
        last = self.tip_point()
        dirs = [[round(float(x), 4) for x in d]]
        held = False
        Pose = sapien.Pose
        for i in range(1, n_steps + 1):
            if not held:
                k = ds[i - 1]
                tx, ty, tz = tx + k * dx, ty + k * dy, tz + k * dz
            self._target = Pose([tx - ox, ty - oy, tz - oz], q)
            drive.set_drive_target(self._target)
            step()
            if self._suction is not None and i % check == 0:
                force = self._check_suction()
                if self._suction is not None and force > max_load:
                    # hold back: shorten the lead to bring the load back to max_load
                    held = True
                    now = self.tip_point()
                    tip = now + (np.array([tx, ty, tz]) - now) * (max_load / force)
                    tx, ty, tz = (float(v) for v in tip)
                else:
                    held = False
            if follow_every and i % follow_every == 0 and i < n_steps:
                now = self.tip_point()
                moved = now - last
                n = float(np.linalg.norm(moved))
                if n >= follow_min_move:
                    last = now
                    d_new = moved / n
                    # keep the lead along the new direction, drop the sideways pull, and turn the
                    # hand about its finger tips (where the cup is)
                    tip = now + float((np.array([tx, ty, tz]) - now) @ d_new) * d_new
                    R = _rotation_between(d, d_new) @ R
                    q = [float(x) for x in _pose(np.zeros(3), R).q]
                    d = d_new
                    tx, ty, tz = (float(v) for v in tip)
                    dx, dy, dz = (float(v) for v in d)
                    ox, oy, oz = (float(v) for v in self.tip_length * R[:, 2])
                    dirs.append([round(float(x), 4) for x in d])
        self.n_steps += n_steps
        return dirs

    def hold(self, n_steps: int) -> None:
        """Step with the hand's drive target held where it is."""
        step = self.scene.step
        check = self._suction_every
        for i in range(1, n_steps + 1):
            step()
            if self._suction is not None and i % check == 0:
                self._check_suction()
        self.n_steps += n_steps

    def attach(self, link_index: int, point: np.ndarray, stiffness: float, damping: float,
               rot_stiffness: float = 0.0, break_force: float = math.inf,
               break_torque: float = math.inf, check_every: int = 10) -> None:
        """Create the suction cup between the hand and a link, anchored at ``point`` (world).

        Linear stiffness (N/m) and damping on x/y/z, tilt stiffness ``rot_stiffness`` (N*m/rad);
        every ``check_every`` steps the cup's load (``stiffness * stretch``, ``rot_stiffness *
        tilt``) is compared with its breakaway force and torque, and the cup lets go when
        either is exceeded (:attr:`slip` records when and why). The caller checks contact first.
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
        if rot_stiffness > 0:
            drive.set_drive_property_slerp(rot_stiffness, 0.02 * rot_stiffness)
        drive.set_drive_target(sapien.Pose())
        self._suction = drive
        self._cup = (link_index, pose_g, pose_l, float(stiffness),
                     float(rot_stiffness), float(break_force), float(break_torque))
        self._suction_every = max(1, int(check_every))
        self.slip = None
        for lk in self.links:
            lk.wake_up()

    _suction_every = 10

    def cup_load(self) -> tuple[float, float]:
        """The suction cup's load now: ``(force N, torque N*m)`` from its stretch and tilt."""
        li, pg, pl, k, k_rot, _, _ = self._cup
        a = self.gripper.pose * pg
        b = self.links[li].entity_pose * pl
        dp = a.p - b.p
        force = k * math.sqrt(float(dp @ dp))
        if k_rot <= 0:
            return force, 0.0
        w = abs(float(np.dot(a.q, b.q)))  # cos of half the relative rotation angle
        return force, k_rot * 2.0 * math.acos(min(1.0, w))

    def _check_suction(self) -> float:
        """Let the cup go when its load exceeds its breakaway force or torque; the force."""
        force, torque = self.cup_load()
        _, _, _, _, _, f_max, t_max = self._cup
        if force > f_max or torque > t_max:
            self.detach()
            self.slip = {"after_steps": self.n_steps, "force_n": round(force, 3),
                         "torque_nm": round(torque, 4),
                         "why": "force" if force > f_max else "torque"}
        return force

    def detach(self) -> None:
        """Release the suction cup (if attached)."""
        if self._suction is not None:
            self._suction.disable()
            self._suction = None

    @property
    def attached(self) -> bool:
        """Whether the suction cup holds."""
        return self._suction is not None

    def save_state(self) -> tuple:
        """Body state of the scene (``physx_system.pack``) and whether the cup holds, for probing."""
        return self.scene.physx_system.pack(), self._suction, self.slip

    def restore_state(self, state: tuple, gripper_pose: np.ndarray) -> None:
        """Restore :meth:`save_state`'s state (the cup re-attached if it held) and put the hand,
        at rest, and its drive target at ``gripper_pose``."""
        packed, suction, slip = state
        self.scene.physx_system.unpack(packed)
        if suction is not None and self._suction is None:
            suction.enable()
        self._suction, self.slip = suction, slip
        self.teleport_gripper(gripper_pose[:3, 3], gripper_pose[:3, :3])
