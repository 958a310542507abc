"""The ``finetune`` stage: LoRA fine-tuning of the pretrained MLLM with ``L = L_MLM + L_pose``.

1. The training data: for every train simulation record of the KB as the target (but those of
   the held-out validation instances), its ``references_per_target`` best retrieved references
   of the same object name from another training instance, drawn and prompted as at
   test time (:func:`robmrag.generate.datasets.finetune_examples`; the exact rules, including the
   skipped refinement, are in that module's docstring).
2. The model: the pretrained model of each training seed (``<data_dir>/pretrain/seed<s>/model``,
   or ``generator.checkpoint``), LoRA adapters on ``finetune.target_modules`` and a new pose
   head; only these train (:func:`robmrag.generate.train.finetune_lora`), once per seed of
   ``base.train_seeds``, deterministically.
3. Each adapter and pose head is saved to ``<data_dir>/finetune/seed<s>/adapter``
   (:func:`robmrag.generate.train.save_finetuned`), loaded by ``load_mllm(<pretrained model>,
   adapter=<adapter>)`` (:mod:`robmrag.generate.checkpoints` resolves both).
4. Validation (:func:`validate_finetuned`, :mod:`robmrag.generate.validation`): the records of
   the train instances the pretrain stage held out of both trainings, each with its best
   reference of a training instance, answered by every seed's MLLM (parsed answer and pose
   head), the transfer generator and the copied reference; contact error and simulated success
   (each action replayed in its record's episode), the MLLM paired against the transfer
   generator.

Writes ``<data_dir>/finetune/{references.jsonl, validation.jsonl, seed<s>/{adapter/, log.csv}}``
(step times in ``log.timings.csv``: :mod:`robmrag.volatile`),
``reports/metrics/finetune.json`` (times, peak RSS, final losses, sample counts, a train-set
probe, per seed; ``validation``), ``reports/figures/finetune_losses.png`` (the first seed's
pretraining curve, ``L_MLM`` and ``L_pose`` with its two terms) and
``reports/figures/finetune_validation.png``.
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
from robmrag.stages.pretrain import training_records
from robmrag.volatile import read_log_csv

METRICS_PATH = Path("metrics/finetune.json")
FIGURE_PATH = Path("figures/finetune_losses.png")
VALIDATION_FIGURE = Path("figures/finetune_validation.png")
#: Training samples the train-set probe answers greedily.
PROBE_SAMPLES = 16


@dataclass
class FinetuneResult:
    """What the stage produced.

    Attributes:
        log: One row per logged step (``loss, loss_mlm, loss_pose, loss_point, loss_dir, ...``).
        metrics: The metrics written to ``reports/metrics/finetune.json``.
        adapter_dir: The adapter folder.
        figure_path: The training-curve figure.
        validation_figure: The held-out validation figure (contact error, simulated success).
    """

    log: pd.DataFrame
    metrics: dict[str, Any]
    adapter_dir: Path
    figure_path: Path
    validation_figure: Path


def probe_pose(bundle: Any, P: Any, examples: Sequence[Any], n: int) -> dict[str, Any]:
    """Greedy answers on ``n`` training samples: parse rate and contact errors (train fit).

    Errors are Euclidean in normalised ``(row, col)`` units (1 = the image side), for the parsed
    answer, the pose head and, as a baseline, copying the reference contact.
    """
    from robmrag.generate.mllm import MLLMGenerator

    gen = MLLMGenerator(dataclasses.replace(P.generator, checkpoint=None, adapter=None),
                        bundle=bundle)
    sel = list(examples[: min(n, len(examples))])
    res = gen.generate_batch([ex.input for ex in sel])
    parsed, head, copy, samples = [], [], [], []
    for ex, r in zip(sel, res, strict=True):
        h, w = ex.input.size
        t = np.array([ex.target.contact_px[0] / h, ex.target.contact_px[1] / w])
        if r.parse.ok and r.action is not None:
            parsed.append(float(np.linalg.norm(np.array([r.action.contact_px[0] / h,
                                                         r.action.contact_px[1] / w]) - t)))
        if r.head_action is not None:
            head.append(float(np.linalg.norm(np.array([r.head_action.contact_px[0] / h,
                                                       r.head_action.contact_px[1] / w]) - t)))
        if ex.input.reference_contact is not None:
            copy.append(float(np.linalg.norm(np.array(ex.input.reference_contact) - t)))
        if len(samples) < 4:
            samples.append({"output": r.text, "target": [round(float(x), 3) for x in t]})

    def mean(v: list[float]) -> float | None:
        return float(np.mean(v)) if v else None

    return {"n": len(sel), "parse_rate": len(parsed) / max(len(sel), 1),
            "contact_err_answer": mean(parsed), "contact_err_pose_head": mean(head),
            "contact_err_copy_reference": mean(copy), "samples": samples}


def losses_figure(log: pd.DataFrame, pre_log: pd.DataFrame | None, batch_size: int,
                  path: Path, noref_log: pd.DataFrame | None = None) -> Path:
    """Pretraining loss, ``L_MLM`` and ``L_pose`` (``lambda1 L_point + lambda2 L_dir``) curves;
    ``noref_log``: the ManipLLM-style adapter's (no reference in the prompt), dashed.

    ``L_pose`` is plotted on the steps that had a plain (not masked-number) sample only (it is
    0 by definition on the others).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13.5, 3.8), dpi=110)

    def curve(ax: Any, x: pd.Series, y: pd.Series, color: str, label: str, raw: bool = True,
              style: str = "-") -> None:
        w = max(1, len(y) // 25)
        if raw:
            ax.plot(x, y, lw=0.6, alpha=0.35, color=color)
        ax.plot(x, y.rolling(w, min_periods=1).mean(), style, color=color, lw=1.6,
                label=f"{label} (mean {w})")

    ax = axes[0]
    if pre_log is not None and len(pre_log):
        curve(ax, pre_log.step, pre_log.loss, "tab:gray", "pretrain CE")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no pretraining log", ha="center", va="center", transform=ax.transAxes)
    ax.set_title("1. generic pretraining (naming, affordance)", fontsize=9)
    ax.set_ylabel("nats")
    ax = axes[1]
    curve(ax, log.step, log.loss_mlm, "tab:blue", "L_MLM")
    has_noref = noref_log is not None and len(noref_log) > 0
    if has_noref:
        curve(ax, noref_log.step, noref_log.loss_mlm, "tab:cyan", "L_MLM, no reference",
              raw=False, style="--")
    ax.set_yscale("log")
    ax.set_title("2. LoRA fine-tuning: L_MLM (weighted answer CE)", fontsize=9)
    ax.legend(fontsize=8)
    ax = axes[2]
    plain = log[log.n_mlm < batch_size]
    curve(ax, plain.step, plain.loss_point, "tab:orange", "L_point")
    curve(ax, plain.step, plain.loss_dir, "tab:purple", "L_dir", raw=False, style=":")
    curve(ax, plain.step, plain.loss_pose, "tab:red", "L_pose")
    if has_noref:
        p2 = noref_log[noref_log.n_mlm < batch_size]
        curve(ax, p2.step, p2.loss_pose, "tab:brown", "L_pose, no reference (ManipLLM-style)",
              raw=False, style="--")
    ax.set_yscale("log")
    ax.set_title("2. LoRA: L_pose = l1 L_point + l2 L_dir (L_dir under L_pose)", fontsize=9)
    ax.legend(fontsize=8)
    for ax in axes:
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    return save_figure(fig, path)


def run_finetune(P: Any) -> FinetuneResult:
    """LoRA fine-tune the pretrained MLLM on the KB's pose samples, once per training seed
    (each from that seed's pretrained model); save each adapter + pose head.

    The samples (each train target's retrieved reference) are built once; every seed trains
    deterministically (:func:`robmrag.generate.train.deterministic_training`) into
    ``<data_dir>/finetune/seed<s>/adapter`` (:mod:`robmrag.generate.checkpoints`).

    Args:
        P: The validated :class:`robmrag.config.Params`.

    Returns:
        The first seed's log, the metrics (the first seed's, ``seeds`` per seed and
        ``seed_summary``), the first seed's adapter folder and the figure.
    """
    import torch

    from robmrag.generate.checkpoints import finetune_dir, pretrain_dir, validation_split
    from robmrag.generate.config import FinetuneConfig
    from robmrag.generate.datasets import (
        finetune_examples,
        instance_key,
        no_reference_examples,
    )

    t_start = time.perf_counter()
    cfg: FinetuneConfig = P.finetune
    data = Path(P.base.data_dir)
    out = data / "finetune"
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)

    kb, recs = training_records(P)
    held = validation_split(P)
    train_recs = [r for r in recs if instance_key(r) not in set(held)]
    t0 = time.perf_counter()
    prog = Progress(len(train_recs), "finetune samples (targets)", interval=15.0, unit="target")
    fd = finetune_examples(kb, recs, P.retrieval, cfg, progress=prog, held_out=held)
    t_data = time.perf_counter() - t0
    summary = fd.summary()
    if not fd.examples:
        raise ValueError(f"no fine-tuning sample: no train sim record of {data / 'kb'} has a "
                         "record of another instance with its object name (set "
                         "finetune.same_instance_fallback for a one-instance KB)")
    with (out / "references.jsonl").open("w") as f:
        for p in fd.picks:
            f.write(json.dumps(dataclasses.asdict(p)) + "\n")
    print(f"finetune: {summary['n_examples']} samples from {len(train_recs)} train sim records "
          f"({summary}) in {t_data:.1f}s; {len(held)} instances held out for validation; "
          f"training seeds {list(P.base.train_seeds)}", flush=True)
    per_seed: dict[str, dict[str, Any]] = {}
    logs: dict[int, pd.DataFrame] = {}
    noref_logs: dict[int, pd.DataFrame] = {}
    noref = no_reference_examples(kb, train_recs) if cfg.no_reference_steps else []
    for s in P.base.train_seeds:
        m, log = _finetune_seed(P, int(s), fd.examples, train_recs, summary,
                                finetune_dir(P, int(s)))
        if noref:
            ncfg = dataclasses.replace(P.finetune, steps=cfg.no_reference_steps)
            nm, noref_logs[int(s)] = _finetune_seed(
                dataclasses.replace(P, finetune=ncfg), int(s), noref, recs,
                {"n_examples": len(noref), "reference": "none"}, finetune_dir(P, int(s)),
                "adapter_noref")
            m["no_reference"] = {k: nm[k] for k in ("loss_mlm_final_mean_last10pct",
                                                    "loss_pose_final_mean_last10pct",
                                                    "seconds", "steps", "adapter")}
        per_seed[str(s)] = m
        logs[int(s)] = log
    s0 = int(P.base.train_seeds[0])
    first = per_seed[str(s0)]

    def spread(key: str) -> dict[str, float] | None:
        v = [m[key] for m in per_seed.values() if m.get(key) is not None]
        return {"mean": float(np.mean(v)), "min": float(min(v)), "max": float(max(v))} if v \
            else None

    t0 = time.perf_counter()
    validation = validate_finetuned(P, kb, recs, held, out / "validation.jsonl")
    validation["seconds"] = round(time.perf_counter() - t0, 2)
    metrics = {
        **first, "seeds": per_seed, "validation": validation,
        "seed_summary": {"train_seeds": list(P.base.train_seeds),
                         **{k: spread(k) for k in ("loss_mlm_final_mean_last10pct",
                                                   "loss_pose_final_mean_last10pct")}},
        "seconds": {**first["seconds"], "data": round(t_data, 2),
                    "total": round(time.perf_counter() - t_start, 2)},
        "torch_threads": torch.get_num_threads(),
    }
    out_file = P.base.reports / METRICS_PATH
    out_file.parent.mkdir(parents=True, exist_ok=True)
    out_file.write_text(json.dumps(metrics, indent=2, sort_keys=True, default=str) + "\n")
    pre_csv = pretrain_dir(P, s0) / "log.csv"
    pre_log = read_log_csv(pre_csv) if pre_csv.is_file() else None
    fig = losses_figure(logs[s0], pre_log, cfg.batch_size, P.base.reports / FIGURE_PATH,
                        noref_logs.get(s0))
    vfig = validation_figure(validation, P.rollout.deltas, P.base.reports / VALIDATION_FIGURE)
    print(f"finetune: done in {metrics['seconds']['total']:.0f}s; final L_pose over seeds "
          f"{metrics['seed_summary']['loss_pose_final_mean_last10pct']}", flush=True)
    return FinetuneResult(logs[s0], metrics, finetune_dir(P, s0) / "adapter", fig, vfig)


