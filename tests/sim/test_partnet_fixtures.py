"""The assets stage and one episode on folders laid out as the real PartNet-Mobility dataset."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from robmrag.config import params_from_dict
from tests.partnet_fixtures import write_partnet_model

pytest.importorskip("sapien")
pytestmark = pytest.mark.sim


def test_assets_stage_report_and_one_episode_on_a_real_layout_library(tmp_path: Path,
                                                                        monkeypatch) -> None:
    from robmrag.assets import load_asset
    from robmrag.sim.episodes import accept_episode, sample_episode
    from robmrag.sim.world import SimWorld, dof_joint_names
    from robmrag.stages import run_assets

    root = tmp_path / "pm"
    for pid in ("101584", "101612", "101611"):
        write_partnet_model(root, pid, "Safe")
    write_partnet_model(root, "7128", "Microwave", label="door")
    write_partnet_model(root, "7366", "Microwave", kind="slider", label="slider_drawer")
    write_partnet_model(root, "20001", "Globe", model_cat="Globe")
    write_partnet_model(root, "20002", "Safe", meshes=False)
    (root / "20004").mkdir()
    monkeypatch.chdir(tmp_path)
    raw = {"base": {"data_dir": "data", "workers": 1, "reports_dir": "out"},
           "assets": {"source": "partnet-mobility", "partnet_root": str(root),
                      "categories": ["Safe", "Microwave"], "split": "fraction",
                      "instances_per_category": 8}}
    P = params_from_dict(raw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_assets(P)
    report = json.loads((tmp_path / "out/metrics/assets.json").read_text())
    assert sorted(r["folder"] for r in report["folders"]) == sorted(p.name for p in root.iterdir())
    counts = report["folder_counts"]
    assert counts["loaded"] == 5 and counts["skipped"] == 3, counts
    assert counts["indexed_per_category"]["Safe"]["test"] >= 1
    assert res.gallery_path.stat().st_size > 10_000
    # a partial library named as such: the 30 categories wanted, two there
    P_all = params_from_dict({**raw, "assets": {**raw["assets"], "categories": []}})
    with pytest.raises(Exception, match="lacking"):
        run_assets(P_all)
    # one episode of a fixture folder, accepted or not, with its outcome measured
    asset = load_asset(root / "101611")
    world = SimWorld(P.scene, gripper_scale=P.rollout.gripper_scale)
    rng = np.random.default_rng(0)
    ep = sample_episode(asset, rng, P.episodes, "Safe/101611/t0000", camera=P.camera,
                        dof_names=dof_joint_names(asset))
    acc = accept_episode(world, asset, ep, P.episodes, P.rollout, rng=np.random.default_rng(1))
    assert acc.outcome is not None and acc.observation is not None
    assert acc.observation.object_mask.any()
    assert acc.accepted or acc.reason
