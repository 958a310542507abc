"""The inference service against the in-worker path: query-encoder throughput on this machine.

``--workers`` worker processes each encode ``--queries`` single observations (image and dense
features, what one retrieval query needs), either with their own encoders (the in-worker path:
one copy of the models per worker) or through one :class:`robmrag.serve.inference.InferenceService`
that batches their concurrent requests, and with ``--replicas 2 4 ...`` through that many copies
of the service (``serve.replicas``: each worker's requests go to one copy, by process id). Writes
the wall times, queries/s, the per-part batch sizes and call times the service reached (and the
items each replica served), and the machine.

    python scripts/bench_service.py reports/metrics/bench_service_cpu.json --workers 2 --queries 24
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import time
from pathlib import Path

import numpy as np


def _images(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, (336, 336, 3), dtype=np.uint8) for _ in range(n)]


def _in_worker(args: tuple) -> float:
    encoders, n, seed, threads = args
    import torch

    from robmrag.serve.inference import encoder_parts

    torch.set_num_threads(threads)
    parts = encoder_parts({k: encoders[k] for k in ("image", "dense")})
    warm = _images(1, 99)  # untimed, as every service replica's warm-up call
    parts["image"](warm)
    parts["dense"](warm)
    images = _images(n, seed)
    t0 = time.perf_counter()
    for im in images:
        parts["image"]([im])
        parts["dense"]([im])
    return time.perf_counter() - t0


def _through_service(args: tuple) -> float:
    client, n, seed = args
    images = _images(n, seed)
    t0 = time.perf_counter()
    for im in images:
        client.call("image", [im])
        client.call("dense", [im])
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--queries", type=int, default=24, help="per worker")
    ap.add_argument("--max-batch", type=int, default=8)
    ap.add_argument("--max-wait-ms", type=float, default=5.0)
    ap.add_argument("--replicas", type=int, nargs="+", default=[1],
                    help="service copies to time (1: the one service; each count a run)")
    args = ap.parse_args(argv)
    from robmrag.config import load_params
    from robmrag.serve.inference import InferenceService, ReplicatedService, encoder_parts

    _, P = load_params(args.params)
    enc = P.encoders.as_dict()
    cores = os.cpu_count() or 1
    ctx = mp.get_context("spawn")
    import torch

    res: dict = {"what": "image + dense query features of single observations, per worker",
                 "workers": args.workers, "queries_per_worker": args.queries,
                 "machine": platform.machine(), "cpu_count": cores,
                 "hardware": torch.cuda.get_device_name(0) if torch.cuda.is_available()
                 else "cpu", "torch": torch.__version__, "params": str(args.params),
                 "encoders": {k: enc[k] for k in ("image", "dense")}}
    threads = max(1, cores // args.workers)
    with ctx.Pool(args.workers) as pool:
        walls = pool.map(_in_worker, [(enc, args.queries, s, threads)
                                      for s in range(args.workers)])
    res["in_worker"] = {"torch_threads_per_worker": threads, "wall_s_max": round(max(walls), 3),
                        "queries_per_s": round(args.workers * args.queries / max(walls), 2)}
    parts_args = ({k: enc[k] for k in ("image", "dense")},)
    for n in args.replicas:
        svc_threads = max(1, cores // n)

        def make(_: int, t: int = svc_threads) -> InferenceService:
            return InferenceService(encoder_parts, parts_args, max_batch=args.max_batch,
                                    max_wait_s=args.max_wait_ms / 1e3, torch_threads=t)

        with ReplicatedService(make, n) as svc:
            for replica in svc.services:  # warm-up, every copy
                warm = replica.client()
                warm.call("image", _images(1, 99))
                warm.call("dense", _images(1, 99))
                warm.close()
            client = svc.client()
            with ctx.Pool(args.workers) as pool:
                walls = pool.map(_through_service, [(client, args.queries, s)
                                                    for s in range(args.workers)])
            run = {"replicas": n, "torch_threads": svc_threads,
                   "wall_s_max": round(max(walls), 3),
                   "queries_per_s": round(args.workers * args.queries / max(walls), 2),
                   "parts": svc.stats(),
                   "items_per_replica": {k: [r[k]["items"] for r in svc.replica_stats()]
                                         for k in ("image", "dense")}}
        # "service": the one service (as before replicas existed); every count under its own key
        if n == 1:
            res["service"] = run
        res.setdefault("service_replicas", {})[str(n)] = run
    print(json.dumps(res, indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
