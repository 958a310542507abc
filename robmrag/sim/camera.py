"""The camera: pose, intrinsics, projection and the rendered observation.

Frame convention (the one used by every "camera-frame" quantity in this project, as released):
SAPIEN's camera frame, **x forward (the viewing direction), y left, z up**; ``cam2world`` is the
4x4 pose of that frame, with rotation columns ``[forward, left, up]``. It is *not* OpenCV's
(x right, y down, z forward) nor OpenGL's (x right, y up, z backward); SAPIEN's ``Position`` and
``Normal`` pictures are in the OpenGL camera frame and are converted here by
``(x, y, z)_sapien = (-z, -x, y)_gl``.

Pixels are ``(row, col)``, row 0 at the top. Pixel ``(r, c)`` covers the image square
``[c, c+1) x [r, r+1)``, so its centre is at image coordinates ``(u, v) = (c + 0.5, r + 0.5)``.
With the pinhole matrix ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (``cx = W/2``, ``cy = H/2``,
``fy = (H/2) / tan(fovy/2)``, ``fx = fy``):

- projection of a camera-frame point ``(x, y, z)``, ``x > 0``:
  ``col = cx - fx * y / x - 0.5``, ``row = cy - fy * z / x - 0.5``;
- back-projection of pixel ``(row, col)`` at depth ``d`` (distance along camera x):
  ``(x, y, z) = (d, -(col + 0.5 - cx) d / fx, -(row + 0.5 - cy) d / fy)``.

The released code back-projects pixel corners (no ``+ 0.5``); the half-pixel difference is ours,
so that back-projection matches the rendered point of a pixel exactly.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from robmrag.sim.types import CameraSpec, Observation

if TYPE_CHECKING:  # pragma: no cover
    import sapien

WORLD_UP = np.array([0.0, 0.0, 1.0])


def camera_position(spec: CameraSpec) -> np.ndarray:
    """World position of the camera: ``target + dist * (cos phi cos theta, cos phi sin theta, sin phi)``."""
    t, p = spec.theta, spec.phi
    d = np.array([math.cos(p) * math.cos(t), math.cos(p) * math.sin(t), math.sin(p)])
    return np.asarray(spec.target, dtype=np.float64) + spec.dist * d


def look_at(position: np.ndarray, target: np.ndarray, up: np.ndarray = WORLD_UP) -> np.ndarray:
    """The 4x4 camera-to-world pose of a camera at ``position`` looking at ``target``.

    Args:
        position: Camera position (3,).
        target: Look-at point (3,).
        up: World up (+z); when the view is vertical, world +y (or -x) is used instead.

    Returns:
        (4, 4) float64 matrix with rotation columns ``[forward, left, up]``.
    """
    position = np.asarray(position, dtype=np.float64)
    fwd = np.asarray(target, dtype=np.float64) - position
    n = np.linalg.norm(fwd)
    if n < 1e-12:
        raise ValueError("camera position equals its target")
    fwd /= n
    left = np.cross(up, fwd)
    if np.linalg.norm(left) < 1e-9:
        left = np.cross(np.array([0.0, 1.0, 0.0]), fwd)
        if np.linalg.norm(left) < 1e-9:
            left = np.cross(np.array([-1.0, 0.0, 0.0]), fwd)
    left /= np.linalg.norm(left)
    cam_up = np.cross(fwd, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = fwd, left, cam_up, position
    return m


def camera_pose(spec: CameraSpec) -> np.ndarray:
    """The 4x4 camera-to-world pose of ``spec`` (look-at its target, world up +z)."""
    return look_at(camera_position(spec), np.asarray(spec.target, dtype=np.float64))


def intrinsics(spec: CameraSpec) -> np.ndarray:
    """The 3x3 pinhole matrix: ``fx = fy = (H/2) / tan(fovy/2)``, ``cx = W/2``, ``cy = H/2``."""
    f = (spec.height / 2.0) / math.tan(math.radians(spec.fovy_deg) / 2.0)
    return np.array([[f, 0.0, spec.width / 2.0], [0.0, f, spec.height / 2.0], [0.0, 0.0, 1.0]])


def project(points_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points (..., 3) to continuous pixel ``(row, col)`` (integers = centres).

    Points at or behind the camera (x <= 0) give ``nan``.
    """
    p = np.asarray(points_cam, dtype=np.float64)
    x = np.where(p[..., 0] > 0, p[..., 0], np.nan)
    col = K[0, 2] - K[0, 0] * p[..., 1] / x - 0.5
    row = K[1, 2] - K[1, 1] * p[..., 2] / x - 0.5
    return row, col


