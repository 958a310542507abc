"""Rendering 3D Gaussians from a SAPIEN-convention camera, on CUDA (gsplat) or on a CPU.

Two backends produce the same image (within float tolerance; see :func:`compare_backends`):

- ``"cuda"``: :func:`gsplat.rasterization` (classic mode, ``eps2d = 0.3``, ``RGB+ED``). gsplat compiles
  its CUDA kernels on first use (minutes, once).
- ``"cpu"``: gsplat's own pure-PyTorch reference functions for the covariance
  (``_quat_scale_to_covar_preci``) and the EWA projection (``_fully_fused_projection``), which need no
  compiled extension (importing :mod:`gsplat` triggers no compilation; only calling a CUDA op does),
  followed by this module's scatter-based compositor, written to be fast on one CPU core:

  1. per Gaussian, the pixel box where its alpha can reach gsplat's ``1/255`` threshold
     (opacity-aware extent, capped at 3.33 sigma exactly as gsplat's projection kernel does);
  2. Gaussians sorted by camera depth, all (Gaussian, pixel) pairs enumerated at once
     (``repeat_interleave``), alphas evaluated vectorised, pairs below threshold dropped;
  3. a stable sort of the pairs by pixel keeps front-to-back order inside each pixel; the
     transmittance is a segmented cumulative sum of ``log(1 - alpha)`` (float64); gsplat's early
     termination (a pair that would push T to ``<= 1e-4`` and all after it are dropped) is kept;
  4. ``index_add`` scatters colour, depth and alpha.

  It is differentiable (autograd) in colours, opacities, scales, quaternions and means.

Conventions: the camera is given as a SAPIEN-frame pose (x fwd, y left, z up); gsplat wants an
OpenCV world-to-camera ``viewmat`` (x right, y down, z fwd = ``(-y, -z, x)`` of the SAPIEN frame),
built by :func:`robmrag.refine.geometry.viewmat_opencv`. Pixels follow :mod:`robmrag.sim.camera`
(pixel ``(r, c)`` centred at image point ``(c + 0.5, r + 0.5)``, ``cx = W/2``), which is gsplat's
own convention, so ``K`` is passed unchanged to both backends.
Depth is gsplat's expected depth ("ED"): the alpha-weighted mean of the Gaussians' centre depths
along the viewing axis, divided by the accumulated alpha (0 where nothing was hit).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch

from robmrag.refine.gaussians import Gaussians
from robmrag.refine.geometry import invert_pose, viewmat_opencv

ALPHA_THRESHOLD = 1.0 / 255.0
T_THRESHOLD = 1e-4
MAX_ALPHA = 0.999
EXTEND_SIGMA = 3.33


class RenderResult(NamedTuple):
    """What :func:`render` returns (unpacks as ``rgb, depth, alpha``).

    Attributes:
        rgb: (H, W, 3) float32 in [0, 1], composited over the background.
        depth: (H, W) float32 expected depth along the camera x axis, 0 where alpha is 0.
        alpha: (H, W) float32 accumulated opacity.
    """

    rgb: np.ndarray
    depth: np.ndarray
    alpha: np.ndarray


def cuda_usable() -> bool:
    """Whether the CUDA backend can be tried (a CUDA device is visible to torch)."""
    return torch.cuda.is_available()


def resolve_backend(backend: str) -> str:
    """Map ``"auto"`` to ``"cuda"`` when a CUDA device is visible, else ``"cpu"``.

    Args:
        backend: ``"auto"``, ``"cpu"`` or ``"cuda"``.

    Returns:
        ``"cpu"`` or ``"cuda"``.

    Raises:
        ValueError: Unknown backend name, or ``"cuda"`` without a CUDA device.
    """
    if backend == "auto":
        return "cuda" if cuda_usable() else "cpu"
    if backend == "cuda" and not cuda_usable():
        raise ValueError("render backend 'cuda' requested but torch sees no CUDA device")
    if backend not in ("cpu", "cuda"):
        raise ValueError(f"render backend: expected 'auto', 'cpu' or 'cuda', got {backend!r}")
    return backend


def _background(
    background: float | np.ndarray | torch.Tensor, device: torch.device
) -> torch.Tensor:
    bg = torch.as_tensor(np.asarray(background, dtype=np.float32), device=device).reshape(-1)
    if bg.numel() == 1:
        bg = bg.expand(3)
    return bg.float()


def rasterize_cpu(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    colors: torch.Tensor,
    opacities: torch.Tensor,
    viewmat: torch.Tensor,
    K: torch.Tensor,
    width: int,
    height: int,
    background: torch.Tensor,
    near_plane: float = 0.01,
    eps2d: float = 0.3,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """CPU rasteriser: gsplat's PyTorch projection plus a scatter-based compositor.

    Args:
        means: (N, 3) world positions.
        quats: (N, 4) wxyz (need not be normalised).
        scales: (N, 3) standard deviations along the local axes.
        colors: (N, 3).
        opacities: (N,).
        viewmat: (4, 4) world -> OpenCV camera.
        K: (3, 3) intrinsics (pixel centres at +0.5, as gsplat and :mod:`robmrag.sim.camera`).
        width: Image width.
        height: Image height.
        background: (3,) background colour.
        near_plane: Gaussians closer than this (depth) are dropped.
        eps2d: Added to the 2D covariance diagonal (gsplat's default low-pass filter).

    Returns:
        ``(rgb (H, W, 3), depth (H, W), alpha (H, W))`` tensors; differentiable.
    """
    from gsplat.cuda._torch_impl import _fully_fused_projection, _quat_scale_to_covar_preci

    dev = means.device
    n_pix = width * height
    out_rgb = torch.zeros(n_pix, 3, dtype=colors.dtype, device=dev)
    out_d = torch.zeros(n_pix, dtype=means.dtype, device=dev)
    out_a = torch.zeros(n_pix, dtype=means.dtype, device=dev)
    if means.shape[0] == 0:
        rgb = out_rgb + background
        return (
            rgb.reshape(height, width, 3),
            out_d.reshape(height, width),
            out_a.reshape(height, width),
        )

    covars, _ = _quat_scale_to_covar_preci(quats, scales, compute_covar=True, compute_preci=False)
    radii, means2d, depths, conics, _ = _fully_fused_projection(
        means, covars, viewmat[None], K[None], width, height, eps2d=eps2d, near_plane=near_plane
    )
    radii, means2d, depths, conics = radii[0], means2d[0], depths[0], conics[0]

    with torch.no_grad():
        op = opacities.detach()
        valid = ((radii[:, 0] > 0) | (radii[:, 1] > 0)) & (op >= ALPHA_THRESHOLD)
        idx = torch.nonzero(valid).squeeze(1)
        idx = idx[torch.argsort(depths.detach()[idx], stable=True)]
        a, b, c = conics.detach()[idx].unbind(-1)
        det = (a * c - b * b).clamp_min(1e-12)
        extend = torch.sqrt(2.0 * torch.log((op[idx] / ALPHA_THRESHOLD).clamp_min(1.0))).clamp_max(
            EXTEND_SIGMA
        )
        rx = extend * torch.sqrt(c / det)
        ry = extend * torch.sqrt(a / det)
        mu = means2d.detach()[idx]
        x0 = torch.ceil(mu[:, 0] - 0.5 - rx).clamp(0, width - 1)
        x1 = torch.floor(mu[:, 0] - 0.5 + rx).clamp(-1, width - 1)
        y0 = torch.ceil(mu[:, 1] - 0.5 - ry).clamp(0, height - 1)
        y1 = torch.floor(mu[:, 1] - 0.5 + ry).clamp(-1, height - 1)
        bw = (x1 - x0 + 1).clamp_min(0)
        bh = (y1 - y0 + 1).clamp_min(0)
        counts = (bw * bh).long()
        m_total = int(counts.sum())
    if m_total == 0:
        rgb = out_rgb + background
        return (
            rgb.reshape(height, width, 3),
            out_d.reshape(height, width),
            out_a.reshape(height, width),
        )
    # Per-Gaussian rows gathered once per pair: box origin and width (no grad) and the
    # differentiable mean offset, conic and opacity.
    with torch.no_grad():
        local_g = torch.repeat_interleave(torch.arange(idx.numel(), device=dev), counts)
        start = torch.cumsum(counts, 0) - counts
        # float32 holds these integers exactly below 2**24 pairs; beyond that use float64.
        fdt = torch.float32 if m_total < 2**24 else torch.float64
        box = torch.stack([x0.to(fdt), y0.to(fdt), bw.to(fdt), start.to(fdt)], -1)
        bp = box.index_select(0, local_g)
        local = torch.arange(m_total, device=dev, dtype=bp.dtype) - bp[:, 3]
        ly = torch.floor((local + 0.5) / bp[:, 2])
        lx = local - ly * bp[:, 2]
        px = bp[:, 0] + lx
        py = bp[:, 1] + ly
        pix_all = (py * width + px).long()
    feat = torch.cat([means2d - 0.5, conics, opacities[:, None].to(means2d.dtype)], dim=-1)[
        idx
    ]  # (n, 6): mu_x - 0.5, mu_y - 0.5, a, b, c, opacity
    f = feat.index_select(0, local_g)
    dx = f[:, 0] - px.to(f.dtype)
    dy = f[:, 1] - py.to(f.dtype)
    sigma = 0.5 * (f[:, 2] * dx * dx + f[:, 4] * dy * dy) + f[:, 3] * dx * dy
    alpha = torch.clamp_max(f[:, 5] * torch.exp(-sigma), MAX_ALPHA)
    with torch.no_grad():
        keep = torch.nonzero((sigma >= 0) & (alpha >= ALPHA_THRESHOLD)).squeeze(1)
        pix_sorted, perm = torch.sort(pix_all.index_select(0, keep), stable=True)
        order = keep.index_select(0, perm)
        g_sorted = local_g.index_select(0, order)
    alpha = alpha.index_select(0, order)
    # Segmented (per-pixel) transmittance, front to back: T_excl = prod_{j<i} (1 - a_j).
    log1m = torch.log1p(-alpha.double())
    cs = torch.cumsum(log1m, 0)
    with torch.no_grad():
        is_start = torch.ones_like(pix_sorted, dtype=torch.bool)
        is_start[1:] = pix_sorted[1:] != pix_sorted[:-1]
        seg = torch.cumsum(is_start, 0) - 1
        starts = torch.nonzero(is_start).squeeze(1)
    # Exclusive cumsum at each pixel's first pair (kept differentiable: its gradient cancels the
    # global cumsum's dependence on other pixels' pairs).
    excl = cs - log1m
    base = excl.index_select(0, starts).index_select(0, seg)
    with torch.no_grad():
        # gsplat's early stop: a pair that would leave T <= 1e-4, and all after it, are dropped.
        inc = torch.nonzero((cs.detach() - base.detach()) > math.log(T_THRESHOLD)).squeeze(1)
    t_excl = torch.exp(excl.index_select(0, inc) - base.index_select(0, inc)).to(alpha.dtype)
    w = alpha.index_select(0, inc) * t_excl
    pix_i = pix_sorted.index_select(0, inc)
    vals = torch.cat(
        [
            colors,
            depths[:, None].to(colors.dtype),
            torch.ones_like(depths[:, None]).to(colors.dtype),
        ],
        dim=-1,
    )[idx].index_select(0, g_sorted.index_select(0, inc))  # (M', 5): r, g, b, depth, 1
    acc = torch.zeros(n_pix, 5, dtype=vals.dtype, device=dev).index_add(0, pix_i, w[:, None] * vals)
    out_rgb, out_d, out_a = acc[:, :3], acc[:, 3], acc[:, 4]
    rgb = out_rgb + (1.0 - out_a)[:, None] * background
    depth = out_d / out_a.clamp_min(1e-10)
    return rgb.reshape(height, width, 3), depth.reshape(height, width), out_a.reshape(height, width)


def rasterize_cuda(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    colors: torch.Tensor,
    opacities: torch.Tensor,
    viewmat: torch.Tensor,
    K: torch.Tensor,
    width: int,
    height: int,
    background: torch.Tensor,
    near_plane: float = 0.01,
    eps2d: float = 0.3,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """CUDA rasteriser through :func:`gsplat.rasterization`; same arguments as :func:`rasterize_cpu`."""
    from gsplat import rasterization

    colors_out, alphas, _ = rasterization(
        means,
        quats,
        scales,
        opacities,
        colors,
        viewmat[None],
        K[None],
        width,
        height,
        near_plane=near_plane,
        eps2d=eps2d,
        packed=False,
        backgrounds=background[None],
        render_mode="RGB+ED",
        rasterize_mode="classic",
    )
    return colors_out[0, ..., :3], colors_out[0, ..., 3], alphas[0, ..., 0]


def rasterize(
    params: dict[str, torch.Tensor],
    K: np.ndarray | torch.Tensor,
    cam2world: np.ndarray,
    width: int,
    height: int,
    backend: str = "auto",
    background: float | np.ndarray = 1.0,
    near_plane: float = 0.01,
    eps2d: float = 0.3,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Differentiable render of Gaussian tensors (used by :func:`render` and the optimiser).

    Args:
        params: ``means, quats, scales, colors, opacities`` tensors (see :class:`Gaussians`), all on
            one device.
        K: (3, 3) intrinsics (:mod:`robmrag.sim.camera` convention).
        cam2world: (4, 4) SAPIEN-frame camera pose.
        width: Image width.
        height: Image height.
        backend: ``"auto"``, ``"cpu"`` or ``"cuda"``; tensors are moved to the backend's device.
        background: Scalar or (3,) background colour.
        near_plane: Near plane in metres.
        eps2d: gsplat's 2D low-pass term.

    Returns:
        ``(rgb (H, W, 3), depth (H, W), alpha (H, W))`` tensors on the backend's device.
    """
    be = resolve_backend(backend)
    dev = torch.device("cuda" if be == "cuda" else "cpu")
    p = {k: v.to(dev, torch.float32) for k, v in params.items()}
    vm = torch.as_tensor(viewmat_opencv(cam2world), dtype=torch.float32, device=dev)
    Kt = torch.as_tensor(np.asarray(K, dtype=np.float32), device=dev)
    bg = _background(background, dev)
    fn = rasterize_cuda if be == "cuda" else rasterize_cpu
    return fn(
        p["means"], p["quats"], p["scales"], p["colors"], p["opacities"], vm, Kt, width, height, bg,
        near_plane=near_plane, eps2d=eps2d,
    )  # fmt: skip


def render(
    gaussians: Gaussians,
    K: np.ndarray,
    cam2world: np.ndarray | None = None,
    width: int | None = None,
    height: int | None = None,
    *,
    world2cam: np.ndarray | None = None,
    backend: str = "auto",
    background: float | np.ndarray = 1.0,
    near_plane: float = 0.01,
    eps2d: float = 0.3,
) -> RenderResult:
    """Render Gaussians from a SAPIEN-frame camera.

    Args:
        gaussians: The splats (world frame).
        K: (3, 3) intrinsics (:mod:`robmrag.sim.camera` convention).
        cam2world: (4, 4) camera pose (x fwd, y left, z up); give this or ``world2cam``.
        width: Image width in pixels.
        height: Image height in pixels.
        world2cam: (4, 4) inverse pose (world -> SAPIEN camera frame), instead of ``cam2world``.
        backend: ``"auto"`` (CUDA if visible, falling back to CPU if gsplat's CUDA path fails),
            ``"cpu"`` or ``"cuda"``.
        background: Scalar or (3,) background colour in [0, 1] (white by default, as the sim).
        near_plane: Near plane in metres.
        eps2d: gsplat's 2D low-pass term.

    Returns:
        :class:`RenderResult` of float32 numpy arrays.

    Raises:
        ValueError: Neither or both camera poses given, or no width/height.
    """
    if (cam2world is None) == (world2cam is None):
        raise ValueError("render: give exactly one of cam2world and world2cam")
    if width is None or height is None:
        raise ValueError("render: width and height are required")
    if cam2world is not None:
        c2w = np.asarray(cam2world, dtype=np.float64)
    else:
        assert world2cam is not None
        c2w = invert_pose(world2cam)
    params = gaussians.to_torch()
    with torch.no_grad():
        try:
            rgb, depth, alpha = rasterize(
                params, K, c2w, width, height, backend, background, near_plane, eps2d
            )
        except Exception as exc:  # gsplat's CUDA build can fail (no nvcc): fall back when "auto".
            if backend != "auto" or resolve_backend("auto") == "cpu":
                raise
            warnings.warn(
                f"gsplat CUDA rasterization failed ({exc!r}); using the CPU path", stacklevel=2
            )
            rgb, depth, alpha = rasterize(
                params, K, c2w, width, height, "cpu", background, near_plane, eps2d
            )
    return RenderResult(
        rgb.clamp(0.0, 1.0).float().cpu().numpy(),
        depth.float().cpu().numpy(),
        alpha.float().cpu().numpy(),
    )


def to_uint8(rgb: np.ndarray) -> np.ndarray:
    """Float [0, 1] image to uint8."""
    return np.clip(np.rint(np.asarray(rgb) * 255.0), 0, 255).astype(np.uint8)


def look_at(
    eye: np.ndarray, target: np.ndarray, up: Sequence[float] = (0.0, 0.0, 1.0)
) -> np.ndarray:
    """SAPIEN-frame cam2world of a camera at ``eye`` looking at ``target`` (columns fwd, left, up)."""
    eye = np.asarray(eye, dtype=np.float64)
    fwd = np.asarray(target, dtype=np.float64) - eye
    fwd /= np.linalg.norm(fwd)
    left = np.cross(np.asarray(up, dtype=np.float64), fwd)
    left /= np.linalg.norm(left)
    cup = np.cross(fwd, left)
    T = np.eye(4)
    T[:3, :3] = np.stack([fwd, left, cup], axis=1)
    T[:3, 3] = eye
    return T


def intrinsics(width: int, height: int, fovy_deg: float = 35.0) -> np.ndarray:
    """Pinhole ``K`` of a square-pixel camera, as :func:`robmrag.sim.camera.intrinsics` builds it.

    ``fx = fy = (H/2) / tan(fovy/2)``, ``cx = W/2``, ``cy = H/2`` (pixel centres at +0.5).
    """
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def synthetic_scene(n: int = 4000, seed: int = 0) -> Gaussians:
    """A box-shaped cloud of ``n`` coloured anisotropic Gaussians around the origin (tests, benchmarks)."""
    rng = np.random.default_rng(seed)
    face = rng.integers(0, 6, n)
    uv = rng.uniform(-1.0, 1.0, (n, 2))
    half = np.array([0.5, 0.4, 0.3])
    pts = np.zeros((n, 3))
    ax = face // 2
    sign = np.where(face % 2 == 0, 1.0, -1.0)
    for i in range(3):
        others = [j for j in range(3) if j != i]
        sel = ax == i
        pts[sel, i] = sign[sel] * half[i]
        pts[sel, others[0]] = uv[sel, 0] * half[others[0]]
        pts[sel, others[1]] = uv[sel, 1] * half[others[1]]
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return Gaussians(
        means=pts.astype(np.float32),
        quats=q.astype(np.float32),
        scales=rng.uniform(0.005, 0.03, (n, 3)).astype(np.float32),
        colors=rng.uniform(0.0, 1.0, (n, 3)).astype(np.float32),
        opacities=rng.uniform(0.5, 0.99, n).astype(np.float32),
    )


def compare_backends(
    n: int = 4000, width: int = 168, height: int = 168, seed: int = 0
) -> dict[str, float]:
    """Render one synthetic scene with both backends and print max/mean absolute differences.

    Args:
        n: Number of Gaussians.
        width: Image width.
        height: Image height.
        seed: Scene seed.

    Returns:
        ``{"rgb_max", "rgb_mean", "alpha_max", "alpha_mean", "depth_max", "depth_mean",
        "t_cpu_s", "t_cuda_s"}`` (depth compared where both alphas exceed 0.5).

    Raises:
        RuntimeError: No CUDA device.
    """
    if not cuda_usable():
        raise RuntimeError("compare_backends needs a CUDA device")
    g = synthetic_scene(n, seed)
    K = intrinsics(width, height)
    c2w = look_at(np.array([-1.6, -0.9, 1.1]), np.zeros(3))
    render(g, K, c2w, width, height, backend="cuda")  # warm-up (and first-use kernel build)
    t0 = time.perf_counter()
    rc = render(g, K, c2w, width, height, backend="cuda")
    t1 = time.perf_counter()
    rp = render(g, K, c2w, width, height, backend="cpu")
    t2 = time.perf_counter()
    both = (rc.alpha > 0.5) & (rp.alpha > 0.5)
    dd = np.abs(rc.depth - rp.depth)[both]
    out = {
        "rgb_max": float(np.abs(rc.rgb - rp.rgb).max()),
        "rgb_mean": float(np.abs(rc.rgb - rp.rgb).mean()),
        "alpha_max": float(np.abs(rc.alpha - rp.alpha).max()),
        "alpha_mean": float(np.abs(rc.alpha - rp.alpha).mean()),
        "depth_max": float(dd.max()) if dd.size else 0.0,
        "depth_mean": float(dd.mean()) if dd.size else 0.0,
        "t_cpu_s": t2 - t1,
        "t_cuda_s": t1 - t0,
    }
    print(
        f"compare_backends n={n} {width}x{height}: "
        + ", ".join(f"{k}={v:.3g}" for k, v in out.items())
    )
    return out


if __name__ == "__main__":  # pragma: no cover
    compare_backends()
