"""Tests of the MLLM side of robmrag.generate: prompt, embedded model, generator, training.

Everything runs on tiny random models (xs size, 56 x 56 images) on one CPU thread.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from robmrag.errors import ConfigError
from robmrag.generate.answer import format_answer, format_answer_binned, parse_answer
from robmrag.generate.config import FinetuneConfig, GeneratorConfig, PretrainConfig
from robmrag.generate.embedded import (
    SPECIAL_TOKENS,
    ImageOnlyQwen2VLProcessor,
    PoseHead,
    build_embedded,
    build_small_qwen2vl,
    build_tokenizer,
    make_image_processor,
)
from robmrag.generate.mllm import (
    CheckpointError,
    MLLMGenerator,
    collate,
    load_processor,
    model_inputs,
)
from robmrag.generate.prompt import OUTPUT_TEMPLATE, GenerationInput, build_prompt
from robmrag.generate.train import (
    PoseExample,
    QAExample,
    assert_no_pose_targets,
    encode_with_answer,
    finetune_lora,
    make_affordance_examples,
    pretrain,
    save_finetuned,
    synthetic_pose_examples,
    synthetic_pretrain_examples,
    synthetic_scene,
    trainable_parameter_names,
)
from robmrag.sim.types import PoseAction

SIDE = 56


#: one torch thread in every test (tests/unit/conftest.py, as the corpus fixture)
pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def base_dir(tmp_path_factory: pytest.TempPathFactory, corpus: list[str]) -> Path:
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("embedded")
    build_embedded(out, size="xs", image_side=SIDE, corpus_texts=corpus, seed=0,
                   pose_head_hidden=32)
    return out


def _cpu_cfg(checkpoint: Path, **kw: object) -> GeneratorConfig:
    return GeneratorConfig(checkpoint=str(checkpoint), device="cpu", dtype="float32",
                           max_new_tokens=kw.pop("max_new_tokens", 8), **kw)  # type: ignore[arg-type]


def _inputs(n: int = 2) -> list[GenerationInput]:
    return [ex.input for ex in synthetic_pose_examples(n, SIDE, seed=3)]


# ---------------------------------------------------------------------------------------------
# Prompt
# ---------------------------------------------------------------------------------------------


def test_prompt_with_and_without_reference() -> None:
    img = np.zeros((SIDE, SIDE, 3), np.uint8)
    full = GenerationInput(img, "pull the drawer", reference_image=img, completion_image=img,
                           reference_contact=(0.25, 0.5), reference_up=(2, 0, 0),
                           reference_forward=(0, 0, 1), object_name="cabinet")
    text, images = build_prompt(full)
    assert len(images) == 3 and OUTPUT_TEMPLATE in text
    assert "(0.25, 0.50)" in text and "[1.00, 0.00, 0.00]" in text and "third image" in text
    assert "suction" in text and "x points forward" in text and "cabinet" in text
    text0, images0 = build_prompt(GenerationInput(img, "pull the drawer"))
    assert len(images0) == 1 and "No reference example" in text0 and OUTPUT_TEMPLATE in text0
    text2, _ = build_prompt(GenerationInput(img, "pull", reference_image=img,
                                            reference_contact=(0.1, 0.2)))
    assert "directions are not known" in text2
    # the example output line in the prompt must not parse as an answer by itself
    assert not parse_answer(OUTPUT_TEMPLATE, SIDE, SIDE).ok
    with pytest.raises(ValueError, match="need a reference_image"):
        GenerationInput(img, "pull", reference_contact=(0.1, 0.2))
    with pytest.raises(ValueError, match="uint8"):
        GenerationInput(img.astype(np.float32), "pull")


# ---------------------------------------------------------------------------------------------
# Tokenizer, configs
# ---------------------------------------------------------------------------------------------


def test_tokenizer_roundtrips_answers(tmp_path: Path, corpus: list[str]) -> None:
    from transformers import AutoTokenizer

    build_tokenizer(corpus, tmp_path)
    tok = AutoTokenizer.from_pretrained(str(tmp_path), local_files_only=True)
    for i, t in enumerate(SPECIAL_TOKENS):
        assert tok.convert_tokens_to_ids(t) == i
    act = PoseAction((123.4, 45.6), (0.75, -0.43, 0.68), (-0.27, 0.71, 0.60))
    for ans in (format_answer(act, 336, 336), format_answer_binned(act, 336, 336),
                "Contact point is (<mask>, 0.52), unseen wörds ✓"):
        ids = tok(ans, add_special_tokens=False)["input_ids"]
        assert tok.decode(ids) == ans
    pieces = tok.convert_ids_to_tokens(tok("0.65 1234", add_special_tokens=False)["input_ids"])
    digits = [p.lstrip("Ġ") for p in pieces if any(c.isdigit() for c in p)]
    assert all(len(d) == 1 for d in digits) and len(digits) == 7


def test_configs_validate() -> None:
    with pytest.raises(ConfigError, match="generator.image_side"):
        GeneratorConfig(image_side=100)
    with pytest.raises(ConfigError, match="generator.device"):
        GeneratorConfig(device="tpu")
    with pytest.raises(ConfigError, match="finetune.lora_rank"):
        FinetuneConfig(lora_rank=0)
    with pytest.raises(ConfigError, match="finetune.target_modules"):
        FinetuneConfig(target_modules=())
    with pytest.raises(ConfigError, match="pretrain.lr"):
        PretrainConfig(lr=0.0)


# ---------------------------------------------------------------------------------------------
# Model
# ---------------------------------------------------------------------------------------------


def test_forward_backward_two_images(base_dir: Path) -> None:
    from robmrag.generate.mllm import load_mllm

    b = load_mllm(base_dir, device="cpu", dtype="float32")
    exs = synthetic_pose_examples(2, SIDE, seed=1)
    encs = [encode_with_answer(b, *build_prompt(e.input), format_answer(e.target, SIDE, SIDE))
            for e in exs]
    batch = collate(encs, int(b.tokenizer.pad_token_id), "right")
    assert batch["image_grid_thw"].shape == (4, 3)  # 2 samples x 2 images
    b.model.train()
    out = b.model(**model_inputs(batch, torch.device("cpu"), torch.float32),
                  labels=batch["labels"], output_hidden_states=True)
    assert torch.isfinite(out.loss)
    h = out.hidden_states[-1][torch.arange(2), batch["last_prompt_index"]]
    assert b.pose_head is not None
    pred = b.pose_head(h)
    (out.loss + pred.point.sum()).backward()
    vis = [p.grad for n, p in b.model.named_parameters() if "visual" in n]
    lm = [p.grad for n, p in b.model.named_parameters() if "language_model" in n]
    assert vis and lm and all(g is not None and torch.isfinite(g).all() for g in vis + lm)
    assert any(float(g.abs().sum()) > 0 for g in vis)  # the images reach the loss


def test_mlm_weights_mark_number_characters(base_dir: Path) -> None:
    from robmrag.generate.mllm import load_mllm

    b = load_mllm(base_dir, device="cpu", dtype="float32")
    ex = synthetic_pose_examples(1, SIDE, seed=2)[0]
    ans = format_answer(ex.target, SIDE, SIDE)
    enc = encode_with_answer(b, *build_prompt(ex.input), ans, number_weight=1.0,
                             other_weight=0.0)
    pl = int(enc["prompt_len"])
    assert (enc["labels"][:pl] == -100).all() and (enc["weights"][:pl] == 0).all()
    marked = enc["input_ids"][enc["weights"] > 0].tolist()
    text = b.tokenizer.decode(marked).replace(" ", "")
    assert set(text) <= set("0123456789.-,([") and sum(c.isdigit() for c in text) == 24


def test_sizes_and_pose_head_roundtrip(tmp_path: Path) -> None:
    m = build_small_qwen2vl("xs", vocab_size=64, layers=1, vision_depth=1)
    assert sum(p.numel() for p in m.parameters()) < 1_000_000
    head = PoseHead(128, 16)
    head.save(tmp_path)
    h2 = PoseHead.load(tmp_path)
    x = torch.randn(3, 128)
    a, b = head(x), h2(x)
    assert torch.equal(a.point, b.point) and torch.equal(a.up, b.up)
    assert torch.allclose(a.up.norm(dim=-1), torch.ones(3))
    acts = a.actions(SIDE, SIDE)
    assert len(acts) == 3 and all(0 <= p.contact_px[0] < SIDE for p in acts)


# ---------------------------------------------------------------------------------------------
# Generator
# ---------------------------------------------------------------------------------------------


def test_missing_checkpoint_gives_clear_error(tmp_path: Path) -> None:
    missing = tmp_path / "Qwen2-VL-7B-Instruct"
    with pytest.raises(CheckpointError) as e:
        MLLMGenerator(_cpu_cfg(missing))
    msg = str(e.value)
    assert "Qwen/Qwen2-VL-7B-Instruct" in msg and str(missing) in msg and "download" in msg
    (missing).mkdir()
    (missing / "config.json").write_text(json.dumps({"model_type": "qwen2_vl"}))
    with pytest.raises(CheckpointError, match="no weights"):
        MLLMGenerator(_cpu_cfg(missing))


def test_generator_on_stock_layout_checkpoint(tmp_path: Path, corpus: list[str]) -> None:
    """A folder laid out like the released Qwen2-VL checkpoint (no project files in it)."""
    tok = build_tokenizer(corpus)
    model = build_small_qwen2vl("xs", tok, layers=1, vision_depth=1)
    model.save_pretrained(str(tmp_path))
    tok.save_pretrained(str(tmp_path))  # tokenizer.json + chat template
    make_image_processor(SIDE).save_pretrained(str(tmp_path))  # preprocessor_config.json
    assert not (tmp_path / "processor_config.json").exists()
    proc = load_processor(tmp_path)
    assert type(proc.image_processor).__name__ == "Qwen2VLImageProcessorPil"
    gen = MLLMGenerator(_cpu_cfg(tmp_path, image_side=SIDE, batch_size=2))
    assert gen.bundle.pose_head is None
    res = gen.generate_batch(_inputs(2))
    assert len(res) == 2
    for r in res:
        assert isinstance(r.text, str) and r.parse.ok in (True, False)
        assert 1 <= r.n_new_tokens <= 8 and r.head_action is None


def test_a_left_padded_batch_answers_as_each_input_alone(base_dir: Path) -> None:
    # what a served batch of answers relies on (generator.batch_size > 1): prompts of different
    # lengths share one left-padded generation, and each row keeps its own answer and pose head
    inputs = _inputs(3)
    inputs[1] = dataclasses.replace(inputs[1], instruction=inputs[1].instruction
                                    + " slowly and all the way, holding the handle firmly")
    alone = MLLMGenerator(_cpu_cfg(base_dir, max_new_tokens=12))
    together = MLLMGenerator(_cpu_cfg(base_dir, max_new_tokens=12, batch_size=3),
                             bundle=alone.bundle)
    one = [alone.generate(inp) for inp in inputs]
    batch = together.generate_batch(inputs)
    assert [r.text for r in batch] == [r.text for r in one]
    for a, b in zip(one, batch, strict=True):
        assert a.head_action is not None and b.head_action is not None
        np.testing.assert_allclose(b.head_action.contact_px, a.head_action.contact_px, atol=1e-3)


def test_embedded_checkpoint_loads_like_a_real_one(base_dir: Path) -> None:
    gen = MLLMGenerator(_cpu_cfg(base_dir))
    assert isinstance(gen.bundle.processor, ImageOnlyQwen2VLProcessor)
    assert gen.image_side == SIDE and gen.bundle.pose_head is not None
    inp = GenerationInput(np.zeros((SIDE * 2, SIDE * 2, 3), np.uint8), "pull the door")
    r = gen.generate(inp)  # no reference: one image, resized to SIDE
    assert r.head_action is not None and 0 <= r.head_action.contact_px[0] < 2 * SIDE


# ---------------------------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------------------------


def test_pretraining_data_has_no_pose_targets(base_dir: Path) -> None:
    from robmrag.generate.mllm import load_mllm

    data = synthetic_pretrain_examples(3, SIDE, seed=0)
    assert_no_pose_targets(data)
    assert all(isinstance(q, QAExample) for q in data)
    assert {q.kind for q in data} == {"naming", "affordance"}
    assert all(q.answer in ("yes", "no") for q in data if q.kind == "affordance")
    assert not any(hasattr(q, "target") for q in data)
    pose = synthetic_pose_examples(1, SIDE)[0]
    with pytest.raises(AssertionError):
        assert_no_pose_targets([*data, pose])  # type: ignore[list-item]
    with pytest.raises(AssertionError):
        assert_no_pose_targets([QAExample((pose.input.observation,), "Where?",
                                          format_answer(pose.target, SIDE, SIDE), "naming")])
    b = load_mllm(base_dir, device="cpu", dtype="float32")
    assert b.pose_head is not None
    head0 = {k: v.clone() for k, v in b.pose_head.state_dict().items()}
    log = pretrain(b, data, PretrainConfig(steps=2, batch_size=2, warmup_steps=0))
    assert len(log) == 2 and all(np.isfinite(r["loss"]) for r in log)
    assert all(torch.equal(v, b.pose_head.state_dict()[k]) for k, v in head0.items())
    assert b.meta["pretrain"]["pose_targets"] == 0


def test_affordance_examples_positives_on_movable_part() -> None:
    rng = np.random.default_rng(0)
    sc = synthetic_scene(rng, SIDE)
    exs = make_affordance_examples(sc.image, sc.affordance, sc.movable_mask, sc.object_mask,
                                   n_pos=5, n_neg=4, rng=rng)
    assert [e.answer for e in exs] == ["yes"] * 5 + ["no"] * 4
    for e in exs:
        r, c = (float(x) for x in e.question.split("(")[1].split(")")[0].split(","))
        rr, cc = int(r * SIDE), int(c * SIDE)
        assert sc.object_mask[rr, cc]
        if e.answer == "yes":
            assert sc.movable_mask[rr, cc] and sc.affordance[rr, cc] > 0.8


def test_lora_trains_only_adapters_and_head_and_reloads(base_dir: Path, tmp_path: Path) -> None:
    from robmrag.generate.mllm import load_mllm

    b = load_mllm(base_dir, device="cpu", dtype="float32")
    base0 = {n: p.detach().clone() for n, p in b.model.named_parameters()}
    assert b.pose_head is not None
    head0 = {n: p.detach().clone() for n, p in b.pose_head.named_parameters()}
    data = synthetic_pose_examples(4, SIDE, seed=0)
    cfg = FinetuneConfig(steps=3, batch_size=2, lr=1e-2, warmup_steps=0, mlm_prob=0.5,
                         lora_rank=4, lora_dropout=0.0)
    csv_path = tmp_path / "log.csv"
    log = finetune_lora(b, data, cfg, log_csv=csv_path)
    assert len(log) == 3 and csv_path.read_text().startswith("step,loss,loss_mlm,loss_pose")
    # the log is reproducible: its wall times are in the sidecar DVC does not hash
    assert "seconds" not in csv_path.read_text().splitlines()[0]
    assert (tmp_path / "log.timings.csv").read_text().splitlines()[0] == "step,seconds"
    assert all(np.isfinite(r["loss_mlm"]) and np.isfinite(r["loss_pose"]) for r in log)
    names = trainable_parameter_names(b)
    model_names = [n for n in names if not n.startswith("pose_head.")]
    assert model_names and all("lora_" in n for n in model_names)
    assert not any("visual" in n for n in model_names)  # LoRA hits the language model only
    assert len(names) - len(model_names) == len(head0)
    for n, p in b.model.named_parameters():  # frozen base weights did not move
        if "lora_" not in n:
            key = n.replace("base_model.model.", "").replace(".base_layer", "")
            assert torch.equal(p, base0[key]), n
    assert any(not torch.equal(p, head0[n]) for n, p in b.pose_head.named_parameters())
    assert any(float(p.detach().abs().sum()) > 0 for n, p in b.model.named_parameters()
               if "lora_B" in n)

    adapter = save_finetuned(b, tmp_path / "adapter")
    assert (adapter / "adapter_config.json").is_file() and (adapter / "pose_head.pt").is_file()
    inputs = _inputs(2)
    before = MLLMGenerator(_cpu_cfg(base_dir, max_new_tokens=10), bundle=b).generate_batch(inputs)
    reloaded = MLLMGenerator(_cpu_cfg(base_dir, adapter=str(adapter), max_new_tokens=10))
    after = reloaded.generate_batch(inputs)
    for x, y in zip(before, after, strict=True):
        assert x.text == y.text
        assert x.head_action == y.head_action
    # the adapter changes the model: the base alone answers with other pose-head values
    base_only = MLLMGenerator(_cpu_cfg(base_dir, max_new_tokens=10)).generate_batch(inputs)
    assert any(x.head_action != y.head_action for x, y in zip(before, base_only, strict=True))
    # a reloaded (is_trainable=False) adapter continues to train, still adapters + head only
    finetune_lora(reloaded.bundle, data, FinetuneConfig(steps=1, batch_size=1, warmup_steps=0))
    names = trainable_parameter_names(reloaded.bundle)
    assert names and all("lora_" in n or n.startswith("pose_head.") for n in names)


def test_pose_dataset_accepts_dicts(base_dir: Path) -> None:
    from robmrag.generate.mllm import load_mllm

    b = load_mllm(base_dir, device="cpu", dtype="float32")
    ex = synthetic_pose_examples(1, SIDE)[0]
    d = {"input": ex.input, "target": {"contact_px": ex.target.contact_px,
                                       "up_cam": ex.target.up_cam,
                                       "forward_cam": ex.target.forward_cam}}
    log = finetune_lora(b, [d], FinetuneConfig(steps=1, batch_size=1, mlm_prob=0.0,
                                               warmup_steps=0))
    assert log[0]["n_mlm"] == 0 and log[0]["loss_pose"] > 0
    assert isinstance(PoseExample(ex.input, ex.target).target, PoseAction)
