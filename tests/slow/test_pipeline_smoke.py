"""The whole DVC pipeline on the tiny profile, from a clean copy of the repository.

The run happens with every non-loopback socket connect blocked and logged (a ``sitecustomize``
on ``PYTHONPATH`` reaches dvc, the notebook kernels and the workers): the test fails if any
process of the pipeline tried to reach the network. It then kills an evaluation mid-way and
checks that the re-run resumes with nothing lost or duplicated.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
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


#: A ``sitecustomize`` for every Python process of the run (dvc, the runner, the notebook
#: kernels, the workers): a connect to anything but the loopback interface raises and is logged.
_NETGUARD = """
import os, socket
_log = os.environ["ROBMRAG_NETGUARD_LOG"]
_connect = socket.socket.connect

def _guarded(self, address):
    if self.family in (socket.AF_INET, socket.AF_INET6):
        host = str(address[0])
        if not (host.startswith("127.") or host in ("::1", "localhost")):
            with open(_log, "a") as f:
                f.write(f"{os.getpid()} {address}\\n")
            raise OSError(f"network access blocked by the test: {address}")
    return _connect(self, address)

socket.socket.connect = _guarded
"""


def test_dvc_repro_tiny_profile(tmp_path: Path) -> None:
    pytest.importorskip("sapien")
    repo = tmp_path / "repo"
    repo.mkdir()
    _copy_repo(repo)
    shutil.copy2(repo / "profiles" / "tiny.yaml", repo / "params.yaml")
    guard = tmp_path / "netguard"
    guard.mkdir()
    (guard / "sitecustomize.py").write_text(_NETGUARD)
    net_log = tmp_path / "network_attempts.log"
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "PYTHONPATH": os.pathsep.join([str(guard), os.environ.get("PYTHONPATH", "")]),
           "ROBMRAG_NETGUARD_LOG": str(net_log)}
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], cwd=repo, check=True)
    subprocess.run([*git, "add", "-A"], cwd=repo, check=True)
    subprocess.run([*git, "commit", "-qm", "smoke"], cwd=repo, check=True)
    dvc = [str(Path(sys.executable).parent / "dvc")]
    run = subprocess.run([*dvc, "repro"], cwd=repo, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-4000:]
    # quiet stages: the cells' progress lines, no kernel transport warning, no cell markers
    printed = run.stdout + run.stderr
    assert "running over TCP" not in printed and "Executing Cell" not in printed, printed[-3000:]
    assert "testset trials" in printed and "split: twin check passed" in printed, printed[-3000:]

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
    seeds = ["0", "1"]  # the tiny profile's base.train_seeds
    assert sorted(pre["seeds"]) == seeds
    for s in seeds:
        assert (repo / f"data/pretrain/seed{s}/model/config.json").exists()
        assert not (repo / f"data/pretrain/seed{s}/model/pose_head.pt").exists()
    fin = json.loads((repo / "reports/metrics/finetune.json").read_text())
    assert fin["data"]["n_examples"] >= 1 and fin["peak_rss_mib"] > 0, fin
    for s in seeds:
        for f in ("adapter_config.json", "pose_head.pt"):
            assert (repo / f"data/finetune/seed{s}/adapter" / f).exists(), (s, f)
    assert (repo / "reports/figures/finetune_losses.png").stat().st_size > 10_000
    assert (repo / "reports/figures/pretrain_loss.png").stat().st_size > 5_000
    ev_all = json.loads((repo / "reports/metrics/evaluate_all.json").read_text())
    assert ev_all["n_episodes"] == testset["episodes"], ev_all
    assert ev_all["method"] == "robmrag-mllm-lora" and sorted(ev_all["seeds"]) == seeds
    assert ev_all["over_seeds"]["0.01"]["all_sample_weighted"]["mean"] is not None
    for s in seeds:
        rows = (repo / f"data/evaluate/all/seed{s}/rows.jsonl").read_text().splitlines()[1:]
        assert len(rows) == testset["episodes"]
        assert all(json.loads(r).get("failure") != "crash" for r in rows), rows[:2]
    # the paper's zero-shot row: the pretrained-only MLLM of every training seed
    ev_zm = json.loads((repo / "reports/metrics/evaluate_zero_shot_mllm.json").read_text())
    assert ev_zm["method"] == "robmrag-mllm" and sorted(ev_zm["seeds"]) == seeds, ev_zm
    # the MLLM settings share zero-shot's retrieval and refinement settings: each episode's
    # reference is computed once over the three settings and every seed, then read from the
    # reference cache (robmrag/evaluate/reference_cache.py)
    cache_use = [json.loads(r).get("reference_cache") for p in
                 ["data/evaluate/zero_shot/rows.jsonl",
                  *(f"data/evaluate/{k}/seed{s}/rows.jsonl" for s in seeds
                    for k in ("zero_shot_mllm", "all"))]
                 for r in (repo / p).read_text().splitlines()[1:]]
    assert cache_use.count("miss") == testset["episodes"], cache_use
    assert cache_use.count("hit") == testset["episodes"] * 2 * len(seeds), cache_use
    # the full method of Table 2 is All's (the components share the fine-tuned MLLM): its rows
    # are reused per seed, not re-simulated
    full = json.loads((repo / "reports/metrics/ablate_components-full.json").read_text())
    assert full["generator"] == "mllm_lora", full
    assert full["reused_rows_of"] == {str(s): f"data/evaluate/all/seed{s}/rows.jsonl"
                                      for s in seeds}, full
    assert full["n_episodes"] >= 1
    split = json.loads((repo / "reports/metrics/split.json").read_text())
    assert split["ok"] and split["n_test_instances"] >= 6, split
    assert all(r["param_distance"] is None or r["param_distance"] >= split["twin_threshold"]
               for r in split["instances"])
    # the reports name each backend's device ("auto" resolved) and time predict's parts
    assert all(d.endswith("[cpu]") for k, d in ev_all["backends"].items()
               if k.startswith("encoder_")), ev_all["backends"]
    assert ev_all["backends"]["renderer"].endswith(": cpu)"), ev_all["backends"]
    parts = ev_all["timings"]["retrieval_parts_ms"]
    assert {"encode_image", "encode_dense"} <= set(parts), parts
    ev_local = json.loads((repo / "reports/metrics/evaluate_local.json").read_text())
    assert ev_local["setting"] == "local" and ev_local["n_episodes"] <= ev_all["n_episodes"]
    for nb in ("33_pretrain", "36_finetune", "40_evaluate@all", "40_evaluate@local"):
        assert (repo / f"reports/executed/{nb}.ipynb").exists(), nb

    status = subprocess.run([*dvc, "status"], cwd=repo, env=env, capture_output=True, text=True)
    assert status.returncode == 0 and "up to date" in status.stdout, status.stdout

    _forced_reruns_reproduce_the_hashes(repo, dvc, env)
    _library_example_runs(repo, env)
    _reports_for_readers(repo, dvc, env)
    _kill_and_resume_evaluation(repo, env, testset["episodes"])
    _kill_one_worker_of_evaluation(repo, env, testset["episodes"])
    # no process of the whole run tried to reach the network
    assert not net_log.exists(), net_log.read_text()[:2000]


def _forced_reruns_reproduce_the_hashes(repo: Path, dvc: list[str], env: dict) -> None:
    """Re-run testset, kb, pretrain and finetune from nothing (their resume logs and the KB's
    features deleted, every trial simulated, every model trained and validated again): each
    output's hash in dvc.lock is the same as before, so every stage below them stays up to
    date. Wall times and completion order live in files DVC does not hash
    (robmrag/volatile.py, .dvcignore)."""
    import yaml

    def outs(lock: dict, stage: str) -> dict:
        # a stage's metrics file reports its wall times by design; no stage depends on it
        return {o["path"]: o.get("md5") for o in lock["stages"][stage]["outs"]
                if not o["path"].startswith("reports/metrics/")}

    stages = ("testset", "kb", "pretrain", "finetune")
    before = yaml.safe_load((repo / "dvc.lock").read_text())
    for f in ("data/testset/trials.jsonl", "data/kb/trials.jsonl", "data/kb/features.json"):
        (repo / f).unlink()
    run = subprocess.run([*dvc, "repro", "--force", "--single-item", *stages], cwd=repo, env=env,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    printed = run.stdout + run.stderr
    assert "testset: resuming" not in printed and "kb: resuming" not in printed, printed[-3000:]
    assert "kb features:" in printed, printed[-3000:]  # computed again, not found up to date
    after = yaml.safe_load((repo / "dvc.lock").read_text())
    for stage in stages:
        assert outs(after, stage) == outs(before, stage), stage
    assert (repo / "data/kb/features.timings.json").is_file()
    assert (repo / "data/pretrain/seed0/log.timings.csv").is_file()
    status = subprocess.run([*dvc, "status"], cwd=repo, env=env, capture_output=True, text=True)
    assert status.returncode == 0 and "up to date" in status.stdout, status.stdout


def _library_example_runs(repo: Path, env: dict) -> None:
    """README § "The library": its code block, and the example notebook that repeats it, run on
    the pipeline's data and draw the episode."""
    import re

    readme = (repo / "README.md").read_text()
    block = re.search(r"<!-- example:library -->\s*```python\n(.*?)```", readme, re.S)
    assert block, "README.md has no library example block"
    (repo / "readme_example.py").write_text(block.group(1))
    for script, printed in (("readme_example.py", " -> "),
                            ("notebooks/examples/one_episode.py", " | ")):
        png = repo / "episode.png"
        png.unlink(missing_ok=True)
        run = subprocess.run([sys.executable, script], cwd=repo, env=env, capture_output=True,
                             text=True, timeout=600)
        assert run.returncode == 0, script + run.stdout[-2000:] + run.stderr[-3000:]
        assert printed in run.stdout and png.stat().st_size > 20_000, run.stdout[-1000:]


