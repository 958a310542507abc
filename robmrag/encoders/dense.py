"""Dense (per-location) encoders for Instance Matching Distance.

``features(images) -> (N, C, h, w)`` float32, unit L2 norm along ``C`` at each location, so that
``||f(p) - f(q)||_2 = sqrt(2 - 2 cos)`` and nearest-neighbour matching inside a mask is a cosine
search. :func:`mask_to_grid` brings an image-resolution mask onto the ``(h, w)`` grid.

- ``efficientnet-lite0`` (embedded default): ImageNet EfficientNet-Lite0 endpoint maps, by default
  ``reduction_3`` (stride 8, 40 ch) and ``reduction_4`` (stride 16, 112 ch, bilinearly upsampled),
  each L2-normalised and concatenated with equal weight: 152 ch at stride 8.
  The released RobMRAG IMD used torchvision VGG19 ImageNet ``features`` (512x7x7 at 224x224); no
  VGG weights ship in any package here, so this is a stand-in. ``levels=["head"], resize=224`` gives
  the closest analogue of that setting (1280x7x7).
- ``dinov2``: patch tokens of a DINOv2 model from a local ``transformers`` folder, stride 14.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robmrag.errors import ConfigError

from . import _effnet
from .base import (
    DenseEncoder,
    MissingWeightsError,
    check_images,
    require_path,
    resolve_device,
    same_size,
    set_offline_env,
)
from .preprocess import IMAGENET_MEAN, IMAGENET_STD, resize_image, to_tensor
from .registry import register_dense_encoder


def mask_to_grid(mask: np.ndarray, grid: tuple[int, int], min_fraction: float = 0.5) -> np.ndarray:
    """Downsample a boolean mask to a feature grid by area coverage.

    Args:
        mask: ``(H, W)`` boolean (or 0/1) mask at image resolution.
        grid: ``(h, w)`` of the feature map.
        min_fraction: A cell is in the mask when at least this fraction of its pixels are.

    Returns:
        ``(h, w)`` boolean mask. When no cell reaches ``min_fraction`` but the mask is not empty,
        the best-covered cell(s) are kept so a small object still has a location.
    """
    import torch

    m = torch.from_numpy(np.asarray(mask, dtype=np.float32))[None, None]
    cov = torch.nn.functional.adaptive_avg_pool2d(m, grid)[0, 0].numpy()
    out = cov >= min_fraction
    if not out.any() and cov.max() > 0:
        out = cov >= cov.max()
    return out


def _normalize_channels(t: Any) -> Any:
    import torch

    return torch.nn.functional.normalize(t.float(), dim=1, eps=1e-12)


@register_dense_encoder("efficientnet-lite0")
class EfficientNetLite0DenseEncoder(DenseEncoder):
    """EfficientNet-Lite0 ImageNet endpoint maps (embedded default; stand-in for VGG19/DINOv2).

    Args:
        levels: Endpoints to use (see ``_effnet.ENDPOINTS``); coarser ones are upsampled to the
            finest, whose stride is the output stride.
        level_weights: Relative weight of each level in the concatenation (equal by default);
            level ``l`` is scaled by ``sqrt(w_l / sum(w))`` so the result keeps unit norm.
        resize: ``None`` (default) runs on the image as given; an int or ``(H, W)`` squashes the image
            to that size first (``stride`` is then in resized pixels).
        device: ``"cpu"`` (default), ``"cuda"`` or ``"auto"``.
        batch_size: Images per forward pass.
        weights: Path to ``efficientnet-lite0-57934424.pth``; the embedded copy when ``None``.
    """

    name = "efficientnet-lite0"

    def __init__(
        self,
        levels: Sequence[str] = ("reduction_3", "reduction_4"),
        level_weights: Sequence[float] | None = None,
        resize: int | Sequence[int] | None = None,
        device: str = "cpu",
        batch_size: int = 16,
        weights: str | None = None,
    ):
        levels = [str(v) for v in ([levels] if isinstance(levels, str) else levels)]
        unknown = [v for v in levels if v not in _effnet.ENDPOINTS]
        if not levels or unknown:
            raise ConfigError(
                "encoders.dense.levels",
                f"a non-empty list among {list(_effnet.ENDPOINTS)}",
                got=levels,
            )
        if len(set(levels)) != len(levels):
            raise ConfigError("encoders.dense.levels", "distinct endpoint names", got=levels)
        ws = [1.0] * len(levels) if level_weights is None else [float(w) for w in level_weights]
        if len(ws) != len(levels) or any(w < 0 for w in ws) or sum(ws) <= 0:
            raise ConfigError(
                "encoders.dense.level_weights",
                f"{len(levels)} non-negative weights, not all zero",
                got=level_weights,
            )
        self.levels = sorted(levels, key=lambda v: list(_effnet.ENDPOINTS).index(v))
        total = sum(ws)
        weight_of = dict(zip(levels, ws, strict=True))
        self.level_scales = [math.sqrt(weight_of[v] / total) for v in self.levels]
        self.resize = (
            None
            if resize is None
            else ((int(resize),) * 2 if isinstance(resize, int) else tuple(int(s) for s in resize))
        )
        self.device = resolve_device(device)
        self.batch_size = int(batch_size)
        self.model = _effnet.load_effnet(self.device, weights)
        self.source = _effnet.weights_file(weights)
        self.stride = float(min(_effnet.ENDPOINTS[v][0] for v in self.levels))
        self.dim = int(sum(_effnet.ENDPOINTS[v][1] for v in self.levels))

    def features(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """Feature maps of ``images`` (see :meth:`DenseEncoder.features`)."""
        import torch

        imgs = check_images(images)
        if not imgs:
            return np.zeros((0, self.dim, 0, 0), dtype=np.float32)
        if self.resize is not None:
            imgs = [resize_image(im, self.resize, "squash") for im in imgs]
        same_size(imgs)
        out: list[np.ndarray] = []
        wanted = set(self.levels)
        with torch.inference_mode():
            for i in range(0, len(imgs), self.batch_size):
                x = to_tensor(imgs[i : i + self.batch_size], _effnet.MEAN_255, _effnet.STD_255,
                              scale=1.0, device=self.device)
                maps = _effnet.forward_endpoints(self.model, x, wanted)
                size = maps[self.levels[0]].shape[-2:]
                parts = []
                for lvl, scale in zip(self.levels, self.level_scales, strict=True):
                    f = maps[lvl]
                    if f.shape[-2:] != size:
                        f = torch.nn.functional.interpolate(
                            f.float(), size=size, mode="bilinear", align_corners=False
                        )
                    parts.append(_normalize_channels(f) * scale)
                out.append(_normalize_channels(torch.cat(parts, dim=1)).cpu().numpy())
        return np.concatenate(out, axis=0).astype(np.float32, copy=False)

    def describe(self) -> str:
        """One line for reports."""
        size = "native size" if self.resize is None else f"{self.resize[0]}x{self.resize[1]} squash"
        return (
            f"EfficientNet-Lite0 ImageNet endpoints {'+'.join(self.levels)}, {self.dim}-d at stride "
            f"{self.stride:g}, {size} (embedded default; stand-in for the released IMD's VGG19 features)"
        )


_DINO_HOW = (
    "download a DINOv2 checkpoint in Hugging Face format (e.g. facebook/dinov2-small or "
    "facebook/dinov2-base: config.json + model.safetensors) and set encoders.dense.path to that folder"
)


@register_dense_encoder("dinov2")
class DINOv2DenseEncoder(DenseEncoder):
    """DINOv2 patch tokens (``transformers`` ``AutoModel``, local folder only) as a feature map.

    Args:
        path: Folder of a DINOv2 model saved by ``save_pretrained`` (``config.json`` + weights).
        image_size: The shorter side is resized to about this many pixels (both sides rounded to
            multiples of the patch size); ``None`` keeps the input size, rounded the same way.
        layer: Hidden layer to read (``-1``: the last, after the final layer norm; others get the
            final layer norm too, as DINOv2's ``get_intermediate_layers(norm=True)``).
        device: ``"cpu"`` (default), ``"cuda"`` or ``"auto"``.
        batch_size: Images per forward pass.
    """

    name = "dinov2"

    def __init__(
        self,
        path: str | None = None,
        image_size: int | None = 224,
        layer: int = -1,
        device: str = "cpu",
        batch_size: int = 8,
    ):
        folder = require_path(path, "DINOv2 model folder", _DINO_HOW)
        if not (folder / "config.json").is_file():
            raise MissingWeightsError("DINOv2 config.json", folder / "config.json", _DINO_HOW)
        if not any(
            (folder / f).is_file()
            for f in ("model.safetensors", "pytorch_model.bin", "model.safetensors.index.json")
        ):
            raise MissingWeightsError(
                "DINOv2 weights (model.safetensors)", folder / "model.safetensors", _DINO_HOW
            )
        set_offline_env()
        import torch
        from transformers import AutoConfig, AutoModel

        config = AutoConfig.from_pretrained(str(folder), local_files_only=True)
        if not str(getattr(config, "model_type", "")).startswith("dinov2"):
            raise ConfigError(
                "encoders.dense.path", "a DINOv2 model folder (model_type dinov2*)", got=str(folder)
            )
        self.device = resolve_device(device)
        self.model = AutoModel.from_pretrained(
            str(folder), local_files_only=True, dtype=torch.float32
        )
        self.model.eval().requires_grad_(False).to(self.device)
        self.patch = int(config.patch_size)
        self.n_prefix = 1 + int(getattr(config, "num_register_tokens", 0) or 0)
        self.dim = int(config.hidden_size)
        self.stride = float(self.patch)
        self.image_size = None if image_size is None else int(image_size)
        self.layer = int(layer)
        self.batch_size = int(batch_size)
        self.source = str(folder)
        self.mean: tuple[float, ...] = IMAGENET_MEAN
        self.std: tuple[float, ...] = IMAGENET_STD
        pp = folder / "preprocessor_config.json"
        if pp.is_file():
            cfg = json.loads(pp.read_text())
            self.mean = tuple(float(v) for v in cfg.get("image_mean", self.mean))
            self.std = tuple(float(v) for v in cfg.get("image_std", self.std))

    def input_size(self, height: int, width: int) -> tuple[int, int]:
        """Network input ``(H, W)`` (multiples of the patch size) for an image of ``height`` x ``width``."""
        scale = 1.0 if self.image_size is None else self.image_size / min(height, width)
        p = self.patch
        return max(p, round(height * scale / p) * p), max(p, round(width * scale / p) * p)

    def features(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """Feature maps of ``images`` (see :meth:`DenseEncoder.features`)."""
        import torch

        imgs = check_images(images)
        if not imgs:
            return np.zeros((0, self.dim, 0, 0), dtype=np.float32)
        h0, w0 = same_size(imgs)
        th, tw = self.input_size(h0, w0)
        if (th, tw) != (h0, w0):
            imgs = [resize_image(im, (th, tw), "squash") for im in imgs]
        gh, gw = th // self.patch, tw // self.patch
        out: list[np.ndarray] = []
        with torch.inference_mode():
            for i in range(0, len(imgs), self.batch_size):
                x = to_tensor(imgs[i : i + self.batch_size], self.mean, self.std, device=self.device)
                if self.layer == -1:
                    tokens = self.model(pixel_values=x).last_hidden_state
                else:
                    hidden = self.model(pixel_values=x, output_hidden_states=True).hidden_states
                    tokens = self.model.layernorm(hidden[self.layer])
                patches = tokens[:, self.n_prefix :, :]
                fmap = patches.reshape(patches.shape[0], gh, gw, self.dim).permute(0, 3, 1, 2)
                out.append(_normalize_channels(fmap).cpu().numpy())
        return np.concatenate(out, axis=0).astype(np.float32, copy=False)

    def describe(self) -> str:
        """One line for reports."""
        size = "native size" if self.image_size is None else f"short side ~{self.image_size}px"
        layer = "last layer" if self.layer == -1 else f"layer {self.layer}"
        return f"DINOv2 patch tokens ({Path(self.source).name}), {self.dim}-d at stride {self.patch}, {size}, {layer}"
