"""The ``evaluate`` section of ``params.yaml``."""

from __future__ import annotations

from dataclasses import dataclass

from robmrag.errors import ConfigError

SETTINGS = ("zero_shot", "all", "local")
GENERATORS = ("transfer", "mllm")


@dataclass(frozen=True)
class EvaluateConfig:
    """The evaluations of the paper's Table 1.

    Attributes:
        zero_shot_generator: Generator of the zero-shot setting: ``transfer`` (the training-free
            transfer generator, the honest embedded zero-shot method) or ``mllm`` (the MLLM
            after its generic pre-training only: never trained on poses).
        checkpoint: A local Qwen2-VL-class checkpoint for the ``mllm`` generator; ``null`` uses the
            embedded model that the ``pretrain`` stage writes (``data/pretrain/seed<s>/model``).
        n_boot: Bootstrap resamples of the pooled intervals.
        workers: Worker processes (``null``: ``base.workers``).
    """

    zero_shot_generator: str = "transfer"
    checkpoint: str | None = None
    n_boot: int = 1000
    workers: int | None = None

    def __post_init__(self) -> None:
        if self.zero_shot_generator not in GENERATORS:
            raise ConfigError("evaluate.zero_shot_generator", f"one of {GENERATORS}",
                              got=self.zero_shot_generator)
        if self.n_boot < 10:
            raise ConfigError("evaluate.n_boot", "an integer >= 10", got=self.n_boot)
        if self.workers is not None and self.workers < 1:
            raise ConfigError("evaluate.workers", "null or an integer >= 1", got=self.workers)
