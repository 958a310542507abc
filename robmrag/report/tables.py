"""The paper's tables from evaluation rows: Table 1 (per category), Table 2 (ablations), sweeps.

Everything here reads data (rows as DataFrames, summaries as dicts, the paper's numbers as a
dict) and returns DataFrames; :func:`to_markdown` and :func:`to_latex` render them. Measured rows
and the numbers **reported in the paper** are separate rows with a ``source`` column that says
which is which; they are never averaged together.

ASR is in percent. Averages come two ways (see :mod:`robmrag.evaluate.metrics`):
``category-averaged`` (the mean of per-category rates, the paper's AVG column) and
``sample-weighted`` (all episodes of the split pooled, the released scripts' mean), each with an
instance-clustered bootstrap 95% interval. Every ablation row and sweep point is also given as a
paired difference against the full method on the episodes both ran
(:func:`robmrag.evaluate.metrics.paired_difference`: interval, McNemar p, detectable effect).
"""

from __future__ import annotations

import json
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from robmrag.assets.categories import category_names, get_category
from robmrag.evaluate.ablate_config import BACKBONES, COMPONENTS, parse_item
from robmrag.evaluate.metrics import (
    NOT_EXECUTED,
    paired_difference,
    per_category,
    pooled,
    success_column,
    wilson_interval,
)
from robmrag.generate.registry import pose_generator

MEASURED = "measured"
PAPER = "reported in the paper"
#: The four average columns of Table 1, after the 30 category columns.
AVG_COLUMNS = ("seen AVG", "unseen AVG", "seen mean (sample-weighted)",
               "unseen mean (sample-weighted)")
SETTING_LABELS = {"zero_shot": "Zero-shot", "zero_shot_mllm": "Zero-shot, MLLM", "all": "All",
                  "local": "Local"}



# ----------------------------------------------------------------------------------- inputs


def load_paper(path: str | Path) -> dict:
    """The paper's reported numbers (``robmrag/data/paper_results.yaml``)."""
    return yaml.safe_load(Path(path).read_text())


@dataclass
class AblationRun:
    """One ablation item as the report sees it.

    Attributes:
        item: The item name (``top_n-5``).
        summary: Its ``summary.json`` (group, value, setting, split, subset, backends, skipped).
        rows: Its episode rows (empty when skipped or missing).
    """

    item: str
    summary: dict
    rows: pd.DataFrame


def load_ablation(folder: str | Path, item: str) -> AblationRun:
    """Read ``<folder>/summary.json`` and ``<folder>/rows.jsonl`` (missing: a 'not run' run)."""
    from robmrag.report.rows import load_runs

    f = Path(folder)
    sp = f / "summary.json"
    rows = load_runs(f)
    if sp.exists():
        summary = json.loads(sp.read_text())
    else:
        it = parse_item(item)
        summary = {"item": item, "group": it.group, "value": it.value,
                   "incomplete": f"no {sp}: the stage has not finished"
                                 + (f" ({len(rows)} rows so far)" if len(rows) else "")}
        if not len(rows):
            summary["skipped"] = f"not run (no {sp})"
    return AblationRun(item, summary, rows)


# ----------------------------------------------------------------------------------- helpers
def _executed(rows: pd.DataFrame, strict: bool) -> pd.DataFrame:
    if strict or "failure" not in rows:
        return rows
    return rows[~rows.failure.isin(NOT_EXECUTED)]


def _pct(x: float) -> float:
    return 100.0 * x if x == x else math.nan


def split_averages(rows: pd.DataFrame, delta: float, strict: bool = True, n_boot: int = 1000,
                   seed: int = 0) -> dict[str, dict[str, float]]:
    """Seen / unseen averages in %: ``category_averaged`` and ``sample_weighted`` with bootstrap
    95% intervals (``ca_lo``, ``ca_hi``, ``sw_lo``, ``sw_hi``); the counts ``n``,
    ``n_categories`` and ``n_instances`` as they are."""
    if len(rows) == 0:
        nan = {k: math.nan for k in ("category_averaged", "sample_weighted", "ca_lo", "ca_hi",
                                     "sw_lo", "sw_hi")}
        return {s: {**nan, **dict.fromkeys(_COUNTS, 0)} for s in ("seen", "unseen", "all")}
    pool = pooled(rows, delta, strict=strict, n_boot=n_boot, seed=seed)
    out: dict[str, dict[str, float]] = {}
    for split, d in pool.items():
        out[split] = {k: (v if k in _COUNTS else _pct(v)) for k, v in d.items()}
    return out


#: The counts among :func:`split_averages`' values (never turned into percentages).
_COUNTS = ("n", "n_categories", "n_instances")


#: Prefix of a measured baseline's key among Table 1's runs (``baseline:<method>``).
BASELINE = "baseline:"
#: Row labels of the measured baselines, by method (what they stand in for).
BASELINE_LABELS: dict[str, str] = {}


