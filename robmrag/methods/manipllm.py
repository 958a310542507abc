"""The ManipLLM-style baseline: the embedded MLLM fine-tuned on the same data as RobMRAG's, with no
reference in the prompt (the ``finetune`` stage trains its adapter beside RobMRAG's,
``finetune.no_reference_steps``); also Table 2's "w/o retrieval" row."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from robmrag.methods.registry import NoOptions, register_method
from robmrag.sim.types import EpisodeSpec, Observation, PoseAction


def _adapter(P: Any, seed: int) -> Path:
    from robmrag.generate.checkpoints import finetune_dir

    return finetune_dir(P, seed) / "adapter_noref"


class ManipLLMStyle:
    """The MLLM of a training seed with its no-reference adapter: observation and instruction in,
    the pose out through the one answer parser."""

    def __init__(self, P: Any, spec: Any) -> None:
        from robmrag.generate.checkpoints import base_checkpoint
        from robmrag.generate.config import GeneratorConfig
        from robmrag.generate.mllm import MLLMGenerator, load_mllm
        from robmrag.methods.registry import get_method

        self.P, self.spec, self.entry = P, spec, get_method("manipllm")
        self.seed = int(P.base.train_seeds[0] if spec.seed is None else spec.seed)
        ckpt = base_checkpoint(P, self.seed, "manipllm")
        ad = _adapter(P, self.seed)
        if not (ad / "adapter_config.json").is_file():
            raise FileNotFoundError(f"manipllm: no no-reference adapter of training seed "
                                    f"{self.seed} at {ad}: set finetune.no_reference_steps > 0 "
                                    "and run the finetune stage")
        gcfg = dataclasses.replace(getattr(P, "generator", None) or GeneratorConfig(),
                                   checkpoint=str(ckpt), adapter=str(ad))
        bundle = load_mllm(ckpt, adapter=ad, device=gcfg.device, dtype=gcfg.dtype,
                           attn_implementation=gcfg.attn_implementation)
        self.generator = MLLMGenerator(gcfg, bundle=bundle)
        self._desc = f"embedded MLLM {ckpt} + no-reference LoRA {ad}, {gcfg.decoding} decoding"

    def backends(self) -> dict[str, str]:
        return {"generator": self._desc}

    def describe(self) -> dict[str, str]:
        return {"method": self.spec.name, "stands_in_for": self.entry.stands_in_for,
                "differs": self.entry.differs, **self.backends()}

    def predict(self, obs: Observation, episode: EpisodeSpec) -> tuple[PoseAction | None, dict]:
        from robmrag.generate.prompt import GenerationInput

        g = self.generator.generate(GenerationInput(observation=obs.rgb,
                                                    instruction=episode.instruction))
        info = {"method": self.spec.name, "backends": self.backends(), "answer": g.text,
                "parse_ok": g.parse.ok}
        if not g.parse.ok:
            return None, {**info, "error": f"unparseable answer: {g.parse.error}"}
        return g.parse.action, info


def _weights(P: Any, seed: int) -> list[Path]:
    from robmrag.generate.checkpoints import pretrain_dir

    return [p for p in (pretrain_dir(P, seed), _adapter(P, seed)) if p.is_dir()]


@register_method("manipllm", summary="the embedded MLLM fine-tuned on the same poses with no "
                                     "reference in its prompt",
                 stands_in_for="ManipLLM (Li et al. 2024); Table 2's w/o retrieval",
                 differs="the embedded Qwen2-VL-class MLLM for LLaMA-Adapter; LoRA + a pose head; "
                         "no chain-of-thought and no active impedance adaptation",
                 trained=True, weights=_weights)
def _manipllm(P: Any, spec: Any, cfg: NoOptions) -> ManipLLMStyle:
    return ManipLLMStyle(P, spec)
