"""Physical properties of movable parts: mass, joint friction and drag (``data/physics.yaml``).

A procedural instance draws each part's values once, uniformly from its (category, semantic)
range, and writes them into its folder: the Coulomb friction as the joint's
``<dynamics friction>`` in ``mobility.urdf`` (joint units: N for a slider, N*m for a hinge, at
scale 1), the mass and the drag in ``meta.json`` (``parts[i].mass_kg``, ``parts[i].drag_ns_per_m``).
A folder without them (real PartNet-Mobility) gets the middle of the range, the hinge's lever
taken as a quarter of the object's bounding-box diagonal.

The table gives what a person feels at the handle, so that the values mean the same at any object
size: a hinge's friction torque is ``friction_n * lever``, the lever being the distance from the
hinge axis to the part's far edge. In an episode at scale ``s`` (:meth:`PartPhysics.at_scale`) the
mass scales with ``s**3`` and a hinge's friction torque with ``s`` (its lever does); a slider's
friction force does not change.

No SAPIEN import: :class:`robmrag.sim.world.SimWorld` applies the values when it loads an object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from robmrag.assets.urdf import Joint, Robot, transform
from robmrag.errors import AssetError

PHYSICS_FILE = "robmrag/data/physics.yaml"
_KEYS = ("mass_kg", "friction_n", "damping_ns_per_m")


@dataclass(frozen=True)
class PhysicsRange:
    """The ranges a part's values are drawn from (``data/physics.yaml``).

    Attributes:
        mass_kg: Mass of the moving part at scale 1, kg.
        friction_n: Coulomb resistance felt at the handle, N.
        damping_ns_per_m: Viscous drag on the moving part, N per m/s of its centre of mass.
    """

    mass_kg: tuple[float, float]
    friction_n: tuple[float, float]
    damping_ns_per_m: tuple[float, float]


@lru_cache(maxsize=1)
def _table() -> tuple[dict[str, tuple[float, float]], dict[str, dict[str, tuple[float, float]]]]:
    try:
        text = resources.files("robmrag").joinpath("data/physics.yaml").read_text()
    except (NotADirectoryError, FileNotFoundError, TypeError):
        text = (Path(__file__).resolve().parents[1] / "data" / "physics.yaml").read_text()
    raw = yaml.safe_load(text)

    def pairs(d: dict, where: str) -> dict[str, tuple[float, float]]:
        out = {}
        for k, v in d.items():
            if k not in _KEYS:
                raise AssetError(f"{PHYSICS_FILE}: {where}.{k}: expected one of {list(_KEYS)}")
            if not (isinstance(v, list) and len(v) == 2 and 0 <= v[0] <= v[1]):
                raise AssetError(f"{PHYSICS_FILE}: {where}.{k}: expected [low, high] with "
                                 f"0 <= low <= high (got {v})")
            out[k] = (float(v[0]), float(v[1]))
        return out

    default = pairs(raw["default"], "default")
    missing = [k for k in _KEYS if k not in default]
    if missing:
        raise AssetError(f"{PHYSICS_FILE}: default: missing {missing}")
    parts = {k: pairs(v, f"parts.{k}") for k, v in (raw.get("parts") or {}).items()}
    return default, parts


def physics_range(category: str, semantic: str) -> PhysicsRange:
    """The ranges of ``<category>/<semantic>``, the file's ``default`` filling what it lacks."""
    default, parts = _table()
    row = {**default, **parts.get(f"{category}/{semantic}", {})}
    return PhysicsRange(**row)


@dataclass(frozen=True)
class PartPhysics:
    """One part's values at scale 1.

    Attributes:
        mass: Mass, kg.
        friction: Coulomb friction in joint units (N for a slider, N*m for a hinge).
        drag: Viscous drag on the part's centre of mass, N per m/s.
    """

    mass: float
    friction: float
    drag: float

    def at_scale(self, joint_type: str, scale: float) -> PartPhysics:
        """The values of the object loaded at ``scale``: mass * s^3, a hinge's friction * s."""
        s = float(scale)
        k = s if joint_type != "prismatic" else 1.0
        return PartPhysics(self.mass * s**3, self.friction * k, self.drag)


def _u(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return round(float(rng.uniform(*lo_hi)), 4)


def draw_physics(category: str, semantic: str, joint_type: str, lever: float,
                 rng: np.random.Generator) -> PartPhysics:
    """Draw one part's values; ``lever`` (m, hinges only) turns the handle force into a torque."""
    r = physics_range(category, semantic)
    mass, f, drag = _u(rng, r.mass_kg), _u(rng, r.friction_n), _u(rng, r.damping_ns_per_m)
    if joint_type != "prismatic":
        f = f * max(float(lever), 1e-3)
    return PartPhysics(mass, round(f, 5), drag)


def default_physics(category: str, semantic: str, joint_type: str, lever: float) -> PartPhysics:
    """The middle of the ranges (for folders that do not state their parts' physics)."""
    r = physics_range(category, semantic)

    def mid(p: tuple[float, float]) -> float:
        return (p[0] + p[1]) / 2

    f = mid(r.friction_n) * (max(float(lever), 1e-3) if joint_type != "prismatic" else 1.0)
    return PartPhysics(mid(r.mass_kg), f, mid(r.damping_ns_per_m))


def lever_arm(robot: Robot, joint: Joint) -> float:
    """The largest distance from a hinge's axis to a corner of its child link's shapes' boxes
    (URDF units; the handle of a door, the front edge of a lid). 0 when the link has no
    primitive shapes (meshes are not measured here)."""
    link = robot.link(joint.child)
    axis = np.asarray(joint.axis, dtype=float)
    axis = axis / (np.linalg.norm(axis) or 1.0)
    best = 0.0
    for s in link.shapes:
        if s.kind == "mesh" or not s.collision:
            continue
        T = transform(s.xyz, s.rpy)
        h = s.half_extents_world(T[:3, :3])
        for corner in np.array(np.meshgrid(*[(-1, 1)] * 3)).reshape(3, -1).T:
            p = T[:3, 3] + corner * h
            best = max(best, float(np.linalg.norm(p - (p @ axis) * axis)))
    return best if math.isfinite(best) else 0.0
