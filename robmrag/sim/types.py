"""Plain data passed between the simulator, the test set, the methods and the evaluation.

Camera frame (used by every "camera-frame" vector in this project, as in the released code):
SAPIEN's camera frame, **x forward (viewing direction), y left, z up**. Not OpenCV's.
Pixels are ``(row, col)`` with row 0 at the top; a normalised point is ``(row/H, col/W)``.
See :mod:`robmrag.sim.camera` for the projection and back-projection formulas.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass(frozen=True)
class CameraSpec:
    """Where the camera is: on a sphere around the object, looking at its centre.

    ``position = centre + dist * (cos(phi) cos(theta), cos(phi) sin(theta), sin(phi))``, world up +z.

    Attributes:
        theta: Azimuth in rad (the released protocol draws U(0.7 pi, 1.3 pi): the -x front half).
        phi: Elevation in rad (released: U(pi/6, pi/3)).
        dist: Distance from the look-at point in metres (already scaled to the object).
        width: Image width in pixels.
        height: Image height in pixels.
        fovy_deg: Vertical field of view in degrees.
        near: Near plane in metres.
        far: Far plane in metres.
        target: The look-at point in world coordinates.
    """

    theta: float
    phi: float
    dist: float
    width: int = 336
    height: int = 336
    fovy_deg: float = 35.0
    near: float = 0.01
    far: float = 100.0
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class EpisodeSpec:
    """A replayable episode: everything needed to rebuild the scene and the observation.

    Attributes:
        episode_id: Unique id, e.g. ``StorageFurniture/pg0012/003``.
        category: Category name.
        instance_id: Asset instance id.
        asset_dir: Asset folder, relative to the project root where possible.
        scale: Object scale.
        qpos: Initial joint positions of the articulation (all its DoF, SAPIEN order).
        camera: The camera.
        seed: Seed of everything random in the episode (gripper noise, AIA probes).
        instruction: The natural-language task, e.g. "pull open the top drawer of the cabinet".
        target_link: The instructed part's link: the part the instruction names and success is
            measured on (never shown to a method).
        oracle_pixel: The contact pixel (row, col) of the oracle pull that accepted the episode
            (analysis only).
        yaw: Rotation of the object about the world z axis (rad); the camera's azimuth ``theta``
            is drawn in the world, so the view of the object's front varies by both.
        oracle: The oracle strategy that accepted the episode (analysis only).
    """

    episode_id: str
    category: str
    instance_id: str
    asset_dir: str
    scale: float
    qpos: tuple[float, ...]
    camera: CameraSpec
    seed: int
    instruction: str = ""
    target_link: str = ""
    oracle_pixel: tuple[int, int] = (-1, -1)
    yaw: float = 0.0
    oracle: str = ""

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EpisodeSpec:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        d["camera"] = CameraSpec(**{**d["camera"], "target": tuple(d["camera"]["target"])})
        d["qpos"] = tuple(d["qpos"])
        d["oracle_pixel"] = tuple(d.get("oracle_pixel", (-1, -1)))
        return cls(**d)


@dataclass
class Observation:
    """One rendered RGB-D view.

    Attributes:
        rgb: (H, W, 3) uint8, white background.
        depth: (H, W) float32, distance along the camera x axis in metres, 0 where no object.
        points_cam: (H, W, 3) float32 points in the camera frame (x fwd, y left, z up).
        points_world: (H, W, 3) float32 points in the world frame.
        normals_cam: (H, W, 3) float32 unit surface normals in the camera frame (0 on background).
        link_seg: (H, W) int32, index into ``link_names`` of the link under each pixel, -1 if none.
        link_names: Names of the articulation's links, in the order ``link_seg`` indexes.
        movable_mask: (H, W) bool, pixels of movable parts.
        object_mask: (H, W) bool, pixels of the object.
        intrinsics: (3, 3) pinhole matrix ``[[fx,0,cx],[0,fy,cy],[0,0,1]]`` (OpenCV-style numbers,
            applied in the frame described in :mod:`robmrag.sim.camera`).
        cam2world: (4, 4) pose of the camera frame (x fwd, y left, z up) in the world.
    """

    rgb: np.ndarray
    depth: np.ndarray
    points_cam: np.ndarray
    points_world: np.ndarray
    normals_cam: np.ndarray
    link_seg: np.ndarray
    link_names: list[str]
    movable_mask: np.ndarray
    object_mask: np.ndarray
    intrinsics: np.ndarray
    cam2world: np.ndarray


@dataclass(frozen=True)
class PoseAction:
    """What a method outputs: a contact pixel and two camera-frame unit directions.

    Attributes:
        contact_px: (row, col) in pixels of the observation (floats allowed; rounded to a pixel).
        up_cam: Gripper "up" direction in the camera frame: the approach direction, pointing
            *into* the surface (the oracle uses minus the surface normal). The pull goes along
            ``-up``.
        forward_cam: Gripper forward direction in the camera frame (orthogonalised to up).
    """

    contact_px: tuple[float, float]
    up_cam: tuple[float, float, float]
    forward_cam: tuple[float, float, float]


@dataclass
class EpisodeOutcome:
    """Everything measured in one rollout. Every outcome is kept, failures included.

    Attributes:
        success: Success per delta, e.g. ``{"0.01": True, "0.03": True, "0.1": False}``.
        attached: Whether suction attached (the gripper really touched the part).
        contact_link: Link under the contact pixel ("" if none).
        target_joint: The joint of the instructed part ("" if no pull was executed).
        dq: Absolute displacement of the instructed part's joint (rad or m).
        dq_rel: ``dq / joint range``.
        direction_dot: ``-up_world . unit(displacement of the instructed part's point under the
            contact)`` (pull direction agreement).
        contact_disp: Length of that displacement in metres.
        failure: Why it failed at the loosest delta, or ``None`` on success. One of
            :data:`robmrag.sim.success.FAILURE_REASONS`.
        n_steps: Physics steps simulated.
        extra: Anything else worth keeping (AIA trace, timings).
    """

    success: dict[str, bool]
    attached: bool
    contact_link: str
    target_joint: str
    dq: float
    dq_rel: float
    direction_dot: float
    contact_disp: float
    failure: str | None
    n_steps: int
    extra: dict = field(default_factory=dict)

    def row_fields(self) -> dict:
        """The measured fields every results row carries (``failure``, ``attached``, ``dq``,
        ``dq_rel``, ``direction_dot``, ``wall_s``; ``error`` for a crash)."""
        row = {"failure": self.failure, "attached": self.attached, "dq": self.dq,
               "dq_rel": self.dq_rel, "direction_dot": self.direction_dot,
               "wall_s": self.extra.get("wall_s")}
        if self.failure == "crash":
            row["error"] = self.extra.get("error")
        return row
