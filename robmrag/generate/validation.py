"""Validation of a fine-tuned MLLM against the transfer generator on held-out train instances.

Before the All setting uses the fine-tuned MLLM, it is compared with the training-free transfer
generator (the zero-shot row's generator) on episodes that neither trained on: the KB's
simulation records of the train instances that the pretrain stage held out
(:func:`robmrag.generate.datasets.validation_instances`; their records are never a training
target, a training reference or a pretraining image). Each such record is one validation
episode:

- the input, as at fine-tuning and test time: the record's observation and instruction with its
  best reference of a *training* instance (:func:`robmrag.generate.datasets.finetune_examples`
  with ``validation=True``; refinement skipped, as for the training samples);
- the generators, on the same input: the MLLM's parsed answer (``mllm``), its pose head
  (``mllm_head``), the transfer generator on the same reference (``transfer``: dense
  correspondence of the reference contact into the target mask, the reference's directions), and
  the reference's pose copied as it is (``copy_reference``);
- contact error: Euclidean distance of the predicted contact to the record's own successful
  contact, in units of the image side;
- simulated success: the record's episode replayed (:func:`robmrag.sim.rollout.rollout`, the
  deterministic replay of the KB's trial) with the predicted action executed, success measured
  on the instructed part at every ``rollout.deltas``. An answer that does not parse is a failed
  episode (``bad_action``), never a dropped row.

The summary gives each generator's rates with instance-clustered intervals and the MLLM's paired
difference against the transfer generator (:func:`robmrag.evaluate.metrics.paired_difference`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from robmrag.generate.prompt import GenerationInput
from robmrag.sim.types import PoseAction

#: The generators a validation compares (column ``generator`` of the rows).
GENERATORS = ("mllm", "mllm_head", "transfer", "copy_reference")


@dataclass(frozen=True)
class ValidationCase:
    """One held-out record as a validation episode.

    Attributes:
        record_id: The KB record (the target).
        reference_id: Its reference, a record of a training instance.
        category: The record's category.
        instance_id: Its instance.
        episode: The replayable episode (JSON-ready dict of an ``EpisodeSpec``).
        input: The MLLM input.
        target: The record's own successful pose.
    """

    record_id: str
    reference_id: str
    category: str
    instance_id: str
    episode: dict[str, Any]
    input: GenerationInput
    target: PoseAction


def validation_cases(kb: Any, records: Sequence[Any], retrieval: Any, cfg: Any,
                     held_out: Sequence[str]) -> list[ValidationCase]:
    """The validation episodes of the held-out instances' records (module docstring).

    Args:
        kb: The KB.
        records: The train simulation records (held-out ones included).
        retrieval: The ``retrieval`` section.
        cfg: The ``finetune`` section.
        held_out: Held-out instance keys.

    Returns:
        One case per held-out record that has a reference and a replayable episode.
    """
    from robmrag.generate.datasets import finetune_examples

    fd = finetune_examples(kb, records, retrieval, cfg, held_out=held_out, validation=True)
    by_id = {r.record_id: r for r in records}
    out = []
    for ex, pick in zip(fd.examples, fd.picks, strict=True):
        rec = by_id[pick.target_id]
        if rec.episode is None:
            continue
        out.append(ValidationCase(rec.record_id, pick.reference_id, rec.category,
                                  rec.instance_id, rec.episode.to_dict(), ex.input, ex.target))
    return out


def contact_error(pred: PoseAction | None, target: PoseAction, size: tuple[int, int]) -> float:
    """Distance of the predicted contact to the target's in image-side units (NaN: no action)."""
    if pred is None:
        return math.nan
    h, w = size
    return float(math.hypot((pred.contact_px[0] - target.contact_px[0]) / h,
                            (pred.contact_px[1] - target.contact_px[1]) / w))


def copy_reference_action(inp: GenerationInput) -> PoseAction | None:
    """The reference's pose as it is (its normalised contact on the target image)."""
    if inp.reference_contact is None or inp.reference_up is None or inp.reference_forward is None:
        return None
    h, w = inp.size
    return PoseAction((inp.reference_contact[0] * h, inp.reference_contact[1] * w),
                      tuple(inp.reference_up), tuple(inp.reference_forward))


