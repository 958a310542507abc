"""LoRA fine-tuning and batched generation of Qwen2-VL at its real 2B and 7B sizes, timed.

The models are config-only: the public architecture values of Qwen2-VL-2B-Instruct and
Qwen2-VL-7B-Instruct (:data:`ARCHITECTURES`) with random weights; nothing is downloaded. What is
measured is what the weights' values do not change: memory, step time, throughput.

For each size: the model is built in bf16 on the GPU, wrapped with a peft LoRA adapter on the
attention projections (``q_proj, k_proj, v_proj, o_proj``, rank 16, alpha 32: what a real
Qwen2-VL fine-tuning in this project uses, ``finetune.target_modules``), gradient checkpointing
on; it takes ``--steps`` AdamW steps on batches shaped like the project's fine-tuning samples
(three 336 x 336 images, i.e. 3 x 144 merged image tokens, and about 200 text tokens, the loss on
the answer's 48 tokens), then generates ``--gen-batch`` answers of 48 tokens at once (greedy, KV
cache). The adapter is saved in peft's layout (``adapter_config.json`` +
``adapter_model.safetensors``, what ``vllm serve --lora-modules name=path`` loads) and loaded
back to check it.

Usage (on the GPU machine, from the repository root)::

    python scripts/lora_scale.py reports/metrics/lora_scale_h100.json --sizes 2b,7b

``--sizes tiny`` runs a few-layer model of the same shape rules on the CPU (a test of the script).
Without a GPU the real sizes run on the CPU too, with ``--dtype bf16`` (a CPU with AVX512-BF16
runs bf16 matmuls about 3.4 times as fast as fp32 here): the peak memory is then the process's
peak resident set (``ru_maxrss``), so run one size per process for a clean figure::

    python scripts/lora_scale.py reports/metrics/lora_scale_cpu_2b.json --sizes 2b --dtype bf16 \
        --steps 2 --warmup 1 --batch 1 --gen-batch 4
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
import traceback
from pathlib import Path

#: Public architecture values (``config.json`` of Qwen/Qwen2-VL-2B-Instruct and -7B-Instruct).
ARCHITECTURES = {
    "2b": {"hidden": 1536, "intermediate": 8960, "layers": 28, "heads": 12, "kv_heads": 2,
           "vocab": 151936, "tie": True},
    "7b": {"hidden": 3584, "intermediate": 18944, "layers": 28, "heads": 28, "kv_heads": 4,
           "vocab": 152064, "tie": False},
    # the script's own test: the same rules, a few layers
    "tiny": {"hidden": 128, "intermediate": 256, "layers": 2, "heads": 4, "kv_heads": 2,
             "vocab": 151936, "tie": True, "vision_depth": 2, "vision_dim": 64,
             "vision_heads": 4},
}
#: Qwen2-VL's vision tower (both sizes) and special tokens.
VISION = {"vision_depth": 32, "vision_dim": 1280, "vision_heads": 16}
TOKENS = {"pad": 151643, "eos": 151645, "vision_start": 151652, "vision_end": 151653,
          "image": 151655, "video": 151656}
#: A fine-tuning sample of this project: observation, drawn reference, completion frame.
IMAGES_PER_SAMPLE, IMAGE_SIDE, TEXT_TOKENS, ANSWER_TOKENS = 3, 336, 200, 48


def build_config(size: str):  # type: ignore[no-untyped-def]
    from transformers import Qwen2VLConfig

    a = {**VISION, **ARCHITECTURES[size]}
    head = a["hidden"] // a["heads"]
    half = head // 2
    mrope = [16, 24, 24] if half == 64 else [half - 2 * ((half - half // 4) // 2),
                                             (half - half // 4) // 2, (half - half // 4) // 2]
    return Qwen2VLConfig(
        text_config=dict(
            vocab_size=a["vocab"], hidden_size=a["hidden"], intermediate_size=a["intermediate"],
            num_hidden_layers=a["layers"], num_attention_heads=a["heads"],
            num_key_value_heads=a["kv_heads"], max_position_embeddings=32768,
            rms_norm_eps=1e-6, tie_word_embeddings=a["tie"],
            rope_parameters={"rope_type": "default", "mrope_section": mrope,
                             "rope_theta": 1000000.0},
            bos_token_id=TOKENS["pad"], eos_token_id=TOKENS["eos"], pad_token_id=TOKENS["pad"]),
        vision_config=dict(depth=a["vision_depth"], embed_dim=a["vision_dim"],
                           hidden_size=a["hidden"], num_heads=a["vision_heads"], mlp_ratio=4,
                           in_channels=3, patch_size=14, spatial_merge_size=2,
                           temporal_patch_size=2),
        image_token_id=TOKENS["image"], video_token_id=TOKENS["video"],
        vision_start_token_id=TOKENS["vision_start"], vision_end_token_id=TOKENS["vision_end"],
        tie_word_embeddings=a["tie"])


def sample_batch(batch: int, device, dtype, answer: bool = True):  # type: ignore[no-untyped-def]
    """Token ids, labels, pixel patches and grids of ``batch`` samples of the project's shape."""
    import torch

    g = torch.Generator().manual_seed(0)
    grid = IMAGE_SIDE // 14  # 24 x 24 patches of 14 px, merged 2 x 2 into 144 tokens
    n_img = grid * grid // 4
    ids, labels = [], []
    for _ in range(batch):
        seq: list[int] = []
        for _ in range(IMAGES_PER_SAMPLE):
            seq += [TOKENS["vision_start"]] + [TOKENS["image"]] * n_img + [TOKENS["vision_end"]]
        seq += torch.randint(0, 150000, (TEXT_TOKENS,), generator=g).tolist()
        lab = [-100] * len(seq)
        if answer:
            ans = torch.randint(0, 150000, (ANSWER_TOKENS,), generator=g).tolist()
            seq, lab = seq + ans, lab + ans
        ids.append(seq)
        labels.append(lab)
    n_patch = batch * IMAGES_PER_SAMPLE * grid * grid
    pixels = torch.randn(n_patch, 3 * 2 * 14 * 14, generator=g).to(device=device, dtype=dtype)
    thw = torch.tensor([[1, grid, grid]] * (batch * IMAGES_PER_SAMPLE), device=device)
    input_ids = torch.tensor(ids, device=device)
    out = {"input_ids": input_ids, "attention_mask": torch.ones_like(input_ids),
           "labels": torch.tensor(labels, device=device) if answer else None,
           "pixel_values": pixels, "image_grid_thw": thw}
    import inspect

    from transformers import Qwen2VLForConditionalGeneration

    # newer transformers take the modality of each token (what their processor returns)
    if "mm_token_type_ids" in inspect.signature(Qwen2VLForConditionalGeneration.forward).parameters:
        out["mm_token_type_ids"] = (input_ids == TOKENS["image"]).long()
    return out


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def peak_rss_gib() -> float:
    """The process's peak resident set so far, in GiB (the pipeline's own ``ru_maxrss``
    reading, :func:`robmrag.generate.train.peak_rss_mib`)."""
    from robmrag.generate.train import peak_rss_mib

    return round(peak_rss_mib() / 1024, 2)


