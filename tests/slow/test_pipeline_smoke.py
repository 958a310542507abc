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
    assert testset["episodes"] >= 20, testset  # tiny: 1 per category, nearly all 30 categories
    episodes = (repo / "data/testset/episodes.jsonl").read_text().splitlines()
    assert len(episodes) == testset["episodes"]
    assert all(json.loads(e)["instruction"] for e in episodes)
    assert (repo / "reports/executed/20_testset.ipynb").exists()

    status = subprocess.run([*dvc, "status"], cwd=repo, env=env, capture_output=True, text=True)
    assert status.returncode == 0 and "up to date" in status.stdout, status.stdout
