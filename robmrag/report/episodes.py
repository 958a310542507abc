"""The qualitative gallery: what the method did on a few test episodes, and how it turned out.

One panel per episode case (:mod:`robmrag.evaluate.cases`): the target observation with the
predicted contact and directions drawn, the retrieved reference with its pose, the refined view
with the transferred pose (when refinement chose one), the frame after the pull, and the
outcome. Cases are grouped into successes and failures by failure reason, so a reader debugging
``wrong_part`` sees those episodes side by side.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from robmrag.evaluate.cases import load_case  # noqa: E402
from robmrag.plotting import save_figure  # noqa: E402

#: The columns of a panel row.
PANELS = ("target + predicted pose", "retrieved reference", "refined view", "after the pull")


def outcome_label(row: dict, delta: float) -> str:
    """``success`` or the failure reason of a case's row at ``delta``."""
    if row.get(f"success@{delta:g}"):
        return "success"
    return str(row.get("failure") or "below delta")


def load_cases(folder: str | Path) -> list[dict[str, Any]]:
    """Every case under ``folder`` (``**/*.npz``: episode ids hold slashes), in episode order."""
    return [load_case(p) for p in sorted(Path(folder).rglob("*.npz"))]


def pick_cases(cases: Sequence[dict[str, Any]], delta: float, per_group: int = 3
               ) -> dict[str, list[dict[str, Any]]]:
    """Up to ``per_group`` cases per outcome (``success`` first, then failure reasons by
    frequency), each group spread over categories (one per category before a second)."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for c in cases:
        groups.setdefault(outcome_label(c["meta"]["row"], delta), []).append(c)
    order = sorted(groups, key=lambda g: (g != "success", -len(groups[g]), g))
    out = {}
    for g in order:
        seen: set[str] = set()
        first, rest = [], []
        for c in groups[g]:
            cat = c["meta"]["row"]["category"]
            (rest if cat in seen else first).append(c)
            seen.add(cat)
        out[g] = (first + rest)[:per_group]
    return out


def _draw(img: np.ndarray, pose: Any, K: Any) -> np.ndarray:
    from robmrag.refine.align import draw_pose

    if pose is None or K is None:
        return img
    px, up, fwd = pose
    return draw_pose(img, px, up, fwd, np.asarray(K), length_px=36.0, dot_radius=4)


def case_images(case: dict[str, Any]) -> list[np.ndarray | None]:
    """The pictures of one panel row (:data:`PANELS`), ``None`` where a case has none."""
    m = case["meta"]
    target = _draw(case["observation"], m["predicted_pose"], m["intrinsics"])
    ref = case.get("reference")
    ref = None if ref is None else _draw(ref, m["reference_pose"], m["reference_intrinsics"])
    refined = case.get("refined")
    refined = None if refined is None else _draw(refined, m["refined_pose"],
                                                 m["reference_intrinsics"])
    return [target, ref, refined, case.get("final")]


def _caption(row: dict, delta: float) -> str:
    moved = row.get("dq")
    moved_s = "" if moved is None else f", moved {float(moved):.3f}"
    ref = row.get("reference_id") or "no reference"
    return (f"{row['category']} ({row.get('split')}): \"{row.get('instruction', '')}\"\n"
            f"{outcome_label(row, delta)}{moved_s}; reference {ref}")


def gallery_figure(groups: dict[str, list[dict[str, Any]]], out: str | Path, delta: float,
                   title: str) -> Path:
    """Draw the picked cases (:func:`pick_cases`), one row each, grouped by outcome."""
    rows = [(g, c) for g, cs in groups.items() for c in cs]
    n = max(1, len(rows))
    fig, axes = plt.subplots(n, len(PANELS), figsize=(3.0 * len(PANELS), 3.25 * n),
                             squeeze=False)
    for i, (group, case) in enumerate(rows):
        shape = np.asarray(case["observation"]).shape
        for j, img in enumerate(case_images(case)):
            ax = axes[i, j]
            ax.set_xticks([])
            ax.set_yticks([])
            if img is None:  # a blank panel of the same size, saying why
                ax.imshow(np.full(shape, 245, dtype=np.uint8))
                ax.text(shape[1] / 2, shape[0] / 2,
                        "kept the original view" if j == 2 else "—",
                        ha="center", va="center", fontsize=9, color="0.4")
            else:
                ax.imshow(img)
            if i == 0:
                ax.set_title(PANELS[j], fontsize=10)
        axes[i, 0].set_ylabel(group, fontsize=10, color="tab:green" if group == "success"
                              else "tab:red")
        axes[i, 0].text(0.0, -0.04, _caption(case["meta"]["row"], delta), fontsize=7.5,
                        transform=axes[i, 0].transAxes, va="top", ha="left")
    if not rows:
        axes[0, 0].text(0.5, 0.5, "no episode cases", ha="center", va="center")
    fig.suptitle(title, fontsize=11)
    return save_figure(fig, Path(out), rect=(0, 0, 1, 0.98))


def draw_episode(obs: Any, action: Any, views: dict[str, Any] | None, outcome: Any,
                 out: str | Path, *, episode: Any = None, final_rgb: np.ndarray | None = None,
                 delta: float = 0.01) -> Path:
    """One episode as a gallery row (:data:`PANELS`), from a notebook or script.

    Args:
        obs: The observation the method saw (``rgb``, ``intrinsics``).
        action: The :class:`~robmrag.sim.types.PoseAction` (or ``None``).
        views: The method's ``last_views`` (``RobMRAGMethod.last_views``), or ``None``.
        outcome: The :class:`~robmrag.sim.types.EpisodeOutcome` of the pull.
        out: The PNG to write.
        episode: The :class:`~robmrag.sim.types.EpisodeSpec` (category and instruction for the
            caption).
        final_rgb: The frame after the pull, if rendered.
        delta: The success threshold of the caption.
    """
    from robmrag.evaluate.cases import _pose as pose  # one JSON form of a pose

    views = views or {}
    pred = None if action is None else pose((action.contact_px, action.up_cam,
                                              action.forward_cam))
    instruction = getattr(episode, "instruction", "")
    row = {"category": getattr(episode, "category", ""), "split": "",
           "instruction": instruction, "failure": outcome.failure, "dq": outcome.dq,
           "reference_id": None, **{f"success@{k}": v for k, v in outcome.success.items()}}
    case = {"observation": np.asarray(obs.rgb), "final": final_rgb,
            "reference": views.get("reference_rgb"), "refined": views.get("refined_rgb"),
            "meta": {"row": row, "predicted_pose": pred,
                     "intrinsics": np.asarray(obs.intrinsics).tolist(),
                     "reference_pose": pose(views.get("reference_pose")),
                     "refined_pose": pose(views.get("refined_pose")),
                     "reference_intrinsics": None if views.get("reference_intrinsics") is None
                     else np.asarray(views["reference_intrinsics"]).tolist()}}
    return gallery_figure({outcome_label(row, delta): [case]}, out, delta,
                          instruction or "one episode")
