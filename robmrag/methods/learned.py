"""The learned baselines of Table 1: Where2Act-style and FlowBot3D-style pixel networks.

Both see what a method may see (the depth image with normals estimated from it, the instance
mask; neither reads the instruction, as the originals do not) and are trained only on TRAIN
instances of SEEN categories, in the simulator, by the ``learn@<method>`` stage
(:mod:`robmrag.stages.learn`), once per training seed:

- **Where2Act-style** (Mo et al. 2021): per-pixel actionability and a pull-direction proposal,
  learned from simulated interaction trials (a random object pixel, a pull around minus its
  depth normal or toward the camera, executed with the benchmark's gripper; successes *and*
  failures). Acts at the most actionable pixel along its proposed direction. Differs: a small
  2D network on depth and normals for the PointNet++ backbone, one direction proposal per pixel
  for its action-proposal and scoring networks, pulls only.
- **FlowBot3D-style** (Eisner et al. 2022): per-point articulation flow (the direction and
  relative size of each point's motion when its part opens), learned from the ground-truth flow
  of train instances. Acts at the point of largest predicted flow, along its flow. Differs: a
  small 2D network on the depth image's points for PointNet++, one open-loop pull instead of
  re-predicting the flow every step.

The network (:class:`PixelNet`): a small U-Net over ``(depth - median depth, normal x, y, z,
mask)`` at a quarter of the image side (84 px for 336), predicting per-pixel channels.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robmrag.methods.registry import register_method
from robmrag.sim.types import EpisodeSpec, Observation, PoseAction

#: Input channels of :class:`PixelNet`.
IN_CHANNELS = 5


def pixel_inputs(obs: Observation, side: int) -> np.ndarray:
    """``(5, side, side)`` float32 network inputs of an observation: depth relative to the
    object's median depth, the depth-estimated normals and the instance mask, area-resampled."""
    import torch

    from robmrag.methods.geometry import depth_normals

    mask = obs.object_mask.astype(np.float32)
    d = obs.depth.astype(np.float32)
    med = float(np.median(d[obs.object_mask])) if obs.object_mask.any() else 1.0
    rel = np.where(obs.object_mask, (d - med) / max(med, 1e-3) * 10.0, 0.0)
    n = depth_normals(obs).astype(np.float32).transpose(2, 0, 1)
    x = np.concatenate([rel[None], n, mask[None]], axis=0)
    t = torch.nn.functional.interpolate(torch.from_numpy(x)[None], size=(side, side),
                                        mode="area")[0]
    return t.numpy().astype(np.float32)


def _net(out_channels: int, width: int = 24) -> Any:
    import torch.nn as nn

    def block(i: int, o: int) -> nn.Module:
        return nn.Sequential(nn.Conv2d(i, o, 3, padding=1), nn.GroupNorm(4, o), nn.ReLU(),
                             nn.Conv2d(o, o, 3, padding=1), nn.GroupNorm(4, o), nn.ReLU())

    class PixelNet(nn.Module):
        """A small U-Net: per-pixel ``out_channels`` from :data:`IN_CHANNELS` inputs."""

        def __init__(self) -> None:
            super().__init__()
            w = width
            self.e1, self.e2, self.e3 = block(IN_CHANNELS, w), block(w, 2 * w), block(2 * w, 4 * w)
            self.pool = nn.MaxPool2d(2)
            self.up = nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False)
            self.d2, self.d1 = block(6 * w, 2 * w), block(3 * w, w)
            self.head = nn.Conv2d(w, out_channels, 1)

        def forward(self, x: Any) -> Any:
            a = self.e1(x)
            b = self.e2(self.pool(a))
            c = self.e3(self.pool(b))
            import torch

            b2 = self.d2(torch.cat([self.up(c), b], 1))
            return self.head(self.d1(torch.cat([self.up(b2), a], 1)))

    return PixelNet()


