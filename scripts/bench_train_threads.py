"""Training step time of the embedded MLLM against torch's thread count (is training the seeds
side by side faster than one after another?).

Runs :func:`robmrag.generate.train.bench_finetune` (the finetune stage's LoRA step on synthetic
samples, the project's own timing) once per thread count, each in a fresh process (torch's thread
pool is set once per process), with the model size, image side and batch of ``--params``'s
``pretrain`` / ``finetune`` sections. Writes the seconds per step and per sample.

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


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args(argv)
    from robmrag.config import load_params

    _, P = load_params(args.params)
    kw = {"size": P.pretrain.model_size, "image_side": P.pretrain.image_side,
          "batch_size": P.finetune.batch_size, "steps": args.steps,
          "n_samples": 4 * P.finetune.batch_size, "with_completion": True}
    res: dict = {"what": "the finetune stage's LoRA step of the embedded MLLM on synthetic "
                         "samples (robmrag.generate.train.bench_finetune), one fresh process "
                         "per torch thread count",
                 "settings": kw, "cpu_count": os.cpu_count(),
                 "processor": platform.processor() or platform.machine(), "threads": {}}
    code = ("import json, sys, torch; torch.set_num_threads(int(sys.argv[1])); "
            "from robmrag.generate.train import bench_finetune; "
            "print(json.dumps(bench_finetune(**json.loads(sys.argv[2]))))")
    for n in args.threads:
        out = subprocess.run([sys.executable, "-c", code, str(n), json.dumps(kw)], check=True,
                             capture_output=True, text=True).stdout
        r = json.loads(out.strip().splitlines()[-1])
        res["threads"][str(n)] = {"torch_threads": r["torch_threads"],
                                  "ms_per_step": round(1000 * r["seconds_per_sample"]
                                                       * kw["batch_size"], 1),
                                  "seconds_per_sample": round(r["seconds_per_sample"], 4)}
        print(f"{n} thread(s): {res['threads'][str(n)]['ms_per_step']} ms/step", flush=True)
    t = res["threads"]
    if "1" in t and "2" in t:
        # three seeds: one after another on 2 threads, or side by side on 1 thread each (2 cores)
        res["three_seeds_side_by_side_over_in_turn"] = round(
            1.5 * t["1"]["ms_per_step"] / (3 * t["2"]["ms_per_step"]), 3)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