def run_size(size: str, steps: int, batch: int, gen_batch: int, out_dir: Path,
             dtype_name: str = "auto", warm: int = 2) -> dict:
    import torch
    from peft import LoraConfig, PeftModel, get_peft_model
    from transformers import Qwen2VLForConditionalGeneration

    cuda = torch.cuda.is_available() and size != "tiny"
    device = torch.device("cuda" if cuda else "cpu")
    dtype = {"bf16": torch.bfloat16, "fp32": torch.float32}.get(
        dtype_name, torch.bfloat16 if cuda else torch.float32)
    res: dict = {"size": size, "architecture": {**VISION, **ARCHITECTURES[size]},
                 "device": torch.cuda.get_device_name(0) if cuda else cpu_name(),
                 "dtype": str(dtype).replace("torch.", "")}
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    t0 = time.perf_counter()
    torch.manual_seed(0)
    prev = torch.get_default_dtype()
    torch.set_default_dtype(dtype)
    with torch.device(device):
        model = Qwen2VLForConditionalGeneration(build_config(size))
    torch.set_default_dtype(prev)
    res["build_s"] = round(time.perf_counter() - t0, 2)
    res["parameters"] = sum(p.numel() for p in model.parameters())
    model.config.use_cache = False
    model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
    model.enable_input_require_grads()
    lcfg = LoraConfig(r=16, lora_alpha=32, lora_dropout=0.05, bias="none",
                      target_modules=["q_proj", "k_proj", "v_proj", "o_proj"],
                      task_type="CAUSAL_LM")
    model = get_peft_model(model, lcfg)
    res["trainable_parameters"] = sum(p.numel() for p in model.parameters() if p.requires_grad)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)
    data = sample_batch(batch, device, dtype)
    seq_len = int(data["input_ids"].shape[1])
    model.train()

    def step() -> float:
        out = model(**data)
        out.loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        return float(out.loss.detach())

    for _ in range(warm):
        step()
    if cuda:
        torch.cuda.synchronize()
    t = time.perf_counter()
    losses = [step() for _ in range(steps)]
    if cuda:
        torch.cuda.synchronize()
    dt = time.perf_counter() - t
    res["train"] = {"batch_size": batch, "sequence_tokens": seq_len, "steps_timed": steps,
                    "warmup_steps": warm, "s_per_step": round(dt / steps, 4),
                    "s_per_sample": round(dt / (steps * batch), 4),
                    "tokens_per_s": round(steps * batch * seq_len / dt, 1),
                    "loss_first_last": [round(losses[0], 4), round(losses[-1], 4)],
                    "peak_memory_gib": round(torch.cuda.max_memory_allocated() / 2**30, 2)
                    if cuda else None,
                    "peak_rss_gib": None if cuda else peak_rss_gib(),
                    "gradient_checkpointing": True, "lora": {"r": 16, "alpha": 32,
                                                             "targets": sorted(lcfg.target_modules)}}
    # the adapter in peft's layout, loaded back
    folder = out_dir / f"adapter_{size}"
    model.save_pretrained(str(folder))
    files = {p.name: p.stat().st_size for p in folder.iterdir()}
    cfg = json.loads((folder / "adapter_config.json").read_text())
    res["adapter"] = {"files": files, "r": cfg.get("r"), "lora_alpha": cfg.get("lora_alpha"),
                      "target_modules": sorted(cfg.get("target_modules") or []),
                      "peft_type": cfg.get("peft_type")}
    opt.zero_grad(set_to_none=True)  # (the optimizer's state goes with the function's frame)
    base = model.get_base_model() if hasattr(model, "get_base_model") else model
    base = model.unload() if hasattr(model, "unload") else base
    reloaded = PeftModel.from_pretrained(base, str(folder))
    res["adapter"]["reloaded"] = type(reloaded).__name__
    model = reloaded
    # batched generation: gen_batch answers of ANSWER_TOKENS tokens at once
    model.eval()
    model.config.use_cache = True
    g = sample_batch(gen_batch, device, dtype, answer=False)
    g.pop("labels")
    if cuda:
        torch.cuda.reset_peak_memory_stats()

    def generate() -> int:
        with torch.inference_mode():
            out = model.generate(**g, max_new_tokens=ANSWER_TOKENS, min_new_tokens=ANSWER_TOKENS,
                                 do_sample=False, pad_token_id=TOKENS["pad"])
        return int(out.shape[1] - g["input_ids"].shape[1])

    generate()  # warm-up
    if cuda:
        torch.cuda.synchronize()
    t = time.perf_counter()
    reps = 3 if cuda else 1
    n_new = [generate() for _ in range(reps)]
    if cuda:
        torch.cuda.synchronize()
    dt = time.perf_counter() - t
    res["generate"] = {"batch_size": gen_batch, "prompt_tokens": int(g["input_ids"].shape[1]),
                       "new_tokens": n_new[0], "repeats": reps,
                       "s_per_batch": round(dt / reps, 3),
                       "answers_per_s": round(reps * gen_batch / dt, 2),
                       "new_tokens_per_s": round(sum(n_new) * gen_batch / dt, 1),
                       "decoding": "greedy, KV cache, HF generate (no constrained decoding)",
                       "peak_memory_gib": round(torch.cuda.max_memory_allocated() / 2**30, 2)
                       if cuda else None,
                       "peak_rss_gib": None if cuda else peak_rss_gib()}
    return res


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--sizes", default="2b,7b")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--warmup", type=int, default=2, help="untimed training steps first")
    ap.add_argument("--gen-batch", type=int, default=16)
    ap.add_argument("--dtype", choices=["auto", "bf16", "fp32"], default="auto",
                    help="auto: bf16 on a GPU, fp32 on the CPU")
    ap.add_argument("--adapters", type=Path, default=None,
                    help="where the adapters go (default: a temporary folder)")
    args = ap.parse_args(argv)
    import torch
    import transformers

    try:
        import peft

        peft_version = peft.__version__
    except ImportError:
        peft_version = None
    res: dict = {"what": "Qwen2-VL LoRA fine-tuning and batched generation at real size, "
                         "config-only models with random weights (nothing downloaded)",
                 "python": platform.python_version(), "torch": torch.__version__,
                 "transformers": transformers.__version__, "peft": peft_version,
                 "hardware": torch.cuda.get_device_name(0) if torch.cuda.is_available()
                 else f"cpu: {cpu_name()}, "
                 f"{torch.get_num_threads()} threads", "command": " ".join(sys.argv), "sizes": {}}
    adapters = args.adapters or Path(tempfile.mkdtemp(prefix="lora_scale_"))
    for size in args.sizes.split(","):
        if torch.cuda.is_available():
            torch.cuda.empty_cache()  # the previous size's model went with its frame
        t0 = time.perf_counter()
        try:
            res["sizes"][size] = run_size(size, args.steps, args.batch, args.gen_batch, adapters,
                                          args.dtype, args.warmup)
        except Exception as e:  # noqa: BLE001 -- record it and go on to the next size
            res["sizes"][size] = {"error": f"{type(e).__name__}: {e}",
                                  "trace": traceback.format_exc(limit=6)}
        res["sizes"][size]["wall_s"] = round(time.perf_counter() - t0, 1)
        print(size, json.dumps(res["sizes"][size], default=str)[:1500], flush=True)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=2, default=str) + "\n")


if __name__ == "__main__":
    main()