def transfer_actions(kb: Any, cases: Sequence[ValidationCase], dense: Any
                     ) -> list[PoseAction | None]:
    """The transfer generator on each case's reference (its clean observation and pose)."""
    from robmrag.generate.transfer import TransferGenerator

    gen = TransferGenerator(dense)
    out: list[PoseAction | None] = []
    for c in cases:
        ref = kb.get(c.reference_id)
        tgt = kb.get(c.record_id)
        res = gen.generate(kb.image(tgt, "obs"), kb.image(tgt, "mask"), kb.image(ref, "obs"),
                           (float(ref.contact_px[0]), float(ref.contact_px[1])),
                           tuple(ref.up_cam), tuple(ref.forward_cam))
        out.append(res.action)
    return out


def mllm_actions(generator: Any, cases: Sequence[ValidationCase]
                 ) -> tuple[list[PoseAction | None], list[PoseAction | None], list[str]]:
    """The MLLM's parsed answers, its pose head's predictions and its raw answers."""
    res = generator.generate_batch([c.input for c in cases])
    return ([r.action for r in res], [r.head_action for r in res], [r.text for r in res])


# ---------------------------------------------------------------------------------------------
# Replaying the episodes with the predicted actions
# ---------------------------------------------------------------------------------------------

_WORLD: Any = None
_P: Any = None


def _init(P: Any) -> None:
    global _WORLD, _P
    from robmrag.sim.world import SimWorld

    _P = P
    _WORLD = SimWorld(P.scene, gripper_scale=P.rollout.gripper_scale)


def _replay(task: dict[str, Any]) -> dict[str, Any]:
    """One validation row: the task's episode replayed with its action."""
    from robmrag.assets import load_asset
    from robmrag.sim.rollout import rollout
    from robmrag.sim.types import EpisodeSpec

    P = _P
    ep = EpisodeSpec.from_dict({k: v for k, v in task["episode"].items() if k != "split"})
    row = {k: task[k] for k in ("generator", "train_seed", "episode_id", "category",
                                "instance_id", "contact_err")}
    a = task["action"]
    if a is None:
        row.update(failure="bad_action", attached=False, dq=0.0)
        for d in P.rollout.deltas:
            row[f"success@{d:g}"] = False
        return row
    action = PoseAction(tuple(a["contact_px"]), tuple(a["up_cam"]), tuple(a["forward_cam"]))
    res = rollout(_WORLD, load_asset(ep.asset_dir), ep, action,
                  dataclasses.replace(P.rollout, render_final=False))
    o = res.outcome
    for d in P.rollout.deltas:
        row[f"success@{d:g}"] = bool(o.success.get(f"{d:g}", False))
    row.update(o.row_fields())
    row.pop("wall_s", None)
    return row


def _lost(deltas: tuple[float, ...], task: dict[str, Any], f: Any) -> dict[str, Any]:
    row = {k: task[k] for k in ("generator", "train_seed", "episode_id", "category",
                                "instance_id", "contact_err")}
    row.update(failure=f.kind, error=f"{f.detail} ({f.attempts} attempts)", attached=False,
               dq=0.0)
    for d in deltas:
        row[f"success@{d:g}"] = False
    return row


def replay_tasks(cases: Sequence[ValidationCase], actions: Sequence[PoseAction | None],
                 generator: str, train_seed: int | None) -> list[dict[str, Any]]:
    """The replay tasks of one generator's actions (one per case, in order)."""
    tasks = []
    for c, a in zip(cases, actions, strict=True):
        tasks.append({
            "generator": generator, "train_seed": train_seed, "episode_id": c.record_id,
            "category": c.category, "instance_id": c.instance_id, "episode": c.episode,
            "contact_err": contact_error(a, c.target, c.input.size),
            "action": None if a is None else {"contact_px": list(a.contact_px),
                                              "up_cam": list(a.up_cam),
                                              "forward_cam": list(a.forward_cam)},
        })
    return tasks


