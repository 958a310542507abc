"""Answers per second of an MLLM generator at each ``generator.batch_size``, and whether the
left-padded batches answer as each input alone.

The inference service hands its ``generate`` part a batch of the workers' requests (up to
``serve.max_batch``); :meth:`robmrag.generate.mllm.MLLMGenerator.generate_batch` then runs them
``generator.batch_size`` at a time. This times ``--n`` synthetic inputs (a scene, a reference
with its dot and a completion frame, from :func:`robmrag.generate.train.synthetic_pose_examples`)
through one checkpoint at each batch size, in one process, and counts the answers equal to the
batch-size-1 answers. Under ``generator.decoding: answer_format`` a clock around the answer-format
logits processor (called once per decoding step, after the step's forward pass) splits each
generation into its first step (the prompts' encoding, the images and the prefill:
``first_step_s``), the later steps (``step_ms``: forward pass and sampling) and the constraint's
own share of a step (``constraint_ms``)::

    python scripts/bench_generate_batch.py OUT.json --checkpoint data/pretrain/seed0/model \\
        --adapter data/finetune/seed0/adapter --batches 1 4 8 16 --n 16

``--untrained-size SIZE`` (instead of ``--checkpoint``) builds an UNTRAINED embedded model of that
size (random weights; the vision tower, image side and vocabulary of ``--params``'s pretrain
section) into a temporary folder and times it: a throughput stand-in for a trained checkpoint of
that size where none can travel (the paper profile's ``m`` model is about 150 MB), never a
measure of its answers.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import tempfile
import time
from itertools import pairwise
from pathlib import Path
from typing import Any


class StepClock:
    """Times the decoding steps of an :class:`~robmrag.generate.mllm.MLLMGenerator` whose answers
    are format-constrained: wraps the logits processor it hands ``generate`` (called once per
    step) and each chunk it generates, and keeps, per chunk, the time from the chunk's start to
    the first step and each step's start and end."""

    def __init__(self, gen: Any) -> None:
        from transformers import LogitsProcessor

        self.chunks: list[tuple[float, list[tuple[float, float]]]] = []
        clock = self

        class Timed(LogitsProcessor):
            def __init__(self, inner: Any) -> None:
                self.inner = inner

            def __call__(self, input_ids: Any, scores: Any) -> Any:
                t0 = time.perf_counter()
                out = self.inner(input_ids, scores)
                if clock.chunks:
                    clock.chunks[-1][1].append((t0, time.perf_counter()))
                return out

        constraint, chunk = gen._answer_constraint, gen._generate_chunk
        gen._answer_constraint = lambda *a, **k: Timed(constraint(*a, **k))

        def timed_chunk(inputs: Any) -> Any:
            self.chunks.append((time.perf_counter(), []))
            return chunk(inputs)

        gen._generate_chunk = timed_chunk

    def reset(self) -> None:
        self.chunks = []

    def summary(self) -> dict[str, float | None]:
        """Means over the chunks since :meth:`reset` (``None`` where no step was timed: free
        decoding has no processor to time)."""
        first = [calls[0][0] - t0 for t0, calls in self.chunks if calls]
        steps = [b[0] - a[0] for _, calls in self.chunks for a, b in pairwise(calls)]
        inside = [e - s for _, calls in self.chunks for s, e in calls]

        def mean(xs: list[float], scale: float) -> float | None:
            return round(scale * sum(xs) / len(xs), 4) if xs else None

        return {"first_step_s": mean(first, 1.0), "step_ms": mean(steps, 1e3),
                "constraint_ms": mean(inside, 1e3)}


def synthetic_inputs(n: int, side: int, seed: int = 0) -> list[Any]:
    """``n`` generation inputs of ``side``-pixel pictures (a scene, a reference with its dot and
    a completion frame; :func:`robmrag.generate.train.synthetic_pose_examples`)."""
    from robmrag.generate.train import synthetic_pose_examples

    return [ex.input for ex in synthetic_pose_examples(n, side, seed=seed, with_completion=True)]


