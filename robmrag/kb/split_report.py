"""The split report: how far every test instance is from the knowledge base, and the twin check.

For each test instance of the asset library (``reports/metrics/split.json``):

- its nearest KB instance of the same category by shape-parameter distance
  (:mod:`robmrag.assets.similarity`), that instance's family and the distance, beside the
  median distance of a random pair of the category's library instances (the scale);
- the retrieval's own view: the cascade run on each of its test episodes (instruction,
  observation, instance mask; :class:`robmrag.retrieval.Retriever`), the best reference's IMD
  and instance, and their median over its episodes.

Per category: the medians of both. A test instance whose nearest KB instance is closer than
``kb.twin_threshold`` is a near-twin: the kb stage fails on it (:func:`assert_no_twins`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from robmrag.assets.similarity import median_or_nan, nearest, pair_distances
from robmrag.kb.leakage import LeakageError


def _params(folder: str | Path) -> dict | None:
    meta = Path(folder) / "meta.json"
    try:
        return json.loads(meta.read_text()).get("params")
    except (OSError, ValueError):
        return None


@dataclass
class SplitReport:
    """What :func:`split_report` found.

    Attributes:
        instances: One row per test instance (category, instance, family, nearest KB instance
            and family by parameters, distance, best-reference IMD median, its episodes).
        categories: Per category: medians of both measures, the random-pair scale, counts.
        threshold: The twin threshold used.
        twins: ``"<test key>: <kb key> at <distance>"`` for each near-twin.
    """

    instances: pd.DataFrame
    categories: pd.DataFrame
    threshold: float
    twins: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """For ``reports/metrics/split.json``."""
        def clean(df: pd.DataFrame) -> list[dict]:
            return json.loads(df.to_json(orient="records"))

        return {"twin_threshold": self.threshold, "ok": not self.twins, "twins": self.twins,
                "n_test_instances": int(len(self.instances)),
                "per_category": clean(self.categories), "instances": clean(self.instances)}


def kb_instances(kb_df: pd.DataFrame, project_root: str | Path = ".") -> dict[str, dict]:
    """``<category>/<instance> -> {"dir", "family", "params"}`` of the KB's records with an
    asset folder (simulation records and stand-ins; real imported cases have none)."""
    out: dict[str, dict] = {}
    for r in kb_df.itertuples():
        adir = getattr(r, "asset_dir", None)
        if not isinstance(adir, str) or not adir or not r.category:
            continue
        key = f"{r.category}/{r.instance_id}"
        if key in out:
            continue
        folder = Path(project_root) / adir
        meta = {}
        try:
            meta = json.loads((folder / "meta.json").read_text())
        except (OSError, ValueError):
            pass
        out[key] = {"dir": str(folder), "family": meta.get("family", ""),
                    "params": meta.get("params"), "source": r.source}
    return out


def split_report(library: pd.DataFrame, library_root: str | Path, kb_df: pd.DataFrame,
                 threshold: float, retrieval: dict[str, list[dict]] | None = None,
                 project_root: str | Path = ".") -> SplitReport:
    """Build the report (see the module docstring).

    Args:
        library: The asset library index.
        library_root: Its folder.
        kb_df: The KB index.
        threshold: ``kb.twin_threshold``.
        retrieval: ``<category>/<instance> -> [{"imd", "reference", "reference_instance"}, ...]``
            from the test episodes (:func:`retrieve_test_episodes`), or ``None``.
        project_root: What the KB's asset folders are relative to.
    """
    root = Path(library_root)
    kbi = kb_instances(kb_df, project_root)
    rows, cats, twins = [], [], []
    for cat in library.category.drop_duplicates():
        lib = library[library.category == cat]
        test = lib[lib.split == "test"]
        if not len(test):
            continue
        q = {f"{cat}/{r.instance_id}": _params(root / r.path) for r in test.itertuples()}
        pool = {k: v["params"] for k, v in kbi.items() if k.split("/", 1)[0] == cat}
        near = nearest(q, pool)
        scale = median_or_nan(pair_distances({f"{cat}/{r.instance_id}": _params(root / r.path)
                                              for r in lib.itertuples()}))
        fam = dict(zip(test.instance_id, test.family, strict=True))
        for key, (nk, d) in near.items():
            iid = key.split("/", 1)[1]
            eps = (retrieval or {}).get(key, [])
            imds = [e["imd"] for e in eps if e.get("imd") is not None]
            refs = pd.Series([e.get("reference_instance") for e in eps]).dropna()
            rows.append({
                "category": cat, "instance_id": iid, "family": fam.get(iid, ""),
                "nearest_kb_instance": nk, "nearest_kb_family": kbi[nk]["family"] if nk else None,
                "param_distance": None if not math.isfinite(d) else round(d, 4),
                "episodes": len(eps), "best_imd_median": round(median_or_nan(imds), 4)
                if imds else None,
                "most_retrieved_instance": refs.value_counts().index[0] if len(refs) else None,
                "retrieved_same_family": (float(np.mean([e.get("reference_family") == fam.get(iid)
                                                         for e in eps])) if eps else None),
            })
            if nk is not None and math.isfinite(d) and d < threshold:
                twins.append(f"{key}: {nk} at parameter distance {d:.4f} < {threshold}")
        mine = [r for r in rows if r["category"] == cat]
        dists = [r["param_distance"] for r in mine if r["param_distance"] is not None]
        imds = [r["best_imd_median"] for r in mine if r["best_imd_median"] is not None]
        cats.append({
            "category": cat, "test_instances": len(mine),
            "kb_instances": len(pool),
            "median_param_distance": round(median_or_nan(dists), 4) if dists else None,
            "min_param_distance": round(min(dists), 4) if dists else None,
            "random_pair_distance": round(scale, 4) if math.isfinite(scale) else None,
            "median_best_imd": round(median_or_nan(imds), 4) if imds else None,
            "test_families": ", ".join(sorted({r["family"] for r in mine})),
            "kb_families": ", ".join(sorted({kbi[k]["family"] for k in pool})),
        })
    return SplitReport(pd.DataFrame(rows), pd.DataFrame(cats), float(threshold), twins)


def assert_no_twins(rep: SplitReport) -> None:
    """Raise :class:`~robmrag.kb.leakage.LeakageError` naming every near-twin."""
    if rep.twins:
        lines = "\n  ".join(rep.twins[:20])
        raise LeakageError(f"kb: {len(rep.twins)} test instance(s) have a KB twin closer than "
                           f"kb.twin_threshold = {rep.threshold}:\n  {lines}")


def retrieve_test_episodes(retriever: Any, episodes: list[dict], images: Path,
                           kb_df: pd.DataFrame, project_root: str | Path = "."
                           ) -> dict[str, list[dict]]:
    """Run the retrieval cascade on every test episode (its stored observation and mask).

    Returns:
        ``<category>/<instance> -> [{"episode_id", "imd", "reference", "reference_instance",
        "reference_family"}]``; an episode whose images are missing is skipped (and counted
        out in the report's ``episodes``).
    """
    from PIL import Image

    from robmrag.stages.testset import image_name, mask_name

    fams = {k: v["family"] for k, v in kb_instances(kb_df, project_root).items()}
    out: dict[str, list[dict]] = {}
    for e in episodes:
        rgb_p, mask_p = images / image_name(e["episode_id"]), images / mask_name(e["episode_id"])
        if not (rgb_p.is_file() and mask_p.is_file()):
            continue
        rgb = np.asarray(Image.open(rgb_p).convert("RGB"))
        mask = np.asarray(Image.open(mask_p)) > 127
        res = retriever.retrieve(e["instruction"], rgb, mask)
        ref = res.reference
        rkey = f"{ref.category}/{ref.instance_id}" if ref is not None else None
        out.setdefault(f"{e['category']}/{e['instance_id']}", []).append({
            "episode_id": e["episode_id"], "imd": res.scores.get("imd"),
            "reference": None if ref is None else ref.record_id, "reference_instance": rkey,
            "reference_family": fams.get(rkey) if rkey else None,
        })
    return out


def render_split_figure(rep: SplitReport, out_path: Path, tau_imd: float | None = None) -> Path:
    """Two panels per category: the test instances' distance to their nearest KB instance (with
    the random-pair scale and the twin threshold), and the retrieval's best-reference IMD."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robmrag.plotting import save_figure

    c = rep.categories
    inst = rep.instances
    fig, axes = plt.subplots(2, 1, figsize=(13, 7.5), sharex=True)
    x = np.arange(len(c))
    names = list(c.category)
    for i, cat in enumerate(names):
        d = inst[inst.category == cat].param_distance.dropna()
        axes[0].scatter(np.full(len(d), i), d, s=14, color="tab:blue", alpha=0.7, zorder=3)
        m = inst[inst.category == cat].best_imd_median.dropna()
        axes[1].scatter(np.full(len(m), i), m, s=14, color="tab:green", alpha=0.7, zorder=3)
    axes[0].bar(x, c.median_param_distance.astype(float).fillna(0), color="tab:blue", alpha=0.25,
                label="median over test instances")
    axes[0].scatter(x, c.random_pair_distance.astype(float), marker="_", s=300, color="black",
                    label="median random pair of the category", zorder=4)
    axes[0].axhline(rep.threshold, color="red", ls="--", lw=1,
                    label=f"twin threshold {rep.threshold:g} (kb stage fails below)")
    axes[0].set_ylabel("parameter distance to\nthe nearest KB instance")
    axes[0].legend(fontsize=8, loc="upper right")
    axes[0].set_ylim(0, 1)
    axes[1].bar(x, c.median_best_imd.astype(float).fillna(0), color="tab:green", alpha=0.25,
                label="median over test instances (each: median over its episodes)")
    if tau_imd is not None:
        axes[1].axhline(tau_imd, color="purple", ls="--", lw=1, label=f"tau_imd {tau_imd:g}")
    axes[1].set_ylabel("retrieval's IMD of\nthe best reference")
    axes[1].legend(fontsize=8, loc="upper right")
    axes[1].set_xticks(x, names, rotation=60, ha="right", fontsize=8)
    fig.suptitle("Split report: how far each test instance is from the knowledge base "
                 "(dots: test instances)", fontsize=11)
    return save_figure(fig, out_path, dpi=90, rect=(0, 0, 1, 0.96))
