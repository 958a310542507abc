"""Simulator benchmark: episode cost in a long-lived worker vs a fresh process, pool throughput,
and (given assets of several categories) per-category oracle acceptance and naive-policy success.

Every timed episode is a full episode of the protocol: build the scene, settle, render the
observation, one pull of the first oracle of ``episodes.oracles`` on the instructed part (the
released affordance + GT-normal action), the pull with the bounded gripper (10k steps at dt 1/500
by default) and the final render.
"""

from __future__ import annotations

import os
import pickle
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from robmrag.assets.model import AssetInfo
from robmrag.sim.config import EpisodeSamplingConfig, RolloutConfig, SceneConfig
from robmrag.sim.types import EpisodeSpec

Item = tuple[AssetInfo, EpisodeSpec]
_WORLD = None
_CFGS: tuple[SceneConfig, RolloutConfig, EpisodeSamplingConfig] | None = None


def _pin(core: int | None, lp_threads: int) -> None:
    os.environ["LP_NUM_THREADS"] = str(lp_threads)
    if core is not None and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {core % (os.cpu_count() or 1)})
        except OSError:  # pragma: no cover
            pass


def _init_worker(cfgs, lp_threads: int, core: int | None, warm: Item | None) -> None:
    """Process-pool initializer: pin, build the long-lived SimWorld, pay the first picture."""
    global _WORLD, _CFGS
    _pin(core, lp_threads)
    from robmrag.sim.world import SimWorld

    _CFGS = cfgs
    _WORLD = SimWorld(cfgs[0], gripper_scale=cfgs[1].gripper_scale)
    if warm is not None:
        _run_one(warm, "oracle")


def _init_pool_worker(
    cfgs, lp_threads: int, n_workers: int, warm: Item | None, counter, ready
) -> None:
    with counter.get_lock():
        core = counter.value % n_workers
        counter.value += 1
    _init_worker(cfgs, lp_threads, core, warm)
    with ready.get_lock():
        ready.value += 1


def _run_one(item: Item, policy: str) -> dict:
    """Run one episode with ``policy`` (``oracle`` or ``naive``) in this worker's world."""
    from robmrag.sim.episodes import accept_episode, accepted
    from robmrag.sim.oracle import naive_action
    from robmrag.sim.rollout import rollout

    asset, ep = item
    scene_cfg, rcfg, scfg = _CFGS
    t0 = time.perf_counter()
    if policy == "oracle":
        # one pull of the released oracle on the episode's instructed part (the unit of cost)
        acc = accept_episode(_WORLD, asset, ep, scfg, rcfg, oracles=scfg.oracles[:1])
        out, ok = acc.outcome, acc.accepted
    else:
        rng = np.random.default_rng(ep.seed + 104729)
        out = rollout(_WORLD, asset, ep, lambda obs: naive_action(obs, rng), rcfg).outcome
        ok = accepted(out, scfg)
    return {
        "episode_id": ep.episode_id,
        "category": ep.category,
        "policy": policy,
        "wall_s": time.perf_counter() - t0,
        "success": out.success,
        "failure": out.failure,
        "accepted": ok,
        "n_steps": out.n_steps,
        "dq": out.dq,
        "direction_dot": out.direction_dot,
        "reset_s": out.extra.get("reset_s"),
        "execute_s": out.extra.get("execute_s"),
        "final_render_s": out.extra.get("final_render_s"),
        "error": out.extra.get("error"),
    }


def _map_worker(args: tuple[Item, str]) -> dict:
    return _run_one(*args)


def _fresh_main() -> None:  # pragma: no cover - runs in a child process
    """Entry of the fresh-process run: ``python -c 'from robmrag.sim.bench import _fresh_main; _fresh_main()' FILE``."""
    with open(sys.argv[1], "rb") as f:
        cfgs, item = pickle.load(f)
    _init_worker(cfgs, int(os.environ.get("LP_NUM_THREADS", "1")), None, None)
    _run_one(item, "oracle")


def _stats(xs: Sequence[float]) -> dict:
    if not xs:
        return {"n": 0}
    a = np.asarray(xs, dtype=float)
    return {
        "n": int(a.size),
        "median_s": float(np.median(a)),
        "mean_s": float(a.mean()),
        "p90_s": float(np.percentile(a, 90)),
        "min_s": float(a.min()),
    }