def validate_finetuned(P: Any, kb: Any, recs: Sequence[Any], held: Sequence[str],
                       rows_path: Path) -> dict[str, Any]:
    """Each seed's fine-tuned MLLM against the transfer generator (and the copied reference)
    on the held-out instances' records (:mod:`robmrag.generate.validation`).

    Rows go to ``rows_path`` as they are produced and, once all are in, are rewritten there in
    task order; returns the summary (``n_episodes`` 0 when nothing was held out).
    """
    from robmrag.encoders import build_from_config
    from robmrag.generate import validation as V
    from robmrag.generate.checkpoints import adapter, base_checkpoint
    from robmrag.generate.mllm import MLLMGenerator, load_mllm
    from robmrag.runlog import json_default

    cases = V.validation_cases(kb, recs, P.retrieval, P.finetune, held)
    if not cases:
        return {"n_episodes": 0, "held_out_instances": list(held),
                "note": "no held-out instance (pretrain.validation_instances_per_category 0, "
                        "or too few train instances per category)"}
    dense = build_from_config("dense", P.encoders.as_dict()["dense"])
    tasks = V.replay_tasks(cases, V.transfer_actions(kb, cases, dense), "transfer", None)
    tasks += V.replay_tasks(cases, [V.copy_reference_action(c.input) for c in cases],
                            "copy_reference", None)
    answers: dict[str, list[str]] = {}
    for s in P.base.train_seeds:
        s = int(s)
        bundle = load_mllm(base_checkpoint(P, s, "validation"), adapter(P, s, "validation"),
                           device=P.generator.device, dtype=P.generator.dtype,
                           attn_implementation=P.generator.attn_implementation)
        gen = MLLMGenerator(dataclasses.replace(P.generator, checkpoint=None, adapter=None),
                            bundle=bundle)
        ans, head, texts = V.mllm_actions(gen, cases)
        answers[str(s)] = texts[:4]
        tasks += V.replay_tasks(cases, ans, "mllm", s) + V.replay_tasks(cases, head,
                                                                         "mllm_head", s)
    with rows_path.open("w") as f:
        def write(row: dict[str, Any]) -> None:
            f.write(json.dumps(row, default=json_default) + "\n")
            f.flush()

        rows = V.replay(P, tasks, P.base.workers, on_row=write)
    # written as they came (a crash keeps them); rewritten in task order, so that the same
    # results are the same bytes whatever order the workers finished in
    tmp = rows_path.with_name(rows_path.name + ".tmp")
    tmp.write_text("".join(json.dumps(r, default=json_default) + "\n" for r in rows))
    tmp.replace(rows_path)
    summary = V.summarize(pd.DataFrame(rows), P.rollout.deltas)
    print("finetune: validation on " + f"{summary['n_episodes']} held-out episodes: " + ", ".join(
        f"{g} contact err {v['contact_err_mean']:.3f} success@{min(P.rollout.deltas):g} "
        f"{v[f'success@{min(P.rollout.deltas):g}']['rate']:.2f}"
        for g, v in summary["generators"].items() if v["contact_err_mean"] is not None),
        flush=True)
    return {**summary, "held_out_instances": list(held), "answers": answers,
            "rows": str(rows_path)}


