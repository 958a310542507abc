"""The released ground-truth affordance map and contact sampling (PROTOCOL 2.4).

- Prismatic part: every visible pixel of the part is 1.
- Revolute part: the displacement norm of the pixel's 3D point under a small rotation about the
  joint axis (proportional to its distance from the axis), min-max normalised within the part.
- Parts are summed (their masks are disjoint, so the map stays in [0, 1]).

No SAPIEN import: the joint geometry comes in as :class:`PartGeometry`.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from robmrag.sim.types import Observation

FLOW_ANGLE = 0.1  # rad; any small angle gives the same normalised map


@dataclass(frozen=True)
class PartGeometry:
    """A movable link's joint in the world at the current state.

    Attributes:
        link_index: Index into the articulation's links (what ``Observation.link_seg`` holds).
        link_name: Link name.
        joint_name: Joint name.
        joint_type: ``prismatic`` or ``revolute``.
        dof_index: Index of the joint in ``qpos``.
        axis_origin: A point on the joint axis (world).
        axis_dir: Unit joint axis (world): the joint frame's x axis.
        lower: Lower limit as loaded (scaled for prismatic joints, clipped to +-10).
        upper: Upper limit as loaded.
    """

    link_index: int
    link_name: str
    joint_name: str
    joint_type: str
    dof_index: int
    axis_origin: np.ndarray
    axis_dir: np.ndarray
    lower: float
    upper: float

    @property
    def range(self) -> float:
        """``upper - lower``."""
        return self.upper - self.lower


def rotate_about_axis(
    points: np.ndarray, origin: np.ndarray, axis: np.ndarray, angle: float
) -> np.ndarray:
    """Rotate points (N, 3) by ``angle`` about the line through ``origin`` along ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    v = np.asarray(points, dtype=np.float64) - origin
    c, s = np.cos(angle), np.sin(angle)
    rot = v * c + np.cross(k, v) * s + np.outer(v @ k, k) * (1.0 - c)
    return rot + origin


def affordance_map(obs: Observation, parts: Iterable[PartGeometry]) -> np.ndarray:
    """The ground-truth affordance map of an observation.

    Args:
        obs: The observation (its ``link_seg`` and ``points_world`` are used).
        parts: The movable parts' joints, at the state the observation shows.

    Returns:
        (H, W) float32 in [0, 1], 0 off the movable parts.
    """
    aff = np.zeros(obs.link_seg.shape, dtype=np.float32)
    for part in parts:
        mask = obs.link_seg == part.link_index
        if not mask.any():
            continue
        if part.joint_type == "prismatic":
            aff[mask] += 1.0
            continue
        pts = obs.points_world[mask].astype(np.float64)
        flow = np.linalg.norm(
            rotate_about_axis(pts, part.axis_origin, part.axis_dir, FLOW_ANGLE) - pts, axis=1
        )
        lo, hi = flow.min(), flow.max()
        aff[mask] += ((flow - lo) / (hi - lo) if hi - lo > 1e-12 else np.ones_like(flow)).astype(
            np.float32
        )
    return np.clip(aff, 0.0, 1.0)


def sample_contact(
    aff: np.ndarray, rng: np.random.Generator, threshold: float = 0.6
) -> tuple[int, int] | None:
    """A pixel ``(row, col)`` drawn uniformly among those with affordance above ``threshold``.

    Returns:
        The pixel, or ``None`` if no pixel qualifies.
    """
    rows, cols = np.nonzero(aff > threshold)
    if rows.size == 0:
        return None
    i = int(rng.integers(rows.size))
    return int(rows[i]), int(cols[i])
