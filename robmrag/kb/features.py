"""Encoder features of every KB record, stored once so that queries never re-encode the KB.

Arrays in ``<kb>/features/`` (row ``i`` = row ``i`` of ``index.parquet``):

- ``text_instruction.npy``: (N, D_text) float32, the instruction ``I_e`` (dense text retrieval);
- ``text_object.npy``: (N, D_text) float32, the object name (e.g. "cabinet");
- ``image_obs.npy`` / ``image_ctc.npy``: (N, D_img) float32, global features of the observation
  image and of the contact frame ``F_ctc`` (the paper's visual filter compares the query with
  ``F_ctc``; the observation is the clean view);
- ``dense_obs.npy``: (N, C, h, w) (``kb.dense_dtype``), dense features of the observation image
  at the encoder's stride, computed on images squashed to ``kb.feature_size`` when their size
  differs (real external images), so that every map has the grid of a 336x336 observation.

``features.json`` records the encoder settings (``params.yaml`` ``encoders`` section), their
``describe()`` lines and dimensions, the dense stride and grid, the number of records and a hash
of their ids. :func:`check_encoders` compares it with the current params and raises
:class:`KBFeatureMismatch`, naming the kind and both settings.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from robmrag.errors import RobMRAGError
from robmrag.volatile import write_json_with_timings

FEATURES_FILE = "features.json"
FEATURES_VERSION = 1
ARRAYS = ("text_instruction", "text_object", "image_obs", "image_ctc", "dense_obs")


class KBFeatureMismatch(RobMRAGError, ValueError):
    """The stored features do not match the KB or the configured encoders."""


def ids_hash(record_ids: Sequence[str]) -> str:
    """SHA-256 (16 hex) of the record ids in order."""
    return hashlib.sha256("\n".join(record_ids).encode()).hexdigest()[:16]


def read_features_info(kb_dir: str | Path, n_records: int | None = None,
                       record_ids: Sequence[str] | None = None) -> dict:
    """Read ``features.json`` and check that it belongs to this index.

    Raises:
        FileNotFoundError: No features yet.
        KBFeatureMismatch: Computed for other records (the index changed since).
    """
    p = Path(kb_dir) / FEATURES_FILE
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no stored features; run the kb stage "
                                "(python -m robmrag.nb kb) to compute them")
    info = json.loads(p.read_text())
    if info.get("version") != FEATURES_VERSION:
        raise KBFeatureMismatch(f"{p}: features format version {info.get('version')}, this "
                                f"robmrag reads {FEATURES_VERSION}; rerun the kb stage")
    if n_records is not None and info.get("n_records") != n_records:
        raise KBFeatureMismatch(f"{p}: features of {info.get('n_records')} records, the index "
                                f"has {n_records}; rerun the kb stage")
    if record_ids is not None and info.get("record_ids_sha256") != ids_hash(record_ids):
        raise KBFeatureMismatch(f"{p}: features of other records than index.parquet's (ids "
                                "hash differs); rerun the kb stage")
    return info


def check_encoders(info: dict, encoders: Any, where: str | Path = "KB") -> None:
    """Raise if ``info`` (``features.json``) was computed with other encoder settings.

    Args:
        info: Parsed ``features.json``.
        encoders: An :class:`~robmrag.kb.config.EncodersConfig` or a ``{kind: settings}`` dict.
        where: The KB folder, for the message.

    Raises:
        KBFeatureMismatch: ``encoders.<kind>`` differs (both settings named).
    """
    want = encoders.as_dict() if hasattr(encoders, "as_dict") else dict(encoders)
    got = {k: v["settings"] for k, v in info.get("encoders", {}).items()}
    for kind in ("text", "image", "dense"):
        if _canon(got.get(kind)) != _canon(want.get(kind)):
            raise KBFeatureMismatch(
                f"{where}/{FEATURES_FILE}: 'encoders.{kind}' was {got.get(kind)} when the KB "
                f"features were computed, params ask for {want.get(kind)}; rerun the kb stage "
                "(dvc repro kb) or set encoders back")


def _canon(settings: dict | None) -> dict | None:
    """Settings without keys that do not change the features (device, batch size)."""
    if settings is None:
        return None
    return {k: v for k, v in settings.items() if k not in ("device", "batch_size")}


def _load_rgb(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def _square(img: np.ndarray, size: int) -> np.ndarray:
    if img.shape[:2] == (size, size):
        return img
    return np.asarray(Image.fromarray(img).resize((size, size), Image.Resampling.BILINEAR))


def up_to_date(kb_dir: str | Path, record_ids: Sequence[str], encoders: Any, kb_cfg: Any) -> bool:
    """Whether stored features exist for exactly these records, encoders and storage settings."""
    try:
        info = read_features_info(kb_dir, len(record_ids), record_ids)
        check_encoders(info, encoders, kb_dir)
    except (FileNotFoundError, KBFeatureMismatch, ValueError, KeyError):
        return False
    d = info.get("dense", {})
    if d.get("dtype") != kb_cfg.dense_dtype or d.get("feature_size") != kb_cfg.feature_size:
        return False
    return all((Path(kb_dir) / a["file"]).is_file() for a in info["arrays"].values())


def compute_features(kb: Any, encoders: Any, kb_cfg: Any, log: Any = print) -> dict:
    """Encode every record of ``kb`` and write ``features/*.npy`` and ``features.json``.

    Args:
        kb: The full :class:`~robmrag.kb.store.KnowledgeBase`.
        encoders: :class:`~robmrag.kb.config.EncodersConfig`.
        kb_cfg: :class:`~robmrag.kb.config.KBConfig` (dtype, size, batch).
        log: Where progress lines go.

    Returns:
        The ``features.json`` content, also with ``timings_s`` (written to the sidecar
        ``features.timings.json``: :mod:`robmrag.volatile`).
    """
    from robmrag.encoders import build_from_config
    from robmrag.progress import Progress

    root = Path(kb.root)
    fdir = root / "features"
    fdir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    enc_cfg = encoders.as_dict()
    text = build_from_config("text", enc_cfg["text"])
    image = build_from_config("image", enc_cfg["image"])
    dense = build_from_config("dense", enc_cfg["dense"])
    t_load = time.perf_counter() - t0
    n = len(kb)
    recs = kb.records
    t1 = time.perf_counter()
    instr = text.encode([r.instruction for r in recs]).astype(np.float32)
    objs = text.encode([r.object_name for r in recs]).astype(np.float32)
    t_text = time.perf_counter() - t1
    np.save(fdir / "text_instruction.npy", instr)
    np.save(fdir / "text_object.npy", objs)
    size = kb_cfg.feature_size
    probe = dense.features([np.zeros((size, size, 3), np.uint8)])
    c, gh, gw = probe.shape[1:]
    dense_arr = np.lib.format.open_memmap(fdir / "dense_obs.npy.tmp", mode="w+",
                                          dtype=np.dtype(kb_cfg.dense_dtype), shape=(n, c, gh, gw))
    img_obs = np.zeros((n, image.dim), np.float32)
    img_ctc = np.zeros((n, image.dim), np.float32)
    prog = Progress(n, "kb features", interval=20.0, unit="record")
    t2 = time.perf_counter()
    b = kb_cfg.feature_batch
    for i in range(0, n, b):
        chunk = recs[i:i + b]
        obs = [kb.image(r, "obs") for r in chunk]
        ctc = [kb.image(r, "ctc") for r in chunk]
        img_obs[i:i + len(chunk)] = image.encode(obs)
        img_ctc[i:i + len(chunk)] = image.encode(ctc)
        dense_arr[i:i + len(chunk)] = dense.features([_square(o, size) for o in obs]).astype(
            kb_cfg.dense_dtype)
        prog.update(len(chunk))
    dense_arr.flush()
    del dense_arr
    (fdir / "dense_obs.npy.tmp").replace(fdir / "dense_obs.npy")
    np.save(fdir / "image_obs.npy", img_obs)
    np.save(fdir / "image_ctc.npy", img_ctc)
    t_img = time.perf_counter() - t2
    arrays = {
        "text_instruction": {"file": "features/text_instruction.npy", "shape": list(instr.shape),
                             "dtype": "float32", "of": "instruction"},
        "text_object": {"file": "features/text_object.npy", "shape": list(objs.shape),
                        "dtype": "float32", "of": "object_name"},
        "image_obs": {"file": "features/image_obs.npy", "shape": list(img_obs.shape),
                      "dtype": "float32", "of": "observation image"},
        "image_ctc": {"file": "features/image_ctc.npy", "shape": list(img_ctc.shape),
                      "dtype": "float32", "of": "contact frame F_ctc"},
        "dense_obs": {"file": "features/dense_obs.npy", "shape": [n, int(c), int(gh), int(gw)],
                      "dtype": kb_cfg.dense_dtype, "of": "observation image"},
    }
    info = {
        "version": FEATURES_VERSION,
        "n_records": n,
        "record_ids_sha256": ids_hash([r.record_id for r in recs]),
        "encoders": {
            kind: {"settings": enc_cfg[kind], **e.info()}
            for kind, e in (("text", text), ("image", image), ("dense", dense))
        },
        "dense": {"stride": float(dense.stride), "grid": [int(gh), int(gw)],
                  "feature_size": size, "dtype": kb_cfg.dense_dtype,
                  "resized": "squash to feature_size x feature_size when the image differs"},
        "arrays": arrays,
        "timings_s": {"load": round(t_load, 2), "text": round(t_text, 2),
                      "images": round(t_img, 2)},
    }
    write_json_with_timings(info, root / FEATURES_FILE, ("timings_s",))
    log(f"kb features: {n} records in {time.perf_counter() - t0:.1f}s "
        f"(text {t_text:.1f}s, images {t_img:.1f}s); dense {c}x{gh}x{gw} {kb_cfg.dense_dtype}")
    return info