def validation_figure(validation: dict[str, Any], deltas: Sequence[float], path: Path) -> Path:
    """Contact error and simulated success of each generator on the held-out episodes (the
    MLLM's bars: each training seed's, the untrained generators' once), with intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), dpi=110)
    n = validation.get("n_episodes", 0)
    if not n:
        for ax in axes:
            ax.text(0.5, 0.5, "no held-out validation instance", ha="center", va="center",
                    transform=ax.transAxes)
        return save_figure(fig, path)
    bars: list[tuple[str, dict[str, Any]]] = []
    for g in ("transfer", "copy_reference"):
        if g in validation["generators"]:
            bars.append((g, validation["generators"][g]))
    for s, per in validation["per_seed"].items():
        for g in ("mllm", "mllm_head"):
            if g in per:
                bars.append((f"{g}\nseed {s}", per[g]))
    x = np.arange(len(bars))
    colors = ["tab:green" if "transfer" in b else "tab:gray" if "copy" in b else
              "tab:blue" if "head" not in b else "tab:purple" for b, _ in bars]
    err = [v["contact_err_mean"] if v["contact_err_mean"] is not None else np.nan
           for _, v in bars]
    axes[0].bar(x, err, color=colors)
    axes[0].set_ylabel("contact error (image side)")
    d = f"{min(deltas):g}"
    rate = np.array([100 * v[f"success@{d}"]["rate"] for _, v in bars])
    lo = np.array([100 * v[f"success@{d}"]["lo"] for _, v in bars])
    hi = np.array([100 * v[f"success@{d}"]["hi"] for _, v in bars])
    axes[1].bar(x, rate, color=colors, yerr=[rate - lo, hi - rate], capsize=3)
    axes[1].set_ylabel(f"simulated success @ delta {d} (%)")
    for ax in axes:
        ax.set_xticks(x, [b for b, _ in bars], fontsize=7)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"validation: {n} held-out train-instance episodes "
                 f"({len(validation.get('held_out_instances', []))} instances), 95% intervals "
                 "clustered by instance", fontsize=9)
    return save_figure(fig, path)


def _finetune_seed(P: Any, seed: int, examples: Sequence[Any], recs: Sequence[Any],
                   summary: dict[str, Any], out: Path, adapter_name: str = "adapter"
                   ) -> tuple[dict[str, Any], pd.DataFrame]:
    """LoRA fine-tune the pretrained model of one training seed on ``examples`` into
    ``out/<adapter_name>``."""
    from robmrag.generate.checkpoints import base_checkpoint
    from robmrag.generate.embedded import count_parameters
    from robmrag.generate.mllm import load_mllm
    from robmrag.generate.train import deterministic_training, finetune_lora, save_finetuned

    cfg = dataclasses.replace(P.finetune, seed=seed)
    out.mkdir(parents=True, exist_ok=True)
    adapter_dir = out / adapter_name
    log_name = "log.csv" if adapter_name == "adapter" else f"log_{adapter_name}.csv"
    ckpt = base_checkpoint(P, seed, "finetune")
    t0 = time.perf_counter()
    with deterministic_training(seed, P.base.train_threads):
        bundle = load_mllm(ckpt, device=P.generator.device, dtype=P.generator.dtype,
                           attn_implementation=P.generator.attn_implementation)
        t_load = time.perf_counter() - t0
        prog = Progress(cfg.steps, f"finetune steps (seed {seed})", interval=15.0, unit="step")
        t0 = time.perf_counter()
        rows = finetune_lora(
            bundle, examples, cfg, log_csv=out / log_name,
            on_step=lambda s, r: prog.update(
                extra=f"L_MLM {r['loss_mlm']:.3f} L_pose {r['loss_pose']:.3f}"))
        t_train = time.perf_counter() - t0
    save_finetuned(bundle, adapter_dir)
    assert bundle.pose_head is not None
    n_train = (count_parameters(bundle.model, trainable_only=True)
               + count_parameters(bundle.pose_head, trainable_only=True))
    n_all = count_parameters(bundle.model)
    t0 = time.perf_counter()
    probe = probe_pose(bundle, P, examples, PROBE_SAMPLES)
    t_probe = time.perf_counter() - t0
    log = pd.DataFrame(rows)
    k = max(1, len(log) // 10)
    plain = log[log.n_mlm < cfg.batch_size]

    def tail(col: str) -> float | None:
        return float(plain[col].iloc[-max(1, len(plain) // 10):].mean()) if len(plain) else None

    metrics = {
        "profile": P.base.profile,
        "train_seed": seed,
        "checkpoint": str(ckpt),
        "adapter": str(adapter_dir),
        "data": {**summary, "n_records": len(recs)},
        "parameters": n_all, "trainable_parameters": n_train,
        "target_modules": list(cfg.target_modules),
        "steps": cfg.steps, "batch_size": cfg.batch_size,
        "loss_final": float(log.loss.iloc[-1]),
        "loss_mlm_first": float(log.loss_mlm.iloc[0]),
        "loss_mlm_final_mean_last10pct": float(log.loss_mlm.iloc[-k:].mean()),
        "loss_pose_first": float(plain.loss_pose.iloc[0]) if len(plain) else None,
        "loss_pose_final_mean_last10pct": tail("loss_pose"),
        "loss_point_final_mean_last10pct": tail("loss_point"),
        "loss_dir_final_mean_last10pct": tail("loss_dir"),
        "train_probe": probe,
        "seconds": {"load": round(t_load, 2), "train": round(t_train, 2),
                    "probe": round(t_probe, 2)},
        "seconds_per_step": round(t_train / cfg.steps, 4),
        "peak_rss_mib": round(peak_rss_mib(), 1),
        "torch_threads": P.base.train_threads,
        "config": dataclasses.asdict(cfg),
    }
    print(f"finetune[seed {seed}]: L_MLM {metrics['loss_mlm_first']:.3f} -> "
          f"{metrics['loss_mlm_final_mean_last10pct']:.3f}, L_pose {metrics['loss_pose_first']} "
          f"-> {metrics['loss_pose_final_mean_last10pct']} in {t_train:.0f}s", flush=True)
    return metrics, log
