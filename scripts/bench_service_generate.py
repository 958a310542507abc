"""Answers per second of the embedded MLLM served to many workers: one service or several replicas.

In the All setting each worker's episode asks the inference service's ``generate`` part for one
answer; the part answers the requests waiting together (up to ``serve.max_batch``) in left-padded
generations of ``generator.batch_size``. With ``serve.replicas`` copies each worker's requests go
to one copy (by process id), so a copy batches only its share of the workers, and the copies
share the GPU. This times ``--workers`` processes that each ask for ``--requests`` answers, one
after another (synthetic inputs, as ``bench_generate_batch.py``), through each ``--replicas``
count of copies holding the generate part alone, and writes the answers/s, the batch sizes the
part reached and the items each copy served. The workers start together (a barrier, after every
process has spawned and every copy has answered one warm-up request, which the statistics leave
out); the rate is the answers over the window from the first worker's start to the last one's
end, and each batch size's median call time sits beside the in-process figure of
``bench_generate_batch.py`` at that size; with ``--inprocess-repeats R``, after each replica
count, this process times on the same device the same part's call at each batch size the copies
reached that it has not timed yet (a warm-up, then the median of ``R``), so that one run sets
served and in-process calls side by side. The JSON is rewritten after each replica count, so a
run stopped midway keeps the counts it finished and their in-process figures::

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
import statistics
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


_START: Any = None  # the workers' start barrier (a pool initializer sets it)


def _init_worker(barrier: Any) -> None:
    global _START
    _START = barrier


def _ask(args: tuple) -> tuple[float, float]:
    """One worker: ``n`` answers, one request at a time, begun once every worker is ready (the
    barrier holds each worker to one task); its start and end (wall clock, comparable across
    processes)."""
    client, n, side, seed = args
    inputs = synthetic_inputs(n, side, seed)
    _START.wait(timeout=600)  # a worker that died before it raises BrokenBarrierError
    t0 = time.time()
    for inp in inputs:
        client.call("generate", [inp])
    return t0, time.time()


def served_samples(clients: list[Any], skip: list[int]) -> tuple[dict[str, Any], list[int]]:
    """The generate part's batches over every copy, each copy's first ``skip[i]`` (the warm-up,
    one item each) left out, and the items each copy served besides; one ``samples()`` call a
    copy."""
    merged: dict[str, Any] = {"sizes": [], "call_s": [], "wait_s": []}
    items: list[int] = []
    for c, k in zip(clients, skip, strict=True):
        smp = c.samples()["generate"]
        for key in ("sizes", "call_s", "wait_s"):  # wait_s has one entry per item
            merged[key] += smp[key][k:]
        merged["max_batch"], merged["max_wait_s"] = smp["max_batch"], smp["max_wait_s"]
        items.append(sum(smp["sizes"][k:]))
    return merged, items


def call_ms_by_batch_size(sizes: list[int], call_s: list[float]) -> dict[str, float]:
    """Each batch size's median call time (ms): ``{"1": 750.2, "3": 812.0}``."""
    by: dict[int, list[float]] = {}
    for n, t in zip(sizes, call_s, strict=True):
        by.setdefault(n, []).append(t)
    return {str(n): round(1e3 * statistics.median(ts), 3) for n, ts in sorted(by.items())}


class InprocessTimer:
    """The generate part of :func:`generate_parts`, built once in this process (on the first
    :meth:`time`), timed on synthetic inputs at each batch size: a warm-up, then the median of
    ``repeats`` calls (ms). A size timed once is not timed again."""

    def __init__(self, checkpoint: str, adapter: str | None, params: Path, device: str,
                 repeats: int, threads: int) -> None:
        self.args = (checkpoint, adapter, str(params), device)
        self.params, self.repeats, self.threads = params, repeats, threads
        self.part: Any = None
        self.side = 0
        self.by_size: dict[str, float] = {}

    def _build(self) -> None:
        import torch

        from robmrag.config import load_params

        torch.set_num_threads(self.threads)
        self.side = int(load_params(self.params)[1].pretrain.image_side)
        self.part = generate_parts(*self.args)["generate"]

    def time(self, sizes: list[int]) -> dict[str, Any]:
        """Time each of ``sizes`` not yet timed; every figure so far, as the JSON's
        ``inprocess``."""
        for n in sorted(set(sizes) - {int(k) for k in self.by_size}):
            if self.part is None:
                self._build()
            inputs = synthetic_inputs(n, self.side, 7)
            self.part(inputs)  # warm-up at this size
            times = []
            for _ in range(self.repeats):
                t0 = time.perf_counter()
                self.part(inputs)
                times.append(time.perf_counter() - t0)
            self.by_size[str(n)] = round(1e3 * statistics.median(times), 3)
        return {"torch_threads": self.threads, "repeats": self.repeats,
                "call_ms_median_by_batch_size": dict(sorted(self.by_size.items(),
                                                            key=lambda kv: int(kv[0])))}