def _per_category(rows: list[dict], deltas: Sequence[float]) -> dict:
    by: dict[str, dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        by[r["category"]][r["policy"]].append(r)
    out = {}
    for cat in sorted(by):
        d: dict = {}
        orc, nai = by[cat].get("oracle", []), by[cat].get("naive", [])
        if orc:
            d["n"] = len(orc)
            d["oracle_accept_rate"] = float(np.mean([r["accepted"] for r in orc]))
            d["oracle_success"] = {
                f"{x:g}": float(np.mean([r["success"][f"{x:g}"] for r in orc])) for x in deltas
            }
        if nai:
            d["naive_n"] = len(nai)
            d["naive_success"] = {
                f"{x:g}": float(np.mean([r["success"][f"{x:g}"] for r in nai])) for x in deltas
            }
            fails: dict[str, int] = defaultdict(int)
            for r in nai:
                fails[str(r["failure"])] += 1
            d["naive_failures"] = dict(sorted(fails.items()))
        out[cat] = d
    return out


def _pool_run(items: Sequence[Item], cfgs: tuple, n_workers: int, lp_threads: int,
              naive: bool) -> tuple[list[dict], float, list[dict]]:
    """Oracle episodes of ``items`` on ``n_workers`` warmed-up long-lived workers (one core
    each): their rows, the wall seconds of that batch alone (start-up excluded), and the naive
    policy's rows on the same items if asked."""
    ctx = get_context("spawn")
    counter, ready = ctx.Value("i", 0), ctx.Value("i", 0)
    with ProcessPoolExecutor(
        n_workers,
        mp_context=ctx,
        initializer=_init_pool_worker,
        initargs=(cfgs, lp_threads, n_workers, items[0], counter, ready),
    ) as ex:
        futs = [ex.submit(time.sleep, 0.0) for _ in range(n_workers)]  # start every worker
        while ready.value < n_workers:
            time.sleep(0.05)
        for f in futs:
            f.result()
        t0 = time.perf_counter()
        rows = list(ex.map(_map_worker, [(it, "oracle") for it in items]))
        wall = time.perf_counter() - t0
        naive_rows = list(ex.map(_map_worker, [(it, "naive") for it in items])) if naive else []
    return rows, wall, naive_rows


def bench_sim_scaling(items: Sequence[Item], workers: Sequence[int] = (1, 2), *,
                      scene_cfg: SceneConfig | None = None,
                      rollout_cfg: RolloutConfig | None = None,
                      sampling_cfg: EpisodeSamplingConfig | None = None,
                      lp_threads: int = 1) -> dict:
    """Episodes per second of the same ``items`` on 1, 2, ... long-lived workers.

    Returns:
        ``host`` and ``points``: one ``{workers, episodes_per_s, wall_s, n, speedup,
        efficiency}`` per worker count (speedup and efficiency against the first count).
    """
    if not items:
        raise ValueError("bench_sim_scaling needs at least one (asset, episode)")
    cfgs = (scene_cfg or SceneConfig(), rollout_cfg or RolloutConfig(),
            sampling_cfg or EpisodeSamplingConfig())
    points = []
    for w in workers:
        rows, wall, _ = _pool_run(items, cfgs, w, lp_threads, naive=False)
        points.append({"workers": w, "n": len(items), "wall_s": wall,
                       "episodes_per_s": len(items) / wall,
                       "n_crashed": sum(r["failure"] == "crash" for r in rows)})
    base = points[0]["episodes_per_s"] / points[0]["workers"]
    for pt in points:
        pt["speedup"] = pt["episodes_per_s"] / points[0]["episodes_per_s"]
        pt["efficiency"] = pt["episodes_per_s"] / (base * pt["workers"])
    return {"host": {"cpus": os.cpu_count(), "python": platform.python_version(),
                     "machine": platform.machine(), "lp_num_threads": lp_threads},
            "points": points}


def bench_sim(
    items: Sequence[Item],
    *,
    scene_cfg: SceneConfig | None = None,
    rollout_cfg: RolloutConfig | None = None,
    sampling_cfg: EpisodeSamplingConfig | None = None,
    n_workers: int = 2,
    n_fresh: int = 3,
    naive: bool = True,
    lp_threads: int = 1,
) -> dict:
    """Measure the simulator on ``items`` and report per-category oracle / naive statistics.

    Args:
        items: ``(asset, episode)`` pairs; all are run (oracle) for the long-lived timing, the
            pool throughput, and (``naive``) once more with the naive policy in the pool.
        scene_cfg: Physics settings (default: released).
        rollout_cfg: Rollout settings (default: released straight pull with the final render).
        sampling_cfg: Acceptance settings (default: released).
        n_workers: Long-lived workers of the process pool (one per core).
        n_fresh: Episodes also run the released-harness way, one fresh Python process each
            (each pays interpreter start, imports and the renderer's first picture).
        naive: Also run the naive policy (random object pixel, ``up_cam = (1, 0, 0)``).
        lp_threads: ``LP_NUM_THREADS`` of every worker.

    Returns:
        A JSON-ready dict: ``long_lived`` (single pinned core; median/mean/p90 wall seconds per
        episode and phase medians), ``fresh_process`` (same, with ``ratio_vs_long_lived``),
        ``pool`` (``episodes_per_s`` over ``n_workers`` long-lived workers), ``targets``,
        ``per_category`` and ``rows`` (one per episode run, failures included).
    """
    if not items:
        raise ValueError("bench_sim needs at least one (asset, episode)")
    cfgs = (
        scene_cfg or SceneConfig(),
        rollout_cfg or RolloutConfig(),
        sampling_cfg or EpisodeSamplingConfig(),
    )
    ctx = get_context("spawn")
    warm = items[0]

    # 1) one long-lived worker on one core
    with ProcessPoolExecutor(
        1, mp_context=ctx, initializer=_init_worker, initargs=(cfgs, lp_threads, 0, warm)
    ) as ex:
        long_rows = list(ex.map(_map_worker, [(it, "oracle") for it in items]))
    long_t = [r["wall_s"] for r in long_rows]

    # 2) the released-harness way: one fresh process per episode, same core
    fresh_t = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, it in enumerate(items[:n_fresh]):
            f = Path(tmp) / f"item{i}.pkl"
            f.write_bytes(pickle.dumps((cfgs, it)))
            env = {**os.environ, "LP_NUM_THREADS": str(lp_threads)}
            t0 = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    "-c",
                    "from robmrag.sim.bench import _fresh_main; _fresh_main()",
                    str(f),
                ],
                check=True,
                env=env,
                capture_output=True,
                preexec_fn=(lambda: os.sched_setaffinity(0, {0}))
                if hasattr(os, "sched_setaffinity")
                else None,
            )
            fresh_t.append(time.perf_counter() - t0)

    # 3) throughput on n_workers long-lived workers
    pool_rows, pool_wall, naive_rows = _pool_run(items, cfgs, n_workers, lp_threads, naive)

    ll = _stats(long_t)
    for k in ("reset_s", "execute_s", "final_render_s"):
        vals = [r[k] for r in long_rows if r[k] is not None]
        if vals:
            ll[f"median_{k}"] = float(statistics.median(vals))
    ll["median_n_steps"] = float(statistics.median(r["n_steps"] for r in long_rows))
    fr = _stats(fresh_t)
    if fresh_t:
        fr["ratio_vs_long_lived"] = fr["median_s"] / ll["median_s"]
    eps = len(items) / pool_wall
    return {
        "n_episodes": len(items),
        "host": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "machine": platform.machine(),
            "lp_num_threads": lp_threads,
        },
        "protocol": {
            "timestep": cfgs[0].timestep,
            "steps_per_episode": cfgs[1].n_steps_straight,
            "mode": cfgs[1].mode,
            "image": [warm[1].camera.height, warm[1].camera.width],
        },
        "long_lived": ll,
        "fresh_process": fr,
        "pool": {
            "n_workers": n_workers,
            "n": len(items),
            "wall_s": pool_wall,
            "episodes_per_s": eps,
        },
        "targets": {
            "long_lived_median_le_0.35s": bool(ll["median_s"] <= 0.35),
            "pool_ge_5_episodes_per_s": bool(eps >= 5.0),
        },
        "per_category": _per_category(long_rows + naive_rows, cfgs[1].deltas),
        "n_crashed": sum(r["failure"] == "crash" for r in long_rows + pool_rows + naive_rows),
        "rows": long_rows + naive_rows,
    }


