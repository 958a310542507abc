"""The MLLM generator: a local Qwen2-VL-class checkpoint answering a :class:`GenerationInput`.

:class:`MLLMGenerator` loads any Qwen2-VL or Qwen2.5-VL checkpoint folder through transformers
(``local_files_only=True``: it never touches the network), optionally with a LoRA adapter and a
pose head (:func:`robmrag.generate.train.save_finetuned`), builds the chat message
``[image(s)..., text]`` from :func:`~robmrag.generate.prompt.build_prompt`, decodes greedily and
returns the raw text with its :func:`~robmrag.generate.answer.parse_answer` result (and the pose
head's prediction when there is a head). The embedded small model
(:func:`robmrag.generate.embedded.build_embedded`) goes through exactly the same code.

Processor loading, in order:

1. a folder written by this project (``processor_class: ImageOnlyQwen2VLProcessor``) is loaded
   by that class;
2. otherwise ``AutoProcessor`` (the stock ``Qwen2VLProcessor`` / ``Qwen2_5_VLProcessor``; it
   needs torchvision for its video processor);
3. if that fails or gives no image processor: ``Qwen2VLImageProcessorPil`` from the folder's
   ``preprocessor_config.json`` plus its tokenizer and chat template, in an
   :class:`~robmrag.generate.embedded.ImageOnlyQwen2VLProcessor` (images only, which is all
   RobMRAG feeds).

The sequence helpers (:func:`encode_prompt`, :func:`collate`) are shared with training, so the
model sees the same tokens in both.
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from transformers import LogitsProcessorList

from robmrag.errors import RobMRAGError
from robmrag.generate.answer import ParseResult, parse_answer
from robmrag.generate.config import GeneratorConfig
from robmrag.generate.embedded import (
    META_FILE,
    POSE_HEAD_FILE,
    ImageOnlyQwen2VLProcessor,
    PoseHead,
    read_meta,
    write_meta,
)
from robmrag.generate.prompt import GenerationInput, build_prompt
from robmrag.sim.types import PoseAction

#: Model classes by ``config.json`` ``model_type``.
MODEL_TYPES = {
    "qwen2_vl": "Qwen2VLForConditionalGeneration",
    "qwen2_5_vl": "Qwen2_5_VLForConditionalGeneration",
}
#: Batch keys the model's ``forward`` takes.
MODEL_KEYS = ("input_ids", "attention_mask", "mm_token_type_ids", "pixel_values",
              "image_grid_thw")


class CheckpointError(RobMRAGError, FileNotFoundError):
    """A checkpoint (or adapter) folder is missing or unusable; the message says what to get."""


def _download_hint(path: Path) -> str:
    return (
        f"Download Qwen/Qwen2-VL-7B-Instruct (the paper's model; Qwen/Qwen2.5-VL-7B-Instruct for "
        f"the backbone ablation) on a machine with internet, e.g. `huggingface-cli download "
        f"Qwen/Qwen2-VL-7B-Instruct --local-dir {path}`, and put the folder (config.json, "
        f"*.safetensors, tokenizer.json, preprocessor_config.json, chat_template.json) at "
        f"{path}; or build the embedded small model there with "
        f"robmrag.generate.embedded.build_embedded({str(path)!r}). Nothing is downloaded here."
    )


def check_checkpoint(path: str | Path) -> Path:
    """Check that ``path`` holds a Qwen2-VL-class checkpoint; return it resolved.

    Raises:
        CheckpointError: No folder, no ``config.json``, no weights, no tokenizer, or a model
            type other than ``qwen2_vl`` / ``qwen2_5_vl``; the message says what to download
            and where to put it.
    """
    p = Path(path).expanduser()
    if not p.is_dir():
        raise CheckpointError(f"no MLLM checkpoint folder at {p}. {_download_hint(p)}")
    if not (p / "config.json").is_file():
        raise CheckpointError(f"{p} has no config.json, so it is not a transformers "
                              f"checkpoint. {_download_hint(p)}")
    if not any(p.glob("*.safetensors")) and not any(p.glob("*.bin")):
        raise CheckpointError(f"{p} has no weights (*.safetensors / *.bin): the download is "
                              f"incomplete. {_download_hint(p)}")
    if not (p / "tokenizer.json").is_file() and not (p / "vocab.json").is_file():
        raise CheckpointError(f"{p} has no tokenizer (tokenizer.json). {_download_hint(p)}")
    mt = json.loads((p / "config.json").read_text()).get("model_type")
    if mt not in MODEL_TYPES:
        raise CheckpointError(f"{p} holds a {mt!r} model; expected one of {sorted(MODEL_TYPES)} "
                              f"(a Qwen2-VL-class checkpoint). {_download_hint(p)}")
    return p


def resolve_device(name: str = "auto") -> torch.device:
    """``auto`` -> CUDA when available, else CPU; anything else as given."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def resolve_dtype(name: str, device: torch.device) -> torch.dtype:
    """``auto`` -> bfloat16 on CUDA (float16 if bf16 is unsupported), float32 on CPU."""
    if name == "auto":
        if device.type == "cuda":
            return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
        return torch.float32
    return {"float32": torch.float32, "bfloat16": torch.bfloat16,
            "float16": torch.float16}[name]


