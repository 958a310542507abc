"""The ``retrieval`` section of ``params.yaml``: the hierarchical multimodal retrieval cascade.

Levels (each can be switched off for the ablations; see :class:`RetrievalConfig`):

1. textual semantic retrieval, three priorities: (1) sparse BM25 over the object names of the
   simulation source, (2) dense text cosine over the simulation source, (3) the same dense search
   over the robotic and Internet sources when the best cosine is below ``tau_den``;
2. visual similarity filtering: the ``top_n`` candidates by global-image cosine;
3. geometric matching: Instance Matching Distance (IMD); the minimum wins, and a reference with
   ``IMD >= tau_imd`` is flagged for pose refinement.

Invalid values raise :class:`robmrag.errors.ConfigError` naming the dotted key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from robmrag.errors import ConfigError

#: Sources the simulation scope may hold (schema names of :mod:`robmrag.kb.schema`).
_ALL_SOURCES = ("sim", "robotic-standin", "internet-standin", "robotic", "internet")


def _number(key: str, v: Any, lo: float = -math.inf, hi: float = math.inf,
            lo_open: bool = False) -> None:
    ok = (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
          and (v > lo if lo_open else v >= lo) and v <= hi)
    if not ok:
        rng = f"{'(' if lo_open else '['}{lo}, {hi}]"
        raise ConfigError(key, f"a number in {rng}", got=v)


def _integer(key: str, v: Any, minimum: int) -> None:
    if not isinstance(v, int) or isinstance(v, bool) or v < minimum:
        raise ConfigError(key, f"an integer >= {minimum}", got=v)


def _flag(key: str, v: Any) -> None:
    if not isinstance(v, bool):
        raise ConfigError(key, "true or false", got=v)


def _choice(key: str, v: Any, choices: tuple[str, ...]) -> None:
    if v not in choices:
        raise ConfigError(key, "one of " + ", ".join(map(repr, choices)), got=v)


@dataclass(frozen=True)
class RetrievalConfig:
    """Hierarchical multimodal retrieval (the paper's Sec. "Hierarchical Multimodal Retrieval").

    The query is the instruction text and the observation (RGB and the observed instance mask)
    only; the target's category is never an input.

    Attributes:
        enabled: ``false`` is the "no retrieval" ablation: every query returns no reference
            (priority 0).
        use_text: The textual level. ``false`` skips it: the candidates are every record of
            ``sim_sources`` (and of ``external_sources`` when ``use_cross_source``), ranked by the
            visual levels only (priority 0 in the trace, with a reference).
        use_dense_fallback: Priority 2 (dense text retrieval over the simulation source) when
            BM25 finds no object name. ``false``: no sparse match means no reference.
        use_cross_source: Priority 3 (dense retrieval over ``external_sources``) when the best
            priority-2 cosine is below ``tau_den``. ``false``: the priority-2 candidates are kept.
        use_cosine: The visual similarity filter (global-image cosine, top ``top_n``).
            ``false``: every text candidate goes to the IMD level (the "text + IMD" ablation).
        use_imd: The geometric level. ``false``: the best image cosine wins and no reference is
            flagged for refinement (the "text + CosSim" ablation).
        top_n: Candidates kept by the visual filter (paper: top-n; ablation sweep).
        imd_top_k: References kept after IMD, ascending (released code: top-5); the first is the
            reference, all are returned in :attr:`RetrievalResult.ranked`.
        tau_den: Priority-3 threshold on the best dense text cosine (released: 0.7).
        tau_imd: IMD threshold in THIS project's units (``imd_reduce`` of the L2 distance between
            unit-norm dense features, range [0, 2]; the released 135 was a VGG19 L2 on a flattened
            512x7x7 map and does not transfer). Below it the reference is used directly; at or
            above it (3D references only) ``needs_refinement`` is set. Calibrated on the small KB
            by :func:`robmrag.retrieval.calibrate.calibrate_tau_imd` (see its docstring).
        imd_reduce: ``mean`` (default: mean nearest-neighbour distance over the cells of the
            observed instance mask; comparable across objects and grids) or ``sum`` (the paper's
            equation exactly; equals ``mean * |M_obs|`` and so scales with the object's size).
        imd_mask_fraction: A dense-grid cell belongs to a mask when at least this fraction of its
            pixels do (:func:`robmrag.encoders.mask_to_grid`).
        foreground: Mask of a 2D-only candidate (no instance mask stored): ``border`` estimates
            the foreground as the cells whose colour differs from the image border's median
            colour by more than ``foreground_threshold``; ``whole`` uses the whole image.
        foreground_threshold: RGB distance (0-441) of the ``border`` estimate.
        sim_sources: Sources of the simulation scope (priorities 1 and 2).
        external_sources: Sources of the cross-source scope (priority 3): the robotic and
            Internet data, real or stand-in.
        dense_field: What the query instruction is compared with at priorities 2 and 3:
            ``instruction`` (each record's I_e, the paper's S_text(I, I_e)), ``object`` (the
            object-name embedding) or ``max`` (the larger of the two).
        dense_top_groups: Object names whose records form the dense candidate set (1: the records
            of the best-matching object name, as the released code takes all dirs of its best key).
        visual_field: Stored global feature the query observation is compared with: ``ctc`` (the
            contact frame F_ctc, the paper) or ``obs`` (the candidate's clean observation).
        bm25_k1: BM25 term-frequency saturation.
        bm25_b: BM25 length normalisation.
        bm25_epsilon: BM25Okapi floor for the IDF of very common terms (fraction of mean IDF).
        trace_max_candidates: Candidates listed per level in a trace (the counts are complete).
    """

    enabled: bool = True
    use_text: bool = True
    use_dense_fallback: bool = True
    use_cross_source: bool = True
    use_cosine: bool = True
    use_imd: bool = True
    top_n: int = 5
    imd_top_k: int = 5
    tau_den: float = 0.7
    tau_imd: float = 0.598
    imd_reduce: Literal["mean", "sum"] = "mean"
    imd_mask_fraction: float = 0.5
    foreground: Literal["border", "whole"] = "border"
    foreground_threshold: float = 40.0
    sim_sources: tuple[str, ...] = ("sim",)
    external_sources: tuple[str, ...] = ("robotic", "internet", "robotic-standin",
                                         "internet-standin")
    dense_field: Literal["instruction", "object", "max"] = "instruction"
    dense_top_groups: int = 1
    visual_field: Literal["ctc", "obs"] = "ctc"
    bm25_k1: float = 1.5
    bm25_b: float = 0.75
    bm25_epsilon: float = 0.25
    trace_max_candidates: int = 50

    def __post_init__(self) -> None:
        """Validate the values (``ConfigError`` naming the key)."""
        for k in ("enabled", "use_text", "use_dense_fallback", "use_cross_source", "use_cosine",
                  "use_imd"):
            _flag(f"retrieval.{k}", getattr(self, k))
        _integer("retrieval.top_n", self.top_n, 1)
        _integer("retrieval.imd_top_k", self.imd_top_k, 1)
        _integer("retrieval.dense_top_groups", self.dense_top_groups, 1)
        _integer("retrieval.trace_max_candidates", self.trace_max_candidates, 1)
        _number("retrieval.tau_den", self.tau_den, -1.0, 1.0)
        _number("retrieval.tau_imd", self.tau_imd, 0.0)
        _number("retrieval.imd_mask_fraction", self.imd_mask_fraction, 0.0, 1.0, lo_open=True)
        _number("retrieval.foreground_threshold", self.foreground_threshold, 0.0, 442.0)
        _number("retrieval.bm25_k1", self.bm25_k1, 0.0)
        _number("retrieval.bm25_b", self.bm25_b, 0.0, 1.0)
        _number("retrieval.bm25_epsilon", self.bm25_epsilon, 0.0, 1.0)
        _choice("retrieval.imd_reduce", self.imd_reduce, ("mean", "sum"))
        _choice("retrieval.foreground", self.foreground, ("border", "whole"))
        _choice("retrieval.dense_field", self.dense_field, ("instruction", "object", "max"))
        _choice("retrieval.visual_field", self.visual_field, ("ctc", "obs"))
        for key in ("sim_sources", "external_sources"):
            srcs = tuple(getattr(self, key))
            object.__setattr__(self, key, srcs)
            if len(set(srcs)) != len(srcs):
                raise ConfigError(f"retrieval.{key}", "distinct source names", got=list(srcs))
            for s in srcs:
                if s not in _ALL_SOURCES:
                    raise ConfigError(f"retrieval.{key}", f"sources among {list(_ALL_SOURCES)}",
                                      got=s)
        if not self.sim_sources:
            raise ConfigError("retrieval.sim_sources", "at least one source", got=[])
        both = sorted(set(self.sim_sources) & set(self.external_sources))
        if both:
            raise ConfigError("retrieval.external_sources",
                              "sources not already in retrieval.sim_sources", got=both)

    def switches(self) -> dict[str, bool]:
        """The level switches, for traces and reports."""
        return {k: bool(getattr(self, k)) for k in (
            "enabled", "use_text", "use_dense_fallback", "use_cross_source", "use_cosine",
            "use_imd")}

    def thresholds(self) -> dict[str, float | int | str]:
        """Thresholds and sizes applied, for traces."""
        return {"tau_den": self.tau_den, "tau_imd": self.tau_imd, "top_n": self.top_n,
                "imd_top_k": self.imd_top_k, "imd_reduce": self.imd_reduce,
                "dense_field": self.dense_field, "visual_field": self.visual_field}
