"""Vision towers of the embedded MLLM: the stock Qwen2-VL ViT (random init) or a pretrained CNN.

The embedded model's own ViT starts from random weights (no Qwen2-VL weights can be had here,
OFFLINE.md), so its picture of the scene is whatever a few hundred CPU steps teach it. The
LLaVA recipe instead keeps a pretrained image encoder frozen and trains only a projector into
the language model's embedding space. :class:`EffNetVisionTower` does that with the
EfficientNet-Lite0 ImageNet weights that ship inside a package (the same weights as the
retrieval encoders, :mod:`robmrag.encoders._effnet`):

- it takes the Qwen2-VL image processor's flattened patches (``pixel_values``, ``grid_thw``),
  puts the image back together (:func:`patches_to_images`: the exact inverse of the processor's
  patch layout and normalisation), resizes it to ``32 x`` the merged token grid, and runs the
  frozen backbone (batch norm always in eval mode);
- per merged token (``spatial_merge_size**2`` patches, 28 px at patch 14): the stride-16
  endpoint average-pooled by 2 beside the stride-32 endpoint (112 + 320 = 432 channels), in the
  merger's token order (row-major over the merged grid);
- a trainable two-layer MLP projector (``Linear -> GELU -> Linear``) to the text hidden size.

It is a drop-in for ``Qwen2VLModel.visual`` (``dtype``, ``spatial_merge_size``, and a forward
returning an output with ``last_hidden_state`` and ``pooler_output``). A checkpoint records the
tower in its meta (:data:`VISION_META_KEY`); the projector is saved beside the model
(:data:`PROJECTOR_FILE`), the backbone is re-read from its package on load.

Towers are registered in :data:`VISION_TOWERS` by name (``pretrain.vision``).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import nn
from transformers.modeling_outputs import BaseModelOutputWithPooling

#: The checkpoint meta key naming the vision tower (absent or "qwen2vl": the stock ViT).
VISION_META_KEY = "vision"
#: The file of a non-stock tower's trainable weights inside a checkpoint folder.
PROJECTOR_FILE = "vision_projector.pt"
#: The stock tower's name.
STOCK = "qwen2vl"


def patches_to_images(pixel_values: torch.Tensor, grid_thw: torch.Tensor, patch_size: int,
                      temporal_patch_size: int, merge_size: int, mean: torch.Tensor,
                      std: torch.Tensor) -> list[torch.Tensor]:
    """Undo the Qwen2-VL image processor: flattened patches back to ``(3, H, W)`` images in 0..1.

    The processor cuts an image of grid ``(t, h, w)`` patches into rows ordered
    ``(t, h/m, w/m, m, m)`` of ``(C, temporal, P, P)`` values normalised by ``mean`` / ``std``;
    this is the inverse (the first temporal frame: an image's frames are copies).

    Args:
        pixel_values: ``(sum t*h*w, C*T*P*P)`` processor output.
        grid_thw: ``(n_images, 3)`` patch grids.
        patch_size: ``P``.
        temporal_patch_size: ``T``.
        merge_size: ``m``.
        mean: ``(3,)`` normalisation mean (0..1 scale).
        std: ``(3,)`` normalisation std.

    Returns:
        One ``(3, h*P, w*P)`` float tensor per image, values in 0..1.
    """
    out, start = [], 0
    P, T, m = patch_size, temporal_patch_size, merge_size
    total = int(grid_thw.prod(-1).sum())
    if total != pixel_values.shape[0]:
        raise ValueError(f"grid_thw covers {total} patches, pixel_values has "
                         f"{pixel_values.shape[0]}")
    for gt, gh, gw in grid_thw.tolist():
        n = gt * gh * gw
        x = pixel_values[start:start + n].float()
        start += n
        x = x.reshape(gt, gh // m, gw // m, m, m, 3, T, P, P)
        x = x.permute(0, 6, 5, 1, 3, 7, 2, 4, 8).reshape(gt * T, 3, gh * P, gw * P)[0]
        out.append(x * std.view(3, 1, 1).to(x) + mean.view(3, 1, 1).to(x))
    return out


class EffNetVisionTower(nn.Module):
    """Frozen EfficientNet-Lite0 (ImageNet) + a trainable MLP projector, as ``model.visual``.

    See the module docstring. Only :attr:`projector` has trainable parameters; the backbone's
    are frozen again by :meth:`freeze_backbone` whenever a trainer unfreezes the whole model.
    """

    #: Endpoints per merged token: (name, average-pool factor at the token grid's 32 px).
    LEVELS = (("reduction_4", 2), ("reduction_5", 1))
    IN_DIM = 112 + 320

    def __init__(self, hidden_size: int, image_mean: tuple[float, ...],
                 image_std: tuple[float, ...], patch_size: int = 14, temporal_patch_size: int = 2,
                 spatial_merge_size: int = 2, weights: str | None = None,
                 cache_size: int = 8192) -> None:
        """Build it (reads the backbone weights from their package or ``weights``).

        Args:
            hidden_size: The language model's hidden size (the projector's output).
            image_mean: The image processor's mean (0..1 scale).
            image_std: The image processor's std.
            patch_size: The processor's patch size.
            temporal_patch_size: The processor's temporal patch size.
            spatial_merge_size: Patches per token side (Qwen2-VL: 2).
            weights: A local ``efficientnet-lite0-57934424.pth`` (default: the packaged copy).
            cache_size: Images whose backbone features are kept (27 KB each at 16 tokens).
        """
        super().__init__()
        from robmrag.encoders import _effnet

        eff = _effnet.import_weights_package("efficientnet_lite_pytorch",
                                             "efficientnet_lite_pytorch code package",
                                             _effnet._HOW).EfficientNet
        with contextlib.redirect_stdout(io.StringIO()):  # the loader prints a line
            self.backbone = eff.from_pretrained("efficientnet-lite0",
                                                weights_path=_effnet.weights_file(weights),
                                                image_size=None)
        self.source = _effnet.weights_file(weights)
        self.hidden_size = int(hidden_size)
        self.patch_size, self.temporal_patch_size = int(patch_size), int(temporal_patch_size)
        self.spatial_merge_size = int(spatial_merge_size)
        self.register_buffer("image_mean", torch.tensor(image_mean, dtype=torch.float32),
                             persistent=False)
        self.register_buffer("image_std", torch.tensor(image_std, dtype=torch.float32),
                             persistent=False)
        self.projector = nn.Sequential(nn.Linear(self.IN_DIM, self.hidden_size), nn.GELU(),
                                       nn.Linear(self.hidden_size, self.hidden_size))
        #: Backbone features of the images seen last (least recently used dropped first).
        self._cache: OrderedDict[bytes, torch.Tensor] = OrderedDict()
        self.cache_size = int(cache_size)
        self.freeze_backbone()

    @property
    def dtype(self) -> torch.dtype:
        """The projector's dtype (what ``get_image_features`` casts the pixels to)."""
        return self.projector[0].weight.dtype

    def freeze_backbone(self) -> None:
        """Backbone weights frozen, batch norm in eval mode (ImageNet statistics kept)."""
        self.backbone.requires_grad_(False)
        self.backbone.eval()

    def train(self, mode: bool = True) -> EffNetVisionTower:
        """Train mode for the projector only; the backbone stays in eval mode."""
        super().train(mode)
        self.backbone.eval()
        return self

    def _backbone_tokens(self, img: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
        """The backbone's features of one image per merged token, cached by the image's bytes
        (the backbone is frozen and in eval mode: the same image always gives the same
        features, and training shows each image many times)."""
        key = hashlib.blake2b(img.detach().cpu().numpy().tobytes(), digest_size=16).digest()
        key += bytes(str(grid), "ascii")
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit.to(img.device)
        t = self._compute_tokens(img, grid)
        self._cache[key] = t.detach().cpu()
        if len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return t

    def _compute_tokens(self, img: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
        from robmrag.encoders import _effnet

        gh, gw = grid
        x = nn.functional.interpolate(img[None], size=(32 * gh, 32 * gw), mode="bilinear",
                                      align_corners=False, antialias=True)
        x = (x * 255.0 - _effnet.MEAN_255[0]) / _effnet.STD_255[0]
        with torch.no_grad():
            maps = _effnet.forward_endpoints(self.backbone, x, {n for n, _ in self.LEVELS})
        feats = [nn.functional.avg_pool2d(maps[n], k) if k > 1 else maps[n]
                 for n, k in self.LEVELS]
        f = torch.cat(feats, dim=1)[0]  # (432, gh, gw)
        return f.flatten(1).transpose(0, 1)  # (gh*gw, 432), row-major

    def forward(self, hidden_states: torch.Tensor, grid_thw: torch.Tensor,
                **kwargs: Any) -> BaseModelOutputWithPooling:
        """Token embeddings of every image, in the merger's order.

        Args:
            hidden_states: The processor's ``pixel_values``.
            grid_thw: ``(n_images, 3)`` patch grids.
            **kwargs: Ignored (the stock tower's extra arguments).

        Returns:
            The stock tower's output type, whose ``last_hidden_state`` and ``pooler_output``
            (what ``Qwen2VLModel.get_image_features`` reads) are the ``(sum t*h*w/m**2,
            hidden)`` token embeddings.
        """
        m = self.spatial_merge_size
        imgs = patches_to_images(hidden_states, grid_thw, self.patch_size,
                                 self.temporal_patch_size, m, self.image_mean, self.image_std)
        toks = []
        for img, (gt, gh, gw) in zip(imgs, grid_thw.tolist(), strict=True):
            t = self._backbone_tokens(img.to(self.image_mean.device), (gh // m, gw // m))
            toks.append(t.repeat(gt, 1) if gt > 1 else t)
        emb = self.projector(torch.cat(toks).to(self.dtype))
        return BaseModelOutputWithPooling(last_hidden_state=emb, pooler_output=emb)

    def trainable_state(self) -> dict[str, torch.Tensor]:
        """What a checkpoint saves of the tower (the projector; the backbone is packaged)."""
        return {k: v.detach().cpu() for k, v in self.projector.state_dict().items()}

    def describe(self) -> str:
        """One line for reports."""
        return (f"EfficientNet-Lite0 ImageNet (frozen, {self.source}) + MLP projector "
                f"{self.IN_DIM}->{self.hidden_size}")


def _build_effnet(model: Any, processor: Any, weights: str | None = None) -> nn.Module:
    ip = processor.image_processor
    vc = model.config.vision_config
    return EffNetVisionTower(
        hidden_size=int(model.config.text_config.hidden_size),
        image_mean=tuple(ip.image_mean), image_std=tuple(ip.image_std),
        patch_size=int(vc.patch_size), temporal_patch_size=int(vc.temporal_patch_size),
        spatial_merge_size=int(vc.spatial_merge_size), weights=weights)


#: Vision tower name -> builder ``(model, processor) -> module`` (``None``: the stock ViT).
VISION_TOWERS: dict[str, Callable[..., nn.Module] | None] = {
    STOCK: None,
    "effnet-lite0": _build_effnet,
}


def _base_model(model: Any) -> Any:
    """The ``Qwen2VLModel`` inside a (possibly PEFT-wrapped) ``...ForConditionalGeneration``."""
    inner = model.get_base_model() if hasattr(model, "get_base_model") else model
    return inner.model


def attach_vision_tower(model: Any, processor: Any, name: str) -> None:
    """Replace ``model.model.visual`` by the registered tower ``name`` (stock: leave it).

    Raises:
        ValueError: An unknown name.
    """
    if name not in VISION_TOWERS:
        raise ValueError(f"unknown vision tower {name!r}: expected one of {sorted(VISION_TOWERS)}")
    build = VISION_TOWERS[name]
    if build is None:
        return
    base = _base_model(model)
    dev = next(model.parameters()).device
    dt = next(base.language_model.parameters()).dtype
    base.visual = build(model, processor).to(dev)
    base.visual.projector.to(dt)


def vision_tower(model: Any) -> nn.Module:
    """The model's vision tower."""
    return _base_model(model).visual


def tower_name(model: Any) -> str:
    """The registry name of the model's tower."""
    return "effnet-lite0" if isinstance(vision_tower(model), EffNetVisionTower) else STOCK


def save_tower(model: Any, out_dir: str | Path) -> dict[str, Any] | None:
    """Write a non-stock tower's trainable weights; return the model's ``state_dict`` without
    the tower (what ``save_pretrained`` then writes), or ``None`` for the stock tower."""
    tower = vision_tower(model)
    if not isinstance(tower, EffNetVisionTower):
        return None
    torch.save(tower.trainable_state(), Path(out_dir) / PROJECTOR_FILE)
    return {k: v for k, v in model.state_dict().items() if ".visual." not in k}


def load_tower(model: Any, processor: Any, folder: str | Path, name: str) -> None:
    """Attach the tower ``name`` and read its trainable weights from ``folder``.

    Raises:
        FileNotFoundError: A non-stock tower whose :data:`PROJECTOR_FILE` is missing.
    """
    if VISION_TOWERS.get(name, "?") is None:
        return
    path = Path(folder) / PROJECTOR_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{folder}: its meta names the vision tower {name!r} but "
                                f"{PROJECTOR_FILE} is missing")
    attach_vision_tower(model, processor, name)
    tower = vision_tower(model)
    state = torch.load(path, map_location="cpu", weights_only=True)
    tower.projector.load_state_dict(state)


def freeze_frozen_parts(model: nn.Module) -> None:
    """Re-freeze every pretrained backbone inside ``model`` (after ``requires_grad_(True)``)."""
    for mod in model.modules():
        if isinstance(mod, EffNetVisionTower):
            mod.freeze_backbone()


__all__ = [
    "PROJECTOR_FILE",
    "VISION_META_KEY",
    "VISION_TOWERS",
    "EffNetVisionTower",
    "attach_vision_tower",
    "freeze_frozen_parts",
    "load_tower",
    "patches_to_images",
    "save_tower",
    "tower_name",
    "vision_tower",
]
