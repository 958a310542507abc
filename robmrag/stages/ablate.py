"""The ``ablate@<item>`` stages: Table 2's rows and the top-n / K sweeps, one item each.

An item (``ablate.items``, see :mod:`robmrag.evaluate.ablate_config`) becomes a
:class:`~robmrag.evaluate.method.MethodSpec` (retrieval switches, ``top_n``, ``refine_k``,
generator), runs over a fixed, seeded subset of the test episodes (seen and unseen for the
component and backbone rows, seen only for the sweeps) through
:func:`robmrag.evaluate.runner.evaluate` (one row per episode, resumable), and writes

- ``data/ablate/<item>/rows.jsonl``: the rows (behind the runner's fingerprint header);
- ``data/ablate/<item>/summary.json``: what ran (item, spec, setting, split, subset, effective
  ``top_n`` / ``k``, backends) or why it was skipped; the ``report`` stage reads these two files;
- ``reports/metrics/ablate_<item>.json``: the summary plus :func:`robmrag.evaluate.metrics.summarize`.

An item of a trained generator (the embedded MLLM, pre-trained or fine-tuned) runs once per
training seed (``base.train_seeds``) into ``data/ablate/<item>/seed<s>/rows.jsonl``. An item whose
method is exactly one of Table 1's (``components-full``, ``backbones-transfer`` and the sweep
points at the pipeline's own top-n and K are the zero-shot method; ``backbones-mllm_lora`` is
All's) takes those rows of its subset from ``data/evaluate/<setting>`` instead of running the
same episodes again (:func:`reuse_rows`; the summary says so).

An item whose model is missing (no pretrained model, no adapter, no Qwen2-VL checkpoint given) is
**skipped with a recorded reason**: an empty rows file, ``skipped`` in the summary.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from robmrag.config import testset_dir
from robmrag.evaluate.ablate_config import AblateItem, parse_item
from robmrag.evaluate.method import MethodSpec
from robmrag.evaluate.metrics import pooled, summarize
from robmrag.evaluate.runner import evaluate, load_episodes

#: Table 2's retrieval switches of each component row (overrides of the ``retrieval`` section)
#: and its ``refine_k`` (``None``: ``refine.k``).
COMPONENT_SPECS: dict[str, tuple[dict[str, Any], int | None]] = {
    "no_retrieval": ({"enabled": False}, 0),
    "text_cos": ({"use_imd": False}, 0),
    "text_imd": ({"use_cosine": False}, 0),
    "text_cos_imd": ({}, 0),
    "full": ({}, None),
}


@dataclass(frozen=True)
class Plan:
    """What one item runs.

    Attributes:
        item: The parsed item.
        spec: The method (``None`` when skipped).
        setting: ``zero_shot`` or ``all`` (a fine-tuned generator).
        split: ``None`` (seen and unseen) or ``seen`` (the sweeps).
        episodes_per_category: The subset size (``None``: every episode).
        skipped: Why the item cannot run here, or ``None``.
    """

    item: AblateItem
    spec: MethodSpec | None
    setting: str
    split: str | None
    episodes_per_category: int | None
    skipped: str | None = None
    seeds: tuple[int | None, ...] = (None,)
    specs: tuple[MethodSpec | None, ...] = ()


@dataclass
class AblateResult:
    """What the stage produced.

    Attributes:
        summary: The item's summary (what ran, or why not).
        rows: One row per episode (empty when skipped).
        pooled: Seen / unseen / all pooled ASR at the smallest delta (empty when skipped).
        metrics_path: The metrics JSON.
    """

    summary: dict
    rows: pd.DataFrame
    pooled: pd.DataFrame
    metrics_path: Path


def backbone_spec(P: Any, backbone: str, name: str, retrieval: dict[str, Any] | None = None,
                  refine_k: int | None = None, seed: int | None = None
                  ) -> tuple[MethodSpec | None, str, str | None]:
    """The method of a generator backbone (of training seed ``seed`` for a trained one).

    Args:
        P: The validated params.
        backbone: A generator of :mod:`robmrag.generate.registry`.
        name: The method's row label.
        retrieval: Overrides of the ``retrieval`` section.
        refine_k: Overrides ``refine.k``.
        seed: The training seed (default the first of ``base.train_seeds``).

    Returns:
        ``(spec, setting, skipped)``: the spec (``None`` when it cannot run here), the setting
        label (``zero_shot`` or ``all``) and the reason it was skipped (or ``None``).
    """
    from robmrag.generate.registry import GeneratorUnavailable, pose_generator

    entry = pose_generator(backbone)
    s = int(P.base.train_seeds[0] if seed is None else seed)
    try:
        r = entry.resolve(P, s, name)
    except GeneratorUnavailable as e:
        return None, "all" if entry.fine_tuned else "zero_shot", str(e)
    return (MethodSpec(name, backbone, dict(retrieval or {}), refine_k, checkpoint=r.checkpoint,
                       adapter=r.adapter), r.setting, None)


def plan_item(P: Any, name: str) -> Plan:
    """The method (one per training seed for a trained generator), setting, split and subset of
    item ``name``."""
    it = parse_item(name)
    A = P.ablate
    label = f"ablate-{it.name}"
    retrieval: dict[str, Any] = {}
    k: int | None = None
    split, per_cat = None, A.episodes_per_category
    if it.group == "components" and it.value == "no_retrieval":
        # w/o retrieval: the ManipLLM-style baseline (the MLLM fine-tuned with no reference)
        seeds_nr = tuple(int(s) for s in P.base.train_seeds)
        specs_nr = tuple(MethodSpec(label, method="manipllm", seed=s) for s in seeds_nr)
        from robmrag.generate.checkpoints import finetune_dir

        missing = [s for s in seeds_nr
                   if not (finetune_dir(P, s) / "adapter_noref" / "adapter_config.json").is_file()]
        skipped = (f"no ManipLLM-style adapter of training seeds {missing} (set "
                   "finetune.no_reference_steps > 0 and run the finetune stage)") if missing else None
        return Plan(it, None if skipped else specs_nr[0], "all", None, A.episodes_per_category,
                    skipped, seeds_nr, () if skipped else specs_nr)
    if it.group == "components":
        retrieval, k = COMPONENT_SPECS[str(it.value)]
        bb = A.components_backbone
    elif it.group == "backbones":
        bb = str(it.value)
    else:
        bb, split, per_cat = A.sweep_backbone, "seen", A.sweep_episodes_per_category
        if it.group == "top_n":
            retrieval = {"top_n": it.value}
        else:
            n_off = len(P.refine.offsets)
            if int(it.value) > n_off:
                raise ValueError(f"ablate item {name}: K={it.value} but refine.offsets lists "
                                 f"only {n_off} offsets")
            k = int(it.value)
    from robmrag.generate.registry import pose_generator

    seeds: tuple[int | None, ...] = (tuple(int(s) for s in P.base.train_seeds)
                                     if pose_generator(bb).per_seed(P) else (None,))
    made = [backbone_spec(P, bb, label, retrieval, k, s) for s in seeds]
    skipped = next((m[2] for m in made if m[2]), None)
    specs = tuple(m[0] for m in made)
    return Plan(it, None if skipped else specs[0], made[0][1], split, per_cat, skipped, seeds,
                () if skipped else specs)


def subset_episodes(episodes: list[dict], per_category: int | None, seed: int,
                    categories: tuple[str, ...] = ()) -> list[dict]:
    """A fixed, seeded subset: ``per_category`` episodes of each category (all when ``None``).

    Each category draws from its own generator (seeded by ``seed`` and the category name), so
    one category's episodes do not change another's draw. The result is in the RobMRAG category
    order, episodes sorted by id.
    """
    from robmrag.assets.categories import category_names

    keep = set(categories) if categories else None
    out: list[dict] = []
    for cat in category_names():
        if keep is not None and cat not in keep:
            continue
        eps = sorted((e for e in episodes if e["category"] == cat), key=lambda e: e["episode_id"])
        if per_category is not None and len(eps) > per_category:
            rng = np.random.default_rng([seed, zlib.crc32(cat.encode())])
            idx = sorted(rng.choice(len(eps), size=per_category, replace=False).tolist())
            eps = [eps[i] for i in idx]
        out.extend(eps)
    return out


def model_hash(spec: MethodSpec | None) -> str:
    """Content hash of the spec's checkpoint and adapter folders ('' for the transfer generator).

    Part of the rows' fingerprint, so that a re-trained model re-runs its items instead of
    resuming from rows of the old one.
    """
    if spec is None:
        return ""
    h = hashlib.sha256()
    for folder in (spec.checkpoint, spec.adapter):
        if not folder:
            continue
        root = Path(folder)
        for f in sorted(p for p in root.rglob("*") if p.is_file()):
            h.update(str(f.relative_to(root)).encode())
            h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()[:16]


def effective_values(P: Any, spec: MethodSpec | None) -> dict[str, Any]:
    """The ``top_n``, ``k`` and retrieval switches an item actually runs with."""
    rcfg = P.retrieval
    if spec is not None and spec.retrieval:
        rcfg = dataclasses.replace(rcfg, **spec.retrieval)
    k = P.refine.k if spec is None or spec.refine_k is None else spec.refine_k
    return {"top_n": rcfg.top_n, "k": k, "switches": rcfg.switches()}


def same_method(P: Any, a: MethodSpec, b: MethodSpec) -> bool:
    """Whether two specs run the same method (names aside): generator, checkpoint, adapter and
    the effective retrieval and refinement settings."""
    return (a.generator == b.generator and a.checkpoint == b.checkpoint
            and a.adapter == b.adapter and effective_values(P, a) == effective_values(P, b))


def reuse_rows(P: Any, spec: MethodSpec, seed: int | None, episodes: list[dict], out: Path,
               fingerprint_extra: str) -> str | None:
    """Seed ``out/rows.jsonl`` with Table 1's rows of ``episodes`` when ``spec`` is the very
    method of a Table 1 setting (zero-shot; All of the same seed), so that the runner resumes
    from them instead of simulating the same episodes again.

    Returns:
        The rows file reused (``None`` when the method is no Table 1 setting's, or its rows are
        not there yet).
    """
    from robmrag.generate.registry import pose_generator
    from robmrag.report.rows import read_rows, rows_path
    from robmrag.stages.evaluate import method_for

    if spec.method != "robmrag":  # a baseline's rows of these episodes, if it ran them
        from robmrag.report.rows import seed_dir as sd

        base = Path(P.base.data_dir) / "baselines" / spec.method
        src = (base if seed is None else sd(base, seed)) / "rows.jsonl"
        rows = read_rows(src)
        if not len(rows) or dict(spec.options) != dict(P.baselines.options.get(spec.method, {})):
            return None
        return _write_reused(P, spec, episodes, out, fingerprint_extra, rows, src)
    for setting in ("zero_shot", "all"):
        try:
            other = method_for(P, setting, seed)
        except FileNotFoundError:
            continue
        if not same_method(P, spec, other):
            continue
        src = rows_path(P.base.data_dir, setting,
                        seed if pose_generator(other.generator).per_seed(P) else None)
        rows = read_rows(src)
        if not len(rows):
            return None
        return _write_reused(P, spec, episodes, out, fingerprint_extra, rows, src)
    return None


def _write_reused(P: Any, spec: MethodSpec, episodes: list[dict], out: Path,
                  fingerprint_extra: str, rows: pd.DataFrame, src: Path) -> str:
    """Write ``rows`` of ``episodes`` as ``out/rows.jsonl`` under ``spec``'s fingerprint."""
    from robmrag.evaluate.runner import fingerprint
    from robmrag.runlog import json_default

    want = {e["episode_id"] for e in episodes}
    keep = rows[rows.episode_id.isin(want)]
    out.mkdir(parents=True, exist_ok=True)
    fp = fingerprint(P, spec, episodes, fingerprint_extra)
    with (out / "rows.jsonl").open("w") as f:
        f.write(json.dumps({"fingerprint": fp}) + "\n")
        for r in keep.to_dict("records"):
            r = {k: v for k, v in r.items() if not (isinstance(v, float) and v != v)}
            f.write(json.dumps(r, default=json_default) + "\n")
    return str(src)


