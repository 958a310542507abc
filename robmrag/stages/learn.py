"""The ``learn@<method>`` stages: train a learned baseline (:mod:`robmrag.methods.learned`).

1. Data from the TRAIN instances of SEEN categories only, in the simulator, on long-lived
   workers (a pure function of each sample's seed): FlowBot3D-style rendered views with their
   ground-truth articulation flow; Where2Act-style interaction trials (a random object pixel
   and pull, executed with the benchmark's gripper, success or failure). Logged to
   ``data/learned/<method>/samples.npz``.
2. The network, trained once per training seed (``base.train_seeds``), deterministically.

Writes ``data/learned/<method>/{samples.npz, seed<s>/{model.pt, log.csv}}``,
``reports/metrics/learn_<method>.json`` and ``reports/figures/learn_<method>.png`` (the loss
curves of every seed).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from robmrag.parallel import TaskFailure, WorkerPool, pool_options
from robmrag.plotting import save_figure
from robmrag.progress import Progress

_WORLD: Any = None
_P: Any = None


@dataclass(frozen=True)
class Sample:
    """One training sample to make."""

    kind: str
    category: str
    asset_dir: str
    seed: tuple[int, ...]
    side: int


@dataclass
class LearnResult:
    """What the stage produced: the metrics, the first seed's log, the figure."""

    metrics: dict
    log: pd.DataFrame
    figure_path: Path


def _init(P: Any) -> None:
    global _WORLD, _P
    from robmrag.sim.world import SimWorld

    _P = P
    _WORLD = SimWorld(P.scene, gripper_scale=P.rollout.gripper_scale)


def _make(s: Sample) -> dict:
    """One sample: the network inputs and the targets of its method's
    :class:`~robmrag.methods.learned.PixelTask` (see the module docstring)."""
    from robmrag.assets import load_asset
    from robmrag.methods.learned import pixel_inputs, pixel_task
    from robmrag.sim.episodes import sample_episode

    P, world = _P, _WORLD
    asset = load_asset(s.asset_dir)
    rng = np.random.default_rng(list(s.seed))
    ep = sample_episode(asset, rng, P.episodes, f"learn/{s.kind}/{asset.key}", camera=P.camera)
    obs = world.reset(asset, ep)
    x = pixel_inputs(obs, s.side).astype(np.float16)
    return {"x": x, **pixel_task(s.kind).make_sample(world, obs, ep, rng, P, s.side)}


def _lost(s: Sample, f: TaskFailure) -> dict:
    return {"lost": f"{f.kind}: {f.detail}"}


def collect(P: Any, name: str, cfg: Any, out: Path) -> dict[str, np.ndarray]:
    """Make (or reuse) the training samples of ``name``: ``out/samples.npz``."""
    from robmrag.assets import load_library
    from robmrag.methods.learned import pixel_task
    from robmrag.runlog import fingerprint

    lib = load_library(Path(P.base.data_dir) / "assets")
    train = lib[lib.split == "train"].sort_values(["category", "instance_id"])
    root = Path(P.base.data_dir) / "assets"
    dirs = [(r.category, str(root / r.path)) for r in train.itertuples()]
    if not dirs:
        raise ValueError(f"learn@{name}: the asset library has no train instance")
    fp = fingerprint({"name": name, "cfg": asdict(cfg), "seed": P.base.seed, "dirs": dirs,
                      "sections": {k: asdict(getattr(P, k)) for k in
                                   ("scene", "camera", "episodes", "rollout")}},
                     ("sim", "assets", "methods", "stages/learn.py"))
    f = out / "samples.npz"
    if f.is_file():
        z = np.load(f, allow_pickle=False)
        if str(z["fingerprint"]) == fp:
            print(f"learn@{name}: {len(z['x'])} samples already in {f}")
            return {k: z[k] for k in z.files}
    tasks = [Sample(name, c, d, (P.base.seed, 50, i), cfg.side)
             for i, (c, d) in enumerate(dirs[k % len(dirs)] for k in range(cfg.samples))]
    got: dict[int, dict] = {}
    with WorkerPool(_make, P.base.workers, _init, (P,), on_failure=_lost,
                    **pool_options(P.base)) as pool:
        for i, row in pool.imap(tasks, label=f"learn@{name} samples", unit="sample"):
            got[i] = row
    ok = [got[i] for i in sorted(got) if "lost" not in got[i]]
    text = pixel_task(name).text_keys
    arrays = {k: np.stack([r[k] for r in ok]) for k in ok[0] if k not in text}
    arrays["fingerprint"] = np.array(fp)
    for k in text:
        arrays[k] = np.array([r[k] for r in ok])
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(f, **arrays)
    return arrays


