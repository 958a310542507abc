"""Image preprocessing without torchvision (PIL resizing, numpy/torch normalisation).

The eval-time transforms of open_clip (``Resize`` shortest edge + ``CenterCrop``, ``squash``,
``longest`` + pad) are reproduced here with torchvision's arithmetic on PIL images, because
torchvision cannot be imported beside the project's CPU torch (see ``_open_clip_compat``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from PIL import Image

ResizeMode = Literal["shortest", "squash", "longest"]

_RESAMPLE = {
    "bicubic": Image.Resampling.BICUBIC,
    "bilinear": Image.Resampling.BILINEAR,
    "nearest": Image.Resampling.NEAREST,
    "random": Image.Resampling.BICUBIC,  # open_clip: "random" means bicubic at inference
}

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _pair(size: int | Sequence[int]) -> tuple[int, int]:
    """``(height, width)`` from an int or a pair."""
    if isinstance(size, int):
        return size, size
    h, w = (int(s) for s in size)
    return h, w


def resize_image(
    img: np.ndarray,
    size: int | Sequence[int],
    mode: ResizeMode = "shortest",
    interpolation: str = "bicubic",
    fill: int = 0,
) -> np.ndarray:
    """Resize an HxWx3 uint8 image to exactly ``size`` as open_clip's eval transform does.

    Args:
        img: HxWx3 uint8 RGB.
        size: Output ``(height, width)``, or one int for a square.
        mode: ``"shortest"``: scale so the image covers ``size``, then centre-crop (torchvision
            ``Resize`` + ``CenterCrop``); ``"squash"``: resize to ``size`` ignoring aspect;
            ``"longest"``: scale so the image fits in ``size``, then centre-pad with ``fill``.
        interpolation: ``"bicubic"``, ``"bilinear"`` or ``"nearest"``.
        fill: Pad value for ``"longest"``.

    Returns:
        ``size`` x 3 uint8 array.
    """
    th, tw = _pair(size)
    resample = _RESAMPLE[interpolation]
    h, w = img.shape[:2]
    pil = Image.fromarray(img)
    if mode == "squash":
        return np.asarray(pil.resize((tw, th), resample), dtype=np.uint8)
    if mode == "shortest":
        if th == tw:
            # torchvision Resize(int): short side -> size, long side -> int(size * long / short)
            if h <= w:
                nh, nw = th, int(th * w / h)
            else:
                nh, nw = int(tw * h / w), tw
        else:
            scale = max(th / h, tw / w)
            nh, nw = round(h * scale), round(w * scale)
        if (nh, nw) != (h, w):
            pil = pil.resize((nw, nh), resample)
        arr = np.asarray(pil, dtype=np.uint8)
        # torchvision CenterCrop offsets
        top = int(round((nh - th) / 2.0))
        left = int(round((nw - tw) / 2.0))
        return np.ascontiguousarray(arr[top : top + th, left : left + tw])
    if mode == "longest":
        scale = min(th / h, tw / w)
        nh, nw = max(1, round(h * scale)), max(1, round(w * scale))
        arr = np.asarray(pil.resize((nw, nh), resample), dtype=np.uint8)
        out = np.full((th, tw, 3), fill, dtype=np.uint8)
        top, left = (th - nh) // 2, (tw - nw) // 2
        out[top : top + nh, left : left + nw] = arr
        return out
    raise ValueError(f"resize mode must be 'shortest', 'squash' or 'longest', got {mode!r}")


def to_tensor(
    images: Sequence[np.ndarray],
    mean: Sequence[float],
    std: Sequence[float],
    scale: float = 255.0,
    device: Any = None,
):  # -> torch.Tensor (kept untyped here so that importing this module does not import torch)
    """Stack HxWx3 uint8 images into a normalised ``(N, 3, H, W)`` float32 tensor.

    The pictures travel as uint8 and are normalised where the model runs: on a GPU the
    arithmetic is the GPU's (a 7-picture dense batch spent 23 of its 32 ms in CPU
    normalisation on an H100 machine, ``reports/metrics/bench_encoder_parts_gpu_h100.json``).
    Each step is one correctly rounded float32 operation, so the values do not depend on where.

    Args:
        images: Same-size HxWx3 uint8 arrays.
        mean: Per-channel mean in the ``[0, 255 / scale]`` range.
        std: Per-channel std in the same range.
        scale: Pixel values are divided by this first (255 gives ``[0, 1]``).
        device: Where the tensor is made (default: CPU).

    Returns:
        ``torch.Tensor`` of shape ``(N, 3, H, W)`` on ``device``: ``(x / scale - mean) / std``.
    """
    import torch

    batch = torch.from_numpy(np.ascontiguousarray(np.stack([np.asarray(im) for im in images])))
    if device is not None:
        batch = batch.to(device)
    x = batch.to(torch.float32) / float(scale)
    m = torch.tensor(list(mean), dtype=torch.float32, device=x.device).reshape(1, 1, 1, 3)
    s = torch.tensor(list(std), dtype=torch.float32, device=x.device).reshape(1, 1, 1, 3)
    return ((x - m) / s).permute(0, 3, 1, 2).contiguous()