def _row_label(setting: str) -> str:
    if setting.startswith(BASELINE):
        name = setting[len(BASELINE):]
        return BASELINE_LABELS.get(name, name)
    return f"Ours ({SETTING_LABELS.get(setting, setting)})"


def baseline_label(name: str, summary: dict) -> str:
    """A baseline's Table 1 row label: the method, what it stands in for, its setting."""
    setting = "trained" if summary.get("trained") else "zero-shot"
    label = f"{name}: {summary.get('stands_in_for', name)} ({setting})"
    BASELINE_LABELS[name] = label
    return label


def seed_parts(rows: pd.DataFrame) -> list[tuple[int | None, pd.DataFrame]]:
    """A setting's rows split by training seed (``train_seed``); ``[(None, rows)]`` when the
    rows come from one untrained run."""
    if len(rows) and "train_seed" in rows and rows.train_seed.notna().any():
        return [(int(s), g) for s, g in rows.groupby("train_seed", sort=True)]
    return [(None, rows)]


def _mean(values: Sequence[float]) -> float:
    v = [x for x in values if x == x]
    return sum(v) / len(v) if v else math.nan


def short_backends(rows: pd.DataFrame) -> dict[str, str]:
    """The ``backends`` of the first row (what the method used), or ``{}``."""
    if len(rows) and "backends" in rows and isinstance(rows.backends.iloc[0], dict):
        return dict(rows.backends.iloc[0])
    return {}


# ----------------------------------------------------------------------------------- Table 1
def table1(settings: Mapping[str, pd.DataFrame], paper: dict, delta: float, strict: bool = True,
           n_boot: int = 1000, seed: int = 0) -> pd.DataFrame:
    """Table 1: per-category ASR (%) of every setting present, then the paper's rows.

    Args:
        settings: Rows per setting (``zero_shot``, ``all``, ``local``); empty frames are left out.
        paper: :func:`load_paper`'s dict (its ``table1``).
        delta: Success threshold.
        strict: Strict denominator (every episode) or compatible (executed pulls only).
        n_boot: Bootstrap resamples of the averages' intervals.
        seed: Bootstrap seed.

    Returns:
        Index = row labels; columns ``source``, ``setting``, ``kind`` (``ASR %`` or ``n``), the 30
        categories in the RobMRAG order, then :data:`AVG_COLUMNS`. Per setting: an ``ASR %`` row
        and an ``n`` row (episodes per category); then one row per setting of the paper, with
        ``source`` = :data:`PAPER` (the paper gives no sample-weighted mean: NaN).
    """
    cats = category_names()
    recs: list[dict[str, Any]] = []
    index: list[str] = []
    for setting, rows in settings.items():
        if rows is None or len(rows) == 0:
            continue
        parts = seed_parts(rows)
        pcs = [per_category(r, delta, strict=strict) for _, r in parts]
        avs = [split_averages(r, delta, strict, n_boot, seed) for _, r in parts]
        pc, av = pcs[0], avs[0]
        asr = {c: _mean([_pct(float(p.loc[c, "asr"])) for p in pcs]) for c in cats}
        asr.update({AVG_COLUMNS[0]: _mean([a["seen"]["category_averaged"] for a in avs]),
                    AVG_COLUMNS[1]: _mean([a["unseen"]["category_averaged"] for a in avs]),
                    AVG_COLUMNS[2]: _mean([a["seen"]["sample_weighted"] for a in avs]),
                    AVG_COLUMNS[3]: _mean([a["unseen"]["sample_weighted"] for a in avs])})
        recs.append({"source": MEASURED, "setting": setting, "kind": "ASR %", **asr})
        seeds = f", mean of {len(parts)} training seeds" if parts[0][0] is not None else ""
        index.append(f"{_row_label(setting)} [measured{seeds}]")
        # every seed runs the same episodes, except a subset setting (local: the rows whose
        # contact is on the part) whose episodes differ by seed: then the n row sums over seeds
        same_n = all(p["n"].equals(pc["n"]) for p in pcs)
        n = {c: float(pc.loc[c, "n"]) if same_n else float(sum(p.loc[c, "n"] for p in pcs))
             for c in cats}
        n_split = {s: av[s]["n"] if same_n else sum(a[s]["n"] for a in avs)
                   for s in ("seen", "unseen")}
        n.update({AVG_COLUMNS[0]: n_split["seen"], AVG_COLUMNS[1]: n_split["unseen"],
                  AVG_COLUMNS[2]: n_split["seen"], AVG_COLUMNS[3]: n_split["unseen"]})
        recs.append({"source": MEASURED, "setting": setting, "kind": "n", **n})
        n_label = "n episodes" if same_n else f"n episodes, summed over the {len(pcs)} seeds"
        index.append(f"{_row_label(setting)} [{n_label}]")
    for setting, p in (paper.get("table1") or {}).items():
        vals = {c: float(p["categories"][c]) for c in cats}
        vals.update({AVG_COLUMNS[0]: float(p["seen_avg"]), AVG_COLUMNS[1]: float(p["unseen_avg"]),
                     AVG_COLUMNS[2]: math.nan, AVG_COLUMNS[3]: math.nan})
        recs.append({"source": PAPER, "setting": setting, "kind": "ASR %", **vals})
        index.append(f"{p['label']} [{PAPER}]")
    cols = ["source", "setting", "kind", *cats, *AVG_COLUMNS]
    return pd.DataFrame(recs, index=index, columns=cols)


