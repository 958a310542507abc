"""The report's tables and figure from synthetic rows; the ablate items and episode subset."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from robmrag.assets.categories import category_names, get_category
from robmrag.config import params_from_dict
from robmrag.errors import ConfigError
from robmrag.evaluate.ablate_config import parse_item
from robmrag.report import figures, tables

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "robmrag" / "data" / "paper_results.yaml"
BACKENDS = {"generator": "training-free transfer (x)", "encoder_image": "EfficientNet-Lite0 "
            "(embedded default; stand-in for CLIP)"}


def _rows(n_of: dict[str, int], rate: dict[str, float], setting: str = "zero_shot",
          seed: int = 0) -> pd.DataFrame:
    """Rows with exactly round(rate * n) successes per category."""
    rng = np.random.default_rng(seed)
    recs = []
    for cat, n in n_of.items():
        k = round(rate[cat] * n)
        ok = rng.permutation([True] * k + [False] * (n - k))
        for i in range(n):
            recs.append({"episode_id": f"{cat}/x/t{i:04d}", "category": cat,
                         "split": get_category(cat).split, "setting": setting,
                         "success@0.01": bool(ok[i]), "failure": None if ok[i] else "no_motion",
                         "backends": BACKENDS, "reference_source": "sim", "wall_s": 1.0})
    return pd.DataFrame(recs)


def _all_categories(n: int = 2, rate: float = 0.5) -> pd.DataFrame:
    cats = category_names()
    return _rows(dict.fromkeys(cats, n), dict.fromkeys(cats, rate))


def test_table1_has_30_categories_in_order_then_both_averages() -> None:
    cats = category_names()
    seen = [c for c in cats if get_category(c).split == "seen"]
    unseen = [c for c in cats if get_category(c).split == "unseen"]
    # unequal n: category-averaged and sample-weighted differ
    n_of = {c: 1 for c in cats} | {seen[0]: 9, unseen[0]: 4}
    rate = {c: 0.0 for c in cats} | {seen[0]: 1.0, unseen[0]: 1.0}
    rows = _rows(n_of, rate)
    t1 = tables.table1({"zero_shot": rows}, {}, 0.01, n_boot=20)
    assert list(t1.columns[3:33]) == cats
    assert list(t1.columns[33:]) == list(tables.AVG_COLUMNS)
    asr = t1[t1.kind == "ASR %"].iloc[0]
    assert asr["seen AVG"] == pytest.approx(100 * 1 / 20)            # mean of 20 rates
    assert asr["seen mean (sample-weighted)"] == pytest.approx(100 * 9 / 28)  # 9 of 28 episodes
    assert asr["unseen AVG"] == pytest.approx(100 * 1 / 10)
    assert asr["unseen mean (sample-weighted)"] == pytest.approx(100 * 4 / 13)
    n = t1[t1.kind == "n"].iloc[0]
    assert n[seen[0]] == 9 and n[unseen[1]] == 1


def test_table1_n_row_of_seeds_with_different_episodes_sums_them() -> None:
    """Local keeps, per training seed, the rows whose contact is on the part: its seeds have
    different episodes, so its n row is their sum (and says so); seeds with the same episodes
    keep the per-seed n."""
    cats = category_names()
    a = _rows({cats[0]: 4, cats[1]: 2}, {cats[0]: 1.0, cats[1]: 0.0}).assign(train_seed=0)
    b = _rows({cats[0]: 1}, {cats[0]: 0.0}).assign(train_seed=1)
    t1 = tables.table1({"local": pd.concat([a, b])}, {}, 0.01, n_boot=20)
    n = t1[t1.kind == "n"].iloc[0]
    assert n.name.endswith("[n episodes, summed over the 2 seeds]")
    assert n[cats[0]] == 5 and n[cats[1]] == 2
    asr = t1[t1.kind == "ASR %"].iloc[0]
    assert asr[cats[0]] == pytest.approx(50.0) and asr[cats[1]] == pytest.approx(0.0)
    same = tables.table1({"all": pd.concat([a, a.assign(train_seed=1)])}, {}, 0.01, n_boot=20)
    n_same = same[same.kind == "n"].iloc[0]
    assert n_same.name.endswith("[n episodes]") and n_same[cats[0]] == 4


def test_outcome_tables_give_each_seeds_n_when_they_differ() -> None:
    cats = category_names()
    a = _rows({cats[0]: 4}, {cats[0]: 0.5}).assign(train_seed=0)
    b = _rows({cats[0]: 2}, {cats[0]: 0.5}).assign(train_seed=1)
    f = tables.failure_table({"local": pd.concat([a, b]), "zero_shot": a.drop(columns="train_seed")})
    assert list(f.n) == ["4/2", 4] and list(f.seeds) == [2, "—"]
    assert f.iloc[0]["success"] == pytest.approx(50.0)
    d = tables.delta_table({"local": pd.concat([a, b])}, [0.01]).set_index("split")
    assert d.loc["all", "n"] == "4/2" and d.loc["unseen", "n"] == 0
    avg = tables.averages_table({"local": pd.concat([a, b])}, 0.01, n_boot=20)
    mean = avg[(avg["train seed"] == "mean") & (avg.split == "seen")].iloc[0]
    assert mean["n episodes"] == "4/2" and mean["n categories"] == 1


def test_failure_shares_average_every_seed_with_zero_where_an_outcome_is_absent() -> None:
    """An outcome that only one seed has counts 0 for the others: the shares still sum to 100
    (they did not when a reason first seen in a later seed was averaged over that seed alone)."""
    cats = category_names()
    a = _rows({cats[0]: 4}, {cats[0]: 0.0}).assign(train_seed=0, failure="bad_action")
    b = _rows({cats[0]: 4}, {cats[0]: 0.0}).assign(train_seed=1, failure="off_object")
    f = tables.failure_table({"zero_shot_mllm": pd.concat([a, b])}).iloc[0]
    assert f["bad_action"] == pytest.approx(50.0) and f["off_object"] == pytest.approx(50.0)
    shares = [v for k, v in f.items() if k not in ("setting", "n", "seeds")]
    assert sum(shares) == pytest.approx(100.0)


def test_paper_rows_are_separate_labelled_and_verbatim() -> None:
    paper = tables.load_paper(PAPER)
    rows = _all_categories()
    alone = tables.table1({"zero_shot": rows}, {}, 0.01, n_boot=20)
    both = tables.table1({"zero_shot": rows}, paper, 0.01, n_boot=20)
    measured = both[both.source == tables.MEASURED]
    pd.testing.assert_frame_equal(measured, alone)  # the paper's rows change no measured value
    rep = both[both.source == tables.PAPER]
    assert len(rep) == 3 and all(tables.PAPER in i for i in rep.index)
    assert not any(tables.PAPER in i for i in measured.index)
    zs = rep[rep.setting == "zero_shot"].iloc[0]
    assert zs["Table"] == 82.75 and zs["seen AVG"] == 49.25
    assert math.isnan(zs["seen mean (sample-weighted)"])  # the paper gives no such mean
    # the transcription is self-consistent: its AVG is the mean of its categories
    for s, p in paper["table1"].items():
        vals = [p["categories"][c] for c in category_names() if get_category(c).split == "seen"]
        assert np.mean(vals) == pytest.approx(p["seen_avg"], abs=0.006), s
    fmt = tables.format_table1(both, "unseen")
    assert list(fmt.columns[1:11]) == [c for c in category_names()
                                       if get_category(c).split == "unseen"]
    assert fmt.loc[rep.index[0], "Table"] == "82.75"


def test_averages_table_has_intervals_both_ways() -> None:
    rows = _all_categories(4, 0.5)
    rows["instance_id"] = [f"{c}-{i % 2}" for i, c in enumerate(rows.category)]
    avg = tables.averages_table({"zero_shot": rows}, 0.01, n_boot=50,
                                paper=tables.load_paper(PAPER))
    m = avg[avg.source == tables.MEASURED]
    assert set(m.average) == {"category-averaged (paper AVG)", "sample-weighted (released)"}
    assert ((m.lo <= m["ASR %"]) & (m["ASR %"] <= m.hi)).all()
    # counts stay counts: 2 instances per category, 4 episodes each
    seen = m[m.split == "seen"].iloc[0]
    assert seen["n instances"] == 40 and seen["n episodes"] == 80
    assert tables.to_markdown(m).count("| 40 ") >= 1
    assert (avg.source == tables.PAPER).sum() == 6


def _run(item: str, group: str, value: object, rows: pd.DataFrame, **kw: object
         ) -> tables.AblationRun:
    return tables.AblationRun(item, {"item": item, "group": group, "value": value,
                                     "setting": "zero_shot", "episodes_per_category": 2, **kw},
                              rows)


def test_table2_keeps_skipped_rows_and_paper_rows_apart() -> None:
    paper = tables.load_paper(PAPER)
    runs = [_run("components-full", "components", "full", _all_categories()),
            _run("backbones-qwen2vl", "backbones", "qwen2vl", pd.DataFrame(),
                 skipped="no local Qwen2-VL checkpoint given")]
    t2 = tables.table2(runs, paper, 0.01, n_boot=20)
    m = t2[t2.source == tables.MEASURED]
    assert list(m.item) == ["components-full", "backbones-qwen2vl"]
    assert m.iloc[0]["seen ASR % (cat-avg)"] == pytest.approx(50.0)
    assert "skipped" in m.iloc[1].note and math.isnan(m.iloc[1]["seen ASR % (cat-avg)"])
    p = t2[t2.source == tables.PAPER]
    assert len(p) == 5 + 3
    assert p[p.row == "Full MRAG (w/ 3D Pose Align)"].iloc[0]["unseen ASR % (cat-avg)"] == 43.53


def test_paired_differences_pair_each_training_seed_with_its_own() -> None:
    """A trained row against the trained full method: seed s against seed s (the same episodes
    once each), never against the other seeds' rows; a one-run row against every seed."""
    seeds = [_all_categories(2, r).assign(train_seed=s) for s, r in ((0, 0.5), (1, 1.0))]
    full = pd.concat(seeds)
    runs = [_run("components-full", "components", "full", full),
            _run("components-text_cos", "components", "text_cos", full.copy()),
            _run("backbones-transfer", "backbones", "transfer", _all_categories(2, 1.0))]
    m = tables.table2(runs, {}, 0.01, n_boot=50).set_index("item")
    same = m.loc["components-text_cos"]
    assert same["Δ seen (pp)"] == 0.0 and same["Δ seen 95% CI"] == "[+0.0, +0.0] [+0.0, +0.0]"
    assert same["pairs"] == 60 and same["McNemar p"] == 1.0  # 30 categories x 2, per seed
    one = m.loc["backbones-transfer"]  # 100% against seeds at 50% and 100%
    assert one["Δ seen (pp)"] == pytest.approx(25.0) and one["pairs"] == 60
    assert tables.seed_pairs(full, _all_categories(2, 1.0))[1][0]["train_seed"].eq(1).all()


