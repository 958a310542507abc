"""What a method may compute from the depth image alone: points, normals, protrusion.

No ground truth: normals come from the back-projected depth (finite differences of neighbouring
points), not from the renderer's normal picture.
"""

from __future__ import annotations

import numpy as np

from robmrag.sim.camera import backproject
from robmrag.sim.types import Observation


def depth_points(obs: Observation) -> np.ndarray:
    """``(H, W, 3)`` camera-frame points back-projected from the depth image (0 off the object)."""
    h, w = obs.depth.shape
    rows, cols = np.mgrid[0:h, 0:w]
    pts = backproject(rows.ravel(), cols.ravel(), obs.depth.ravel(), obs.intrinsics)
    return np.asarray(pts, dtype=np.float64).reshape(h, w, 3) * (obs.depth > 0)[..., None]


def depth_normals(obs: Observation, step: int = 2) -> np.ndarray:
    """``(H, W, 3)`` unit camera-frame normals from the depth image (facing the camera, zero
    where a neighbour ``step`` pixels away is off the object)."""
    p = depth_points(obs)
    valid = obs.depth > 0
    dx = np.zeros_like(p)
    dy = np.zeros_like(p)
    dx[:, step:-step] = p[:, 2 * step:] - p[:, :-2 * step]
    dy[step:-step] = p[2 * step:] - p[:-2 * step]
    n = np.cross(dx, dy)
    ok = valid.copy()
    ok[:, step:-step] &= valid[:, 2 * step:] & valid[:, :-2 * step]
    ok[step:-step] &= valid[2 * step:] & valid[:-2 * step]
    ok[:, :step] = ok[:, -step:] = ok[:step] = ok[-step:] = False
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where((norm > 1e-12) & ok[..., None], n / np.maximum(norm, 1e-12), 0.0)
    # the camera looks along +x: a visible surface's normal has a negative x component
    flip = n[..., 0] > 0
    n[flip] *= -1
    return n


def protrusion(obs: Observation, window: int = 15) -> np.ndarray:
    """How far each object pixel stands out toward the camera from its neighbourhood: the median
    depth of the ``window`` x ``window`` box around it minus its own depth (m; 0 off the
    object). Handles, knobs and tabs stand out. Off the object the depth is taken from the
    nearest object pixel, so that the object's outline does not stand out."""
    from scipy.ndimage import distance_transform_edt, median_filter

    mask = obs.depth > 0
    if not mask.any():
        return np.zeros(obs.depth.shape)
    idx = distance_transform_edt(~mask, return_distances=False, return_indices=True)
    filled = obs.depth[idx[0], idx[1]].astype(np.float64)
    out = median_filter(filled, size=window, mode="nearest") - filled
    return np.where(obs.object_mask & mask, out, 0.0)
