"""``robmrag bench ...``: benchmark entry points, each returning one JSON-ready dict."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np


def _library(P, tmp: Path):
    """The project's asset library if the ``assets`` stage has run, else a fresh small one."""
    from robmrag.assets import build_library, load_library

    root = Path(P.base.data_dir) / "assets"
    if (root / "index.csv").exists():
        return load_library(root), root
    root = tmp / "assets"
    return build_library(root, instances_per_category=2, seed=P.base.seed,
                         train_fraction=0.5), root


def bench_sim_cli(params_file: str = "params.yaml", n_per_category: int = 2, workers: int = 2,
                  fresh: int = 4) -> dict:
    """``robmrag bench sim``: episode costs and, per category, oracle acceptance and the naive
    policy's success (random object pixel, direction facing the camera) at each delta.

    Episodes are drawn (not accepted) from test instances, ``n_per_category`` per category, so
    ``oracle_accept_rate`` is the acceptance rate of fresh draws and the naive policy is scored
    on the same draws.
    """
    from robmrag.assets import category_names, iter_assets
    from robmrag.config import load_params
    from robmrag.sim.bench import bench_sim
    from robmrag.sim.episodes import sample_episode

    _, P = load_params(params_file)
    with tempfile.TemporaryDirectory() as tmp:
        index, root = _library(P, Path(tmp))
        items = []
        for c_i, cat in enumerate(category_names()):
            assets = list(iter_assets(index, root, split="test", category=cat))
            for k in range(n_per_category):
                a = assets[k % len(assets)]
                rng = np.random.default_rng([P.base.seed, 99, c_i, k])
                items.append((a, sample_episode(a, rng, P.episodes, f"bench/{a.key}/{k}",
                                                camera=P.camera)))
        res = bench_sim(items, scene_cfg=P.scene, rollout_cfg=P.rollout, sampling_cfg=P.episodes,
                        n_workers=workers, n_fresh=fresh)
    res.pop("rows", None)
    per = res["per_category"]
    key = f"{min(P.rollout.deltas):g}"
    acc = [v.get("oracle_accept_rate", 0.0) for v in per.values()]
    nai = [v.get("naive_success", {}).get(key, 0.0) for v in per.values()]
    res["summary"] = {
        "categories": len(per),
        "mean_oracle_accept_rate": float(np.mean(acc)) if acc else 0.0,
        f"mean_naive_success@{key}": float(np.mean(nai)) if nai else 0.0,
    }
    return res
