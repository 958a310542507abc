"""The MLLM's training data, built from the knowledge base's simulation records of the TRAIN split.

The KB holds no test instance (:mod:`robmrag.kb.leakage`); on top of that,
:func:`train_sim_records` keeps only ``source == "sim"`` records whose ``<category>/<instance>``
is a *train* instance of the asset library (``data/assets/index.csv``) and asserts that none is
a test instance. Both data sets are deterministic functions of the KB, the settings and a seed.

**Pretraining** (:func:`pretrain_examples`, never a pose; :func:`assert_no_pose_targets` guards
it). Per record, on its clean observation image ``obs``:

- ``naming_per_record`` object-naming questions (one of
  :data:`~robmrag.generate.train.NAMING_QUESTIONS`) answered with the record's ``object_name``;
- point-affordance questions (:data:`~robmrag.generate.train.AFFORDANCE_QUESTION`, the point a
  normalised ``(row, col)`` at the pixel centre). The KB stores no part mask and no affordance
  map of a record, only its **instance mask**, its **depth** and the **contact pixel** of the
  successful oracle pull (which was drawn where the affordance of the pulled part is high). So,
  with ``S`` the image side and ``(r0, c0)`` the contact pixel:

  - ``yes`` (``affordance_pos`` per record): instance-mask pixels within ``pos_radius * S`` of
    the contact whose depth is within ``pos_depth_tol`` metres of the contact's depth (same
    surface; the test is skipped when ``pos_depth_tol`` is 0 or the record has no depth). The
    contact pixel itself is always in this pool;
  - ``no`` (``affordance_neg`` per record, half rounded up from each pool, all from one pool
    when the other is empty): (a) instance-mask pixels at least ``neg_min_dist * S`` from the
    contact ("on the object, far from where it was pulled"), and (b) background pixels (off
    the instance mask) inside the object's bounding box grown by ``0.1 * S`` on every side, at
    least ``neg_min_dist * S`` from the contact ("next to the object, not on it").

  Pixels are drawn uniformly (with replacement when a pool is smaller than asked). These labels
  are a proxy of the affordance map: a far pixel of a long movable part (the other end of a
  drawer front) is labelled ``no``, and a positive disc at a part's edge may touch the body
  behind it when the depths agree.

**Fine-tuning** (:func:`finetune_examples`), mirroring test time
(:meth:`robmrag.evaluate.method.RobMRAGMethod.predict`). For each record ``T`` as the target:

- candidates: the other train sim records with ``T``'s ``object_name`` and **another instance**
  (the text level at test time matches the object name; an instance is never its own
  reference, as a test instance is never in the KB);
- ranking: the retriever's registered ranking levels (:mod:`robmrag.retrieval.levels`, the
  same code as at test time) on the KB's **stored** features (no encoder runs): the ``retrieval.top_n`` best by cosine of ``T``'s global ``image_obs``
  feature with the candidates' ``image_<visual_field>`` feature (when ``use_cosine``), then by
  Instance Matching Distance of ``T``'s ``dense_obs`` cells under its instance mask against each
  candidate's (``imd_mask_fraction``, ``imd_reduce``; when ``use_imd``); the best
  ``references_per_target`` each give one sample;
- refinement is **skipped** for training samples (a refined view would need a 3D-lifting render
  per sample; the reference is used as stored, as when its IMD is below ``tau_imd``);
- the input: ``T``'s observation and instruction; the reference's observation with its pose
  drawn by :func:`robmrag.refine.align.draw_pose` (with ``T``'s intrinsics and no depth, as at
  test time); its completion frame ``suc`` when stored; its contact normalised by its image
  size, its up and forward; no object name (test time gives none);
- the target: ``T``'s own contact pixel, up and forward (camera frame).

With ``same_instance_fallback`` (the tiny profile only: one train instance per category) a target
without another-instance candidate takes the best record of its own instance, or itself.

**Validation split** (:func:`validation_instances`, drawn by the pretrain stage): per category,
``pretrain.validation_instances_per_category`` whole train instances (where at least two others
remain) are held out of both trainings: their records are no pretraining question, no
fine-tuning target and no fine-tuning reference. With ``validation=True``,
:func:`finetune_examples` gives instead one sample per held-out record (its best reference of a
training instance), which :mod:`robmrag.generate.validation` answers and replays.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robmrag.generate.config import FinetuneConfig, PretrainConfig
from robmrag.generate.prompt import GenerationInput
from robmrag.generate.train import (
    AFFORDANCE_QUESTION,
    NAMING_QUESTIONS,
    PoseExample,
    QAExample,
    assert_no_pose_targets,
)
from robmrag.sim.types import PoseAction

#: Background negatives are drawn inside the object's bounding box grown by this fraction of
#: the image side.
BACKGROUND_MARGIN = 0.1


# ---------------------------------------------------------------------------------------------
# Which records
# ---------------------------------------------------------------------------------------------


def _split_table(library: Any) -> dict[str, str]:
    """``<category>/<instance_id> -> split`` of an asset-library index (a DataFrame or a dict)."""
    if isinstance(library, dict):
        return {str(k): str(v) for k, v in library.items()}
    return {f"{c}/{i}": str(s) for c, i, s in zip(library["category"], library["instance_id"],
                                                  library["split"], strict=True)}


def train_sim_records(kb: Any, library: Any, test_keys: Sequence[str] = ()) -> list[Any]:
    """The KB's simulation records of train instances (in KB order).

    Args:
        kb: A :class:`robmrag.kb.KnowledgeBase` (or an object with ``records``).
        library: The asset library index (``robmrag.assets.load_library``: columns
            ``category, instance_id, split``) or a ``{"<category>/<instance>": split}`` dict.
        test_keys: Further ``<category>/<instance>`` keys that must not appear (e.g. those of
            the test episodes).

    Returns:
        The records (``source == "sim"``, split ``train``).

    Raises:
        AssertionError: A kept record is a test instance (cannot happen unless the library
            and ``test_keys`` disagree).
    """
    split = _split_table(library)
    out = [r for r in kb.records if r.source == "sim" and split.get(r.key) == "train"]
    bad = sorted({r.key for r in out} & (set(test_keys)
                                         | {k for k, s in split.items() if s != "train"}))
    if bad:
        raise AssertionError(f"test instances among the training records: {bad[:5]}")
    return out


def episode_instance_keys(episodes: Sequence[dict]) -> set[str]:
    """``<category>/<instance_id>`` of test episodes (dicts of ``episodes.jsonl``)."""
    return {f"{e['category']}/{e['instance_id']}" for e in episodes}


# ---------------------------------------------------------------------------------------------
# Pretraining
# ---------------------------------------------------------------------------------------------


def _pick(pool: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    if k <= 0 or len(pool) == 0:
        return np.zeros((0, 2), np.int64)
    return pool[rng.choice(len(pool), size=k, replace=len(pool) < k)]


def affordance_pools(mask: np.ndarray, contact: tuple[int, int], depth: np.ndarray | None,
                     cfg: PretrainConfig) -> dict[str, np.ndarray]:
    """The pixel pools of one record's point-affordance questions (module docstring).

    Args:
        mask: (H, W) bool instance mask.
        contact: The stored contact pixel ``(row, col)``.
        depth: (H, W) depth in metres (0 off the object), or ``None``.
        cfg: The settings (``pos_radius``, ``pos_depth_tol``, ``neg_min_dist``).

    Returns:
        ``pos``, ``neg_object``, ``neg_background``: ``(n, 2)`` int arrays of ``(row, col)``.
    """
    h, w = mask.shape
    side = float(max(h, w))
    r0, c0 = int(contact[0]), int(contact[1])
    rr, cc = np.mgrid[0:h, 0:w]
    dist = np.hypot(rr - r0, cc - c0)
    on = mask.astype(bool)
    pos = on & (dist <= cfg.pos_radius * side)
    if depth is not None and cfg.pos_depth_tol > 0 and depth[r0, c0] > 0:
        pos &= np.abs(depth - depth[r0, c0]) <= cfg.pos_depth_tol
    pos[r0, c0] = True
    far = dist >= cfg.neg_min_dist * side
    bg = np.zeros_like(on)
    if on.any():
        ys, xs = np.nonzero(on)
        m = int(round(BACKGROUND_MARGIN * side))
        bg[max(ys.min() - m, 0):ys.max() + m + 1, max(xs.min() - m, 0):xs.max() + m + 1] = True
    bg &= ~on & far
    return {"pos": np.argwhere(pos), "neg_object": np.argwhere(on & far),
            "neg_background": np.argwhere(bg)}


def record_questions(image: np.ndarray, object_name: str, mask: np.ndarray,
                     contact: tuple[int, int], depth: np.ndarray | None, cfg: PretrainConfig,
                     rng: np.random.Generator) -> list[QAExample]:
    """The naming and point-affordance questions of one record (module docstring)."""
    h, w = mask.shape
    out = [QAExample((image,), NAMING_QUESTIONS[int(rng.integers(len(NAMING_QUESTIONS)))],
                     object_name, "naming") for _ in range(cfg.naming_per_record)]
    pools = affordance_pools(mask, contact, depth, cfg)
    n_obj = (cfg.affordance_neg + 1) // 2
    if len(pools["neg_background"]) == 0:
        n_obj = cfg.affordance_neg
    elif len(pools["neg_object"]) == 0:
        n_obj = 0
    picks = [("yes", _pick(pools["pos"], cfg.affordance_pos, rng)),
             ("no", _pick(pools["neg_object"], n_obj, rng)),
             ("no", _pick(pools["neg_background"], cfg.affordance_neg - n_obj, rng))]
    for answer, px in picks:
        for r, c in px:
            q = AFFORDANCE_QUESTION.format(row=(r + 0.5) / h, col=(c + 0.5) / w)
            out.append(QAExample((image,), q, answer, "affordance"))
    return out


def pretrain_examples(kb: Any, records: Sequence[Any], cfg: PretrainConfig, seed: int = 0
                      ) -> list[QAExample]:
    """The pretraining questions of ``records`` (naming + point affordance; no pose).

    Args:
        kb: The KB (``image(rec, kind)``; ``depth(rec)`` when it has one).
        records: Train simulation records (:func:`train_sim_records`).
        cfg: The settings.
        seed: Seed of the questions and pixels drawn.

    Returns:
        The examples, record by record (checked by :func:`assert_no_pose_targets`).
    """
    rng = np.random.default_rng(seed)
    depth_of = getattr(kb, "depth", None)
    out: list[QAExample] = []
    for rec in records:
        img = kb.image(rec, "obs")
        mask = kb.image(rec, "mask")
        depth = depth_of(rec) if depth_of is not None and "depth" in rec.images else None
        out += record_questions(img, rec.object_name, mask, tuple(rec.contact_px), depth, cfg,
                                rng)
    assert_no_pose_targets(out)
    return out


def pretrain_summary(examples: Sequence[QAExample]) -> dict[str, int]:
    """Counts by kind and answer."""
    c = Counter(f"{q.kind}:{q.answer}" if q.kind == "affordance" else q.kind for q in examples)
    return {"n_examples": len(examples), "n_naming": c.get("naming", 0),
            "n_affordance_yes": c.get("affordance:yes", 0),
            "n_affordance_no": c.get("affordance:no", 0)}


# ---------------------------------------------------------------------------------------------
# Fine-tuning
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReferencePick:
    """The reference chosen for one fine-tuning sample.

    Attributes:
        target_id: Record id of the target.
        reference_id: Record id of the reference.
        rank: 0 for the best reference of the target, 1 for the next, ...
        imd: Its Instance Matching Distance to the target (``nan`` with IMD off).
        cosine: Its global image cosine (``nan`` with the visual level off).
        same_instance: Whether it is a record of the target's own instance (fallback only).
    """

    target_id: str
    reference_id: str
    rank: int
    imd: float
    cosine: float
    same_instance: bool = False


@dataclass
class FinetuneData:
    """The fine-tuning samples and how their references were chosen.

    Attributes:
        examples: The samples.
        picks: One :class:`ReferencePick` per sample (same order).
        dropped: Target record ids without any candidate reference.
    """

    examples: list[PoseExample]
    picks: list[ReferencePick]
    dropped: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """JSON-ready counts and reference statistics."""
        imds = [p.imd for p in self.picks if np.isfinite(p.imd)]
        return {
            "n_examples": len(self.examples),
            "n_targets": len({p.target_id for p in self.picks}),
            "n_dropped_targets": len(self.dropped),
            "n_same_instance_fallback": sum(p.same_instance for p in self.picks),
            "reference_imd_mean": float(np.mean(imds)) if imds else None,
            "with_completion_frame": sum(ex.input.completion_image is not None
                                         for ex in self.examples),
        }


def _unit_rows(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, np.float32)
    return a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)


def _dense_rows(kb: Any) -> Any:
    """``row -> (C, h, w)`` stored dense map, memory-mapped for a KB folder (no full copy)."""
    info = getattr(kb, "features_info", None)
    root, rows = getattr(kb, "root", None), getattr(kb, "rows", None)
    if isinstance(info, dict) and root is not None and rows is not None:
        f = Path(root) / info["arrays"]["dense_obs"]["file"]
        if f.is_file():
            arr, full = np.load(f, mmap_mode="r"), np.asarray(rows, np.int64)
            return lambda i: arr[int(full[i])]
    arr = kb.features("dense_obs")
    return lambda i: arr[i]


class _StoredFeatures:
    """The KB's stored features of some records, with instance-mask IMD cells (cached)."""

    def __init__(self, kb: Any, records: Sequence[Any], retrieval: Any) -> None:
        from robmrag.encoders import mask_to_grid
        from robmrag.retrieval.imd import masked_cells

        self.kb, self.cfg = kb, retrieval
        pos = {r.record_id: i for i, r in enumerate(kb.records)}
        self.rows = np.array([pos[r.record_id] for r in records], np.int64)
        self.glob = self.vis = None
        if retrieval.use_cosine:
            self.glob = _unit_rows(np.asarray(kb.features("image_obs"))[self.rows])
            vis = "image_ctc" if retrieval.visual_field == "ctc" else "image_obs"
            self.vis = _unit_rows(np.asarray(kb.features(vis))[self.rows])
        self.cells: list[np.ndarray] = []
        if retrieval.use_imd:
            dense, rows = _dense_rows(kb), self.rows
            for j, rec in enumerate(records):
                f = np.asarray(dense(int(rows[j])), np.float32)
                grid = mask_to_grid(kb.image(rec, "mask"), tuple(f.shape[1:]),
                                    retrieval.imd_mask_fraction)
                self.cells.append(masked_cells(f, grid))

    def rank(self, t: int, cands: Sequence[int]) -> list[tuple[int, float, float]]:
        """``(candidate, imd, cosine)`` best first: the retrieval's ranking levels
        (:func:`robmrag.retrieval.levels.rank`) on stored features, every IMD candidate kept."""
        from robmrag.retrieval.levels import rank

        if not len(cands):
            return []
        r = rank(_StoredInputs(self, t), list(cands), self.cfg, keep={"imd": None})
        nan = np.full(len(r.rows), np.nan)
        imd, cos = r.scores.get("imd", nan), r.scores.get("image_cosine", nan)
        return [(int(c), float(d), float(v)) for c, d, v in zip(r.rows, imd, cos, strict=True)]


