"""The benchmark's metrics: strict denominators, pooling rules, intervals."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from robmrag.evaluate.metrics import per_category, pooled, summarize, wilson_interval


def _rows() -> pd.DataFrame:
    rows = []
    # Safe (seen): 3/4 succeed; one crash counts as a failure.
    for i, (s, f) in enumerate([(1, None), (1, None), (1, None), (0, "crash")]):
        rows.append({"category": "Safe", "success@0.01": s, "failure": f, "i": i})
    # Door (seen): 0/2, both executed.
    rows += [{"category": "Door", "success@0.01": 0, "failure": "no_motion"}] * 2
    # Printer (unseen in RobMRAG's split, "seen" in the released pooling): 1/1.
    rows.append({"category": "Printer", "success@0.01": 1, "failure": None})
    # Toilet (unseen): 0/1 unparseable.
    rows.append({"category": "Toilet", "success@0.01": 0, "failure": "bad_action"})
    return pd.DataFrame(rows)


def test_wilson_interval_contains_the_rate_and_handles_zero_n() -> None:
    lo, hi = wilson_interval(3, 4)
    assert lo < 0.75 < hi and 0 <= lo and hi <= 1
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    assert wilson_interval(0, 10)[0] == 0.0


def test_per_category_strict_counts_every_row() -> None:
    t = per_category(_rows(), 0.01)
    assert t.loc["Safe", "n"] == 4 and t.loc["Safe", "asr"] == pytest.approx(0.75)
    assert t.loc["Toilet", "asr"] == 0.0
    assert math.isnan(t.loc["Laptop", "asr"]) and t.loc["Laptop", "n"] == 0
    assert list(t.index[:3]) == ["Safe", "Door", "Display"]  # RobMRAG order
    loose = per_category(_rows(), 0.01, strict=False)
    assert loose.loc["Safe", "asr"] == 1.0 and loose.loc["Toilet", "n"] == 0


def test_pooled_sample_weighted_vs_category_averaged_and_released_pooling() -> None:
    p = pooled(_rows(), 0.01, n_boot=200)
    assert p["seen"]["sample_weighted"] == pytest.approx(3 / 6)
    assert p["seen"]["category_averaged"] == pytest.approx((0.75 + 0.0) / 2)
    assert p["unseen"]["sample_weighted"] == pytest.approx(1 / 2)
    assert p["seen"]["sw_lo"] <= p["seen"]["sample_weighted"] <= p["seen"]["sw_hi"]
    r = pooled(_rows(), 0.01, released_pooling=True, n_boot=50)
    assert r["seen"]["n"] == 7 and r["unseen"]["n"] == 1


def test_summarize_reports_failures_and_each_delta() -> None:
    s = summarize(_rows().assign(**{"success@0.1": 0}), [0.01, 0.1], n_boot=20)
    assert s["n_episodes"] == 8 and s["failures"]["crash"] == 1
    assert set(s["deltas"]) == {"0.01", "0.1"}
    assert s["deltas"]["0.1"]["pooled_strict"]["all"]["sample_weighted"] == 0.0


def test_pooled_intervals_do_not_depend_on_the_order_of_the_rows() -> None:
    """Workers write rows as they finish; the same rows in another order give the same CIs."""
    import numpy as np

    rng = np.random.default_rng(3)
    rows = pd.DataFrame([{"episode_id": f"{c}/pg{i:04d}/t0", "category": c,
                          "success@0.01": int(rng.random() < 0.6), "failure": None}
                         for c in ("Safe", "Door", "Toilet") for i in range(9)])
    a = pooled(rows, 0.01, n_boot=300)
    for k in range(3):
        shuffled = rows.sample(frac=1.0, random_state=k).reset_index(drop=True)
        assert pooled(shuffled, 0.01, n_boot=300) == a


def test_timing_summary_takes_medians_of_steps_and_parts() -> None:
    from robmrag.stages.evaluate import timing_summary

    rows = pd.DataFrame({
        "retrieval_ms": [10.0, 30.0, 20.0],
        "refine_ms": [None, 100.0, 300.0],  # refinement ran in two episodes
        "retrieval_parts_ms": [{"encode_image": 4.0, "imd": 1.0}, {"encode_image": 8.0},
                               {"encode_image": 6.0, "imd": 3.0}],
        "refine_parts_ms": [None, {"render": 10.0}, {"render": 30.0}],
        "wall_s": [1.0, 2.0, 4.0],
    })
    t = timing_summary(rows)
    assert t["retrieval_ms"] == 20.0 and t["refine_ms"] == 200.0
    # a part missing from a row is not a zero
    assert t["retrieval_parts_ms"] == {"encode_image": 6.0, "imd": 2.0}
    assert t["refine_parts_ms"] == {"render": 20.0}
    assert t["episode_wall_s"] == 2.0
    assert "generate_ms" not in t


def _instances(rates: dict[str, list[float]], per_instance: int = 6) -> pd.DataFrame:
    recs = []
    for cat, rs in rates.items():
        for i, r in enumerate(rs):
            k = int(round(r * per_instance))
            for e in range(per_instance):
                recs.append({"episode_id": f"{cat}/i{i}/{e:02d}", "category": cat,
                             "instance_id": f"i{i}", "failure": None if e < k else "no_motion",
                             "success@0.01": e < k})
    return pd.DataFrame(recs)


def test_intervals_are_clustered_by_instance():
    """Instances that differ widen the interval: the episodes of one instance are not
    independent. An episode-level bootstrap of the same rows is narrower."""
    from robmrag.evaluate.metrics import cluster_bootstrap

    rows = _instances({"Safe": [1.0, 0.0, 1.0, 0.0], "Door": [1.0, 0.0, 1.0, 0.0]})
    p = pooled(rows, 0.01, n_boot=400)["seen"]
    assert p["n_instances"] == 8 and p["sample_weighted"] == 0.5
    flat = rows.assign(instance_id=rows.episode_id)  # every episode its own cluster
    q = pooled(flat, 0.01, n_boot=400)["seen"]
    assert (p["sw_hi"] - p["sw_lo"]) > 1.5 * (q["sw_hi"] - q["sw_lo"])
    # identical instances: the clustered interval is as narrow as the data allow
    same = _instances({"Safe": [0.5, 0.5, 0.5, 0.5]})
    sw, _ = cluster_bootstrap([[v for v in [same["success@0.01"].to_numpy(float)[i * 6:(i + 1) * 6]
                                           for i in range(4)]]], 300)
    assert 0.2 < sw.mean() < 0.8


def test_paired_difference_and_mcnemar():
    from robmrag.evaluate.metrics import mcnemar_p, paired_difference

    ref = _instances({"Safe": [0.5, 0.5, 0.5, 0.5], "Door": [0.5, 0.5, 0.5, 0.5]})
    same = paired_difference(ref, ref, 0.01, n_boot=200)
    assert same["n_pairs"] == 48 and same["diff"] == 0 and same["lo"] == same["hi"] == 0
    assert same["mcnemar_p"] == 1.0 and same["better"] == same["worse"] == 0
    # a method that also opens every failed episode of two instances
    better = ref.copy()
    gain = better.instance_id.isin(["i0", "i1"]) & (better.category == "Safe")
    better.loc[gain, "success@0.01"] = True
    d = paired_difference(better, ref, 0.01, n_boot=500)
    assert d["better"] == 6 and d["worse"] == 0
    assert d["diff"] == pytest.approx(100 * 6 / 48) and d["lo"] <= d["diff"] <= d["hi"]
    assert d["mcnemar_p"] == pytest.approx(2 * 0.5**6) and d["mde"] > 0
    # only the shared episodes are compared
    assert paired_difference(better.iloc[:10], ref, 0.01, n_boot=50)["n_pairs"] == 10
    assert mcnemar_p(0, 0) == 1.0 and mcnemar_p(10, 10) == 1.0
