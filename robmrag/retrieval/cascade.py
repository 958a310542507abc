"""The hierarchical multimodal retrieval cascade: text priorities -> visual filter -> IMD.

The visual filter and IMD are the registered ranking levels of :mod:`robmrag.retrieval.levels`.

One :class:`Retriever` per process: it loads the encoders, memory-maps the KB's stored features
(checking that they were computed with the configured encoders), groups the records and builds
the BM25 index once. :meth:`Retriever.retrieve` then takes a query — the instruction text, the
observation RGB and the observed instance mask, never the target's category — encodes it once
(lazily: only the encoders a query's path needs) and returns a :class:`RetrievalResult`.

>>> r = Retriever(robmrag.kb.load("data/kb"), params.encoders, params.retrieval)  # doctest: +SKIP
>>> res = r.retrieve("open the door of the fridge", obs.rgb, obs.object_mask)      # doctest: +SKIP
>>> res.reference.record_id, res.needs_refinement, res.trace.priority              # doctest: +SKIP

What the Retriever needs of ``kb`` (a :class:`robmrag.kb.KnowledgeBase`, or any object with the
same attributes, e.g. :class:`robmrag.retrieval.synthetic.SyntheticKB`): ``records`` (objects with
``record_id``, ``source``, ``category``, ``object_name``, ``semantic``, ``images``, ``has_3d``),
``features(name)``, ``features_info["dense"]`` (``grid``, ``feature_size``), ``image(record,
kind)`` and ``check_encoders(encoders_cfg)``.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from robmrag.retrieval.config import RetrievalConfig
from robmrag.retrieval.imd import foreground_cells, masked_cells
from robmrag.retrieval.levels import rank
from robmrag.retrieval.text import DenseGroups, SparseIndex
from robmrag.retrieval.trace import (
    PRIORITY_CROSS,
    PRIORITY_DENSE,
    PRIORITY_SPARSE,
    RetrievalResult,
    RetrievalTrace,
)


def group_key(record: Any) -> str:
    """The object group of a record: its lower-cased object name (else category, else id)."""
    name = (record.object_name or "").strip().lower()
    return name or (record.category or "").strip().lower() or record.record_id


def _category_names(category: str) -> tuple[str, ...]:
    from robmrag.assets import get_category
    from robmrag.errors import AssetError

    if not category:
        return ()
    try:
        return get_category(category).names
    except AssetError:
        return ()


def _part_vocabulary(records: Sequence[Any]) -> set[str]:
    """Part words: the KB's ``semantic`` values plus every registry category's ``parts``."""
    from robmrag.assets import all_categories

    words = {p for c in all_categories() for p in c.parts}
    words |= {r.semantic for r in records if getattr(r, "semantic", "")}
    return {w.strip().lower() for w in words if w and " " not in w.strip()}


def _squash(img: np.ndarray, size: int) -> np.ndarray:
    if img.shape[:2] == (size, size):
        return img
    from PIL import Image

    return np.asarray(Image.fromarray(img).resize((size, size), Image.Resampling.BILINEAR))


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1000.0


class _DenseRows:
    """Row access into the stored dense maps without loading the whole array.

    ``KnowledgeBase.features`` indexes its memory map with the view's rows, which copies the
    whole array into memory; here the ``.npy`` file is memory-mapped directly when the KB exposes
    ``root``, ``rows`` and ``features_info`` (a real KB), else ``kb.features("dense_obs")`` is used.
    """

    def __init__(self, kb: Any) -> None:
        """Build it (see the class docstring)."""
        self._arr: Any = None
        self._rows: np.ndarray | None = None
        self._kb = kb
        info = getattr(kb, "features_info", None)
        root = getattr(kb, "root", None)
        rows = getattr(kb, "rows", None)
        if isinstance(info, dict) and root is not None and rows is not None:
            from pathlib import Path

            f = Path(root) / info["arrays"]["dense_obs"]["file"]
            if f.is_file():
                self._arr = np.load(f, mmap_mode="r")
                self._rows = np.asarray(rows, dtype=np.int64)
        if self._arr is None:
            self._arr = kb.features("dense_obs")

    def __getitem__(self, i: int) -> np.ndarray:
        """Row ``i``."""
        j = int(i) if self._rows is None else int(self._rows[int(i)])
        return np.asarray(self._arr[j], dtype=np.float32)


class _QueryInputs:
    """:class:`~robmrag.retrieval.levels.LevelInputs` of a test-time query: the query encoded
    (lazily, once), the candidates' features stored in the KB."""

    def __init__(self, retriever: Retriever, query: Query) -> None:
        self.r, self.q = retriever, query

    def query_global(self) -> np.ndarray:
        return self.q.global_feature

    def candidate_visual(self, rows: np.ndarray) -> np.ndarray:
        assert self.r.image_feats is not None
        return self.r.image_feats[rows]

    def query_cells(self) -> np.ndarray:
        return self.q.cells

    def candidate_cells(self, row: int) -> np.ndarray:
        return self.r.reference_cells(row)[0]