def replay(P: Any, tasks: Sequence[dict[str, Any]], workers: int,
           on_row: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Replay every task on ``workers`` simulation workers; rows in task order."""
    import functools

    from robmrag.parallel import WorkerPool, pool_options

    if not tasks:
        return []
    rows: list[dict[str, Any] | None] = [None] * len(tasks)
    key = f"success@{min(P.rollout.deltas):g}"
    lost = functools.partial(_lost, tuple(P.rollout.deltas))
    with WorkerPool(_replay, min(workers, len(tasks)), _init, (P,), on_failure=lost,
                    **pool_options(P.base)) as pool:
        for i, row in pool.imap(list(tasks), label="validation replays", unit="episode",
                                summarize=lambda rs: f"{key} {sum(r[key] for r in rs)}/{len(rs)}"):
            rows[i] = row
            if on_row is not None:
                on_row(row)
    return [r for r in rows if r is not None]


def summarize(rows: pd.DataFrame, deltas: Sequence[float], n_boot: int = 1000
              ) -> dict[str, Any]:
    """Per generator (and training seed): episodes, contact error, success at every delta with
    instance-clustered intervals; the MLLM's paired difference against the transfer generator.

    Args:
        rows: Validation rows (``generator``, ``train_seed``, ``episode_id``, ``category``,
            ``instance_id``, ``contact_err``, ``failure``, ``success@<delta>``).
        deltas: The success thresholds.
        n_boot: Bootstrap resamples.

    Returns:
        ``{"generators": {name: {...}}, "per_seed": {seed: {name: {...}}}, "paired": {...}}``.
    """
    from robmrag.evaluate.metrics import paired_difference, pooled

    def one(sub: pd.DataFrame) -> dict[str, Any]:
        # summed in episode order, whatever order the rows were written in, so the mean is the
        # same to the last bit (the intervals already resample in that order)
        err = sub.sort_values("episode_id", kind="mergesort").contact_err.to_numpy(dtype=float)
        out: dict[str, Any] = {
            "n": int(len(sub)),
            "n_instances": int(len(sub[["category", "instance_id"]].drop_duplicates())),
            "contact_err_mean": float(np.nanmean(err)) if np.isfinite(err).any() else None,
            "contact_err_median": float(np.nanmedian(err)) if np.isfinite(err).any() else None,
            "no_action": int(np.isnan(err).sum()),
            "failures": {str(k): int(v) for k, v in sub.failure.fillna("success")
                         .value_counts().sort_index().items()},
        }
        for d in deltas:
            p = pooled(sub, d, n_boot=n_boot)["all"]
            out[f"success@{d:g}"] = {"rate": p["sample_weighted"], "lo": p["sw_lo"],
                                     "hi": p["sw_hi"]}
        return out

    res: dict[str, Any] = {"n_episodes": int(rows.episode_id.nunique()) if len(rows) else 0,
                           "generators": {}, "per_seed": {}, "paired": {}}
    if not len(rows):
        return res
    seeds = sorted({int(s) for s in rows.train_seed.dropna()})
    # the untrained generators ran once; the MLLM's rows pool over its training seeds
    for g, sub in rows.groupby("generator", sort=False):
        res["generators"][str(g)] = one(sub)
    for s in seeds:
        res["per_seed"][str(s)] = {str(g): one(sub) for g, sub in
                                   rows[rows.train_seed == s].groupby("generator", sort=False)}
    ref = rows[rows.generator == "transfer"]
    for g in ("mllm", "mllm_head", "copy_reference"):
        for s in ([None] if g == "copy_reference" else seeds):
            sub = rows[(rows.generator == g) & ((rows.train_seed == s) if s is not None
                                                else rows.train_seed.isna())]
            if not len(sub) or not len(ref):
                continue
            name = g if s is None else f"{g}@seed{s}"
            res["paired"][name] = {f"{d:g}": paired_difference(sub, ref, d, n_boot=n_boot)
                                   for d in deltas}
    return res


__all__ = [
    "GENERATORS",
    "ValidationCase",
    "contact_error",
    "copy_reference_action",
    "mllm_actions",
    "replay",
    "replay_tasks",
    "summarize",
    "transfer_actions",
    "validation_cases",
]