def bench_render_device(n_pictures: int = 30, category: str = "StorageFurniture",
                        side: int = 336) -> dict:
    """Time one benchmark picture (RGB, depth, segmentation, points) in a long-lived renderer.

    Builds one procedural ``category`` instance in a temporary folder, draws an episode with the
    released camera at ``side`` x ``side``, and renders it ``n_pictures`` times after a first
    (warm-up) picture.

    Returns:
        ``device_summary`` (SAPIEN's device list), ``first_picture_s`` (renderer set-up + first
        picture), ``picture_ms`` (median of the rest) and the picture size.
    """
    import dataclasses

    import sapien

    from robmrag.assets import build_library, iter_assets
    from robmrag.sim.config import CameraConfig
    from robmrag.sim.episodes import sample_episode
    from robmrag.sim.world import SimWorld

    with tempfile.TemporaryDirectory() as tmp:
        lib = build_library(Path(tmp) / "a", instances_per_category={category: 2}, seed=0,
                            train_fraction=0.5)
        asset = next(iter_assets(lib, Path(tmp) / "a"))
        cam = dataclasses.replace(CameraConfig(), width=side, height=side)
        ep = sample_episode(asset, np.random.default_rng(0), EpisodeSamplingConfig(), "bench",
                            camera=cam)
        t0 = time.perf_counter()
        world = SimWorld()
        world.reset(asset, ep, render=True)
        first = time.perf_counter() - t0
        times = []
        for _ in range(n_pictures):
            t = time.perf_counter()
            world.render()
            times.append(time.perf_counter() - t)
    return {"device_summary": sapien.render.get_device_summary(),
            "first_picture_s": round(first, 3),
            "picture_ms": round(1e3 * statistics.median(times), 2), "side": side,
            "n_pictures": n_pictures}
