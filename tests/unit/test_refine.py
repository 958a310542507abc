"""Unit tests of robmrag.refine: geometry, CPU rendering, rotation and pose transfer."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
import torch

from robmrag.refine import (
    DEFAULT_OFFSETS,
    Gaussians,
    Reconstructor,
    RGBDLifter,
    candidate_rotations,
    draw_pose,
    refine_reference,
    render,
    transform_pose,
)
from robmrag.refine.geometry import (
    backproject,
    invert_pose,
    matrix_to_quat,
    project,
    quat_to_matrix,
    viewmat_opencv,
)
from robmrag.refine.render import intrinsics, look_at, rasterize, synthetic_scene
from robmrag.refine.synthetic import cabinet, raycast, sphere_camera

THETA, PHI, DIST = math.pi * 1.1, 0.6, 4.0


def _red_centroid(rgb: np.ndarray) -> np.ndarray:
    """Redness-weighted centroid (row, col) of the red marker (robust to blurred edges)."""
    x = np.asarray(rgb, dtype=np.float64)
    wgt = np.clip(x[..., 0] - 0.5 * (x[..., 1] + x[..., 2]) - 100.0, 0.0, None)
    assert (wgt > 0).sum() >= 3, "marker not found"
    rr, cc = np.nonzero(wgt)
    ww = wgt[rr, cc]
    return np.array([np.sum(rr * ww), np.sum(cc * ww)]) / ww.sum()


@pytest.fixture(scope="module")
def scene() -> dict:
    w = 128
    K = intrinsics(w, w)
    c2w = sphere_camera(THETA, PHI, DIST)
    boxes, markers = cabinet()
    view = raycast(boxes, K, c2w, w, w, markers)
    return {"w": w, "K": K, "c2w": c2w, "boxes": boxes, "markers": markers, "view": view}


def test_camera_convention_matches_sim_camera() -> None:
    from robmrag.sim import camera as sim_camera
    from robmrag.sim.types import CameraSpec

    spec = CameraSpec(theta=THETA, phi=PHI, dist=DIST, width=100, height=80)
    K = intrinsics(100, 80, spec.fovy_deg)
    assert np.allclose(K, sim_camera.intrinsics(spec))
    assert np.allclose(sphere_camera(THETA, PHI, DIST), sim_camera.camera_pose(spec))
    p = np.array([2.0, 0.3, -0.2])  # x fwd, y left, z up
    rc, d = project(p, K)
    assert rc[1] == pytest.approx(K[0, 2] - K[0, 0] * 0.3 / 2.0 - 0.5)
    assert rc[0] == pytest.approx(K[1, 2] + K[1, 1] * 0.2 / 2.0 - 0.5)
    assert np.allclose(backproject(rc, d, K), p)
    # OpenCV view matrix: (x right, y down, z fwd) = (-y, -z, x) of the SAPIEN frame.
    c2w = look_at(np.array([-3.0, 1.0, 2.0]), np.zeros(3))
    pw = c2w[:3, :3] @ p + c2w[:3, 3]
    pcv = viewmat_opencv(c2w) @ np.append(pw, 1.0)
    assert np.allclose(pcv[:3], [-p[1], -p[2], p[0]])


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.sign(q[:, :1])
    assert np.allclose(matrix_to_quat(quat_to_matrix(q)), q, atol=1e-9)
    # Gaussians.rotated turns each local frame by R (quats' = quat(R) * q) and the means about c.
    R = candidate_rotations([(0.4, 0.0)])[0]
    c = np.array([0.1, -0.2, 0.3])
    g = Gaussians(rng.normal(size=(50, 3)), q, np.ones((50, 3)), np.zeros((50, 3)), np.ones(50))
    gr = g.rotated(R, c)
    assert np.allclose(quat_to_matrix(gr.quats), R @ quat_to_matrix(q), atol=1e-6)
    assert np.allclose(gr.means, (g.means - c) @ R.T + c, atol=1e-5)


def test_reprojection_round_trip_identity(scene: dict) -> None:
    K, c2w, view = scene["K"], scene["c2w"], scene["view"]
    rows, cols = np.nonzero(view.object_mask)
    for i in np.linspace(0, rows.size - 1, 25).astype(int):
        px = (float(rows[i]) + 0.3, float(cols[i]) - 0.2)
        out, up, fwd = transform_pose(
            px, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 4.2, K, c2w, np.eye(3), np.zeros(3)
        )
        assert np.hypot(out[0] - px[0], out[1] - px[1]) < 0.5
        assert np.allclose(up, (1, 0, 0)) and np.allclose(fwd, (0, 1, 0))
    # A rotation followed by its inverse is the identity too (depth taken from the map).
    R = candidate_rotations([(0.3, 0.2)], c2w, np.zeros(3))[0]
    i = len(rows) // 2
    px = (float(rows[i]), float(cols[i]))
    p1, u1, f1 = transform_pose(px, (1, 0, 0), (0, 0, 1), view.depth, K, c2w, R, np.zeros(3))
    w2c = invert_pose(c2w)
    p_w = c2w[:3, :3] @ backproject(px, view.depth[rows[i], cols[i]], K) + c2w[:3, 3]
    d1 = (w2c[:3, :3] @ (R @ p_w) + w2c[:3, 3])[0]
    p2, u2, f2 = transform_pose(p1, u1, f1, float(d1), K, c2w, R.T, np.zeros(3))
    assert np.hypot(p2[0] - px[0], p2[1] - px[1]) < 0.5
    assert np.allclose(u2, (1, 0, 0), atol=1e-9) and np.allclose(f2, (0, 0, 1), atol=1e-9)


def test_candidate_rotations_default_and_azimuth() -> None:
    c2w = sphere_camera(THETA, PHI, DIST)
    rots = candidate_rotations(DEFAULT_OFFSETS, c2w, np.zeros(3))
    assert len(rots) == 6
    for R in rots:
        assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    # Camera azimuth +a == object rotated by -a about world z.
    a = 0.3
    Rz = np.array([[math.cos(-a), -math.sin(-a), 0], [math.sin(-a), math.cos(-a), 0], [0, 0, 1]])
    assert np.allclose(rots[2], Rz)
    assert candidate_rotations([]) == []
    with pytest.raises(ValueError):
        candidate_rotations([(0.0, 0.3)])


def test_single_gaussian_matches_analytic_footprint() -> None:
    w, h = 41, 37
    K = intrinsics(w, h, fovy_deg=40.0)
    c2w = look_at(np.array([-2.0, 0.0, 0.0]), np.zeros(3))  # optical axis through the origin
    s, op = 0.02, 0.8
    g = Gaussians(
        means=[[0.0, 0.0, 0.0]],
        quats=[[1.0, 0.0, 0.0, 0.0]],
        scales=[[s, s, s]],
        colors=[[1.0, 0.0, 0.0]],
        opacities=[op],
    )
    out = render(g, K, c2w, w, h, backend="cpu", background=0.0)
    f = K[0, 0]
    var = (f * s / 2.0) ** 2 + 0.3  # EWA footprint on the axis, plus gsplat's eps2d
    rr, cc = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    (r0, c0), _ = project(np.array([2.0, 0.0, 0.0]), K)  # the Gaussian's pixel position
    d2 = (rr - r0) ** 2 + (cc - c0) ** 2
    expected = np.minimum(op * np.exp(-0.5 * d2 / var), 0.999)
    expected[expected < 1.0 / 255.0] = 0.0
    assert np.abs(out.alpha - expected).max() < 1e-5
    assert np.allclose(out.rgb[..., 0], expected, atol=1e-5)
    assert np.abs(out.rgb[..., 1:]).max() < 1e-6
    peak = np.unravel_index(np.argmax(out.alpha), out.alpha.shape)
    assert peak == (round(r0), round(c0))
    assert out.depth[peak] == pytest.approx(2.0, abs=1e-5)


def test_depth_ordering_near_occludes_far() -> None:
    w = 33  # odd: the centre pixel sits on the optical axis
    K = intrinsics(w, w)
    c2w = look_at(np.array([-3.0, 0.0, 0.0]), np.zeros(3))
    near = ([-0.5, 0.0, 0.0], [1.0, 0.0, 0.0])  # 2.5 m, red
    far = ([0.5, 0.0, 0.0], [0.0, 0.0, 1.0])  # 3.5 m, blue
    for order in ((near, far), (far, near)):
        g = Gaussians(
            means=[o[0] for o in order],
            quats=[[1, 0, 0, 0]] * 2,
            scales=[[0.1, 0.1, 0.1]] * 2,
            colors=[o[1] for o in order],
            opacities=[0.99, 0.99],
        )
        out = render(g, K, c2w, w, w, backend="cpu")
        c = (w // 2, w // 2)
        assert out.rgb[c][0] > 0.95 and out.rgb[c][2] < 0.05
        assert out.depth[c] == pytest.approx(2.5, abs=0.02)
        assert out.alpha[c] > 0.98


def test_render_accepts_world2cam_and_is_differentiable() -> None:
    g = synthetic_scene(300)
    K = intrinsics(48, 48)
    c2w = look_at(np.array([-2.5, -1.0, 1.0]), np.zeros(3))
    a = render(g, K, c2w, 48, 48, backend="cpu")
    b = render(g, K, width=48, height=48, world2cam=invert_pose(c2w), backend="cpu")
    assert np.allclose(a.rgb, b.rgb)
    p = g.to_torch()
    p["colors"] = p["colors"].clone().requires_grad_(True)
    p["opacities"] = p["opacities"].clone().requires_grad_(True)
    rgb, depth, alpha = rasterize(p, K, c2w, 48, 48, backend="cpu")
    (rgb.sum() + alpha.sum()).backward()
    assert p["colors"].grad.abs().sum() > 0 and torch.isfinite(p["opacities"].grad).all()
    # CPU rendering must not have triggered gsplat's CUDA build.
    assert "gsplat.cuda._backend" not in sys.modules


def test_lifter_reproduces_reference_view(scene: dict) -> None:
    view, K, c2w, w = scene["view"], scene["K"], scene["c2w"], scene["w"]
    lifter = RGBDLifter(stride=1)
    assert isinstance(lifter, Reconstructor)
    g = lifter.reconstruct(view.rgb, view.depth, view.object_mask, K, c2w)  # normals estimated
    assert len(g) == int(view.object_mask.sum())
    out = render(g, K, c2w, w, w, backend="cpu")
    m = view.object_mask
    assert out.alpha[m].mean() > 0.97
    assert np.abs(out.rgb * 255.0 - view.rgb)[m].mean() < 6.0
    # Sub-pixel: front-to-back compositing of overlapping discs on a slanted surface lets the
    # nearer neighbours win, which shifts edges by up to ~0.7 px.
    found = _red_centroid((out.rgb * 255).astype(np.uint8))
    assert np.abs(found - _red_centroid(view.rgb)).max() < 1.0
    g2 = RGBDLifter(stride=2).reconstruct(view.rgb, view.points_cam, m, K, c2w, view.normals_cam)
    assert len(g2) < len(g) / 3


def test_rotation_moves_marker_where_geometry_says(scene: dict) -> None:
    view, K, c2w, w = scene["view"], scene["K"], scene["c2w"], scene["w"]
    marker_w = np.asarray(scene["markers"][0].centre)
    g = RGBDLifter(stride=1).reconstruct(
        view.rgb, view.depth, view.object_mask, K, c2w, view.normals_cam
    )
    w2c = invert_pose(c2w)
    for off in [(0.3, 0.0), (-0.3, 0.0), (0.0, 0.3)]:
        R = candidate_rotations([off], c2w, np.zeros(3))[0]
        out = render(g.rotated(R, np.zeros(3)), K, c2w, w, w, backend="cpu")
        found = _red_centroid((out.rgb * 255).astype(np.uint8))
        expected, _ = project(w2c[:3, :3] @ (R @ marker_w) + w2c[:3, 3], K)
        assert np.abs(found - expected).max() < 1.0, (off, found, expected)
        # The moved camera sees the same (the equivalence align.py relies on).
        moved = raycast(
            scene["boxes"],
            K,
            sphere_camera(THETA + off[0], PHI + off[1], DIST),
            w,
            w,
            scene["markers"],
        )
        assert np.abs(_red_centroid(moved.rgb) - found).max() < 1.0


def test_k0_is_a_noop(scene: dict) -> None:
    view = scene["view"]
    calls = []

    def imd(img: np.ndarray, target: object) -> float:
        calls.append(1)
        return 0.0

    res = refine_reference(view, (60.0, 50.0), (1, 0, 0), (0, 1, 0), None, imd, offsets=[])
    assert res.chosen == -1 and res.image is view.rgb and not calls
    assert res.contact_px == (60.0, 50.0) and res.up_cam == (1.0, 0.0, 0.0)
    assert res.fwd_cam == (0.0, 1.0, 0.0) and res.views == [] and res.imds == []


def test_refine_reference_picks_the_target_view(scene: dict) -> None:
    view, K, w = scene["view"], scene["K"], scene["w"]
    contact = tuple(_red_centroid(view.rgb))

    def imd(img: np.ndarray, target: np.ndarray) -> float:
        return float(np.linalg.norm(img.astype(np.float64) - target.astype(np.float64)))

    offsets = [(-0.3, 0.0), (0.3, 0.0), (0.0, 0.3)]
    target = raycast(
        scene["boxes"], K, sphere_camera(THETA + 0.3, PHI, DIST), w, w, scene["markers"]
    )
    res = refine_reference(
        view, contact, (1, 0, 0), (0, 1, 0), target.rgb, imd, offsets, centre=np.zeros(3),
        backend="cpu",
    )  # fmt: skip
    assert res.chosen == 1 and all(res.visible)
    assert np.abs(np.asarray(res.contact_px) - _red_centroid(target.rgb)).max() < 1.0
    assert res.image.shape == (w, w, 3) and res.image.dtype == np.uint8
    assert set(res.timings) >= {"reconstruct", "render", "imd", "total"}
    R = res.rotations[1]
    Rc = view.cam2world[:3, :3].T @ R @ view.cam2world[:3, :3]
    assert np.allclose(res.up_cam, Rc @ np.array([1.0, 0.0, 0.0]))
    # The unrotated target: the original wins.
    res0 = refine_reference(
        view, contact, (1, 0, 0), (0, 1, 0), view.rgb, imd, offsets, centre=np.zeros(3),
        backend="cpu",
    )  # fmt: skip
    assert res0.chosen == -1 and res0.image is view.rgb


def test_batched_scoring_scores_the_same_candidates_in_one_call(scene: dict) -> None:
    view, K, w = scene["view"], scene["K"], scene["w"]
    contact = tuple(_red_centroid(view.rgb))
    target = raycast(
        scene["boxes"], K, sphere_camera(THETA + 0.3, PHI, DIST), w, w, scene["markers"]
    ).rgb
    offsets = [(-0.3, 0.0), (0.3, 0.0), (0.0, 0.3), (3.1, 0.0)]  # the last hides the contact

    def imd(img: np.ndarray, tgt: np.ndarray) -> float:
        return float(np.abs(img.astype(np.float64) - tgt).mean())

    batches: list[int] = []

    def imd_many(imgs: list[np.ndarray], tgt: np.ndarray) -> list[float]:
        batches.append(len(imgs))
        return [imd(img, tgt) for img in imgs]

    kw = dict(centre=np.zeros(3), backend="cpu")
    one = refine_reference(view, contact, (1, 0, 0), (0, 1, 0), target, imd, offsets, **kw)
    many = refine_reference(view, contact, (1, 0, 0), (0, 1, 0), target, imd, offsets,
                            imd_many=imd_many, **kw)
    assert batches == [1 + sum(one.visible)] and not all(one.visible)
    assert many.imds == one.imds and many.imd_original == one.imd_original
    assert many.chosen == one.chosen == 1 and many.contact_px == one.contact_px
    assert [np.isinf(d) for d in many.imds] == [not v for v in many.visible]


def test_candidates_are_batched_on_a_gpu_only() -> None:
    from robmrag.evaluate.method import IMDScorer, batches_candidates

    class Dense:
        def __init__(self, device: str) -> None:
            self.device, self.calls = device, []

        def features(self, imgs: list[np.ndarray]) -> np.ndarray:
            self.calls.append(len(imgs))
            return np.stack([np.full((2, 3, 3), img.mean(), np.float32) for img in imgs])

    assert batches_candidates(Dense("cuda:0")) and not batches_candidates(Dense("cpu"))
    dense = Dense("cpu")
    scorer = IMDScorer(dense, 24, np.ones((4, 2), np.float32) / np.sqrt(2))
    imgs = [np.full((24, 24, 3), v, np.uint8) for v in (10, 200)]
    assert scorer.many(imgs) == [scorer(img) for img in imgs] and dense.calls == [2, 1, 1]


def test_draw_pose(scene: dict) -> None:
    view, K = scene["view"], scene["K"]
    before = view.rgb.copy()
    img = draw_pose(view.rgb, (64.0, 40.0), (0.0, 0.0, -1.0), (0.0, -1.0, 0.0), K)
    assert np.array_equal(view.rgb, before) and img.shape == view.rgb.shape
    assert tuple(img[64, 40]) == (255, 0, 0)
    assert not np.array_equal(img[66:80, 39:42], view.rgb[66:80, 39:42])  # up arrow goes down
    img2 = draw_pose(view.rgb, (64.0, 40.0), (0.0, 0.0, -1.0), None, K, depth=4.0)
    assert tuple(img2[64, 40]) == (255, 0, 0)


def test_lifter_optimisation_runs() -> None:
    w = 40
    K = intrinsics(w, w)
    c2w = sphere_camera(THETA, PHI, DIST)
    boxes, markers = cabinet()
    view = raycast(boxes, K, c2w, w, w, markers)
    lifter = RGBDLifter(stride=2, optimize_steps=4, optimize_lr=0.05, backend="cpu")
    g = lifter.reconstruct(view.rgb, view.depth, view.object_mask, K, c2w, view.normals_cam)
    assert len(lifter.last_loss) == 4 and all(np.isfinite(lifter.last_loss))
    assert lifter.last_loss[-1] < lifter.last_loss[0]
    assert (g.opacities > 0).all() and (g.colors >= 0).all() and (g.colors <= 1).all()


@pytest.mark.gpu
def test_cpu_and_cuda_backends_agree(scene: dict) -> None:
    if not torch.cuda.is_available():
        pytest.skip("needs CUDA")
    from robmrag.refine.render import compare_backends

    stats = compare_backends(n=4000, width=168, height=168)
    # Seen on an H100 (gsplat 1.5.3, torch 2.11+cu130): max 2e-6, mean 1e-7.
    assert stats["rgb_mean"] < 1e-4 and stats["rgb_max"] < 1e-2
    assert stats["alpha_mean"] < 1e-4 and stats["depth_mean"] < 1e-4
    view, K, c2w, w = scene["view"], scene["K"], scene["c2w"], scene["w"]
    g = RGBDLifter(stride=1).reconstruct(
        view.rgb, view.depth, view.object_mask, K, c2w, view.normals_cam
    )
    R = candidate_rotations([(0.3, 0.0)], c2w, np.zeros(3))[0]
    g = g.rotated(R, np.zeros(3))
    a = render(g, K, c2w, w, w, backend="cpu")
    b = render(g, K, c2w, w, w, backend="cuda")
    assert np.abs(a.rgb - b.rgb).mean() < 2e-3 and np.abs(a.rgb - b.rgb).max() < 0.05
    assert np.abs(a.alpha - b.alpha).max() < 0.05