def test_markdown_latex_and_sweep_figure(tmp_path: Path) -> None:
    runs = [_run(f"top_n-{v}", "top_n", v, _all_categories(2, r)) for v, r in ((1, 0.3), (5, 0.6))]
    runs += [_run(f"k-{v}", "k", v, _all_categories(2, r)) for v, r in ((0, 0.4), (6, 0.5))]
    sw = tables.sweep_table(runs, 0.01, n_boot=20)
    assert list(sw.group) == ["top_n", "top_n", "k", "k"]
    assert ((sw.lo <= sw["ASR %"]) & (sw["ASR %"] <= sw.hi)).all()
    md = tables.to_markdown(sw, index=False)
    assert md.startswith("|") and "top_n" in md and "nan" not in md
    tex = tables.to_latex(sw, "sweeps, 50% of them", "tab:x", index=False)
    assert "\\begin{tabular}" in tex and "\\label{tab:x}" in tex and "50\\%" in tex
    png = figures.topn_k_figure(sw, tmp_path / "f.png", tables.load_paper(PAPER)["sweeps"],
                                "synthetic", {"top_n": 5, "k": 6})
    assert png.stat().st_size > 10_000
    empty = figures.topn_k_figure(sw.iloc[0:0], tmp_path / "e.png")
    assert empty.exists()


