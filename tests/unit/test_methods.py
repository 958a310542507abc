"""The method layer: the registry, typed options, fingerprints, and the geometry baselines use."""

from __future__ import annotations

import numpy as np
import pytest

from robmrag.errors import ConfigError
from robmrag.evaluate.method import MethodSpec
from robmrag.methods import get_method, list_methods, method_fingerprint
from robmrag.methods.registry import method_config
from robmrag.sim.camera import intrinsics
from robmrag.sim.types import CameraSpec, Observation


def test_the_registry_lists_robmrag_and_the_baselines() -> None:
    names = [e.name for e in list_methods()]
    assert {"robmrag", "random_pixel", "depth_heuristic", "random_reference", "ram"} <= set(names)
    for e in list_methods():
        assert e.summary and e.stands_in_for and e.differs, e.name
    with pytest.raises(ConfigError, match="'method': expected one of"):
        get_method("where3act")


def test_robmrag_methods_lists_every_entry(capsys: pytest.CaptureFixture[str]) -> None:
    import sys

    from robmrag.cli import main

    argv = sys.argv
    sys.argv = ["robmrag", "methods"]
    try:
        main()
    finally:
        sys.argv = argv
    out = capsys.readouterr().out
    for e in list_methods():
        assert f"\n{e.name} " in f"\n{out}" and e.stands_in_for in out, e.name
    assert "mllm_lora" in out and "imd (use_imd)" in out


def test_options_are_typed_and_unknown_ones_name_the_key() -> None:
    e = get_method("depth_heuristic")
    assert method_config(e, {"window": 9}, "baselines.options.depth_heuristic").window == 9
    with pytest.raises(ConfigError, match=r"'baselines.options.depth_heuristic.windw'"):
        method_config(e, {"windw": 9}, "baselines.options.depth_heuristic")


def test_the_fingerprint_follows_the_config(tmp_path) -> None:
    a = MethodSpec("x", method="depth_heuristic")
    b = MethodSpec("x", method="depth_heuristic", options={"window": 9})
    assert method_fingerprint(None, a) == method_fingerprint(None, a)
    assert method_fingerprint(None, a) != method_fingerprint(None, b)


def _plane_obs(tilt: float = 0.3, bump: bool = False) -> Observation:
    """A plane facing the camera (x forward), tilted about z, optionally with a bump."""
    h = w = 64
    K = intrinsics(CameraSpec(theta=0.0, phi=0.0, dist=1.0, width=w, height=h))
    rows, cols = np.mgrid[0:h, 0:w].astype(float)
    # y / x of each pixel's ray (camera frame: x forward, y left, z up; robmrag.sim.camera)
    y = (K[0, 2] - 0.5 - cols) / K[0, 0]
    # the plane x = 2 + tan(tilt) * y: depth (along x) of each ray
    depth = 2.0 / (1.0 - np.tan(tilt) * y)
    if bump:
        depth[30:34, 30:34] -= 0.05
    mask = np.ones((h, w), bool)
    z3 = np.zeros((h, w, 3), np.float32)
    return Observation(rgb=np.zeros((h, w, 3), np.uint8), depth=depth.astype(np.float32),
                       points_cam=z3, points_world=z3, normals_cam=z3,
                       link_seg=np.zeros((h, w), np.int32), link_names=["base"],
                       movable_mask=mask, object_mask=mask, intrinsics=K, cam2world=np.eye(4))


def test_depth_normals_and_protrusion() -> None:
    from robmrag.methods.geometry import depth_normals, protrusion

    obs = _plane_obs(0.3)
    n = depth_normals(obs)[32, 32]
    want = np.array([-np.cos(0.3), np.sin(0.3), 0.0])
    assert n @ want == pytest.approx(1.0, abs=1e-3)
    assert np.abs(protrusion(obs)).max() < 1e-3
    bumped = protrusion(_plane_obs(0.3, bump=True))
    assert np.unravel_index(np.argmax(bumped), bumped.shape) in {(r, c) for r in range(30, 34)
                                                                  for c in range(30, 34)}
    assert bumped.max() == pytest.approx(0.05, abs=5e-3)


def test_pose_generators_are_registered_once_and_resolve_or_say_why(tmp_path) -> None:
    from robmrag.config import params_from_dict
    from robmrag.evaluate.ablate_config import BACKBONES
    from robmrag.generate.registry import (
        GeneratorUnavailable,
        pose_generator,
        pose_generator_names,
        register_pose_generator,
    )
    from robmrag.stages.evaluate import method_for, trained

    assert BACKBONES == pose_generator_names() == ("transfer", "mllm", "mllm_lora", "qwen2vl")
    assert pose_generator_names(zero_shot_only=True) == ("transfer", "mllm", "qwen2vl")
    assert "stand-in" in pose_generator("mllm_lora").label
    with pytest.raises(KeyError, match="registered"):
        pose_generator("gpt")
    with pytest.raises(ValueError, match="twice"):
        register_pose_generator("transfer", kind="transfer", label="x", fine_tuned=False,
                                per_seed=lambda P: False)(lambda P, s, w: None)
    with pytest.raises(ConfigError, match="evaluate.zero_shot_generator"):
        params_from_dict({"evaluate": {"zero_shot_generator": "mllm_lora"}})
    P = params_from_dict({"base": {"data_dir": str(tmp_path)}, "generator": {"checkpoint": None}})
    assert method_for(P, "zero_shot").generator == "transfer" and not trained(P, "zero_shot")
    assert trained(P, "all") and trained(P, "zero_shot_mllm")
    with pytest.raises(FileNotFoundError, match="pretrain stage"):
        method_for(P, "zero_shot_mllm", 0)  # the paper's zero-shot row: the pretrained MLLM
    with pytest.raises(ValueError, match="unknown setting"):
        method_for(P, "few_shot")
    with pytest.raises(FileNotFoundError, match="pretrain stage"):
        method_for(P, "all", 0)
    with pytest.raises(GeneratorUnavailable, match="qwen2vl_checkpoint"):
        pose_generator("qwen2vl").resolve(P, 0, "test")
    (tmp_path / "pretrain" / "seed1" / "model").mkdir(parents=True)
    (tmp_path / "pretrain" / "seed1" / "model" / "config.json").write_text("{}")
    (tmp_path / "finetune" / "seed1" / "adapter").mkdir(parents=True)
    (tmp_path / "finetune" / "seed1" / "adapter" / "adapter_config.json").write_text("{}")
    spec = method_for(P, "all", 1)
    assert (spec.generator, spec.checkpoint, spec.adapter) == (
        "mllm_lora", str(tmp_path / "pretrain" / "seed1" / "model"),
        str(tmp_path / "finetune" / "seed1" / "adapter"))
    spec = method_for(P, "zero_shot_mllm", 1)
    assert (spec.name, spec.generator, spec.checkpoint, spec.adapter) == (
        "robmrag-mllm", "mllm", str(tmp_path / "pretrain" / "seed1" / "model"), None)
