"""The kb stage end to end on a tiny library of three categories; the leakage check.

One module-scoped build (one renderer start-up): two seen categories for the simulation source,
stand-ins of a seen and an unseen category, then the checks; a planted test instance (a library
test instance whose content equals a stand-in's) must fail the stage loudly.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

pytestmark = pytest.mark.sim


def _params(data_dir: str) -> object:
    from robmrag.config import load_params, params_from_dict

    raw, _ = load_params(Path(__file__).resolve().parents[2] / "profiles" / "tiny.yaml")
    raw["base"].update(workers=1, data_dir=data_dir)
    raw["kb"].update(sim_categories=["StorageFurniture", "Microwave"], sim_records_per_category=1,
                     standin_records_per_category=1, standin_instances_per_category=1,
                     robotic_standin_categories=["Microwave"],
                     internet_standin_categories=["Toilet"], browser_per_source=2)
    return params_from_dict(raw)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory):
    from robmrag.assets import build_library
    from robmrag.stages.kb import run_kb

    proj = tmp_path_factory.mktemp("kbproj")
    cwd = os.getcwd()
    os.chdir(proj)
    try:
        build_library("data/assets", {"StorageFurniture": 3, "Microwave": 3, "Toilet": 2}, seed=0)
        P = _params("data")
        result = run_kb(P)
    finally:
        os.chdir(cwd)
    return proj, P, result


def test_tiny_kb_end_to_end(built) -> None:
    import robmrag.kb as K

    proj, P, result = built
    kb = K.load(proj / "data" / "kb")
    assert kb.sources() == ["sim", "robotic-standin", "internet-standin"]
    sims = kb.filter(source="sim")
    assert sorted(sims.df.category) == ["Microwave", "StorageFurniture"]
    lib = pd.read_csv(proj / "data/assets/index.csv", dtype=str)
    train = set(lib[lib.split == "train"].instance_id + "@" + lib[lib.split == "train"].category)
    for r in sims:
        assert r.has_3d and f"{r.instance_id}@{r.category}" in train
        assert r.gripper_px is not None and r.gripper_px > 50  # the gripper is in F_ctc
        obs, ctc, suc = (kb.image(r, k) for k in ("obs", "ctc", "suc"))
        assert (obs != ctc).any() and (obs != suc).any()
        mask = kb.image(r, "mask")
        assert mask[r.contact_px]  # the contact is on the object
        d = kb.depth(r)
        assert d[r.contact_px] > 0
        assert abs(float(np.dot(r.up_cam, r.forward_cam))) < 1e-5
        assert r.dq is not None and r.dq > 0 and r.direction_dot > 0.5
        assert r.episode.target_link == r.link_name and r.instruction
    for r in kb.filter(standin=True):
        assert r.instance_id.startswith("ext-") and not r.has_3d and r.intrinsics is None
        assert "depth" not in r.images and "mask" not in r.images
        assert "STAND-IN" in (r.origin or "")
        obs = kb.image(r, "obs")
        assert (obs[:8, :8] < 250).any()  # a non-white background
    assert {"Toilet"} <= set(kb.filter(standin=True).df.category)
    # features: aligned with the index, encoder names recorded
    info = kb.features_info
    assert info["encoders"]["text"]["settings"]["name"] == "minilm"
    n = len(kb)
    assert kb.features("text_instruction").shape[0] == n
    assert kb.features("dense_obs").shape[:2] == (n, info["arrays"]["dense_obs"]["shape"][1])
    sub = kb.filter(source="internet-standin")
    assert np.allclose(sub.features("image_obs"), kb.features("image_obs")[sub.rows])
    kb.check_encoders(P.encoders)
    m = json.loads((proj / "reports/metrics/kb.json").read_text())
    assert m["leakage"]["ok"] and m["records"] == n and m["records_per_source"]["sim"] == 2
    assert (proj / "reports/figures/kb_browser.png").stat().st_size > 10_000


def test_leakage_check_catches_planted_keys_and_contents(built) -> None:
    import robmrag.kb as K
    from robmrag.assets import load_library
    from robmrag.kb.leakage import LeakageError, assert_no_leakage, check_leakage

    proj, _, _ = built
    lib_root = proj / "data" / "assets"
    lib = load_library(lib_root)
    kb = K.load(proj / "data" / "kb")
    cwd = os.getcwd()
    os.chdir(proj)
    try:
        assert check_leakage(kb, lib, lib_root).ok
        df = kb.df.copy()
        test_row = lib[(lib.split == "test") & (lib.category == "StorageFurniture")].iloc[0]
        i = int(np.flatnonzero((df.source == "sim") & (df.category == "StorageFurniture"))[0])
        df.loc[i, "instance_id"] = test_row.instance_id  # a test instance by key
        rep = check_leakage(df, lib, lib_root)
        assert not rep.ok and any("is a test instance" in o for o in rep.offenders)
        # a stand-in whose asset folder is a copy of a test instance (another id, same content)
        df = kb.df.copy()
        j = int(np.flatnonzero(df.source == "internet-standin")[0])
        planted = Path("data/kb/standin_assets/planted/ext-i9999")
        shutil.copytree(lib_root / test_row.path, planted)
        df.loc[j, "asset_dir"] = str(planted)
        df.loc[j, "asset_hash"] = None
        with pytest.raises(LeakageError, match=r"asset folder content .* equals that of test "
                                               r"instance StorageFurniture/"):
            assert_no_leakage(df, lib, lib_root)
    finally:
        os.chdir(cwd)


def test_stage_fails_loudly_on_a_planted_test_instance(built, tmp_path: Path) -> None:
    """Plant a library TEST instance with the content of a stand-in; rerunning the stage
    (trials resumed from the log) must fail in its leakage check."""
    from robmrag.kb.leakage import LeakageError
    from robmrag.stages.kb import run_kb

    proj, P, _ = built
    copy = tmp_path / "proj"
    shutil.copytree(proj, copy)
    src = copy / "data/kb/standin_assets/internet-standin/Toilet/ext-i0000"
    dst = copy / "data/assets/Toilet/pg0099"
    shutil.copytree(src, dst)
    idx = copy / "data/assets/index.csv"
    lib = pd.read_csv(idx, dtype=str, keep_default_na=False)
    extra = lib[lib.category == "Toilet"].iloc[[0]].assign(instance_id="pg0099",
                                                           path="Toilet/pg0099")
    pd.concat([lib, extra]).to_csv(idx, index=False, lineterminator="\n")
    cwd = os.getcwd()
    os.chdir(copy)
    try:
        with pytest.raises(LeakageError, match=r"(?s)LEAKAGE.*internet-standin/Toilet/ext-i0000.*"
                                               r"Toilet/pg0099"):
            run_kb(P)
        m = json.loads(Path("reports/metrics/kb.json").read_text())
        assert m["leakage"]["ok"] is False and m["build"]["trials_run_this_time"] == 0
    finally:
        os.chdir(cwd)


def test_split_stage_reports_and_fails_on_a_twin_threshold(built, tmp_path: Path) -> None:
    """The split stage on the tiny KB (no test set here: parameter distances only) writes its
    report with every test instance; a twin threshold just above the smallest distance fails it."""
    import dataclasses

    from robmrag.kb.leakage import LeakageError
    from robmrag.stages.split import run_split

    proj, P, _ = built
    copy = tmp_path / "proj"
    shutil.copytree(proj, copy)
    cwd = os.getcwd()
    os.chdir(copy)
    try:
        res = run_split(P)
        rep = json.loads(res.metrics_path.read_text())
        lib = pd.read_csv("data/assets/index.csv", dtype=str)
        assert rep["ok"] and rep["n_test_instances"] == int((lib.split == "test").sum())
        near = [r["param_distance"] for r in rep["instances"] if r["param_distance"] is not None]
        assert near and all(d >= P.kb.twin_threshold for d in near)
        strict = dataclasses.replace(P, kb=dataclasses.replace(P.kb, twin_threshold=min(near) + 1e-6))
        with pytest.raises(LeakageError):
            run_split(strict)
        assert json.loads(res.metrics_path.read_text())["ok"] is False  # written before failing
    finally:
        os.chdir(cwd)


def test_validation_replays_a_records_own_pose_and_a_poor_one(built) -> None:
    """The finetune stage's validation replays (robmrag.generate.validation): a KB record's
    episode replayed with the record's own successful pose succeeds on the instructed part; with
    a contact off the object (a background corner) it fails; no action is a ``bad_action`` row.
    """
    import robmrag.kb as K
    from robmrag.generate.prompt import GenerationInput
    from robmrag.generate.validation import ValidationCase, replay, replay_tasks
    from robmrag.sim.types import PoseAction

    proj, P, _ = built
    kb = K.load(proj / "data" / "kb")
    cases, own, corner = [], [], []
    for r in kb.filter(source="sim"):
        target = PoseAction(tuple(map(float, r.contact_px)), tuple(r.up_cam),
                            tuple(r.forward_cam))
        ep = dict(r.episode.to_dict())
        ep["asset_dir"] = str(proj / ep["asset_dir"])
        cases.append(ValidationCase(r.record_id, r.record_id, r.category, r.instance_id, ep,
                                    GenerationInput(kb.image(r, "obs"), r.instruction), target))
        own.append(target)
        corner.append(PoseAction((2.0, 2.0), target.up_cam, target.forward_cam))
    tasks = (replay_tasks(cases, own, "own", None) + replay_tasks(cases, corner, "corner", None)
             + replay_tasks(cases, [None] * len(cases), "none", None))
    written: list[dict] = []
    rows = replay(P, tasks, 1, on_row=written.append)
    assert len(rows) == len(written) == 3 * len(cases) == 6
    col = f"success@{min(P.rollout.deltas):g}"
    by = {g: [r for r in rows if r["generator"] == g] for g in ("own", "corner", "none")}
    assert sum(r[col] for r in by["own"]) >= 1, by["own"]
    assert all(r["contact_err"] == 0.0 for r in by["own"])
    assert not any(r[col] for r in by["corner"]) and not any(r[col] for r in by["none"])
    assert {r["failure"] for r in by["none"]} == {"bad_action"}
    assert all(r["failure"] for r in by["corner"])  # a failure with its reason


def _episodes(proj: Path, n: int = 2) -> list[dict]:
    from robmrag.assets import iter_assets, load_library
    from robmrag.sim.config import CameraConfig, EpisodeSamplingConfig
    from robmrag.sim.episodes import sample_episode

    lib = load_library(proj / "data/assets")
    out = []
    for k, a in enumerate(list(iter_assets(lib, proj / "data/assets", split="test"))[:n]):
        ep = sample_episode(a, np.random.default_rng([k, 3]), EpisodeSamplingConfig(),
                            f"{a.key}/r{k}", "open the door", camera=CameraConfig())
        out.append({**ep.to_dict(), "split": "seen" if a.category != "Toilet" else "unseen"})
    return out


def test_every_registered_method_runs_on_the_tiny_kb(built, tmp_path: Path) -> None:
    """The registry test: every method of robmrag.methods (every baseline, RobMRAG with every
    registered generator that has a model here) builds from its entry and gives one row per
    episode, none of them a crash."""
    import dataclasses

    from robmrag.evaluate.method import MethodSpec
    from robmrag.evaluate.runner import evaluate
    from robmrag.generate.registry import GeneratorUnavailable, pose_generator, pose_generator_names
    from robmrag.methods import list_methods
    from robmrag.sim.success import FAILURE_REASONS
    from robmrag.stages import run_finetune, run_pretrain
    from robmrag.stages.learn import run_learn

    proj, P, _ = built
    tiny = {"samples": 4, "steps": 3, "batch_size": 2}
    P = dataclasses.replace(P, base=dataclasses.replace(P.base, train_seeds=(0,)),
                            baselines=dataclasses.replace(
                                P.baselines, learn=("where2act", "flowbot3d"),
                                options={"where2act": tiny, "flowbot3d": tiny}))
    eps = _episodes(proj)
    cwd = os.getcwd()
    os.chdir(proj)
    try:
        for name in P.baselines.learn:  # the learned baselines train first (a few steps)
            learned = run_learn(P, name)
            assert learned.metrics["samples"] == 4 and len(learned.log) == 3, name
        # the embedded MLLM: pretrained, fine-tuned with and without references (a few steps)
        run_pretrain(P)
        fin = run_finetune(P)
        assert fin.metrics["seeds"]["0"]["no_reference"], "no ManipLLM-style adapter trained"
        runs = [(e.name, MethodSpec(name=f"registry-{e.name}", method=e.name,
                                    options=P.baselines.options.get(e.name, {}),
                                    seed=0 if e.trained else None)) for e in list_methods()]
        for gen in pose_generator_names():  # RobMRAG with every registered generator
            try:
                r = pose_generator(gen).resolve(P, 0, "registry test")
            except GeneratorUnavailable as e:
                assert gen == "qwen2vl" and "qwen2vl_checkpoint" in str(e)
                continue
            runs.append((f"robmrag-{gen}", MethodSpec(f"registry-robmrag-{gen}", generator=gen,
                                                      checkpoint=r.checkpoint,
                                                      adapter=r.adapter)))
        assert {n for n, _ in runs} >= {e.name for e in list_methods()} | {
            "robmrag-transfer", "robmrag-mllm", "robmrag-mllm_lora"}
        for name, spec in runs:
            rows = evaluate(P, spec, eps, tmp_path / name, "registry", workers=1)
            assert list(rows.episode_id) == [e["episode_id"] for e in eps], name
            assert rows.failure.fillna("none").isin(["none", *FAILURE_REASONS]).all(), name
            assert not rows.failure.isin(["crash", "crashed", "timeout"]).any(), name
            assert all(isinstance(b, dict) and b for b in rows.backends), name
    finally:
        os.chdir(cwd)


def test_served_method_rows_equal_the_in_worker_rows(built, tmp_path: Path) -> None:
    """serve.mode service (issue 16): RobMRAG's encoders, refinement and MLLM generator, and
    the RAM and copy-reference baselines' encoders, in one spawned service process shared by
    two workers give the rows of the in-worker path, field for field (times aside), and the
    service reports the batches it ran."""
    import dataclasses
    import json

    from robmrag.evaluate.method import MethodSpec
    from robmrag.evaluate.runner import evaluate
    from robmrag.generate.checkpoints import pretrain_dir
    from robmrag.generate.registry import pose_generator
    from robmrag.serve.method import comparable_row
    from robmrag.stages import run_pretrain

    proj, P, _ = built
    # a simulation (3D) reference for every query (tau_den -1), always refined (tau_imd 0), so
    # that the served refinement runs
    P = dataclasses.replace(P, base=dataclasses.replace(P.base, train_seeds=(0,),
                                                        reference_cache=False),
                            retrieval=dataclasses.replace(P.retrieval, tau_den=-1.0, tau_imd=0.0))
    served = dataclasses.replace(P, serve=dataclasses.replace(P.serve, mode="service"))
    eps = _episodes(proj, n=3)
    cwd = os.getcwd()
    os.chdir(proj)
    try:
        if not pretrain_dir(P, 0).is_dir():
            run_pretrain(P)
        r = pose_generator("mllm").resolve(P, 0, "service test")
        encoders = {"text", "image", "dense"}
        specs = [(MethodSpec("serve-transfer", generator="transfer"), encoders | {"refine"}),
                 (MethodSpec("serve-mllm", generator="mllm", checkpoint=r.checkpoint),
                  encoders | {"refine", "generate"}),
                 # the baselines that retrieve or transfer serve their encoders
                 (MethodSpec("serve-ram", method="ram"), encoders),
                 (MethodSpec("serve-copy", method="copy_reference"), encoders)]
        for spec, want in specs:
            # two workers either way: the service computes on a worker's share of the cores,
            # as each in-worker encoder does (a thread count changes a CPU kernel's last bits)
            alone = evaluate(P, spec, eps, tmp_path / "worker" / spec.name, "serve", workers=2)
            out = tmp_path / "service" / spec.name
            shared = evaluate(served, spec, eps, out, "serve", workers=2)
            assert not (tmp_path / "worker" / spec.name / "service.json").exists()
            for a, b in zip(alone.to_dict("records"), shared.to_dict("records"), strict=True):
                assert comparable_row(a) == comparable_row(b), (spec.name, a["episode_id"])
            assert all("served by the inference service" in b["encoder_image"]
                       for b in shared.backends), spec.name
            stats = json.loads((out / "service.json").read_text())
            assert set(stats["parts"]) == want, spec.name
            assert stats["workers"] == 2 and stats["restarts"] == 0
            assert stats["parts"]["image"]["items"] >= len(eps)  # one query image per episode
            if "refine" in want:
                assert stats["parts"]["refine"]["items"] == int(shared.imd_original.notna().sum())
                assert stats["parts"]["refine"]["items"] >= 1
            if spec.generator == "mllm":
                assert stats["parts"]["generate"]["items"] == len(eps)
        def same_rows_as_in_worker(params: Any, spec: MethodSpec, label: str) -> dict:
            """Evaluate ``spec`` under ``params``, check its rows against the in-worker rows,
            and return its service.json."""
            out = tmp_path / label / spec.name
            rows = evaluate(params, spec, eps, out, "serve", workers=2)
            alone = evaluate(P, spec, eps, tmp_path / "worker" / spec.name, "serve", workers=2)
            for a, b in zip(alone.to_dict("records"), rows.to_dict("records"), strict=True):
                assert comparable_row(a) == comparable_row(b), (label, a["episode_id"])
            return json.loads((out / "service.json").read_text())

        # serve.replicas: two copies of the service, a worker each (by process id), the same
        # rows; the replicas' items add up to the parts'
        two = dataclasses.replace(served, serve=dataclasses.replace(served.serve, replicas=2))
        stats = same_rows_as_in_worker(two, specs[0][0], "replicas")
        assert stats["serve"]["replicas"] == 2 and stats["groups"] == [
            {"parts": ["text", "image", "dense", "refine"], "copies": 2}]
        assert all(sum(stats["items_per_replica"][k]) == v["items"]
                   for k, v in stats["parts"].items()), stats["items_per_replica"]
        # serve.part_replicas: the MLLM in one process of its own (one model for every
        # worker), the encoders and the refinement in two copies: the same rows
        split = dataclasses.replace(served, serve=dataclasses.replace(
            served.serve, replicas=2, part_replicas={"generate": 1}))
        stats = same_rows_as_in_worker(split, specs[1][0], "part_replicas")
        assert stats["groups"] == [{"parts": ["text", "image", "dense", "refine"], "copies": 2},
                                   {"parts": ["generate"], "copies": 1}]
        assert stats["items_per_replica"]["generate"] == [len(eps)]
        assert stats["where"].count("process") == 2
    finally:
        os.chdir(cwd)
