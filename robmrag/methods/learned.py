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


def build_net(kind: str) -> Any:
    """The network of ``where2act`` (1 actionability + 3 direction channels) or ``flowbot3d``
    (3 flow channels)."""
    return _net(4 if kind == "where2act" else 3)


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
        if self.name == "where2act":
            score, dirs = out[0], out[1:4]
        else:
            dirs = out[:3]
            score = np.linalg.norm(dirs, axis=0)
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
