"""Hierarchical multimodal retrieval: three text priorities, a visual filter and IMD.

- :mod:`robmrag.retrieval.config`: the ``retrieval`` section (:class:`RetrievalConfig`);
- :mod:`robmrag.retrieval.text`: BM25 over object names (priority 1) and dense text search
  (priorities 2 and 3), with the precise sparse-match rule;
- :mod:`robmrag.retrieval.imd`: Instance Matching Distance over the observed instance mask;
- :mod:`robmrag.retrieval.cascade`: :class:`Retriever` (built once per process) ->
  :class:`RetrievalResult` with a JSON-serialisable :class:`RetrievalTrace`;
- :mod:`robmrag.retrieval.calibrate`: calibration of ``tau_imd`` on a KB;
- :mod:`robmrag.retrieval.bench`: timings per level and vs KB size (``robmrag bench retrieval``);
- :mod:`robmrag.retrieval.figures`: the three-priority figure and priority statistics;
- :mod:`robmrag.retrieval.synthetic`: an in-memory KB for tests and benchmarks.

The query is the instruction text and the observation only; the target's category is never an
input (the released code passes it; here it is used only by the after-the-fact analysis
:func:`robmrag.retrieval.figures.retrieval_stats`).
"""

from robmrag.retrieval.cascade import Query, Retriever, group_key, method_retriever
from robmrag.retrieval.config import RetrievalConfig
from robmrag.retrieval.imd import instance_matching_distance, masked_cells
from robmrag.retrieval.trace import (
    PRIORITY_CROSS,
    PRIORITY_DENSE,
    PRIORITY_NONE,
    PRIORITY_SPARSE,
    RetrievalResult,
    RetrievalTrace,
)

__all__ = [
    "PRIORITY_CROSS",
    "PRIORITY_DENSE",
    "PRIORITY_NONE",
    "PRIORITY_SPARSE",
    "Query",
    "RetrievalConfig",
    "RetrievalResult",
    "RetrievalTrace",
    "Retriever",
    "method_retriever",
    "group_key",
    "instance_matching_distance",
    "masked_cells",
]
