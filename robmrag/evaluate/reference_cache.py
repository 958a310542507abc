"""A content-addressed cache of the retrieved, refined reference of an observation.

Retrieval and refinement do not depend on the generator, its checkpoint, its adapter or the
training seed. Every trained setting runs once per seed, and several Table 2 rows and sweep points
share their retrieval and refinement settings, so without a cache the same reference is retrieved
and re-rendered up to a dozen times per episode; with it, once. Refinement is most of a query's
cost on a CPU (about 1 s of 1.5 s at K = 6 on 2 cores).

What is cached (:class:`CachedReference`): the reference record's id, the contact pixel and
camera-frame directions after refinement, the refined image when a rotated view was chosen (else
the KB image is read again), and the row fields retrieval and refinement write (their timings are
those of the run that computed them; rows say ``reference_cache: hit``).

The key (:func:`context_key` + :func:`entry_key`) covers every input: the observation's bytes
(RGB and instance mask), the instruction, the effective retrieval and refinement settings, the
encoders, the KB index and the source of the code that computes it (the packages of
:data:`robmrag.evaluate.runner.EVALUATION_CODE`). Any change misses and recomputes, so a cached
row equals a computed one (``tests/unit/test_reference_cache.py``). Entries are written
atomically (temporary file + rename), so concurrent workers and a crash mid-write leave either
a whole entry or none. The cache lives in ``<data_dir>/cache/references`` (not a DVC output:
deleting it only costs time); ``evaluate.reference_cache: false`` turns it off.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: The row fields of retrieval and refinement that a cache entry restores.
ROW_FIELDS = ("priority", "reference_id", "reference_source", "needs_refinement",
              "retrieval_decision", "retrieval_ms", "retrieval_parts_ms", "reference_category",
              "directions", "refined_view", "imd_original", "imd_best", "refine_ms",
              "refine_parts_ms", "refine_note", "refine_total_ms")


@dataclass
class CachedReference:
    """What the generator is given besides the observation: the (refined) reference.

    Attributes:
        reference_id: The KB record retrieved, or ``None`` (no reference).
        contact_px: The reference contact ``(row, col)`` after refinement.
        up: Camera-frame up direction after refinement (or lifted from a 2D arrow).
        fwd: Camera-frame forward direction after refinement.
        image: The refined view when refinement chose a rotated one, else ``None`` (the KB's).
        info: The row fields of :data:`ROW_FIELDS` that retrieval and refinement set.
    """

    reference_id: str | None
    contact_px: tuple[float, float] | None = None
    up: tuple[float, float, float] | None = None
    fwd: tuple[float, float, float] | None = None
    image: np.ndarray | None = None
    info: dict = field(default_factory=dict)


def context_key(payload: dict, code: tuple[str, ...]) -> str:
    """The part of the key shared by every query of one method: settings, KB index, code."""
    from robmrag.runlog import fingerprint

    return fingerprint(payload, code)


def entry_key(context: str, instruction: str, rgb: np.ndarray, mask: np.ndarray) -> str:
    """The key of one query: the context and the observation's bytes."""
    h = hashlib.sha256(context.encode())
    h.update(instruction.encode())
    for a in (rgb, mask):
        a = np.ascontiguousarray(a)
        h.update(str((a.shape, a.dtype.str)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:32]


class ReferenceCache:
    """Entries ``<root>/<key[:2]>/<key>.npz`` of :class:`CachedReference`.

    Args:
        root: The cache folder (created on the first write).
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.hits = 0
        self.misses = 0

    def _path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.npz"

    def get(self, key: str) -> CachedReference | None:
        """The entry of ``key``, or ``None`` (missing or unreadable: recompute)."""
        path = self._path(key)
        if not path.exists():
            self.misses += 1
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                image = z["image"] if "image" in z.files else None
        except (OSError, ValueError, KeyError):
            self.misses += 1
            return None
        self.hits += 1

        def tup(v: Any) -> Any:
            return None if v is None else tuple(float(x) for x in v)

        return CachedReference(reference_id=meta["reference_id"], contact_px=tup(meta["contact_px"]),
                            up=tup(meta["up"]), fwd=tup(meta["fwd"]), image=image,
                            info=meta["info"])

    def put(self, key: str, c: CachedReference) -> None:
        """Write the entry of ``key`` atomically."""
        from robmrag.runlog import json_default

        path = self._path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"reference_id": c.reference_id,
                "contact_px": None if c.contact_px is None else [float(x) for x in c.contact_px],
                "up": None if c.up is None else [float(x) for x in c.up],
                "fwd": None if c.fwd is None else [float(x) for x in c.fwd],
                "info": {k: c.info[k] for k in ROW_FIELDS if k in c.info}}
        arrays: dict[str, Any] = {"meta": np.asarray(json.dumps(meta, default=json_default))}
        if c.image is not None:
            arrays["image"] = np.asarray(c.image)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