class Query:
    """One query, encoded lazily and at most once per encoder.

    Args:
        retriever: The retriever whose encoders are used.
        instruction: The task text.
        rgb: ``(H, W, 3)`` uint8 observation.
        mask: ``(H, W)`` bool observed instance mask (``None``: the whole image).

    Attributes:
        timings_ms: Encoding times (``encode_text``, ``encode_image``, ``encode_dense``).
    """

    def __init__(self, retriever: Retriever, instruction: str, rgb: np.ndarray | None,
                 mask: np.ndarray | None) -> None:
        """Build it (see the class docstring)."""
        self.r = retriever
        self.instruction = str(instruction)
        self.rgb = None if rgb is None else np.asarray(rgb)
        self.mask = None if mask is None else np.asarray(mask, dtype=bool)
        self.timings_ms: dict[str, float] = {}
        self._text: np.ndarray | None = None
        self._global: np.ndarray | None = None
        self._cells: np.ndarray | None = None
        self.mask_cells = 0
        self.notes: list[str] = []

    @property
    def text(self) -> np.ndarray:
        """Unit embedding of the instruction."""
        if self._text is None:
            t0 = time.perf_counter()
            self._text = self.r.encoders["text"].encode([self.instruction])[0].astype(np.float32)
            self.timings_ms["encode_text"] = _ms(t0)
        return self._text

    @property
    def global_feature(self) -> np.ndarray:
        """Unit global image feature of the observation."""
        if self._global is None:
            if self.rgb is None:
                raise ValueError("the visual filter needs the observation image (rgb is None)")
            t0 = time.perf_counter()
            self._global = self.r.encoders["image"].encode([self.rgb])[0].astype(np.float32)
            self.timings_ms["encode_image"] = _ms(t0)
        return self._global

    @property
    def cells(self) -> np.ndarray:
        """Unit dense features of the cells of the observed instance mask, ``(m, C)``."""
        if self._cells is None:
            if self.rgb is None:
                raise ValueError("IMD needs the observation image (rgb is None)")
            from robmrag.encoders import mask_to_grid

            t0 = time.perf_counter()
            img = _squash(self.rgb, self.r.feature_size)
            feats = self.r.encoders["dense"].features([img])[0]
            grid = None
            if self.mask is not None and self.mask.any():
                grid = mask_to_grid(self.mask, tuple(feats.shape[1:]),
                                    self.r.cfg.imd_mask_fraction)
            else:
                self.notes.append("empty or missing observed mask: IMD over the whole image")
            self._cells = masked_cells(feats, grid)
            self.mask_cells = len(self._cells)
            self.timings_ms["encode_dense"] = _ms(t0)
        return self._cells

    def encode_all(self) -> Query:
        """Encode with every encoder now (benchmarks time the levels without encoding)."""
        _ = self.text
        if self.rgb is not None:
            _ = self.global_feature
            _ = self.cells
        return self


