"""RobMRAG's pose generators, registered by name: the one list every stage and report reads.

A generator is the last step of RobMRAG (after retrieval and refinement): it turns the
observation and the (refined) reference into a pose. Each entry says

- ``kind``: what it consumes (``transfer``: the reference image and pose, matched densely onto
  the observation; ``mllm``: the prompt of :mod:`robmrag.generate.prompt`, answered by an MLLM);
- ``fine_tuned``: whether it was trained on poses (the All / Local settings) or is zero-shot;
- ``per_seed(P)``: whether it is a model of ``base.train_seeds`` (one run per training seed);
- ``resolve(P, seed, what)``: the checkpoint and adapter it loads, or
  :class:`GeneratorUnavailable` with the reason (a missing model is a recorded skip, not a crash);
- ``label``: what reports call it, stand-ins named as such.

>>> from robmrag.generate.registry import pose_generator, pose_generator_names
>>> pose_generator_names()
('transfer', 'mllm', 'mllm_lora', 'qwen2vl')
>>> pose_generator("mllm_lora").fine_tuned
True

Adding a generator is one :func:`register_pose_generator` call (and, for a new ``kind``, its
builder in :data:`BUILDERS`). Nothing here imports torch: building is lazy.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any


class GeneratorUnavailable(LookupError):
    """A registered generator has no model here (the reason is the message)."""


@dataclass(frozen=True)
class Resolved:
    """What one generator loads for one training seed.

    Attributes:
        checkpoint: The MLLM checkpoint folder (``None`` for the transfer generator).
        adapter: The LoRA adapter folder, or ``None``.
        setting: ``zero_shot`` (never trained on poses) or ``all`` (fine-tuned on poses).
    """

    checkpoint: str | None = None
    adapter: str | None = None
    setting: str = "zero_shot"


@dataclass(frozen=True)
class PoseGeneratorEntry:
    """One registered generator (module docstring)."""

    name: str
    kind: str
    label: str
    fine_tuned: bool
    per_seed: Callable[[Any], bool]
    resolve: Callable[[Any, int, str], Resolved]


#: The registered generators, in registration (report) order.
POSE_GENERATORS: dict[str, PoseGeneratorEntry] = {}


def register_pose_generator(name: str, *, kind: str, label: str, fine_tuned: bool,
                            per_seed: Callable[[Any], bool]
                            ) -> Callable[[Callable[[Any, int, str], Resolved]],
                                          Callable[[Any, int, str], Resolved]]:
    """Register the decorated ``resolve(P, seed, what) -> Resolved`` as generator ``name``."""
    if kind not in BUILDERS:
        raise ValueError(f"generator {name!r}: unknown kind {kind!r}; expected one of "
                         f"{sorted(BUILDERS)}")

    def deco(fn: Callable[[Any, int, str], Resolved]) -> Callable[[Any, int, str], Resolved]:
        if name in POSE_GENERATORS:
            raise ValueError(f"pose generator {name!r} registered twice")
        POSE_GENERATORS[name] = PoseGeneratorEntry(name, kind, label, fine_tuned, per_seed, fn)
        return fn

    return deco


def pose_generator(name: str) -> PoseGeneratorEntry:
    """The entry of ``name``.

    Raises:
        KeyError: ``name`` is not registered (the message lists those that are).
    """
    if name not in POSE_GENERATORS:
        raise KeyError(f"unknown pose generator {name!r}; registered: {list(POSE_GENERATORS)}")
    return POSE_GENERATORS[name]


def pose_generator_names(zero_shot_only: bool = False) -> tuple[str, ...]:
    """The registered names (only those not fine-tuned on poses with ``zero_shot_only``)."""
    return tuple(n for n, e in POSE_GENERATORS.items() if not (zero_shot_only and e.fine_tuned))


# ----------------------------------------------------------------------------------- builders


def _build_transfer(P: Any, spec: Any, dense_encoder: Callable[[], Any]) -> Any:
    from robmrag.generate.transfer import TransferGenerator

    return TransferGenerator(dense_encoder())


def _build_mllm(P: Any, spec: Any, dense_encoder: Callable[[], Any]) -> Any:
    from robmrag.generate.config import GeneratorConfig
    from robmrag.generate.mllm import MLLMGenerator, load_mllm

    base = getattr(P, "generator", None) or GeneratorConfig()
    if base.backend == "openai":  # the model runs behind an OpenAI-compatible server
        from robmrag.generate.openai_client import OpenAIGenerator

        return OpenAIGenerator(base, fine_tuned=spec.adapter is not None)
    if not spec.checkpoint:
        raise ValueError(f"method {spec.name}: generator {spec.generator!r} needs a checkpoint")
    gcfg = dataclasses.replace(base, checkpoint=spec.checkpoint, adapter=spec.adapter)
    bundle = load_mllm(spec.checkpoint, adapter=spec.adapter, device=gcfg.device,
                       dtype=gcfg.dtype, attn_implementation=gcfg.attn_implementation)
    return MLLMGenerator(gcfg, bundle=bundle)


#: ``kind -> build(P, spec, dense_encoder)``: the generator object of a kind.
BUILDERS: dict[str, Callable[[Any, Any, Callable[[], Any]], Any]] = {
    "transfer": _build_transfer,
    "mllm": _build_mllm,
}


def build_pose_generator(P: Any, spec: Any, dense_encoder: Callable[[], Any]) -> Any:
    """The generator object of ``spec.generator`` (with ``spec.checkpoint`` / ``adapter``)."""
    return BUILDERS[pose_generator(spec.generator).kind](P, spec, dense_encoder)


def _unavailable(fn: Callable[[], Path]) -> Path:
    try:
        return fn()
    except FileNotFoundError as e:
        raise GeneratorUnavailable(str(e)) from e


# ----------------------------------------------------------------------------------- entries


@register_pose_generator(
    "transfer", kind="transfer", fine_tuned=False, per_seed=lambda P: False,
    label="training-free transfer generator (zero-shot)")
def _resolve_transfer(P: Any, seed: int, what: str) -> Resolved:
    return Resolved()


@register_pose_generator(
    "mllm", kind="mllm", fine_tuned=False,
    per_seed=lambda P: not getattr(getattr(P, "evaluate", None), "checkpoint", None),
    label="embedded MLLM, pre-trained only (zero-shot; stand-in for Qwen2-VL-7B)")
def _resolve_mllm(P: Any, seed: int, what: str) -> Resolved:
    from robmrag.generate.checkpoints import base_checkpoint

    if P.evaluate.checkpoint:
        return Resolved(checkpoint=str(P.evaluate.checkpoint))
    try:
        return Resolved(checkpoint=str(base_checkpoint(P, seed, what)))
    except FileNotFoundError as e:
        raise GeneratorUnavailable(f"{e} (or set evaluate.checkpoint)") from e


@register_pose_generator(
    "mllm_lora", kind="mllm", fine_tuned=True, per_seed=lambda P: True,
    label="embedded MLLM + LoRA (All; stand-in for Qwen2-VL-7B + LoRA)")
def _resolve_mllm_lora(P: Any, seed: int, what: str) -> Resolved:
    from robmrag.generate.checkpoints import adapter, base_checkpoint

    ckpt = _unavailable(lambda: base_checkpoint(P, seed, what))
    ad = _unavailable(lambda: adapter(P, seed, what))
    return Resolved(checkpoint=str(ckpt), adapter=str(ad), setting="all")


@register_pose_generator(
    "qwen2vl", kind="mllm", fine_tuned=False, per_seed=lambda P: False,
    label="local Qwen2-VL checkpoint")
def _resolve_qwen2vl(P: Any, seed: int, what: str) -> Resolved:
    ckpt, ad = P.ablate.qwen2vl_checkpoint, P.ablate.qwen2vl_adapter
    if not ckpt:
        raise GeneratorUnavailable("no local Qwen2-VL checkpoint given "
                                   "(ablate.qwen2vl_checkpoint: null)")
    if not Path(ckpt).exists():
        raise GeneratorUnavailable(f"ablate.qwen2vl_checkpoint {ckpt} does not exist")
    if ad and not Path(ad).exists():
        raise GeneratorUnavailable(f"ablate.qwen2vl_adapter {ad} does not exist")
    return Resolved(checkpoint=str(ckpt), adapter=ad or None,
                    setting="all" if ad else "zero_shot")
