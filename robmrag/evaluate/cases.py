"""Episode cases for the report's qualitative gallery: the pictures of a few evaluated episodes.

For the episodes an evaluation marks (``evaluate.gallery_per_category`` per category, the first
in test-set order), the worker writes ``<rows folder>/cases/<episode_id>.npz``:

- ``observation``: the target observation (RGB) the method saw;
- ``final``: the frame after the pull;
- ``reference``, ``refined``: the retrieved reference view and the refined one (RobMRAG only;
  ``refined`` only when refinement chose a rotated view);
- ``meta``: JSON with the predicted pose, the reference's and the refined pose, the camera
  intrinsics, and the row's outcome fields.

:func:`robmrag.report.episodes.case_panel` draws one case.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

#: The row fields a case keeps beside its pictures.
CASE_ROW_FIELDS = ("episode_id", "category", "split", "instance_id", "instruction", "setting",
                   "method", "reference_id", "reference_source", "reference_category",
                   "refined_view", "failure", "dq", "dq_rel", "direction_dot", "contact_link",
                   "success@0.01", "success@0.03", "success@0.1", "error")


def _pose(p: Any) -> Any:
    if p is None:
        return None
    px, up, fwd = p
    return [[float(x) for x in px], None if up is None else [float(x) for x in up],
            None if fwd is None else [float(x) for x in fwd]]


def save_case(path: Path, row: dict, observation: Any, final_rgb: np.ndarray | None,
              views: dict[str, Any] | None) -> Path:
    """Write one case (atomically: temporary file + rename).

    Args:
        path: The ``.npz`` to write.
        row: The episode's evaluation row.
        observation: The observation the method saw (``rgb`` and ``intrinsics`` are kept).
        final_rgb: The frame after the pull, if rendered.
        views: The method's ``last_views`` (reference / refined views and poses), if any.
    """
    views = views or {}
    pred = None
    if row.get("pred_row") is not None:
        pred = [[row["pred_row"], row["pred_col"]], row.get("pred_up"), row.get("pred_fwd")]
    meta = {"row": {k: row.get(k) for k in CASE_ROW_FIELDS},
            "predicted_pose": pred,
            "intrinsics": np.asarray(observation.intrinsics, dtype=float).tolist(),
            "reference_pose": _pose(views.get("reference_pose")),
            "refined_pose": _pose(views.get("refined_pose")),
            "reference_intrinsics": None if views.get("reference_intrinsics") is None else
            np.asarray(views["reference_intrinsics"], dtype=float).tolist()}
    arrays: dict[str, Any] = {"meta": np.asarray(json.dumps(meta, default=float)),
                              "observation": np.asarray(observation.rgb, dtype=np.uint8)}
    for key, value in (("final", final_rgb), ("reference", views.get("reference_rgb")),
                       ("refined", views.get("refined_rgb"))):
        if value is not None:
            arrays[key] = np.asarray(value, dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)
    return path


def load_case(path: Path) -> dict[str, Any]:
    """A case as a dict: ``meta`` (parsed) and the pictures present."""
    with np.load(path, allow_pickle=False) as z:
        out: dict[str, Any] = {k: z[k] for k in z.files if k != "meta"}
        out["meta"] = json.loads(str(z["meta"]))
    return out


def case_episodes(episodes: list[dict], per_category: int) -> set[str]:
    """The episode ids a gallery keeps: the first ``per_category`` of each category, in order."""
    counts: dict[str, int] = {}
    keep = set()
    for e in episodes:
        c = e["category"]
        if counts.get(c, 0) < per_category:
            counts[c] = counts.get(c, 0) + 1
            keep.add(e["episode_id"])
    return keep
