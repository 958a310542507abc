"""Settings of the MLLM generator, its generic pretraining and its LoRA fine-tuning.

Three frozen, validated dataclasses, the ``generator``, ``pretrain`` and ``finetune`` sections of
``params.yaml`` (the pattern of :mod:`robmrag.config`):

- :class:`GeneratorConfig`: which local checkpoint (and optional LoRA adapter) answers, on which
  device and dtype, how long answers may be;
- :class:`PretrainConfig`: the generic stage of the embedded model (object naming and point
  affordance questions, never a pose);
- :class:`FinetuneConfig`: LoRA on the language model with ``L = L_MLM + L_pose``.

Invalid values raise :class:`robmrag.errors.ConfigError` naming the dotted key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from robmrag.errors import ConfigError

#: LoRA targets of the language model's attention (the paper-scale default).
ATTENTION_TARGETS = ("q_proj", "k_proj", "v_proj", "o_proj")
#: LoRA targets for the embedded (randomly initialised) model: attention, MLP and ``lm_head``.
#: Its frozen random output layer bounds the logits (RMS-normalised hidden states times rows of
#: norm ~0.02 * sqrt(d)): with attention-only adapters the answer loss plateaus near 5 nats
#: (xs, measured), with these it falls like full fine-tuning. Still only LoRA adapters train.
EMBEDDED_LORA_TARGETS = (*ATTENTION_TARGETS, "gate_proj", "up_proj", "down_proj", "lm_head")
#: dtypes accepted by :attr:`GeneratorConfig.dtype`.
DTYPES = ("auto", "float32", "bfloat16", "float16")
#: Sizes of the embedded model (the keys of :data:`robmrag.generate.embedded.SIZES`; repeated
#: here so that validating params does not import torch).
EMBEDDED_SIZES = ("xs", "s", "m")
#: The embedded model's vision towers (the keys of robmrag.generate.vision.VISION_TOWERS; kept
#: here so that validating params needs no torch).
VISION_TOWER_NAMES = ("effnet-lite0", "qwen2vl")


def _int_at_least(key: str, v: object, minimum: int) -> None:
    if not isinstance(v, int) or isinstance(v, bool) or v < minimum:
        raise ConfigError(key, f"an integer >= {minimum}", got=v)


def _number_in(key: str, v: object, lo: float, hi: float, *, lo_open: bool = False,
               hi_open: bool = False) -> None:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(float(v))
    if ok:
        x = float(v)  # type: ignore[arg-type]
        ok = (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
    if not ok:
        lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
        raise ConfigError(key, f"a number in {lb}{lo}, {hi}{rb}", got=v)


def _device(key: str, v: object) -> None:
    if not isinstance(v, str) or not (
        v in ("auto", "cpu", "cuda") or (v.startswith("cuda:") and v[5:].isdigit())
    ):
        raise ConfigError(key, "'auto', 'cpu', 'cuda' or 'cuda:N'", got=v)


#: ``generator.decoding`` values.
DECODINGS = ("free", "answer_format")
BACKENDS = ("local", "openai")
STRUCTURED_OUTPUTS = ("guided_regex", "regex", "none")


@dataclass(frozen=True)
class GeneratorConfig:
    """The MLLM that turns a :class:`~robmrag.generate.prompt.GenerationInput` into an answer.

    Attributes:
        checkpoint: Local folder of a Qwen2-VL / Qwen2.5-VL class checkpoint (the paper:
            ``Qwen/Qwen2-VL-7B-Instruct``; the ablation: ``Qwen/Qwen2.5-VL-7B-Instruct``), or of
            the embedded small model (:func:`robmrag.generate.embedded.build_embedded`). Never
            downloaded: a missing folder is an error saying what to put there. ``None`` (the
            pipeline's default): the embedded model that the ``pretrain`` stage builds and
            writes to ``<data_dir>/pretrain/seed<s>/model`` per training seed; a path makes the ``pretrain`` stage skip
            (a real checkpoint is already pretrained) and ``finetune`` / ``evaluate`` use it.
            :class:`~robmrag.generate.mllm.MLLMGenerator` needs a path (or a loaded bundle).
        adapter: Folder of a LoRA adapter (+ ``pose_head.pt``) written by
            :func:`robmrag.generate.train.save_finetuned`, or ``None`` for the base model (in
            the pipeline: ``None`` = the ``finetune`` stage's ``<data_dir>/finetune/seed<s>/adapter``
            for the All / Local settings).
        max_new_tokens: Most tokens generated per answer (the released code: 256).
        batch_size: Inputs generated together (left-padded).
        device: ``auto`` (CUDA when available, else CPU), ``cpu``, ``cuda`` or ``cuda:N``.
        dtype: ``auto`` (bfloat16 on CUDA, float32 on CPU), ``float32``, ``bfloat16`` or
            ``float16``. The pose head always runs in float32.
        image_side: Side in pixels every image is resized to (square, a multiple of 28), or
            ``None`` to leave the size to the checkpoint's image processor (336 x 336 inputs
            are already a multiple of 28).
        attn_implementation: Passed to ``from_pretrained`` (``sdpa``, ``eager``,
            ``flash_attention_2``), or ``None`` for the transformers default.
        point_scale: ``point_scale`` of :func:`robmrag.generate.answer.parse_answer`.
        pick: ``pick`` of :func:`~robmrag.generate.answer.parse_answer`.
        decoding: ``free`` (plain greedy decoding, the paper's) or ``answer_format`` (greedy
            decoding constrained to the canonical answer template: the model writes only the
            numbers; :mod:`robmrag.generate.constrained`). Either way the text is parsed and an
            unparseable answer is a failure.
        backend: ``local`` (the checkpoint runs in this process) or ``openai``: an
            OpenAI-compatible server (vLLM, SGLang, :mod:`robmrag.serve.openai_server`) answers
            over HTTP (:mod:`robmrag.generate.openai_client`); ``checkpoint`` is then not loaded.
        base_url: The server's API root, e.g. ``http://127.0.0.1:8000/v1`` (``openai`` only).
        served_model: The model name the server serves the base model under (zero-shot rows).
        served_adapter: The name the server serves the LoRA adapter under (fine-tuned rows:
            ``vllm serve ... --lora-modules NAME=PATH``); ``null``: ``served_model``.
        api_key_env: The environment variable holding the API key (``null``: no key). The key
            itself never appears in params, logs, rows, metrics or reports.
        timeout_s: Seconds one request may take.
        retries: Further attempts after a timeout, a refused connection or a 429 / 5xx answer
            (with backoff); a request that still fails is a failed episode with the reason.
        structured_output: The request field that carries the answer's regular expression
            (:func:`robmrag.generate.constrained.answer_regex`) with ``decoding:
            answer_format``: ``guided_regex`` (vLLM), ``regex`` (SGLang), or ``none``.
    """

    checkpoint: str | None = "models/Qwen2-VL-7B-Instruct"
    adapter: str | None = None
    max_new_tokens: int = 256
    batch_size: int = 1
    device: str = "auto"
    dtype: str = "auto"
    image_side: int | None = None
    attn_implementation: str | None = None
    point_scale: str = "auto"
    pick: str = "first"
    decoding: str = "free"
    backend: str = "local"
    base_url: str | None = None
    served_model: str | None = None
    served_adapter: str | None = None
    api_key_env: str | None = None
    timeout_s: float = 60.0
    retries: int = 2
    structured_output: str = "guided_regex"

    def __post_init__(self) -> None:
        """Validate the fields."""
        if self.checkpoint is not None and (not isinstance(self.checkpoint, str)
                                            or not self.checkpoint.strip()):
            raise ConfigError("generator.checkpoint", "a local folder path or null",
                              got=self.checkpoint)
        if self.adapter is not None and (not isinstance(self.adapter, str) or not self.adapter):
            raise ConfigError("generator.adapter", "a folder path or null", got=self.adapter)
        _int_at_least("generator.max_new_tokens", self.max_new_tokens, 1)
        _int_at_least("generator.batch_size", self.batch_size, 1)
        _device("generator.device", self.device)
        if self.dtype not in DTYPES:
            raise ConfigError("generator.dtype", "one of " + ", ".join(DTYPES), got=self.dtype)
        if self.image_side is not None:
            _int_at_least("generator.image_side", self.image_side, 28)
            if self.image_side % 28:
                raise ConfigError("generator.image_side",
                                  "a multiple of 28 (patch 14 x merge 2) or null",
                                  got=self.image_side)
        if self.backend not in BACKENDS:
            raise ConfigError("generator.backend", "one of " + ", ".join(BACKENDS),
                              got=self.backend)
        if self.backend == "openai":
            if not (isinstance(self.base_url, str) and self.base_url.startswith(
                    ("http://", "https://"))):
                raise ConfigError("generator.base_url", "the server's API root, e.g. "
                                  "http://127.0.0.1:8000/v1 (generator.backend: openai)",
                                  got=self.base_url)
            if not self.served_model:
                raise ConfigError("generator.served_model", "the model name the server serves "
                                  "(generator.backend: openai)", got=self.served_model)
        if self.api_key_env is not None and not str(self.api_key_env).isidentifier():
            raise ConfigError("generator.api_key_env", "the NAME of an environment variable "
                              "(never the key itself) or null", got="<not shown>")
        _number_in("generator.timeout_s", self.timeout_s, 0.0, 3600.0, lo_open=True)
        _int_at_least("generator.retries", self.retries, 0)
        if self.structured_output not in STRUCTURED_OUTPUTS:
            raise ConfigError("generator.structured_output",
                              "one of " + ", ".join(STRUCTURED_OUTPUTS),
                              got=self.structured_output)
        if self.decoding not in DECODINGS:
            raise ConfigError("generator.decoding", "one of " + ", ".join(DECODINGS),
                              got=self.decoding)
        if self.attn_implementation not in (None, "sdpa", "eager", "flash_attention_2"):
            raise ConfigError("generator.attn_implementation",
                              "null, 'sdpa', 'eager' or 'flash_attention_2'",
                              got=self.attn_implementation)
        if self.point_scale not in ("auto", "normalized", "pixels", "binned"):
            raise ConfigError("generator.point_scale",
                              "one of 'auto', 'normalized', 'pixels', 'binned'",
                              got=self.point_scale)
        if self.pick not in ("first", "last"):
            raise ConfigError("generator.pick", "'first' or 'last'", got=self.pick)


@dataclass(frozen=True)
class PretrainConfig:
    """The generic stage of the embedded model: it learns images and words, never poses.

    Every parameter of the MLLM trains (vision tower or its projector, merger, language model)
    but a pretrained vision backbone, which stays frozen; the pose head does not. The loss is
    the token cross-entropy of the answer (and its ``<|im_end|>``).
    The ``pretrain`` stage also builds the embedded model (``model_size`` ... ``corpus_prompts``)
    and its data from the KB's simulation records (``naming_per_record`` ... ``neg_min_dist``;
    exact rules in :func:`robmrag.generate.datasets.pretrain_examples`).

    Attributes:
        steps: Optimiser steps.
        batch_size: Question/answer pairs per step.
        lr: AdamW learning rate (constant after a linear warm-up).
        warmup_steps: Linear warm-up steps.
        weight_decay: AdamW weight decay.
        max_grad_norm: Gradient clipping norm (0 turns clipping off).
        seed: Seed of the example order (and, with ``base.seed``, of the data and the
            embedded model's random weights).
        log_every: Keep one log row every this many steps (the last step is always kept).
        model_size: Embedded model size (``xs``, ``s``, ``m``; see
            :data:`robmrag.generate.embedded.SIZES`).
        image_side: Square side every image is resized to (multiple of 28; 112: 16 visual
            tokens per image).
        vocab_size: Largest tokenizer vocabulary.
        corpus_prompts: Prompts of :func:`~robmrag.generate.embedded.default_corpus` in the
            tokenizer corpus (the KB's instructions and object names are added).
        naming_per_record: Object-naming questions per KB record.
        affordance_pos: Positive point-affordance questions per record.
        affordance_neg: Negative point-affordance questions per record.
        pos_radius: Positives lie within this distance of the stored contact pixel (fraction
            of the image side).
        pos_depth_tol: ... and within this depth (metres) of the contact's depth (same
            surface); 0 turns the depth test off.
        neg_min_dist: Negatives lie at least this far from the contact (fraction of the side).
        vision: The embedded model's vision tower (a name of
            :data:`robmrag.generate.vision.VISION_TOWERS`): ``effnet-lite0``, the packaged
            ImageNet EfficientNet-Lite0 kept frozen behind a trained MLP projector (LLaVA-style),
            or ``qwen2vl``, Qwen2-VL's own ViT from random weights.
        validation_instances_per_category: Train instances per seen category held out of
            pretraining and fine-tuning, to validate the fine-tuned MLLM on against the transfer
            generator (:func:`robmrag.generate.datasets.validation_instances`; 0: none).
    """

    steps: int = 200
    batch_size: int = 4
    lr: float = 1e-3
    warmup_steps: int = 10
    weight_decay: float = 0.0
    max_grad_norm: float = 1.0
    seed: int = 0
    log_every: int = 1
    model_size: str = "xs"
    image_side: int = 112
    vocab_size: int = 2048
    corpus_prompts: int = 200
    naming_per_record: int = 1
    affordance_pos: int = 2
    affordance_neg: int = 2
    pos_radius: float = 0.02
    pos_depth_tol: float = 0.03
    neg_min_dist: float = 0.2
    vision: str = "effnet-lite0"
    validation_instances_per_category: int = 1

    def __post_init__(self) -> None:
        """Validate the fields."""
        _int_at_least("pretrain.steps", self.steps, 1)
        _int_at_least("pretrain.batch_size", self.batch_size, 1)
        _number_in("pretrain.lr", self.lr, 0.0, 1.0, lo_open=True)
        _int_at_least("pretrain.warmup_steps", self.warmup_steps, 0)
        _number_in("pretrain.weight_decay", self.weight_decay, 0.0, 1.0)
        _number_in("pretrain.max_grad_norm", self.max_grad_norm, 0.0, 1e6)
        _int_at_least("pretrain.seed", self.seed, 0)
        _int_at_least("pretrain.log_every", self.log_every, 1)
        if self.model_size not in EMBEDDED_SIZES:
            raise ConfigError("pretrain.model_size", "one of " + ", ".join(EMBEDDED_SIZES),
                              got=self.model_size)
        _int_at_least("pretrain.image_side", self.image_side, 28)
        if self.image_side % 28:
            raise ConfigError("pretrain.image_side", "a multiple of 28 (patch 14 x merge 2)",
                              got=self.image_side)
        _int_at_least("pretrain.vocab_size", self.vocab_size, 300)
        _int_at_least("pretrain.corpus_prompts", self.corpus_prompts, 1)
        _int_at_least("pretrain.naming_per_record", self.naming_per_record, 0)
        _int_at_least("pretrain.affordance_pos", self.affordance_pos, 0)
        _int_at_least("pretrain.affordance_neg", self.affordance_neg, 0)
        if self.naming_per_record + self.affordance_pos + self.affordance_neg == 0:
            raise ConfigError("pretrain.naming_per_record",
                              "at least one question per record (naming or affordance)",
                              got=0)
        _number_in("pretrain.pos_radius", self.pos_radius, 0.0, 0.5, lo_open=True)
        _number_in("pretrain.pos_depth_tol", self.pos_depth_tol, 0.0, 1e3)
        _number_in("pretrain.neg_min_dist", self.neg_min_dist, 0.0, 1.5, lo_open=True)
        _int_at_least("pretrain.validation_instances_per_category",
                      self.validation_instances_per_category, 0)
        if self.vision not in VISION_TOWER_NAMES:
            raise ConfigError("pretrain.vision", "one of " + ", ".join(VISION_TOWER_NAMES),
                              got=self.vision)


@dataclass(frozen=True)
class FinetuneConfig:
    """LoRA fine-tuning with ``L = L_MLM + lambda1 * L_point + lambda2 * L_dir`` (paper, Sec. LoRA).

    Only the LoRA adapters of the language model and the pose head train; see
    :func:`robmrag.generate.train.finetune_lora` for the exact losses.

    Attributes:
        steps: Optimiser steps.
        batch_size: Samples per step.
        lr: AdamW learning rate of the adapters and the pose head.
        warmup_steps: Linear warm-up steps.
        weight_decay: AdamW weight decay.
        max_grad_norm: Gradient clipping norm (0 turns clipping off).
        lora_rank: LoRA rank r.
        lora_alpha: LoRA alpha (scaling alpha / r).
        lora_dropout: Dropout on the LoRA input.
        target_modules: Module names LoRA wraps. ``q_proj, k_proj, v_proj, o_proj`` hit the
            language model only (the Qwen2-VL vision tower names its projections
            ``qkv``/``proj``). For the embedded model use :data:`EMBEDDED_LORA_TARGETS`.
        lambda1: Weight of the contact-point MSE.
        lambda2: Weight of the direction term ``2 - d_u . d_u_hat - d_f . d_f_hat``.
        mlm_prob: Probability that a sample is a masked-number sample (its prompt also carries
            the answer with ``n_masked`` numbers masked).
        n_masked: Numbers masked in such a sample.
        template_weight: Cross-entropy weight of the answer's non-number tokens (the template
            words, brackets, ``<|im_end|>``) relative to its number characters (weight 1).
        pose_head_hidden: Hidden width of a pose head created here (when the checkpoint has
            none).
        seed: Seed of the order, the masks and a new pose head.
        log_every: Keep one log row every this many steps (the last step is always kept).
        references_per_target: Samples per target record of the ``finetune`` stage's data: one
            per each of its best-ranked references (1: the best only); see
            :func:`robmrag.generate.datasets.finetune_examples`.
        same_instance_fallback: When a target has no record of another instance with its
            object name, use the best record of its own instance (itself as a last resort)
            instead of dropping it. Only for KBs with one train instance per category (the
            ``tiny`` profile's plumbing run); off, every reference is another instance.
        no_reference_steps: Steps of the ManipLLM-style adapter the stage also trains per seed:
            the same model and targets with no reference in the prompt (the ``manipllm``
            baseline, and Table 2's "w/o retrieval" row); 0 trains none.
    """

    steps: int = 300
    batch_size: int = 2
    lr: float = 2e-4
    warmup_steps: int = 10
    weight_decay: float = 0.0
    max_grad_norm: float = 1.0
    lora_rank: int = 8
    lora_alpha: int = 16
    lora_dropout: float = 0.05
    target_modules: tuple[str, ...] = ATTENTION_TARGETS
    lambda1: float = 1.0
    lambda2: float = 1.0
    mlm_prob: float = 0.5
    n_masked: int = 3
    template_weight: float = 1.0
    pose_head_hidden: int = 256
    seed: int = 0
    log_every: int = 1
    references_per_target: int = 1
    same_instance_fallback: bool = False
    no_reference_steps: int = 0

    def __post_init__(self) -> None:
        """Validate the fields."""
        _int_at_least("finetune.steps", self.steps, 1)
        _int_at_least("finetune.no_reference_steps", self.no_reference_steps, 0)
        _int_at_least("finetune.batch_size", self.batch_size, 1)
        _number_in("finetune.lr", self.lr, 0.0, 1.0, lo_open=True)
        _int_at_least("finetune.warmup_steps", self.warmup_steps, 0)
        _number_in("finetune.weight_decay", self.weight_decay, 0.0, 1.0)
        _number_in("finetune.max_grad_norm", self.max_grad_norm, 0.0, 1e6)
        _int_at_least("finetune.lora_rank", self.lora_rank, 1)
        _int_at_least("finetune.lora_alpha", self.lora_alpha, 1)
        _number_in("finetune.lora_dropout", self.lora_dropout, 0.0, 1.0, hi_open=True)
        if (not isinstance(self.target_modules, tuple) or not self.target_modules
                or not all(isinstance(t, str) and t for t in self.target_modules)):
            raise ConfigError("finetune.target_modules", "a non-empty list of module names",
                              got=self.target_modules)
        _number_in("finetune.lambda1", self.lambda1, 0.0, 1e6)
        _number_in("finetune.lambda2", self.lambda2, 0.0, 1e6)
        _number_in("finetune.mlm_prob", self.mlm_prob, 0.0, 1.0)
        _int_at_least("finetune.n_masked", self.n_masked, 1)
        _number_in("finetune.template_weight", self.template_weight, 0.0, 1e6)
        _int_at_least("finetune.pose_head_hidden", self.pose_head_hidden, 1)
        _int_at_least("finetune.seed", self.seed, 0)
        _int_at_least("finetune.log_every", self.log_every, 1)
        _int_at_least("finetune.references_per_target", self.references_per_target, 1)
        if not isinstance(self.same_instance_fallback, bool):
            raise ConfigError("finetune.same_instance_fallback", "true or false",
                              got=self.same_instance_fallback)