def averages_table(settings: Mapping[str, pd.DataFrame], delta: float, strict: bool = True,
                   n_boot: int = 1000, seed: int = 0, paper: dict | None = None) -> pd.DataFrame:
    """The seen / unseen averages of every setting, both ways, with bootstrap 95% intervals.

    Columns: ``source``, ``setting``, ``train seed`` (``—`` for an untrained setting; for a
    trained one a row per seed, then ``mean`` whose ``lo`` / ``hi`` are the lowest and highest
    seed and whose counts are each seed's where they differ), ``split``, ``average`` (``category-averaged (paper AVG)`` or ``sample-weighted
    (released)``), ``ASR %``, ``lo``, ``hi`` (clustered bootstrap 95%), ``n episodes``,
    ``n categories``, ``n instances``. The paper's AVG values (no interval) follow as
    :data:`PAPER` rows.
    """
    recs: list[dict[str, Any]] = []
    kinds = (("category-averaged (paper AVG)", "category_averaged", "ca_lo", "ca_hi"),
             ("sample-weighted (released)", "sample_weighted", "sw_lo", "sw_hi"))
    for setting, rows in settings.items():
        if rows is None or len(rows) == 0:
            continue
        parts = seed_parts(rows)
        avs = [(s, split_averages(r, delta, strict, n_boot, seed)) for s, r in parts]
        for split in ("seen", "unseen"):
            for kind, key, lo, hi in kinds:
                for s, av in avs:
                    a = av[split]
                    recs.append({"source": MEASURED, "setting": setting,
                                 "train seed": "—" if s is None else str(s), "split": split,
                                 "average": kind, "ASR %": a[key], "lo": a[lo], "hi": a[hi],
                                 "n episodes": a["n"], "n categories": a["n_categories"],
                                 "n instances": a.get("n_instances", math.nan)})
                if len(avs) > 1:
                    v = [av[split][key] for _, av in avs]
                    each = [av[split] for _, av in avs]
                    recs.append({"source": MEASURED, "setting": setting, "train seed": "mean",
                                 "split": split, "average": kind, "ASR %": _mean(v),
                                 "lo": min(v), "hi": max(v),
                                 "n episodes": _n_runs([a["n"] for a in each]),
                                 "n categories": _n_runs([a["n_categories"] for a in each]),
                                 "n instances": _n_runs([a.get("n_instances", 0) for a in each])})
    for setting, p in ((paper or {}).get("table1") or {}).items():
        for split in ("seen", "unseen"):
            recs.append({"source": PAPER, "setting": setting, "train seed": "—", "split": split,
                         "average": "category-averaged (paper AVG)",
                         "ASR %": float(p[f"{split}_avg"]), "lo": math.nan, "hi": math.nan,
                         "n episodes": math.nan, "n categories": 20 if split == "seen" else 10,
                         "n instances": math.nan})
    return pd.DataFrame(recs, columns=["source", "setting", "train seed", "split", "average",
                                       "ASR %", "lo", "hi", "n episodes", "n categories",
                                       "n instances"])


def present_categories(t1: pd.DataFrame, categories: Sequence[str] | None = None
                       ) -> tuple[list[str], list[str]]:
    """``(with episodes, absent)``: the categories (of ``categories``, default all 30, in order)
    where some measured row of :func:`table1` has episodes, and those where none has (a partial
    asset library); with no measured rows every category counts as present."""
    cats = list(categories or category_names())
    n = t1[(t1.kind == "n") & (t1.source == MEASURED)]
    if not len(n):
        return cats, []
    has = {c for c in cats if c in n and (n[c].fillna(0) > 0).any()}
    return [c for c in cats if c in has], [c for c in cats if c not in has]


