"""An in-memory, KnowledgeBase-like object for tests and benchmarks (no files, no encoders run).

:class:`SyntheticKB` exposes what :class:`robmrag.retrieval.Retriever` uses of a
:class:`robmrag.kb.KnowledgeBase`: ``records``, ``features(name)``, ``features_info``,
``image(record, kind)`` and ``check_encoders``. :func:`random_kb` fills one with random unit
features of the real shapes (MiniLM 384-d text, EfficientNet-Lite0 1280-d image,
152x42x42 dense maps at stride 8 for 336x336 images) for timing at any size; dense maps are served
lazily from a small pool so that 20,000 records do not need 10 GB.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from robmrag.kb.schema import KBRecord


def make_record(record_id: str, source: str, category: str, object_name: str,
                instruction: str, semantic: str = "", has_3d: bool | None = None,
                has_mask: bool | None = None, size: int = 336) -> KBRecord:
    """A :class:`KBRecord` with plausible values (3D pull and mask for ``source == "sim"``)."""
    sim = source == "sim"
    has_3d = sim if has_3d is None else has_3d
    has_mask = sim if has_mask is None else has_mask
    images = {"obs": f"{record_id}__obs.png", "ctc": f"{record_id}__ctc.png"}
    if has_mask:
        images["mask"] = f"{record_id}__mask.png"
    return KBRecord(
        record_id=record_id, source=source, standin=source.endswith("-standin"),
        category=category, object_name=object_name, instance_id=record_id.split("/")[-1],
        instruction=instruction, semantic=semantic, height=size, width=size,
        contact_px=(size // 2, size // 2), arrow=(0.0, 1.0), arrow_len_px=20.0, images=images,
        meta={}, up_cam=(1.0, 0.0, 0.0) if has_3d else None,
        forward_cam=(0.0, 0.0, 1.0) if has_3d else None,
    )


class SyntheticKB:
    """A KnowledgeBase-like object held in memory.

    Args:
        records: The records.
        features: ``name -> array`` aligned with ``records`` (``dense_obs`` may be any object
            indexable by an int row).
        images: ``(record, kind) -> array`` (``mask``: HxW bool, else HxWx3 uint8).
        dense_grid: ``(h, w)`` of the dense maps.
        feature_size: Image side the dense maps were computed at.
        encoders: What ``features_info["encoders"]`` says (informative only).
    """

    def __init__(self, records: Sequence[KBRecord], features: dict[str, Any],
                 images: Callable[[KBRecord, str], np.ndarray], dense_grid: tuple[int, int],
                 feature_size: int = 336, encoders: dict | None = None) -> None:
        """Build it (see the class docstring)."""
        self.records = list(records)
        self._features = features
        self._images = images
        self.features_info = {
            "dense": {"grid": list(dense_grid), "feature_size": feature_size, "stride":
                      feature_size / dense_grid[0]},
            "arrays": {k: {"shape": list(getattr(v, "shape", ()))} for k, v in features.items()},
            "encoders": encoders or {},
        }
        self.checked_with: Any = None

    def __len__(self) -> int:
        """Number of items."""
        return len(self.records)

    def __iter__(self) -> Any:
        """Iterate over the records."""
        return iter(self.records)

    def features(self, name: str, mmap: bool = True) -> Any:
        """The feature array ``name`` (rows aligned with ``records``)."""
        return self._features[name]

    def image(self, record: KBRecord, kind: str = "obs") -> np.ndarray:
        """The record's ``kind`` image."""
        return self._images(record, kind)

    def check_encoders(self, encoders: Any) -> None:
        """Accept any encoders (the features are synthetic); remembers what was passed."""
        self.checked_with = encoders


class _DensePool:
    """``arr[i]`` -> one of ``pool`` fixed random unit maps (lazy, 20k rows without 10 GB)."""

    def __init__(self, n: int, shape: tuple[int, int, int], pool: int, seed: int) -> None:
        """Build it (see the class docstring)."""
        rng = np.random.default_rng(seed)
        maps = rng.standard_normal((pool, *shape)).astype(np.float32)
        maps /= np.linalg.norm(maps, axis=1, keepdims=True)
        self.maps = maps.astype(np.float16)
        self.shape = (n, *shape)

    def __len__(self) -> int:
        """Number of items."""
        return self.shape[0]

    def __getitem__(self, i: int) -> np.ndarray:
        """Row ``i``."""
        return self.maps[int(i) % len(self.maps)]


def _unit(rng: np.random.Generator, n: int, d: int) -> np.ndarray:
    x = rng.standard_normal((n, d)).astype(np.float32)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def disc_mask(size: int, center: tuple[int, int], radius: int) -> np.ndarray:
    """A boolean disc (a synthetic instance mask)."""
    yy, xx = np.mgrid[0:size, 0:size]
    return (yy - center[0]) ** 2 + (xx - center[1]) ** 2 <= radius ** 2


def random_kb(n: int, seed: int = 0, external_fraction: float = 0.1, text_dim: int = 384,
              image_dim: int = 1280, dense_shape: tuple[int, int, int] = (152, 42, 42),
              size: int = 336, dense_pool: int = 64) -> SyntheticKB:
    """A KB of ``n`` records with random unit features of the real shapes (benchmarks).

    Simulation records are spread over the 20 seen categories (object name = canonical name,
    instructions from the project's templates); ``external_fraction`` of the records are 2D-only
    stand-ins of all 30 categories. Masks are discs; images are flat grey with a darker disc.

    Args:
        n: Records.
        seed: Seed.
        external_fraction: Share of 2D-only records.
        text_dim: Text embedding size.
        image_dim: Global image feature size.
        dense_shape: ``(C, h, w)`` of the dense maps.
        size: Image side.
        dense_pool: Distinct random dense maps served (row ``i`` gets map ``i % pool``).
    """
    from robmrag.assets import all_categories
    from robmrag.assets.instructions import make_instruction

    rng = np.random.default_rng(seed)
    cats = list(all_categories())
    seen = [c for c in cats if c.split == "seen"]
    n_ext = int(round(n * external_fraction))
    recs = []
    for i in range(n):
        ext = i >= n - n_ext
        cat = cats[i % len(cats)] if ext else seen[i % len(seen)]
        src = ("robotic-standin", "internet-standin")[i % 2] if ext else "sim"
        part = cat.parts[i % len(cat.parts)]
        recs.append(make_record(f"{src}/{cat.name}/x{i:06d}", src, cat.name, cat.names[0],
                                make_instruction(cat.name, part, rng), part, size=size))
    centers = rng.integers(size // 3, 2 * size // 3, (n, 2))

    def images(rec: KBRecord, kind: str) -> np.ndarray:
        i = int(rec.record_id.rsplit("x", 1)[1])
        m = disc_mask(size, (int(centers[i, 0]), int(centers[i, 1])), size // 5)
        if kind == "mask":
            return m
        img = np.full((size, size, 3), 200, np.uint8)
        img[m] = 60
        return img

    feats = {
        "text_instruction": _unit(rng, n, text_dim),
        "text_object": _unit(rng, n, text_dim),
        "image_obs": _unit(rng, n, image_dim),
        "image_ctc": _unit(rng, n, image_dim),
        "dense_obs": _DensePool(n, dense_shape, dense_pool, seed + 1),
    }
    return SyntheticKB(recs, feats, images, dense_shape[1:], size,
                       encoders={"note": json.dumps("random features")})