class _StoredInputs:
    """:class:`~robmrag.retrieval.levels.LevelInputs` of train record ``t`` as the query, its
    candidates' stored features (rows of :class:`_StoredFeatures`)."""

    def __init__(self, feats: _StoredFeatures, t: int) -> None:
        self.f, self.t = feats, t

    def query_global(self) -> np.ndarray:
        assert self.f.glob is not None
        return self.f.glob[self.t]

    def candidate_visual(self, rows: np.ndarray) -> np.ndarray:
        assert self.f.vis is not None
        return self.f.vis[rows]

    def query_cells(self) -> np.ndarray:
        return self.f.cells[self.t]

    def candidate_cells(self, row: int) -> np.ndarray:
        return self.f.cells[row]


def pose_input(kb: Any, target: Any, reference: Any) -> GenerationInput:
    """The MLLM input of a fine-tuning sample, as :class:`RobMRAGMethod` builds it at test time.

    Args:
        kb: The KB.
        target: The target record (its observation, instruction and intrinsics).
        reference: The reference record (its observation with its pose drawn, completion
            frame, contact, up, forward).

    Returns:
        The input (no object name).
    """
    from robmrag.refine.align import draw_pose

    obs = kb.image(target, "obs")
    ref_img = kb.image(reference, "obs")
    px = (float(reference.contact_px[0]), float(reference.contact_px[1]))
    drawn = draw_pose(ref_img, px, reference.up_cam, reference.forward_cam,
                      np.asarray(target.intrinsics, np.float64))
    suc = kb.image(reference, "suc") if "suc" in reference.images else None
    return GenerationInput(
        observation=obs, instruction=target.instruction, reference_image=drawn,
        completion_image=suc,
        reference_contact=(px[0] / reference.height, px[1] / reference.width),
        reference_up=tuple(map(float, reference.up_cam)),
        reference_forward=tuple(map(float, reference.forward_cam)))


