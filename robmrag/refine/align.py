"""Small-angle re-rendering of the reference and transfer of its contact pose (paper Eq. 6-7).

What is rotated, and why. The released code (PROTOCOL.md §5.4) re-renders the reference object
with its camera moved on its sphere around the object: azimuth ``theta + {-0.6, -0.3, +0.3, +0.6}``
and elevation ``phi + {-0.3, +0.3}`` rad (K = 6). Here the camera stays fixed and the reference
Gaussians are rotated about the object centre ``c`` by the inverse motion, ``R_k = C_k^T`` where
``C_k`` is the camera's rotation on the sphere. The two are the same image, exactly: moving the
camera by ``C_k`` about ``c`` and rotating the world by ``C_k^T`` about ``c`` give the same relative
pose. Keeping the camera fixed is the choice that makes ``IMD_k`` comparable with the target view:
every candidate is framed by the same intrinsics, distance and image size as the reference (and
the released samples), the object stays centred, and every candidate pose is expressed in the same
camera frame that the generator's prompt and the target observation use.

Pose transfer (:func:`transform_pose`), the paper's ``p_k' = R_k p_e'``, ``D_k = D_e ⊗ Quat(R_k)``,
``p_k = pi(M [R_k | t] p_e')``: the contact pixel is lifted with its depth to the world point
``p``; it is rotated about the centre, ``p_k = R_k (p - c) + c`` -- the "translation compensation"
is ``t = (I - R_k) c``, which keeps the object centre where it was in the image; ``p_k`` is
projected through the *same* camera (``K``, ``cam2world``). The directions are rotated by the
same world rotation, expressed in the camera frame: ``d_k = R_cw^T R_k R_cw d``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from robmrag.refine.gaussians import Gaussians, Reconstructor, RGBDLifter
from robmrag.refine.geometry import axis_angle, backproject, invert_pose, project
from robmrag.refine.render import render, resolve_backend, to_uint8

#: The released offsets as (d_azimuth, d_elevation) in rad: 4 azimuth, then 2 elevation (K = 6).
DEFAULT_OFFSETS: tuple[tuple[float, float], ...] = (
    (-0.6, 0.0),
    (-0.3, 0.0),
    (0.3, 0.0),
    (0.6, 0.0),
    (0.0, -0.3),
    (0.0, 0.3),
)

Pose = tuple[tuple[float, float], tuple[float, float, float], tuple[float, float, float]]


class RGBDView(Protocol):
    """What :func:`refine_reference` reads from the reference (an ``Observation`` fits).

    ``normals_cam`` and ``points_cam`` are optional (read with ``getattr``).
    """

    rgb: np.ndarray
    depth: np.ndarray
    object_mask: np.ndarray
    intrinsics: np.ndarray
    cam2world: np.ndarray


def candidate_rotations(
    offsets: Sequence[tuple[float, float]] = DEFAULT_OFFSETS,
    cam2world: np.ndarray | None = None,
    centre: np.ndarray | None = None,
    world_up: Sequence[float] = (0.0, 0.0, 1.0),
) -> list[np.ndarray]:
    """World-frame object rotations equivalent to moving the camera by (d_azimuth, d_elevation).

    The camera motion of one offset is ``C = Rot(a_el', d_elev) @ Rot(up, d_az)`` about the centre
    (azimuth about world up, then elevation about the horizontal axis ``a_el' = u' x up``, where
    ``u'`` is the unit vector from the centre to the azimuth-moved camera; positive elevation moves
    the camera up). The returned object rotation is ``R = C^T``: rotating the object by ``R``
    about the centre in front of the fixed camera gives the moved camera's image.

    Args:
        offsets: ``(d_azimuth, d_elevation)`` pairs in rad; empty for no refinement.
        cam2world: (4, 4) camera pose; needed for elevation offsets (their axis depends on where the
            camera is). Azimuth-only offsets need none.
        centre: World rotation centre (default: the world origin).
        world_up: The world up axis.

    Returns:
        One 3x3 rotation per offset.

    Raises:
        ValueError: An elevation offset without ``cam2world``.
    """
    up = np.asarray(world_up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    c = np.zeros(3) if centre is None else np.asarray(centre, dtype=np.float64)
    out: list[np.ndarray] = []
    for d_az, d_el in offsets:
        C = axis_angle(up, float(d_az))
        if d_el != 0.0:
            if cam2world is None:
                raise ValueError("candidate_rotations: elevation offsets need cam2world")
            u = C @ (np.asarray(cam2world, dtype=np.float64)[:3, 3] - c)
            u /= np.linalg.norm(u)
            a = np.cross(u, up)
            if np.linalg.norm(a) < 1e-9:
                raise ValueError("candidate_rotations: camera on the up axis, elevation undefined")
            C = axis_angle(a, float(d_el)) @ C
        out.append(C.T)
    return out


def depth_at(depth: np.ndarray | float, contact_px: Sequence[float], search: int = 5) -> float:
    """Depth at a contact pixel: a scalar as is, or the map at the rounded pixel.

    On a background pixel (depth 0) the nearest pixel with depth within ``search`` px is used.

    Args:
        depth: A scalar depth or an (H, W) depth map (0 = no object).
        contact_px: ``(row, col)``.
        search: Half window of the search.

    Returns:
        The depth.

    Raises:
        ValueError: No positive depth near the pixel.
    """
    if np.ndim(depth) == 0:
        return float(depth)
    d = np.asarray(depth)
    h, w = d.shape
    r = int(np.clip(round(contact_px[0]), 0, h - 1))
    c = int(np.clip(round(contact_px[1]), 0, w - 1))
    if d[r, c] > 0:
        return float(d[r, c])
    r0, r1, c0, c1 = (
        max(r - search, 0),
        min(r + search + 1, h),
        max(c - search, 0),
        min(c + search + 1, w),
    )
    win = d[r0:r1, c0:c1]
    rr, cc = np.nonzero(win > 0)
    if rr.size == 0:
        raise ValueError(f"depth_at: no depth within {search} px of {tuple(contact_px)}")
    k = np.argmin((rr + r0 - r) ** 2 + (cc + c0 - c) ** 2)
    return float(win[rr[k], cc[k]])


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else v


def transform_pose(
    contact_px: Sequence[float],
    up_cam: Sequence[float],
    fwd_cam: Sequence[float],
    depth: np.ndarray | float,
    K: np.ndarray,
    cam2world: np.ndarray,
    R_k: np.ndarray,
    centre: np.ndarray,
) -> Pose:
    """Move a contact pose with the object rotation ``R_k`` about ``centre``; same camera.

    Args:
        contact_px: ``(row, col)`` of the reference contact.
        up_cam: Camera-frame gripper up (approach) direction.
        fwd_cam: Camera-frame gripper forward direction.
        depth: Depth along x at the contact, or the reference depth map.
        K: (3, 3) intrinsics.
        cam2world: (4, 4) camera pose.
        R_k: (3, 3) world-frame object rotation.
        centre: World rotation centre.

    Returns:
        ``(contact_px_k, up_cam_k, fwd_cam_k)``: the reprojected ``(row, col)`` (floats, may lie
        outside the image) and the rotated unit directions (forward re-orthogonalised to up).
    """
    K = np.asarray(K, dtype=np.float64)
    c2w = np.asarray(cam2world, dtype=np.float64)
    R = np.asarray(R_k, dtype=np.float64)
    c = np.asarray(centre, dtype=np.float64)
    d = depth_at(depth, contact_px)
    p_cam = backproject(np.asarray(contact_px, dtype=np.float64), d, K)
    p_w = c2w[:3, :3] @ p_cam + c2w[:3, 3]
    pk_w = R @ (p_w - c) + c
    w2c = invert_pose(c2w)
    pk_cam = w2c[:3, :3] @ pk_w + w2c[:3, 3]
    rc, _ = project(pk_cam, K)
    Rc = c2w[:3, :3].T @ R @ c2w[:3, :3]  # the world rotation in camera coordinates
    up_k = _unit(Rc @ np.asarray(up_cam, dtype=np.float64))
    fwd_k = Rc @ np.asarray(fwd_cam, dtype=np.float64)
    fwd_k = _unit(fwd_k - np.dot(fwd_k, up_k) * up_k)
    return (
        (float(rc[0]), float(rc[1])),
        (float(up_k[0]), float(up_k[1]), float(up_k[2])),
        (float(fwd_k[0]), float(fwd_k[1]), float(fwd_k[2])),
    )


@dataclass
class RefinementResult:
    """Outcome of :func:`refine_reference`.

    Attributes:
        chosen: Index of the chosen candidate, ``-1`` for the original reference.
        imd_original: IMD of the original view (on its re-render, see ``compare_rendered_original``).
        imds: IMD per candidate (``inf`` where the transferred contact is not visible).
        offsets: The (d_azimuth, d_elevation) offsets used.
        rotations: World-frame object rotation per candidate.
        views: uint8 (H, W, 3) render per candidate.
        depths: float32 (H, W) rendered depth per candidate.
        poses: Transferred ``(contact_px, up_cam, fwd_cam)`` per candidate.
        visible: Whether each transferred contact is in the image and unoccluded in its render.
        image: The chosen reference image (the original rgb when ``chosen == -1``).
        contact_px: The chosen contact ``(row, col)``.
        up_cam: The chosen up direction (camera frame).
        fwd_cam: The chosen forward direction (camera frame).
        centre: World rotation centre (``None`` when nothing was rotated).
        backend: Render backend that produced the views (``""`` if none).
        n_gaussians: Size of the reconstruction (0 if none).
        timings: Seconds: ``reconstruct``, ``render`` (all views), ``imd`` (all calls), ``total``.
    """

    chosen: int
    imd_original: float
    imds: list[float]
    offsets: list[tuple[float, float]]
    rotations: list[np.ndarray]
    views: list[np.ndarray]
    depths: list[np.ndarray]
    poses: list[Pose]
    visible: list[bool]
    image: np.ndarray
    contact_px: tuple[float, float]
    up_cam: tuple[float, float, float]
    fwd_cam: tuple[float, float, float]
    centre: np.ndarray | None = None
    backend: str = ""
    n_gaussians: int = 0
    timings: dict[str, float] = field(default_factory=dict)


def _contact_visible(
    pose: Pose, p_depth: float, depth: np.ndarray, alpha: np.ndarray, tol: float
) -> bool:
    h, w = depth.shape
    r, c = pose[0]
    if not (np.isfinite(r) and np.isfinite(c)) or not (0 <= round(r) < h and 0 <= round(c) < w):
        return False
    ri, ci = int(round(r)), int(round(c))
    if alpha[ri, ci] < 0.5:
        return False
    return bool(depth[ri, ci] > p_depth * (1.0 - tol))


def refine_reference(
    reference: RGBDView,
    contact_px: Sequence[float],
    up_cam: Sequence[float],
    fwd_cam: Sequence[float],
    target: Any,
    imd_fn: Callable[[np.ndarray, Any], float],
    offsets: Sequence[tuple[float, float]] = DEFAULT_OFFSETS,
    *,
    reconstructor: Reconstructor | None = None,
    gaussians: Gaussians | None = None,
    centre: np.ndarray | None = None,
    backend: str = "auto",
    background: float = 1.0,
    compare_rendered_original: bool = True,
    require_visible: bool = True,
    visibility_tol: float = 0.02,
    annotate_for_imd: bool = False,
    imd_many: Callable[[list[np.ndarray], Any], Sequence[float]] | None = None,
) -> RefinementResult:
    """Re-render the reference under K small rotations and keep the view closest to the target.

    With no offsets (K = 0) this is a no-op: nothing is reconstructed or rendered and the
    reference image and pose come back unchanged (``chosen == -1``, ``imd_original`` is ``nan``).

    Args:
        reference: The reference view (an ``Observation`` or anything with its fields).
        contact_px: Reference contact ``(row, col)``.
        up_cam: Reference up direction (camera frame).
        fwd_cam: Reference forward direction (camera frame).
        target: Whatever ``imd_fn`` compares against (the target image or its features).
        imd_fn: ``imd_fn(candidate_uint8_image, target) -> float``; lower is closer.
        offsets: ``(d_azimuth, d_elevation)`` camera offsets in rad (default: the released K = 6).
        reconstructor: Makes the Gaussians (default :class:`RGBDLifter`, the TRELLIS stand-in).
        gaussians: Pre-built Gaussians of the reference (skips reconstruction).
        centre: World rotation centre; default the centre of the Gaussians' bounding box. (The
            released re-render orbits the camera's look-at point, the world origin in this project.)
        backend: Render backend (``"auto"``, ``"cpu"``, ``"cuda"``).
        background: Background grey level of the renders.
        compare_rendered_original: Score the original on its own re-render (unrotated Gaussians),
            so all K + 1 candidates carry the same rendering artefacts; the image returned for
            ``chosen == -1`` is still the real reference. ``False`` scores the real reference image.
        require_visible: Give ``inf`` IMD to candidates whose contact leaves the image or is
            occluded in the render.
        visibility_tol: Relative depth tolerance of the occlusion test.
        annotate_for_imd: Draw the contact dot on every candidate before scoring (the released
            IMD compares against ``rag_example.png``, which carries the red dot).
        imd_many: ``imd_many(candidate_images, target) -> distances``, the same distances as
            ``imd_fn`` for several candidates in one call (one batched feature pass on a GPU);
            given, every scored candidate goes through it at once, after all are rendered.

    Returns:
        The :class:`RefinementResult`.

    Raises:
        ValueError: No depth within 5 px of the contact pixel (see :func:`depth_at`).
    """
    t_start = time.perf_counter()
    contact0 = (float(contact_px[0]), float(contact_px[1]))
    up0 = (float(up_cam[0]), float(up_cam[1]), float(up_cam[2]))
    fwd0 = (float(fwd_cam[0]), float(fwd_cam[1]), float(fwd_cam[2]))
    offsets = [(float(a), float(b)) for a, b in offsets]
    K = np.asarray(reference.intrinsics, dtype=np.float64)
    c2w = np.asarray(reference.cam2world, dtype=np.float64)
    if not offsets:
        return RefinementResult(
            chosen=-1, imd_original=float("nan"), imds=[], offsets=[], rotations=[], views=[],
            depths=[], poses=[], visible=[], image=reference.rgb, contact_px=contact0,
            up_cam=up0, fwd_cam=fwd0, timings={"total": time.perf_counter() - t_start},
        )  # fmt: skip
    h, w = reference.depth.shape
    timings = {"reconstruct": 0.0, "render": 0.0, "imd": 0.0}
    t0 = time.perf_counter()
    if gaussians is None:
        rec = reconstructor if reconstructor is not None else RGBDLifter(backend=backend)
        src = getattr(reference, "points_cam", None)
        src = reference.depth if src is None else src
        normals = getattr(reference, "normals_cam", None)
        if isinstance(rec, RGBDLifter):
            gaussians = rec.reconstruct(reference.rgb, src, reference.object_mask, K, c2w, normals)
        else:
            gaussians = rec.reconstruct(reference.rgb, src, reference.object_mask, K, c2w)
    timings["reconstruct"] = time.perf_counter() - t0
    ctr = gaussians.centre() if centre is None else np.asarray(centre, dtype=np.float64)
    be = resolve_backend(backend)
    rotations = candidate_rotations(offsets, c2w, ctr)

    def score(imgs: list[np.ndarray], poses: list[Pose]) -> list[float]:
        if annotate_for_imd:
            imgs = [draw_pose(img, pose[0], None, None, K)
                    for img, pose in zip(imgs, poses, strict=True)]
        t = time.perf_counter()
        vals = (imd_many(imgs, target) if imd_many is not None and len(imgs) > 1
                else [imd_fn(img, target) for img in imgs])
        timings["imd"] += time.perf_counter() - t
        return [float(v) for v in vals]

    if compare_rendered_original:
        t = time.perf_counter()
        r0 = render(gaussians, K, c2w, w, h, backend=be, background=background)
        timings["render"] += time.perf_counter() - t
        original = to_uint8(r0.rgb)
    else:
        original = np.asarray(reference.rgb)

    d0 = depth_at(reference.depth, contact0)
    p_w = c2w[:3, :3] @ backproject(np.asarray(contact0), d0, K) + c2w[:3, 3]
    w2c = invert_pose(c2w)
    views, depths, poses, visible = [], [], [], []
    for R in rotations:
        t = time.perf_counter()
        rr = render(gaussians.rotated(R, ctr), K, c2w, w, h, backend=be, background=background)
        timings["render"] += time.perf_counter() - t
        pose = transform_pose(contact0, up0, fwd0, d0, K, c2w, R, ctr)
        pk_depth = float((w2c[:3, :3] @ (R @ (p_w - ctr) + ctr) + w2c[:3, 3])[0])
        views.append(to_uint8(rr.rgb))
        depths.append(rr.depth)
        poses.append(pose)
        visible.append(_contact_visible(pose, pk_depth, rr.depth, rr.alpha, visibility_tol))
    scored = [k for k, vis in enumerate(visible) if vis or not require_visible]
    imd_orig, *vals = score([original] + [views[k] for k in scored],
                            [(contact0, up0, fwd0)] + [poses[k] for k in scored])
    imds = [float("inf")] * len(views)
    for k, v in zip(scored, vals, strict=True):
        imds[k] = v
    best = int(np.argmin(imds))
    chosen = best if imds[best] < imd_orig else -1
    if chosen == -1:
        image, pose = reference.rgb, (contact0, up0, fwd0)
    else:
        image, pose = views[chosen], poses[chosen]
    timings["total"] = time.perf_counter() - t_start
    return RefinementResult(
        chosen=chosen, imd_original=imd_orig, imds=imds, offsets=offsets, rotations=rotations,
        views=views, depths=depths, poses=poses, visible=visible, image=image,
        contact_px=pose[0], up_cam=pose[1], fwd_cam=pose[2], centre=ctr, backend=be,
        n_gaussians=len(gaussians), timings=timings,
    )  # fmt: skip


def draw_pose(
    image: np.ndarray,
    contact_px: Sequence[float],
    up_cam: Sequence[float] | None,
    fwd_cam: Sequence[float] | None,
    K: np.ndarray,
    depth: float | None = None,
    length_px: float = 24.0,
    dot_radius: int = 2,
    dot_color: tuple[int, int, int] = (255, 0, 0),
    up_color: tuple[int, int, int] = (0, 200, 0),
    fwd_color: tuple[int, int, int] = (0, 80, 255),
) -> np.ndarray:
    """Draw the contact dot and the projected up / forward arrows (the generator's input image).

    The dot matches the released ``rag_example.png`` (red disc of radius 2). An arrow of a
    camera-frame direction ``d``: with ``depth``, the perspective projection of
    ``p + L d`` (``p`` the lifted contact, ``L = length_px * depth / f``); without it, the
    orthographic image-plane direction ``(-d_z, -d_y)`` (row, col) times ``length_px``, so a
    direction mostly along the viewing axis draws short.

    Args:
        image: (H, W, 3) uint8 or float [0, 1] image (not modified).
        contact_px: ``(row, col)``.
        up_cam: Up direction (camera frame), or ``None`` for no arrow.
        fwd_cam: Forward direction, or ``None``.
        K: (3, 3) intrinsics.
        depth: Depth along x at the contact (optional, for perspective arrows).
        length_px: Arrow length for a direction parallel to the image plane.
        dot_radius: Contact dot radius in pixels.
        dot_color: Dot RGB.
        up_color: Up-arrow RGB.
        fwd_color: Forward-arrow RGB.

    Returns:
        A new uint8 (H, W, 3) image.
    """
    from PIL import Image, ImageDraw

    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = to_uint8(img)
    pil = Image.fromarray(np.ascontiguousarray(img[..., :3]))
    draw = ImageDraw.Draw(pil)
    K = np.asarray(K, dtype=np.float64)
    r0, c0 = float(contact_px[0]), float(contact_px[1])

    def arrow(d: Sequence[float], color: tuple[int, int, int]) -> None:
        dv = np.asarray(d, dtype=np.float64)
        end = None
        if depth is not None and depth > 0:
            p = backproject(np.array([r0, c0]), depth, K)
            q = p + length_px * depth / K[0, 0] * dv
            if q[0] > 1e-3 * depth:
                rc, _ = project(q, K)
                end = (float(rc[0]), float(rc[1]))
        if end is None:
            end = (r0 - length_px * dv[2], c0 - length_px * dv[1])
        dr, dc = end[0] - r0, end[1] - c0
        n = float(np.hypot(dr, dc))
        draw.line([(c0, r0), (end[1], end[0])], fill=color, width=2)
        if n > 2.0:
            head = min(6.0, 0.4 * n)
            for s in (0.45, -0.45):
                ca, sa = np.cos(s), np.sin(s)
                br = -(dr * ca - dc * sa) / n * head
                bc = -(dr * sa + dc * ca) / n * head
                draw.line([(end[1], end[0]), (end[1] + bc, end[0] + br)], fill=color, width=2)

    if fwd_cam is not None:
        arrow(fwd_cam, fwd_color)
    if up_cam is not None:
        arrow(up_cam, up_color)
    rad = dot_radius
    draw.ellipse([c0 - rad, r0 - rad, c0 + rad, r0 + rad], fill=dot_color)
    return np.asarray(pil)
