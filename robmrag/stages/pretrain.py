"""The ``pretrain`` stage: the embedded MLLM learns images and words from the KB, never a pose.

1. The training data: the KB's simulation records of train instances
   (:func:`robmrag.generate.datasets.train_sim_records`) turned into object-naming and
   point-affordance questions (:func:`robmrag.generate.datasets.pretrain_examples`; the exact
   rules are in that module's docstring).
2. The model: a byte-level BPE tokenizer trained on the project's prompt/answer corpus plus the
   KB's instructions and object names, and a randomly initialised Qwen2-VL-class language
   model of ``pretrain.model_size`` with the vision tower ``pretrain.vision`` (default: the
   packaged ImageNet EfficientNet-Lite0, frozen, behind a new MLP projector, LLaVA-style;
   :func:`robmrag.generate.embedded.build_embedded`, :mod:`robmrag.generate.vision`).
3. :func:`robmrag.generate.train.pretrain` (every MLLM weight but a pretrained backbone; token
   cross-entropy of the answer), once per training seed (``base.train_seeds``), deterministically; each checkpoint is
   saved to ``<data_dir>/pretrain/seed<s>/model`` **without a pose head** (the model has never
   seen a pose; the ``finetune`` stage creates the head), loadable by
   :func:`robmrag.generate.mllm.load_mllm`.

Writes ``<data_dir>/pretrain/{data.json, seed<s>/{model/, log.csv, log.timings.csv}}``
(the step times in the sidecar DVC does not hash: :mod:`robmrag.volatile`),
``reports/metrics/pretrain.json`` (times, peak RSS, losses, data counts, a train-set probe, per
seed) and ``reports/figures/pretrain_loss.png``.

With ``generator.checkpoint`` set (a real, already pretrained Qwen2-VL-class checkpoint) the
stage trains nothing: it writes a note in ``<data_dir>/pretrain/SKIPPED.txt`` and metrics
saying so.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from robmrag.generate.train import peak_rss_mib
from robmrag.plotting import save_figure
from robmrag.progress import Progress

METRICS_PATH = Path("metrics/pretrain.json")
FIGURE_PATH = Path("figures/pretrain_loss.png")
#: Training examples the train-set probe answers greedily.
PROBE_EXAMPLES = 64


@dataclass
class PretrainResult:
    """What the stage produced.

    Attributes:
        log: One row per logged step (``step, loss, lr, seconds, ...``); empty when skipped.
        metrics: The metrics written to ``reports/metrics/pretrain.json``.
        model_dir: The checkpoint folder.
        figure_path: The loss-curve figure.
    """

    log: pd.DataFrame
    metrics: dict[str, Any]
    model_dir: Path
    figure_path: Path


def training_records(P: Any) -> tuple[Any, list[Any]]:
    """The KB and its train simulation records (no test instance, checked against the test set).

    Returns:
        ``(kb, records)``.
    """
    import robmrag.kb
    from robmrag.config import kb_dir, testset_dir
    from robmrag.generate.datasets import (
        episode_instance_keys,
        load_library_index,
        train_sim_records,
    )

    data = Path(P.base.data_dir)
    kb = robmrag.kb.load(kb_dir(P))
    eps_path = testset_dir(P) / "episodes.jsonl"
    test_keys: set[str] = set()
    if eps_path.is_file():
        test_keys = episode_instance_keys(
            [json.loads(x) for x in eps_path.read_text().splitlines() if x.strip()])
    recs = train_sim_records(kb, load_library_index(data), sorted(test_keys))
    if not recs:
        raise ValueError(f"{kb_dir(P)} holds no simulation record of a train instance: "
                         "build the KB first (dvc repro kb)")
    return kb, recs


def tokenizer_corpus(records: Sequence[Any], n_prompts: int, seed: int) -> list[str]:
    """The project's prompt/answer corpus plus the records' instructions and object names."""
    from robmrag.generate.embedded import default_corpus

    texts = default_corpus(n_prompts=n_prompts, seed=seed)
    texts += sorted({r.instruction for r in records} | {r.object_name for r in records})
    return texts


def probe_qa(bundle: Any, examples: Sequence[Any], n: int, seed: int) -> dict[str, Any]:
    """Greedy answers of ``n`` training questions: exact-match accuracy by kind (train fit).

    Args:
        bundle: The MLLM.
        examples: :class:`~robmrag.generate.train.QAExample` items.
        n: Questions asked (drawn without replacement).
        seed: Seed of the draw.

    Returns:
        ``{kind: {"n", "accuracy"}}`` plus a few ``samples`` (question tail, answer, output).
    """
    import torch

    from robmrag.generate.mllm import collate, encode_prompt, model_dtype, model_inputs

    rng = np.random.default_rng(seed)
    idx = rng.choice(len(examples), size=min(n, len(examples)), replace=False)
    tok = bundle.tokenizer
    hits: dict[str, list[bool]] = {}
    samples = []
    for i in idx:
        q = examples[int(i)]
        enc = encode_prompt(bundle.processor, q.question, q.images, bundle.image_side)
        batch = collate([enc], int(tok.pad_token_id), "left")
        with torch.inference_mode():
            out = bundle.model.generate(**model_inputs(batch, bundle.device,
                                                       model_dtype(bundle.model)),
                                        max_new_tokens=8, do_sample=False)
        text = tok.decode(out[0, batch["input_ids"].shape[1]:], skip_special_tokens=True)
        ok = text.strip().lower() == q.answer.strip().lower()
        hits.setdefault(q.kind, []).append(ok)
        if len(samples) < 6:
            samples.append({"question": q.question[-70:], "answer": q.answer,
                            "output": text.strip()})
    out_d: dict[str, Any] = {k: {"n": len(v), "accuracy": float(np.mean(v))}
                             for k, v in hits.items()}
    out_d["samples"] = samples
    return out_d


def loss_figure(logs: dict[int, pd.DataFrame], path: Path, title: str) -> Path:
    """The pretraining loss curve of every training seed (raw and a rolling mean)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=110)
    if logs:
        for i, (seed, log) in enumerate(sorted(logs.items())):
            c = f"C{i}"
            w = max(1, len(log) // 25)
            ax.plot(log.step, log.loss, lw=0.5, alpha=0.25, color=c)
            ax.plot(log.step, log.loss.rolling(w, min_periods=1).mean(), color=c,
                    label=f"seed {seed} (rolling mean of {w})")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "pretraining skipped", ha="center", va="center",
                transform=ax.transAxes)
    ax.set_xlabel("step")
    ax.set_ylabel("token cross-entropy (nats)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def _write_metrics(P: Any, metrics: dict[str, Any]) -> None:
    out_file = P.base.reports / METRICS_PATH
    out_file.parent.mkdir(parents=True, exist_ok=True)
    out_file.write_text(json.dumps(metrics, indent=2, sort_keys=True, default=str) + "\n")


def run_pretrain(P: Any) -> PretrainResult:
    """Build the embedded MLLM and pretrain it on the KB's naming and affordance questions, once
    per training seed (``base.train_seeds``; :mod:`robmrag.generate.checkpoints`).

    The questions are drawn once (from ``base.seed``); each seed gets its own tokenizer draw,
    initialisation, data order and dropout, trained deterministically
    (:func:`robmrag.generate.train.deterministic_training` with ``base.train_threads``).

    Args:
        P: The validated :class:`robmrag.config.Params`.

    Returns:
        The first seed's log, the metrics (the first seed's, ``seeds`` per seed and
        ``seed_summary`` across them), the first seed's checkpoint folder and the figure.
    """
    import torch

    from robmrag.generate.checkpoints import pretrain_dir, write_validation_split
    from robmrag.generate.datasets import (
        instance_key,
        pretrain_examples,
        pretrain_summary,
        validation_instances,
    )

    t_start = time.perf_counter()
    cfg = P.pretrain
    out = Path(P.base.data_dir) / "pretrain"
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    kb, all_recs = training_records(P)
    held = validation_instances(all_recs, cfg.validation_instances_per_category, P.base.seed)
    write_validation_split(P, held, {
        "per_category": cfg.validation_instances_per_category, "seed": P.base.seed,
        "rule": "robmrag.generate.datasets.validation_instances"})
    recs = [r for r in all_recs if instance_key(r) not in set(held)]
    if P.generator.checkpoint is not None:
        (out / "SKIPPED.txt").write_text(
            f"generator.checkpoint = {P.generator.checkpoint}: a pretrained checkpoint is used "
            "as is; the embedded model was not built.\n")
        metrics = {"skipped": True, "checkpoint": P.generator.checkpoint,
                   "profile": P.base.profile}
        _write_metrics(P, metrics)
        fig = loss_figure({}, P.base.reports / FIGURE_PATH, "pretrain: skipped")
        return PretrainResult(pd.DataFrame(), metrics, Path(P.generator.checkpoint), fig)

    data_seed = P.base.seed * 1000 + cfg.seed
    t0 = time.perf_counter()
    examples = pretrain_examples(kb, recs, cfg, seed=data_seed)
    summary = pretrain_summary(examples)
    t_data = time.perf_counter() - t0
    print(f"pretrain: {summary['n_examples']} questions from {len(recs)} train sim records "
          f"({summary}) in {t_data:.1f}s; {len(held)} train instances held out for validation "
          f"({len(all_recs) - len(recs)} records); training seeds {list(P.base.train_seeds)}",
          flush=True)
    (out / "data.json").write_text(json.dumps({
        **summary, "records": [r.record_id for r in recs], "validation_instances": held,
        "rules": "robmrag.generate.datasets (module docstring)",
    }, indent=1) + "\n")
    per_seed: dict[str, dict[str, Any]] = {}
    logs: dict[int, pd.DataFrame] = {}
    for s in P.base.train_seeds:
        m, log = _pretrain_seed(P, int(s), examples, recs, summary, pretrain_dir(P, int(s)))
        per_seed[str(s)] = m
        logs[int(s)] = log
    first = per_seed[str(P.base.train_seeds[0])]
    finals = [m["loss_final_mean_last10pct"] for m in per_seed.values()]
    metrics = {
        **first, "seeds": per_seed,
        "validation": {"instances": held, "n_instances": len(held),
                       "n_records": len(all_recs) - len(recs)},
        "seed_summary": {"train_seeds": list(P.base.train_seeds),
                         "loss_final_mean_last10pct": {"mean": float(np.mean(finals)),
                                                       "min": float(min(finals)),
                                                       "max": float(max(finals))}},
        "seconds": {**first["seconds"], "data": round(t_data, 2),
                    "total": round(time.perf_counter() - t_start, 2)},
        "torch_threads": torch.get_num_threads(),
    }
    _write_metrics(P, metrics)
    fig = loss_figure(logs, P.base.reports / FIGURE_PATH,
                      f"pretrain ({cfg.model_size}, {summary['n_examples']} questions, "
                      f"{cfg.steps} steps x {cfg.batch_size}, seeds {list(P.base.train_seeds)})")
    print(f"pretrain: done in {metrics['seconds']['total']:.0f}s, final loss over seeds "
          f"{min(finals):.3f} .. {max(finals):.3f}, peak RSS {peak_rss_mib():.0f} MiB",
          flush=True)
    return PretrainResult(logs[int(P.base.train_seeds[0])], metrics,
                          pretrain_dir(P, int(P.base.train_seeds[0])) / "model", fig)


def _pretrain_seed(P: Any, seed: int, examples: Sequence[Any], recs: Sequence[Any],
                   summary: dict[str, Any], out: Path) -> tuple[dict[str, Any], pd.DataFrame]:
    """Build and pretrain the model of one training seed into ``out``; its metrics and log."""
    from robmrag.generate.embedded import build_embedded, count_parameters
    from robmrag.generate.mllm import resolve_device
    from robmrag.generate.train import deterministic_training, pretrain

    cfg = dataclasses.replace(P.pretrain, seed=seed)
    model_dir = out / "model"
    model_dir.mkdir(parents=True)
    t0 = time.perf_counter()
    with deterministic_training(seed, P.base.train_threads):
        bundle = build_embedded(None, size=cfg.model_size, image_side=cfg.image_side,
                                corpus_texts=tokenizer_corpus(recs, cfg.corpus_prompts, seed),
                                vocab_size=cfg.vocab_size, seed=seed, vision=cfg.vision)
        bundle.pose_head = None  # the pretrained model has never seen a pose: no head
        dev = resolve_device(P.generator.device)
        bundle.model = bundle.model.to(dev)
        t_build = time.perf_counter() - t0
        n_params = count_parameters(bundle.model)
        print(f"pretrain[seed {seed}]: embedded model {cfg.model_size} ({n_params:,} parameters, "
              f"{len(bundle.tokenizer)} tokens, {cfg.image_side}px images) on {dev}, "
              f"{P.base.train_threads} torch threads", flush=True)
        prog = Progress(cfg.steps, f"pretrain steps (seed {seed})", interval=15.0, unit="step")
        t0 = time.perf_counter()
        rows = pretrain(bundle, examples, cfg, log_csv=out / "log.csv",
                        on_step=lambda s, r: prog.update(extra=f"loss {r['loss']:.3f}"))
        t_train = time.perf_counter() - t0
    t0 = time.perf_counter()
    probe = probe_qa(bundle, examples, PROBE_EXAMPLES, seed)
    t_probe = time.perf_counter() - t0
    bundle.meta = {**bundle.meta, "pretrain": {**bundle.meta.get("pretrain", {}), **summary,
                                                "base_seed": P.base.seed, "train_seed": seed}}
    bundle.save(model_dir)
    log = pd.DataFrame(rows)
    tail = log.loss.iloc[-max(1, len(log) // 10):]
    metrics = {
        "skipped": False,
        "profile": P.base.profile,
        "train_seed": seed,
        "model": {"size": cfg.model_size, "parameters": n_params,
                  "trainable_parameters": count_parameters(bundle.model, trainable_only=True),
                  "vision": cfg.vision, "image_side": cfg.image_side,
                  "vocab": len(bundle.tokenizer), "device": str(dev)},
        "data": {**summary, "n_records": len(recs)},
        "steps": cfg.steps, "batch_size": cfg.batch_size,
        "loss_first": float(log.loss.iloc[0]), "loss_final": float(log.loss.iloc[-1]),
        "loss_final_mean_last10pct": float(tail.mean()),
        "train_probe": probe,
        "seconds": {"build": round(t_build, 2), "train": round(t_train, 2),
                    "probe": round(t_probe, 2)},
        "seconds_per_step": round(t_train / cfg.steps, 4),
        "peak_rss_mib": round(peak_rss_mib(), 1),
        "torch_threads": P.base.train_threads,
        "config": dataclasses.asdict(cfg),
    }
    print(f"pretrain[seed {seed}]: loss {metrics['loss_first']:.3f} -> "
          f"{metrics['loss_final_mean_last10pct']:.3f} in {t_train:.0f}s", flush=True)
    return metrics, log
