"""Interfaces shared by the encoders, and the small helpers they all use.

Three kinds of encoder exist:

- :class:`TextEncoder`: ``encode(list[str]) -> (N, D)`` float32, rows L2-normalised.
- :class:`ImageEncoder`: ``encode(list[HxWx3 uint8]) -> (N, D)`` float32, rows L2-normalised.
- :class:`DenseEncoder`: ``features(list[HxWx3 uint8]) -> (N, C, h, w)`` float32,
  L2-normalised along ``C`` at every location, with ``stride`` input pixels per cell.

Every encoder is built from weights that lie on the local disk (or inside an installed package);
nothing here reaches the network.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robmrag.errors import RobMRAGError

#: Environment variables that keep the Hugging Face libraries from reaching a hub.
OFFLINE_ENV = {
    "HF_HUB_OFFLINE": "1",
    "TRANSFORMERS_OFFLINE": "1",
    "HF_DATASETS_OFFLINE": "1",
    "HF_HUB_DISABLE_TELEMETRY": "1",
}


class MissingWeightsError(RobMRAGError, FileNotFoundError):
    """Weights an encoder needs are not on the local disk.

    The message says what was looked for, where, what to download and which setting to point at it.
    """

    def __init__(self, what: str, path: str | os.PathLike[str] | None, how: str):
        self.what, self.path, self.how = what, None if path is None else str(path), how
        where = "not set (no path given)" if path is None else f"not found at {path}"
        super().__init__(f"{what} {where}: {how}")


class MissingDependencyError(RobMRAGError, ImportError):
    """A package that holds or loads weights is installed but cannot be imported: one of its own
    dependencies is missing (the message names it)."""


def import_weights_package(module: str, what: str, how: str) -> Any:
    """Import ``module`` (a package holding or loading an encoder's weights), or explain why not.

    Raises:
        MissingWeightsError: ``module`` itself is not installed (``how`` says what to do).
        MissingDependencyError: ``module`` is installed but a package it imports is not.
    """
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        missing = getattr(exc, "name", None)
        if missing is None or missing == module or module.startswith(missing + "."):
            raise MissingWeightsError(what, None, how) from exc
        raise MissingDependencyError(
            f"{what}: {module} is installed but cannot be imported because its dependency "
            f"{missing!r} is missing ({exc}); pip install {missing.split('.')[0]}"
        ) from exc


def set_offline_env() -> None:
    """Make the Hugging Face libraries work offline (never overrides a value the user set).

    ``huggingface_hub`` reads these variables when it is first imported, so this is called before
    any loading code imports it; the loaders also pass ``local_files_only=True`` where they can.
    """
    for key, value in OFFLINE_ENV.items():
        os.environ.setdefault(key, value)


def resolve_device(device: str | None) -> str:
    """Turn a device setting into a torch device string.

    Args:
        device: ``"cpu"`` (or ``None``), ``"cuda"``/``"cuda:N"``, or ``"auto"`` (CUDA when available).

    Returns:
        The device string to hand to torch.

    Raises:
        robmrag.errors.ConfigError: ``"cuda"`` was asked for but no CUDA device is present.
    """
    import torch

    from robmrag.errors import ConfigError

    if device is None or device == "cpu":
        return "cpu"
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(
            "encoders.*.device", "'cpu' or 'auto' on a machine without CUDA", got=device
        )
    return device


def l2_normalize(x: np.ndarray, axis: int = -1, eps: float = 1e-12) -> np.ndarray:
    """Divide ``x`` by its L2 norm along ``axis`` (zero vectors stay zero).

    Args:
        x: Array to normalise.
        axis: Axis holding the vector components.
        eps: Smallest norm divided by.

    Returns:
        A float32 array of the same shape.
    """
    x = np.asarray(x, dtype=np.float32)
    norm = np.linalg.norm(x, axis=axis, keepdims=True)
    return (x / np.maximum(norm, eps)).astype(np.float32, copy=False)


def check_images(images: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Validate a batch of RGB images.

    Args:
        images: HxWx3 uint8 arrays (HxW grey and HxWx4 RGBA are converted).

    Returns:
        The images as contiguous HxWx3 uint8 arrays.

    Raises:
        ValueError: An image has another shape or dtype.
    """
    out: list[np.ndarray] = []
    for i, img in enumerate(images):
        a = np.asarray(img)
        if a.ndim == 2:
            a = np.repeat(a[:, :, None], 3, axis=2)
        if a.ndim != 3 or a.shape[2] not in (3, 4):
            raise ValueError(f"image {i}: expected an HxWx3 array, got shape {a.shape}")
        if a.shape[2] == 4:
            a = a[:, :, :3]
        if a.dtype != np.uint8:
            raise ValueError(f"image {i}: expected dtype uint8, got {a.dtype}")
        out.append(np.ascontiguousarray(a))
    return out


def require_path(path: str | os.PathLike[str] | None, what: str, how: str) -> Path:
    """Return ``path`` as a :class:`Path` if it exists, else raise :class:`MissingWeightsError`.

    Args:
        path: The configured location.
        what: What is looked for (e.g. ``"open_clip checkpoint"``).
        how: What to download and which setting to point at it.

    Returns:
        The existing path, with ``~`` expanded.
    """
    if path is None or str(path) == "":
        raise MissingWeightsError(what, None, how)
    p = Path(path).expanduser()
    if not p.exists():
        raise MissingWeightsError(what, p, how)
    return p


class _Encoder(ABC):
    """What every encoder exposes for reports."""

    #: Registry name of the encoder (e.g. ``"minilm"``).
    name: str = ""
    #: Output dimension (``D`` or ``C``).
    dim: int = 0
    #: Torch device string the model runs on (``"cpu"`` for numpy-only encoders).
    device: str = "cpu"

    @abstractmethod
    def describe(self) -> str:
        """One line for reports naming the backend and where its weights came from."""

    def info(self) -> dict[str, Any]:
        """Name, dimension, device and description as a plain dict (for run metadata)."""
        return {
            "name": self.name,
            "dim": self.dim,
            "device": self.device,
            "describe": self.describe(),
        }

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, dim={self.dim}, device={self.device!r})"


