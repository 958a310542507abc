"""3D Gaussians of a reference object, and how they are made from one RGB-D view.

The paper reconstructs the reference object as 3D Gaussians with TRELLIS (a generative
image-to-3D model). TRELLIS and its weights are not available offline here, so the embedded
:class:`RGBDLifter` is a **stand-in for TRELLIS**: it lifts the masked pixels of the reference
RGB-D view into flat, surface-aligned Gaussian discs. It reproduces the reference view exactly
but has no geometry for the surface the reference camera did not see (back faces, occluded
parts); small rotations (the refinement's +-0.3..0.6 rad) mostly show visible surface.

Any other reconstructor (TRELLIS, or a multi-view fit) plugs in through :class:`Reconstructor`:
an object with ``reconstruct(rgb, depth_or_points_cam, mask, K, cam2world) -> Gaussians``, returning
Gaussians in the **world** frame (the frame of ``cam2world``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from robmrag.refine.geometry import (
    depth_to_points,
    matrix_to_quat,
    quat_multiply,
)


@dataclass
class Gaussians:
    """A set of 3D Gaussians (gsplat parameterisation, activated values).

    Attributes:
        means: (N, 3) float32 centres in the world frame.
        quats: (N, 4) float32 wxyz rotations of the local axes (local -> world).
        scales: (N, 3) float32 standard deviations along the local axes, metres.
        colors: (N, 3) float32 RGB in [0, 1].
        opacities: (N,) float32 in (0, 1).
    """

    means: np.ndarray
    quats: np.ndarray
    scales: np.ndarray
    colors: np.ndarray
    opacities: np.ndarray

    def __post_init__(self) -> None:
        self.means = np.asarray(self.means, dtype=np.float32).reshape(-1, 3)
        n = self.means.shape[0]
        self.quats = np.asarray(self.quats, dtype=np.float32).reshape(n, 4)
        self.scales = np.asarray(self.scales, dtype=np.float32).reshape(n, 3)
        self.colors = np.asarray(self.colors, dtype=np.float32).reshape(n, 3)
        self.opacities = np.asarray(self.opacities, dtype=np.float32).reshape(n)

    def __len__(self) -> int:
        return int(self.means.shape[0])

    def to_torch(self, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
        """The parameters as float32 tensors (keys as the attribute names)."""
        return {
            "means": torch.as_tensor(self.means, device=device),
            "quats": torch.as_tensor(self.quats, device=device),
            "scales": torch.as_tensor(self.scales, device=device),
            "colors": torch.as_tensor(self.colors, device=device),
            "opacities": torch.as_tensor(self.opacities, device=device),
        }

    def centre(self) -> np.ndarray:
        """Centre of the axis-aligned bounding box of the means (world frame)."""
        if len(self) == 0:
            return np.zeros(3)
        return 0.5 * (self.means.min(0).astype(np.float64) + self.means.max(0).astype(np.float64))

    def rotated(self, R: np.ndarray, centre: np.ndarray) -> Gaussians:
        """Rigidly rotate the Gaussians by ``R`` (world frame) about the world point ``centre``.

        ``means' = R (means - centre) + centre``; ``quats' = quat(R) ⊗ quats``.
        """
        R = np.asarray(R, dtype=np.float64)
        c = np.asarray(centre, dtype=np.float64)
        means = (self.means.astype(np.float64) - c) @ R.T + c
        qr = matrix_to_quat(R)
        quats = quat_multiply(qr[None, :], self.quats.astype(np.float64))
        return Gaussians(
            means, quats, self.scales.copy(), self.colors.copy(), self.opacities.copy()
        )

    def subset(self, keep: np.ndarray) -> Gaussians:
        """The Gaussians selected by a boolean mask or an index array."""
        return Gaussians(
            self.means[keep],
            self.quats[keep],
            self.scales[keep],
            self.colors[keep],
            self.opacities[keep],
        )


@runtime_checkable
class Reconstructor(Protocol):
    """Anything that turns one RGB-D view of an object into world-frame 3D Gaussians.

    The paper's reconstructor is TRELLIS (generative image-to-3D); the embedded one is
    :class:`RGBDLifter`.
    """

    def reconstruct(
        self,
        rgb: np.ndarray,
        depth_or_points_cam: np.ndarray,
        mask: np.ndarray | None,
        K: np.ndarray,
        cam2world: np.ndarray,
    ) -> Gaussians:
        """Reconstruct the object.

        Args:
            rgb: (H, W, 3) uint8 or float [0, 1] image.
            depth_or_points_cam: (H, W) depth along the camera x axis, or (H, W, 3) camera-frame
                points (SAPIEN frame: x fwd, y left, z up).
            mask: (H, W) bool object mask, or ``None`` for "every pixel with depth > 0".
            K: (3, 3) intrinsics.
            cam2world: (4, 4) camera pose.

        Returns:
            Gaussians in the world frame.
        """
        ...


def _rgb_float(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb)
    if rgb.dtype == np.uint8:
        return rgb.astype(np.float32) / 255.0
    return np.clip(rgb.astype(np.float32), 0.0, 1.0)


def estimate_normals(points_cam: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Per-pixel unit normals of an organised camera-frame point map, facing the camera.

    For each axis the forward or backward neighbour difference is used, whichever is valid and
    shorter (so a pixel at a depth edge takes the neighbour on its own surface). Pixels without a
    usable pair get the normal facing the camera (``-ray``).

    Args:
        points_cam: (H, W, 3) points.
        valid: (H, W) bool.

    Returns:
        (H, W, 3) float64 unit normals (0 where not valid).
    """
    P = np.asarray(points_cam, dtype=np.float64)
    v = np.asarray(valid, dtype=bool)
    pad = np.pad(P, ((1, 1), (1, 1), (0, 0)), mode="edge")
    vpad = np.pad(v, 1, constant_values=False)

    def pick(
        fwd: np.ndarray, bwd: np.ndarray, vf: np.ndarray, vb: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        nf = np.where(vf, np.linalg.norm(fwd, axis=-1), np.inf)
        nb = np.where(vb, np.linalg.norm(bwd, axis=-1), np.inf)
        use_f = nf <= nb
        d = np.where(use_f[..., None], fwd, bwd)
        return d, np.isfinite(np.minimum(nf, nb))

    c = pad[1:-1, 1:-1]
    du, ok_u = pick(pad[1:-1, 2:] - c, c - pad[1:-1, :-2], vpad[1:-1, 2:] & v, vpad[1:-1, :-2] & v)
    dv, ok_v = pick(pad[2:, 1:-1] - c, c - pad[:-2, 1:-1], vpad[2:, 1:-1] & v, vpad[:-2, 1:-1] & v)
    n = np.cross(du, dv)
    nn = np.linalg.norm(n, axis=-1, keepdims=True)
    ray = P / np.maximum(np.linalg.norm(P, axis=-1, keepdims=True), 1e-12)
    good = ok_u & ok_v & (nn[..., 0] > 1e-12)
    n = np.where(good[..., None], n / np.maximum(nn, 1e-12), -ray)
    flip = np.sum(n * ray, axis=-1) > 0
    n[flip] *= -1.0
    n[~v] = 0.0
    return n


def block_samples(mask: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """One masked pixel per ``stride x stride`` block: the one closest to the block centre.

    Unlike a plain strided grid, a thin part (a handle one pixel wide) still gets samples.

    Args:
        mask: (H, W) bool.
        stride: Block side in pixels (1 = every masked pixel).

    Returns:
        ``(rows, cols)`` int arrays.
    """
    rows, cols = np.nonzero(mask)
    if stride <= 1 or rows.size == 0:
        return rows, cols
    br, bc = rows // stride, cols // stride
    centre = (stride - 1) / 2.0
    d2 = (rows - br * stride - centre) ** 2 + (cols - bc * stride - centre) ** 2
    block = br * (mask.shape[1] // stride + 1) + bc
    order = np.lexsort((d2, block))
    _, first = np.unique(block[order], return_index=True)
    sel = order[first]
    return rows[sel], cols[sel]


@dataclass
class RGBDLifter:
    """Lift the masked pixels of one RGB-D view into surface-aligned Gaussian discs.

    The stand-in for TRELLIS (see the module docstring). Per sample pixel: position from depth;
    a flat disc whose normal is the surface normal (given, or estimated from neighbouring points);
    in-plane standard deviation ``scale_factor * depth / f * stride`` across the viewing slant and
    that divided by ``max(|cos(slant)|, 1 / max_elongation)`` along it (a disc seen obliquely still
    covers its pixel footprint); a thin normal standard deviation ``thickness`` times the in-plane
    one; colour of the pixel; high opacity.

    Attributes:
        stride: One Gaussian per ``stride x stride`` block of masked pixels.
        scale_factor: In-plane sigma as a fraction of the sample spacing.
        thickness: Normal sigma as a fraction of the in-plane sigma.
        opacity: Opacity of every Gaussian.
        max_elongation: Cap on the oblique stretch.
        optimize_steps: Adam steps fitting colours, scales and opacities to the reference view by
            differentiable rendering; 0 (default) disables it (slow on CPU).
        optimize_lr: Adam learning rate (on logit colours, log scales, logit opacities).
        backend: Render backend of the optimisation (``"auto"``, ``"cpu"``, ``"cuda"``).
        last_loss: Loss history of the latest optimisation (filled by :meth:`reconstruct`).
    """

    stride: int = 2
    scale_factor: float = 0.6
    thickness: float = 0.1
    opacity: float = 0.95
    max_elongation: float = 3.0
    optimize_steps: int = 0
    optimize_lr: float = 0.02
    backend: str = "auto"
    last_loss: list[float] = field(default_factory=list)

    def reconstruct(
        self,
        rgb: np.ndarray,
        depth_or_points_cam: np.ndarray,
        mask: np.ndarray | None,
        K: np.ndarray,
        cam2world: np.ndarray,
        normals_cam: np.ndarray | None = None,
    ) -> Gaussians:
        """Lift one view (see :meth:`Reconstructor.reconstruct`).

        Args:
            rgb: (H, W, 3) uint8 or float image.
            depth_or_points_cam: (H, W) depth along x, or (H, W, 3) camera-frame points.
            mask: (H, W) bool object mask, or ``None`` (every pixel with depth > 0).
            K: (3, 3) intrinsics.
            cam2world: (4, 4) camera pose.
            normals_cam: Optional (H, W, 3) camera-frame unit normals (estimated if absent).

        Returns:
            World-frame Gaussians, one per sampled pixel.
        """
        K = np.asarray(K, dtype=np.float64)
        c2w = np.asarray(cam2world, dtype=np.float64)
        d_or_p = np.asarray(depth_or_points_cam)
        if d_or_p.ndim == 3:
            P = d_or_p.astype(np.float64)
            depth = P[..., 0]
        else:
            depth = d_or_p.astype(np.float64)
            P = depth_to_points(depth, K)
        valid = depth > 0
        if mask is not None:
            valid &= np.asarray(mask, dtype=bool)
        if normals_cam is None:
            N = estimate_normals(P, valid)
        else:
            N = np.asarray(normals_cam, dtype=np.float64)
            nn = np.linalg.norm(N, axis=-1, keepdims=True)
            N = np.where(nn > 1e-6, N / np.maximum(nn, 1e-12), 0.0)
            missing = valid & (nn[..., 0] <= 1e-6)
            if np.any(missing):
                N[missing] = estimate_normals(P, valid)[missing]
        rows, cols = block_samples(valid, self.stride)
        p = P[rows, cols]
        n = N[rows, cols]
        ray = p / np.linalg.norm(p, axis=-1, keepdims=True)
        # Make normals face the camera (given normal maps are outward; the sign is irrelevant to a
        # disc, but keep it consistent).
        n = np.where((np.sum(n * ray, -1) > 0)[:, None], -n, n)
        cosang = np.abs(np.sum(n * ray, -1))
        a1 = ray - np.sum(ray * n, -1, keepdims=True) * n
        a1n = np.linalg.norm(a1, axis=-1, keepdims=True)
        # Fronto-parallel: any in-plane axis.
        fallback = np.cross(n, np.array([0.0, 0.0, 1.0]))
        fb_bad = np.linalg.norm(fallback, axis=-1) < 1e-6
        fallback[fb_bad] = np.cross(n[fb_bad], np.array([0.0, 1.0, 0.0]))
        fallback /= np.linalg.norm(fallback, axis=-1, keepdims=True)
        a1 = np.where(a1n > 1e-6, a1 / np.maximum(a1n, 1e-12), fallback)
        a2 = np.cross(n, a1)
        R_cam = np.stack([a1, a2, n], axis=-1)  # columns = local axes in the camera frame
        R_world = np.einsum("ij,njk->nik", c2w[:3, :3], R_cam)
        f = 0.5 * (K[0, 0] + K[1, 1])
        s = self.scale_factor * p[:, 0] / f * max(self.stride, 1)
        stretch = 1.0 / np.maximum(cosang, 1.0 / self.max_elongation)
        scales = np.stack([s * stretch, s, self.thickness * s], axis=-1)
        means = p @ c2w[:3, :3].T + c2w[:3, 3]
        colors = _rgb_float(rgb)[rows, cols]
        g = Gaussians(
            means=means,
            quats=matrix_to_quat(R_world),
            scales=scales,
            colors=colors,
            opacities=np.full(rows.shape[0], self.opacity),
        )
        if self.optimize_steps > 0 and len(g) > 0:
            g = self.optimize(g, rgb, valid, K, c2w)
        return g

    def optimize(
        self, g: Gaussians, rgb: np.ndarray, mask: np.ndarray, K: np.ndarray, cam2world: np.ndarray
    ) -> Gaussians:
        """Few-step Adam fit of colours, scales and opacities to the reference view.

        Loss: mean L1 between the render (white background) and the reference image, plus mean L1
        between the rendered alpha and the object mask. Means and rotations stay fixed.

        Args:
            g: Initial Gaussians.
            rgb: (H, W, 3) reference image.
            mask: (H, W) bool object mask.
            K: (3, 3) intrinsics.
            cam2world: (4, 4) camera pose.

        Returns:
            The fitted Gaussians (loss history in :attr:`last_loss`).
        """
        from robmrag.refine.render import rasterize, resolve_backend

        be = resolve_backend(self.backend)
        dev = torch.device("cuda" if be == "cuda" else "cpu")
        h, w = mask.shape
        target = torch.as_tensor(_rgb_float(rgb), device=dev)
        target_a = torch.as_tensor(mask.astype(np.float32), device=dev)
        p = g.to_torch(dev)
        eps = 1e-4
        col = torch.logit(p["colors"].clamp(eps, 1 - eps)).requires_grad_(True)
        lsc = torch.log(p["scales"]).requires_grad_(True)
        lop = torch.logit(p["opacities"].clamp(eps, 1 - eps)).requires_grad_(True)
        opt = torch.optim.Adam([col, lsc, lop], lr=self.optimize_lr)
        self.last_loss = []
        for _ in range(self.optimize_steps):
            opt.zero_grad()
            params = {
                "means": p["means"],
                "quats": p["quats"],
                "scales": torch.exp(lsc),
                "colors": torch.sigmoid(col),
                "opacities": torch.sigmoid(lop),
            }
            out_rgb, _, out_a = rasterize(params, K, cam2world, w, h, backend=be, background=1.0)
            loss = (out_rgb - target).abs().mean() + (out_a - target_a).abs().mean()
            loss.backward()
            opt.step()
            self.last_loss.append(float(loss.detach()))
        with torch.no_grad():
            return Gaussians(
                g.means,
                g.quats,
                torch.exp(lsc).cpu().numpy(),
                torch.sigmoid(col).cpu().numpy(),
                torch.sigmoid(lop).cpu().numpy(),
            )
