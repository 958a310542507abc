"""The embedded MLLM's pretrained vision tower (robmrag.generate.vision): frozen EfficientNet-Lite0
behind a trained projector, as a drop-in for Qwen2-VL's ViT; its save / load and its training.

xs models, 56 x 56 images (2 x 2 visual tokens per image), one CPU thread.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from robmrag.errors import ConfigError
from robmrag.generate.config import VISION_TOWER_NAMES, GeneratorConfig, PretrainConfig
from robmrag.generate.embedded import build_embedded, make_image_processor
from robmrag.generate.mllm import MLLMGenerator, load_mllm
from robmrag.generate.train import pretrain, synthetic_pose_examples, synthetic_pretrain_examples
from robmrag.generate.vision import (
    PROJECTOR_FILE,
    VISION_TOWERS,
    EffNetVisionTower,
    patches_to_images,
    tower_name,
    vision_tower,
)

SIDE = 56


#: one torch thread in every test (tests/unit/conftest.py, as the corpus fixture)
pytestmark = pytest.mark.usefixtures("one_thread")


def _bundle(corpus: list[str], seed: int = 0):  # type: ignore[no-untyped-def]
    return build_embedded(None, size="xs", image_side=SIDE, corpus_texts=corpus, seed=seed,
                          pose_head_hidden=16, vision="effnet-lite0")


def test_registry_names_match_the_config_list() -> None:
    assert sorted(VISION_TOWERS) == sorted(VISION_TOWER_NAMES)
    assert PretrainConfig().vision == "effnet-lite0"
    with pytest.raises(ConfigError, match="pretrain.vision"):
        PretrainConfig(vision="clip")


def test_patches_are_put_back_into_the_processed_image() -> None:
    rng = np.random.default_rng(0)
    ip = make_image_processor(SIDE)
    imgs = [rng.integers(0, 256, (SIDE, SIDE, 3), dtype=np.uint8) for _ in range(2)]
    out = ip(images=[Image.fromarray(x) for x in imgs], return_tensors="pt")
    back = patches_to_images(out["pixel_values"], out["image_grid_thw"], ip.patch_size,
                             ip.temporal_patch_size, ip.merge_size,
                             torch.tensor(ip.image_mean), torch.tensor(ip.image_std))
    assert len(back) == 2
    for x, b in zip(imgs, back, strict=True):
        np.testing.assert_allclose(b.permute(1, 2, 0).numpy() * 255.0, x, atol=1e-3)
    with pytest.raises(ValueError, match="patches"):
        patches_to_images(out["pixel_values"][:-1], out["image_grid_thw"], ip.patch_size,
                          ip.temporal_patch_size, ip.merge_size, torch.tensor(ip.image_mean),
                          torch.tensor(ip.image_std))


def test_tower_replaces_the_vit_and_only_its_projector_trains(corpus: list[str]) -> None:
    b = _bundle(corpus)
    tower = vision_tower(b.model)
    assert isinstance(tower, EffNetVisionTower) and tower_name(b.model) == "effnet-lite0"
    assert b.meta["vision"] == "effnet-lite0"
    assert not any(p.requires_grad for p in tower.backbone.parameters())
    assert all(p.requires_grad for p in tower.projector.parameters())
    # 2 x 2 merged tokens per image, in the text hidden size
    pv = torch.zeros(2 * 16, 3 * 2 * 14 * 14)
    out = tower(pv, torch.tensor([[1, 4, 4], [1, 4, 4]]))
    assert out.pooler_output.shape == (8, b.model.config.text_config.hidden_size)
    b.model.train()
    assert tower.training and not tower.backbone.training  # batch norm keeps ImageNet stats
    b.model.eval()


def test_pretraining_moves_the_projector_not_the_backbone(corpus: list[str]) -> None:
    b = _bundle(corpus)
    tower = vision_tower(b.model)
    before = {k: v.clone() for k, v in tower.state_dict().items()}
    data = synthetic_pretrain_examples(4, SIDE, seed=0)
    pretrain(b, data, PretrainConfig(steps=3, batch_size=2, warmup_steps=0, image_side=SIDE))
    after = tower.state_dict()
    bb = [k for k in before if k.startswith("backbone.")]
    pj = [k for k in before if k.startswith("projector.")]
    assert bb and pj
    assert all(torch.equal(before[k], after[k]) for k in bb)  # weights and BN statistics
    assert any(not torch.equal(before[k], after[k]) for k in pj)
    assert not any(p.requires_grad for p in tower.backbone.parameters())


def test_backbone_features_are_cached_and_equal_to_a_fresh_pass(corpus: list[str]) -> None:
    tower = vision_tower(_bundle(corpus).model)
    img = torch.rand(3, SIDE, SIDE)
    first = tower._backbone_tokens(img, (2, 2))
    assert len(tower._cache) == 1
    assert torch.equal(tower._backbone_tokens(img, (2, 2)), first)
    assert torch.equal(tower._compute_tokens(img, (2, 2)), first)
    tower.cache_size = 1
    tower._backbone_tokens(torch.rand(3, SIDE, SIDE), (2, 2))
    assert len(tower._cache) == 1  # bounded


def test_checkpoint_saves_the_projector_and_loads_to_the_same_answers(
        corpus: list[str], tmp_path: Path) -> None:
    from safetensors import safe_open

    b = _bundle(corpus, seed=3)
    inputs = [ex.input for ex in synthetic_pose_examples(2, SIDE, seed=1)]
    cfg = GeneratorConfig(device="cpu", dtype="float32", max_new_tokens=6)
    want = MLLMGenerator(cfg, bundle=b).generate_batch(inputs)
    b.save(tmp_path)
    assert (tmp_path / PROJECTOR_FILE).is_file()
    with safe_open(str(tmp_path / "model.safetensors"), "pt") as f:
        assert not [k for k in f.keys() if ".visual." in k]  # the backbone ships in its package
    assert json.loads((tmp_path / "robmrag_mllm.json").read_text())["vision"] == "effnet-lite0"
    loaded = load_mllm(tmp_path, device="cpu", dtype="float32")
    assert tower_name(loaded.model) == "effnet-lite0"
    got = MLLMGenerator(cfg, bundle=loaded).generate_batch(inputs)
    assert [r.text for r in got] == [r.text for r in want]
    (tmp_path / PROJECTOR_FILE).unlink()
    with pytest.raises(FileNotFoundError, match=PROJECTOR_FILE):
        load_mllm(tmp_path, device="cpu", dtype="float32")


def test_stock_tower_is_left_as_it_is(corpus: list[str], tmp_path: Path) -> None:
    b = build_embedded(tmp_path, size="xs", image_side=SIDE, corpus_texts=corpus,
                       pose_head_hidden=16, vision="qwen2vl")
    assert tower_name(b.model) == "qwen2vl" and not (tmp_path / PROJECTOR_FILE).exists()
    assert tower_name(load_mllm(tmp_path, device="cpu", dtype="float32").model) == "qwen2vl"