class TextEncoder(_Encoder):
    """Embeds texts as unit vectors."""

    @abstractmethod
    def encode(self, texts: Sequence[str]) -> np.ndarray:
        """Embed ``texts``.

        Args:
            texts: The strings to embed.

        Returns:
            ``(N, dim)`` float32, each row of unit L2 norm.
        """


class ImageEncoder(_Encoder):
    """Embeds whole images as unit vectors."""

    @abstractmethod
    def encode(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """Embed ``images``.

        Args:
            images: HxWx3 uint8 RGB arrays (sizes may differ).

        Returns:
            ``(N, dim)`` float32, each row of unit L2 norm.
        """


class DenseEncoder(_Encoder):
    """Gives a feature map per image, for matching at pixel level (Instance Matching Distance)."""

    #: Input pixels per feature cell (approximately, where the image is resized first).
    stride: float = 1.0

    @abstractmethod
    def features(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """Feature maps of ``images``.

        Args:
            images: HxWx3 uint8 RGB arrays, all of the same size.

        Returns:
            ``(N, dim, h, w)`` float32, unit L2 norm along ``dim`` at every location.
        """


def same_size(images: Sequence[np.ndarray]) -> tuple[int, int]:
    """Return the common ``(H, W)`` of ``images``.

    Raises:
        ValueError: The batch is empty of size information or sizes differ.
    """
    sizes = {tuple(int(s) for s in img.shape[:2]) for img in images}
    if len(sizes) != 1:
        raise ValueError(
            f"dense features need images of one size per call, got sizes {sorted(sizes)}"
        )
    ((h, w),) = sizes
    return h, w