def run_ablate(P: Any, item: str) -> AblateResult:
    """Run one ablation item and write its rows, summary and metrics."""
    from robmrag.report.rows import seed_dir

    if item not in P.ablate.items:
        raise ValueError(f"ablate item {item!r} is not in ablate.items {list(P.ablate.items)}")
    plan = plan_item(P, item)
    data = Path(P.base.data_dir)
    out = data / "ablate" / item
    out.mkdir(parents=True, exist_ok=True)
    eps = subset_episodes(load_episodes(testset_dir(P), plan.split), plan.episodes_per_category,
                          P.ablate.subset_seed, P.ablate.categories)
    summary: dict[str, Any] = {
        "item": item, "group": plan.item.group, "value": plan.item.value,
        "setting": plan.setting, "split": plan.split or "seen+unseen",
        "episodes_per_category": plan.episodes_per_category,
        "categories": list(P.ablate.categories) or "all", "subset_seed": P.ablate.subset_seed,
        "n_episodes_planned": len(eps), "profile": P.base.profile,
        "spec": None if plan.spec is None else dataclasses.asdict(plan.spec),
        "generator": None if plan.spec is None else plan.spec.generator,
        **effective_values(P, plan.spec), "skipped": plan.skipped,
        "train_seeds": [s for s in plan.seeds if s is not None],
    }
    if plan.spec is None:
        print(f"ablate@{item}: skipped: {plan.skipped}")
        (out / "rows.jsonl").write_text(json.dumps({"fingerprint": None,
                                                    "skipped": plan.skipped}) + "\n")
        rows = pd.DataFrame()
    else:
        parts, reused = [], {}
        for s, spec in zip(plan.seeds, plan.specs, strict=True):
            where = out if s is None else seed_dir(out, s)
            extra = ":".join(x for x in (f"ablate:{item}", model_hash(spec)) if x)
            src = reuse_rows(P, spec, s, eps, where, extra)
            if src:
                reused["—" if s is None else str(s)] = src
                print(f"ablate@{item}: the method of {src}: its rows of these episodes are "
                      "reused", flush=True)
            r = evaluate(P, spec, eps, where, plan.setting, workers=P.ablate.workers,
                         extra_fingerprint=extra)
            parts.append(r if s is None else r.assign(train_seed=s))
        rows = pd.concat(parts, ignore_index=True)
        summary["reused_rows_of"] = reused
    summary["n_episodes"] = int(len(rows))
    summary["backends"] = rows.backends.iloc[0] if "backends" in rows and len(rows) else {}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True,
                                                 default=str) + "\n")
    metrics = dict(summary)
    if len(rows) and plan.seeds == (None,):
        metrics.update(summarize(rows, P.rollout.deltas, n_boot=P.ablate.n_boot))
    elif len(rows):
        from robmrag.stages.evaluate import seeded_summary

        metrics.update(seeded_summary(parts, list(plan.seeds), P.rollout.deltas, P.ablate.n_boot))
    mpath = P.base.reports / "metrics" / f"ablate_{item}.json"
    mpath.parent.mkdir(parents=True, exist_ok=True)
    mpath.write_text(json.dumps(metrics, indent=2, sort_keys=True, default=str) + "\n")
    first = parts[0] if plan.spec is not None else rows
    pool = (pd.DataFrame(pooled(first, min(P.rollout.deltas), n_boot=P.ablate.n_boot)).T
            if len(first) else pd.DataFrame())
    return AblateResult(summary=summary, rows=rows, pooled=pool, metrics_path=mpath)
