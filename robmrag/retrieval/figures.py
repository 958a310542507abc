"""Retrieval analysis: test-set observations, priority statistics and the three-priority figure.

- :func:`test_observations`: rebuild each frozen test episode's observation (RGB and the observed
  instance mask) with one long-lived :class:`~robmrag.sim.world.SimWorld`, optionally cached to
  an ``.npz`` file;
- :func:`retrieval_rows` / :func:`retrieval_stats`: run the retriever on them; how often each
  priority fires (seen vs unseen) and how often the reference shares the target's category on
  the seen split. The episode's category is read **only here, after retrieval**;
- :func:`plot_retrieval_priorities`: the qualitative figure like the paper's (one query per
  priority: the observation, its top candidates with scores, the chosen reference), written to
  ``reports/figures/retrieval_priorities.png``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from robmrag.plotting import save_figure
from robmrag.retrieval.trace import RetrievalResult

FIGURE_PATH = Path("reports/figures/retrieval_priorities.png")


@dataclass
class TestQuery:
    """One test episode as a retrieval query, plus analysis-only labels.

    Attributes:
        episode_id: The episode.
        instruction: The query text.
        rgb: ``(H, W, 3)`` uint8 observation.
        mask: ``(H, W)`` bool observed instance mask.
        split: ``seen`` / ``unseen`` (analysis only).
        category: The target's category (analysis only; never given to the retriever).
    """

    episode_id: str
    instruction: str
    rgb: np.ndarray
    mask: np.ndarray
    split: str
    category: str


def test_observations(episodes_path: str | Path = "data/testset/episodes.jsonl",
                      cache: str | Path | None = None, limit: int | None = None,
                      scene_cfg: Any = None) -> list[TestQuery]:
    """The test episodes' first observations (rendered once; cached when ``cache`` is given).

    Args:
        episodes_path: ``episodes.jsonl`` of the testset stage.
        cache: An ``.npz`` to read if present (and matching the episode ids) or to write.
        limit: Only the first ``limit`` episodes.
        scene_cfg: :class:`~robmrag.sim.config.SceneConfig` (default: released values).

    Returns:
        One :class:`TestQuery` per episode, in file order.
    """
    lines = [json.loads(x) for x in Path(episodes_path).read_text().splitlines() if x.strip()]
    if limit is not None:
        lines = lines[:limit]
    ids = [d["episode_id"] for d in lines]
    if cache is not None and Path(cache).is_file():
        with np.load(cache, allow_pickle=False) as z:
            if list(z["ids"]) == ids:
                rgb, mask = z["rgb"], z["mask"]  # each access of z[...] reads the whole array
                return [TestQuery(i, d["instruction"], rgb[k].copy(), mask[k].copy(),
                                  d.get("split", ""), d["category"])
                        for k, (i, d) in enumerate(zip(ids, lines, strict=True))]
    from robmrag.assets import load_asset
    from robmrag.sim.types import EpisodeSpec
    from robmrag.sim.world import SimWorld

    world = SimWorld(scene_cfg)
    out = []
    for d in lines:
        split = d.pop("split", "")
        ep = EpisodeSpec.from_dict(d)
        obs = world.reset(load_asset(ep.asset_dir), ep)
        assert obs is not None
        out.append(TestQuery(ep.episode_id, ep.instruction, obs.rgb.copy(),
                             obs.object_mask.copy(), split, ep.category))
    if cache is not None:
        Path(cache).parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(cache, ids=np.array(ids), rgb=np.stack([q.rgb for q in out]),
                            mask=np.stack([q.mask for q in out]))
    return out


def retrieval_rows(retriever: Any, episodes: Iterable[TestQuery]) -> pd.DataFrame:
    """Run the retriever on each query; one row per episode (category compared afterwards).

    Returns:
        Columns ``episode_id``, ``split``, ``category``, ``priority``, ``reference_id``,
        ``reference_category``, ``reference_source``, ``category_match``, ``needs_refinement``,
        ``imd``, ``search_ms`` (total minus query encoding) and ``trace`` (JSON).
    """
    rows = []
    for q in episodes:
        res = retriever.retrieve(q.instruction, q.rgb, q.mask)
        ref = res.reference
        t = res.trace.timings_ms
        enc = sum(t.get(k, 0.0) for k in ("encode_text", "encode_image", "encode_dense"))
        rows.append({
            "episode_id": q.episode_id, "split": q.split, "category": q.category,
            "instruction": q.instruction, "priority": res.trace.priority,
            "reference_id": None if ref is None else ref.record_id,
            "reference_category": None if ref is None else ref.category,
            "reference_source": None if ref is None else ref.source,
            "category_match": ref is not None and ref.category == q.category,
            "needs_refinement": res.needs_refinement, "imd": res.scores.get("imd"),
            "search_ms": t.get("total", 0.0) - enc, "trace": res.trace.to_json(),
        })
    return pd.DataFrame(rows)


def retrieval_stats(retriever: Any, episodes: Iterable[TestQuery] | pd.DataFrame) -> pd.DataFrame:
    """How often each priority fires per split, and the seen split's category-match rate.

    Args:
        retriever: A :class:`~robmrag.retrieval.Retriever` (unused when ``episodes`` is already
            the frame of :func:`retrieval_rows`).
        episodes: Test queries, or :func:`retrieval_rows`' frame.

    Returns:
        One row per split (``seen``, ``unseen``, ``all``): ``n``, the share of queries at
        priority 0/1/2/3, ``category_match`` (share whose reference has the target's category;
        meaningful on ``seen``, where the simulation source holds the category),
        ``needs_refinement`` share, and the median search ms.
    """
    df = episodes if isinstance(episodes, pd.DataFrame) else retrieval_rows(retriever, episodes)
    out = []
    for split, g in [*df.groupby("split", sort=True), ("all", df)]:
        row: dict[str, Any] = {"split": split, "n": len(g)}
        for p in (0, 1, 2, 3):
            row[f"priority_{p}"] = round(float((g.priority == p).mean()), 4) if len(g) else 0.0
        row["category_match"] = round(float(g.category_match.mean()), 4) if len(g) else 0.0
        row["needs_refinement"] = round(float(g.needs_refinement.mean()), 4) if len(g) else 0.0
        row["median_search_ms"] = round(float(g.search_ms.median()), 3) if len(g) else 0.0
        out.append(row)
    return pd.DataFrame(out).set_index("split")


def pick_priority_examples(retriever: Any, episodes: Sequence[TestQuery],
                           ) -> dict[int, tuple[TestQuery, RetrievalResult]]:
    """The first query of each priority 1, 2, 3 among ``episodes`` (those that occur)."""
    found: dict[int, tuple[TestQuery, RetrievalResult]] = {}
    for q in episodes:
        res = retriever.retrieve(q.instruction, q.rgb, q.mask)
        p = res.trace.priority
        if p in (1, 2, 3) and p not in found:
            found[p] = (q, res)
        if len(found) == 3:
            break
    return found


_TITLES = {1: "Priority 1: sparse (BM25, sim source)", 2: "Priority 2: dense (sim source)",
           3: "Priority 3: cross-source (robotic / Internet)"}


def plot_retrieval_priorities(kb: Any, examples: dict[int, tuple[Any, RetrievalResult]],
                              path: str | Path = FIGURE_PATH, n_candidates: int = 4) -> Path:
    """One row per priority: query observation (mask outlined), top candidates, the reference.

    Args:
        kb: The KB (candidate images are read from it).
        examples: ``priority -> (query with .instruction/.rgb/.mask, result)``
            (:func:`pick_priority_examples`).
        path: Output PNG.
        n_candidates: Candidates shown per row (from the IMD level, else the visual level).

    Returns:
        The written path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prios = sorted(examples)
    cols = 2 + n_candidates
    fig, axes = plt.subplots(max(1, len(prios)), cols, figsize=(2.1 * cols, 2.5 * len(prios)),
                             dpi=110, squeeze=False)
    for r, p in enumerate(prios):
        q, res = examples[p]
        tr = res.trace
        ax = axes[r][0]
        ax.imshow(q.rgb)
        if q.mask is not None and np.asarray(q.mask).any():
            ax.contour(np.asarray(q.mask, float), levels=[0.5], colors="lime", linewidths=0.8)
        text_lvl = tr.levels.get("sparse", {})
        if p == 1:
            sub = f"BM25 {text_lvl.get('groups', [{}])[0].get('bm25', 0):.2f}"
        else:
            lvl = tr.levels.get("cross_source" if p == 3 else "dense", {})
            sub = f"cos {tr.levels.get('dense', {}).get('best_cosine', float('nan')):.2f}"
            if p == 3:
                sub += f" < {tr.thresholds.get('tau_den')}; ext {lvl.get('best_cosine', 0):.2f}"
        ax.set_title(f"{_TITLES[p]}\n\"{q.instruction}\"\n{sub}", fontsize=6.5)
        lvl = tr.levels.get("imd") or tr.levels.get("visual") or {}
        kept = lvl.get("kept", [])[:n_candidates]
        for j in range(n_candidates):
            a = axes[r][1 + j]
            if j < len(kept):
                k = kept[j]
                a.imshow(kb.image(kb_get(kb, k["record_id"]), "obs"))
                sc = []
                if "image_cosine" in k:
                    sc.append(f"img {k['image_cosine']:.2f}")
                if "imd" in k:
                    sc.append(f"IMD {k['imd']:.3f}")
                a.set_title(f"{k['object_name']} [{k['source']}]\n{' '.join(sc)}", fontsize=6.5,
                            color="tab:red" if k["record_id"] == tr.reference_id else "black")
            a.axis("off")
        a = axes[r][-1]
        if res.reference is not None:
            a.imshow(kb.image(res.reference, "ctc"))
            a.set_title(f"reference F_ctc\n{res.reference.record_id}\n"
                        f"{_refine_label(res)}", fontsize=6.5,
                        color="tab:red")
        axes[r][0].axis("off")
        a.axis("off")
    return save_figure(fig, path)


def _refine_label(res: RetrievalResult) -> str:
    if res.reference is not None and not res.reference.has_3d:
        return "2D-only: no refinement"
    return "IMD >= tau: refine" if res.needs_refinement else "IMD < tau: used directly"


def kb_get(kb: Any, record_id: str) -> Any:
    """A record by id from a KB or a KB-like object."""
    if hasattr(kb, "get"):
        return kb.get(record_id)
    for r in kb.records:
        if r.record_id == record_id:
            return r
    raise KeyError(record_id)