def format_table1(t1: pd.DataFrame, split: str | None = None) -> pd.DataFrame:
    """Strings for display: measured ASR to 1 decimal, the paper's to 2, ``n`` as integers.
    Categories with no episodes in any measured row are left out (:func:`present_categories`).

    Args:
        t1: :func:`table1`'s frame.
        split: ``seen`` or ``unseen`` keeps that split's categories and averages only.
    """
    cats, _ = present_categories(t1)
    if split is not None:
        cats = [c for c in cats if get_category(c).split == split]
        avg = [a for a in AVG_COLUMNS if a.startswith(split)]
    else:
        avg = list(AVG_COLUMNS)
    cols = [*cats, *avg]
    out = pd.DataFrame(index=t1.index, columns=["source", *cols], dtype=object)
    for idx, r in t1.iterrows():
        out.loc[idx, "source"] = r["source"]
        for c in cols:
            v = r[c]
            if v != v:
                out.loc[idx, c] = "—"
            elif r["kind"] == "n":
                out.loc[idx, c] = f"{int(v)}"
            else:
                out.loc[idx, c] = f"{v:.2f}" if r["source"] == PAPER else f"{v:.1f}"
    return out


# ----------------------------------------------------------------------------------- Table 2
def _seen_unseen(rows: pd.DataFrame, delta: float, strict: bool, n_boot: int, seed: int
                 ) -> dict[str, Any]:
    """Seen / unseen cells; rows of several training seeds give the mean over seeds, and the
    interval cell lists each seed's interval."""
    parts = seed_parts(rows)
    avs = [split_averages(r, delta, strict, n_boot, seed) for _, r in parts]
    out: dict[str, Any] = {}
    for s in ("seen", "unseen"):
        a = avs[0][s]
        out[f"{s} ASR % (cat-avg)"] = _mean([v[s]["category_averaged"] for v in avs])
        if len(avs) > 1:
            out[f"{s} 95% CI"] = ("seeds " + " ".join(
                f"{v[s]['category_averaged']:.1f} [{v[s]['ca_lo']:.1f}, {v[s]['ca_hi']:.1f}]"
                for v in avs) if a["n"] else "—")
        else:
            out[f"{s} 95% CI"] = (f"[{a['ca_lo']:.1f}, {a['ca_hi']:.1f}]" if a["n"] else "—")
        out[f"{s} ASR % (sample-weighted)"] = _mean([v[s]["sample_weighted"] for v in avs])
        out[f"n {s}"] = a["n"]
    return out


def seed_pairs(rows: pd.DataFrame, reference: pd.DataFrame
               ) -> list[tuple[pd.DataFrame, pd.DataFrame]]:
    """The (rows, reference) pairs a paired difference compares, one episode row on each side:
    seed with the same seed when both are trained over seeds, a one-run side against each seed
    of the other, and the two runs when neither has seeds."""
    a, b = seed_parts(rows), seed_parts(reference)
    if a[0][0] is not None and b[0][0] is not None:
        ref = dict(b)
        return [(r, ref[s]) for s, r in a if s in ref]
    return [(r, q) for _, r in a for _, q in b]


def _paired_cells(run: AblationRun | None, ref: AblationRun | None, delta: float, strict: bool,
                  n_boot: int, seed: int) -> dict[str, Any]:
    """Paired-difference cells of ``run`` against ``ref`` (the full method): per split
    ``Δ <split> (pp)`` with its interval, then over both splits the McNemar p and the MDE."""
    cols = {"Δ seen (pp)": math.nan, "Δ seen 95% CI": "—", "Δ unseen (pp)": math.nan,
            "Δ unseen 95% CI": "—", "McNemar p": math.nan, "MDE (pp)": math.nan,
            "pairs": math.nan}
    if run is None or ref is None or not len(run.rows) or not len(ref.rows):
        return cols
    if run.item == ref.item:
        return {**cols, "Δ seen 95% CI": "(reference)", "Δ unseen 95% CI": "(reference)"}
    pairs = seed_pairs(run.rows, ref.rows)
    for split in ("seen", "unseen"):
        ds = [paired_difference(a, b, delta, strict, n_boot, seed, split) for a, b in pairs]
        ds = [d for d in ds if d["n_pairs"]]
        if ds:
            cols[f"Δ {split} (pp)"] = _mean([d["diff"] for d in ds])
            cols[f"Δ {split} 95% CI"] = " ".join(f"[{d['lo']:+.1f}, {d['hi']:+.1f}]" for d in ds)
    ds = [d for d in (paired_difference(a, b, delta, strict, n_boot, seed) for a, b in pairs)
          if d["n_pairs"]]
    if not ds:  # no episode (or no training seed) in common
        return cols
    cols.update({"McNemar p": max(d["mcnemar_p"] for d in ds),
                 "MDE (pp)": _mean([d["mde"] for d in ds]), "pairs": ds[0]["n_pairs"]})
    return cols


_NO_PAIRS = {"diff": math.nan, "lo": math.nan, "hi": math.nan, "mcnemar_p": math.nan,
             "mde": math.nan, "n_pairs": 0}