def bench(checkpoint: str, adapter: str | None, batches: list[int], n: int, repeats: int,
          device: str, threads: int, params: Path) -> dict[str, Any]:
    """The rows of the benchmark (module docstring)."""
    import torch

    from robmrag.config import load_params
    from robmrag.generate.mllm import MLLMGenerator, load_mllm
    torch.set_num_threads(threads)
    _, P = load_params(params)
    cfg = dataclasses.replace(P.generator, checkpoint=checkpoint, adapter=adapter, device=device)
    bundle = load_mllm(checkpoint, adapter=adapter, device=device)
    side = int(getattr(bundle, "image_side", None) or 112)
    inputs = synthetic_inputs(n, side)
    rows, first = [], None
    for b in batches:
        gen = MLLMGenerator(dataclasses.replace(cfg, batch_size=b), bundle=bundle)
        clock = StepClock(gen)
        gen.generate_batch(inputs[:b])  # warm-up: kernels, allocator, the constraint's masks
        times, texts, n_tokens, steps = [], [], [], {}
        for _ in range(repeats):
            clock.reset()
            t0 = time.perf_counter()
            answers = gen.generate_batch(inputs)
            times.append(time.perf_counter() - t0)
            if times[-1] == min(times):
                steps = clock.summary()
            texts, n_tokens = [r.text for r in answers], [r.n_new_tokens for r in answers]
        first = texts if first is None else first
        best = min(times)
        rows.append({"batch_size": b, "seconds": round(best, 4),
                     "answers_per_s": round(n / best, 2),
                     "same_answers_as_first": sum(a == c for a, c in zip(texts, first, strict=True)),
                     # the tokens generated per answer: the time per answer follows them
                     "answer_tokens_mean": round(sum(n_tokens) / len(n_tokens), 1), **steps})
    return {"rows": rows, "device": str(gen.device), "torch_threads": threads,
            "sample_answer": first[0] if first else None,
            "dtype": str(next(bundle.model.parameters()).dtype).removeprefix("torch.")}


def untrained_checkpoint(size: str, params: Path, out_dir: Path) -> str:
    """Build an untrained embedded model of ``size`` with ``params``'s pretrain settings (vision
    tower, image side, vocabulary, pose head width) into ``out_dir``; returns its path."""
    from robmrag.config import load_params
    from robmrag.generate.embedded import SIZES, build_embedded

    if size not in SIZES:
        raise SystemExit(f"bench_generate_batch: --untrained-size {size!r}: expected one of "
                         f"{sorted(SIZES)}")
    _, P = load_params(params)
    build_embedded(out_dir, size=size, image_side=P.pretrain.image_side,
                   vocab_size=P.pretrain.vocab_size, pose_head_hidden=P.finetune.pose_head_hidden,
                   seed=0, vision=P.pretrain.vision)
    return str(out_dir)


def add_model_arguments(ap: argparse.ArgumentParser) -> None:
    """``--checkpoint`` or ``--untrained-size``, ``--adapter`` and ``--params`` (the generation
    benches share them)."""
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint")
    src.add_argument("--untrained-size", help="a key of robmrag.generate.embedded.SIZES "
                     "(module docstring)")
    ap.add_argument("--adapter", default=None)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))


def model_checkpoint(args: argparse.Namespace, tmp: Path, who: str) -> str:
    """The checkpoint the arguments name: ``--checkpoint``, or an untrained model of
    ``--untrained-size`` built into ``tmp``; an adapter on an untrained model is refused."""
    if args.untrained_size and args.adapter:
        raise SystemExit(f"{who}: --adapter goes with --checkpoint, not with --untrained-size "
                         "(an adapter was trained on another model's weights)")
    return args.checkpoint or untrained_checkpoint(args.untrained_size, args.params,
                                                   tmp / "untrained")


def checkpoint_label(args: argparse.Namespace) -> str:
    """What the metrics say the model was (an untrained one named as the stand-in it is)."""
    return args.checkpoint or (
        f"UNTRAINED embedded {args.untrained_size} (random weights, built by the script: a "
        "throughput stand-in for a trained checkpoint of that size)")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("out", type=Path)
    add_model_arguments(ap)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 4, 8, 16])
    ap.add_argument("--n", type=int, default=16, help="inputs answered at each batch size")
    ap.add_argument("--repeats", type=int, default=3, help="runs per batch size (best kept)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    args = ap.parse_args(argv)
    import torch

    with tempfile.TemporaryDirectory() as tmp:
        checkpoint = model_checkpoint(args, Path(tmp), "bench_generate_batch")
        result = bench(checkpoint, args.adapter, args.batches, args.n, args.repeats,
                       args.device, args.threads, args.params)
    out = {"what": f"{args.n} answers through MLLMGenerator.generate_batch at each batch size "
                   "(best of the repeats); same_answers_as_first counts the answers equal to the "
                   "first batch size's; first_step_s, step_ms and constraint_ms: the means of the best "
                   "repeat's generations (module docstring)",
           "checkpoint": checkpoint_label(args),
           "adapter": args.adapter, "n": args.n,
           "repeats": args.repeats, "machine": platform.machine(), "torch": torch.__version__,
           "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
           **result}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    for r in result["rows"]:
        print(f"batch {r['batch_size']}: {r['answers_per_s']} answers/s, "
              f"{r['same_answers_as_first']}/{args.n} answers as the first; first step "
              f"{r['first_step_s']} s, then {r['step_ms']} ms a step "
              f"({r['constraint_ms']} ms of it the constraint)")


if __name__ == "__main__":
    main()