def train_net(name: str, data: dict[str, np.ndarray], cfg: Any, seed: int, threads: int,
              progress_label: str) -> tuple[Any, pd.DataFrame]:
    """Train the network of ``name`` on ``data`` (deterministically for ``seed`` and
    ``threads``); the network and its log (``step, loss, ...``)."""
    import torch

    from robmrag.generate.train import deterministic_training
    from robmrag.methods.learned import build_net, pixel_task

    task = pixel_task(name)
    rows = []
    with deterministic_training(seed, threads):
        net = build_net(name)
        opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
        x_all = torch.from_numpy(data["x"].astype(np.float32))
        n = len(x_all)
        order = np.random.default_rng(seed)
        prog = Progress(cfg.steps, progress_label, interval=15.0, unit="step")
        for step in range(cfg.steps):
            idx = torch.from_numpy(order.integers(0, n, cfg.batch_size))
            x = x_all[idx]
            out = net(x)
            loss, logged = task.loss(out, x, data, idx)
            row = {"step": step, **logged}
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            rows.append(row)
            prog.update(extra=f"loss {row['loss']:.4f}")
    net.eval()
    return net, pd.DataFrame(rows)


def run_learn(P: Any, name: str) -> LearnResult:
    """Collect the samples and train the network of learned baseline ``name`` for every
    training seed; write the models, the metrics and the loss figure."""
    import torch

    from robmrag.methods import get_method
    from robmrag.methods.learned import PIXEL_TASKS, model_dir, pixel_task
    from robmrag.methods.registry import method_config

    entry = get_method(name)
    if not entry.trained or name not in PIXEL_TASKS:
        raise ValueError(f"learn@{name}: expected a learned pixel baseline "
                         f"({', '.join(sorted(PIXEL_TASKS))})")
    cfg = method_config(entry, dict(P.baselines.options.get(name, {})),
                        f"baselines.options.{name}")
    out = Path(P.base.data_dir) / "learned" / name
    t0 = time.perf_counter()
    data = collect(P, name, cfg, out)
    t_data = time.perf_counter() - t0
    logs, per_seed = {}, {}
    for s in P.base.train_seeds:
        t1 = time.perf_counter()
        net, log = train_net(name, data, cfg, int(s), P.base.train_threads,
                             f"learn@{name} steps (seed {s})")
        d = model_dir(P, name, int(s))
        d.mkdir(parents=True, exist_ok=True)
        torch.save(net.state_dict(), d / "model.pt")
        log.to_csv(d / "log.csv", index=False)
        logs[int(s)] = log
        tail = log.loss.iloc[-max(1, len(log) // 10):]
        per_seed[str(s)] = {"loss_first": float(log.loss.iloc[0]),
                            "loss_final_mean_last10pct": float(tail.mean()),
                            "seconds": round(time.perf_counter() - t1, 2)}
    metrics: dict[str, Any] = {
        "method": name, "samples": int(len(data["x"])), "config": asdict(cfg),
        "data_seconds": round(t_data, 2), "seeds": per_seed, "profile": P.base.profile,
        "total_seconds": round(time.perf_counter() - t0, 2),
        "train_instances": "train instances of seen categories (data/assets/index.csv)",
    }
    metrics.update(pixel_task(name).metrics(data))
    mpath = P.base.reports / "metrics" / f"learn_{name}.json"
    mpath.parent.mkdir(parents=True, exist_ok=True)
    mpath.write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    fig = loss_figure(name, logs, P.base.reports / "figures" / f"learn_{name}.png")
    return LearnResult(metrics, logs[int(P.base.train_seeds[0])], fig)


def loss_figure(name: str, logs: dict[int, pd.DataFrame], path: Path) -> Path:
    """The training loss of every seed (rolling mean over a twentieth of the steps)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.4), dpi=110)
    for i, (seed, log) in enumerate(sorted(logs.items())):
        w = max(1, len(log) // 20)
        ax.plot(log.step, log.loss, lw=0.5, alpha=0.25, color=f"C{i}")
        ax.plot(log.step, log.loss.rolling(w, min_periods=1).mean(), color=f"C{i}",
                label=f"seed {seed}")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(f"learn@{name}: training loss", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)