def _chat_template(folder: Path, tokenizer: Any) -> str | None:
    t = getattr(tokenizer, "chat_template", None)
    if t:
        return str(t)
    if (folder / "chat_template.jinja").is_file():
        return (folder / "chat_template.jinja").read_text()
    if (folder / "chat_template.json").is_file():
        return str(json.loads((folder / "chat_template.json").read_text())["chat_template"])
    return None


def load_processor(path: str | Path) -> Any:
    """The processor of a checkpoint folder (see the module docstring for the order tried)."""
    p = Path(path)
    pc = p / "processor_config.json"
    if pc.is_file():
        cls_name = json.loads(pc.read_text()).get("processor_class")
        if cls_name == ImageOnlyQwen2VLProcessor.__name__:
            return ImageOnlyQwen2VLProcessor.from_pretrained(str(p), local_files_only=True)
    try:
        from transformers import AutoProcessor

        proc = AutoProcessor.from_pretrained(str(p), local_files_only=True)
        if getattr(proc, "image_processor", None) is not None and hasattr(proc, "tokenizer"):
            return proc
    except Exception:  # noqa: BLE001 - e.g. no torchvision for the video processor
        pass
    from transformers import AutoTokenizer
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import (
        Qwen2VLImageProcessorPil,
    )

    if not (p / "preprocessor_config.json").is_file():
        raise CheckpointError(f"{p} has no preprocessor_config.json (image processor). "
                              f"{_download_hint(p)}")
    ip = Qwen2VLImageProcessorPil.from_pretrained(str(p), local_files_only=True)
    tok = AutoTokenizer.from_pretrained(str(p), local_files_only=True)
    template = _chat_template(p, tok)
    if template is None:
        raise CheckpointError(f"{p} has no chat template (chat_template.json / .jinja or in "
                              f"tokenizer_config.json). {_download_hint(p)}")
    return ImageOnlyQwen2VLProcessor(ip, tok, chat_template=template)


@dataclass
class MLLMBundle:
    """A loaded MLLM: model (maybe PEFT-wrapped), processor, optional pose head.

    Attributes:
        model: A Qwen2-VL-class ``...ForConditionalGeneration`` or a ``PeftModel`` around one.
        processor: Its processor (image processor + tokenizer + chat template).
        pose_head: The pose head, or ``None``.
        image_side: Square side images are resized to, or ``None`` (the processor decides).
        meta: Provenance written to ``robmrag_mllm.json`` (size, seed, training stages).
    """

    model: Any
    processor: Any
    pose_head: PoseHead | None = None
    image_side: int | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def tokenizer(self) -> Any:
        """The processor's tokenizer."""
        return self.processor.tokenizer

    @property
    def device(self) -> torch.device:
        """Device of the model's parameters."""
        return next(self.model.parameters()).device

    def save(self, out_dir: str | Path) -> Path:
        """Write a full checkpoint folder (``from_pretrained``-loadable) and return it.

        Raises:
            ValueError: The model is PEFT-wrapped (save its adapter with
                :func:`robmrag.generate.train.save_finetuned`, or merge it first).
        """
        from peft import PeftModel

        if isinstance(self.model, PeftModel):
            raise ValueError("this bundle holds a LoRA-wrapped model: save the adapter with "
                             "robmrag.generate.train.save_finetuned (or merge_and_unload first)")
        from robmrag.generate.vision import save_tower

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        # a pretrained tower: its projector beside the model, its backbone stays in its package
        state = save_tower(self.model, out)
        self.model.save_pretrained(str(out), state_dict=state)
        self.processor.save_pretrained(str(out))
        if self.pose_head is not None:
            self.pose_head.save(out)
        write_meta(out, {**self.meta, "image_side": self.image_side})
        return out


