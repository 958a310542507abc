"""Manipulation metrics: average success rate (ASR) per category, pooled means, intervals.

Every test episode is one row; a crash, an unparseable answer or an off-object contact is a
failure in the **strict** denominator (all rows). The **compatible** denominator, as the released
scripts effectively use, drops rows whose answer could not be executed (``failure`` in
``NOT_EXECUTED``); both are reported, strict first.

Pooled means over a split come two ways: **sample-weighted** (all rows of the split together, as
the released ``cal_test_mani_succ_rate.py`` does) and **category-averaged** (the mean of
per-category rates, as the paper's tables' AVG columns). The released aggregation also pools
Printer into "seen" (``released_pooling``).

Intervals fit the design: episodes of one object instance are not independent (the same object,
seen again), so every bootstrap here is **clustered by instance**: within each category its
instances are resampled with replacement, then each drawn instance's episodes
(:func:`cluster_bootstrap`). Per category the table also gives the Wilson 95% interval of the
plain binomial (which ignores that clustering). An ablation row or sweep point is compared with
the full method **on the same episodes** (:func:`paired_difference`): the mean per-episode
difference with a paired clustered-bootstrap interval, McNemar's exact test on the discordant
pairs, and the smallest difference the design can detect (:data:`MDE_Z`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from robmrag.assets.categories import category_names, get_category, released_seen_pool

#: Failures that mean no pull was executed (dropped by the "compatible" denominator only).
NOT_EXECUTED = ("bad_action", "off_object", "not_movable", "crash", "crashed", "timeout")


def success_column(delta: float) -> str:
    """The row column holding success at ``delta`` (e.g. ``success@0.01``)."""
    return f"success@{delta:g}"


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (``(nan, nan)`` when ``n == 0``)."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


#: ``z_{0.975} + z_{0.80}``: a true difference of ``MDE_Z`` standard errors is detected (two-sided,
#: 5% level) with 80% power; the minimum detectable effect is ``MDE_Z * SE``.
MDE_Z = 1.959964 + 0.841621


def _clusters(df: pd.DataFrame, values: np.ndarray) -> list[list[np.ndarray]]:
    """Per category (sorted), the value arrays of its instances (sorted); episodes without an
    ``instance_id`` column are each their own instance."""
    out: list[list[np.ndarray]] = []
    inst = df["instance_id"].astype(str).to_numpy() if "instance_id" in df else (
        np.arange(len(df)).astype(str))
    cats = df["category"].astype(str).to_numpy()
    for c in sorted(set(cats)):
        sel = cats == c
        ids, vals = inst[sel], values[sel]
        out.append([vals[ids == i] for i in sorted(set(ids))])
    return out


def cluster_bootstrap(clusters: list[list[np.ndarray]], n_boot: int, seed: int = 0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Instance-clustered bootstrap of the sample-weighted and the category-averaged mean.

    Args:
        clusters: Per category (stratum), the value arrays of its instances.
        n_boot: Resamples.
        seed: Seed.

    Returns:
        ``(sample_weighted, category_averaged)``: ``(n_boot,)`` arrays of resampled means. Each
        resample draws, within every category, as many instances as it has (with replacement),
        then each drawn instance's episodes (with replacement).
    """
    rng = np.random.default_rng(seed)
    total, count = np.zeros(n_boot), np.zeros(n_boot)
    means = []
    for insts in clusters:
        m = len(insts)
        if m == 0:
            continue
        lens = np.array([len(v) for v in insts])
        width = max(1, int(lens.max()))
        pad = np.zeros((m, width))
        for i, v in enumerate(insts):
            pad[i, : len(v)] = v
        picks = rng.integers(0, m, (n_boot, m))  # instances, with replacement
        n_eps = lens[picks]  # (n_boot, m): each drawn instance's episode count
        # each drawn instance's episodes, with replacement: index floor(u * n) < n
        j = np.minimum((rng.random((n_boot, m, width)) * n_eps[..., None]).astype(np.int64),
                       width - 1)
        valid = np.arange(width) < n_eps[..., None]
        s = (pad[picks[..., None], j] * valid).sum(axis=(1, 2))
        n = n_eps.sum(axis=1)
        total, count = total + s, count + n
        with np.errstate(invalid="ignore", divide="ignore"):
            means.append(np.where(n > 0, s / np.maximum(n, 1), np.nan))
    with np.errstate(invalid="ignore", divide="ignore"):
        sw = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    if means:
        stacked = np.stack(means)
        ok = ~np.isnan(stacked)
        ca = np.where(ok.any(0), np.where(ok, stacked, 0).sum(0) / np.maximum(ok.sum(0), 1),
                      np.nan)
    else:
        ca = np.full(n_boot, np.nan)
    return sw, ca