# ------------------------------------------------------------------------ what each one learns
@dataclass(frozen=True)
class PixelTask:
    """What a learned pixel baseline learns and how it acts: the one place that differs
    between them (the ``learn@<method>`` stage and :class:`PixelPolicy` read it from
    :data:`PIXEL_TASKS`; a new learned baseline adds an entry and a :func:`register_method`).

    Attributes:
        out_channels: The network's per-pixel output channels.
        make_sample: ``(world, obs, episode, rng, P, side) -> sample``: the targets of one
            training observation (its inputs are added by the stage), made in the simulator
            from the episode's reset ``obs``; ``rng`` is the sample's generator after the
            episode was drawn.
        loss: ``(out, x, data, idx) -> (loss, log row)``: the training loss of a batch
            (``out`` the network's output for the inputs ``x``, the samples ``idx`` of the
            stacked ``data``) and the values to log beside ``step``.
        act: ``out -> (score, directions)``: per-cell act score (argmax acts) and the
            ``(3, side, side)`` pull directions, from one ``(C, side, side)`` output.
        text_keys: Sample keys that hold strings (stored as a string array, not stacked
            numbers).
        metrics: ``data -> dict``: extra entries for ``reports/metrics/learn_<method>.json``.
    """

    out_channels: int
    make_sample: Callable[..., dict[str, Any]]
    loss: Callable[..., tuple[Any, dict[str, float]]]
    act: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    text_keys: tuple[str, ...] = ()
    metrics: Callable[[dict[str, np.ndarray]], dict[str, Any]] = lambda data: {}


def _where2act_sample(world: Any, obs: Observation, ep: EpisodeSpec, rng: np.random.Generator,
                      P: Any, side: int) -> dict[str, Any]:
    """A Where2Act-style interaction trial: a random object pixel (mostly on movable parts)
    and a pull around its outward normal or toward the camera, executed; its grid cell, pull
    and success (on whatever part it touched)."""
    import dataclasses

    from robmrag.methods.geometry import depth_normals
    from robmrag.sim.oracle import orthogonal_forward
    from robmrag.sim.rollout import execute

    movable = obs.movable_mask & obs.object_mask
    pool = movable if (movable.any() and rng.random() < 0.7) else obs.object_mask
    rows, cols = np.nonzero(pool)
    k = int(rng.integers(len(rows)))
    r, c = int(rows[k]), int(cols[k])
    n = depth_normals(obs)[r, c]
    if np.linalg.norm(n) > 0.5 and rng.random() < 0.5:
        pull = n + rng.normal(0.0, 0.3, 3)  # around the outward normal
    else:
        pull = rng.normal(size=3)
        pull[0] = -abs(pull[0])  # toward the camera's half-space
    pull = pull / np.linalg.norm(pull)
    up = -pull
    act = PoseAction((float(r), float(c)), tuple(map(float, up)),
                     tuple(map(float, orthogonal_forward(up, rng))))
    world.episode = dataclasses.replace(ep, target_link="")  # success: the part it touched
    out = execute(world, obs, act, dataclasses.replace(P.rollout, render_final=False), ep.seed)
    key = f"{min(P.rollout.deltas):g}"
    i, j = grid_cell((r, c), obs.depth.shape, side)
    return {"cell": np.array([i, j], np.int16), "pull": pull.astype(np.float32),
            "label": np.float32(bool(out.success.get(key))), "failure": out.failure or ""}


def _where2act_loss(out: Any, x: Any, data: dict[str, np.ndarray], idx: Any
                    ) -> tuple[Any, dict]:
    """Actionability (binary cross-entropy at the tried cell) + direction (1 - cosine to the
    tried pull, on successful trials only)."""
    import torch

    cell = torch.from_numpy(data["cell"][idx.numpy()].astype(np.int64))
    b = torch.arange(len(idx))
    logit = out[b, 0, cell[:, 0], cell[:, 1]]
    label = torch.from_numpy(data["label"][idx.numpy()])
    l_act = torch.nn.functional.binary_cross_entropy_with_logits(logit, label)
    d = torch.nn.functional.normalize(out[b, 1:4, cell[:, 0], cell[:, 1]], dim=1)
    pull = torch.from_numpy(data["pull"][idx.numpy()])
    pos = label > 0.5
    l_dir = ((1 - (d * pull).sum(1)) * pos).sum() / pos.sum().clamp(min=1)
    loss = l_act + l_dir
    return loss, {"loss": loss.item(), "loss_actionability": l_act.item(),
                  "loss_direction": l_dir.item()}


def _where2act_metrics(data: dict[str, np.ndarray]) -> dict[str, Any]:
    import pandas as pd

    return {"positives": int(data["label"].sum()),
            "failures": {str(k): int(v) for k, v in
                         pd.Series(data["failure"]).value_counts().items()}}


def _flowbot3d_sample(world: Any, obs: Observation, ep: EpisodeSpec, rng: np.random.Generator,
                      P: Any, side: int) -> dict[str, Any]:
    """A rendered view's ground-truth articulation flow (:func:`flow_target`)."""
    parts = [world.part_geometry(li) for li in sorted(world.movable)]
    return {"flow": flow_target(obs, parts, side).astype(np.float16)}