def _reports_for_readers(repo: Path, dvc: list[str], env: dict) -> None:
    """The reader's page, the one headline metrics file and the declared plots."""
    page = (repo / "reports/report.html").read_text()
    assert "Table 1" in page and "Gallery" in page and "<table class='rm t1'>" in page
    assert "In [" not in page and "Out[" not in page  # no notebook prompts or code
    summary = json.loads((repo / "reports/metrics/summary.json").read_text())
    assert {"zs_seen", "zs_unseen", "all_seen", "n_seen"} <= set(summary), summary
    shown = subprocess.run([*dvc, "metrics", "show"], cwd=repo, env=env, capture_output=True,
                           text=True)
    assert shown.returncode == 0 and "summary.json" in shown.stdout, shown.stdout + shown.stderr
    assert max(len(line) for line in shown.stdout.splitlines()) <= 120, shown.stdout
    plots = subprocess.run([*dvc, "plots", "show", "--json"], cwd=repo, env=env,
                           capture_output=True, text=True)
    assert plots.returncode == 0, plots.stderr[-2000:]
    drawn = {k for k, v in json.loads(plots.stdout)["data"].items() if v}
    # the tiny profile sweeps K only and trains one learned baseline: those plots stay empty
    assert {"ASR vs K (seen split, sweep backbone)", "Pretraining loss (seed 0)",
            "ASR per category (RobMRAG zero-shot and All, seed means)"} <= drawn, drawn