def _from_pretrained_quiet(cls: Any, path: str, kwargs: dict[str, Any], quiet: bool) -> Any:
    """``cls.from_pretrained``; with ``quiet``, without the missing-weights report of the stock
    vision tower that a pretrained tower replaces (:func:`robmrag.generate.vision.load_tower`)."""
    from transformers.utils import logging as hf_logging

    if not quiet:
        return cls.from_pretrained(path, **kwargs)
    level = hf_logging.get_verbosity()
    hf_logging.set_verbosity_error()
    try:
        return cls.from_pretrained(path, **kwargs)
    finally:
        hf_logging.set_verbosity(level)


def load_mllm(checkpoint: str | Path, adapter: str | Path | None = None, device: str = "auto",
              dtype: str = "auto", attn_implementation: str | None = None) -> MLLMBundle:
    """Load a checkpoint folder (and optional LoRA adapter + pose head) offline.

    Args:
        checkpoint: Checkpoint folder (see :func:`check_checkpoint`).
        adapter: LoRA adapter folder (``adapter_config.json`` + weights; its ``pose_head.pt``,
            if any, replaces the checkpoint's), or ``None``.
        device: As :attr:`GeneratorConfig.device`.
        dtype: As :attr:`GeneratorConfig.dtype`.
        attn_implementation: As :attr:`GeneratorConfig.attn_implementation`.

    Returns:
        The bundle, in eval mode on ``device``.

    Raises:
        CheckpointError: A missing or unusable checkpoint or adapter folder.
    """
    import transformers

    p = check_checkpoint(checkpoint)
    dev = resolve_device(device)
    dt = resolve_dtype(dtype, dev)
    mt = json.loads((p / "config.json").read_text())["model_type"]
    cls = getattr(transformers, MODEL_TYPES[mt])
    kwargs: dict[str, Any] = {"local_files_only": True, "dtype": dt}
    if attn_implementation is not None:
        kwargs["attn_implementation"] = attn_implementation
    from robmrag.generate.vision import STOCK, VISION_META_KEY, load_tower

    meta = read_meta(p)
    tower = meta.get(VISION_META_KEY, STOCK)
    # a pretrained tower: the stock ViT's weights are absent by design (it is replaced below)
    model = _from_pretrained_quiet(cls, str(p), kwargs, quiet=tower != STOCK).to(dev).eval()
    processor = load_processor(p)
    load_tower(model, processor, p, tower)
    model.eval()
    head = PoseHead.load(p) if (p / POSE_HEAD_FILE).is_file() else None
    if adapter is not None:
        a = Path(adapter).expanduser()
        if not (a / "adapter_config.json").is_file():
            raise CheckpointError(f"no LoRA adapter at {a} (adapter_config.json missing); write "
                                  f"one with robmrag.generate.train.save_finetuned")
        from peft import PeftModel

        model = PeftModel.from_pretrained(model, str(a), is_trainable=False).to(dev).eval()
        if (a / POSE_HEAD_FILE).is_file():
            head = PoseHead.load(a)
        meta = {**meta, **{k: v for k, v in read_meta(a).items() if k != "image_side"}}
    if head is not None:
        head = head.to(dev).eval()
    return MLLMBundle(model=model, processor=processor, pose_head=head,
                      image_side=meta.get("image_side"), meta=meta)


# ---------------------------------------------------------------------------------------------
# Sequences
# ---------------------------------------------------------------------------------------------


