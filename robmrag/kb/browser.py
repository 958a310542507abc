"""The KB browser figure: records of every source with their contact point and pull direction.

Per source, three rows of up to ``n`` records (distinct categories first): the observation with
the contact ``p_e`` (dot) and the pull direction (arrow: for simulation records the 3D pull
``-d_u`` projected at the contact with the stored depth and intrinsics, recomputed here; for
2D-only records the stored 2D arrow), then the contact frame ``F_ctc`` as stored, then the
completion frame ``F_suc``. Stand-in sources are labelled STAND-IN.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from robmrag.kb.sketch import projected_arrow
from robmrag.plotting import save_figure

LABELS = {
    "sim": "simulation (SAPIEN oracle pulls)",
    "robotic-standin": "robotic-data STAND-IN (simulated, 2D-only; not real data)",
    "internet-standin": "Internet-data STAND-IN (simulated, 2D-only; not real data)",
    "robotic": "robotic data (real, imported)",
    "internet": "Internet data (real, imported)",
}


def pick_records(kb: Any, source: str, n: int) -> list[Any]:
    """Up to ``n`` records of ``source``, one per category in turn (first records first)."""
    recs = [r for r in kb.records if r.source == source]
    by_cat: dict[str, list[Any]] = {}
    for r in recs:
        by_cat.setdefault(r.category, []).append(r)
    out: list[Any] = []
    k = 0
    while len(out) < n and any(len(v) > k for v in by_cat.values()):
        for v in by_cat.values():
            if len(v) > k and len(out) < n:
                out.append(v[k])
        k += 1
    return out


def overlay_arrow(kb: Any, rec: Any) -> tuple[tuple[float, float], float, str]:
    """The arrow to overlay: ``((d_row, d_col), length px, how)``."""
    if rec.has_3d and rec.intrinsics is not None and "depth" in rec.images:
        depth = kb.depth(rec)
        r, c = rec.contact_px
        d, ratio = projected_arrow((r, c), float(depth[r, c]), rec.intrinsics,
                                   -np.asarray(rec.up_cam, dtype=np.float64))
        return d, max(12.0, 0.18 * min(rec.height, rec.width) * ratio), "3D -d_u projected"
    return rec.arrow, max(12.0, rec.arrow_len_px), "stored 2D arrow"


def crop_box(rec: Any, fraction: float = 0.6) -> tuple[int, int, int, int]:
    """A square window ``(r0, r1, c0, c1)`` of ``fraction`` of the image side around ``p_e``."""
    side = max(16, int(round(fraction * min(rec.height, rec.width))))
    r, c = rec.contact_px
    r0 = int(min(max(r - side // 2, 0), max(rec.height - side, 0)))
    c0 = int(min(max(c - side // 2, 0), max(rec.width - side, 0)))
    return r0, min(r0 + side, rec.height), c0, min(c0 + side, rec.width)


def render_kb_browser(kb: Any, out_path: Path, per_source: int = 6) -> Path:
    """Draw the browser figure of ``kb`` to ``out_path``.

    Args:
        kb: A :class:`~robmrag.kb.store.KnowledgeBase`.
        out_path: The PNG to write.
        per_source: Records per source.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sources = kb.sources()
    picks = {s: pick_records(kb, s, per_source) for s in sources}
    ncols = max(4, max((len(v) for v in picks.values()), default=1))
    nrows = 3 * max(1, len(sources))
    fig, axes = plt.subplots(nrows, ncols, figsize=(2.3 * ncols, 2.45 * nrows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for si, s in enumerate(sources):
        for j, rec in enumerate(picks[s]):
            a0, a1, a2 = axes[3 * si, j], axes[3 * si + 1, j], axes[3 * si + 2, j]
            r0, r1, c0, c1 = crop_box(rec)
            a0.imshow(kb.image(rec, "obs")[r0:r1, c0:c1])
            d, length, how = overlay_arrow(kb, rec)
            r, c = rec.contact_px[0] - r0, rec.contact_px[1] - c0
            a0.annotate("", xy=(c + d[1] * length, r + d[0] * length), xytext=(c, r),
                        arrowprops={"arrowstyle": "-|>", "color": "yellow", "lw": 2.0,
                                    "shrinkA": 0, "shrinkB": 0})
            a0.plot([c], [r], "o", ms=6, mfc="red", mec="white", mew=1.2)
            tag = "STAND-IN " if rec.standin else ""
            a0.set_title(f"{tag}{rec.category or rec.object_name}\n{rec.instruction}\n({how})",
                         fontsize=6.5)
            a1.imshow(kb.image(rec, "ctc")[r0:r1, c0:c1])
            extra = f", gripper {rec.gripper_px}px" if rec.gripper_px is not None else ""
            a1.set_title(f"F_ctc{extra}", fontsize=6.5)
            if "suc" in rec.images:
                a2.imshow(kb.image(rec, "suc")[r0:r1, c0:c1])
                a2.set_title("F_suc" + (f" (dq {rec.dq:.2f})" if rec.dq is not None else ""),
                             fontsize=6.5)
            else:
                a2.text(0.5, 0.5, "no F_suc", ha="center", va="center", fontsize=8)
        axes[3 * si, 0].text(-0.12, 0.5, LABELS.get(s, s), transform=axes[3 * si, 0].transAxes,
                             rotation=90, ha="center", va="center", fontsize=8,
                             color="darkred" if "standin" in s else "black")
    n_st = int(kb.df.standin.sum()) if len(kb.df) else 0
    fig.suptitle(f"KB browser: {len(kb)} records; {n_st} are STAND-INS of robotic/Internet data\n"
                 "(simulated in another style; only their 2D contact and arrow are stored).\n"
                 "Per source: observation + contact p_e (red) + pull direction (yellow), F_ctc, "
                 "F_suc; each zoomed to 60% of the image around p_e", fontsize=9)
    return save_figure(fig, out_path, dpi=80, rect=(0.03, 0, 1, 0.96))
