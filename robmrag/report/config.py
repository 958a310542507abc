"""The ``report`` section of ``params.yaml``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from robmrag.errors import ConfigError


@dataclass(frozen=True)
class ReportConfig:
    """The paper's tables and figures (``report`` stage).

    Attributes:
        delta: Success threshold of the tables and the figure (one of ``rollout.deltas``; the
            paper's ASR uses 0.01 for the initial pose, 0.1 for sustained motion).
        denominator: ``strict`` (every test episode counts; crashes and unparseable answers are
            failures) or ``compatible`` (only executed pulls, as the released scripts).
        n_boot: Bootstrap resamples of the intervals of the averages.
        paper_results: The paper's reported numbers (a YAML file; shown beside ours, never mixed).
    """

    delta: float = 0.01
    denominator: Literal["strict", "compatible"] = "strict"
    n_boot: int = 1000
    paper_results: str = "robmrag/data/paper_results.yaml"

    def __post_init__(self) -> None:
        """Validate the values (``ConfigError`` naming the key)."""
        if not 0.0 < self.delta < 1.0:
            raise ConfigError("report.delta", "a number in (0, 1)", got=self.delta)
        if self.denominator not in ("strict", "compatible"):
            raise ConfigError("report.denominator", "'strict' or 'compatible'",
                              got=self.denominator)
        if self.n_boot < 10:
            raise ConfigError("report.n_boot", "an integer >= 10", got=self.n_boot)
