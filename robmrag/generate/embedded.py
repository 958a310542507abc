"""The embedded small MLLM: a randomly initialised Qwen2-VL-class model that trains on a CPU.

No Qwen2-VL weights can be had here (OFFLINE.md), so the project ships the *architecture*: a
``Qwen2VLForConditionalGeneration`` built from a small ``Qwen2VLConfig``, a byte-level BPE
tokenizer trained offline on the project's own prompt/answer corpus, an image processor that
needs no torchvision, and a pose head. Saved with ``save_pretrained`` it is a checkpoint folder
that :class:`robmrag.generate.mllm.MLLMGenerator` loads exactly like a real one.

Pieces:

- :func:`build_tokenizer`: byte-level BPE, digits split one per token, the Qwen2-VL special
  tokens (``<|endoftext|>``, ``<|im_start|>``, ``<|im_end|>``, ``<|vision_start|>``,
  ``<|vision_end|>``, ``<|image_pad|>``, ``<|video_pad|>``) and ``<mask>`` added first (ids 0..7),
  saved as ``tokenizer.json`` + ``tokenizer_config.json``;
- :class:`ImageOnlyQwen2VLProcessor`: ``Qwen2VLProcessor`` declaring only an image processor
  (``Qwen2VLImageProcessorPil``) and a tokenizer; the stock one cannot be built without a video
  processor, which needs torchvision;
- :func:`build_small_qwen2vl`: the model, in sizes ``xs`` / ``s`` / ``m`` (:data:`SIZES`);
- :class:`PoseHead`: an MLP on the final hidden state of the **last prompt token** (the token
  before the answer; causal attention makes it a function of the images and the prompt only)
  predicting the normalised contact ``(row, col)`` (sigmoid) and unit up / forward directions;
  saved as ``pose_head.pt``;
- :func:`build_embedded`: all of the above into one checkpoint folder, with the stock vision
  tower or a pretrained one (:mod:`robmrag.generate.vision`: frozen EfficientNet-Lite0 behind a
  trained projector, the pipeline's default).

Images are resized to ``image_side`` x ``image_side`` (a multiple of 28: patch 14, merge 2);
112 gives 16 visual tokens per image.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn
from transformers.models.qwen2_vl.processing_qwen2_vl import Qwen2VLProcessor

from robmrag.sim.types import PoseAction

if TYPE_CHECKING:
    from robmrag.generate.mllm import MLLMBundle

#: Special tokens, added first (ids 0..7) in this order.
SPECIAL_TOKENS = (
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|image_pad|>",
    "<|video_pad|>",
    "<mask>",
)

#: Qwen2-VL's chat template without its default system message (shorter sequences).
CHAT_TEMPLATE = (
    "{% for message in messages %}<|im_start|>{{ message['role'] }}\n"
    "{% if message['content'] is string %}{{ message['content'] }}"
    "{% else %}{% for content in message['content'] %}"
    "{% if content['type'] == 'image' or 'image' in content %}"
    "<|vision_start|><|image_pad|><|vision_end|>"
    "{% elif 'text' in content %}{{ content['text'] }}{% endif %}{% endfor %}{% endif %}"
    "<|im_end|>\n{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)

#: Model sizes: text hidden / layers / heads / kv heads / MLP width; vision depth / width.
#: Parameter counts (with the default 2,048-token vocabulary) are in the comments.
SIZES: dict[str, dict[str, int]] = {
    # ~1.5M parameters
    "xs": dict(hidden=128, layers=2, heads=4, kv_heads=2, intermediate=384,
               vision_depth=2, vision_dim=128, vision_heads=4),
    # ~9M
    "s": dict(hidden=256, layers=4, heads=8, kv_heads=4, intermediate=1024,
              vision_depth=4, vision_dim=256, vision_heads=8),
    # ~45M
    "m": dict(hidden=512, layers=8, heads=8, kv_heads=4, intermediate=2048,
              vision_depth=6, vision_dim=384, vision_heads=8),
}

#: The file of the pose head inside a checkpoint or adapter folder.
POSE_HEAD_FILE = "pose_head.pt"
#: The file of the project's own settings of a checkpoint (image side, size, provenance).
META_FILE = "robmrag_mllm.json"


# ---------------------------------------------------------------------------------------------
# Tokenizer
# ---------------------------------------------------------------------------------------------


def build_tokenizer(corpus_texts: Iterable[str], out_dir: str | Path | None = None,
                    vocab_size: int = 2048, min_frequency: int = 2) -> Any:
    """Train a byte-level BPE tokenizer offline and wrap it as a transformers tokenizer.

    Digits are split one per token (so every number character is its own token: the masked-
    number loss and the answer format are character-exact); the special tokens of
    :data:`SPECIAL_TOKENS` get ids 0..7. ``eos`` is ``<|im_end|>`` and ``pad`` is
    ``<|endoftext|>``, as in Qwen2-VL-Instruct. Byte-level means any text round-trips.

    Args:
        corpus_texts: Texts to learn merges from (prompts, answers, questions, category names;
            see :func:`default_corpus`).
        out_dir: Folder to save ``tokenizer.json`` + ``tokenizer_config.json`` in (then
            ``AutoTokenizer.from_pretrained(out_dir)`` works), or ``None``.
        vocab_size: Largest vocabulary (the corpus may yield fewer merges).
        min_frequency: Fewest occurrences of a merged pair.

    Returns:
        The transformers fast tokenizer.
    """
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.Sequence([
        pre_tokenizers.Digits(individual_digits=True),
        pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=True),
    ])
    tok.decoder = decoders.ByteLevel()
    tok.post_processor = processors.ByteLevel(trim_offsets=False)
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size, min_frequency=min_frequency, special_tokens=list(SPECIAL_TOKENS),
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False,
    )
    tok.train_from_iterator(list(corpus_texts), trainer)
    for i, t in enumerate(SPECIAL_TOKENS):
        assert tok.token_to_id(t) == i, f"special token {t} got id {tok.token_to_id(t)}"
    fast = PreTrainedTokenizerFast(
        tokenizer_object=tok, eos_token="<|im_end|>", pad_token="<|endoftext|>",
        mask_token="<mask>", model_max_length=32768, padding_side="right",
        clean_up_tokenization_spaces=False,
    )
    fast.chat_template = CHAT_TEMPLATE
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        fast.save_pretrained(str(out_dir))
    return fast


def default_corpus(n_prompts: int = 200, seed: int = 0) -> list[str]:
    """The project's prompt/answer corpus for :func:`build_tokenizer`.

    Prompts from :func:`~robmrag.generate.prompt.build_prompt` (with and without a reference,
    with and without a completion frame, with random reference values), canonical answers with
    random values, the masked-number question, the pretraining questions and answers and the
    30 categories' names, nouns and part names.

    Args:
        n_prompts: Prompts (and answers) generated.
        seed: Seed of the random values.

    Returns:
        The texts.
    """
    from robmrag.assets import all_categories, make_instruction
    from robmrag.generate.answer import format_answer
    from robmrag.generate.prompt import GenerationInput, build_prompt
    from robmrag.generate.train import AFFORDANCE_QUESTION, MLM_QUESTION, NAMING_QUESTIONS

    rng = np.random.default_rng(seed)
    cats = all_categories()
    texts: list[str] = []
    for c in cats:
        texts.append(" ".join([c.name, *c.names, *c.parts]))
    img = np.zeros((28, 28, 3), np.uint8)
    for i in range(n_prompts):
        c = cats[i % len(cats)]
        instr = make_instruction(c.name, c.parts[int(rng.integers(len(c.parts)))], rng)
        up, fwd = _random_frame(rng)
        act = PoseAction((float(rng.uniform(0, 336)), float(rng.uniform(0, 336))), up, fwd)
        kind = i % 4
        inp = GenerationInput(
            observation=img, instruction=instr,
            reference_image=None if kind == 0 else img,
            completion_image=img if kind == 2 else None,
            reference_contact=None if kind == 0 else
            (float(rng.uniform()), float(rng.uniform())),
            reference_up=None if kind in (0, 3) else up,
            reference_forward=None if kind in (0, 3) else fwd,
            object_name=c.names[0] if i % 2 else None,
        )
        ans = format_answer(act, 336, 336)
        texts += [build_prompt(inp)[0], ans, MLM_QUESTION.format(masked=ans)]
        texts += [q for q in NAMING_QUESTIONS]
        r, cc = rng.uniform(size=2)
        texts += [AFFORDANCE_QUESTION.format(row=r, col=cc), "yes", "no", c.names[0]]
    return texts


def _random_frame(rng: np.random.Generator) -> tuple[tuple[float, float, float],
                                                     tuple[float, float, float]]:
    """A random unit up and a unit forward orthogonal to it."""
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    f = rng.normal(size=3)
    f -= f.dot(u) * u
    f /= np.linalg.norm(f)
    return (float(u[0]), float(u[1]), float(u[2])), (float(f[0]), float(f[1]), float(f[2]))


# ---------------------------------------------------------------------------------------------
# Processor
# ---------------------------------------------------------------------------------------------


class ImageOnlyQwen2VLProcessor(Qwen2VLProcessor):
    """``Qwen2VLProcessor`` with only an image processor and a tokenizer (no torchvision).

    Load it by its own class (``ImageOnlyQwen2VLProcessor.from_pretrained``), not through
    ``AutoProcessor`` (which maps the config to the stock processor and its video processor).
    """

    def __init__(self, image_processor: Any = None, tokenizer: Any = None,
                 chat_template: str | None = None, **kwargs: Any) -> None:
        """Build it from an image processor and a tokenizer.

        Args:
            image_processor: A Qwen2-VL image processor (``Qwen2VLImageProcessorPil``).
            tokenizer: The tokenizer (with ``<|image_pad|>``).
            chat_template: A Jinja chat template (``None``: the tokenizer's).
            **kwargs: Passed on to ``ProcessorMixin``.
        """
        if chat_template is None and tokenizer is not None:
            chat_template = getattr(tokenizer, "chat_template", None)
        super().__init__(image_processor, tokenizer, None, chat_template=chat_template,
                         **kwargs)


def make_image_processor(image_side: int | None = None, **kwargs: Any) -> Any:
    """A ``Qwen2VLImageProcessorPil`` (PIL backend: no torchvision).

    Args:
        image_side: Fix every (square) image to this side (multiple of 28) through
            ``min_pixels = max_pixels = side**2``; ``None`` keeps the Qwen2-VL defaults.
        **kwargs: Other image-processor settings.

    Returns:
        The image processor.
    """
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import (
        Qwen2VLImageProcessorPil,
    )

    if image_side is not None:
        if image_side % 28:
            raise ValueError(f"image_side must be a multiple of 28, got {image_side}")
        kwargs = {"min_pixels": image_side * image_side, "max_pixels": image_side * image_side,
                  **kwargs}
    return Qwen2VLImageProcessorPil(**kwargs)


# ---------------------------------------------------------------------------------------------
# Model
# ---------------------------------------------------------------------------------------------


def build_small_qwen2vl(size: str = "xs", tokenizer: Any = None, vocab_size: int | None = None,
                        seed: int = 0, **overrides: int) -> Any:
    """A randomly initialised ``Qwen2VLForConditionalGeneration`` of size ``xs``/``s``/``m``.

    ``mrope_section`` is set to sum to ``head_dim / 2`` and the vision merger outputs the text
    hidden size (both required by the architecture).

    Args:
        size: A key of :data:`SIZES`.
        tokenizer: The tokenizer (gives the vocabulary size and the special-token ids); without
            it ``vocab_size`` is needed and the ids of :data:`SPECIAL_TOKENS` are used.
        vocab_size: Vocabulary size (default: ``len(tokenizer)``).
        seed: Seed of the random weights.
        **overrides: Replace entries of the size's :data:`SIZES` row (e.g. ``layers=1``).

    Returns:
        The model (float32, eval mode).
    """
    from transformers import Qwen2VLConfig, Qwen2VLForConditionalGeneration

    if size not in SIZES:
        raise ValueError(f"unknown size {size!r}: expected one of {sorted(SIZES)}")
    unknown = sorted(set(overrides) - set(SIZES[size]))
    if unknown:
        raise ValueError(f"unknown size overrides {unknown}: expected keys of "
                         f"{sorted(SIZES[size])}")
    s = {**SIZES[size], **overrides}
    ids = {t: i for i, t in enumerate(SPECIAL_TOKENS)}
    if tokenizer is not None:
        ids = {t: int(tokenizer.convert_tokens_to_ids(t)) for t in SPECIAL_TOKENS}
        vocab_size = vocab_size or len(tokenizer)
    if vocab_size is None:
        raise ValueError("give a tokenizer or a vocab_size")
    if s["hidden"] % s["heads"] or s["heads"] % s["kv_heads"]:
        raise ValueError(f"hidden {s['hidden']} / heads {s['heads']} / kv_heads "
                         f"{s['kv_heads']} do not divide")
    half = s["hidden"] // s["heads"] // 2
    t_sec = half // 4
    hw = (half - t_sec) // 2
    mrope = [half - 2 * hw, hw, hw]  # sums to head_dim / 2 (Qwen2-VL: [16, 24, 24] of 64)
    cfg = Qwen2VLConfig(
        text_config=dict(
            vocab_size=vocab_size, hidden_size=s["hidden"], intermediate_size=s["intermediate"],
            num_hidden_layers=s["layers"], num_attention_heads=s["heads"],
            num_key_value_heads=s["kv_heads"], max_position_embeddings=4096,
            rope_parameters={"rope_type": "default", "mrope_section": mrope,
                             "rope_theta": 10000.0},
            bos_token_id=None, eos_token_id=ids["<|im_end|>"],
            pad_token_id=ids["<|endoftext|>"], tie_word_embeddings=False,
        ),
        vision_config=dict(
            depth=s["vision_depth"], embed_dim=s["vision_dim"], hidden_size=s["hidden"],
            num_heads=s["vision_heads"], mlp_ratio=2, in_channels=3, patch_size=14,
            spatial_merge_size=2, temporal_patch_size=2,
        ),
        image_token_id=ids["<|image_pad|>"], video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"], vision_end_token_id=ids["<|vision_end|>"],
        tie_word_embeddings=False,
    )
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = Qwen2VLForConditionalGeneration(cfg)
    gc = model.generation_config
    gc.eos_token_id = ids["<|im_end|>"]
    gc.pad_token_id = ids["<|endoftext|>"]
    gc.bos_token_id = None
    gc.do_sample = False
    return model.eval()


def text_hidden_size(model: Any) -> int:
    """The language model's hidden size of a (possibly PEFT-wrapped) Qwen2-VL-class model."""
    cfg = model.config
    tc = getattr(cfg, "text_config", None)
    return int(getattr(tc, "hidden_size", None) or cfg.hidden_size)


# ---------------------------------------------------------------------------------------------
# Pose head
# ---------------------------------------------------------------------------------------------


@dataclass
class PoseHeadOutput:
    """A batch of pose-head predictions.

    Attributes:
        point: (B, 2) normalised ``(row / H, col / W)`` in (0, 1).
        up: (B, 3) unit up directions (camera frame).
        forward: (B, 3) unit forward directions (not yet orthogonalised to up).
    """

    point: torch.Tensor
    up: torch.Tensor
    forward: torch.Tensor

    def actions(self, height: int, width: int) -> list[PoseAction]:
        """The predictions as actions (pixels; forward orthogonalised to up when possible)."""
        out = []
        for p, u, f in zip(self.point.detach().cpu().double().tolist(),
                           self.up.detach().cpu().double().tolist(),
                           self.forward.detach().cpu().double().tolist(), strict=True):
            d = sum(a * b for a, b in zip(f, u, strict=True))
            fo = [a - d * b for a, b in zip(f, u, strict=True)]
            n = math.sqrt(sum(x * x for x in fo))
            fo = [x / n for x in fo] if n > 1e-6 else f
            out.append(PoseAction(
                (min(p[0] * height, height - 1.0), min(p[1] * width, width - 1.0)),
                (u[0], u[1], u[2]), (fo[0], fo[1], fo[2]),
            ))
        return out


class PoseHead(nn.Module):
    """MLP from the last prompt token's final hidden state to a contact point and two directions.

    ``LayerNorm -> Linear(in, hidden) -> GELU -> Linear(hidden, hidden) -> GELU ->
    Linear(hidden, 8)``; outputs 0-1 are the point logits (sigmoid), 2-4 the up direction and
    5-7 the forward direction (each L2-normalised). Always float32.
    """

    def __init__(self, in_dim: int, hidden: int = 256) -> None:
        """Build it.

        Args:
            in_dim: Hidden size of the language model.
            hidden: Width of the MLP.
        """
        super().__init__()
        self.in_dim, self.hidden = int(in_dim), int(hidden)
        self.net = nn.Sequential(
            nn.LayerNorm(self.in_dim), nn.Linear(self.in_dim, self.hidden), nn.GELU(),
            nn.Linear(self.hidden, self.hidden), nn.GELU(), nn.Linear(self.hidden, 8),
        )

    def forward(self, h: torch.Tensor) -> PoseHeadOutput:
        """Predict from hidden states.

        Args:
            h: (B, in_dim) hidden states (any float dtype; computed in float32).

        Returns:
            The predictions.
        """
        o = self.net(h.float())
        return PoseHeadOutput(
            point=torch.sigmoid(o[:, :2]),
            up=nn.functional.normalize(o[:, 2:5], dim=-1, eps=1e-6),
            forward=nn.functional.normalize(o[:, 5:8], dim=-1, eps=1e-6),
        )

    def save(self, out_dir: str | Path) -> Path:
        """Write ``pose_head.pt`` (sizes + state dict) into ``out_dir``; return its path."""
        path = Path(out_dir) / POSE_HEAD_FILE
        path.parent.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().cpu() for k, v in self.state_dict().items()}
        torch.save({"in_dim": self.in_dim, "hidden": self.hidden, "state_dict": state}, path)
        return path

    @classmethod
    def load(cls, folder: str | Path, map_location: str | torch.device = "cpu") -> PoseHead:
        """Read the ``pose_head.pt`` of ``folder`` (weights only; no pickled code)."""
        blob = torch.load(Path(folder) / POSE_HEAD_FILE, map_location=map_location,
                          weights_only=True)
        head = cls(int(blob["in_dim"]), int(blob["hidden"]))
        head.load_state_dict(blob["state_dict"])
        return head.eval()


