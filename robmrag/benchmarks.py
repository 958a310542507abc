"""``robmrag bench ...``: benchmark entry points, each returning one JSON-ready dict."""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from robmrag.plotting import save_figure


def _library(P, tmp: Path):
    """The project's asset library if the ``assets`` stage has run, else a fresh small one."""
    from robmrag.assets import build_library, load_library

    root = Path(P.base.data_dir) / "assets"
    if (root / "index.csv").exists():
        return load_library(root), root
    root = tmp / "assets"
    return build_library(root, instances_per_category=2, seed=P.base.seed,
                         train_fraction=0.5), root


def _testset_items(P, n_per_category: int) -> list | None:
    """Up to ``n_per_category`` frozen test episodes per category, if the test set exists."""
    import json

    from robmrag.assets import load_asset
    from robmrag.config import testset_dir
    from robmrag.sim.types import EpisodeSpec

    path = testset_dir(P) / "episodes.jsonl"
    if not path.exists():
        return None
    items, per = [], {}
    for line in path.read_text().splitlines():
        d = json.loads(line)
        d.pop("split", None)
        if per.get(d["category"], 0) < n_per_category:
            per[d["category"]] = per.get(d["category"], 0) + 1
            ep = EpisodeSpec.from_dict(d)
            items.append((load_asset(ep.asset_dir), ep))
    return items


def _bench_items(P, n_per_category: int, tmp: Path) -> tuple[list, str]:
    """``n_per_category`` frozen test episodes per category, or fresh draws from test instances
    (the library's, or a small one built in ``tmp``) when there is no test set."""
    from robmrag.assets import category_names, iter_assets
    from robmrag.sim.episodes import sample_episode

    items = _testset_items(P, n_per_category)
    if items is not None:
        return items, "testset"
    index, root = _library(P, tmp)
    items = []
    for c_i, cat in enumerate(category_names()):
        assets = list(iter_assets(index, root, split="test", category=cat))
        for k in range(n_per_category if assets else 0):
            a = assets[k % len(assets)]
            rng = np.random.default_rng([P.base.seed, 99, c_i, k])
            items.append((a, sample_episode(a, rng, P.episodes, f"bench/{a.key}/{k}",
                                            camera=P.camera)))
    return items, "fresh draws"


def bench_scaling_cli(params_file: str = "params.yaml", n_per_category: int = 2,
                      workers: tuple[int, ...] = (1, 2),
                      figure: str | Path = "reports/figures/sim_scaling.png",
                      metrics: str | Path = "reports/metrics/bench_scaling.json") -> dict:
    """``robmrag bench scaling``: episodes per second on 1, 2, ... long-lived workers (the same
    episodes each time), written to ``metrics`` and drawn to ``figure``."""
    from robmrag.config import load_params
    from robmrag.sim.bench import bench_sim_scaling

    _, P = load_params(params_file)
    with tempfile.TemporaryDirectory() as tmp:
        items, source = _bench_items(P, n_per_category, Path(tmp))
        res = bench_sim_scaling(items, workers, scene_cfg=P.scene, rollout_cfg=P.rollout,
                                sampling_cfg=P.episodes)
    res["episodes_from"] = source
    res["profile"] = P.base.profile
    res["host"]["render_device"] = render_device()
    _write_json(res, metrics)
    res["figure"] = str(plot_sim_scaling(res, figure))
    return res


def _write_json(res: dict, path: str | Path) -> None:
    """A bench's result as indented JSON at ``path`` (parent folders made)."""
    import json

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(res, indent=2, sort_keys=True, default=str) + "\n")


def bench_retrieval_cli(params_file: str = "params.yaml",
                        figure: str | Path = "reports/figures/retrieval_scaling.png",
                        metrics: str | Path = "reports/metrics/bench_retrieval.json",
                        sizes: tuple[int, ...] = (1000, 5000, 20000),
                        n_queries: int = 12) -> dict:
    """``robmrag bench retrieval``: per-level retrieval times at the built KB and at synthetic
    KBs of ``sizes`` records (:func:`robmrag.retrieval.bench.bench_retrieval`), written to
    ``metrics`` and drawn against KB size to ``figure``."""
    import os
    import platform

    from robmrag.config import load_params
    from robmrag.retrieval.bench import bench_retrieval, plot_retrieval_scaling

    _, P = load_params(params_file)
    res = bench_retrieval(P, sizes=sizes, n_queries=n_queries)
    res["host"] = {"cpus": os.cpu_count(), "machine": platform.machine(),
                   "python": platform.python_version()}
    _write_json(res, metrics)
    res["figure"] = str(plot_retrieval_scaling(res, figure))
    return res