class Retriever:
    """The hierarchical retrieval over one knowledge base, built once per process.

    Args:
        kb: A :class:`robmrag.kb.KnowledgeBase` (or an object with the same attributes).
        encoders_cfg: The ``encoders`` section (:class:`robmrag.kb.config.EncodersConfig`); the
            KB's ``features.json`` must match it (``kb.check_encoders``). ``None`` skips the check
            (only with injected ``encoders``).
        cfg: The ``retrieval`` section.
        encoders: Pre-built encoders by kind (``text``, ``image``, ``dense``) to use instead of
            building them from ``encoders_cfg`` (tests, or one encoder shared by retrievers).

    Raises:
        robmrag.kb.features.KBFeatureMismatch: The KB's features were computed with other
            encoders than ``encoders_cfg``.
    """

    def __init__(self, kb: Any, encoders_cfg: Any, cfg: RetrievalConfig | None = None,
                 encoders: Mapping[str, Any] | None = None) -> None:
        """Build it (see the class docstring)."""
        t0 = time.perf_counter()
        self.kb = kb
        self.cfg = cfg or RetrievalConfig()
        if encoders_cfg is not None:
            kb.check_encoders(encoders_cfg)
        self.records = list(kb.records)
        n = len(self.records)
        c = self.cfg
        need_text = c.enabled and c.use_text and c.use_dense_fallback
        need_image = c.enabled and c.use_cosine
        need_dense = c.enabled and c.use_imd
        self.encoders: dict[str, Any] = dict(encoders or {})
        for kind, needed in (("text", need_text), ("image", need_image), ("dense", need_dense)):
            if needed and kind not in self.encoders:
                from robmrag.encoders import build_from_config

                if encoders_cfg is None:
                    raise ValueError(f"no {kind} encoder: pass encoders_cfg or encoders[{kind!r}]")
                cfg_dict = (encoders_cfg.as_dict() if hasattr(encoders_cfg, "as_dict")
                            else dict(encoders_cfg))
                self.encoders[kind] = build_from_config(kind, cfg_dict[kind])  # type: ignore[arg-type]
        t_enc = time.perf_counter()
        info = kb.features_info
        dense_info = info.get("dense", {})
        self.grid = tuple(int(x) for x in dense_info.get("grid", (0, 0)))
        self.feature_size = int(dense_info.get("feature_size", 336))
        self.text_instruction = (np.asarray(kb.features("text_instruction"), np.float32)
                                 if need_text and c.dense_field != "object" else None)
        self.text_object = (np.asarray(kb.features("text_object"), np.float32)
                            if need_text and c.dense_field != "instruction" else None)
        vis = "image_ctc" if c.visual_field == "ctc" else "image_obs"
        self.image_feats = np.asarray(kb.features(vis), np.float32) if need_image else None
        self.dense_rows = _DenseRows(kb) if need_dense else None
        t_feat = time.perf_counter()
        self.groups = [group_key(r) for r in self.records]
        src = np.array([r.source for r in self.records], dtype=object)
        self.sim_rows = np.flatnonzero(np.isin(src, list(c.sim_sources))) if n else np.zeros(0, int)
        self.ext_rows = (np.flatnonzero(np.isin(src, list(c.external_sources))) if n
                         else np.zeros(0, int))
        self.sim_group_rows: dict[str, list[int]] = {}
        names: dict[str, list[str]] = {}
        for i in self.sim_rows:
            rec = self.records[i]
            g = self.groups[i]
            self.sim_group_rows.setdefault(g, []).append(int(i))
            lst = names.setdefault(g, [rec.object_name or g])
            for syn in _category_names(rec.category):
                if syn not in lst:
                    lst.append(syn)
        self.group_names = names
        self.sparse = SparseIndex(names, _part_vocabulary(self.records), k1=c.bm25_k1,
                                  b=c.bm25_b, epsilon=c.bm25_epsilon)

        def dense_scope(rows: np.ndarray) -> DenseGroups:
            return DenseGroups(
                rows, [self.groups[i] for i in rows],
                None if self.text_instruction is None else self.text_instruction[rows],
                None if self.text_object is None else self.text_object[rows], c.dense_field)

        self.dense_sim = dense_scope(self.sim_rows) if need_text else None
        self.dense_ext = dense_scope(self.ext_rows) if need_text else None
        self._ref_cells: OrderedDict[int, tuple[np.ndarray, str]] = OrderedDict()
        self.build_timings_s = {"encoders": round(t_enc - t0, 3),
                                "features": round(t_feat - t_enc, 3),
                                "index": round(time.perf_counter() - t_feat, 3)}

    @classmethod
    def from_params(cls, params: Any, kb: Any = None) -> Retriever:
        """Build from :class:`robmrag.config.Params` (the KB at ``<data_dir>/kb`` by default)."""
        if kb is None:

            import robmrag.kb
            from robmrag.config import kb_dir

            kb = robmrag.kb.load(kb_dir(params))
        return cls(kb, params.encoders, params.retrieval)

    def describe(self) -> dict[str, Any]:
        """Sizes and backends, for reports."""
        return {
            "records": len(self.records), "sim_records": len(self.sim_rows),
            "external_records": len(self.ext_rows), "sim_object_names": len(self.sim_group_rows),
            "bm25_documents": len(self.sparse),
            "encoders": {k: e.describe() for k, e in self.encoders.items()},
            "build_s": self.build_timings_s,
        }

    # ----------------------------------------------------------------------------- helpers
    def query(self, instruction: str, obs_rgb: np.ndarray | None,
              obs_mask: np.ndarray | None) -> Query:
        """A lazily encoded :class:`Query`."""
        return Query(self, instruction, obs_rgb, obs_mask)

    def _cand(self, rows: Sequence[int] | np.ndarray,
              **scores: Sequence[float] | np.ndarray) -> list[dict[str, Any]]:
        """Trace entries for ``rows`` (capped), with per-row ``scores``."""
        out = []
        for j, i in enumerate(list(rows)[: self.cfg.trace_max_candidates]):
            rec = self.records[int(i)]
            d: dict[str, Any] = {"record_id": rec.record_id, "object_name": rec.object_name,
                                 "source": rec.source}
            for k, v in scores.items():
                d[k] = round(float(v[j]), 5)
            out.append(d)
        return out

    def reference_cells(self, row: int) -> tuple[np.ndarray, str]:
        """Unit dense features of a record's instance cells (cached) and how its mask was got.

        Simulation records use their stored instance mask; a 2D-only record without one uses
        :func:`~robmrag.retrieval.imd.foreground_cells` (``foreground = border``) or the whole
        image (``whole``, or when the estimate fails).
        """
        if row in self._ref_cells:
            self._ref_cells.move_to_end(row)
            return self._ref_cells[row]
        from robmrag.encoders import mask_to_grid

        assert self.dense_rows is not None
        feats = self.dense_rows[row]
        grid_hw = tuple(feats.shape[1:])
        rec = self.records[row]
        how = "whole image"
        grid = None
        if "mask" in rec.images:
            grid = mask_to_grid(self.kb.image(rec, "mask"), grid_hw, self.cfg.imd_mask_fraction)
            how = "instance mask"
        elif self.cfg.foreground == "border":
            grid = foreground_cells(self.kb.image(rec, "obs"), grid_hw,
                                    self.cfg.foreground_threshold)
            how = "foreground estimate" if grid is not None else "whole image (estimate failed)"
        out = (masked_cells(feats, grid), how)
        self._ref_cells[row] = out
        if len(self._ref_cells) > 1024:
            self._ref_cells.popitem(last=False)
        return out

    def clear_cache(self) -> None:
        """Forget the cached reference cells (benchmarks time IMD with mask loading)."""
        self._ref_cells.clear()

    # ----------------------------------------------------------------------------- the cascade
    def retrieve(self, instruction: str, obs_rgb: np.ndarray | None,
                 obs_mask: np.ndarray | None, query: Query | None = None) -> RetrievalResult:
        """Run the cascade for one query.

        Args:
            instruction: The task text.
            obs_rgb: ``(H, W, 3)`` uint8 observation (needed by the visual and IMD levels).
            obs_mask: ``(H, W)`` bool observed instance mask (IMD; ``None``: whole image).
            query: An already encoded :class:`Query` of the same inputs (benchmarks).

        Returns:
            The reference (or ``None``), whether it needs refinement, and the trace.
        """
        t_all = time.perf_counter()
        c = self.cfg
        q = query or self.query(instruction, obs_rgb, obs_mask)
        encoded_before = set(q.timings_ms)
        tr = RetrievalTrace(instruction=q.instruction, switches=c.switches(),
                            thresholds=c.thresholds())
        tms = tr.timings_ms

        def finish(ref_row: int | None, needs: bool, ranked: list[int],
                   scores: dict[str, float]) -> RetrievalResult:
            rec = None if ref_row is None else self.records[ref_row]
            tr.reference_id = None if rec is None else rec.record_id
            tr.reference_source = None if rec is None else rec.source
            tr.needs_refinement = needs
            # encoding done by this call only (a pre-encoded query's encoders ran before)
            tms.update({k: v for k, v in q.timings_ms.items() if k not in encoded_before})
            if encoded_before:
                tr.notes.append(f"query pre-encoded ({', '.join(sorted(encoded_before))})")
            tr.notes.extend(n for n in q.notes if n not in tr.notes)
            tms["total"] = _ms(t_all)
            return RetrievalResult(rec, needs, tr, [self.records[i] for i in ranked], scores)

        if not c.enabled:
            tr.decision = "retrieval disabled (no-retrieval ablation): no reference"
            tr.refinement_note = "no reference"
            return finish(None, False, [], {})

        # ---------------------------------------------------------------- textual level
        rows: np.ndarray
        text_scores: np.ndarray
        text_kind = "none"
        if c.use_text:
            t0 = time.perf_counter()
            sm = self.sparse.match(q.instruction)
            tms["sparse"] = _ms(t0)
            tr.levels["sparse"] = {
                "matched": bool(sm.winners), "scope": list(c.sim_sources),
                "groups": [{"object_name": g, "bm25": round(s, 5), "matched_name": n,
                            "n_records": len(self.sim_group_rows[g])} for g, s, n in sm.groups],
                "rejected": sm.rejected, "winners": sm.winners,
            }
            if sm.winners:
                tr.priority = PRIORITY_SPARSE
                bm = {g: s for g, s, _ in sm.groups}
                rows = np.array([i for g in sm.winners for i in self.sim_group_rows[g]], np.int64)
                text_scores = np.array([bm[self.groups[i]] for i in rows], np.float32)
                text_kind = "bm25"
                tr.decision = f"priority 1: BM25 matched {', '.join(sm.winners)!s}"
            elif c.use_dense_fallback:
                assert self.dense_sim is not None and self.dense_ext is not None
                qt = q.text
                t0 = time.perf_counter()
                ranked_g, rows, text_scores = self.dense_sim.search(qt, c.dense_top_groups)
                tms["dense"] = _ms(t0)
                best = ranked_g[0][1] if ranked_g else -1.0
                tr.levels["dense"] = {
                    "scope": list(c.sim_sources), "field": c.dense_field,
                    "best_cosine": best, "below_tau_den": best < c.tau_den,
                    "groups": [{"object_name": g, "cosine": round(s, 5)}
                               for g, s in ranked_g[: c.trace_max_candidates]],
                }
                tr.priority = PRIORITY_DENSE
                text_kind = "text_cosine"
                tr.decision = (f"priority 2: no sparse match; dense best "
                               f"{ranked_g[0][0] if ranked_g else None!s} (cos {best:.3f})")
                if best < c.tau_den and c.use_cross_source:
                    if len(self.dense_ext):
                        t0 = time.perf_counter()
                        ranked3, rows3, cos3 = self.dense_ext.search(qt, c.dense_top_groups)
                        tms["cross_source"] = _ms(t0)
                        tr.levels["cross_source"] = {
                            "scope": list(c.external_sources), "field": c.dense_field,
                            "best_cosine": ranked3[0][1],
                            "groups": [{"object_name": g, "cosine": round(s, 5)}
                                       for g, s in ranked3[: c.trace_max_candidates]],
                        }
                        tr.priority = PRIORITY_CROSS
                        rows, text_scores = rows3, cos3
                        tr.decision = (f"priority 3: dense best cos {best:.3f} < tau_den "
                                       f"{c.tau_den}; cross-source best {ranked3[0][0]} "
                                       f"(cos {ranked3[0][1]:.3f})")
                    else:
                        tr.notes.append("cross-source scope is empty: priority-2 candidates kept")
                elif best < c.tau_den:
                    tr.notes.append("best cosine below tau_den, cross-source level off: "
                                    "priority-2 candidates kept")
            else:
                tr.decision = "no sparse match and the dense fallback is off: no reference"
                tr.refinement_note = "no reference"
                return finish(None, False, [], {})
        else:
            scope = [self.sim_rows] + ([self.ext_rows] if c.use_cross_source else [])
            rows = np.concatenate(scope).astype(np.int64)
            text_scores = np.zeros(len(rows), np.float32)
            tr.decision = "text level off: candidates = every record of the scope"
        tr.levels["text"] = {"n_candidates": int(len(rows)), "score": text_kind,
                             "candidates": self._cand(rows, **{text_kind: text_scores})}
        if not len(rows):
            tr.decision += "; no candidate records: no reference"
            tr.refinement_note = "no reference"
            return finish(None, False, [], {})

        # ---------------------------------------------------------------- visual, geometric
        if c.use_cosine:  # encode first: the levels' timings are their own
            _ = q.global_feature
        if c.use_imd:
            _ = q.cells
        ranking = rank(_QueryInputs(self, q), rows, c, carry={"text": text_scores})
        for lv in ranking.levels:
            tms[lv.name] = round(lv.seconds * 1000.0, 3)
            kept = self._cand(lv.rows, **{k: v for k, v in lv.scores.items() if k != "text"})
            if lv.name == "visual":
                tr.levels["visual"] = {"field": c.visual_field, "top_n": c.top_n,
                                       "n_in": lv.n_in, "kept": kept}
            elif lv.name == "imd":
                for k, i in zip(kept, lv.rows, strict=False):
                    k["mask"] = self.reference_cells(int(i))[1]
                tr.levels["imd"] = {"reduce": c.imd_reduce, "n_in": lv.n_in,
                                    "query_mask_cells": int(q.mask_cells), "kept": kept,
                                    "tau_imd": c.tau_imd}
            else:
                tr.levels[lv.name] = {"n_in": lv.n_in, "kept": kept}
        rows, rs = ranking.rows, ranking.scores
        text_scores = rs["text"]
        img_cos = rs.get("image_cosine")
        scores: dict[str, float]
        best = 0
        if c.use_imd:
            ref_row = int(rows[0])
            ref = self.records[ref_row]
            best_imd = float(rs["imd"][0])
            scores = {"imd": best_imd}
            if not ref.has_3d:
                needs = False
                tr.refinement_note = (f"2D-only reference ({ref.source}): refinement skipped "
                                      f"(IMD {best_imd:.4f}; it needs depth and a 3D pose)")
            elif best_imd < c.tau_imd:
                needs = False
                tr.refinement_note = f"IMD {best_imd:.4f} < tau_imd {c.tau_imd}: used directly"
            else:
                needs = True
                tr.refinement_note = f"IMD {best_imd:.4f} >= tau_imd {c.tau_imd}: refine"
            ranked = [int(i) for i in rows]
            tr.decision += f"; IMD picks {ref.record_id}"
        else:
            if img_cos is not None:
                ranked = [int(i) for i in rows[: c.imd_top_k]]
                tr.decision += f"; image cosine picks {self.records[int(rows[0])].record_id}"
            else:
                best = int(np.argmax(text_scores))
                ranked = [int(rows[best])]
                tr.decision += f"; best text score picks {self.records[int(rows[best])].record_id}"
            ref_row = int(rows[best])
            needs = False
            scores = {}
            tr.refinement_note = "IMD level off: no tau_imd test, no refinement"
        if text_kind != "none":
            scores[text_kind] = float(text_scores[best])
        if img_cos is not None:
            scores["image_cosine"] = float(img_cos[best])
        return finish(ref_row, needs, ranked, scores)


def method_retriever(P: Any, spec: Any, kb: Any,
                     encoders: Mapping[str, Any] | None = None) -> Retriever:
    """The retriever of one method: the ``retrieval`` section of ``P`` with the overrides of
    ``spec.retrieval`` (an ablation item's, e.g. ``{"top_n": 3}``), over ``kb`` with the
    ``encoders`` section's query encoders (or ``encoders``, e.g. served ones, that compute
    the same). Every method that retrieves builds it here."""
    import dataclasses

    overrides = getattr(spec, "retrieval", None) or {}
    cfg = dataclasses.replace(P.retrieval, **overrides) if overrides else P.retrieval
    return Retriever(kb, P.encoders, cfg, encoders=encoders)