def _flowbot3d_loss(out: Any, x: Any, data: dict[str, np.ndarray], idx: Any
                    ) -> tuple[Any, dict]:
    """Squared flow error, averaged over the instance mask's cells (input channel 4)."""
    import torch

    mask = x[:, 4] >= 0.5
    y = torch.from_numpy(data["flow"][idx.numpy()].astype(np.float32))
    err = ((out - y) ** 2).sum(1)
    loss = (err * mask).sum() / mask.sum().clamp(min=1)
    return loss, {"loss": loss.item()}


#: What each learned pixel baseline learns, by method name (see :class:`PixelTask`).
PIXEL_TASKS: dict[str, PixelTask] = {
    "where2act": PixelTask(4, _where2act_sample, _where2act_loss,
                           act=lambda out: (out[0], out[1:4]), text_keys=("failure",),
                           metrics=_where2act_metrics),
    "flowbot3d": PixelTask(3, _flowbot3d_sample, _flowbot3d_loss,
                           act=lambda out: (np.linalg.norm(out[:3], axis=0), out[:3])),
}


def pixel_task(name: str) -> PixelTask:
    """The :class:`PixelTask` of learned baseline ``name`` (``KeyError`` names the known)."""
    if name not in PIXEL_TASKS:
        raise KeyError(f"{name!r} is not a learned pixel baseline; known: {sorted(PIXEL_TASKS)}")
    return PIXEL_TASKS[name]


def build_net(kind: str) -> Any:
    """The network of learned baseline ``kind`` (``where2act``: 1 actionability + 3 direction
    channels; ``flowbot3d``: 3 flow channels)."""
    return _net(pixel_task(kind).out_channels)


@dataclass(frozen=True)
class LearnedConfig:
    """Options of a learned pixel baseline (data, training and acting).

    Attributes:
        side: Side of the network's grid (a quarter of 336).
        samples: Training observations (FlowBot3D: rendered views; Where2Act: interaction trials)
            drawn from the train instances of seen categories.
        steps: Optimiser steps.
        batch_size: Observations per step.
        lr: Adam learning rate.
        border: Act only where the eroded mask (by this many grid cells) is.
    """

    side: int = 84
    samples: int = 600
    steps: int = 800
    batch_size: int = 8
    lr: float = 2e-3
    border: int = 1


def model_dir(P: Any, name: str, seed: int) -> Path:
    """``<data_dir>/learned/<name>/seed<s>``: the trained network of a training seed."""
    from robmrag.report.rows import seed_dir

    return seed_dir(Path(P.base.data_dir) / "learned" / name, seed)


def load_net(P: Any, name: str, seed: int) -> Any:
    """The trained network of ``name`` and ``seed`` (``FileNotFoundError`` names the stage)."""
    import torch

    f = model_dir(P, name, seed) / "model.pt"
    if not f.is_file():
        raise FileNotFoundError(f"{name}: no trained network of training seed {seed} at {f}: "
                                f"run its learn stage (dvc repro learn@{name})")
    net = build_net(name)
    net.load_state_dict(torch.load(f, map_location="cpu", weights_only=True))
    net.eval()
    return net


def _eroded(mask: np.ndarray, k: int) -> np.ndarray:
    from robmrag.sim.oracle import _eroded as erode

    return erode(mask, k)