def prepare_images(images: Sequence[np.ndarray], side: int | None) -> list[Any]:
    """RGB arrays -> PIL images, resized to ``side`` x ``side`` (bicubic) when ``side`` is set."""
    from PIL import Image

    out = []
    for a in images:
        im = Image.fromarray(np.ascontiguousarray(a, dtype=np.uint8), mode="RGB")
        if side is not None and im.size != (side, side):
            im = im.resize((side, side), Image.Resampling.BICUBIC)
        out.append(im)
    return out


def chat_text(processor: Any, user_text: str, n_images: int) -> str:
    """The chat-formatted prompt as a string.

    The user turn holds ``n_images`` images then the text, followed by the assistant header;
    each image is one ``<|image_pad|>`` (the processor expands it to the image's tokens).
    """
    content: list[dict[str, str]] = [{"type": "image"} for _ in range(n_images)]
    content.append({"type": "text", "text": user_text})
    messages = [{"role": "user", "content": content}]
    return str(processor.apply_chat_template(messages, tokenize=False,
                                             add_generation_prompt=True))


def encode_prompt(processor: Any, user_text: str, images: Sequence[np.ndarray],
                  image_side: int | None = None) -> dict[str, torch.Tensor]:
    """Tokenise one chat prompt with its images (unpadded, 1D token fields).

    Returns:
        ``input_ids``, ``attention_mask``, ``mm_token_type_ids`` (1D), ``pixel_values``
        (patches, dim), ``image_grid_thw`` (images, 3), ``prompt_len`` (0-d).
    """
    text = chat_text(processor, user_text, len(images))
    pil = prepare_images(images, image_side)
    enc = processor(text=[text], images=pil or None, return_tensors="pt")
    ids = enc["input_ids"][0]
    out = {
        "input_ids": ids,
        "attention_mask": enc["attention_mask"][0],
        "mm_token_type_ids": (enc["mm_token_type_ids"][0] if "mm_token_type_ids" in enc
                              else torch.zeros_like(ids)),
        "prompt_len": torch.tensor(int(ids.numel())),
    }
    if pil:
        out["pixel_values"] = enc["pixel_values"]
        out["image_grid_thw"] = enc["image_grid_thw"]
    return out


_PAD_VALUES = {"attention_mask": 0, "mm_token_type_ids": 0, "labels": -100, "weights": 0.0}


def collate(items: Sequence[dict[str, torch.Tensor]], pad_id: int,
            padding_side: str = "right") -> dict[str, torch.Tensor]:
    """Pad the 1D token fields of encoded samples and concatenate their image fields.

    ``last_prompt_index`` (B,) is the position of each sample's last prompt token in the
    padded batch (what the pose head reads).

    Args:
        items: Outputs of :func:`encode_prompt` (maybe with ``labels`` / ``weights`` appended
            after the prompt).
        pad_id: Token id of padding.
        padding_side: ``right`` (training) or ``left`` (generation).

    Returns:
        The batch.
    """
    if padding_side not in ("left", "right"):
        raise ValueError(f"padding_side must be 'left' or 'right', got {padding_side!r}")
    n = max(int(it["input_ids"].numel()) for it in items)
    out: dict[str, torch.Tensor] = {}
    keys = [k for k in ("input_ids", "attention_mask", "mm_token_type_ids", "labels", "weights")
            if k in items[0]]
    for k in keys:
        rows = []
        for it in items:
            v = it[k]
            pad = torch.full((n - v.numel(),), _PAD_VALUES.get(k, pad_id), dtype=v.dtype)
            rows.append(torch.cat([v, pad] if padding_side == "right" else [pad, v]))
        out[k] = torch.stack(rows)
    last = []
    for it in items:
        pl = int(it["prompt_len"])
        left_pad = 0 if padding_side == "right" else n - int(it["input_ids"].numel())
        last.append(left_pad + pl - 1)
    out["last_prompt_index"] = torch.tensor(last)
    if any("pixel_values" in it for it in items):
        out["pixel_values"] = torch.cat([it["pixel_values"] for it in items
                                         if "pixel_values" in it])
        out["image_grid_thw"] = torch.cat([it["image_grid_thw"] for it in items
                                           if "image_grid_thw" in it])
    return out


