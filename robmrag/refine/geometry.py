"""Camera and rotation helpers of the refinement module.

Camera frame and pixels follow :mod:`robmrag.sim.camera` (the project's contract; its formulas
are used here): SAPIEN's camera frame, **x forward, y left, z up**; pixels ``(row, col)``; pixel
``(r, c)`` covers ``[c, c+1) x [r, r+1)`` with ``K``'s ``cx = W/2``, ``cy = H/2``, so for a
camera-frame point ``(x, y, z)``::

    col = cx - fx * y / x - 0.5,    row = cy - fy * z / x - 0.5

and back-projection is its inverse (``x`` = depth along the viewing axis). This is the same
pixel convention as gsplat's (pixel centres at ``+0.5``), so ``K`` goes to gsplat unchanged.
OpenCV's camera frame (x right, y down, z forward), which gsplat uses, is ``(-y, -z, x)`` of the
SAPIEN frame.

Quaternions are ``(w, x, y, z)``, gsplat's order.
"""

from __future__ import annotations

import numpy as np

from robmrag.sim import camera as sim_camera

#: Rows map a SAPIEN camera-frame vector to the OpenCV camera frame: ``v_cv = SAPIEN_TO_OPENCV @ v``.
SAPIEN_TO_OPENCV: np.ndarray = np.array(
    [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]], dtype=np.float64
)


def project(points_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points to pixels (:func:`robmrag.sim.camera.project`).

    Args:
        points_cam: (..., 3) points in the SAPIEN camera frame.
        K: (3, 3) intrinsics ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``.

    Returns:
        ``(rc, depth)``: (..., 2) float ``(row, col)`` (integers = pixel centres) and (...,) depth
        along x. Points with ``x <= 0`` get ``nan`` pixels.
    """
    p = np.asarray(points_cam, dtype=np.float64)
    row, col = sim_camera.project(p, np.asarray(K, dtype=np.float64))
    return np.stack([row, col], axis=-1), p[..., 0]


def backproject(rc: np.ndarray, depth: np.ndarray | float, K: np.ndarray) -> np.ndarray:
    """Lift pixels with their depth (along x) to camera-frame points.

    Args:
        rc: (..., 2) ``(row, col)`` pixel coordinates.
        depth: (...) depth along the camera x axis.
        K: (3, 3) intrinsics.

    Returns:
        (..., 3) points in the SAPIEN camera frame (:func:`robmrag.sim.camera.backproject`).
    """
    rc = np.asarray(rc, dtype=np.float64)
    return sim_camera.backproject(rc[..., 0], rc[..., 1], depth, np.asarray(K, dtype=np.float64))


def depth_to_points(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Back-project a whole (H, W) depth map to an (H, W, 3) camera-frame point map."""
    h, w = depth.shape
    rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    return backproject(np.stack([rows, cols], -1), depth, K)


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    T = np.asarray(T, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def viewmat_opencv(cam2world: np.ndarray) -> np.ndarray:
    """World-to-camera 4x4 matrix in OpenCV's camera convention (what gsplat expects).

    Args:
        cam2world: (4, 4) pose of the SAPIEN camera frame (x fwd, y left, z up) in the world.

    Returns:
        (4, 4) ``world -> OpenCV camera`` (x right, y down, z forward).
    """
    w2c = invert_pose(cam2world)
    out = np.eye(4)
    out[:3, :3] = SAPIEN_TO_OPENCV @ w2c[:3, :3]
    out[:3, 3] = SAPIEN_TO_OPENCV @ w2c[:3, 3]
    return out


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` radians about ``axis`` (right-hand rule, Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    kx = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz quaternions to (..., 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )  # fmt: skip
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices to (..., 4) wxyz unit quaternions with ``w >= 0`` (vectorised)."""
    R = np.asarray(R, dtype=np.float64)
    shp = R.shape[:-2]
    m = R.reshape(-1, 3, 3)
    m00, m01, m02 = m[:, 0, 0], m[:, 0, 1], m[:, 0, 2]
    m10, m11, m12 = m[:, 1, 0], m[:, 1, 1], m[:, 1, 2]
    m20, m21, m22 = m[:, 2, 0], m[:, 2, 1], m[:, 2, 2]
    # Four algebraically equal forms, each scaled by 4*q_i; use the best-conditioned one.
    forms = np.stack(
        [
            np.stack([1 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01], -1),
            np.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], -1),
            np.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], -1),
            np.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], -1),
        ],
        axis=1,
    )  # (n, 4 forms, 4)
    diag = np.stack([forms[:, i, i] for i in range(4)], -1)
    best = np.argmax(diag, axis=1)
    q = forms[np.arange(m.shape[0]), best]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(shp + (4,))


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of wxyz quaternions (broadcasting); rotation ``a`` after ``b``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz quaternions rotating unit vectors ``a`` onto unit vectors ``b`` (vectorised)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = np.broadcast_arrays(a, b)
    c = np.cross(a, b)
    d = np.sum(a * b, axis=-1)
    q = np.concatenate([(1.0 + d)[..., None], c], axis=-1)
    # Antiparallel: rotate pi about any axis perpendicular to a.
    anti = d < -1.0 + 1e-9
    if np.any(anti):
        aa = a[anti]
        perp = np.cross(aa, np.array([1.0, 0.0, 0.0]))
        small = np.linalg.norm(perp, axis=-1) < 1e-6
        perp[small] = np.cross(aa[small], np.array([0.0, 1.0, 0.0]))
        q[anti] = np.concatenate([np.zeros((aa.shape[0], 1)), perp], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)