def render_device() -> str:
    """The first line of SAPIEN's device summary (``GPU: llvmpipe ...`` under lavapipe)."""
    import sapien

    lines = sapien.render.get_device_summary().strip().splitlines()
    return lines[0].strip() if lines else "unknown"


def plot_sim_scaling(res: dict, path: str | Path) -> Path:
    """Episodes per second against workers, with the ideal linear line from one worker."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    pts = res["points"]
    w = [p["workers"] for p in pts]
    eps = [p["episodes_per_s"] for p in pts]
    fig, ax = plt.subplots(figsize=(4.4, 3.2), dpi=130)
    ax.plot(w, eps, marker="o", lw=2, label="measured")
    ax.plot(w, [eps[0] / w[0] * x for x in w], ls="--", color="black", lw=1,
            label="linear from 1 worker")
    for i, (x, y) in enumerate(zip(w, eps, strict=True)):
        # below the measured line (the linear one runs above it), the last label leftwards so
        # that it stays inside the axes
        last = i == len(w) - 1
        ax.annotate(f"{y:.2f}/s", (x, y), textcoords="offset points", fontsize=7,
                    xytext=(-6, -11) if last else (6, -11), ha="right" if last else "left")
    # log-log: worker counts double, and linear scaling stays a straight line
    ax.set_xscale("log", base=2)
    ax.set_yscale("log", base=2)
    ax.set_xticks(w, [str(x) for x in w])
    ax.minorticks_off()
    ax.yaxis.set_major_locator(matplotlib.ticker.LogLocator(base=2, subs=(1.0, 1.5)))
    ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.margins(x=0.08, y=0.15)
    ax.set_xlabel("long-lived workers (one core each)")
    ax.set_ylabel("episodes per second")
    h = res["host"]
    ax.set_title(f"Simulator throughput, {pts[0]['n']} released-protocol episodes\n"
                 f"{h['cpus']} CPUs ({h['machine']}), render device {h.get('render_device', '?')}",
                 fontsize=7)
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def bench_sim_cli(params_file: str = "params.yaml", n_per_category: int = 4, workers: int = 2,
                  fresh: int = 4) -> dict:
    """``robmrag bench sim``: episode costs and, per category, the oracle and the naive policy
    (random object pixel, approach along the viewing direction) at each delta.

    With a frozen test set (``data/testset``), ``n_per_category`` of its episodes per category are
    run: there ``oracle_success`` re-runs the oracle with fresh noise on solvable episodes and the
    naive policy is scored on the same episodes, and ``testset_acceptance`` is each category's
    acceptance rate over all the stage's trials. Without one, fresh draws from test instances
    are run and ``oracle_accept_rate`` is their acceptance rate.
    """
    import json

    from robmrag.config import load_params
    from robmrag.sim.bench import bench_sim

    _, P = load_params(params_file)
    with tempfile.TemporaryDirectory() as tmp:
        items, source = _bench_items(P, n_per_category, Path(tmp))
        # timed as the pipeline runs its episodes: the test set's oracle pulls and the
        # evaluations' episodes render no frame after the pull (only the evaluation gallery's few
        # cases and the KB's accepted records render one)
        rcfg = dataclasses.replace(P.rollout, render_final=False)
        res = bench_sim(items, scene_cfg=P.scene, rollout_cfg=rcfg, sampling_cfg=P.episodes,
                        n_workers=workers, n_fresh=fresh)
    res["episodes_from"] = source
    res["final_render"] = "off (as the test set's and the evaluations' episodes run)"
    metrics = Path("reports/metrics/testset.json")
    if source == "testset" and metrics.exists():
        for row in json.loads(metrics.read_text())["per_category"]:
            res["per_category"].setdefault(row["category"], {})["testset_acceptance"] = (
                row["acceptance_rate"])
    res.pop("rows", None)
    per = res["per_category"]
    acc_key = "testset_acceptance" if source == "testset" else "oracle_accept_rate"
    acc = [v.get(acc_key, 0.0) for v in per.values()]
    res["summary"] = {"categories": len(per),
                      f"mean_{acc_key}": float(np.mean(acc)) if acc else 0.0}
    for d in P.rollout.deltas:
        key = f"{d:g}"
        for pol in ("oracle", "naive"):
            v = [c.get(f"{pol}_success", {}).get(key, 0.0) for c in per.values()]
            res["summary"][f"mean_{pol}_success@{key}"] = float(np.mean(v)) if v else 0.0
    return res


def bench_faults_cli(params_file: str = "params.yaml", n_per_category: int = 8,
                     workers: int = 2, kill_every_s: float = 30.0, seed: int = 0,
                     metrics: str | Path = "reports/metrics/bench_faults.json") -> dict:
    """``robmrag bench faults``: a soak run of the worker pool under fire.

    Runs ``n_per_category`` frozen test episodes per category (the released oracle's pull, as
    ``bench sim`` times them) on ``workers`` long-lived workers twice: undisturbed, then while a
    thread SIGKILLs a random worker every ``kill_every_s`` seconds. Reports the episodes, kills,
    retries, episodes lost (must be 0), whether every row equals the undisturbed run's, and the
    throughput ratio. Written to ``metrics``.
    """
    import os
    import random
    import signal
    import threading
    import time

    from robmrag.config import load_params
    from robmrag.parallel import WorkerPool
    from robmrag.sim.bench import _init_worker, _map_worker

    _, P = load_params(params_file)
    cfgs = (P.scene, P.rollout, P.episodes)
    with tempfile.TemporaryDirectory() as tmp:
        items, source = _bench_items(P, n_per_category, Path(tmp))
    tasks = [(it, "oracle") for it in items]

    def keep(r: dict) -> tuple:
        return (r["episode_id"], r["failure"], tuple(sorted(r["success"].items())),
                round(float(r["dq"]), 9))

    def run(killer: bool) -> tuple[dict, float, int, object]:
        rows: dict[str, dict] = {}
        kills = 0
        with WorkerPool(_map_worker, workers, _init_worker, (cfgs, 1, None, None),
                        task_timeout=P.base.task_timeout_s, max_retries=P.base.task_retries,
                        on_failure=lambda t, f: {"episode_id": t[0][1].episode_id,
                                                 "failure": f.kind, "success": {}, "dq": 0.0},
                        ) as pool:
            stop = threading.Event()

            def shoot() -> None:
                nonlocal kills
                rng = random.Random(seed)
                while not stop.wait(kill_every_s):
                    pids = pool.worker_pids()
                    if pids:
                        os.kill(rng.choice(pids), signal.SIGKILL)
                        kills += 1

            t0 = time.perf_counter()
            th = threading.Thread(target=shoot, daemon=True)
            if killer:
                th.start()
            for _, r in pool.imap(tasks, label=f"faults bench ({'killing' if killer else 'calm'})",
                                  unit="episode"):
                rows.setdefault(r["episode_id"], r)
            wall = time.perf_counter() - t0
            stop.set()
            faults = pool.faults
        return rows, wall, kills, faults

    calm, calm_wall, _, _ = run(False)
    shot, shot_wall, kills, faults = run(True)
    lost = sorted(set(calm) - set(shot))
    same = sum(keep(calm[k]) == keep(shot[k]) for k in calm if k in shot)
    res = {
        "episodes": len(tasks), "episodes_from": source, "workers": workers,
        "kill_every_s": kill_every_s, "kills": kills, "retries": faults.retries,
        "worker_deaths": faults.worker_deaths, "restarts": faults.restarts,
        "crashed_rows": faults.crashed, "timeout_rows": faults.timeouts,
        "lost_rows": len(lost), "rows_identical_to_undisturbed": same,
        "all_rows_identical": same == len(calm) and not lost,
        "undisturbed_episodes_per_s": len(tasks) / calm_wall,
        "under_fire_episodes_per_s": len(tasks) / shot_wall,
        "throughput_ratio": calm_wall / shot_wall,
        "host": {"cpus": os.cpu_count()}, "profile": P.base.profile,
    }
    _write_json(res, metrics)
    return res


def bench_refine_cli(threads: int = 1) -> dict:
    """``robmrag bench refine``: CPU cost of 3D-aware refinement on a synthetic cabinet.

    Per image size and lifting stride: reconstruction (RGB-D -> Gaussians), one rendered view and
    a full K = 6 refinement (7 renders + IMD), in ms; target <= 2 s per query at the small
    profile's resolution (336x336, stride 2). The CUDA figure comes from
    ``python -m robmrag.refine.bench --compare`` on a GPU machine.
    """
    import contextlib
    import sys

    from robmrag.refine.bench import benchmark_cpu

    with contextlib.redirect_stdout(sys.stderr):
        rows = benchmark_cpu(threads=threads)
    out = {"threads": threads, "backend": "cpu", "rows": [
        {"side": r["side"], "stride": r["stride"], "n_gaussians": r["n_gaussians"],
         "reconstruct_ms": round(r["reconstruct_s"] * 1e3, 2),
         "render_view_ms": round(r["render_s"] * 1e3, 2),
         "refine_k6_ms": round(r["refine_s"] * 1e3, 1)} for r in rows]}
    small = [r for r in out["rows"] if r["side"] == 336 and r["stride"] == 2]
    if small:
        out["targets"] = {"refine_k6_le_2s_at_336_stride2": small[0]["refine_k6_ms"] <= 2000}
    return out
