"""Analytic RGB-D views of axis-aligned boxes (ray casting), for tests and benchmarks.

Produces the same fields as :class:`robmrag.sim.types.Observation` needs for refinement (rgb,
depth along the camera x axis, camera-frame points and normals, object mask, intrinsics, pose)
without SAPIEN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robmrag.refine.geometry import backproject


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the world.

    Attributes:
        centre: World centre.
        half: Half extents.
        color: RGB in [0, 1].
    """

    centre: tuple[float, float, float]
    half: tuple[float, float, float]
    color: tuple[float, float, float] = (0.6, 0.6, 0.6)


@dataclass(frozen=True)
class Marker:
    """A disc painted on whatever surface lies within ``radius`` of ``centre`` (world)."""

    centre: tuple[float, float, float]
    radius: float
    color: tuple[float, float, float] = (1.0, 0.0, 0.0)


@dataclass
class SyntheticView:
    """An RGB-D view with the attributes the refinement reads from an Observation.

    Attributes:
        rgb: (H, W, 3) uint8, white background.
        depth: (H, W) float32 depth along camera x, 0 on background.
        points_cam: (H, W, 3) float32 camera-frame points.
        normals_cam: (H, W, 3) float32 camera-frame outward normals.
        object_mask: (H, W) bool.
        intrinsics: (3, 3).
        cam2world: (4, 4).
    """

    rgb: np.ndarray
    depth: np.ndarray
    points_cam: np.ndarray
    normals_cam: np.ndarray
    object_mask: np.ndarray
    intrinsics: np.ndarray
    cam2world: np.ndarray


def sphere_camera(
    theta: float, phi: float, dist: float, target: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """cam2world of a camera on a sphere looking at ``target`` (the project's CameraSpec formula).

    ``position = target + dist * (cos(phi) cos(theta), cos(phi) sin(theta), sin(phi))``, world up +z;
    columns of the rotation are (forward, left, up).
    """
    t = np.asarray(target, dtype=np.float64)
    eye = t + dist * np.array(
        [math.cos(phi) * math.cos(theta), math.cos(phi) * math.sin(theta), math.sin(phi)]
    )
    fwd = t - eye
    fwd /= np.linalg.norm(fwd)
    left = np.cross(np.array([0.0, 0.0, 1.0]), fwd)
    left /= np.linalg.norm(left)
    up = np.cross(fwd, left)
    T = np.eye(4)
    T[:3, :3] = np.stack([fwd, left, up], axis=1)
    T[:3, 3] = eye
    return T


def raycast(
    boxes: list[Box],
    K: np.ndarray,
    cam2world: np.ndarray,
    width: int,
    height: int,
    markers: list[Marker] | None = None,
) -> SyntheticView:
    """Ray-cast boxes into an RGB-D view (flat shading, white background).

    Args:
        boxes: The boxes.
        K: (3, 3) intrinsics.
        cam2world: (4, 4) SAPIEN-frame camera pose.
        width: Image width.
        height: Image height.
        markers: Discs painted on the surfaces.

    Returns:
        The view.
    """
    rows, cols = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    d_cam = backproject(np.stack([rows, cols], -1), np.ones((height, width)), K)  # x = 1
    R = cam2world[:3, :3]
    o = cam2world[:3, 3]
    d_w = d_cam @ R.T
    best_t: np.ndarray = np.full((height, width), np.inf)
    normal_w: np.ndarray = np.zeros((height, width, 3))
    color: np.ndarray = np.ones((height, width, 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d_w
    for box in boxes:
        c = np.asarray(box.centre)
        h = np.asarray(box.half)
        t1 = (c - h - o) * inv
        t2 = (c + h - o) * inv
        tmin = np.minimum(t1, t2)
        tmax = np.maximum(t1, t2)
        tn = np.max(tmin, axis=-1)
        tf = np.min(tmax, axis=-1)
        axis = np.argmax(tmin, axis=-1)
        hit = (tn <= tf) & (tn > 1e-6) & (tn < best_t)
        best_t = np.where(hit, tn, best_t)
        sgn = -np.sign(np.take_along_axis(d_w, axis[..., None], -1)[..., 0])
        nrm = np.zeros((height, width, 3))
        np.put_along_axis(nrm, axis[..., None], sgn[..., None], -1)
        normal_w = np.where(hit[..., None], nrm, normal_w)
        color = np.where(hit[..., None], np.asarray(box.color), color)
    mask = np.isfinite(best_t)
    depth = np.where(mask, best_t, 0.0)
    pts_w = o + d_w * np.where(mask, best_t, 0.0)[..., None]
    for m in markers or []:
        inside = mask & (np.linalg.norm(pts_w - np.asarray(m.centre), axis=-1) <= m.radius)
        color[inside] = np.asarray(m.color)
    pts_cam = d_cam * depth[..., None]
    n_cam = normal_w @ R
    rgb = np.clip(np.rint(color * 255.0), 0, 255).astype(np.uint8)
    return SyntheticView(
        rgb=rgb,
        depth=depth.astype(np.float32),
        points_cam=pts_cam.astype(np.float32),
        normals_cam=n_cam.astype(np.float32),
        object_mask=mask,
        intrinsics=np.asarray(K, dtype=np.float64),
        cam2world=np.asarray(cam2world, dtype=np.float64),
    )


def cabinet(
    marker_at: tuple[float, float, float] | None = (-0.44, 0.25, 0.28),
) -> tuple[list[Box], list[Marker]]:
    """A small "cabinet": a body, a drawer front and a handle, plus an optional red marker.

    The front faces -x (the released cameras look from the -x half-space).
    """
    boxes = [
        Box((0.0, 0.0, 0.0), (0.4, 0.5, 0.45), (0.55, 0.45, 0.35)),
        Box((-0.42, 0.0, 0.2), (0.02, 0.4, 0.15), (0.75, 0.65, 0.5)),
        Box((-0.47, 0.0, 0.2), (0.03, 0.15, 0.025), (0.2, 0.2, 0.25)),
    ]
    markers = [] if marker_at is None else [Marker(marker_at, 0.05, (1.0, 0.0, 0.0))]
    return boxes, markers