def model_inputs(batch: dict[str, torch.Tensor], device: torch.device,
                 dtype: torch.dtype) -> dict[str, torch.Tensor]:
    """The model's forward keyword arguments of a collated batch, on ``device``."""
    out = {k: batch[k].to(device) for k in MODEL_KEYS if k in batch}
    if "pixel_values" in out:
        out["pixel_values"] = out["pixel_values"].to(dtype)
    return out


def model_dtype(model: Any) -> torch.dtype:
    """Floating dtype of the model's parameters."""
    for prm in model.parameters():
        if prm.is_floating_point():
            return prm.dtype
    return torch.float32


# ---------------------------------------------------------------------------------------------
# Generator
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GenerationResult:
    """One answer.

    Attributes:
        text: The raw generated text (special tokens removed).
        parse: Its :func:`~robmrag.generate.answer.parse_answer` result (point in pixels of
            the input's ``size``).
        head_action: The pose head's prediction (pixels), or ``None`` without a head.
        n_new_tokens: Tokens generated (up to the end token).
        seconds: Wall time of the batch this answer was generated in, divided by its size.
    """

    text: str
    parse: ParseResult
    head_action: PoseAction | None = None
    n_new_tokens: int = 0
    seconds: float = 0.0

    @property
    def action(self) -> PoseAction | None:
        """The parsed action, or ``None`` when the answer did not parse."""
        return self.parse.action