def _paired_over_seeds(rows: pd.DataFrame, reference: pd.DataFrame, delta: float, strict: bool,
                       n_boot: int, seed: int) -> dict[str, float]:
    """One paired difference over :func:`seed_pairs`: the mean difference and MDE, the widest
    of the pairs' intervals and the largest McNemar p (one pair: that pair's)."""
    ds = [d for d in (paired_difference(a, b, delta, strict, n_boot, seed)
                      for a, b in seed_pairs(rows, reference)) if d["n_pairs"]]
    if not ds:
        return {**_NO_PAIRS}
    return {"diff": _mean([d["diff"] for d in ds]), "lo": min(d["lo"] for d in ds),
            "hi": max(d["hi"] for d in ds), "mcnemar_p": max(d["mcnemar_p"] for d in ds),
            "mde": _mean([d["mde"] for d in ds]), "n_pairs": ds[0]["n_pairs"]}


def _generator_label(run: AblationRun) -> str:
    b = short_backends(run.rows)
    g = b.get("generator") or (run.summary.get("generator") or "—")
    return str(g).split(" (")[0]


def table2(runs: Sequence[AblationRun], paper: dict, delta: float, strict: bool = True,
           n_boot: int = 1000, seed: int = 0) -> pd.DataFrame:
    """Table 2: the component rows then the backbone rows; measured, then the paper's.

    Skipped or missing items are kept as rows with their reason in ``note`` and no numbers.
    Columns: ``block``, ``row``, ``source``, ``item``, seen / unseen ASR (category-averaged with
    its bootstrap interval, and sample-weighted), ``n seen``, ``n unseen``,
    ``episodes/category``, ``generator``, ``setting``, ``note``.
    """
    by_item = {r.item: r for r in runs}
    ref = by_item.get("components-full")
    p2 = paper.get("table2") or {}
    recs: list[dict[str, Any]] = []
    blocks = (("components", "Main component ablation (zero-shot)", COMPONENTS),
              ("backbones", "Generator backbones", BACKBONES))
    empty = _seen_unseen(pd.DataFrame(), delta, strict, n_boot, seed)
    for group, block, names in blocks:
        for name in names:
            run = by_item.get(f"{group}-{name}")
            if run is None:
                continue
            if group == "components":
                label = p2.get("components", {}).get(name, {}).get("label", name)
            else:
                label = pose_generator(name).label
            ok = len(run.rows) > 0
            nums = _seen_unseen(run.rows, delta, strict, n_boot, seed) if ok else empty
            note = run.summary.get("skipped") or ""
            if ok and group == "components" and name == "no_retrieval":
                note = "ManipLLM-style: the MLLM fine-tuned with no reference (baseline manipllm)"
                others = sorted({str(r.summary.get("generator")) for r in runs
                                 if r.item.startswith("components-") and len(r.rows)
                                 and r.item != run.item} - {"mllm_lora"})
                if others:
                    note += (f"; NOT the generator of the rows below ({', '.join(others)}): "
                             "set ablate.components_backbone: mllm_lora for one generator")
            if ok and run.summary.get("incomplete"):
                note = f"INCOMPLETE: {run.summary['incomplete']}"
            recs.append({"block": block, "row": label, "source": MEASURED, "item": run.item,
                         **nums, **_paired_cells(run if ok else None, ref, delta, strict,
                                                 n_boot, seed),
                         "episodes/category": run.summary.get("episodes_per_category"),
                         "generator": _generator_label(run) if ok else "—",
                         "setting": run.summary.get("setting", "—"),
                         "note": f"skipped: {note}" if not ok else note})
        if group == "components":
            prow = [(v["label"], v) for v in (p2.get("components") or {}).values()]
            setting = "zero_shot"
            gen = "Qwen2-VL-7B-Instruct"
        else:
            prow = [(v["label"], v) for v in (p2.get("backbones") or [])]
            setting = "all"
            gen = "(the row)"
        for label, v in prow:
            recs.append({"block": block, "row": label, "source": PAPER, "item": "—",
                         **_paired_cells(None, None, delta, strict, n_boot, seed),
                         **{**empty, "seen ASR % (cat-avg)": float(v["seen"]),
                            "unseen ASR % (cat-avg)": float(v["unseen"]),
                            "seen 95% CI": "—", "unseen 95% CI": "—",
                            "n seen": math.nan, "n unseen": math.nan},
                         "episodes/category": None, "generator": gen, "setting": setting,
                         "note": ""})
    cols = ["block", "row", "source", "item", "seen ASR % (cat-avg)", "seen 95% CI",
            "seen ASR % (sample-weighted)", "unseen ASR % (cat-avg)", "unseen 95% CI",
            "unseen ASR % (sample-weighted)", "n seen", "n unseen", *PAIRED_COLUMNS,
            "episodes/category", "generator", "setting", "note"]
    return pd.DataFrame(recs, columns=cols)


#: The paired-difference columns of Table 2 and the sweeps (against the full method).
PAIRED_COLUMNS = ("Δ seen (pp)", "Δ seen 95% CI", "Δ unseen (pp)", "Δ unseen 95% CI",
                  "McNemar p", "MDE (pp)", "pairs")