def bench(checkpoint: str, adapter: str | None, params: Path, device: str, workers: int,
          requests: int, replicas: list[int], max_batch: int, max_wait_ms: float,
          done: Any = None) -> dict[str, Any]:
    """One run per replica count (module docstring); ``done(runs)`` after each."""
    from robmrag.config import load_params
    from robmrag.serve.batching import batch_stats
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
            skip = [len(c.samples()["generate"]["sizes"]) for c in client.clients]
            with ctx.Pool(workers, initializer=_init_worker,
                          initargs=(ctx.Barrier(workers),)) as pool:
                spans = pool.map(_ask, [(client, requests, side, s) for s in range(workers)],
                                 chunksize=1)
            smp, per_copy = served_samples(client.clients, skip)
            client.close()
        window = max(e for _, e in spans) - min(s for s, _ in spans)
        stats = batch_stats("generate", **smp)
        runs[str(n)] = {
            "replicas": n, "torch_threads": threads, "window_s": round(window, 3),
            "wall_s_max": round(max(e - s for s, e in spans), 3),
            "answers_per_s": round(workers * requests / window, 2),
            "generate": stats,
            "call_ms_median_by_batch_size": call_ms_by_batch_size(smp["sizes"], smp["call_s"]),
            "items_per_replica": per_copy}
        print(f"replicas {n}: {runs[str(n)]['answers_per_s']} answers/s, mean batch "
              f"{stats['items'] / max(stats['batches'], 1):.2f}", flush=True)
        if done is not None:
            done(runs)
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
    ap.add_argument("--inprocess-repeats", type=int, default=0,
                    help="time the part in this process at the batch sizes reached (0: not)")
    args = ap.parse_args(argv)
    import torch

    head = {"what": f"{args.workers} workers x {args.requests} answers, one request at a time, "
                    "begun together, through each count of service copies holding the generate "
                    "part alone (module docstring)",
            "checkpoint": checkpoint_label(args),
            "adapter": args.adapter, "params": str(args.params), "device": args.device,
            "workers": args.workers, "requests_per_worker": args.requests,
            "max_batch": args.max_batch, "max_wait_ms": args.max_wait_ms,
            "machine": platform.machine(), "cpu_count": os.cpu_count(),
            "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
            "torch": torch.__version__}
    args.out.parent.mkdir(parents=True, exist_ok=True)

    with tempfile.TemporaryDirectory() as tmp:
        checkpoint = model_checkpoint(args, Path(tmp), "bench_service_generate")
        timer = InprocessTimer(checkpoint, args.adapter, args.params, args.device,
                               args.inprocess_repeats, os.cpu_count() or 1)

        def write(runs: dict[str, Any]) -> None:
            """The JSON so far; with ``--inprocess-repeats``, the in-process figures of the
            batch sizes reached so far first (a run stopped during a later count keeps them)."""
            more: dict[str, Any] = {}
            if args.inprocess_repeats > 0:
                sizes = [int(k) for r in runs.values() for k in r["call_ms_median_by_batch_size"]]
                more["inprocess"] = timer.time(sizes)
                print(f"in process: {more['inprocess']['call_ms_median_by_batch_size']} ms by "
                      "batch size", flush=True)
            args.out.write_text(json.dumps({**head, "replicas": runs, **more}, indent=2) + "\n")

        bench(checkpoint, args.adapter, args.params, args.device, args.workers, args.requests,
              args.replicas, args.max_batch, args.max_wait_ms, done=write)


if __name__ == "__main__":
    main()
