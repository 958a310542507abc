"""The learned pixel baselines' per-method table (robmrag/methods/learned.py PIXEL_TASKS)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from robmrag.methods import get_method
from robmrag.methods.learned import PIXEL_TASKS, build_net, pixel_task

SIDE = 16


def _data(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(n, 5, SIDE, SIDE)).astype(np.float16)
    x[:, 4] = (rng.random((n, SIDE, SIDE)) < 0.5).astype(np.float16)
    pull = rng.normal(size=(n, 3))
    return {"x": x, "flow": rng.normal(size=(n, 3, SIDE, SIDE)).astype(np.float16),
            "cell": rng.integers(0, SIDE, (n, 2)).astype(np.int16),
            "pull": (pull / np.linalg.norm(pull, axis=1, keepdims=True)).astype(np.float32),
            "label": np.array([1, 0, 1, 1, 0, 0][:n], np.float32),
            "failure": np.array(["", "no_motion", "", "", "wrong_part", "no_motion"][:n])}


@pytest.mark.parametrize("name", sorted(PIXEL_TASKS))
def test_each_pixel_task_trains_and_acts(name: str) -> None:
    task = pixel_task(name)
    assert get_method(name).trained
    net = build_net(name)
    data = _data(6)
    idx = torch.tensor([0, 2, 5, 1])
    x = torch.from_numpy(data["x"].astype(np.float32))[idx]
    out = net(x)
    assert out.shape == (4, task.out_channels, SIDE, SIDE)
    loss, logged = task.loss(out, x, data, idx)
    assert loss.ndim == 0 and torch.isfinite(loss) and logged["loss"] == pytest.approx(loss.item())
    loss.backward()
    assert all(p.grad is not None for p in net.parameters())
    score, dirs = task.act(out[0].detach().numpy())
    assert score.shape == (SIDE, SIDE) and dirs.shape == (3, SIDE, SIDE)
    extra = task.metrics(data)
    assert set(extra).isdisjoint({"method", "samples", "config", "seeds"})


def test_where2act_loss_uses_the_tried_cell_and_only_successful_pulls() -> None:
    data = _data(6)
    idx = torch.tensor([1, 4])  # both failed trials: no direction term
    out = torch.zeros(2, 4, SIDE, SIDE)
    loss, logged = pixel_task("where2act").loss(out, torch.zeros(2, 5, SIDE, SIDE), data, idx)
    assert logged["loss_direction"] == 0.0
    assert logged["loss_actionability"] == pytest.approx(np.log(2.0))  # logit 0, label 0
    m = pixel_task("where2act").metrics(data)
    assert m == {"positives": 3, "failures": {"": 3, "no_motion": 2, "wrong_part": 1}}


def test_flowbot3d_loss_counts_only_masked_cells() -> None:
    data = _data(2)
    idx = torch.tensor([0, 1])
    x = torch.from_numpy(data["x"].astype(np.float32))
    y = torch.from_numpy(data["flow"].astype(np.float32))
    off = y + (x[:, 4:5] < 0.5) * 100.0  # wrong only where the mask is off
    loss, _ = pixel_task("flowbot3d").loss(off, x, data, idx)
    assert loss.item() == pytest.approx(0.0, abs=1e-6)


def test_an_unknown_pixel_baseline_is_named() -> None:
    with pytest.raises(KeyError, match="not a learned pixel baseline.*flowbot3d"):
        pixel_task("robmrag")
