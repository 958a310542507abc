"""Encoder registry: text, global image and dense (per-pixel) encoders chosen by name + settings.

Built-in names (``list_encoders()``):

- text: ``minilm`` (embedded all-MiniLM-L6-v2, default), ``sentence-transformers`` (local ``path``),
  ``wordllama`` (embedded, light);
- image: ``efficientnet-lite0`` (embedded, default; stand-in for CLIP), ``open_clip`` (local
  ``checkpoint``);
- dense: ``efficientnet-lite0`` (embedded, default), ``dinov2`` (local ``path``).

Example::

    from robmrag.encoders import build_text_encoder
    enc = build_text_encoder("minilm", device="cpu")
    vecs = enc.encode(["open the drawer"])          # (1, 384), unit rows

Heavy libraries (torch, transformers, open_clip) are imported when an encoder is built, not here.
"""

from __future__ import annotations

# Importing dense, image and text registers the built-in encoders (no heavy library is imported).
from . import dense, image, text  # noqa: F401
from ._open_clip_compat import import_open_clip
from .base import (
    DenseEncoder,
    ImageEncoder,
    MissingDependencyError,
    MissingWeightsError,
    TextEncoder,
    l2_normalize,
    set_offline_env,
)
from .dense import mask_to_grid
from .registry import (
    KINDS,
    accepted_kwargs,
    build_dense_encoder,
    build_encoder,
    build_from_config,
    build_image_encoder,
    build_text_encoder,
    get_factory,
    list_encoders,
    register_dense_encoder,
    register_image_encoder,
    register_text_encoder,
)

#: Registry names of the embedded defaults (weights inside installed packages).
DEFAULTS = {"text": "minilm", "image": "efficientnet-lite0", "dense": "efficientnet-lite0"}

__all__ = [
    "DEFAULTS",
    "KINDS",
    "DenseEncoder",
    "ImageEncoder",
    "MissingDependencyError",
    "MissingWeightsError",
    "TextEncoder",
    "accepted_kwargs",
    "build_dense_encoder",
    "build_encoder",
    "build_from_config",
    "build_image_encoder",
    "build_text_encoder",
    "get_factory",
    "import_open_clip",
    "l2_normalize",
    "list_encoders",
    "mask_to_grid",
    "register_dense_encoder",
    "register_image_encoder",
    "register_text_encoder",
    "set_offline_env",
]
