"""Manipulation metrics: average success rate (ASR) per category, pooled means, intervals.

Every test episode is one row; a crash, an unparseable answer or an off-object contact is a
failure in the **strict** denominator (all rows). The **compatible** denominator, as the released
scripts effectively use, drops rows whose answer could not be executed (``failure`` in
``NOT_EXECUTED``); both are reported, strict first.

Pooled means over a split come two ways: **sample-weighted** (all rows of the split together, as
the released ``cal_test_mani_succ_rate.py`` does) and **category-averaged** (the mean of
per-category rates, as the paper's tables' AVG columns). The released aggregation also pools
Printer into "seen" (``released_pooling``). Intervals: Wilson 95% per category (few samples),
stratified bootstrap 95% for pooled means.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from robmrag.assets.categories import category_names, get_category, released_seen_pool

#: Failures that mean no pull was executed (dropped by the "compatible" denominator only).
NOT_EXECUTED = ("bad_action", "off_object", "not_movable", "crash")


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
        n_boot: Bootstrap resamples (episodes resampled within each category).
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
            out[name] = {"n": 0, "n_categories": 0, "sample_weighted": math.nan,
                         "category_averaged": math.nan, "sw_lo": math.nan, "sw_hi": math.nan,
                         "ca_lo": math.nan, "ca_hi": math.nan}
            continue
        groups = [g[col].to_numpy(dtype=float) for _, g in sub.groupby("category", sort=True)]
        sw = float(np.concatenate(groups).mean())
        ca = float(np.mean([g.mean() for g in groups]))
        boots_sw, boots_ca = np.empty(n_boot), np.empty(n_boot)
        for b in range(n_boot):
            res = [g[rng.integers(0, len(g), len(g))] for g in groups]
            boots_sw[b] = np.concatenate(res).mean()
            boots_ca[b] = np.mean([r.mean() for r in res])
        out[name] = {
            "n": int(len(sub)), "n_categories": len(groups),
            "sample_weighted": sw, "category_averaged": ca,
            "sw_lo": float(np.percentile(boots_sw, 2.5)), "sw_hi": float(np.percentile(boots_sw, 97.5)),
            "ca_lo": float(np.percentile(boots_ca, 2.5)), "ca_hi": float(np.percentile(boots_ca, 97.5)),
        }
    return out


def summarize(rows: pd.DataFrame, deltas: Sequence[float], n_boot: int = 1000) -> dict:
    """The metrics JSON of one evaluation: per delta, per-category and pooled ASR (strict and
    compatible, RobMRAG split and released pooling), plus failure counts."""
    out: dict = {"n_episodes": int(len(rows)),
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