#: Row fields that do not depend on timing (what a resumed run must reproduce exactly).
_OUTCOME_FIELDS = ("episode_id", "method", "reference_id", "pred_row", "pred_col", "pred_up",
                   "pred_fwd", "success@0.01", "success@0.03", "success@0.1", "failure", "dq")


def _complete_rows(path: Path) -> list[dict]:
    """The complete JSON rows of an evaluation log (a line cut by a kill is skipped)."""
    rows = []
    for line in path.read_text().splitlines()[1:]:
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return rows


def _kill_and_resume_evaluation(repo: Path, env: dict, n_episodes: int) -> None:
    """SIGKILL evaluate@zero_shot after two episodes, re-run it: the rows written before the
    kill are kept, the rest are done once, and every outcome equals the uninterrupted run's."""
    rows_path = repo / "data/evaluate/zero_shot/rows.jsonl"
    reference = {r["episode_id"]: r for r in _complete_rows(rows_path)}
    assert len(reference) == n_episodes
    rows_path.unlink()
    cmd = [sys.executable, "-m", "robmrag.nb", "evaluate", "--item", "setting=zero_shot"]
    proc = subprocess.Popen(cmd, cwd=repo, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and proc.poll() is None:
        if rows_path.exists() and len(_complete_rows(rows_path)) >= 2:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = _complete_rows(rows_path)
    assert 2 <= len(before) < n_episodes, f"killed after {len(before)} of {n_episodes} rows"

    run = subprocess.run(cmd, cwd=repo, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert f"resuming, {len(before)}/{n_episodes}" in run.stdout, run.stdout[-2000:]
    after = _complete_rows(rows_path)
    ids = [r["episode_id"] for r in after]
    assert len(ids) == len(set(ids)) == n_episodes and set(ids) == set(reference)
    by_id = {r["episode_id"]: r for r in after}
    for r in before:  # nothing written before the kill was lost or redone
        assert by_id[r["episode_id"]] == r
    for eid, r in by_id.items():
        assert {k: r.get(k) for k in _OUTCOME_FIELDS} == {
            k: reference[eid].get(k) for k in _OUTCOME_FIELDS}, eid
    # the re-runs read every reference from the cache and their outcomes equal the first run's
    # (which computed them, or read what All computed): a cached reference gives a computed row's
    assert {r.get("reference_cache") for r in after} == {"hit"}


def _kill_one_worker_of_evaluation(repo: Path, env: dict, n_episodes: int) -> None:
    """Run evaluate@zero_shot on two workers and SIGKILL one of them once a row is written: the
    stage replaces it, retries its episode and completes by itself, with every outcome equal to
    the undisturbed run's."""
    import psutil
    import yaml

    rows_path = repo / "data/evaluate/zero_shot/rows.jsonl"
    reference = {r["episode_id"]: r for r in _complete_rows(rows_path)}
    params = yaml.safe_load((repo / "params.yaml").read_text())
    params["base"]["workers"] = 2
    (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    rows_path.unlink()
    log = repo / "evaluate_under_fire.log"
    cmd = [sys.executable, "-m", "robmrag.nb", "evaluate", "--item", "setting=zero_shot"]
    with log.open("w") as out:
        proc = subprocess.Popen(cmd, cwd=repo, env=env, stdout=out, stderr=subprocess.STDOUT)
        killed = None
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline and proc.poll() is None and killed is None:
            if rows_path.exists() and len(_complete_rows(rows_path)) >= 1:
                workers = [c for c in psutil.Process(proc.pid).children(recursive=True)
                           if "spawn_main" in " ".join(c.cmdline())]
                if workers:
                    killed = workers[0].pid
                    os.kill(killed, signal.SIGKILL)
            time.sleep(0.05)
        assert proc.wait(timeout=600) == 0, log.read_text()[-3000:]
    assert killed is not None, "no worker to kill: the evaluation ended first"
    text = log.read_text()
    assert "retries" in text, text[-2000:]
    after = _complete_rows(rows_path)
    ids = [r["episode_id"] for r in after]
    assert len(ids) == len(set(ids)) == n_episodes and set(ids) == set(reference)
    for r in after:
        assert {k: r.get(k) for k in _OUTCOME_FIELDS} == {
            k: reference[r["episode_id"]].get(k) for k in _OUTCOME_FIELDS}, r["episode_id"]
