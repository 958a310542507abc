"""What a query returns: :class:`RetrievalResult` and its JSON-serialisable trace."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

#: Priority values of a trace.
PRIORITY_NONE = 0  # no retrieval (disabled, no match with fallbacks off, or text level off)
PRIORITY_SPARSE = 1
PRIORITY_DENSE = 2
PRIORITY_CROSS = 3


def _clean(v: Any) -> Any:
    """JSON-safe copy (numpy scalars to Python, non-finite floats to ``None``)."""
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if hasattr(v, "item") and not isinstance(v, str | bytes):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


@dataclass
class RetrievalTrace:
    """Every decision of one query.

    Attributes:
        instruction: The query text.
        priority: Textual priority used: 1 sparse, 2 dense (simulation source), 3 cross-source,
            0 none (retrieval off, no match with the fallbacks off, or the text level off).
        decision: One sentence saying why the reference (or none) was chosen.
        reference_id: The chosen record, or ``None``.
        reference_source: Its source.
        needs_refinement: Whether pose refinement should run.
        refinement_note: Why (``IMD >= tau_imd``), why not (below, IMD off) or that a 2D-only
            reference skips refinement.
        switches: The level switches in force.
        thresholds: ``tau_den``, ``tau_imd``, ``top_n``, ``imd_top_k`` and the modes.
        levels: Per level (``sparse``, ``dense``, ``cross_source``, ``text``, ``visual``,
            ``imd``): its inputs, candidates with scores (lists capped, counts complete) and
            outcome.
        timings_ms: Wall time per step (query encoding and each level) and ``total``.
        notes: Anything unusual (empty mask, empty scope).
    """

    instruction: str
    priority: int = PRIORITY_NONE
    decision: str = ""
    reference_id: str | None = None
    reference_source: str | None = None
    needs_refinement: bool = False
    refinement_note: str = ""
    switches: dict[str, bool] = field(default_factory=dict)
    thresholds: dict[str, Any] = field(default_factory=dict)
    levels: dict[str, dict[str, Any]] = field(default_factory=dict)
    timings_ms: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (``json.dumps`` works on it as is)."""
        return _clean({
            "instruction": self.instruction, "priority": self.priority,
            "decision": self.decision, "reference_id": self.reference_id,
            "reference_source": self.reference_source,
            "needs_refinement": self.needs_refinement, "refinement_note": self.refinement_note,
            "switches": self.switches, "thresholds": self.thresholds, "levels": self.levels,
            "timings_ms": {k: round(float(v), 3) for k, v in self.timings_ms.items()},
            "notes": self.notes,
        })

    def to_json(self) -> str:
        """:meth:`to_dict` as compact JSON."""
        return json.dumps(self.to_dict(), sort_keys=True)


@dataclass
class RetrievalResult:
    """The outcome of :meth:`robmrag.retrieval.Retriever.retrieve`.

    Attributes:
        reference: The chosen KB record, or ``None`` (no retrieval).
        needs_refinement: ``True`` when the reference has 3D data and its IMD is at or above
            ``tau_imd``: the pose refinement stage should align it to the target.
        trace: Every decision.
        ranked: The best ``imd_top_k`` references (by IMD, or by image cosine when IMD is off),
            the reference first.
        scores: The winning reference's scores (``bm25``, ``text_cosine``, ``image_cosine``,
            ``imd`` where computed).
    """

    reference: Any
    needs_refinement: bool
    trace: RetrievalTrace
    ranked: list[Any] = field(default_factory=list)
    scores: dict[str, float] = field(default_factory=dict)

    @property
    def priority(self) -> int:
        """The textual priority used (see :class:`RetrievalTrace`)."""
        return self.trace.priority
