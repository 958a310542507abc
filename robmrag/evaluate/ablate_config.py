"""The ``ablate`` section of ``params.yaml``: the paper's Table 2 rows and the top-n / K sweeps.

Every ablation cell is one ``items`` entry ``<group>-<value>`` and one DVC stage
(``ablate@<item>``, ``foreach`` over ``ablate.items``):

- ``components-<c>`` (Table 2 top block), ``c`` in :data:`COMPONENTS`: ``no_retrieval`` (vision
  only: the ManipLLM-style baseline, the embedded MLLM fine-tuned on the same poses with no
  reference; the transfer generator cannot run without one), ``text_cos`` (textual retrieval + CosSim, IMD off), ``text_imd`` (textual retrieval
  + IMD, CosSim off), ``text_cos_imd`` (both, refinement off: K = 0), ``full`` (with the 3D-aware
  pose refinement, ``refine.k``). The rows with a reference run ``components_backbone``; with
  ``mllm_lora`` (the default) every row is the same embedded MLLM fine-tuned on the same poses for
  the same steps, with or without references: one generator, as in the paper (whose rows are
  the zero-shot Qwen2-VL; the embedded model cannot pose zero-shot);
- ``backbones-<b>`` (Table 2 bottom block), ``b`` a generator of
  :mod:`robmrag.generate.registry`: ``transfer`` (the
  training-free transfer generator), ``mllm`` (the embedded MLLM after pre-training only,
  ``data/pretrain/seed<s>/model``), ``mllm_lora`` (the same + the LoRA adapter, ``data/finetune/seed<s>/adapter``),
  ``qwen2vl`` (a local Qwen2-VL checkpoint, ``qwen2vl_checkpoint``; skipped with a recorded reason
  when none is given);
- ``top_n-<n>`` and ``k-<K>``: the sweeps of the paper's figure, on the SEEN test split.

Ablations may run on a fixed, seeded subset of the test episodes (``episodes_per_category`` per
category, drawn with ``subset_seed``); every table states it.
"""

from __future__ import annotations

from dataclasses import dataclass

from robmrag.errors import ConfigError
from robmrag.generate.registry import pose_generator_names

#: Item groups, in report order.
GROUPS = ("components", "backbones", "top_n", "k")
#: Table 2's component rows, in the paper's order.
COMPONENTS = ("no_retrieval", "text_cos", "text_imd", "text_cos_imd", "full")
#: Table 2's backbone rows: every registered pose generator.
BACKBONES = pose_generator_names()


@dataclass(frozen=True)
class AblateItem:
    """One ablation cell, parsed from ``<group>-<value>``.

    Attributes:
        name: The item as written (``top_n-5``); names outputs and the DVC stage.
        group: One of :data:`GROUPS`.
        value: The component / backbone name, or the sweep value (an int for ``top_n`` / ``k``).
    """

    name: str
    group: str
    value: str | int


def parse_item(name: str) -> AblateItem:
    """Parse ``<group>-<value>`` (``components-full``, ``backbones-mllm``, ``top_n-5``, ``k-6``).

    Raises:
        ConfigError: An unknown group or value.
    """
    group, sep, value = name.partition("-")
    if not sep or group not in GROUPS:
        raise ConfigError("ablate.items", f"'<group>-<value>' with group in {list(GROUPS)}",
                          got=name)
    if group == "components":
        if value not in COMPONENTS:
            raise ConfigError("ablate.items", f"components-<one of {list(COMPONENTS)}>", got=name)
        return AblateItem(name, group, value)
    if group == "backbones":
        if value not in BACKBONES:
            raise ConfigError("ablate.items", f"backbones-<one of {list(BACKBONES)}>", got=name)
        return AblateItem(name, group, value)
    if not value.isdigit():
        raise ConfigError("ablate.items", f"{group}-<a non-negative integer>", got=name)
    v = int(value)
    if group == "top_n" and v < 1:
        raise ConfigError("ablate.items", "top_n-<an integer >= 1>", got=name)
    return AblateItem(name, group, v)


@dataclass(frozen=True)
class AblateConfig:
    """The ablations (``ablate`` stage, one DVC stage per item).

    Attributes:
        items: The cells to run, ``<group>-<value>`` (see the module docstring); the DVC stage
            iterates over this list.
        episodes_per_category: Test episodes per category of the component and backbone rows
            (``null``: every episode); a fixed, seeded subset.
        sweep_episodes_per_category: The same for the top-n and K sweeps (seen split only).
        categories: Restrict ablations to these categories (empty: all 30).
        subset_seed: Seed of the episode subset (the same subset for every item).
        components_backbone: Generator of the component rows with a reference (one of
            :data:`BACKBONES`); ``no_retrieval`` is always the ManipLLM-style MLLM, so only
            ``mllm_lora`` gives the block one generator (Table 2 says when it does not).
        sweep_backbone: Generator of the top-n and K sweeps (one of :data:`BACKBONES`; the paper
            swept its fine-tuned model).
        qwen2vl_checkpoint: Folder of a local Qwen2-VL checkpoint for ``backbones-qwen2vl``
            (``null``: that row is skipped with a recorded reason).
        qwen2vl_adapter: A LoRA adapter trained on ``qwen2vl_checkpoint`` (``null``: none, the row
            is that checkpoint zero-shot).
        n_boot: Bootstrap resamples of the pooled intervals in the metrics JSON.
        workers: Worker processes (``null``: ``base.workers``).
    """

    items: tuple[str, ...] = ("components-text_cos", "components-text_imd",
                              "components-text_cos_imd", "components-full")
    episodes_per_category: int | None = 3
    sweep_episodes_per_category: int | None = 3
    categories: tuple[str, ...] = ()
    subset_seed: int = 0
    components_backbone: str = "mllm_lora"
    sweep_backbone: str = "transfer"
    qwen2vl_checkpoint: str | None = None
    qwen2vl_adapter: str | None = None
    n_boot: int = 1000
    workers: int | None = None

    def __post_init__(self) -> None:
        """Validate the values (``ConfigError`` naming the key)."""
        object.__setattr__(self, "items", tuple(self.items))
        object.__setattr__(self, "categories", tuple(self.categories))
        if len(set(self.items)) != len(self.items):
            raise ConfigError("ablate.items", "distinct items", got=list(self.items))
        for it in self.items:
            parse_item(it)
        for key in ("episodes_per_category", "sweep_episodes_per_category"):
            v = getattr(self, key)
            if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 1):
                raise ConfigError(f"ablate.{key}", "null or an integer >= 1", got=v)
        if self.categories:
            from robmrag.assets.categories import category_names

            unknown = sorted(set(self.categories) - set(category_names()))
            if unknown:
                raise ConfigError("ablate.categories", "RobMRAG category names", got=unknown)
        if self.components_backbone not in BACKBONES:
            raise ConfigError("ablate.components_backbone", f"one of {list(BACKBONES)}",
                              got=self.components_backbone)
        if self.sweep_backbone not in BACKBONES:
            raise ConfigError("ablate.sweep_backbone", f"one of {list(BACKBONES)}",
                              got=self.sweep_backbone)
        if self.n_boot < 10:
            raise ConfigError("ablate.n_boot", "an integer >= 10", got=self.n_boot)
        if self.workers is not None and self.workers < 1:
            raise ConfigError("ablate.workers", "null or an integer >= 1", got=self.workers)

    def parsed(self) -> list[AblateItem]:
        """The items, parsed, in ``items`` order."""
        return [parse_item(it) for it in self.items]
