"""Answers per second of the embedded MLLM served to many workers: one service or several replicas.

In the All setting each worker's episode asks the inference service's ``generate`` part for one
answer; the part answers the requests waiting together (up to ``serve.max_batch``) in left-padded
generations of ``generator.batch_size``. With ``serve.replicas`` copies each worker's requests go
to one copy (by process id), so a copy batches only its share of the workers, and the copies
share the GPU. This times ``--workers`` processes that each ask for ``--requests`` answers, one
after another (synthetic inputs, as ``bench_generate_batch.py``), through each ``--replicas``
count of copies holding the generate part alone, and writes the answers/s, the batch sizes the
part reached and the items each copy served::

    python scripts/bench_service_generate.py OUT.json --untrained-size m \\
        --params profiles/paper.yaml --workers 16 --requests 8 --replicas 1 2 4 --device cuda

``--checkpoint DIR [--adapter DIR]`` times a trained model instead; ``--untrained-size`` builds an
untrained one (``bench_generate_batch.py``: a throughput stand-in, never a measure of answers).
What the replica count does to the rest of an episode's served work (the encoders, the
refinement: ``bench_service.py``) is not in this figure.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

from bench_generate_batch import (
    add_model_arguments,
    checkpoint_label,
    model_checkpoint,
    synthetic_inputs,
)


def generate_parts(checkpoint: str, adapter: str | None, params: str, device: str
                   ) -> dict[str, Any]:
    """The service's parts (built in its process): ``generate``, an MLLMGenerator's
    ``generate_batch`` with ``params``'s generator settings on ``device``."""
    from robmrag.config import load_params
    from robmrag.generate.mllm import MLLMGenerator, load_mllm
    from robmrag.serve.inference import Part

    _, P = load_params(Path(params))
    cfg = dataclasses.replace(P.generator, checkpoint=checkpoint, adapter=adapter, device=device)
    gen = MLLMGenerator(cfg, bundle=load_mllm(checkpoint, adapter=adapter, device=device))
    return {"generate": Part(gen.generate_batch, f"MLLM {checkpoint}", str(gen.device))}


def _ask(args: tuple) -> float:
    """One worker: ``n`` answers, one request at a time; its wall time."""
    client, n, side, seed = args
    inputs = synthetic_inputs(n, side, seed)
    t0 = time.perf_counter()
    for inp in inputs:
        client.call("generate", [inp])
    return time.perf_counter() - t0


def bench(checkpoint: str, adapter: str | None, params: Path, device: str, workers: int,
          requests: int, replicas: list[int], max_batch: int, max_wait_ms: float
          ) -> dict[str, Any]:
    """One run per replica count (module docstring)."""
    from robmrag.config import load_params
    from robmrag.serve.inference import InferenceService, ReplicatedService

    _, P = load_params(params)
    side = int(P.pretrain.image_side)
    cores = os.cpu_count() or 1
    ctx = mp.get_context("spawn")
    runs: dict[str, Any] = {}
    for n in replicas:
        threads = max(1, cores // n)

        def make(_: int, t: int = threads) -> InferenceService:
            return InferenceService(generate_parts, (checkpoint, adapter, str(params), device),
                                    max_batch=max_batch, max_wait_s=max_wait_ms / 1e3,
                                    torch_threads=t)

        with ReplicatedService(make, n) as svc:
            for replica in svc.services:  # warm-up, every copy: kernels, the constraint's masks
                warm = replica.client()
                warm.call("generate", synthetic_inputs(1, side, 99))
                warm.close()
            client = svc.client()
            with ctx.Pool(workers) as pool:
                walls = pool.map(_ask, [(client, requests, side, s) for s in range(workers)])
            stats = svc.stats()["generate"]
            runs[str(n)] = {
                "replicas": n, "torch_threads": threads, "wall_s_max": round(max(walls), 3),
                "answers_per_s": round(workers * requests / max(walls), 2),
                "generate": stats,
                "items_per_replica": [r["generate"]["items"] for r in svc.replica_stats()]}
        print(f"replicas {n}: {runs[str(n)]['answers_per_s']} answers/s, mean batch "
              f"{stats['items'] / max(stats['batches'], 1):.2f}", flush=True)
    return runs


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("out", type=Path)
    add_model_arguments(ap)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--workers", type=int, default=4)
    ap.add_argument("--requests", type=int, default=4, help="answers each worker asks for")
    ap.add_argument("--replicas", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--max-batch", type=int, default=16, help="serve.max_batch")
    ap.add_argument("--max-wait-ms", type=float, default=5.0, help="serve.max_wait_ms")
    args = ap.parse_args(argv)
    import torch

    with tempfile.TemporaryDirectory() as tmp:
        checkpoint = model_checkpoint(args, Path(tmp), "bench_service_generate")
        runs = bench(checkpoint, args.adapter, args.params, args.device, args.workers,
                     args.requests, args.replicas, args.max_batch, args.max_wait_ms)
    out = {"what": f"{args.workers} workers x {args.requests} answers, one request at a time, "
                   "through each count of service copies holding the generate part alone "
                   "(module docstring)",
           "checkpoint": checkpoint_label(args),
           "adapter": args.adapter, "params": str(args.params), "device": args.device,
           "workers": args.workers, "requests_per_worker": args.requests,
           "max_batch": args.max_batch, "max_wait_ms": args.max_wait_ms,
           "machine": platform.machine(), "cpu_count": os.cpu_count(),
           "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
           "torch": torch.__version__, "replicas": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