class MLLMGenerator:
    """Greedy answers of a local Qwen2-VL-class checkpoint (or the embedded model)."""

    def __init__(self, cfg: GeneratorConfig | None = None, bundle: MLLMBundle | None = None
                 ) -> None:
        """Load ``cfg.checkpoint`` (+ ``cfg.adapter``), or wrap an already loaded bundle.

        Args:
            cfg: Settings (default :class:`GeneratorConfig`).
            bundle: A loaded bundle (e.g. straight from training); ``cfg.checkpoint`` is then
                not read.

        Raises:
            CheckpointError: A missing or unusable checkpoint; the message says what to
                download and where to put it.
        """
        self.cfg = cfg or GeneratorConfig()
        if bundle is None:
            if self.cfg.checkpoint is None:
                raise CheckpointError(
                    "generator.checkpoint is null (the pipeline's embedded model): give the "
                    "checkpoint folder, e.g. data/pretrain/seed0/model written by the pretrain stage, "
                    "or pass a loaded bundle")
            bundle = load_mllm(self.cfg.checkpoint, self.cfg.adapter, self.cfg.device,
                               self.cfg.dtype, self.cfg.attn_implementation)
        self.bundle = bundle
        self.image_side = self.cfg.image_side or bundle.image_side
        tok = bundle.tokenizer
        self.pad_id = int(tok.pad_token_id if tok.pad_token_id is not None else tok.eos_token_id)
        self._constraint: Any = None  # the answer_format logits processor, built once

    @property
    def device(self) -> torch.device:
        """The model's device."""
        return self.bundle.device

    def _generation_config(self) -> Any:
        gc = copy.deepcopy(self.bundle.model.generation_config)
        gc.do_sample = False
        gc.num_beams = 1
        gc.temperature = None
        gc.top_p = None
        gc.top_k = None
        gc.max_new_tokens = self.cfg.max_new_tokens
        gc.max_length = None
        gc.pad_token_id = self.pad_id
        if gc.eos_token_id is None:
            gc.eos_token_id = self.bundle.tokenizer.eos_token_id
        return gc

    def _answer_constraint(self, prompt_length: int, eos: int | list[int]) -> Any:
        """The answer-format logits processor for a batch whose prompts have this length (its
        per-state masks are kept across batches)."""
        from robmrag.generate.constrained import AnswerFormatLogitsProcessor

        eos_ids = eos if isinstance(eos, list) else [eos]
        if self._constraint is None:
            self._constraint = AnswerFormatLogitsProcessor(self.bundle.tokenizer, prompt_length,
                                                           eos_ids)
        self._constraint.prompt_length = prompt_length
        return self._constraint

    def generate(self, inp: GenerationInput) -> GenerationResult:
        """Answer one input."""
        return self.generate_batch([inp])[0]

    def generate_batch(self, inputs: Sequence[GenerationInput]) -> list[GenerationResult]:
        """Answer several inputs, ``cfg.batch_size`` at a time (left padding).

        Args:
            inputs: The inputs.

        Returns:
            One result per input, in order.
        """
        results: list[GenerationResult] = []
        bs = self.cfg.batch_size
        for i in range(0, len(inputs), bs):
            results += self._generate_chunk(list(inputs[i:i + bs]))
        return results

    def _generate_encoded(self, encs: list[dict[str, torch.Tensor]], constrained: bool,
                          max_new_tokens: int | None = None, want_head: bool = False
                          ) -> tuple[list[list[int]], Any]:
        """Greedy continuations of encoded prompts (left-padded into one batch): each row's new
        token ids up to and including its end token, and the pose-head input (or ``None``)."""
        b = self.bundle
        batch = collate(encs, self.pad_id, padding_side="left")
        kw = model_inputs(batch, self.device, model_dtype(b.model))
        gc = self._generation_config()
        if max_new_tokens is not None:
            gc.max_new_tokens = int(max_new_tokens)
        gc.return_dict_in_generate = True
        gc.output_hidden_states = want_head
        extra: dict[str, Any] = {}
        if constrained:
            extra["logits_processor"] = LogitsProcessorList(
                [self._answer_constraint(kw["input_ids"].shape[1], gc.eos_token_id)])
        with torch.inference_mode():
            out = b.model.generate(**kw, generation_config=gc, **extra)
        new = out.sequences[:, kw["input_ids"].shape[1]:]
        eos = gc.eos_token_id
        eos_ids = set(eos if isinstance(eos, list) else [eos])
        rows = []
        for j in range(new.shape[0]):
            ids = new[j].tolist()
            n = next((k + 1 for k, t in enumerate(ids) if t in eos_ids), len(ids))
            rows.append(ids[:n])
        hidden = out.hidden_states[0][-1][:, -1] if want_head else None
        return rows, hidden

    def decode(self, ids: Sequence[int]) -> str:
        """The answer text of generated token ids (special tokens removed)."""
        return str(self.bundle.tokenizer.decode(list(ids), skip_special_tokens=True)).strip()

    def complete(self, user_text: str, images: Sequence[np.ndarray], constrained: bool,
                 max_new_tokens: int | None = None) -> tuple[str, int, int]:
        """Answer one chat prompt (text + images) as the local path answers a
        :class:`GenerationInput`: ``(text, prompt tokens, new tokens)``. What an
        OpenAI-compatible server over this model runs (:mod:`robmrag.serve.openai_server`)."""
        enc = encode_prompt(self.bundle.processor, user_text, images, image_side=self.image_side)
        rows, _ = self._generate_encoded([enc], constrained, max_new_tokens)
        return self.decode(rows[0]), int(enc["prompt_len"]), len(rows[0])

    def _generate_chunk(self, chunk: list[GenerationInput]) -> list[GenerationResult]:
        b = self.bundle
        t0 = time.perf_counter()
        encs = [encode_prompt(b.processor, *build_prompt(inp), image_side=self.image_side)
                for inp in chunk]
        want_h = b.pose_head is not None
        rows, hidden = self._generate_encoded(encs, self.cfg.decoding == "answer_format",
                                              want_head=want_h)
        heads: list[PoseAction | None] = [None] * len(chunk)
        if want_h:
            assert b.pose_head is not None
            with torch.inference_mode():
                pred = b.pose_head(hidden)  # the last prompt token of each row
            heads = [pred.actions(*inp.size)[j] for j, inp in enumerate(chunk)]
        dt = (time.perf_counter() - t0) / len(chunk)
        results = []
        for j, inp in enumerate(chunk):
            text = self.decode(rows[j])
            h_, w_ = inp.size
            res = parse_answer(text, h_, w_, point_scale=self.cfg.point_scale,  # type: ignore[arg-type]
                               pick=self.cfg.pick)  # type: ignore[arg-type]
            results.append(GenerationResult(text, res, heads[j], len(rows[j]), dt))
        return results


__all__ = [
    "META_FILE",
    "CheckpointError",
    "GenerationResult",
    "MLLMBundle",
    "MLLMGenerator",
    "check_checkpoint",
    "collate",
    "encode_prompt",
    "load_mllm",
    "load_processor",
]
