"""The MLLM's training data from the KB, and the pretrain / finetune stages end to end.

Everything runs on an in-memory KB of drawn 56 x 56 records (no files, no encoders, no simulator)
and the xs embedded model on one CPU thread.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from robmrag.config import params_from_dict
from robmrag.generate.config import FinetuneConfig, PretrainConfig
from robmrag.generate.datasets import (
    affordance_pools,
    episode_instance_keys,
    finetune_examples,
    instance_key,
    pretrain_examples,
    pretrain_summary,
    train_sim_records,
    validation_instances,
)
from robmrag.generate.train import NAMING_QUESTIONS, PoseExample, assert_no_pose_targets
from robmrag.kb.schema import KBRecord
from robmrag.retrieval.config import RetrievalConfig
from robmrag.retrieval.synthetic import make_record

S = 56
K = np.array([[80.0, 0.0, S / 2], [0.0, 80.0, S / 2], [0.0, 0.0, 1.0]])


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


class FakeKB:
    """What the dataset builders use of a KnowledgeBase: records, images, depth, features."""

    def __init__(self, records: list[KBRecord], seed: int = 0) -> None:
        self.records = records
        rng = np.random.default_rng(seed)
        n = len(records)
        self._feat = {
            "image_obs": rng.normal(size=(n, 16)).astype(np.float32),
            "image_ctc": rng.normal(size=(n, 16)).astype(np.float32),
            "dense_obs": rng.normal(size=(n, 8, 7, 7)).astype(np.float32),
        }
        self._img: dict[tuple[str, str], np.ndarray] = {}
        for i, r in enumerate(records):
            img = np.full((S, S, 3), 255, np.uint8)
            img[10:46, 12:44] = (40 + 7 * i % 200, 90, 160)
            self._img[(r.record_id, "obs")] = img
            self._img[(r.record_id, "suc")] = img[::-1].copy()
            self._img[(r.record_id, "ctc")] = img.copy()
        self.features_info = {"dense": {"grid": [7, 7], "feature_size": S}}

    def image(self, rec: KBRecord, kind: str = "obs") -> np.ndarray:
        if kind == "mask":
            m = np.zeros((S, S), bool)
            m[10:46, 12:44] = True
            return m
        return self._img[(rec.record_id, kind)]

    def depth(self, rec: KBRecord) -> np.ndarray:
        d = np.zeros((S, S), np.float32)
        d[10:46, 12:44] = 3.0
        d[10:46, 36:44] = 3.2  # a step: the part's right edge lies on another surface
        return d

    def features(self, name: str, mmap: bool = True) -> np.ndarray:
        return self._feat[name]

    def get(self, record_id: str) -> KBRecord:
        return next(r for r in self.records if r.record_id == record_id)


def _rec(cat: str, inst: str, trial: int, name: str, source: str = "sim",
         contact: tuple[int, int] = (28, 30)) -> KBRecord:
    rid = f"{source}/{cat}/{inst}/t{trial:04d}"
    r = make_record(rid, source, cat, name, f"open the {name}", "door", size=S)
    images = dict(r.images)
    if source == "sim":
        images.update(suc=f"{rid}__suc.png", depth=f"{rid}__depth.npy")
    rng = np.random.default_rng(trial + 17 * len(inst))
    up = rng.normal(size=3)
    up /= np.linalg.norm(up)
    return dataclasses.replace(
        r, instance_id=inst, contact_px=contact, images=images,
        intrinsics=K if source == "sim" else None,
        up_cam=tuple(up) if source == "sim" else None)


def _kb() -> tuple[FakeKB, dict[str, str]]:
    recs = [
        _rec("Safe", "pg0001", 0, "safe"), _rec("Safe", "pg0001", 1, "safe"),
        _rec("Safe", "pg0002", 2, "safe"), _rec("Safe", "pg0003", 3, "safe"),
        _rec("Door", "pg0001", 0, "door", contact=(20, 20)),
        _rec("Door", "pg0004", 1, "door", contact=(30, 15)),
        _rec("Safe", "pg0000", 4, "safe"),  # a test instance (must never be used)
        _rec("Kettle", "ext-0", 0, "kettle", source="robotic-standin"),
    ]
    library = {"Safe/pg0000": "test", "Safe/pg0001": "train", "Safe/pg0002": "train",
               "Safe/pg0003": "train", "Door/pg0001": "train", "Door/pg0004": "train",
               "Door/pg0009": "test"}
    return FakeKB(recs), library


def test_only_train_split_sim_records() -> None:
    kb, lib = _kb()
    recs = train_sim_records(kb, lib)
    assert [r.record_id for r in recs] == [r.record_id for r in kb.records[:6]]
    assert all(r.source == "sim" and lib[r.key] == "train" for r in recs)
    eps = [{"category": "Safe", "instance_id": "pg0000"}, {"category": "Door",
                                                          "instance_id": "pg0009"}]
    assert episode_instance_keys(eps) == {"Safe/pg0000", "Door/pg0009"}
    train_sim_records(kb, lib, sorted(episode_instance_keys(eps)))
    # the library and the test episodes disagree: a kept record is a test instance -> loud
    with pytest.raises(AssertionError, match="Safe/pg0002"):
        train_sim_records(kb, lib, ["Safe/pg0002"])


def _coords(question: str) -> tuple[float, float]:
    m = re.search(r"\(([\d.]+), ([\d.]+)\)", question)
    assert m, question
    return float(m.group(1)) * S - 0.5, float(m.group(2)) * S - 0.5


def test_pretraining_data_has_no_pose_and_labels_follow_mask_and_contact() -> None:
    kb, lib = _kb()
    recs = train_sim_records(kb, lib)
    cfg = PretrainConfig(naming_per_record=1, affordance_pos=3, affordance_neg=4,
                         pos_radius=0.1, pos_depth_tol=0.05, neg_min_dist=0.3)
    data = pretrain_examples(kb, recs, cfg, seed=0)
    assert_no_pose_targets(data)
    assert not any(isinstance(x, PoseExample) for x in data)
    per = 1 + 3 + 4
    assert len(data) == per * len(recs)
    assert pretrain_summary(data) == {"n_examples": len(data), "n_naming": len(recs),
                                      "n_affordance_yes": 3 * len(recs),
                                      "n_affordance_no": 4 * len(recs)}
    mask = kb.image(recs[0], "mask")
    depth = kb.depth(recs[0])
    for i, rec in enumerate(recs):
        chunk = data[i * per:(i + 1) * per]
        assert chunk[0].kind == "naming" and chunk[0].answer == rec.object_name
        assert chunk[0].question in NAMING_QUESTIONS
        r0, c0 = rec.contact_px
        for q in chunk[1:]:
            r, c = _coords(q.question)
            d = np.hypot(r - r0, c - c0)
            ri, ci = int(round(r)), int(round(c))
            if q.answer == "yes":
                assert d <= 0.1 * S + 1e-6 and mask[ri, ci]
                assert abs(depth[ri, ci] - depth[r0, c0]) <= 0.05
            else:
                assert q.answer == "no" and d >= 0.3 * S - 1e-6
        assert sum(not mask[int(round(_coords(q.question)[0])), int(round(_coords(
            q.question)[1]))] for q in chunk[1:] if q.answer == "no") == 2  # half background
    assert pretrain_examples(kb, recs, cfg, seed=0) == data  # deterministic
    # the depth test keeps the positives on the contact's surface
    pools = affordance_pools(mask, (28, 34), depth, cfg)
    assert len(pools["pos"]) and all(depth[r, c] == 3.0 for r, c in pools["pos"])


def test_finetune_reference_is_another_instance_of_the_same_object() -> None:
    kb, lib = _kb()
    recs = train_sim_records(kb, lib)
    cfg = FinetuneConfig(references_per_target=2)
    fd = finetune_examples(kb, recs, RetrievalConfig(), cfg)
    by_id = {r.record_id: r for r in kb.records}
    train_ids = {r.record_id for r in recs}
    assert fd.dropped == [] and len(fd.examples) == len(fd.picks)
    for ex, p in zip(fd.examples, fd.picks, strict=True):
        tgt, ref = by_id[p.target_id], by_id[p.reference_id]
        assert {tgt.record_id, ref.record_id} <= train_ids  # never the test instance pg0000
        assert ref.object_name == tgt.object_name and ref.instance_id != tgt.instance_id
        assert not p.same_instance
        assert ex.target.contact_px == tuple(map(float, tgt.contact_px))
        np.testing.assert_allclose(ex.target.up_cam, tgt.up_cam)
        assert ex.input.instruction == tgt.instruction and ex.input.object_name is None
        assert ex.input.reference_contact == (ref.contact_px[0] / S, ref.contact_px[1] / S)
        np.testing.assert_allclose(ex.input.reference_up, ref.up_cam)
        assert ex.input.completion_image is not None
        assert (ex.input.observation == kb.image(tgt, "obs")).all()
        assert not (ex.input.reference_image == kb.image(ref, "obs")).all()  # pose drawn
    # Safe/pg0001/t0000 has 2 other-instance candidates, Door ones 1: ranked by IMD
    safe0 = [p for p in fd.picks if p.target_id == recs[0].record_id]
    assert [p.rank for p in safe0] == [0, 1] and safe0[0].imd <= safe0[1].imd
    assert len([p for p in fd.picks if p.target_id.startswith("sim/Door")]) == 2
    again = finetune_examples(kb, recs, RetrievalConfig(), cfg)
    assert again.picks == fd.picks  # deterministic


def test_one_instance_kb_drops_targets_unless_fallback() -> None:
    kb = FakeKB([_rec("Safe", "pg0001", 0, "safe"), _rec("Door", "pg0001", 0, "door")])
    lib = {"Safe/pg0001": "train", "Door/pg0001": "train"}
    recs = train_sim_records(kb, lib)
    fd = finetune_examples(kb, recs, RetrievalConfig(), FinetuneConfig())
    assert fd.examples == [] and len(fd.dropped) == 2
    fd = finetune_examples(kb, recs, RetrievalConfig(),
                           FinetuneConfig(same_instance_fallback=True))
    assert len(fd.examples) == 2 and all(p.same_instance for p in fd.picks)
    assert fd.summary()["n_same_instance_fallback"] == 2


def test_validation_instances_hold_out_whole_instances_where_enough_remain() -> None:
    kb, lib = _kb()
    recs = train_sim_records(kb, lib)
    held = validation_instances(recs, 1, seed=0)
    # Safe has 3 train instances (one can go, two remain); Door has 2 (none can go)
    assert len(held) == 1 and held[0].startswith("Safe/")
    assert validation_instances(recs, 1, seed=0) == held  # deterministic
    assert validation_instances(recs, 2, seed=0) == []
    assert validation_instances(recs, 0, seed=0) == []
    picks = {validation_instances(recs, 1, seed=s)[0] for s in range(12)}
    assert len(picks) > 1  # the seed draws which instance


def test_held_out_records_are_never_trained_on_and_are_the_validation_targets() -> None:
    kb, lib = _kb()
    recs = train_sim_records(kb, lib)
    by_id = {r.record_id: r for r in recs}
    held = ["Safe/pg0002"]
    cfg = FinetuneConfig(references_per_target=3)
    fd = finetune_examples(kb, recs, RetrievalConfig(), cfg, held_out=held)
    used = {p.target_id for p in fd.picks} | {p.reference_id for p in fd.picks}
    assert used and not any(instance_key(by_id[i]) in held for i in used)
    val = finetune_examples(kb, recs, RetrievalConfig(), cfg, held_out=held, validation=True)
    assert [p.target_id for p in val.picks] == ["sim/Safe/pg0002/t0002"]  # one sample each
    assert all(instance_key(by_id[p.reference_id]) not in held for p in val.picks)


def _params(data_dir: Path, held_out: int = 0) -> Any:
    return params_from_dict({
        "base": {"profile": "unit", "seed": 0, "workers": 1, "data_dir": str(data_dir),
                 "train_seeds": [0, 1], "train_threads": 1},
        "generator": {"checkpoint": None, "device": "cpu", "dtype": "float32",
                      "max_new_tokens": 4},
        "pretrain": {"model_size": "xs", "image_side": 56, "corpus_prompts": 8, "steps": 3,
                     "batch_size": 2, "warmup_steps": 0,
                     "validation_instances_per_category": held_out},
        "finetune": {"steps": 3, "batch_size": 2, "warmup_steps": 0, "lora_rank": 4,
                     "lora_alpha": 8, "pose_head_hidden": 16,
                     "target_modules": ["q_proj", "v_proj", "lm_head"]},
    })


def test_pretrain_and_finetune_stages_end_to_end(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    import robmrag.stages.finetune as ft
    import robmrag.stages.pretrain as pt
    from robmrag.generate.mllm import load_mllm
    from robmrag.stages import run_finetune, run_pretrain
    from robmrag.stages.evaluate import method_for, model_fingerprint

    kb, lib = _kb()
    monkeypatch.setattr(pt, "training_records", lambda P: (kb, train_sim_records(kb, lib)))
    monkeypatch.setattr(ft, "training_records", lambda P: (kb, train_sim_records(kb, lib)))
    monkeypatch.chdir(tmp_path)
    P = _params(tmp_path / "data")
    pre = run_pretrain(P)
    model = tmp_path / "data/pretrain/seed0/model"
    assert (model / "config.json").is_file() and not (model / "pose_head.pt").exists()
    assert (tmp_path / "data/pretrain/seed1/model/config.json").is_file()
    m = json.loads((tmp_path / "data/reports/metrics/pretrain.json").read_text())
    assert m["data"]["n_records"] == 6 and m["steps"] == 3 and m["peak_rss_mib"] > 0
    assert sorted(m["seeds"]) == ["0", "1"] and m["seeds"]["1"]["train_seed"] == 1
    assert m["seeds"]["0"]["loss_first"] != m["seeds"]["1"]["loss_first"]  # other inits
    reports = tmp_path / "data/reports"  # base.reports of a data folder other than 'data'
    assert len(pre.log) == 3 and (reports / "figures/pretrain_loss.png").stat().st_size > 1000

    fin = run_finetune(P)
    adapter = tmp_path / "data/finetune/seed0/adapter"
    assert (tmp_path / "data/finetune/seed1/adapter/adapter_config.json").is_file()
    assert (adapter / "adapter_config.json").is_file() and (adapter / "pose_head.pt").is_file()
    m = json.loads((tmp_path / "data/reports/metrics/finetune.json").read_text())
    assert m["data"]["n_examples"] == 6 and m["data"]["n_dropped_targets"] == 0
    assert {"loss_mlm_final_mean_last10pct", "peak_rss_mib", "seconds"} <= set(m)
    assert len(fin.log) == 3 and (reports / "figures/finetune_losses.png").stat().st_size > 1000
    refs = [json.loads(x) for x in (tmp_path / "data/finetune/references.jsonl").open()]
    assert len(refs) == 6
    split = json.loads((tmp_path / "data/pretrain/validation.json").read_text())
    assert split["instances"] == [] and split["per_category"] == 0
    assert m["validation"]["n_episodes"] == 0 and "note" in m["validation"]
    assert (reports / "figures/finetune_validation.png").is_file()

    bundle = load_mllm(model, adapter=adapter, device="cpu", dtype="float32")
    assert bundle.pose_head is not None and bundle.image_side == 56
    spec = method_for(P, "all")
    assert Path(spec.checkpoint or "") == model and Path(spec.adapter or "") == adapter
    s1 = method_for(P, "all", 1)
    assert s1.checkpoint.endswith("pretrain/seed1/model") and s1.adapter.endswith(
        "finetune/seed1/adapter")
    fp = model_fingerprint(P, spec)
    (adapter / "pose_head.pt").write_bytes(b"changed")
    assert model_fingerprint(P, spec) != fp  # a retrained adapter is evaluated afresh
    zs = method_for(dataclasses.replace(
        P, evaluate=dataclasses.replace(P.evaluate, zero_shot_generator="mllm")), "zero_shot")
    assert zs.generator == "mllm" and Path(zs.checkpoint or "") == model and zs.adapter is None


def test_training_is_deterministic_for_a_seed_and_thread_count(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    """Pretraining twice with the same seed and thread count gives the same weights, bit for
    bit (deterministic algorithms, seeded data order); another seed gives other weights."""
    import torch

    import robmrag.stages.pretrain as pt
    from robmrag.generate.mllm import load_mllm
    from robmrag.stages import run_pretrain

    kb, lib = _kb()
    monkeypatch.setattr(pt, "training_records", lambda P: (kb, train_sim_records(kb, lib)))
    weights = []
    for run in ("a", "b"):
        monkeypatch.chdir(tmp_path)
        P = _params(tmp_path / run / "data")
        run_pretrain(P)
        weights.append({s: load_mllm(tmp_path / run / f"data/pretrain/seed{s}/model",
                                     device="cpu", dtype="float32").model.state_dict()
                        for s in (0, 1)})
    for s in (0, 1):
        a, b = weights[0][s], weights[1][s]
        assert a.keys() == b.keys()
        assert all(torch.equal(a[k], b[k]) for k in a), f"seed {s} is not reproducible"
    assert any(not torch.equal(weights[0][0][k], weights[0][1][k]) for k in weights[0][0])


def test_finetune_references_follow_the_registered_ranking_levels(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from robmrag.retrieval import levels
    from robmrag.retrieval.levels import RankingLevel, _imd_scores

    kb, lib = _kb()
    recs = train_sim_records(kb, lib)
    cfg = FinetuneConfig(references_per_target=2)
    first = finetune_examples(kb, recs, RetrievalConfig(), cfg).picks
    monkeypatch.setitem(levels.RANKING_LEVELS, "anti_imd", RankingLevel(
        "anti_imd", switch="use_imd", score="anti_imd", higher_is_better=True,
        keep=lambda c: None, scores=_imd_scores))
    again = finetune_examples(kb, recs, RetrievalConfig(), cfg).picks
    t0 = recs[0].record_id
    a = [p.reference_id for p in first if p.target_id == t0]
    b = [p.reference_id for p in again if p.target_id == t0]
    assert len(a) == 2 and b == a[::-1]  # the worst IMD first: the same ranking code


class _Episode:
    def __init__(self, rid: str) -> None:
        self.rid = rid

    def to_dict(self) -> dict[str, str]:
        return {"episode_id": self.rid}


def test_validation_cases_take_each_held_out_record_with_a_training_reference() -> None:
    from robmrag.generate.validation import copy_reference_action, validation_cases

    kb, lib = _kb()
    recs = [dataclasses.replace(r, episode=_Episode(r.record_id))
            for r in train_sim_records(kb, lib)]
    cases = validation_cases(kb, recs, RetrievalConfig(), FinetuneConfig(), ["Safe/pg0001"])
    assert [c.record_id for c in cases] == ["sim/Safe/pg0001/t0000", "sim/Safe/pg0001/t0001"]
    for c in cases:
        assert c.reference_id.split("/")[2] in ("pg0002", "pg0003")  # a training instance
        assert c.episode == {"episode_id": c.record_id} and c.instance_id == "pg0001"
        copied = copy_reference_action(c.input)
        ref = next(r for r in recs if r.record_id == c.reference_id)
        assert copied is not None and copied.contact_px == tuple(map(float, ref.contact_px))


def test_validation_summary_pairs_the_mllm_with_the_transfer_generator() -> None:
    import pandas as pd

    from robmrag.generate.validation import contact_error, summarize
    from robmrag.sim.types import PoseAction

    a, b = PoseAction((10.0, 20.0), (0, 0, 1), (1, 0, 0)), PoseAction((13.0, 24.0), (0, 0, 1),
                                                                        (1, 0, 0))
    assert contact_error(a, b, (50, 50)) == pytest.approx(0.1)
    assert np.isnan(contact_error(None, b, (50, 50)))
    rows = []
    for i in range(8):
        base = {"episode_id": f"e{i}", "category": "Safe", "instance_id": f"i{i % 4}"}
        rows.append({**base, "generator": "transfer", "train_seed": None,
                     "contact_err": 0.2, "failure": None if i < 6 else "no_motion",
                     "success@0.01": i < 6})
        ok = i < 2
        rows.append({**base, "generator": "mllm", "train_seed": 0,
                     "contact_err": np.nan if i == 7 else 0.3,
                     "failure": None if ok else ("bad_action" if i == 7 else "no_motion"),
                     "success@0.01": ok})
    s = summarize(pd.DataFrame(rows), [0.01], n_boot=200)
    assert s["n_episodes"] == 8
    assert s["generators"]["transfer"]["success@0.01"]["rate"] == pytest.approx(0.75)
    m = s["generators"]["mllm"]
    assert m["success@0.01"]["rate"] == pytest.approx(0.25) and m["no_action"] == 1
    assert m["contact_err_mean"] == pytest.approx(0.3) and m["failures"]["bad_action"] == 1
    p = s["paired"]["mllm@seed0"]["0.01"]
    assert p["n_pairs"] == 8 and p["diff"] == pytest.approx(-50.0) and p["worse"] == 4
    assert p["better"] == 0 and p["lo"] <= p["diff"] <= p["hi"]
    assert s["per_seed"]["0"]["mllm"]["n"] == 8


def test_validation_summary_does_not_depend_on_the_order_rows_were_written_in() -> None:
    """Workers finish in any order; the summary (means to the last bit, intervals) must not."""
    import pandas as pd

    from robmrag.generate.validation import summarize

    rng = np.random.default_rng(3)
    err = rng.uniform(0.01, 0.4, 24) * 10.0 ** rng.integers(-3, 1, 24)
    rows = pd.DataFrame([{"episode_id": f"e{i:02d}", "category": "Safe",
                          "instance_id": f"i{i % 6}", "generator": g,
                          "train_seed": None if g == "transfer" else 0,
                          "contact_err": float(e), "failure": None, "success@0.01": bool(i % 3)}
                         for g in ("transfer", "mllm") for i, e in enumerate(err)])
    shuffled = [rows.sample(frac=1.0, random_state=k).reset_index(drop=True) for k in range(20)]
    # the test can fail: a plain mean in write order changes in its last bits
    means = {float(np.mean(r[r.generator == "mllm"].contact_err)) for r in shuffled}
    assert len(means) > 1
    first = summarize(rows, [0.01], n_boot=100)
    for r in shuffled:
        assert summarize(r, [0.01], n_boot=100) == first


def test_finetune_stage_validates_every_seed_against_the_transfer_generator(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The stage's validation end to end but the simulator (the replays are this test's: success
    when the contact lies within 0.15 image sides of the record's own): the held-out instance is
    out of both trainings, each seed's MLLM and the untrained generators answer its records, the
    rows are written and summarised, and the figure is drawn."""
    import robmrag.generate.validation as V
    import robmrag.stages.finetune as ft
    import robmrag.stages.pretrain as pt
    from robmrag.stages import run_finetune, run_pretrain

    kb, lib = _kb()
    kb.records = [dataclasses.replace(r, episode=_Episode(r.record_id)) if r.source == "sim"
                  else r for r in kb.records]
    recs = train_sim_records(kb, lib)
    monkeypatch.setattr(pt, "training_records", lambda P: (kb, recs))
    monkeypatch.setattr(ft, "training_records", lambda P: (kb, recs))

    def fake_replay(P: Any, tasks: list[dict], workers: int, on_row: Any = None) -> list[dict]:
        rows = []
        for t in tasks:
            ok = t["action"] is not None and t["contact_err"] < 0.15
            row = {k: t[k] for k in ("generator", "train_seed", "episode_id", "category",
                                     "instance_id", "contact_err")}
            row.update(failure=None if ok else ("bad_action" if t["action"] is None
                                                else "no_motion"), **{"success@0.01": ok})
            rows.append(row)
        for row in reversed(rows):  # the workers finish in another order than the tasks'
            if on_row is not None:
                on_row(row)
        return rows

    monkeypatch.setattr(V, "replay", fake_replay)
    monkeypatch.chdir(tmp_path)
    P = _params(tmp_path / "data", held_out=1)
    P = dataclasses.replace(P, rollout=dataclasses.replace(P.rollout, deltas=(0.01,)))
    run_pretrain(P)
    held = json.loads((tmp_path / "data/pretrain/validation.json").read_text())["instances"]
    assert len(held) == 1 and held[0].startswith("Safe/")
    pre = json.loads((tmp_path / "data/pretrain/data.json").read_text())
    held_ids = {r.record_id for r in recs if f"{r.category}/{r.instance_id}" in held}
    assert held_ids and not held_ids & set(pre["records"])
    run_finetune(P)
    refs = [json.loads(x) for x in (tmp_path / "data/finetune/references.jsonl").open()]
    assert not held_ids & ({r["target_id"] for r in refs} | {r["reference_id"] for r in refs})
    m = json.loads((tmp_path / "data/reports/metrics/finetune.json").read_text())
    v = m["validation"]
    assert v["n_episodes"] == len(held_ids) and v["held_out_instances"] == held
    assert set(v["generators"]) == {"transfer", "copy_reference", "mllm", "mllm_head"}
    assert sorted(v["per_seed"]) == ["0", "1"] and set(v["paired"]) == {
        "mllm@seed0", "mllm@seed1", "mllm_head@seed0", "mllm_head@seed1", "copy_reference"}
    rows = [json.loads(x) for x in (tmp_path / "data/finetune/validation.jsonl").open()]
    assert len(rows) == len(held_ids) * (2 + 2 * 2)  # 2 untrained + 2 per seed
    # rewritten in task order: transfer, copied reference, then each seed's answer and head
    assert [(r["generator"], r["train_seed"]) for r in rows[::len(held_ids)]] == [
        ("transfer", None), ("copy_reference", None), ("mllm", 0), ("mllm_head", 0),
        ("mllm", 1), ("mllm_head", 1)]
    for cfg in (tmp_path / "data/finetune").rglob("adapter_config.json"):
        modules = json.loads(cfg.read_text())["target_modules"]
        assert modules == sorted(modules) and set(modules) == {"q_proj", "v_proj", "lm_head"}
    assert (tmp_path / "data/reports/figures/finetune_validation.png").stat().st_size > 5000
