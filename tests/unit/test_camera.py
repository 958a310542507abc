"""Camera maths: look-at pose, intrinsics, projection / back-projection (no SAPIEN)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robmrag.sim.camera import (
    backproject,
    cam_to_world,
    camera_pose,
    camera_position,
    dir_cam_to_world,
    dir_world_to_cam,
    gl_to_sapien,
    intrinsics,
    look_at,
    project,
    world_to_cam,
)
from robmrag.sim.types import CameraSpec

SPECS = [
    CameraSpec(theta=math.pi, phi=math.pi / 6, dist=5.0),
    CameraSpec(theta=0.8 * math.pi, phi=math.pi / 3, dist=4.5, target=(0.1, -0.2, 0.3)),
    CameraSpec(theta=1.25 * math.pi, phi=0.7, dist=2.0, width=448, height=224, fovy_deg=50.0),
]


def test_intrinsics_focal_length() -> None:
    spec = CameraSpec(theta=math.pi, phi=0.5, dist=5.0)
    K = intrinsics(spec)
    f = 168.0 / math.tan(math.radians(17.5))
    assert K[0, 0] == pytest.approx(f) and K[1, 1] == pytest.approx(f)
    assert K[0, 0] == pytest.approx(532.8, abs=0.1)
    assert (K[0, 2], K[1, 2]) == (168.0, 168.0)


@pytest.mark.parametrize("spec", SPECS)
def test_look_at_pose(spec: CameraSpec) -> None:
    m = camera_pose(spec)
    R = m[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    pos = camera_position(spec)
    np.testing.assert_allclose(m[:3, 3], pos)
    fwd = np.asarray(spec.target) - pos
    np.testing.assert_allclose(R[:, 0], fwd / np.linalg.norm(fwd), atol=1e-12)  # x forward
    assert abs(R[2, 1]) < 1e-12  # y (left) is horizontal
    assert R[2, 2] > 0  # z points up
    # the target projects to the image centre
    row, col = project(world_to_cam(np.asarray(spec.target), m), intrinsics(spec))
    assert row + 0.5 == pytest.approx(spec.height / 2) and col + 0.5 == pytest.approx(
        spec.width / 2
    )


def test_position_formula() -> None:
    spec = CameraSpec(theta=math.pi, phi=0.0, dist=3.0)
    np.testing.assert_allclose(camera_position(spec), [-3.0, 0.0, 0.0], atol=1e-12)
    m = look_at(np.array([-3.0, 0, 0]), np.zeros(3))
    np.testing.assert_allclose(m[:3, :3], [[1, 0, 0], [0, 1, 0], [0, 0, 1]], atol=1e-12)


def test_vertical_view_is_defined() -> None:
    m = look_at(np.array([0.0, 0, 5]), np.zeros(3))
    np.testing.assert_allclose(m[:3, 0], [0, 0, -1], atol=1e-12)
    assert np.linalg.det(m[:3, :3]) == pytest.approx(1.0)


@pytest.mark.parametrize("spec", SPECS)
def test_project_backproject_round_trip(spec: CameraSpec) -> None:
    K = intrinsics(spec)
    rng = np.random.default_rng(0)
    rows = rng.uniform(0, spec.height - 1, 50)
    cols = rng.uniform(0, spec.width - 1, 50)
    depth = rng.uniform(0.5, 10.0, 50)
    pts = backproject(rows, cols, depth, K)
    np.testing.assert_allclose(pts[:, 0], depth)
    r2, c2 = project(pts, K)
    np.testing.assert_allclose(r2, rows, atol=1e-9)
    np.testing.assert_allclose(c2, cols, atol=1e-9)
    m = camera_pose(spec)
    np.testing.assert_allclose(world_to_cam(cam_to_world(pts, m), m), pts, atol=1e-9)
    v = rng.normal(size=(5, 3))
    np.testing.assert_allclose(dir_world_to_cam(dir_cam_to_world(v, m), m), v, atol=1e-12)


def test_frame_convention() -> None:
    """x forward, y left, z up: a point up-left of the axis lands in the top-left quadrant."""
    K = intrinsics(CameraSpec(theta=math.pi, phi=0.0, dist=5.0))
    row, col = project(np.array([5.0, 0.5, 0.5]), K)
    assert row < 167.5 and col < 167.5
    assert np.isnan(project(np.array([-1.0, 0.0, 0.0]), K)[0])
    np.testing.assert_allclose(gl_to_sapien(np.array([1.0, 2.0, 3.0])), [-3.0, -1.0, 2.0])
