"""Training step time of the embedded MLLM against torch's thread count (is training the seeds
side by side faster than one after another?).

Builds the small profile's embedded Qwen2-VL-class model (``pretrain.model_size`` of
``--params``, random weights) and times ``--steps`` forward + backward + AdamW steps on a batch of
``--batch`` two-image samples at ``pretrain.image_side``, once per thread count, each in a fresh
process (torch's thread pool is set once per process). Writes the milliseconds per step.

    python scripts/bench_train_threads.py reports/metrics/bench_train_threads.json --threads 1 2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path


def _one(size: str, side: int, threads: int, batch: int, steps: int) -> float:
    import inspect
    import time

    import torch
    from transformers import Qwen2VLForConditionalGeneration

    from robmrag.generate.embedded import SPECIAL_TOKENS, build_small_qwen2vl

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = build_small_qwen2vl(size, vocab_size=2048)
    model.train()
    ids = {t: i for i, t in enumerate(SPECIAL_TOKENS)}
    grid = side // 14
    n_img = grid * grid // 4
    seq: list[int] = []
    for _ in range(2):
        seq += [ids["<|vision_start|>"]] + [ids["<|image_pad|>"]] * n_img + [ids["<|vision_end|>"]]
    seq += torch.randint(10, 2000, (80,)).tolist()
    x = torch.tensor([seq] * batch)
    labels = x.clone()
    labels[:, : len(seq) - 30] = -100
    kw = {"input_ids": x, "attention_mask": torch.ones_like(x), "labels": labels,
          "pixel_values": torch.randn(batch * 2 * grid * grid, 3 * 2 * 14 * 14),
          "image_grid_thw": torch.tensor([[1, grid, grid]] * (batch * 2))}
    if "mm_token_type_ids" in inspect.signature(Qwen2VLForConditionalGeneration.forward).parameters:
        kw["mm_token_type_ids"] = (x == ids["<|image_pad|>"]).long()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)

    def step() -> None:
        model(**kw).loss.backward()
        opt.step()
        opt.zero_grad()

    for _ in range(3):
        step()
    t = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - t) / steps * 1000.0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        size, side, threads, batch = args.child
        print(_one(size, int(side), int(threads), int(batch), args.steps))
        return
    from robmrag.config import load_params

    _, P = load_params(args.params)
    res: dict = {"what": "ms per training step (forward + backward + AdamW) of the embedded "
                         "MLLM, random weights, one fresh process per thread count",
                 "model_size": P.pretrain.model_size, "image_side": P.pretrain.image_side,
                 "batch": args.batch, "steps": args.steps, "cpu_count": os.cpu_count(),
                 "processor": platform.processor() or platform.machine(), "ms_per_step": {}}
    for n in args.threads:
        out = subprocess.run([sys.executable, __file__, str(args.out), "--steps", str(args.steps),
                              "--child", P.pretrain.model_size, str(P.pretrain.image_side),
                              str(n), str(args.batch)], check=True, capture_output=True,
                             text=True).stdout
        res["ms_per_step"][str(n)] = round(float(out.strip().splitlines()[-1]), 1)
        print(f"{n} thread(s): {res['ms_per_step'][str(n)]} ms/step", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