def per_category(rows: pd.DataFrame, delta: float, strict: bool = True) -> pd.DataFrame:
    """ASR per category in the RobMRAG order: ``n``, ``successes``, ``asr``, Wilson ``lo``/``hi``."""
    col = success_column(delta)
    df = rows if strict else rows[~rows.failure.isin(NOT_EXECUTED)]
    out = []
    for cat in category_names():
        sub = df[df.category == cat]
        k, n = int(sub[col].sum()), int(len(sub))
        lo, hi = wilson_interval(k, n)
        out.append({"category": cat, "split": get_category(cat).split, "n": n, "successes": k,
                    "asr": k / n if n else math.nan, "lo": lo, "hi": hi})
    return pd.DataFrame(out).set_index("category")


def _split_of(categories: pd.Series, released: bool) -> pd.Series:
    if released:
        seen = set(released_seen_pool())
        return categories.map(lambda c: "seen" if c in seen else "unseen")
    return categories.map(lambda c: get_category(c).split)


def pooled(rows: pd.DataFrame, delta: float, strict: bool = True, released_pooling: bool = False,
           n_boot: int = 1000, seed: int = 0) -> dict[str, dict[str, float]]:
    """Seen / unseen / all pooled ASR, sample-weighted and category-averaged, with bootstrap CIs.

    Args:
        rows: One row per test episode (columns ``category``, ``failure``, ``success@<delta>``).
        delta: The success threshold.
        strict: All rows count (default); otherwise only executed rows.
        released_pooling: Pool Printer into "seen" as the released aggregation does.
        n_boot: Bootstrap resamples (:func:`cluster_bootstrap`: instances within each category,
            then their episodes).
        seed: Bootstrap seed. With ``episode_id`` in ``rows`` the result does not depend on the
            order of the rows (parallel workers write them as they finish).
    """
    col = success_column(delta)
    df = rows if strict else rows[~rows.failure.isin(NOT_EXECUTED)]
    if "episode_id" in df:  # resample in a fixed order: rows arrive in completion order
        df = df.sort_values("episode_id", kind="mergesort")
    df = df.assign(_split=_split_of(df.category, released_pooling))
    rng = np.random.default_rng(seed)
    out: dict[str, dict[str, float]] = {}
    for name, sub in (("seen", df[df._split == "seen"]), ("unseen", df[df._split == "unseen"]),
                      ("all", df)):
        if len(sub) == 0:
            out[name] = {"n": 0, "n_categories": 0, "n_instances": 0, "sample_weighted": math.nan,
                         "category_averaged": math.nan, "sw_lo": math.nan, "sw_hi": math.nan,
                         "ca_lo": math.nan, "ca_hi": math.nan}
            continue
        groups = [g[col].to_numpy(dtype=float) for _, g in sub.groupby("category", sort=True)]
        sw = float(np.concatenate(groups).mean())
        ca = float(np.mean([g.mean() for g in groups]))
        clusters = _clusters(sub, sub[col].to_numpy(dtype=float))
        boots_sw, boots_ca = cluster_bootstrap(clusters, n_boot, int(rng.integers(2**31)))
        out[name] = {
            "n": int(len(sub)), "n_categories": len(groups),
            "n_instances": int(sum(len(c) for c in clusters)),
            "sample_weighted": sw, "category_averaged": ca,
            "sw_lo": float(np.percentile(boots_sw, 2.5)), "sw_hi": float(np.percentile(boots_sw, 97.5)),
            "ca_lo": float(np.percentile(boots_ca, 2.5)), "ca_hi": float(np.percentile(boots_ca, 97.5)),
        }
    return out


def mcnemar_p(b: int, c: int) -> float:
    """McNemar's exact two-sided p-value of ``b`` and ``c`` discordant pairs (1 when none)."""
    n = b + c
    if n == 0:
        return 1.0
    from scipy.stats import binom

    return float(min(1.0, 2.0 * binom.cdf(min(b, c), n, 0.5)))


def mcnemar_min_discordant(alpha: float = 0.05) -> int:
    """The fewest discordant pairs, all one way, that McNemar's exact test calls significant at
    ``alpha`` (6 at 5%): a paired difference below ``6 / n_pairs`` is never detectable."""
    k = 1
    while mcnemar_p(k, 0) >= alpha:
        k += 1
    return k


