"""The ``evaluate@<setting>`` stages: Table 1's zero-shot, All and Local settings.

- ``zero_shot``: RobMRAG with no task training (the ``evaluate.zero_shot_generator``);
- ``all``: after LoRA fine-tuning, every test episode;
- ``local``: the ``all`` rows whose predicted contact lies on the episode's target movable part
  where its affordance is >= ``episodes.aff_threshold`` (``local_ok``, see
  :mod:`robmrag.evaluate.runner`); computed from ``all``'s rows, no new rollouts.

Each writes ``data/evaluate/<setting>/rows.jsonl`` (one row per episode, resumable),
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


def _base_checkpoint(P: Any, setting: str) -> str:
    """``generator.checkpoint``, else the pretrain stage's ``<data_dir>/pretrain/model``."""
    gen = getattr(P, "generator", None)
    if gen is not None and gen.checkpoint is not None:
        return str(gen.checkpoint)
    p = Path(P.base.data_dir) / "pretrain" / "model"
    if not (p / "config.json").is_file():
        raise FileNotFoundError(f"evaluate@{setting}: no pretrained MLLM at {p}; run the "
                                "pretrain stage first (dvc repro pretrain)")
    return str(p)


def method_for(P: Any, setting: str) -> MethodSpec:
    """The method a setting evaluates.

    ``zero_shot`` with ``evaluate.zero_shot_generator: mllm`` uses ``evaluate.checkpoint``, else
    ``generator.checkpoint``, else the pretrained-only embedded model
    (``<data_dir>/pretrain/model``, never trained on a pose). ``all`` / ``local`` use the
    checkpoint the ``finetune`` stage started from (``generator.checkpoint`` or
    ``<data_dir>/pretrain/model``) with ``generator.adapter`` or the ``finetune`` stage's
    ``<data_dir>/finetune/adapter`` (LoRA + pose head).
    """
    data = Path(P.base.data_dir)
    if setting == "zero_shot":
        gen = P.evaluate.zero_shot_generator
        ckpt = None
        if gen == "mllm":
            ckpt = P.evaluate.checkpoint or _base_checkpoint(P, setting)
        return MethodSpec(name=f"robmrag-{gen}", generator=gen, checkpoint=ckpt)
    if setting in ("all", "local"):
        gcfg = getattr(P, "generator", None)
        adapter = Path(gcfg.adapter) if gcfg is not None and gcfg.adapter else (
            data / "finetune" / "adapter")
        if not (adapter / "adapter_config.json").is_file():
            raise FileNotFoundError(f"evaluate@{setting}: no fine-tuned adapter at {adapter}; "
                                    "run the finetune stage first (dvc repro finetune)")
        return MethodSpec(name="robmrag-mllm-lora", generator="mllm",
                          checkpoint=_base_checkpoint(P, setting), adapter=str(adapter))
    raise ValueError(f"unknown setting {setting!r}; expected one of {SETTINGS}")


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
    """Run one setting and write its rows, metrics and table."""
    data = Path(P.base.data_dir)
    out = data / "evaluate" / setting
    if setting == "local":
        src = data / "evaluate" / "all" / "rows.jsonl"
        lines = src.read_text().splitlines()[1:]
        rows = pd.DataFrame([json.loads(x) for x in lines])
        rows = rows[rows.local_ok.fillna(False).astype(bool)].assign(setting="local")
        out.mkdir(parents=True, exist_ok=True)
        rows.to_json(out / "rows.jsonl", orient="records", lines=True)
        spec = method_for(P, "all")
    else:
        spec = method_for(P, setting)
        extra = model_fingerprint(P, spec) if spec.generator == "mllm" else ""
        rows = evaluate(P, spec, load_episodes(data), out, setting, workers=P.evaluate.workers,
                        extra_fingerprint=extra)
    deltas = P.rollout.deltas
    metrics = summarize(rows, deltas, n_boot=P.evaluate.n_boot) if len(rows) else {
        "n_episodes": 0}
    metrics.update(setting=setting, method=spec.name, profile=P.base.profile,
                   backends=_backends(rows), retrieval=retrieval_summary(rows),
                   refinement=refinement_summary(rows), timings=timing_summary(rows))
    if setting == "zero_shot" and len(rows):
        refinement_figure(P, spec, rows)
    mpath = Path("reports/metrics") / f"evaluate_{setting}.json"
    mpath.parent.mkdir(parents=True, exist_ok=True)
    mpath.write_text(json.dumps(metrics, indent=2, sort_keys=True, default=str) + "\n")
    d0 = min(deltas)
    table = per_category(rows, d0) if len(rows) else pd.DataFrame()
    pool = pd.DataFrame(pooled(rows, d0, n_boot=P.evaluate.n_boot)).T if len(rows) else (
        pd.DataFrame())
    tpath = Path("reports/tables") / f"evaluate_{setting}.md"
    tpath.parent.mkdir(parents=True, exist_ok=True)
    tpath.write_text(
        f"# evaluate@{setting}: {spec.name} ({P.base.profile} profile, {len(rows)} episodes, "
        f"success at delta {d0:g}, strict denominator)\n\n"
        + (table.to_markdown(floatfmt=".3f") if len(table) else "(no rows)") + "\n\n"
        + (pool.to_markdown(floatfmt=".3f") if len(pool) else "") + "\n")
    return EvaluateResult(rows=rows, table=table, pooled=pool, metrics_path=mpath)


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
                      out: Path = Path("reports/figures/refinement_example.png")) -> Path | None:
    """The qualitative refinement figure for the first episode whose reference has depth."""
    from robmrag.assets import load_asset
    from robmrag.evaluate.method import RobMRAGMethod
    from robmrag.sim.types import EpisodeSpec
    from robmrag.sim.world import SimWorld

    cand = rows[rows.reference_source == "sim"] if "reference_source" in rows else rows.iloc[:0]
    if "needs_refinement" in cand:
        cand = cand.sort_values("needs_refinement", ascending=False, kind="stable")
    if not len(cand):
        return None
    eps = {e["episode_id"]: e for e in load_episodes(P.base.data_dir)}
    d = dict(eps[cand.iloc[0].episode_id])
    d.pop("split", None)
    ep = EpisodeSpec.from_dict(d)
    world = SimWorld(P.scene, gripper_scale=P.rollout.gripper_scale)
    obs = world.reset(load_asset(ep.asset_dir), ep)
    method = RobMRAGMethod(P, spec if spec.generator == "transfer" else MethodSpec("refine-fig"))
    return method.refinement_example(obs, ep, out)


def _backends(rows: pd.DataFrame) -> dict:
    if "backends" in rows and len(rows):
        return rows.backends.iloc[0]
    return {}
