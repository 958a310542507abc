"""Frozen, plain configuration of the simulator: scene, camera, rollout and episode sampling.

Every field is a number, a string or a tuple of numbers so that :mod:`robmrag.config` can build
these from ``params.yaml`` sections. The defaults are the *released* protocol (PROTOCOL.md sections
2, 3 and 7): dt = 1/500 s, 2000-step motion segments, 336x336 images at fovy 35 degrees.
Invalid values raise :class:`robmrag.errors.ConfigError` naming the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from robmrag.errors import ConfigError


def _positive(obj: object, prefix: str, *names: str, allow_zero: bool = False) -> None:
    for name in names:
        v = getattr(obj, name)
        ok = isinstance(v, (int, float)) and math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
        if not ok:
            raise ConfigError(
                f"{prefix}.{name}", "a number >= 0" if allow_zero else "a number > 0", got=v
            )


def _range(
    obj: object, prefix: str, name: str, lo: float = -math.inf, hi: float = math.inf
) -> None:
    v = getattr(obj, name)
    ok = (
        isinstance(v, (tuple, list))
        and len(v) == 2
        and all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)
        and lo <= v[0] <= v[1] <= hi
    )
    if not ok:
        raise ConfigError(
            f"{prefix}.{name}", f"a pair (low, high) with {lo} <= low <= high <= {hi}", got=v
        )


def _int(obj: object, prefix: str, *names: str, minimum: int = 0) -> None:
    for name in names:
        v = getattr(obj, name)
        if not isinstance(v, int) or isinstance(v, bool) or v < minimum:
            raise ConfigError(f"{prefix}.{name}", f"an integer >= {minimum}", got=v)


@dataclass(frozen=True)
class SceneConfig:
    """Physics and lighting of an episode's scene (PROTOCOL 2.1).

    Attributes:
        timestep: Physics step in seconds (released: 1/500).
        gravity: Gravity along world z in m/s^2 (released: -9.81).
        solver_position_iterations: PhysX position iterations (released: 20).
        solver_velocity_iterations: PhysX velocity iterations.
        static_friction: Static friction of the object's material (released: 4).
        dynamic_friction: Dynamic friction of the object's material (released: 4).
        restitution: Restitution of the object's material (released: 0.01).
        friction_slip_speed: Joint friction is a drive whose force saturates at the part's
            friction (:mod:`robmrag.assets.physics`); below this speed at the handle (m/s) it acts
            as a stiff damper, so a part loaded below its friction creeps slower than this. The
            released code instead damps every joint by 10 and lets gravity close what it can.
        ambient: Ambient light intensity, all channels (released: 0.5).
        settle_still_steps: The scene is settled after this many consecutive still steps. The
            released code asks for 5000 (10 s) and discards scenes that never settle; a fixed-root
            object at rest is still from the first step, so 250 (0.5 s) is the default here.
        settle_max_steps: At most this many settling steps (released: 20000).
        settle_qvel_tol: "Still" means every joint speed is below this (rad/s or m/s).
        settle_check_every: Check stillness every this many steps (Python overhead per check).
    """

    timestep: float = 1.0 / 500.0
    gravity: float = -9.81
    solver_position_iterations: int = 20
    solver_velocity_iterations: int = 1
    static_friction: float = 4.0
    dynamic_friction: float = 4.0
    restitution: float = 0.01
    friction_slip_speed: float = 0.002
    ambient: float = 0.5
    settle_still_steps: int = 250
    settle_max_steps: int = 20000
    settle_qvel_tol: float = 1e-3
    settle_check_every: int = 50

    def __post_init__(self) -> None:
        _positive(self, "scene", "timestep", "settle_qvel_tol", "friction_slip_speed")
        _positive(
            self,
            "scene",
            "static_friction",
            "dynamic_friction",
            "restitution",
            "ambient",
            allow_zero=True,
        )
        if not isinstance(self.gravity, (int, float)) or not math.isfinite(self.gravity):
            raise ConfigError("scene.gravity", "a finite number", got=self.gravity)
        _int(
            self,
            "scene",
            "solver_position_iterations",
            "solver_velocity_iterations",
            "settle_check_every",
            minimum=1,
        )
        _int(self, "scene", "settle_still_steps", "settle_max_steps", minimum=0)
        if self.settle_max_steps < self.settle_still_steps:
            raise ConfigError(
                "scene.settle_max_steps", ">= settle_still_steps", got=self.settle_max_steps
            )


@dataclass(frozen=True)
class CameraConfig:
    """How episode cameras are drawn (PROTOCOL 2.3).

    ``position = dist * (cos(phi) cos(theta), cos(phi) sin(theta), sin(phi))`` around the object
    centre, with ``dist = U(dist_range) * bbox_diagonal / reference_diagonal``.

    Attributes:
        width: Image width in pixels (released: 336).
        height: Image height in pixels (released: 336).
        fovy_deg: Vertical field of view in degrees (released: 35).
        near: Near plane in metres.
        far: Far plane in metres.
        theta_range: Azimuth range in rad (released: (0.7 pi, 1.3 pi), the -x front half).
        phi_range: Elevation range in rad (released: (pi/6, pi/3)).
        dist_range: Distance range (released: (4.5, 5.5)) for an object whose bbox diagonal is
            ``reference_diagonal``; scaled linearly by the object's diagonal.
        reference_diagonal: The diagonal at which ``dist_range`` applies unscaled. 2.0 makes an
            object (at scale ~1) span about half of the 336-pixel frame at d = 5 (the frame is
            ``2 d tan(17.5 deg) = 3.15`` diagonals-of-2 tall; the projected extent of a box is about
            0.8 of its diagonal), which is how PartNet-Mobility objects look in the released images.
        distance_exponent: ``dist = U(dist_range) * (bbox_diagonal / reference_diagonal) **
            distance_exponent``. 0 is the released protocol (a fixed distance range, so an
            object's size in the image varies with its size); 1 frames every object alike.
    """

    width: int = 336
    height: int = 336
    fovy_deg: float = 35.0
    near: float = 0.01
    far: float = 100.0
    theta_range: tuple[float, float] = (0.7 * math.pi, 1.3 * math.pi)
    phi_range: tuple[float, float] = (math.pi / 6, math.pi / 3)
    dist_range: tuple[float, float] = (4.5, 5.5)
    reference_diagonal: float = 2.0
    distance_exponent: float = 0.0

    def __post_init__(self) -> None:
        _int(self, "camera", "width", "height", minimum=8)
        if not (isinstance(self.distance_exponent, (int, float)) and 0 <= self.distance_exponent <= 1):
            raise ConfigError("camera.distance_exponent", "a number in [0, 1]",
                              got=self.distance_exponent)
        if not (isinstance(self.fovy_deg, (int, float)) and 1.0 <= self.fovy_deg <= 170.0):
            raise ConfigError("camera.fovy_deg", "degrees in [1, 170]", got=self.fovy_deg)
        _positive(self, "camera", "near", "far", "reference_diagonal")
        if self.far <= self.near:
            raise ConfigError("camera.far", "> near", got=self.far)
        _range(self, "camera", "theta_range", -4 * math.pi, 4 * math.pi)
        _range(self, "camera", "phi_range", -math.pi / 2, math.pi / 2)
        _range(self, "camera", "dist_range", 1e-6)


ROLLOUT_MODES = ("straight", "follow", "aia")


@dataclass(frozen=True)
class RolloutConfig:
    """How a pose action is executed (PROTOCOL 3.1, 3.4).

    Distances are measured from the contact point ``p`` along ``-up`` to the gripper's *hand origin*
    (as in the released code, whose hand origin is ``tip_length * gripper_scale`` behind the
    finger tips); the approach is guarded and stops at first touch, so ``contact_dist`` smaller
    than the tip length (released: 0.10 < 0.124) means "push up to 2.4 cm in, stop on contact".

    Attributes:
        mode: ``straight`` (the released open-loop pull), ``follow`` (a compliant pull that
            follows the part: :meth:`robmrag.sim.world.SimWorld.pull`) or ``aia`` (active
            impedance adaptation with probes). A straight pull with a cup that can let go opens a
            hinged part only about 20 degrees before the cup peels off (the hand keeps its
            orientation while the part turns), and a lid then falls shut; the paper applies
            active impedance control.
        follow_every: ``follow``: re-aim every this many steps.
        follow_max_load: ``follow``: the pull holds back while the cup's load is above this
            fraction of its breakaway force (the arm does not pull harder than its cup holds).
        wait_steps: Steps held at the start pose before the approach (released: 2000).
        approach_steps: Steps of the approach move (released: 2000).
        contact_wait_steps: Steps held after the approach (released: 2000).
        pull_steps: Steps of the pull move (released: 2000).
        post_pull_wait_steps: Steps held at the end of the pull (released: 2000).
        start_dist: Hand origin distance from ``p`` at the start (released: 0.15 m).
        contact_dist: Hand origin distance from ``p`` at the end of the approach (released: 0.10 m).
        pull_dist: Hand origin distance from ``p`` at the end of the pull (released: 0.50 m).
        suction_stiffness: Linear stiffness of the suction cup, N/m (a bellows cup gives about 10 mm
            under 20 N: 2000; the released code uses a 45000 N/m spring that never lets go).
        suction_damping: Linear damping of the suction cup, N per m/s.
        suction_rot_stiffness: Tilt stiffness of the cup, N*m/rad (it reaches its breakaway torque
            at about 20 degrees of tilt, as bellows cups tolerate 15-30 degrees of surface angle;
            0: rotation free, as released).
        suction_break_force: The cup lets go above this load, N (a 30 mm cup at 60 kPa of vacuum:
            60e3 Pa * pi * 0.015^2 m^2 = 42 N).
        suction_break_torque: The cup peels off above this tilting moment, N*m (its holding force
            at its 15 mm radius: about 0.6).
        suction_check_every: Check the cup's load every this many steps.
        hand_stiffness: Linear stiffness of the hand's Cartesian drive, N/m (a Franka Cartesian
            impedance controller accepts up to 3000).
        hand_force_limit: The most force the hand's drive exerts, N (a Franka arm's sustained
            force at the flange is of the order of 70 N).
        hand_rot_stiffness: Rotational stiffness of the hand's drive, N*m/rad (Franka: up to 300).
        hand_torque_limit: The most torque the hand's drive exerts, N*m (the rated torque of a
            Franka's wrist joints, 12 N*m).
        hand_mass: Mass of the hand with its cup, kg (the Franka Hand alone: 0.73).
        gripper_scale: Scale of the Panda hand (ManipLLM test: 1.2).
        contact_tol: Suction attaches when a gripper-target contact has separation below this (m).
        contact_check_every: Check contacts every this many approach steps.
        flip_with_gt_normal: The released privileged sign fix (``up = -up`` if ``up . n_gt > 0``).
        deltas: Joint-displacement thresholds reported (rad or m).
        rel_threshold: ``dq / range`` above this also counts as moved (released: 0.5).
        direction_threshold: Minimum ``-up_w . unit(disp)`` (released eval: 0.3).
        render_final: Render the frame after the pull (the KB's result image).
        aia_step: AIA: length of one executed pull increment (m).
        aia_candidates: AIA: number of perturbed candidate directions per increment (plus the
            current one).
        aia_cone_deg: AIA: angle between a candidate and the current direction (deg).
        aia_probe_steps: AIA: steps of one probe move (state saved and restored around it).
        aia_move_steps: AIA: steps of one executed increment.
        aia_follow: AIA: weight of the measured contact displacement in the next direction
            (0 keeps the chosen candidate, 1 follows the part fully).
    """

    mode: str = "follow"
    follow_every: int = 50
    follow_max_load: float = 0.8
    wait_steps: int = 2000
    approach_steps: int = 2000
    contact_wait_steps: int = 2000
    pull_steps: int = 2000
    post_pull_wait_steps: int = 2000
    start_dist: float = 0.15
    contact_dist: float = 0.10
    pull_dist: float = 0.50
    suction_stiffness: float = 2000.0
    suction_damping: float = 20.0
    suction_rot_stiffness: float = 1.7
    suction_break_force: float = 40.0
    suction_break_torque: float = 0.6
    suction_check_every: int = 10
    hand_stiffness: float = 2000.0
    hand_force_limit: float = 70.0
    hand_rot_stiffness: float = 50.0
    hand_torque_limit: float = 12.0
    hand_mass: float = 1.0
    gripper_scale: float = 1.2
    contact_tol: float = 0.002
    contact_check_every: int = 5
    flip_with_gt_normal: bool = False
    deltas: tuple[float, ...] = (0.01, 0.03, 0.1)
    rel_threshold: float = 0.5
    direction_threshold: float = 0.3
    render_final: bool = True
    aia_step: float = 0.04
    aia_candidates: int = 6
    aia_cone_deg: float = 15.0
    aia_probe_steps: int = 100
    aia_move_steps: int = 200
    aia_follow: float = 0.5

    def __post_init__(self) -> None:
        if self.mode not in ROLLOUT_MODES:
            raise ConfigError("rollout.mode", f"one of {ROLLOUT_MODES}", got=self.mode)
        _int(
            self,
            "rollout",
            "wait_steps",
            "contact_wait_steps",
            "post_pull_wait_steps",
            "aia_candidates",
        )
        _int(
            self,
            "rollout",
            "approach_steps",
            "pull_steps",
            "contact_check_every",
            "suction_check_every",
            "follow_every",
            "aia_probe_steps",
            "aia_move_steps",
            minimum=1,
        )
        _positive(
            self,
            "rollout",
            "start_dist",
            "pull_dist",
            "suction_stiffness",
            "suction_break_force",
            "suction_break_torque",
            "hand_stiffness",
            "hand_force_limit",
            "hand_rot_stiffness",
            "hand_torque_limit",
            "hand_mass",
            "gripper_scale",
            "contact_tol",
            "aia_step",
            "aia_cone_deg",
        )
        _positive(self, "rollout", "contact_dist", "suction_damping", "suction_rot_stiffness",
                  allow_zero=True)
        if not self.pull_dist > self.start_dist >= self.contact_dist:
            raise ConfigError(
                "rollout.pull_dist",
                "pull_dist > start_dist >= contact_dist",
                got=(self.pull_dist, self.start_dist, self.contact_dist),
            )
        if not isinstance(self.flip_with_gt_normal, bool):
            raise ConfigError("rollout.flip_with_gt_normal", "a bool", got=self.flip_with_gt_normal)
        if not isinstance(self.render_final, bool):
            raise ConfigError("rollout.render_final", "a bool", got=self.render_final)
        d = self.deltas
        if not (
            isinstance(d, (tuple, list))
            and d
            and all(isinstance(x, (int, float)) and x > 0 for x in d)
        ):
            raise ConfigError("rollout.deltas", "a non-empty tuple of numbers > 0", got=d)
        if not 0 < self.rel_threshold <= 1:
            raise ConfigError("rollout.rel_threshold", "a number in (0, 1]", got=self.rel_threshold)
        if not -1 <= self.direction_threshold < 1:
            raise ConfigError(
                "rollout.direction_threshold", "a number in [-1, 1)", got=self.direction_threshold
            )
        if not 0 < self.follow_max_load <= 1:
            raise ConfigError("rollout.follow_max_load", "a number in (0, 1]",
                              got=self.follow_max_load)
        if not 0 <= self.aia_follow <= 1:
            raise ConfigError("rollout.aia_follow", "a number in [0, 1]", got=self.aia_follow)
        if self.aia_cone_deg >= 90:
            raise ConfigError("rollout.aia_cone_deg", "degrees in (0, 90)", got=self.aia_cone_deg)

    @property
    def n_steps_straight(self) -> int:
        """Physics steps of a straight-pull rollout (released: 10000)."""
        return (
            self.wait_steps
            + self.approach_steps
            + self.contact_wait_steps
            + self.pull_steps
            + self.post_pull_wait_steps
        )


@dataclass(frozen=True)
class EpisodeSamplingConfig:
    """How test-set / KB episodes are drawn and accepted (PROTOCOL 2.2, 2.4, 2.5, 2.8).

    An episode names its instructed part before any pull: one of the movable parts showing at
    least ``min_target_pixels`` pixels, a seeded draw. The test set accepts it when one of the
    ``oracles`` opens that part (:func:`robmrag.sim.episodes.accept_episode`); the KB keeps the
    released negative-normal pull only.

    Attributes:
        scale_range: Object scale range (released: U(0.7, 1.2)).
        yaw_range: Rotation of the object about the vertical (rad), drawn per episode; the camera
            azimuth is drawn around the world's -x as released, so the object's front is seen
            from up to ``theta_range`` plus this off its axis.
        p_closed: Probability that every joint starts at its lower limit (released: 0.8); otherwise
            each joint is at its lower limit with probability ``p_joint_lower`` or uniform in range.
        p_joint_lower: Per-joint probability of the lower limit under ``random-closed-middle``.
        aff_threshold: Oracle contact pixels have affordance above this (released: 0.6).
        normal_noise_mean: Mean of the Gaussian noise added to ``-normal`` (released: -0.01).
        normal_noise_std: Its standard deviation (released: 0.01).
        accept_delta: Acceptance needs ``dq > accept_delta`` or ``dq/range > accept_rel``
            (released collection: 0.1).
        accept_rel: See ``accept_delta`` (released: 0.5).
        accept_direction: Acceptance needs ``direction_dot > accept_direction`` (released: 0.5).
        max_trials: Pulls of each oracle per episode before it is rejected.
        oracles: The test set's oracle strategies, tried in this order until one opens the part
            (:data:`robmrag.sim.oracle.ORACLES`): ``normal`` (the released pull along minus the
            surface normal at a random high-affordance pixel) and ``joint`` (the ground-truth
            optimal pull: at the part's largest lever, along the motion its joint gives that
            point).
        min_target_pixels: A movable part must show this many pixels to be instructed.
    """

    scale_range: tuple[float, float] = (0.7, 1.2)
    yaw_range: tuple[float, float] = (-0.35, 0.35)
    p_closed: float = 0.8
    p_joint_lower: float = 0.5
    aff_threshold: float = 0.6
    normal_noise_mean: float = -0.01
    normal_noise_std: float = 0.01
    accept_delta: float = 0.1
    accept_rel: float = 0.5
    accept_direction: float = 0.5
    max_trials: int = 1
    oracles: tuple[str, ...] = ("normal", "joint")
    min_target_pixels: int = 30

    def __post_init__(self) -> None:
        _range(self, "episodes", "scale_range", 1e-6)
        _range(self, "episodes", "yaw_range", -math.pi, math.pi)
        from robmrag.sim.oracle import ORACLES

        if not self.oracles or any(o not in ORACLES for o in self.oracles):
            raise ConfigError("episodes.oracles", f"a non-empty list among {list(ORACLES)}",
                              got=self.oracles)
        _int(self, "episodes", "min_target_pixels", minimum=1)
        for name in ("p_closed", "p_joint_lower", "aff_threshold", "accept_rel"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 <= v <= 1):
                raise ConfigError(f"episodes.{name}", "a number in [0, 1]", got=v)
        _positive(self, "episodes", "normal_noise_std", "accept_delta", allow_zero=True)
        if not -1 <= self.accept_direction < 1:
            raise ConfigError(
                "episodes.accept_direction", "a number in [-1, 1)", got=self.accept_direction
            )
        _int(self, "episodes", "max_trials", minimum=1)


def field_names(cls: type) -> tuple[str, ...]:
    """The field names of one of these dataclasses (for unknown-key checks in ``robmrag.config``)."""
    return tuple(f.name for f in fields(cls))