def format_table2(t2: pd.DataFrame) -> pd.DataFrame:
    """Table 2 for display: ``ASR [95% CI]`` cells, the paper's values to 2 decimals."""
    f = _fmt(t2)
    out = pd.DataFrame({"block": [b.split(" ")[0].replace("Main", "components")
                                  .replace("Generator", "backbones") for b in t2.block],
                        "row": t2.row, "source": t2.source, "item": t2["item"]})
    for s in ("seen", "unseen"):
        ci = t2[f"{s} 95% CI"]
        out[f"test {s}: cat-avg [95% CI]"] = [
            v if c in ("—", None) else f"{v} {c}"
            for v, c in zip(f[f"{s} ASR % (cat-avg)"], ci, strict=True)]
        out[f"test {s}: sample-weighted"] = f[f"{s} ASR % (sample-weighted)"]
    out["n seen / unseen"] = [f"{a} / {b}" for a, b in zip(f["n seen"], f["n unseen"],
                                                           strict=True)]
    for s in ("seen", "unseen"):
        out[f"Δ {s} vs full (pp) [95% CI]"] = [
            c if v == "—" else f"{v} {c}"
            for v, c in zip(f[f"Δ {s} (pp)"], t2[f"Δ {s} 95% CI"], strict=True)]
    out["McNemar p"] = [p if p == "—" else f"{float(p):.3f}" for p in
                        t2["McNemar p"].map(lambda x: "—" if x != x else x)]
    out["MDE (pp)"] = f["MDE (pp)"]
    for c in ("generator", "setting", "note"):
        out[c] = f[c]
    return out


# ----------------------------------------------------------------------------------- sweeps
def sweep_table(runs: Sequence[AblationRun], delta: float, strict: bool = True,
                n_boot: int = 1000, seed: int = 0) -> pd.DataFrame:
    """The top-n and K sweeps (seen split): one row per item that ran.

    Columns: ``group`` (``top_n`` / ``k``), ``value``, ``n``, ``successes``, ``ASR %``
    (sample-weighted) with its Wilson 95% ``lo`` / ``hi``, ``ASR % (cat-avg)`` with its clustered
    bootstrap 95% ``ca_lo`` / ``ca_hi``, ``n categories``; the paired difference against the sweep
    point of the full method's value (``components-full``'s ``top_n`` / ``k``, on the same
    episodes): ``Δ vs default (pp)`` with ``Δ lo`` / ``Δ hi``, ``McNemar p``, ``MDE (pp)``,
    ``reference``; ``s/episode`` (mean wall time of an episode).
    """
    col = success_column(delta)
    recs: list[dict[str, Any]] = []
    by_item = {r.item: r for r in runs}
    full = by_item.get("components-full")
    refs: dict[str, AblationRun] = {}
    for group in ("top_n", "k"):
        default = full.summary.get(group) if full is not None else None
        for r in runs:
            if r.summary.get("group") == group and default is not None and \
                    int(r.summary.get("value", -1)) == int(default) and len(r.rows):
                refs[group] = r
    for run in runs:
        group = run.summary.get("group")
        if group not in ("top_n", "k") or len(run.rows) == 0:
            continue
        ref = refs.get(group)
        if ref is None:
            pd_ = {**_NO_PAIRS}
        elif ref.item == run.item:
            pd_ = {"diff": 0.0, "lo": 0.0, "hi": 0.0, "mcnemar_p": math.nan, "mde": math.nan,
                   "n_pairs": len(run.rows)}
        else:
            pd_ = _paired_over_seeds(run.rows, ref.rows, delta, strict, n_boot, seed)
        rows = _executed(run.rows, strict)
        k, n = int(rows[col].sum()), int(len(rows))
        lo, hi = wilson_interval(k, n)
        av = split_averages(run.rows, delta, strict, n_boot, seed)["all"]
        recs.append({"group": group, "value": int(run.summary["value"]), "n": n, "successes": k,
                     "ASR %": _pct(k / n) if n else math.nan, "lo": _pct(lo), "hi": _pct(hi),
                     "ASR % (cat-avg)": av["category_averaged"], "ca_lo": av["ca_lo"],
                     "ca_hi": av["ca_hi"], "n categories": av["n_categories"],
                     "Δ vs default (pp)": pd_["diff"], "Δ lo": pd_["lo"], "Δ hi": pd_["hi"],
                     "McNemar p": pd_["mcnemar_p"], "MDE (pp)": pd_["mde"],
                     "reference": ref.item if ref is not None else "—",
                     "s/episode": float(run.rows.wall_s.mean()) if "wall_s" in run.rows else
                     math.nan})
    cols = ["group", "value", "n", "successes", "ASR %", "lo", "hi", "ASR % (cat-avg)", "ca_lo",
            "ca_hi", "n categories", "Δ vs default (pp)", "Δ lo", "Δ hi", "McNemar p",
            "MDE (pp)", "reference", "s/episode"]
    df = pd.DataFrame(recs, columns=cols)
    return df.sort_values(["group", "value"], ascending=[False, True]).reset_index(drop=True)