class PixelPolicy:
    """Acting with a trained pixel network (see the module docstring)."""

    def __init__(self, P: Any, spec: Any, cfg: LearnedConfig, name: str) -> None:
        from robmrag.methods.registry import get_method

        self.P, self.spec, self.cfg, self.name = P, spec, cfg, name
        self.entry = get_method(name)
        seed = spec.seed if spec.seed is not None else int(P.base.train_seeds[0])
        self.seed = seed
        self.net = load_net(P, name, seed)

    def backends(self) -> dict[str, str]:
        return {"generator": f"{self.entry.summary} (seed {self.seed}, "
                             f"{model_dir(self.P, self.name, self.seed)})"}

    def describe(self) -> dict[str, str]:
        return {"method": self.spec.name, "stands_in_for": self.entry.stands_in_for,
                "differs": self.entry.differs, **self.backends()}

    def predict(self, obs: Observation, episode: EpisodeSpec) -> tuple[PoseAction | None, dict]:
        import torch

        info: dict[str, Any] = {"method": self.spec.name, "backends": self.backends()}
        if not obs.object_mask.any():
            return None, {**info, "error": "empty instance mask"}
        s = self.cfg.side
        x = torch.from_numpy(pixel_inputs(obs, s))[None]
        with torch.inference_mode():
            out = self.net(x)[0].numpy()
        grid = x[0, 4].numpy() >= 0.5
        ok = _eroded(grid, self.cfg.border)
        ok = ok if ok.any() else grid
        score, dirs = pixel_task(self.name).act(out)
        score = np.where(ok, score, -np.inf)
        i, j = np.unravel_index(int(np.argmax(score)), score.shape)
        d = dirs[:, i, j].astype(np.float64)
        if not np.isfinite(d).all() or np.linalg.norm(d) < 1e-6:
            return None, {**info, "error": "no direction predicted"}
        pull = d / np.linalg.norm(d)
        h, w = obs.object_mask.shape
        # the grid cell's centre in image pixels, snapped onto the instance mask
        r, c = (i + 0.5) * h / s - 0.5, (j + 0.5) * w / s - 0.5
        rr, cc = np.nonzero(obs.object_mask)
        k = int(np.argmin((rr - r) ** 2 + (cc - c) ** 2))
        up = -pull
        from robmrag.sim.oracle import orthogonal_forward

        fwd = orthogonal_forward(up, np.random.default_rng([int(episode.seed), 17]))
        return (PoseAction((float(rr[k]), float(cc[k])), tuple(map(float, up)),
                           tuple(map(float, fwd))), {**info, "score": float(score[i, j])})


def _weights(name: str):  # type: ignore[no-untyped-def]
    def f(P: Any, seed: int) -> list[Path]:
        d = model_dir(P, name, seed)
        return [d] if d.is_dir() else []

    return f


@register_method("where2act", config=LearnedConfig,
                 summary="per-pixel actionability and a pull-direction proposal learned from "
                         "simulated interaction trials",
                 stands_in_for="Where2Act (Mo et al. 2021)",
                 differs="a small U-Net on depth and depth normals for PointNet++; one direction "
                         "proposal per pixel for its proposal and scoring networks; does not "
                         "read the instruction",
                 trained=True, weights=_weights("where2act"))
def _where2act(P: Any, spec: Any, cfg: LearnedConfig) -> PixelPolicy:
    return PixelPolicy(P, spec, cfg, "where2act")


@register_method("flowbot3d", config=LearnedConfig,
                 summary="per-point articulation flow learned from ground-truth flow; the "
                         "largest-flow point pulled along its flow",
                 stands_in_for="FlowBot3D (Eisner et al. 2022)",
                 differs="a small U-Net on the depth image's points for PointNet++; one open-loop "
                         "pull instead of re-predicting the flow every step; does not read the "
                         "instruction",
                 trained=True, weights=_weights("flowbot3d"))
def _flowbot3d(P: Any, spec: Any, cfg: LearnedConfig) -> PixelPolicy:
    return PixelPolicy(P, spec, cfg, "flowbot3d")


# ------------------------------------------------------------------------------ targets
def flow_target(obs: Observation, parts: list[Any], side: int) -> np.ndarray:
    """``(3, side, side)`` ground-truth articulation flow in the camera frame: on each movable
    part's pixels the unit direction its point moves in when the part opens, scaled by the
    point's distance from a hinge's axis over the part's largest (1 on a slider); 0 elsewhere."""
    import torch

    from robmrag.sim.oracle import opening_motion

    h, w = obs.link_seg.shape
    flow = np.zeros((3, h, w), np.float32)
    Rt = obs.cam2world[:3, :3].T
    for part in parts:
        m = obs.link_seg == part.link_index
        if not m.any():
            continue
        pts = obs.points_world[m].astype(np.float64)
        if part.joint_type == "prismatic":
            v = np.repeat(np.asarray(part.axis_dir, np.float64)[None], len(pts), 0)
        else:
            v = np.cross(np.asarray(part.axis_dir, np.float64)[None], pts - part.axis_origin)
            v = v / max(float(np.linalg.norm(v, axis=1).max()), 1e-9)
        flow[:, m] = (v @ Rt.T).T.astype(np.float32)
    _ = opening_motion
    t = torch.nn.functional.interpolate(torch.from_numpy(flow)[None], size=(side, side),
                                        mode="area")[0]
    return t.numpy()


def grid_cell(px: tuple[int, int], hw: tuple[int, int], side: int) -> tuple[int, int]:
    """The grid cell of image pixel ``px``."""
    return (min(side - 1, int(math.floor((px[0] + 0.5) * side / hw[0]))),
            min(side - 1, int(math.floor((px[1] + 0.5) * side / hw[1]))))
