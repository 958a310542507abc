"""The training-free transfer generator: carry the reference's pose onto the target.

The honest embedded zero-shot method (no model is trained on poses): the (refined) reference's
contact pixel is matched into the target observation by dense-feature correspondence restricted
to the target's instance mask, and its gripper directions are taken over as they are in the
(refined) reference view's camera frame: pose refinement has already rotated them by ``R_k`` so
that the reference view matches the target view (``D_k = D_e Quat(R_k)``), and both are camera-frame
quantities of similar front views.

Correspondence follows RAM's feature matching: both dense maps are upsampled bilinearly to a common
resolution, the reference feature at the contact pixel is sampled, and the target pixel with the
highest cosine similarity inside the mask wins.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from robmrag.sim.types import PoseAction


@dataclass(frozen=True)
class TransferResult:
    """What the transfer generator produced.

    Attributes:
        action: The pose on the target (``None`` if the target mask is empty).
        similarity: Cosine similarity of the matched feature (in [-1, 1]).
        error: Why no action was produced, else ``None``.
        info: Resolution used and the reference pixel.
    """

    action: PoseAction | None
    similarity: float
    error: str | None = None
    info: dict = field(default_factory=dict)


def _upsample(feat: np.ndarray, size: tuple[int, int]):  # type: ignore[no-untyped-def]
    import torch

    t = torch.from_numpy(np.ascontiguousarray(feat, dtype=np.float32))[None]
    t = torch.nn.functional.interpolate(t, size=size, mode="bilinear", align_corners=False)
    return torch.nn.functional.normalize(t[0], dim=0)


def match_point(ref_feat: np.ndarray, ref_px: tuple[float, float], ref_hw: tuple[int, int],
                tgt_feat: np.ndarray, tgt_mask: np.ndarray, match_size: int = 168
                ) -> tuple[tuple[float, float], float] | None:
    """Where the reference pixel ``ref_px`` lands in the target, by dense-feature cosine.

    Args:
        ref_feat: (C, h, w) L2-normalised dense features of the reference image.
        ref_px: (row, col) in reference-image pixels.
        ref_hw: Reference image (H, W).
        tgt_feat: (C, h', w') dense features of the target image (same encoder).
        tgt_mask: (H', W') bool instance mask of the target, at image resolution.
        match_size: Side of the square grid both maps are upsampled to for matching.

    Returns:
        ``((row, col) in target pixels, cosine)``, or ``None`` when the mask is empty.
    """
    import torch

    if not np.any(tgt_mask):
        return None
    H, W = tgt_mask.shape
    ref_up = _upsample(ref_feat, (match_size, match_size))
    tgt_up = _upsample(tgt_feat, (match_size, match_size))
    r = (ref_px[0] + 0.5) / ref_hw[0] * match_size - 0.5
    c = (ref_px[1] + 0.5) / ref_hw[1] * match_size - 0.5
    grid = torch.tensor([[[[2 * (c + 0.5) / match_size - 1, 2 * (r + 0.5) / match_size - 1]]]],
                        dtype=torch.float32)
    q = torch.nn.functional.grid_sample(ref_up[None], grid, mode="bilinear",
                                        align_corners=False)[0, :, 0, 0]
    q = torch.nn.functional.normalize(q, dim=0)
    sim = torch.einsum("c,chw->hw", q, tgt_up).numpy()
    m = torch.nn.functional.interpolate(torch.from_numpy(tgt_mask.astype(np.float32))[None, None],
                                        size=(match_size, match_size), mode="area")[0, 0].numpy()
    valid = m >= 0.5
    if not valid.any():
        valid = m >= m.max()
    sim = np.where(valid, sim, -np.inf)
    i, j = np.unravel_index(int(np.argmax(sim)), sim.shape)
    row = (i + 0.5) / match_size * H - 0.5
    col = (j + 0.5) / match_size * W - 0.5
    # Snap onto the mask at image resolution (the grid cell may straddle its border).
    rr, cc = np.nonzero(tgt_mask)
    k = int(np.argmin((rr - row) ** 2 + (cc - col) ** 2))
    return (float(rr[k]), float(cc[k])), float(sim[i, j])


class TransferGenerator:
    """Training-free pose transfer by dense-feature correspondence (see the module docstring).

    Args:
        dense_encoder: A :class:`robmrag.encoders.DenseEncoder` (the IMD encoder).
        match_size: Matching grid side (both maps upsampled to it).
    """

    name = "transfer"

    def __init__(self, dense_encoder, match_size: int = 168) -> None:  # type: ignore[no-untyped-def]
        self.dense = dense_encoder
        self.match_size = match_size

    def describe(self) -> str:
        """One line for reports."""
        return (f"training-free transfer (dense correspondence with {self.dense.describe()}; "
                "directions from the refined reference)")

    def generate(self, obs_rgb: np.ndarray, obs_mask: np.ndarray, ref_rgb: np.ndarray,
                 ref_contact_px: tuple[float, float], ref_up_cam: tuple[float, float, float],
                 ref_fwd_cam: tuple[float, float, float],
                 obs_feat: np.ndarray | None = None) -> TransferResult:
        """Carry the reference pose onto the observation.

        Args:
            obs_rgb: Target observation (H, W, 3) uint8.
            obs_mask: Target instance mask (H, W) bool.
            ref_rgb: The (refined) reference view (h, w, 3) uint8.
            ref_contact_px: Contact (row, col) in the reference view.
            ref_up_cam: Reference gripper up, camera frame.
            ref_fwd_cam: Reference gripper forward, camera frame.
            obs_feat: Pre-computed dense features of ``obs_rgb`` (saves one encoder pass).
        """
        if obs_feat is None:
            obs_feat = np.asarray(self.dense.features([obs_rgb])[0])
        ref_feat = np.asarray(self.dense.features([ref_rgb])[0])
        hit = match_point(ref_feat, ref_contact_px, ref_rgb.shape[:2], obs_feat, obs_mask,
                          self.match_size)
        if hit is None:
            return TransferResult(None, float("nan"), error="empty target mask")
        px, sim = hit
        action = PoseAction(contact_px=px, up_cam=tuple(map(float, ref_up_cam)),
                            forward_cam=tuple(map(float, ref_fwd_cam)))
        return TransferResult(action, sim, info={"ref_px": list(ref_contact_px),
                                                 "match_size": self.match_size})