# ---------------------------------------------------------------------------------------------
# The whole embedded checkpoint
# ---------------------------------------------------------------------------------------------


def count_parameters(model: nn.Module, trainable_only: bool = False) -> int:
    """Number of (trainable) parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def build_embedded(out_dir: str | Path | None = None, size: str = "xs", image_side: int = 112,
                   corpus_texts: Sequence[str] | None = None, vocab_size: int = 2048,
                   pose_head_hidden: int = 256, seed: int = 0, vision: str = "qwen2vl",
                   **overrides: int) -> MLLMBundle:
    """Build (and optionally save) the embedded small MLLM with a fresh tokenizer and pose head.

    Args:
        out_dir: Checkpoint folder to write (``config.json``, ``model.safetensors``,
            ``tokenizer.json``, ``processor_config.json``, ``chat_template.jinja``,
            ``pose_head.pt``, ``robmrag_mllm.json``), or ``None`` to keep it in memory.
        size: A key of :data:`SIZES`.
        image_side: Square image side (multiple of 28).
        corpus_texts: Tokenizer corpus (default: :func:`default_corpus`).
        vocab_size: Largest tokenizer vocabulary.
        pose_head_hidden: Width of the pose head.
        seed: Seed of the weights and the corpus.
        vision: The vision tower (:data:`robmrag.generate.vision.VISION_TOWERS`): ``qwen2vl``
            (the stock ViT, random) or ``effnet-lite0`` (pretrained, frozen, with a projector
            drawn from ``seed``).
        **overrides: Size overrides (see :func:`build_small_qwen2vl`).

    Returns:
        The bundle (model, processor, pose head, image side).
    """
    from robmrag.generate.mllm import MLLMBundle
    from robmrag.generate.vision import VISION_META_KEY, attach_vision_tower

    texts = list(corpus_texts) if corpus_texts is not None else default_corpus(seed=seed)
    tok = build_tokenizer(texts, None, vocab_size=vocab_size)
    proc = ImageOnlyQwen2VLProcessor(make_image_processor(image_side), tok,
                                     chat_template=CHAT_TEMPLATE)
    model = build_small_qwen2vl(size, tok, seed=seed, **overrides)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed + 2)
        attach_vision_tower(model, proc, vision)
        torch.manual_seed(seed + 1)
        head = PoseHead(text_hidden_size(model), pose_head_hidden)
    bundle = MLLMBundle(model=model, processor=proc, pose_head=head.eval(),
                        image_side=image_side,
                        meta={"kind": "embedded", "size": size, "seed": seed,
                              "overrides": dict(overrides), VISION_META_KEY: vision,
                              "parameters": count_parameters(model)})
    if out_dir is not None:
        bundle.save(out_dir)
    return bundle


def write_meta(out_dir: str | Path, meta: dict[str, Any]) -> None:
    """Write :data:`META_FILE` (JSON) into a checkpoint folder."""
    Path(out_dir, META_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


def read_meta(folder: str | Path) -> dict[str, Any]:
    """Read :data:`META_FILE` of a checkpoint folder (``{}`` when absent, e.g. a real Qwen2-VL)."""
    p = Path(folder, META_FILE)
    return json.loads(p.read_text()) if p.is_file() else {}