def backproject(row: Any, col: Any, depth: Any, K: np.ndarray) -> np.ndarray:
    """Camera-frame points (..., 3) of pixels ``(row, col)`` at ``depth`` (along camera x)."""
    row, col, d = (np.asarray(a, dtype=np.float64) for a in (row, col, depth))
    y = -(col + 0.5 - K[0, 2]) * d / K[0, 0]
    z = -(row + 0.5 - K[1, 2]) * d / K[1, 1]
    return np.stack(np.broadcast_arrays(d, y, z), axis=-1)


def cam_to_world(points_cam: np.ndarray, cam2world: np.ndarray) -> np.ndarray:
    """Camera-frame points (..., 3) to world points."""
    return np.asarray(points_cam) @ cam2world[:3, :3].T + cam2world[:3, 3]


def world_to_cam(points_world: np.ndarray, cam2world: np.ndarray) -> np.ndarray:
    """World points (..., 3) to camera-frame points."""
    return (np.asarray(points_world) - cam2world[:3, 3]) @ cam2world[:3, :3]


def dir_cam_to_world(v_cam: np.ndarray, cam2world: np.ndarray) -> np.ndarray:
    """Camera-frame directions (..., 3) to world directions (rotation only)."""
    return np.asarray(v_cam) @ cam2world[:3, :3].T


def dir_world_to_cam(v_world: np.ndarray, cam2world: np.ndarray) -> np.ndarray:
    """World directions (..., 3) to camera-frame directions."""
    return np.asarray(v_world) @ cam2world[:3, :3]


def gl_to_sapien(v_gl: np.ndarray) -> np.ndarray:
    """OpenGL camera-frame vectors (..., 3) to the SAPIEN camera frame: ``(-z, -x, y)``."""
    v = np.asarray(v_gl)
    return np.stack([-v[..., 2], -v[..., 0], v[..., 1]], axis=-1)


def render_observation(
    camera: sapien.render.RenderCameraComponent,
    spec: CameraSpec,
    entity_to_link: dict[int, int],
    link_names: list[str],
    movable_links: set[int],
) -> Observation:
    """Take a picture and turn it into an :class:`Observation`.

    The caller has stepped the scene and placed ``camera``; this calls ``update_render`` itself.

    Args:
        camera: The scene's camera component.
        spec: Its spec (size and fov).
        entity_to_link: ``link.entity.per_scene_id`` -> index into ``link_names``.
        link_names: The articulation's link names.
        movable_links: Indices of the movable links.

    Returns:
        The observation; RGB alpha-composited on white.
    """
    camera.entity.scene.update_render()
    camera.take_picture()
    color = camera.get_picture("Color")  # (H, W, 4) float in [0, 1]
    pos = camera.get_picture("Position")  # (H, W, 4) OpenGL camera space, w < 1 on geometry
    seg = camera.get_picture("Segmentation")  # (H, W, 4) uint32, [..., 1] entity id
    nrm = camera.get_picture("Normal")  # (H, W, 4) OpenGL camera space
    valid = pos[..., 3] < 1.0
    alpha = np.clip(color[..., 3:4], 0.0, 1.0)
    rgb = color[..., :3] * alpha + (1.0 - alpha)
    rgb = np.where(valid[..., None], rgb, 1.0)
    rgb8 = np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)

    pts_cam = gl_to_sapien(pos[..., :3]).astype(np.float32)
    pts_cam[~valid] = 0.0
    depth = np.where(valid, pts_cam[..., 0], 0.0).astype(np.float32)
    cam2world = camera.entity.get_pose().to_transformation_matrix().astype(np.float64)
    pts_world = cam_to_world(pts_cam.astype(np.float64), cam2world).astype(np.float32)
    pts_world[~valid] = 0.0

    n = gl_to_sapien(nrm[..., :3]).astype(np.float32)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(norm > 1e-6, n / np.maximum(norm, 1e-6), 0.0).astype(np.float32)
    n[~valid] = 0.0

    ids = seg[..., 1].astype(np.int64)
    lut = np.full(int(max([*entity_to_link.keys(), int(ids.max())])) + 1, -1, dtype=np.int32)
    for eid, li in entity_to_link.items():
        lut[eid] = li
    link_seg = lut[ids]
    object_mask = link_seg >= 0
    movable = np.zeros(len(link_names) + 1, dtype=bool)
    for li in movable_links:
        movable[li] = True
    movable_mask = movable[link_seg] & object_mask  # index -1 hits the extra False
    return Observation(
        rgb=rgb8,
        depth=depth,
        points_cam=pts_cam,
        points_world=pts_world,
        normals_cam=n,
        link_seg=link_seg,
        link_names=list(link_names),
        movable_mask=movable_mask,
        object_mask=object_mask,
        intrinsics=intrinsics(spec),
        cam2world=cam2world,
    )