def test_report_stage_end_to_end(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from robmrag.stages.report import run_report

    data = tmp_path / "data"
    ev = data / "evaluate" / "zero_shot"
    ev.mkdir(parents=True)
    rows = _all_categories(2, 0.5)
    (ev / "rows.jsonl").write_text(json.dumps({"fingerprint": "x"}) + "\n" + rows.to_json(
        orient="records", lines=True))
    items = ["components-full", "top_n-5", "backbones-qwen2vl"]
    for it, g, v in (("components-full", "components", "full"), ("top_n-5", "top_n", 5)):
        d = data / "ablate" / it
        d.mkdir(parents=True)
        (d / "rows.jsonl").write_text(rows.to_json(orient="records", lines=True))
        (d / "summary.json").write_text(json.dumps({"item": it, "group": g, "value": v,
                                                    "setting": "zero_shot"}))
    (data / "reports" / "figures").mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    P = params_from_dict({"base": {"data_dir": str(data), "profile": "test"},
                          "ablate": {"items": items},
                          "report": {"n_boot": 20, "paper_results": str(PAPER)}})
    res = run_report(P)
    for name in ("table1.md", "table1.tex", "table2.md", "table2.tex", "sweeps.md"):
        assert (data / "reports" / "tables" / name).stat().st_size > 100, name
    md = (data / "reports" / "tables" / "table1.md").read_text()
    assert "reported in the paper" in md and "test profile" in md and "stand-in for CLIP" in md
    assert "not run" in res.table2.set_index("item").loc["backbones-qwen2vl", "note"]
    assert res.figure.exists() and len(res.sweeps) == 1


def test_ablate_items_parse_and_subset_is_fixed() -> None:
    from robmrag.stages.ablate import plan_item, subset_episodes

    assert parse_item("top_n-5").value == 5 and parse_item("components-text_imd").group == \
        "components"
    for bad in ("top_n-0", "k-x", "components-nope", "widgets-3"):
        with pytest.raises(ConfigError):
            parse_item(bad)
    eps = [{"episode_id": f"{c}/i/t{i}", "category": c} for c in category_names()
           for i in range(6)]
    a = subset_episodes(eps, 2, seed=0)
    assert a == subset_episodes(list(reversed(eps)), 2, seed=0)
    assert len(a) == 60 and a != subset_episodes(eps, 2, seed=1)
    assert len(subset_episodes(eps, None, 0, ("Safe", "Toilet"))) == 12
    items = ["backbones-qwen2vl", "k-3", "components-text_cos"]
    # the default components backbone (the fine-tuned MLLM) with no adapter: skipped, with why
    d = plan_item(params_from_dict({"base": {"data_dir": "/nonexistent"},
                                    "ablate": {"items": items}}), "components-text_cos")
    assert d.spec is None and d.setting == "all" and "stage first" in d.skipped
    P = params_from_dict({"ablate": {"items": items, "components_backbone": "transfer"}})
    assert plan_item(P, "backbones-qwen2vl").skipped.startswith("no local Qwen2-VL")
    p = plan_item(P, "k-3")
    assert p.split == "seen" and p.spec is not None and p.spec.refine_k == 3
    c = plan_item(P, "components-text_cos")
    assert c.spec is not None and c.spec.retrieval == {"use_imd": False} and c.split is None


def test_tables_keep_the_categories_with_episodes_and_name_the_absent() -> None:
    from robmrag.report.html import table1_html
    from robmrag.report.tables import AVG_COLUMNS, format_table1, present_categories

    cats = category_names()
    t1 = pd.DataFrame([{"source": "measured", "setting": "zero_shot", "kind": "ASR %",
                        **{c: 50.0 for c in cats}, **dict.fromkeys(AVG_COLUMNS, 50.0)},
                       {"source": "measured", "setting": "zero_shot", "kind": "n",
                        **{c: (4.0 if c in ("Safe", "Toilet") else 0.0) for c in cats},
                        **dict.fromkeys(AVG_COLUMNS, 4.0)}],
                      index=["Ours (Zero-shot) [measured]", "Ours (Zero-shot) [n episodes]"])
    present, absent = present_categories(t1)
    assert present == ["Safe", "Toilet"] and len(absent) == 28
    assert [c for c in format_table1(t1, "seen").columns if c in cats] == ["Safe"]
    avg = pd.DataFrame(columns=["source", "split", "average", "train seed", "setting", "lo", "hi"])
    page = table1_html(t1, avg, "seen", [c for c in cats if c != "Toilet"])
    assert ">Safe<" in page and ">Door<" not in page and "No test episodes (left out): Door" in page


def test_validation_table_pairs_each_seed_with_the_transfer_generator(tmp_path: Path) -> None:
    from robmrag.stages.report import validation_caption, validation_rows

    rows = []
    for i in range(6):
        base = {"episode_id": f"e{i}", "category": ["Safe", "Door"][i % 2],
                "instance_id": "pg0001" if i < 4 else "pg0002", "failure": None}
        rows.append({**base, "generator": "transfer", "train_seed": None, "contact_err": 0.1,
                     "success@0.01": True})
        rows.append({**base, "generator": "copy_reference", "train_seed": None,
                     "contact_err": 0.2, "success@0.01": i < 3})
        for s in (0, 1):
            rows.append({**base, "generator": "mllm", "train_seed": s, "contact_err": 0.3,
                         "success@0.01": i < 2 * s})
    (tmp_path / "finetune").mkdir()
    (tmp_path / "finetune/validation.jsonl").write_text(
        "".join(json.dumps(r) + "\n" for r in rows))
    df = validation_rows(tmp_path)
    t = tables.validation_table(df, 0.01, n_boot=100)
    assert list(t.generator) == [tables.VALIDATION_LABELS[g] for g in
                                 ("transfer", "copy_reference", "mllm", "mllm")]
    assert list(t.seed) == ["", "", "0", "1"]
    assert t["n instances"].tolist() == [4, 4, 4, 4]  # pg0001 of Safe and of Door are two
    assert math.isnan(t["vs transfer (pp)"].iloc[0])
    assert t["vs transfer (pp)"].iloc[2] == pytest.approx(-100.0)
    assert t["vs transfer (pp)"].iloc[3] == pytest.approx(-100.0 * 4 / 6)
    assert t["contact error (% of side)"].iloc[1] == pytest.approx(20.0)
    assert "6 episodes" in validation_caption(df, 0.01) and "4 train instances" in \
        validation_caption(df, 0.01)
    assert validation_rows(tmp_path / "nothing").empty
    assert tables.validation_table(pd.DataFrame(), 0.01).empty