def paired_difference(rows: pd.DataFrame, reference: pd.DataFrame, delta: float,
                      strict: bool = True, n_boot: int = 1000, seed: int = 0,
                      split: str | None = None) -> dict[str, float]:
    """``rows`` minus ``reference`` (the full method) on the episodes both ran, in ASR points.

    Args:
        rows: One method's episode rows.
        reference: The reference method's rows (matched by ``episode_id``).
        delta: The success threshold.
        strict: Every episode counts (otherwise only episodes both executed).
        n_boot: Bootstrap resamples of the paired difference (clustered by instance).
        seed: Bootstrap seed.
        split: Restrict to ``seen`` or ``unseen`` episodes (``None``: both).

    Returns:
        ``n_pairs``, ``diff`` (mean per-episode difference, sample-weighted, x100), ``lo`` /
        ``hi`` (paired clustered-bootstrap 95% interval), ``se`` (its bootstrap standard error),
        ``mde`` (:data:`MDE_Z` * ``se``: the smallest true difference detected with 80% power;
        at least :func:`mcnemar_min_discordant` / ``n_pairs``),
        ``better`` / ``worse`` (episodes only this method / only the reference succeeded on) and
        ``mcnemar_p``. NaN when no episode is shared.
    """
    col = success_column(delta)
    keep = ["episode_id", "category", col, "failure"] + (["instance_id"] if "instance_id" in rows
                                                         else [])
    a = rows[keep]
    b = reference[["episode_id", col, "failure"]].rename(columns={col: "_ref",
                                                                   "failure": "_ref_failure"})
    m = a.merge(b, on="episode_id", how="inner").sort_values("episode_id", kind="mergesort")
    if split is not None:
        from robmrag.assets.categories import get_category

        m = m[m.category.map(lambda c: get_category(c).split) == split]
    if not strict:
        m = m[~m.failure.isin(NOT_EXECUTED) & ~m._ref_failure.isin(NOT_EXECUTED)]
    nan = {k: math.nan for k in ("diff", "lo", "hi", "se", "mde", "mcnemar_p")}
    if not len(m):
        return {"n_pairs": 0, "better": 0, "worse": 0, **nan}
    x = m[col].astype(bool).to_numpy()
    y = m["_ref"].astype(bool).to_numpy()
    d = x.astype(float) - y.astype(float)
    sw, _ = cluster_bootstrap(_clusters(m, d), n_boot, seed)
    better, worse = int((x & ~y).sum()), int((~x & y).sum())
    se = float(np.nanstd(sw, ddof=1)) if n_boot > 1 else math.nan
    # the bootstrap SE is 0 when no pair is discordant; no test on n pairs detects less than
    # mcnemar_min_discordant() one-sided pairs, so that is the MDE's floor
    mde = max(MDE_Z * se, mcnemar_min_discordant() / len(m))
    return {"n_pairs": int(len(m)), "diff": 100.0 * float(d.mean()),
            "lo": 100.0 * float(np.nanpercentile(sw, 2.5)),
            "hi": 100.0 * float(np.nanpercentile(sw, 97.5)), "se": 100.0 * se,
            "mde": 100.0 * mde, "better": better, "worse": worse,
            "mcnemar_p": mcnemar_p(better, worse)}


def summarize(rows: pd.DataFrame, deltas: Sequence[float], n_boot: int = 1000) -> dict:
    """The metrics JSON of one evaluation: per delta, per-category and pooled ASR (strict and
    compatible, RobMRAG split and released pooling), plus failure counts."""
    out: dict = {"n_episodes": int(len(rows)),
                 "n_instances": int(rows[["category", "instance_id"]].drop_duplicates().shape[0])
                 if "instance_id" in rows else None,
                 "failures": {str(k): int(v) for k, v in
                              rows.failure.fillna("none").value_counts().sort_index().items()},
                 "deltas": {}}
    for d in deltas:
        out["deltas"][f"{d:g}"] = {
            "per_category": per_category(rows, d).reset_index().to_dict("records"),
            "pooled_strict": pooled(rows, d, n_boot=n_boot),
            "pooled_compatible": pooled(rows, d, strict=False, n_boot=n_boot),
            "pooled_released_split": pooled(rows, d, released_pooling=True, n_boot=n_boot),
        }
    return out
