"""The whole DVC pipeline on the tiny profile, from a clean copy of the repository."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.sim]
ROOT = Path(__file__).resolve().parents[2]


def _copy_repo(dst: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, check=True,
                           capture_output=True, text=True).stdout.split()
    for f in files:
        src = ROOT / f
        if src.is_file():
            (dst / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / f)


def test_dvc_repro_tiny_profile(tmp_path: Path) -> None:
    pytest.importorskip("sapien")
    repo = tmp_path / "repo"
    repo.mkdir()
    _copy_repo(repo)
    shutil.copy2(repo / "profiles" / "tiny.yaml", repo / "params.yaml")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], cwd=repo, check=True)
    subprocess.run([*git, "add", "-A"], cwd=repo, check=True)
    subprocess.run([*git, "commit", "-qm", "smoke"], cwd=repo, check=True)
    dvc = [str(Path(sys.executable).parent / "dvc")]
    run = subprocess.run([*dvc, "repro"], cwd=repo, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-4000:]

    assert (repo / "data/assets/index.csv").exists()
    assert (repo / "reports/figures/assets_gallery.png").stat().st_size > 10_000
    testset = json.loads((repo / "reports/metrics/testset.json").read_text())
    assert testset["episodes"] >= 5, testset  # tiny: 1 per category of its 6 categories
    episodes = (repo / "data/testset/episodes.jsonl").read_text().splitlines()
    assert len(episodes) == testset["episodes"]
    assert all(json.loads(e)["instruction"] for e in episodes)
    assert (repo / "reports/executed/20_testset.ipynb").exists()

    # the MLLM: pretraining (no pose head), LoRA fine-tuning, the All and Local settings
    pre = json.loads((repo / "reports/metrics/pretrain.json").read_text())
    assert not pre["skipped"] and pre["steps"] >= 1 and pre["data"]["n_records"] >= 1, pre
    assert (repo / "data/pretrain/model/config.json").exists()
    assert not (repo / "data/pretrain/model/pose_head.pt").exists()
    fin = json.loads((repo / "reports/metrics/finetune.json").read_text())
    assert fin["data"]["n_examples"] >= 1 and fin["peak_rss_mib"] > 0, fin
    for f in ("adapter_config.json", "pose_head.pt"):
        assert (repo / "data/finetune/adapter" / f).exists(), f
    assert (repo / "reports/figures/finetune_losses.png").stat().st_size > 10_000
    assert (repo / "reports/figures/pretrain_loss.png").stat().st_size > 5_000
    ev_all = json.loads((repo / "reports/metrics/evaluate_all.json").read_text())
    assert ev_all["n_episodes"] == testset["episodes"], ev_all
    assert ev_all["method"] == "robmrag-mllm-lora"
    rows = (repo / "data/evaluate/all/rows.jsonl").read_text().splitlines()[1:]
    assert len(rows) == testset["episodes"]
    assert all(json.loads(r).get("failure") != "crash" for r in rows), rows[:2]
    ev_local = json.loads((repo / "reports/metrics/evaluate_local.json").read_text())
    assert ev_local["setting"] == "local" and ev_local["n_episodes"] <= ev_all["n_episodes"]
    for nb in ("33_pretrain", "36_finetune", "40_evaluate@all", "40_evaluate@local"):
        assert (repo / f"reports/executed/{nb}.ipynb").exists(), nb

    status = subprocess.run([*dvc, "status"], cwd=repo, env=env, capture_output=True, text=True)
    assert status.returncode == 0 and "up to date" in status.stdout, status.stdout