def no_reference_examples(kb: Any, records: Sequence[Any]) -> list[PoseExample]:
    """The ManipLLM-style samples: each train record's observation and instruction with its own
    pose as the target, and no reference in the prompt (the same targets as
    :func:`finetune_examples`)."""
    out = []
    for t in records:
        if not (t.has_3d and t.intrinsics is not None):
            continue
        out.append(PoseExample(
            GenerationInput(observation=kb.image(t, "obs"), instruction=t.instruction),
            PoseAction((float(t.contact_px[0]), float(t.contact_px[1])), t.up_cam,
                       t.forward_cam)))
    return out


def finetune_examples(kb: Any, records: Sequence[Any], retrieval: Any, cfg: FinetuneConfig,
                      progress: Any = None, held_out: Collection[str] = (),
                      validation: bool = False) -> FinetuneData:
    """The fine-tuning samples of ``records`` (module docstring for the exact rules).

    Args:
        kb: The KB (``records``, ``image``, ``features``).
        records: Train simulation records with 3D pulls (:func:`train_sim_records`).
        retrieval: The ``retrieval`` section (``top_n``, ``visual_field``, ``use_cosine``,
            ``use_imd``, ``imd_mask_fraction``, ``imd_reduce``).
        cfg: The settings (``references_per_target``, ``same_instance_fallback``).
        progress: A :class:`robmrag.progress.Progress` updated once per target, optional.
        held_out: Instance keys (:func:`instance_key`) held out for validation: their records
            are never a reference, and a target only with ``validation``.
        validation: Build the validation samples instead: the held-out records are the targets
            (one sample each, their best reference of a training instance).

    Returns:
        The samples, target by target in record order, best reference first.
    """
    held = set(held_out)
    per_target = 1 if validation else cfg.references_per_target
    recs = [r for r in records if r.has_3d and r.intrinsics is not None]
    feats = _StoredFeatures(kb, recs, retrieval)
    examples: list[PoseExample] = []
    picks: list[ReferencePick] = []
    dropped: list[str] = []
    by_name: dict[str, list[int]] = {}
    for j, r in enumerate(recs):
        by_name.setdefault(r.object_name, []).append(j)
    for t, tgt in enumerate(recs):
        if (instance_key(tgt) in held) != validation:
            continue
        same_name = [j for j in by_name[tgt.object_name]
                     if j != t and instance_key(recs[j]) not in held]
        cands = [j for j in same_name if recs[j].instance_id != tgt.instance_id]
        fallback = False
        if not cands and cfg.same_instance_fallback:
            cands, fallback = (same_name or [t]), True
        if not cands:
            dropped.append(tgt.record_id)
        ranked = feats.rank(t, cands)[:per_target] if cands else []
        for k, (j, imd, cos) in enumerate(ranked):
            ref = recs[j]
            examples.append(PoseExample(
                pose_input(kb, tgt, ref),
                PoseAction((float(tgt.contact_px[0]), float(tgt.contact_px[1])),
                           tgt.up_cam, tgt.forward_cam)))
            picks.append(ReferencePick(tgt.record_id, ref.record_id, k, imd, cos,
                                       fallback and ref.instance_id == tgt.instance_id))
        if progress is not None:
            progress.update()
    return FinetuneData(examples, picks, dropped)


