"""Import ``open_clip`` where torchvision cannot be imported.

Why: torchvision from PyPI does not load beside the project's CPU torch ("operator torchvision::nms
does not exist") and breaks ``transformers`` when present, so the project's set-up removes it. But
``open_clip/__init__.py`` imports, at import time, exactly these torchvision symbols (open_clip 4.3):

- ``torchvision.ops.misc.FrozenBatchNorm2d`` (``layers.py``, ``utils.py``): a base class of
  ``FrozenBatchNorm2dFp32``; only *instantiated* when freezing the BatchNorms of a ResNet tower
  (``lock_image_tower`` / ``freeze_batch_norm_2d``), never at inference.
- ``torchvision.transforms`` ``Normalize, Compose, RandomResizedCrop, InterpolationMode, ToTensor,
  Resize, CenterCrop, ColorJitter, Grayscale`` and ``torchvision.transforms.functional``
  (``transform.py``): the preprocessing pipelines. At import, only ``InterpolationMode.BICUBIC`` is
  read (a default argument) and ``ToTensor`` is subclassed.

Model building (``create_model``), checkpoint loading and ``encode_image`` use none of them. So, when
the real torchvision cannot be imported, :func:`import_open_clip` imports open_clip with minimal
stand-ins placed in ``sys.modules`` *only for the duration of that import*, then removes them:

- ``FrozenBatchNorm2d`` is torchvision's own code (checked against torchvision 0.28.0's
  ``ops/misc.py``: same buffers, state-dict handling and arithmetic), so even a frozen ResNet tower
  computes the same thing;
- every transform class raises :class:`TorchvisionUnavailableError` when *used*: the encoders never
  use open_clip's transforms; they preprocess with :mod:`robmrag.encoders.preprocess`, which
  reproduces open_clip's eval transform (resize shortest edge, centre crop, mean/std).

Afterwards ``import torchvision`` still fails and ``transformers.utils.is_torchvision_available()``
is still ``False`` (the libraries that probe for torchvision are imported before the stand-ins go in).
If a working torchvision is installed, open_clip is imported normally and nothing is stubbed.
"""

from __future__ import annotations

import enum
import importlib
import importlib.util
import sys
import threading
import types
from typing import Any

from robmrag.errors import RobMRAGError

_STUB_NAMES = (
    "torchvision",
    "torchvision.ops",
    "torchvision.ops.misc",
    "torchvision.transforms",
    "torchvision.transforms.functional",
)
_LOCK = threading.Lock()
#: How open_clip was imported: "torchvision" (real) or "stubbed" (see module docstring); None if not yet.
IMPORT_MODE: str | None = None


class TorchvisionUnavailableError(RobMRAGError, ImportError):
    """An open_clip feature that needs torchvision was used while torchvision cannot be imported."""


_WHY = (
    "torchvision cannot be imported beside this torch build, so open_clip was imported with "
    "stand-ins for its torchvision transforms; use robmrag.encoders.preprocess (what the open_clip "
    "image encoder does), or install a torch/torchvision pair that import together "
    "(on this x86_64 image: pip install torch==2.14.1 torchvision==0.29.1, a CUDA build of ~5.5 GB; "
    "PyPI's torchvision does not load beside the torch 2.13.0 CPU file)"
)


def _unavailable(name: str) -> type:
    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
        raise TorchvisionUnavailableError(f"torchvision.transforms.{name}: {_WHY}")

    return type(name, (), {"__init__": __init__, "__module__": "torchvision.transforms"})


