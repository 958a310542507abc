"""scripts/paper_slice.py, what the GPU calls of scripts/gpu_slice.sh run, on the tiny profile on
CPU: every stage from the assets to the All setting through the inference service, timed, with
the service's batch statistics; a second call resumes the finished evaluation."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

pytestmark = [pytest.mark.slow, pytest.mark.sim]
ROOT = Path(__file__).resolve().parents[2]
STAGES = "assets,testset,kb,pretrain,finetune,evaluate,evaluate_all"


def _slice(out: Path, stages: str, data: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "SLICE_PROFILE": "profiles/tiny.yaml"}
    return subprocess.run(
        [sys.executable, "scripts/paper_slice.py", str(out), stages, f"base.data_dir={data}",
         f"base.reports_dir={data / 'reports'}", "serve.mode=service"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)


def test_the_slice_runs_every_stage_to_the_all_setting_through_the_service(
        tmp_path: Path) -> None:
    out, data = tmp_path / "slice.json", tmp_path / "data"
    p = _slice(out, STAGES, data)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    res = json.loads(out.read_text())
    stages = res["stages"]
    assert list(stages) == STAGES.split(","), stages
    assert not [k for k, v in stages.items() if "error" in v], stages
    assert all(v["wall_s"] > 0 for v in stages.values())
    assert res["hardware"]["cpu_count"] >= 1
    n_test = stages["testset"]["episodes"]
    assert stages["evaluate"]["episodes"] == n_test
    seeds = yaml.safe_load((ROOT / "profiles/tiny.yaml").read_text())["base"]["train_seeds"]
    assert stages["evaluate_all"]["episodes"] == n_test * len(seeds)  # every seed, every episode
    services = stages["evaluate_all"]["service"]
    assert services and all(s.startswith("seed") for s in services), services
    generate = [s["generate"] for s in services.values()]
    assert sum(g["items"] for g in generate) == stages["evaluate_all"]["episodes"]
    assert all(g["batches"] >= 1 and g["batch_size_max"] >= 1 for g in generate)
    assert stages["evaluate_all"]["timings"]["generate_ms"] > 0
    # a second call resumes: no episode is simulated again
    p = _slice(tmp_path / "again.json", "evaluate_all", data)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    assert "already in" in p.stdout, p.stdout[-2000:]


def test_the_finetune_probe_trains_beside_the_pipelines_data_and_says_when_nothing_validates(
        tmp_path: Path) -> None:
    data = tmp_path / "data"
    p = _slice(tmp_path / "slice.json", "assets,testset,kb,pretrain", data)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    raw = yaml.safe_load((ROOT / "profiles/tiny.yaml").read_text())
    raw["base"].update(data_dir=str(data), reports_dir=str(data / "reports"))
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(raw))
    before = sorted(str(f) for f in data.rglob("*"))
    p = subprocess.run(
        [sys.executable, "scripts/finetune_probe.py", str(tmp_path / "probe"),
         "finetune.steps=3", "finetune.no_reference_steps=0", "--params", str(params)],
        cwd=ROOT, capture_output=True, text=True, timeout=600)
    # the tiny profile holds no train instance out (one per category): a clear stop, after the
    # training ran in the scratch folder, with the pipeline's folders linked and untouched
    assert p.returncode != 0 and "nothing was validated" in p.stderr, p.stderr[-2000:]
    assert (tmp_path / "probe/data/finetune").is_dir()
    assert all((tmp_path / "probe/data" / n).is_symlink() for n in ("assets", "kb", "pretrain"))
    assert sorted(str(f) for f in data.rglob("*")) == before
