"""The ``evaluate`` section of ``params.yaml``."""

from __future__ import annotations

from dataclasses import dataclass, field

from robmrag.errors import ConfigError
from robmrag.generate.registry import pose_generator_names

#: Table 1's settings: ``zero_shot`` (``evaluate.zero_shot_generator``), ``zero_shot_mllm`` (the
#: MLLM with retrieval and no pose training: the paper's zero-shot row), ``all`` and ``local``
#: (after LoRA fine-tuning).
SETTINGS = ("zero_shot", "zero_shot_mllm", "all", "local")
#: Generators the zero-shot setting may run (never fine-tuned on poses).
GENERATORS = pose_generator_names(zero_shot_only=True)


@dataclass(frozen=True)
class EvaluateConfig:
    """The evaluations of the paper's Table 1.

    Attributes:
        zero_shot_generator: Generator of the zero-shot setting, a registered generator not
            fine-tuned on poses: ``transfer`` (the training-free transfer generator, the honest
            embedded zero-shot method), ``mllm`` (the MLLM after its generic pre-training only)
            or ``qwen2vl`` (``ablate.qwen2vl_checkpoint``).
        checkpoint: A local Qwen2-VL-class checkpoint for the ``mllm`` generator; ``null`` uses the
            embedded model that the ``pretrain`` stage writes (``data/pretrain/seed<s>/model``).
        n_boot: Bootstrap resamples of the pooled intervals.
        workers: Worker processes (``null``: ``base.workers``).
        gallery_per_category: Episodes per category whose pictures (observation, reference,
            refined view, the frame after the pull) the zero-shot and All evaluations keep for
            the report's gallery (:mod:`robmrag.evaluate.cases`); 0: none.
    """

    zero_shot_generator: str = "transfer"
    checkpoint: str | None = None
    n_boot: int = 1000
    workers: int | None = None
    gallery_per_category: int = 2

    def __post_init__(self) -> None:
        if self.zero_shot_generator not in GENERATORS:
            raise ConfigError("evaluate.zero_shot_generator", f"one of {list(GENERATORS)}",
                              got=self.zero_shot_generator)
        if self.n_boot < 10:
            raise ConfigError("evaluate.n_boot", "an integer >= 10", got=self.n_boot)
        if self.workers is not None and self.workers < 1:
            raise ConfigError("evaluate.workers", "null or an integer >= 1", got=self.workers)
        if self.gallery_per_category < 0:
            raise ConfigError("evaluate.gallery_per_category", "an integer >= 0",
                              got=self.gallery_per_category)


@dataclass(frozen=True)
class BaselinesConfig:
    """The baselines Table 1 measures beside RobMRAG (``baseline@<method>`` stages).

    Attributes:
        methods: Registry names of :mod:`robmrag.methods` to evaluate (``robmrag methods`` lists
            them); each becomes one DVC stage.
        episodes_per_category: A fixed, seeded subset of the test episodes per category (the
            same for every baseline; ``null``: every test episode).
        subset_seed: Seed of that subset.
        options: ``{method: {option: value}}``, each method's typed options.
        learn: The learned baselines to train (``learn@<method>`` stages; their data sizes and
            training steps are their options).
        n_boot: Bootstrap resamples of the intervals.
        workers: Worker processes (``null``: ``base.workers``).
    """

    methods: tuple[str, ...] = ("random_pixel", "depth_heuristic", "random_reference", "ram")
    episodes_per_category: int | None = None
    subset_seed: int = 0
    options: dict = field(default_factory=dict)
    learn: tuple[str, ...] = ()
    n_boot: int = 1000
    workers: int | None = None

    def __post_init__(self) -> None:
        from robmrag.methods import get_method

        for m in self.learn:
            if m not in ("where2act", "flowbot3d"):
                raise ConfigError("baselines.learn", "learned pixel baselines among "
                                  "['flowbot3d', 'where2act']", got=m)
        # the finetune stage trains manipllm's adapter beside RobMRAG's
        missing = [m for m in self.methods if get_method(m).trained and m not in self.learn
                   and m != "manipllm"]
        if missing:
            raise ConfigError("baselines.learn", f"every trained method of baselines.methods "
                              f"(missing {missing}: nothing would train it)", got=self.learn)

        for m in self.methods:
            try:
                get_method(m)
            except ConfigError:
                from robmrag.methods import list_methods

                raise ConfigError("baselines.methods", "registered method names among "
                                  f"{[e.name for e in list_methods()]}", got=m) from None
        unknown = sorted(set(self.options) - set(self.methods) - set(self.learn))
        if unknown:
            raise ConfigError(f"baselines.options.{unknown[0]}", "options of a method listed in "
                              "baselines.methods", got=self.options[unknown[0]])
        for m, opts in self.options.items():
            from robmrag.methods.registry import method_config

            if not isinstance(opts, dict):
                raise ConfigError(f"baselines.options.{m}", "a mapping of options", got=opts)
            method_config(get_method(m), opts, f"baselines.options.{m}")
        if self.episodes_per_category is not None and self.episodes_per_category < 1:
            raise ConfigError("baselines.episodes_per_category", "null or an integer >= 1",
                              got=self.episodes_per_category)
        if self.n_boot < 10:
            raise ConfigError("baselines.n_boot", "an integer >= 10", got=self.n_boot)
        if self.workers is not None and self.workers < 1:
            raise ConfigError("baselines.workers", "null or an integer >= 1", got=self.workers)
