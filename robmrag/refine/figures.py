"""The qualitative refinement figure: reference, the K rendered views with IMD_k, the chosen view
with the reprojected pose, and the target (as the paper's "3D-Aware Pose Refinement" figure)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from robmrag.plotting import save_figure


def plot_refinement(reference_rgb: np.ndarray, ref_pose: tuple, result: Any,
                    target_rgb: np.ndarray, K: np.ndarray, out_path: Path,
                    title: str = "") -> Path:
    """Draw one refinement.

    Args:
        reference_rgb: The retrieved reference's observation.
        ref_pose: ``(contact_px, up_cam, fwd_cam)`` of the reference.
        result: The :class:`robmrag.refine.align.RefinementResult`.
        target_rgb: The target observation.
        K: Intrinsics of the views (for drawing the pose arrows).
        out_path: PNG to write.
        title: Figure title (e.g. the instruction and record ids).
    """
    from robmrag.refine.align import draw_pose

    n = len(result.views)
    ncols = max(4, math.ceil((n + 3) / 2))
    fig, axes = plt.subplots(2, ncols, figsize=(2.6 * ncols, 5.8))
    axes = axes.ravel()
    for ax in axes:
        ax.axis("off")
    axes[0].imshow(draw_pose(reference_rgb, *ref_pose, K))
    axes[0].set_title(f"reference (IMD {result.imd_original:.3f})", fontsize=8)
    for i, (view, imd, off) in enumerate(zip(result.views, result.imds, result.offsets,
                                             strict=True)):
        ax = axes[1 + i]
        ax.imshow(view)
        mark = " <- chosen" if i == result.chosen else ""
        ax.set_title(f"k={i + 1} az{off[0]:+.2f} el{off[1]:+.2f}\nIMD {imd:.3f}{mark}", fontsize=8,
                     color="red" if i == result.chosen else "black")
    axes[n + 1].imshow(draw_pose(result.image, result.contact_px, result.up_cam, result.fwd_cam, K))
    axes[n + 1].set_title("chosen view + reprojected pose", fontsize=8)
    axes[n + 2].imshow(target_rgb)
    axes[n + 2].set_title("target observation", fontsize=8)
    fig.suptitle(title or "3D-aware pose refinement", fontsize=10)
    return save_figure(fig, out_path, dpi=90)