def _make_stubs() -> dict[str, types.ModuleType]:
    import torch
    from torch import nn

    class FrozenBatchNorm2d(nn.Module):
        """BatchNorm2d with fixed statistics and affine parameters (as in torchvision.ops.misc)."""

        weight: torch.Tensor
        bias: torch.Tensor
        running_mean: torch.Tensor
        running_var: torch.Tensor

        def __init__(self, num_features: int, eps: float = 1e-5):
            super().__init__()
            self.eps = eps
            self.register_buffer("weight", torch.ones(num_features))
            self.register_buffer("bias", torch.zeros(num_features))
            self.register_buffer("running_mean", torch.zeros(num_features))
            self.register_buffer("running_var", torch.ones(num_features))

        def _load_from_state_dict(
            self,
            state_dict: dict[str, Any],
            prefix: str,
            local_metadata: dict[str, Any],
            strict: bool,
            missing_keys: list[str],
            unexpected_keys: list[str],
            error_msgs: list[str],
        ) -> None:
            num_batches_tracked_key = prefix + "num_batches_tracked"
            if num_batches_tracked_key in state_dict:
                del state_dict[num_batches_tracked_key]
            super()._load_from_state_dict(
                state_dict,
                prefix,
                local_metadata,
                strict,
                missing_keys,
                unexpected_keys,
                error_msgs,
            )

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            w = self.weight.reshape(1, -1, 1, 1)
            b = self.bias.reshape(1, -1, 1, 1)
            rv = self.running_var.reshape(1, -1, 1, 1)
            rm = self.running_mean.reshape(1, -1, 1, 1)
            scale = w * (rv + self.eps).rsqrt()
            bias = b - rm * scale
            return x * scale + bias

        def __repr__(self) -> str:
            return f"{type(self).__name__}({self.weight.shape[0]}, eps={self.eps})"

    FrozenBatchNorm2d.__module__ = "torchvision.ops.misc"

    class InterpolationMode(enum.Enum):
        NEAREST = "nearest"
        NEAREST_EXACT = "nearest-exact"
        BILINEAR = "bilinear"
        BICUBIC = "bicubic"
        BOX = "box"
        HAMMING = "hamming"
        LANCZOS = "lanczos"

    def _module(name: str) -> types.ModuleType:
        mod = types.ModuleType(name, f"robmrag stand-in for {name} (torchvision is not importable)")
        mod.__robmrag_stub__ = True  # type: ignore[attr-defined]
        return mod

    tv, ops, misc = (
        _module("torchvision"),
        _module("torchvision.ops"),
        _module("torchvision.ops.misc"),
    )
    tr, fn = _module("torchvision.transforms"), _module("torchvision.transforms.functional")
    misc.FrozenBatchNorm2d = FrozenBatchNorm2d  # type: ignore[attr-defined]
    ops.misc = misc  # type: ignore[attr-defined]
    tv.ops = ops  # type: ignore[attr-defined]
    tr.InterpolationMode = InterpolationMode  # type: ignore[attr-defined]
    for name in (
        "Normalize",
        "Compose",
        "RandomResizedCrop",
        "ToTensor",
        "Resize",
        "CenterCrop",
        "ColorJitter",
        "Grayscale",
    ):
        setattr(tr, name, _unavailable(name))

    def _fn_getattr(name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        raise TorchvisionUnavailableError(f"torchvision.transforms.functional.{name}: {_WHY}")

    setattr(fn, "__getattr__", _fn_getattr)  # noqa: B010  (module-level __getattr__, PEP 562)
    tr.functional = fn  # type: ignore[attr-defined]
    tv.transforms = tr  # type: ignore[attr-defined]
    return {
        "torchvision": tv,
        "torchvision.ops": ops,
        "torchvision.ops.misc": misc,
        "torchvision.transforms": tr,
        "torchvision.transforms.functional": fn,
    }


def _torchvision_importable() -> bool:
    try:
        importlib.import_module("torchvision")
    except Exception:  # ModuleNotFoundError, or RuntimeError from a mismatched build
        for name in [m for m in sys.modules if m == "torchvision" or m.startswith("torchvision.")]:
            mod = sys.modules.get(name)
            if mod is not None and not getattr(mod, "__robmrag_stub__", False):
                # leave no half-imported real torchvision behind
                sys.modules.pop(name, None)
        return False
    return True


def import_open_clip() -> types.ModuleType:
    """Import and return ``open_clip``, with torchvision stand-ins if torchvision cannot be imported.

    Returns:
        The ``open_clip`` module.

    Raises:
        ImportError: open_clip itself is not installed (``pip install open-clip-torch``).
    """
    global IMPORT_MODE
    with _LOCK:
        mod = sys.modules.get("open_clip")
        if mod is not None:
            IMPORT_MODE = IMPORT_MODE or "preimported"
            return mod
        if importlib.util.find_spec("open_clip") is None:
            raise ImportError("open_clip is not installed: pip install 'open-clip-torch>=2.24'")
        if _torchvision_importable():
            mod = importlib.import_module("open_clip")
            IMPORT_MODE = "torchvision"
            return mod

        # Import first what probes for torchvision, so that it sees the truth (absent).
        try:
            import transformers
            import transformers.modeling_outputs  # noqa: F401
            from transformers import AutoConfig, AutoModel, PretrainedConfig  # noqa: F401

            del transformers
        except ImportError:
            pass
        try:
            import timm  # noqa: F401

            timm_ok = True
        except (
            Exception
        ):  # timm imports torchvision too: without it, open_clip goes on without timm
            timm_ok = False

        saved = {name: sys.modules.get(name) for name in (*_STUB_NAMES, "timm")}
        sys.modules.update(_make_stubs())
        if not timm_ok:
            sys.modules["timm"] = None  # type: ignore[assignment]  # makes `import timm` raise ImportError
        try:
            mod = importlib.import_module("open_clip")
        finally:
            for name, old in saved.items():
                if old is None:
                    sys.modules.pop(name, None)
                else:
                    sys.modules[name] = old
        IMPORT_MODE = "stubbed"
        return mod