def instance_key(record: Any) -> str:
    """``<category>/<instance_id>`` of a record (the unit a validation split holds out)."""
    return f"{record.category}/{record.instance_id}"


def validation_instances(records: Sequence[Any], per_category: int, seed: int) -> list[str]:
    """Train instances held out of the MLLM's training, to validate it on (their records).

    Per category, ``per_category`` instances drawn with ``seed`` among those that have a
    fine-tuning record, and only where at least two other instances remain (each held-out target
    then has a reference of another training instance, and training keeps another-instance
    pairs). Deterministic in the records' instance keys and ``seed``.

    Returns:
        Sorted instance keys (:func:`instance_key`).
    """
    if per_category <= 0:
        return []
    by_cat: dict[str, set[str]] = {}
    for r in records:
        if r.has_3d and r.intrinsics is not None:
            by_cat.setdefault(r.category, set()).add(instance_key(r))
    rng = np.random.default_rng(seed)
    out: list[str] = []
    for cat in sorted(by_cat):
        keys = sorted(by_cat[cat])
        if len(keys) < per_category + 2:
            continue
        out += [keys[i] for i in sorted(rng.choice(len(keys), per_category, replace=False))]
    return sorted(out)


def load_library_index(data_dir: str | Path) -> Any:
    """The asset library index of ``<data_dir>/assets`` (``category, instance_id, split``)."""
    from robmrag.assets import load_library

    return load_library(Path(data_dir) / "assets")


__all__ = [
    "BACKGROUND_MARGIN",
    "FinetuneData",
    "ReferencePick",
    "affordance_pools",
    "episode_instance_keys",
    "finetune_examples",
    "instance_key",
    "load_library_index",
    "pose_input",
    "pretrain_examples",
    "pretrain_summary",
    "record_questions",
    "train_sim_records",
    "validation_instances",
]
