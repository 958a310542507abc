"""The ``evaluate@<setting>`` stages: Table 1's zero-shot, All and Local settings.

- ``zero_shot``: RobMRAG with no task training (the ``evaluate.zero_shot_generator``);
- ``zero_shot_mllm``: RobMRAG with the MLLM after its generic pre-training only, never trained
  on a pose: the paper's zero-shot row (retrieval, refinement and an MLLM, no pose training);
- ``all``: after LoRA fine-tuning, every test episode;
- ``local``: the ``all`` rows whose predicted contact lies on the episode's target movable part
  where its affordance is >= ``episodes.aff_threshold`` (``local_ok``, see
  :mod:`robmrag.evaluate.runner`); computed from ``all``'s rows, no new rollouts.

A setting that evaluates a trained generator (``all``, ``local``, ``zero_shot_mllm``; ``zero_shot``
with ``zero_shot_generator: mllm``) runs once per training seed (``base.train_seeds``) into
``data/evaluate/<setting>/seed<s>/``. Each writes ``data/evaluate/<setting>[/seed<s>]/rows.jsonl``
(one row per episode, resumable),
``reports/metrics/evaluate_<setting>.json`` and ``reports/tables/evaluate_<setting>.md``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from robmrag.config import testset_dir
from robmrag.evaluate.cases import case_episodes
from robmrag.evaluate.config import SETTINGS
from robmrag.evaluate.method import MethodSpec
from robmrag.evaluate.metrics import per_category, pooled, summarize
from robmrag.evaluate.runner import evaluate, load_episodes


@dataclass
class EvaluateResult:
    """What the stage produced.

    Attributes:
        rows: One row per episode.
        table: Per-category ASR at the smallest delta.
        pooled: Seen / unseen / all pooled ASR at the smallest delta.
        metrics_path: The metrics JSON.
    """

    rows: pd.DataFrame
    table: pd.DataFrame
    pooled: pd.DataFrame
    metrics_path: Path


def setting_generator(P: Any, setting: str) -> str:
    """The pose generator (a :mod:`robmrag.generate.registry` name) a setting evaluates."""
    if setting not in SETTINGS:
        raise ValueError(f"unknown setting {setting!r}; expected one of {SETTINGS}")
    return {"zero_shot": P.evaluate.zero_shot_generator,
            "zero_shot_mllm": "mllm"}.get(setting, "mllm_lora")


def method_for(P: Any, setting: str, seed: int | None = None) -> MethodSpec:
    """The method a setting evaluates.

    ``zero_shot`` runs ``evaluate.zero_shot_generator``; ``zero_shot_mllm`` the pretrained-only
    ``mllm`` (the ``pretrain`` stage's model of ``seed``); ``all`` / ``local`` the fine-tuned
    ``mllm_lora`` (the checkpoint the ``finetune`` stage of ``seed`` started from, with its LoRA
    adapter and pose head). The generator registry (:mod:`robmrag.generate.registry`) resolves
    the files.

    Raises:
        FileNotFoundError: The setting's model is not there (the message says which stage to
            run).
    """
    from robmrag.generate.registry import GeneratorUnavailable, pose_generator

    s = int(P.base.train_seeds[0] if seed is None else seed)
    gen = setting_generator(P, setting)
    try:
        r = pose_generator(gen).resolve(P, s, f"evaluate@{setting}")
    except GeneratorUnavailable as e:
        raise FileNotFoundError(str(e)) from e
    name = f"robmrag-{gen}".replace("_", "-")
    return MethodSpec(name=name, generator=gen, checkpoint=r.checkpoint, adapter=r.adapter)


def trained(P: Any, setting: str) -> bool:
    """Whether a setting evaluates a trained generator (so it runs once per training seed)."""
    from robmrag.generate.registry import pose_generator

    return pose_generator(setting_generator(P, setting)).per_seed(P)


from robmrag.report.rows import rows_path  # noqa: E402  (one place)

#: Files above this size are fingerprinted by name and size only (a 7B checkpoint's shards).
_HASH_LIMIT = 256 * 2**20


def model_fingerprint(P: Any, spec: MethodSpec) -> str:
    """A hash of the MLLM's files (checkpoint, adapter) and the ``generator`` section.

    The rows of an evaluation resume only when this matches, so a retrained adapter or
    checkpoint at the same path is evaluated afresh.
    """
    h = hashlib.sha256()
    gen = getattr(P, "generator", None)
    h.update(json.dumps(dataclasses.asdict(gen) if gen is not None else {}, sort_keys=True,
                        default=str).encode())
    for folder in (spec.checkpoint, spec.adapter):
        if not folder or not Path(folder).is_dir():
            continue
        for f in sorted(Path(folder).rglob("*")):
            if not f.is_file():
                continue
            h.update(f"{f.relative_to(folder)}:{f.stat().st_size}".encode())
            if f.stat().st_size <= _HASH_LIMIT:
                h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()[:16]


def run_evaluate(P: Any, setting: str) -> EvaluateResult:
    """Run one setting (once per training seed when it evaluates a trained generator) and write
    its rows, metrics and table."""
    data = Path(P.base.data_dir)
    seeds: list[int | None] = ([int(x) for x in P.base.train_seeds] if trained(P, setting)
                               else [None])
    parts = []
    for s in seeds:
        out = rows_path(data, setting, s).parent
        spec = method_for(P, "all" if setting == "local" else setting, s)
        if setting == "local":
            src = rows_path(data, "all", s)
            lines = src.read_text().splitlines()[1:]
            rows = pd.DataFrame([json.loads(x) for x in lines])
            rows = rows[rows.local_ok.fillna(False).astype(bool)].assign(setting="local")
            out.mkdir(parents=True, exist_ok=True)
            rows.to_json(out / "rows.jsonl", orient="records", lines=True)
        else:
            extra = model_fingerprint(P, spec) if spec.checkpoint else ""
            if s is not None:
                print(f"evaluate@{setting}: training seed {s} ({spec.checkpoint}, adapter "
                      f"{spec.adapter})", flush=True)
            episodes = load_episodes(testset_dir(P))
            # the gallery's pictures: the untrained setting and each trained one's first seed
            keep = (case_episodes(episodes, P.evaluate.gallery_per_category)
                    if s in (None, seeds[0]) else set())
            rows = evaluate(P, spec, episodes, out, setting, workers=P.evaluate.workers,
                            extra_fingerprint=extra, cases=keep)
        parts.append(rows if s is None else rows.assign(train_seed=s))
    rows = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
    deltas = P.rollout.deltas
    if seeds == [None]:
        metrics = summarize(rows, deltas, n_boot=P.evaluate.n_boot) if len(rows) else {
            "n_episodes": 0}
    else:
        metrics = seeded_summary(parts, seeds, deltas, P.evaluate.n_boot)
    metrics.update(setting=setting, method=spec.name, profile=P.base.profile,
                   backends=_backends(rows), retrieval=retrieval_summary(rows),
                   refinement=refinement_summary(rows), timings=timing_summary(rows))
    if setting == "zero_shot" and len(rows):
        refinement_figure(P, spec, rows)
    mpath = P.base.reports / "metrics" / f"evaluate_{setting}.json"
    mpath.parent.mkdir(parents=True, exist_ok=True)
    mpath.write_text(json.dumps(metrics, indent=2, sort_keys=True, default=str) + "\n")
    d0 = min(deltas)
    first = parts[0] if parts else pd.DataFrame()
    table = per_category(first, d0) if len(first) else pd.DataFrame()
    pool = pd.DataFrame(pooled(first, d0, n_boot=P.evaluate.n_boot)).T if len(first) else (
        pd.DataFrame())
    seed_note = "" if seeds == [None] else (
        f"; training seed {seeds[0]} of {list(P.base.train_seeds)} (all seeds: "
        f"{P.base.reports / 'metrics'}/evaluate_{setting}.json, Table 1)")
    tpath = P.base.reports / "tables" / f"evaluate_{setting}.md"
    tpath.parent.mkdir(parents=True, exist_ok=True)
    tpath.write_text(
        f"# evaluate@{setting}: {spec.name} ({P.base.profile} profile, {len(first)} episodes, "
        f"success at delta {d0:g}, strict denominator{seed_note})\n\n"
        + (table.to_markdown(floatfmt=".3f") if len(table) else "(no rows)") + "\n\n"
        + (pool.to_markdown(floatfmt=".3f") if len(pool) else "") + "\n")
    return EvaluateResult(rows=rows, table=table, pooled=pool, metrics_path=mpath)


def seeded_summary(parts: list[pd.DataFrame], seeds: list[int | None], deltas: Any,
                   n_boot: int) -> dict:
    """The metrics of a setting run once per training seed: each seed's :func:`summarize`, and
    per delta the mean, min and max over seeds of the strict pooled ASR (sample-weighted and
    category-averaged, seen / unseen / all)."""
    per = {str(s): summarize(r, deltas, n_boot=n_boot) for s, r in zip(seeds, parts, strict=True)
           if len(r)}
    over: dict[str, Any] = {}
    for d in deltas:
        key = f"{d:g}"
        over[key] = {}
        for split in ("seen", "unseen", "all"):
            for kind in ("sample_weighted", "category_averaged"):
                v = [m["deltas"][key]["pooled_strict"][split][kind] for m in per.values()]
                v = [x for x in v if x == x]
                over[key][f"{split}_{kind}"] = ({"mean": float(sum(v) / len(v)),
                                                 "min": float(min(v)), "max": float(max(v))}
                                                if v else None)
    return {"train_seeds": [s for s in seeds], "n_episodes": int(len(parts[0])) if parts else 0,
            "seeds": per, "over_seeds": over}


def retrieval_summary(rows: pd.DataFrame) -> dict:
    """How often each retrieval priority fired, per split (0 = no reference)."""
    if "priority" not in rows:
        return {}
    out = {}
    for split, sub in rows.groupby("split"):
        out[str(split)] = {str(int(k)): int(v) for k, v in
                           sub.priority.fillna(0).value_counts().sort_index().items()}
    if "reference_category" in rows:
        seen = rows[rows.split == "seen"]
        out["seen_reference_same_category"] = float((seen.reference_category == seen.category)
                                                    .mean()) if len(seen) else None
    return out


def refinement_summary(rows: pd.DataFrame) -> dict:
    """How often refinement ran and changed the chosen view, and the mean IMD before / after."""
    if "refined_view" not in rows:
        return {}
    ran = rows[rows.get("imd_original").notna()] if "imd_original" in rows else rows.iloc[:0]
    return {
        "episodes": int(len(rows)),
        "needs_refinement": int(rows.needs_refinement.fillna(False).astype(bool).sum()),
        "refined": int(len(ran)),
        "changed_view": int((ran.refined_view >= 0).sum()) if len(ran) else 0,
        "mean_imd_before": float(ran.imd_original.mean()) if len(ran) else None,
        "mean_imd_after": float(ran.imd_best.mean()) if len(ran) else None,
        "mean_refine_ms": float(ran.refine_ms.mean()) if len(ran) else None,
    }


def timing_summary(rows: pd.DataFrame) -> dict:
    """Median milliseconds per episode of each step of ``predict`` (retrieval, refinement,
    generation) and of their parts (query encoding and each retrieval level; reconstruction,
    rendering and IMD scoring of the refined episodes), and the median episode wall time."""
    out: dict[str, Any] = {}
    for col in ("retrieval_ms", "refine_ms", "generate_ms", "predict_ms"):
        if col in rows and rows[col].notna().any():
            out[col] = round(float(rows[col].median()), 2)
    for col in ("retrieval_parts_ms", "refine_parts_ms"):
        if col in rows:
            parts = pd.DataFrame([d for d in rows[col] if isinstance(d, dict)])
            if len(parts):
                out[col] = {k: round(float(parts[k].median()), 2) for k in parts.columns}
    if "wall_s" in rows and rows.wall_s.notna().any():
        out["episode_wall_s"] = round(float(rows.wall_s.median()), 3)
    return out


def refinement_figure(P: Any, spec: MethodSpec, rows: pd.DataFrame,
                      out: Path | None = None) -> Path | None:
    """The qualitative refinement figure for the first episode whose reference has depth
    (default ``<reports>/figures/refinement_example.png``)."""
    out = P.base.reports / "figures" / "refinement_example.png" if out is None else out
    from robmrag.assets import load_asset
    from robmrag.evaluate.method import RobMRAGMethod
    from robmrag.sim.types import EpisodeSpec
    from robmrag.sim.world import SimWorld

    cand = rows[rows.reference_source == "sim"] if "reference_source" in rows else rows.iloc[:0]
    if "needs_refinement" in cand:
        cand = cand.sort_values("needs_refinement", ascending=False, kind="stable")
    if not len(cand):
        return None
    eps = {e["episode_id"]: e for e in load_episodes(testset_dir(P))}
    d = dict(eps[cand.iloc[0].episode_id])
    d.pop("split", None)
    ep = EpisodeSpec.from_dict(d)
    world = SimWorld(P.scene, gripper_scale=P.rollout.gripper_scale)
    obs = world.reset(load_asset(ep.asset_dir), ep)
    from robmrag.generate.registry import pose_generator

    transfer = pose_generator(spec.generator).kind == "transfer"
    method = RobMRAGMethod(P, spec if transfer else MethodSpec("refine-fig"))
    return method.refinement_example(obs, ep, out)


def _backends(rows: pd.DataFrame) -> dict:
    if "backends" in rows and len(rows):
        return rows.backends.iloc[0]
    return {}
