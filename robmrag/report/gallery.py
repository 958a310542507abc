"""The asset gallery: one rendered instance per category, movable parts outlined and labelled."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from robmrag.assets.model import AssetInfo  # noqa: E402
from robmrag.plotting import save_figure
from robmrag.sim.types import CameraSpec, EpisodeSpec  # noqa: E402

PART_COLOURS = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6",
                "#bfef45", "#469990", "#9a6324"]


def mask_outline(mask: np.ndarray, width: int = 1) -> np.ndarray:
    """Pixels of ``mask`` that touch a pixel outside it (a ``width``-pixel outline)."""
    m = mask.astype(bool)
    inner = m.copy()
    for _ in range(width):
        shrunk = inner.copy()
        shrunk[1:, :] &= inner[:-1, :]
        shrunk[:-1, :] &= inner[1:, :]
        shrunk[:, 1:] &= inner[:, :-1]
        shrunk[:, :-1] &= inner[:, 1:]
        inner = shrunk
    return m & ~inner


def gallery_episode(asset: AssetInfo, joint_names: Sequence[str], camera_cfg: Any,
                    open_fraction: float = 0.35) -> EpisodeSpec:
    """A front-left view of ``asset`` at unit scale with every joint ``open_fraction`` open."""
    by_joint = {p.joint_name: p for p in asset.parts}
    qpos = []
    for j in joint_names:
        p = by_joint.get(j)
        qpos.append(0.0 if p is None else p.lower + open_fraction * p.range)
    dist = float(np.mean(camera_cfg.dist_range)) * asset.bbox_diagonal / camera_cfg.reference_diagonal
    cam = CameraSpec(theta=math.pi + 0.45, phi=0.55, dist=dist, width=camera_cfg.width,
                     height=camera_cfg.height, fovy_deg=camera_cfg.fovy_deg,
                     near=camera_cfg.near, far=camera_cfg.far)
    return EpisodeSpec(episode_id=f"gallery/{asset.key}", category=asset.category,
                       instance_id=asset.instance_id, asset_dir=str(asset.root), scale=1.0,
                       qpos=tuple(qpos), camera=cam, seed=0)


def render_assets_gallery(assets: Sequence[AssetInfo], P: Any, out_path: Path,
                          ncols: int = 6) -> Path:
    """Render one instance per category with its movable parts outlined and labelled.

    Args:
        assets: One asset per category, in the order to show.
        P: The validated :class:`robmrag.config.Params` (scene and camera sections are used).
        out_path: Where to write the PNG.
        ncols: Panels per row.

    Returns:
        ``out_path``.
    """
    from robmrag.sim.world import SimWorld, dof_joint_names

    world = SimWorld(P.scene, gripper_scale=P.rollout.gripper_scale)
    n = len(assets)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.0 * ncols, 3.25 * nrows))
    axes = np.atleast_1d(axes).ravel()
    for ax in axes:
        ax.axis("off")
    for ax, asset in zip(axes, assets, strict=False):
        ep = gallery_episode(asset, dof_joint_names(asset), P.camera)
        obs = world.reset(asset, ep)
        img = obs.rgb.astype(np.float32) / 255.0
        labels = []
        for k, part in enumerate(asset.parts):
            if part.link_name not in obs.link_names:
                continue
            li = obs.link_names.index(part.link_name)
            mask = obs.link_seg == li
            if not mask.any():
                labels.append((part, None, PART_COLOURS[k % len(PART_COLOURS)]))
                continue
            colour = PART_COLOURS[k % len(PART_COLOURS)]
            rgb = np.array(matplotlib.colors.to_rgb(colour))
            img[mask_outline(mask, 2)] = rgb
            rows, cols = np.nonzero(mask)
            labels.append((part, (cols.mean(), rows.mean()), colour))
        ax.imshow(img)
        for part, centre, colour in labels:
            tag = f"{part.semantic} ({'R' if part.joint_type == 'revolute' else 'P'})"
            if centre is None:
                tag += " [hidden]"
                centre = (4, img.shape[0] - 6 - 14 * labels.index((part, None, colour)))
            ax.text(centre[0], centre[1], tag, color="white", fontsize=7, ha="center",
                    va="center", bbox=dict(facecolor=colour, alpha=0.85, pad=1.5, lw=0))
        ax.set_title(f"{asset.category} ({asset.instance_id})", fontsize=9)
    fig.suptitle("Assets: one instance per category; movable parts outlined "
                 "(R = revolute, P = prismatic), joints 35% open", fontsize=11)
    return save_figure(fig, out_path, dpi=90, rect=(0, 0, 1, 0.97))