# ----------------------------------------------------------------------------------- outcomes
def _n_runs(counts: Sequence[int]) -> int | str:
    """Episodes per run: the count when every training seed ran as many, else each seed's
    (``38/14/30``: local keeps a different subset of All's episodes per seed)."""
    return counts[0] if len(set(counts)) == 1 else "/".join(str(c) for c in counts)


def failure_table(settings: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """Why episodes failed, per setting: the share (%) of episodes of each outcome (``success``
    or a failure reason of :data:`robmrag.sim.success.FAILURE_REASONS`), averaged over training
    seeds, and ``n`` episodes per run."""
    from robmrag.sim.success import FAILURE_REASONS

    order = ["success", *FAILURE_REASONS, "timeout", "crashed"]
    recs = []
    for setting, rows in settings.items():
        if rows is None or not len(rows) or "failure" not in rows:
            continue
        parts = seed_parts(rows)
        counts = [r.failure.fillna("success").astype(str).value_counts() for _, r in parts]
        outcomes = set().union(*(set(vc.index) for vc in counts))
        rec = {"setting": setting, "n": _n_runs([len(r) for _, r in parts]),
               "seeds": len(parts) if parts[0][0] is not None else "—"}
        # every seed's share of every outcome, 0 where that seed had none of it
        rec.update({k: _mean([100.0 * float(vc.get(k, 0)) / len(r)
                              for vc, (_, r) in zip(counts, parts, strict=True)])
                    for k in outcomes})
        recs.append(rec)
    df = pd.DataFrame(recs)
    cols = ["setting", "n", "seeds"] + [c for c in order if c in df] + sorted(
        c for c in df if c not in order and c not in ("setting", "n", "seeds"))
    return df.reindex(columns=cols).fillna(0.0) if len(df) else df


def delta_table(settings: Mapping[str, pd.DataFrame], deltas: Sequence[float],
                strict: bool = True) -> pd.DataFrame:
    """ASR (%) at every delta, per setting and split (sample-weighted, mean over training
    seeds): how much of the success is a part that moved by more than each threshold."""
    recs = []
    for setting, rows in settings.items():
        if rows is None or not len(rows):
            continue
        parts = seed_parts(rows)
        for split in ("seen", "unseen", "all"):
            rec: dict[str, Any] = {"setting": setting, "split": split}
            for d in deltas:
                col = success_column(d)
                vals = []
                for _, r in parts:
                    r = _executed(r, strict)
                    if split != "all":
                        r = r[r.split == split]
                    if len(r) and col in r:
                        vals.append(100.0 * float(r[col].mean()))
                rec[f"ASR % at delta {d:g}"] = _mean(vals)
            rec["n"] = _n_runs([int((r.split == split).sum()) if split != "all" else len(r)
                                for _, r in parts])
            recs.append(rec)
    return pd.DataFrame(recs)


def detectable_effect(t2: pd.DataFrame, sweeps: pd.DataFrame) -> dict[str, float]:
    """The smallest difference (pp) the ablations can detect: the median and range of the
    measured rows' MDE in Table 2 and in the sweeps."""
    out: dict[str, float] = {}
    for name, col in (("table2", t2.get("MDE (pp)")), ("sweeps", sweeps.get("MDE (pp)"))):
        v = [float(x) for x in (col if col is not None else []) if x == x]
        if v:
            v.sort()
            out[f"{name}_median"] = v[len(v) // 2]
            out[f"{name}_min"], out[f"{name}_max"] = v[0], v[-1]
    return out


# ----------------------------------------------------------------------------------- backends
#: Labels of the generators of the finetune stage's validation (robmrag.generate.validation).
VALIDATION_LABELS = {"transfer": "transfer generator (zero-shot row's)",
                     "copy_reference": "reference pose copied",
                     "mllm": "fine-tuned MLLM, parsed answer (All row's)",
                     "mllm_head": "fine-tuned MLLM, pose head"}


def validation_table(rows: pd.DataFrame, delta: float, n_boot: int = 1000) -> pd.DataFrame:
    """The finetune stage's validation: each generator's contact error and simulated ASR on the
    held-out train instances, and its paired difference against the transfer generator.

    Args:
        rows: ``<data_dir>/finetune/validation.jsonl`` rows.
        delta: The success threshold.
        n_boot: Bootstrap resamples (instance-clustered).

    Returns:
        One row per generator and training seed (the untrained ones once).
    """
    from robmrag.generate.validation import summarize

    if not len(rows):
        return pd.DataFrame()
    s = summarize(rows, [delta], n_boot)
    d = f"{delta:g}"
    out = []

    def add(gen: str, seed: str | None, m: dict[str, Any]) -> None:
        r = m[f"success@{d}"]
        p = s["paired"].get(gen if seed is None else f"{gen}@seed{seed}", {}).get(d)
        out.append({
            "generator": VALIDATION_LABELS.get(gen, gen), "seed": "" if seed is None else seed,
            "n episodes": m["n"], "n instances": m["n_instances"],
            "contact error (% of side)": math.nan if m["contact_err_mean"] is None
            else 100.0 * m["contact_err_mean"], "no action": m["no_action"],
            "ASR %": _pct(r["rate"]), "lo": _pct(r["lo"]), "hi": _pct(r["hi"]),
            "vs transfer (pp)": math.nan if p is None else p["diff"],
            "diff lo": math.nan if p is None else p["lo"],
            "diff hi": math.nan if p is None else p["hi"],
            "McNemar p": "" if p is None else f"{p['mcnemar_p']:.3f}"})

    for g in ("transfer", "copy_reference"):
        if g in s["generators"]:
            add(g, None, s["generators"][g])
    for seed, per in s["per_seed"].items():
        for g in ("mllm", "mllm_head"):
            if g in per:
                add(g, seed, per[g])
    return pd.DataFrame(out)


def backends_table(sources: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """Every distinct backend (slot, description) and the runs that used it."""
    seen: dict[tuple[str, str], list[str]] = {}
    for name, rows in sources.items():
        for slot, desc in short_backends(rows).items():
            seen.setdefault((slot, str(desc)), []).append(name)
    recs = [{"slot": s, "backend": d, "used by": ", ".join(u)} for (s, d), u in seen.items()]
    return pd.DataFrame(recs, columns=["slot", "backend", "used by"]).sort_values(
        ["slot", "backend"]).reset_index(drop=True)


def reference_sources(rows: pd.DataFrame) -> dict[str, int]:
    """How often each KB source gave the reference (``none``: no reference)."""
    if len(rows) == 0 or "reference_source" not in rows:
        return {}
    vc = rows.reference_source.fillna("none").value_counts().sort_index()
    return {str(k): int(v) for k, v in vc.items()}


# ----------------------------------------------------------------------------------- rendering
#: Columns shown as integers.
INT_COLUMNS = frozenset({"n", "successes", "n categories", "n episodes", "n instances", "n seen",
                         "n unseen", "seeds",
                         "episodes/category", "value", "pairs", "no action"})


def _fmt(df: pd.DataFrame, digits: int = 1) -> pd.DataFrame:
    """Numbers as strings: ``digits`` decimals (2 on rows reported in the paper, as printed
    there), integers for :data:`INT_COLUMNS`, NaN and ``None`` as an em dash."""
    out = df.copy().astype(object)
    paper_row = (out["source"] == PAPER).tolist() if "source" in out else [False] * len(out)
    for c in out.columns:
        vals: list[Any] = []
        for v, is_paper in zip(out[c], paper_row, strict=True):
            if v is None or (isinstance(v, numbers.Real) and math.isnan(float(v))):
                vals.append("—")
            elif isinstance(v, numbers.Real) and not isinstance(v, bool):
                vals.append(f"{int(v)}" if c in INT_COLUMNS else
                            f"{float(v):.{2 if is_paper else digits}f}")
            else:
                vals.append(v)
        out[c] = vals
    return out


def display_frame(df: pd.DataFrame, digits: int = 1) -> pd.DataFrame:
    """``df`` with numbers as strings (``digits`` decimals, NaN as an em dash) for display."""
    return _fmt(df, digits)


def to_markdown(df: pd.DataFrame, digits: int = 1, index: bool = True) -> str:
    """A GitHub Markdown table (numbers already formatted where strings)."""
    return _fmt(df, digits).to_markdown(index=index, disable_numparse=True)


def to_latex(df: pd.DataFrame, caption: str, label: str, digits: int = 1,
             index: bool = True, resize: bool = False) -> str:
    """A booktabs LaTeX table (``resize``: scaled to the text width)."""
    body = _fmt(df, digits).to_latex(index=index, escape=True)
    if resize:
        body = "\\resizebox{\\textwidth}{!}{%\n" + body + "}\n"
    cap = caption.replace("%", "\\%").replace("_", "\\_")
    return ("\\begin{table*}[t]\n\\centering\n" + body + f"\\caption{{{cap}}}\n"
            f"\\label{{{label}}}\n\\end{{table*}}\n")


def compact(df: pd.DataFrame, font_px: int = 11) -> Any:
    """A pandas ``Styler`` of ``df`` with small type (wide tables fit a report page)."""
    props = f"font-size: {font_px}px; padding: 2px 4px;"
    return df.style.set_table_styles([{"selector": "td, th", "props": props}])
