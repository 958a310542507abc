"""The ranking levels of the retrieval, registered in order: one ranking for every user.

After the textual level has chosen the candidate records (BM25 priorities, the dense fallback,
the cross-source scope), the cascade narrows and orders them by these levels, in registration
order, each switched by a flag of the ``retrieval`` section:

1. ``visual`` (``use_cosine``): global image cosine between the query's observation and each
   candidate's ``visual_field`` image; keeps the best ``top_n``;
2. ``imd`` (``use_imd``): the Instance Matching Distance between the query's instance cells and
   each candidate's; keeps the best ``imd_top_k``.

The same :func:`rank` orders the cascade's candidates at test time
(:mod:`robmrag.retrieval.cascade`), the fine-tuning references of each train record
(:mod:`robmrag.generate.datasets`) and the held-out-instance replay that calibrates ``tau_imd``
(:mod:`robmrag.retrieval.calibrate`); each supplies its features through :class:`LevelInputs`
(encoded at test time, stored in the KB for the other two).

>>> [lv.name for lv in RANKING_LEVELS.values()]
['visual', 'imd']

A new level is one :func:`register_ranking_level` call with a switch of the ``retrieval``
section; every user of :func:`rank` then applies it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from robmrag.retrieval.imd import instance_matching_distance


class LevelInputs(Protocol):
    """The features one query's ranking reads (candidates are row indices of the caller's)."""

    def query_global(self) -> np.ndarray:
        """Unit global image feature of the query observation, ``(D,)``."""
        ...

    def candidate_visual(self, rows: np.ndarray) -> np.ndarray:
        """Unit global features of the candidates' ``visual_field`` images, ``(n, D)``."""
        ...

    def query_cells(self) -> np.ndarray:
        """Unit dense features of the query's instance cells, ``(m, C)``."""
        ...

    def candidate_cells(self, row: int) -> np.ndarray:
        """Unit dense features of one candidate's instance cells, ``(m', C)``."""
        ...


@dataclass(frozen=True)
class RankingLevel:
    """One registered level.

    Attributes:
        name: The level's name (trace key and timing key).
        switch: The ``retrieval`` flag that turns it on.
        score: The name of its per-candidate score.
        higher_is_better: Whether candidates are sorted by descending score.
        keep: ``cfg -> how many to keep`` (``None``: all).
        scores: ``(inputs, rows, cfg) -> (n,) scores``.
    """

    name: str
    switch: str
    score: str
    higher_is_better: bool
    keep: Callable[[Any], int | None]
    scores: Callable[[LevelInputs, np.ndarray, Any], np.ndarray]


#: The registered levels, in the order they apply.
RANKING_LEVELS: dict[str, RankingLevel] = {}


def register_ranking_level(level: RankingLevel) -> RankingLevel:
    """Append ``level`` to :data:`RANKING_LEVELS` (names are unique)."""
    if level.name in RANKING_LEVELS:
        raise ValueError(f"ranking level {level.name!r} registered twice")
    RANKING_LEVELS[level.name] = level
    return level


def active_levels(cfg: Any) -> list[RankingLevel]:
    """The levels whose switch is on in ``cfg`` (a ``retrieval`` section), in order."""
    return [lv for lv in RANKING_LEVELS.values() if getattr(cfg, lv.switch)]


@dataclass
class LevelOutcome:
    """What one level did: how many candidates came in, which it kept and their scores."""

    name: str
    n_in: int
    rows: np.ndarray
    scores: dict[str, np.ndarray]
    seconds: float


@dataclass
class Ranking:
    """The candidates after every active level, best first.

    Attributes:
        rows: The kept candidates (the caller's row indices), best first.
        scores: Every score carried along (``carry`` and each level's), aligned with ``rows``.
        levels: What each active level did, in order.
    """

    rows: np.ndarray
    scores: dict[str, np.ndarray] = field(default_factory=dict)
    levels: list[LevelOutcome] = field(default_factory=list)


def rank(inputs: LevelInputs, rows: Sequence[int] | np.ndarray, cfg: Any,
         carry: Mapping[str, np.ndarray] | None = None,
         keep: Mapping[str, int | None] | None = None) -> Ranking:
    """Order ``rows`` by every active level of ``cfg``.

    Args:
        inputs: The query's and the candidates' features.
        rows: The candidates (the textual level's output), in their incoming order.
        cfg: The ``retrieval`` section (switches, ``top_n``, ``imd_top_k``, ``imd_reduce``).
        carry: Scores of ``rows`` from before (the text level's), reordered with them.
        keep: Per-level overrides of how many to keep (``None``: all), e.g. ``{"imd": None}``
            for every candidate in IMD order.

    Returns:
        The ranking; ties keep the incoming order (stable sorts).
    """
    import time

    cur = np.asarray(rows, np.int64)
    scores = {k: np.asarray(v) for k, v in (carry or {}).items()}
    outcomes: list[LevelOutcome] = []
    for lv in active_levels(cfg):
        t0 = time.perf_counter()
        n_in = len(cur)
        s = np.asarray(lv.scores(inputs, cur, cfg), np.float64) if n_in else np.zeros(0)
        order = np.argsort(-s if lv.higher_is_better else s, kind="stable")
        k = keep[lv.name] if keep and lv.name in keep else lv.keep(cfg)
        if k is not None:
            order = order[:k]
        cur = cur[order]
        scores = {name: v[order] for name, v in scores.items()}
        scores[lv.score] = s[order]
        outcomes.append(LevelOutcome(lv.name, n_in, cur, dict(scores),
                                     time.perf_counter() - t0))
    return Ranking(cur, scores, outcomes)


# ----------------------------------------------------------------------------------- levels


def _visual_scores(inputs: LevelInputs, rows: np.ndarray, cfg: Any) -> np.ndarray:
    return inputs.candidate_visual(rows) @ inputs.query_global()


def _imd_scores(inputs: LevelInputs, rows: np.ndarray, cfg: Any) -> np.ndarray:
    qc = inputs.query_cells()
    return np.array([instance_matching_distance(qc, inputs.candidate_cells(int(i)),
                                                cfg.imd_reduce) for i in rows], np.float64)


register_ranking_level(RankingLevel(
    "visual", switch="use_cosine", score="image_cosine", higher_is_better=True,
    keep=lambda cfg: int(cfg.top_n), scores=_visual_scores))
register_ranking_level(RankingLevel(
    "imd", switch="use_imd", score="imd", higher_is_better=False,
    keep=lambda cfg: int(cfg.imd_top_k), scores=_imd_scores))
