"""Training the MLLM: a generic pretraining stage (no poses) and LoRA fine-tuning (poses).

Two stages, so that "zero-shot" keeps its meaning for the embedded model (it has **never** been
trained on a pose):

1. :func:`pretrain` (all MLLM weights, pose head untouched): object naming ("What object is in
   the image?" -> the noun) and point affordance ("Can the gripper operate at (r, c)?" ->
   ``yes``/``no``, ManipLLM's auxiliary task: positives where the affordance is high on a movable
   part, negatives elsewhere on the object) on KB-like images. :func:`assert_no_pose_targets`
   guards the data.
2. :func:`finetune_lora` (only the LoRA adapters of the language model and the pose head):
   ``L = L_MLM + lambda1 * L_point + lambda2 * L_dir`` (paper, "Optional LoRA Fine-Tuning").

Losses of :func:`finetune_lora`, for a batch of B samples:

- Every sample's target is the canonical answer ``y = format_answer(target, H, W)`` followed by
  ``<|im_end|>``. With probability ``mlm_prob`` a sample is a *masked-number* sample: its user
  text is the prompt plus :data:`MLM_QUESTION` holding ``y`` with ``n_masked`` of its numbers
  replaced by ``<mask>`` (:func:`~robmrag.generate.answer.mask_numbers`); otherwise it is the
  prompt alone (the inference input).
- ``L_MLM = sum_i w_i CE_i / sum_i w_i`` over the target tokens ``i`` of the batch (teacher
  forcing, next-token cross-entropy), with ``w_i = 1`` for a token overlapping a number of ``y``
  (:func:`~robmrag.generate.answer.number_spans`: its digits, sign and decimal point; the
  tokenizer splits digits, so these are character-level terms as in the paper) and
  ``w_i = template_weight`` for the other target tokens (words, brackets, ``<|im_end|>``). In a
  masked-number sample the masked numbers must be inferred from the images and the context, the
  unmasked ones copied; the loss is on the full answer's number characters either way.
- The pose head reads the final hidden state of the last prompt token. Over the plain samples
  ``P`` of the batch (masked-number samples are left out: their prompt holds part of the
  answer), ``L_point = mean_P ||(r, c) - (r_hat, c_hat)||^2`` (normalised ``row / H``,
  ``col / W``) and ``L_dir = mean_P (2 - d_u . d_u_hat - d_f . d_f_hat)`` (unit vectors; the
  target forward is orthogonalised to up); both are 0 when ``P`` is empty.
- ``L_pose = lambda1 * L_point + lambda2 * L_dir`` and ``L = L_MLM + L_pose``.

Both stages log one row per step (losses, learning rate, seconds) for the training-curve
figure, returned as a list of dicts and optionally written as CSV (the ``seconds`` column in
a ``.timings.csv`` sidecar beside it: :mod:`robmrag.volatile`).

Datasets are plain lists of :class:`QAExample` (pretraining) or :class:`PoseExample`
(fine-tuning), or of dicts with their fields.
"""

from __future__ import annotations

import contextlib
import json
import math
import resource
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from robmrag.generate.answer import format_answer, mask_numbers, number_spans, parse_answer
from robmrag.generate.config import EMBEDDED_LORA_TARGETS, FinetuneConfig, PretrainConfig
from robmrag.generate.embedded import PoseHead, text_hidden_size, write_meta
from robmrag.generate.mllm import (
    MLLMBundle,
    collate,
    encode_prompt,
    load_mllm,
    model_dtype,
    model_inputs,
)
from robmrag.generate.prompt import GenerationInput, build_prompt
from robmrag.generate.vision import freeze_frozen_parts
from robmrag.sim.types import PoseAction
from robmrag.volatile import write_log_csv

#: Object-naming questions (one is drawn per example).
NAMING_QUESTIONS = (
    "What object is in the image?",
    "Name the object shown in the image.",
    "Which object do you see?",
)
#: The point-affordance question; the point is the normalised (row, col) of the image.
AFFORDANCE_QUESTION = (
    "Can the gripper operate at ({row:.2f}, {col:.2f}) to move a part of the object? "
    "Answer yes or no."
)
#: Appended to the prompt of a masked-number sample.
MLM_QUESTION = "Some numbers of the answer are masked; write the complete answer: {masked}"


# ---------------------------------------------------------------------------------------------
# Data
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class QAExample:
    """A generic (pretraining) question about images; never a pose.

    Attributes:
        images: RGB uint8 images shown before the question (usually one).
        question: The question text.
        answer: The target answer text (a noun, ``yes`` or ``no``).
        kind: ``naming`` or ``affordance``.
    """

    images: tuple[np.ndarray, ...]
    question: str
    answer: str
    kind: str

    def __post_init__(self) -> None:
        """Validate the fields."""
        if self.kind not in ("naming", "affordance"):
            raise ValueError(f"kind must be 'naming' or 'affordance', got {self.kind!r}")
        if not self.answer.strip() or not self.question.strip():
            raise ValueError("question and answer must be non-empty")
        object.__setattr__(self, "images", tuple(self.images))


@dataclass(frozen=True)
class PoseExample:
    """A fine-tuning sample: an input and the pose it should produce.

    Attributes:
        input: What the MLLM is shown.
        target: The ground-truth action (pixels of ``input.size``; camera-frame directions).
    """

    input: GenerationInput
    target: PoseAction


def _as_qa(x: QAExample | Mapping[str, Any]) -> QAExample:
    return x if isinstance(x, QAExample) else QAExample(**dict(x))


def _as_pose(x: PoseExample | Mapping[str, Any]) -> PoseExample:
    if isinstance(x, PoseExample):
        return x
    d = dict(x)
    inp = d["input"] if isinstance(d["input"], GenerationInput) else GenerationInput(**d["input"])
    tgt = d["target"] if isinstance(d["target"], PoseAction) else PoseAction(**d["target"])
    return PoseExample(inp, tgt)


def make_naming_examples(image: np.ndarray, names: Sequence[str], n: int = 1,
                         rng: np.random.Generator | None = None) -> list[QAExample]:
    """Object-naming questions about one image.

    Args:
        image: RGB uint8 image of the object.
        names: Nouns for the object (the answer is drawn among them, e.g. a category's
            ``names``).
        n: Examples made.
        rng: Random generator (questions and nouns drawn).

    Returns:
        ``n`` examples.
    """
    rng = rng or np.random.default_rng(0)
    if not names:
        raise ValueError("names must not be empty")
    return [QAExample((image,), NAMING_QUESTIONS[int(rng.integers(len(NAMING_QUESTIONS)))],
                      str(names[int(rng.integers(len(names)))]), "naming") for _ in range(n)]


def make_affordance_examples(image: np.ndarray, affordance: np.ndarray, movable_mask: np.ndarray,
                             object_mask: np.ndarray, n_pos: int = 2, n_neg: int = 2,
                             rng: np.random.Generator | None = None, pos_thresh: float = 0.8,
                             neg_thresh: float = 0.2) -> list[QAExample]:
    """Point-affordance questions (ManipLLM's auxiliary task) about one image.

    Positives: movable-part pixels with ``affordance > pos_thresh``. Negatives: half from
    movable-part pixels with ``affordance < neg_thresh``, half from object pixels off the
    movable parts (all from the object when one pool is empty). Fewer examples come back when
    a pool is empty.

    Args:
        image: RGB uint8 image.
        affordance: (H, W) affordance map in [0, 1] (:func:`robmrag.sim.affordance.affordance_map`).
        movable_mask: (H, W) bool, movable-part pixels.
        object_mask: (H, W) bool, object pixels.
        n_pos: Positive questions.
        n_neg: Negative questions.
        rng: Random generator.
        pos_thresh: Affordance above which a movable pixel is positive.
        neg_thresh: Affordance below which a movable pixel is a negative.

    Returns:
        The examples (positives first).
    """
    rng = rng or np.random.default_rng(0)
    h, w = affordance.shape
    mov, obj = movable_mask.astype(bool), object_mask.astype(bool)
    pos = np.argwhere(mov & (affordance > pos_thresh))
    neg_mov = np.argwhere(mov & (affordance < neg_thresh))
    neg_obj = np.argwhere(obj & ~mov)
    out: list[QAExample] = []

    def pick(pool: np.ndarray, k: int, answer: str) -> None:
        if k <= 0 or len(pool) == 0:
            return
        for j in rng.choice(len(pool), size=k, replace=len(pool) < k):
            r, c = pool[j]
            q = AFFORDANCE_QUESTION.format(row=(r + 0.5) / h, col=(c + 0.5) / w)
            out.append(QAExample((image,), q, answer, "affordance"))

    pick(pos, n_pos, "yes")
    k_mov = n_neg // 2 if len(neg_obj) else n_neg
    pick(neg_mov, k_mov if len(neg_mov) else 0, "no")
    pick(neg_obj, n_neg - (k_mov if len(neg_mov) else 0), "no")
    return out


def assert_no_pose_targets(dataset: Sequence[QAExample | Mapping[str, Any]]) -> None:
    """Raise ``AssertionError`` unless every example is a generic question with no pose in it.

    Checked: each item is a :class:`QAExample` (or its dict) of kind ``naming`` or
    ``affordance``; no item carries a ``target``/``PoseAction``; no answer parses as an action
    (:func:`~robmrag.generate.answer.parse_answer`) nor contains a number.
    """
    for i, x in enumerate(dataset):
        if isinstance(x, PoseExample) or (isinstance(x, Mapping) and "target" in x):
            raise AssertionError(f"pretraining item {i} carries a pose target")
        q = _as_qa(x)
        if parse_answer(q.answer, 336, 336).ok or any(ch.isdigit() for ch in q.answer):
            raise AssertionError(f"pretraining item {i} has a pose-like answer: {q.answer!r}")
        if any(isinstance(v, PoseAction) for v in vars(q).values()):
            raise AssertionError(f"pretraining item {i} holds a PoseAction")


# ---------------------------------------------------------------------------------------------
# Synthetic data (tests and benchmarks only; the real data come from the KB and the simulator)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SyntheticScene:
    """A drawn stand-in of a KB image: a box with a movable front part.

    Attributes:
        image: (S, S, 3) uint8.
        affordance: (S, S) float, 1 at the part's free edge falling to 0 at its hinge.
        movable_mask: (S, S) bool.
        object_mask: (S, S) bool.
        noun: The object's noun.
        contact: (row, col) of the best contact pixel.
        up: Gripper up (into the part's surface; camera frame).
        forward: Gripper forward (camera frame).
    """

    image: np.ndarray
    affordance: np.ndarray
    movable_mask: np.ndarray
    object_mask: np.ndarray
    noun: str
    contact: tuple[float, float]
    up: tuple[float, float, float]
    forward: tuple[float, float, float]


_NOUNS = ("cabinet", "microwave", "safe", "refrigerator", "box", "oven")
_COLORS = np.array([[180, 120, 60], [90, 140, 200], [120, 180, 90], [200, 90, 90],
                    [160, 160, 160], [210, 180, 70]], np.uint8)


def synthetic_scene(rng: np.random.Generator, side: int = 112, kind: int | None = None,
                    jitter: float = 1.0) -> SyntheticScene:
    """Draw one synthetic scene (for tests and benchmarks; not the benchmark's data).

    Args:
        rng: Random generator.
        side: Image side.
        kind: Object kind (index of the noun and colour); random when ``None``.
        jitter: Scale of the random placement (0: the kind's canonical layout).

    Returns:
        The scene.
    """
    k = int(rng.integers(len(_NOUNS))) if kind is None else int(kind) % len(_NOUNS)
    img = np.full((side, side, 3), 255, np.uint8)
    s = side
    r0 = int(s * (0.15 + 0.1 * jitter * rng.uniform()))
    c0 = int(s * (0.15 + 0.1 * jitter * rng.uniform()))
    r1 = int(s * (0.85 - 0.1 * jitter * rng.uniform()))
    c1 = int(s * (0.85 - 0.1 * jitter * rng.uniform()))
    obj = np.zeros((s, s), bool)
    obj[r0:r1, c0:c1] = True
    img[obj] = _COLORS[k]
    pr0, pr1 = r0 + (r1 - r0) // 6, r1 - (r1 - r0) // 6
    pc0, pc1 = c0 + (c1 - c0) // 6, c1 - (c1 - c0) // 6
    mov = np.zeros((s, s), bool)
    mov[pr0:pr1, pc0:pc1] = True
    img[mov] = (_COLORS[k].astype(int) * 0.6).astype(np.uint8)
    cols = np.arange(s, dtype=np.float64)
    hinge_left = bool(rng.uniform() < 0.5)
    ramp = (cols - pc0) / max(pc1 - 1 - pc0, 1) if hinge_left else \
        (pc1 - 1 - cols) / max(pc1 - 1 - pc0, 1)
    aff = np.where(mov, np.clip(ramp, 0, 1)[None, :], 0.0)
    cr = (pr0 + pr1) / 2.0 + jitter * rng.normal() * 2
    cc = (pc1 - 3.0) if hinge_left else (pc0 + 2.0)
    img[max(int(cr) - 3, 0):int(cr) + 3, max(int(cc) - 1, 0):int(cc) + 2] = (30, 30, 30)
    u = np.array([1.0, 0.0, 0.0]) + 0.15 * jitter * rng.normal(size=3)
    u /= np.linalg.norm(u)
    f = np.array([0.0, 0.0, 1.0]) - np.array([0.0, 0.0, 1.0]).dot(u) * u
    f /= np.linalg.norm(f)
    return SyntheticScene(img, aff, mov, obj, _NOUNS[k], (float(cr), float(cc)),
                          (float(u[0]), float(u[1]), float(u[2])),
                          (float(f[0]), float(f[1]), float(f[2])))


def _dot(img: np.ndarray, rc: tuple[float, float]) -> np.ndarray:
    out = img.copy()
    r, c = int(round(rc[0])), int(round(rc[1]))
    out[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3] = (255, 0, 0)
    return out


def synthetic_pose_examples(n: int, side: int = 112, seed: int = 0,
                            with_completion: bool = False) -> list[PoseExample]:
    """Synthetic fine-tuning samples: a scene, a same-kind reference with its dot, the target.

    For tests and benchmarks only.

    Args:
        n: Samples.
        side: Image side.
        seed: Seed.
        with_completion: Add a completion frame (the reference again) to each input.

    Returns:
        The samples.
    """
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        sc = synthetic_scene(rng, side)
        ref = synthetic_scene(rng, side, kind=_NOUNS.index(sc.noun))
        inp = GenerationInput(
            observation=sc.image, instruction=f"pull open the door of the {sc.noun}",
            reference_image=_dot(ref.image, ref.contact),
            completion_image=ref.image if with_completion else None,
            reference_contact=(ref.contact[0] / side, ref.contact[1] / side),
            reference_up=ref.up, reference_forward=ref.forward, object_name=sc.noun,
        )
        out.append(PoseExample(inp, PoseAction(sc.contact, sc.up, sc.forward)))
    return out


def synthetic_pretrain_examples(n_images: int, side: int = 112, seed: int = 0
                                ) -> list[QAExample]:
    """Synthetic pretraining questions: per image one naming and 2 + 2 affordance questions."""
    rng = np.random.default_rng(seed)
    out: list[QAExample] = []
    for _ in range(n_images):
        sc = synthetic_scene(rng, side)
        out += make_naming_examples(sc.image, [sc.noun], 1, rng)
        out += make_affordance_examples(sc.image, sc.affordance, sc.movable_mask,
                                        sc.object_mask, 2, 2, rng)
    return out


# ---------------------------------------------------------------------------------------------
# Encoding with targets
# ---------------------------------------------------------------------------------------------


def _end_token_id(tok: Any) -> int:
    i = tok.convert_tokens_to_ids("<|im_end|>")
    if i is None or i == tok.unk_token_id:
        i = tok.eos_token_id
    return int(i)


def encode_with_answer(bundle: MLLMBundle, user_text: str, images: Sequence[np.ndarray],
                       answer: str, number_weight: float = 1.0,
                       other_weight: float = 1.0) -> dict[str, torch.Tensor]:
    """Encode prompt + answer + ``<|im_end|>`` with labels and per-token loss weights.

    Args:
        bundle: The MLLM (processor and image side).
        user_text: The user turn's text.
        images: Its images.
        answer: The target text.
        number_weight: Weight of a target token overlapping a number of ``answer``.
        other_weight: Weight of the other target tokens (and ``<|im_end|>``).

    Returns:
        :func:`~robmrag.generate.mllm.encode_prompt`'s fields with the answer appended, plus
        ``labels`` (-100 on the prompt) and ``weights`` (0 on the prompt).
    """
    enc = encode_prompt(bundle.processor, user_text, images, bundle.image_side)
    tok = bundle.tokenizer
    a = tok(answer, add_special_tokens=False, return_offsets_mapping=True)
    ids = list(a["input_ids"]) + [_end_token_id(tok)]
    spans = number_spans(answer)
    w = [number_weight if any(s < e2 and e > s2 for s2, e2 in spans) else other_weight
         for s, e in a["offset_mapping"]] + [other_weight]
    pl = int(enc["prompt_len"])
    ans = torch.tensor(ids, dtype=enc["input_ids"].dtype)
    enc["input_ids"] = torch.cat([enc["input_ids"], ans])
    enc["attention_mask"] = torch.cat([enc["attention_mask"], torch.ones_like(ans)])
    enc["mm_token_type_ids"] = torch.cat([enc["mm_token_type_ids"], torch.zeros_like(ans)])
    enc["labels"] = torch.cat([torch.full((pl,), -100, dtype=ans.dtype), ans])
    enc["weights"] = torch.cat([torch.zeros(pl), torch.tensor(w, dtype=torch.float32)])
    return enc


def _weighted_ce(logits: torch.Tensor, labels: torch.Tensor, weights: torch.Tensor
                 ) -> torch.Tensor:
    """``sum w_i CE_i / sum w_i`` of next-token predictions (position t predicts t + 1)."""
    lg = logits[:, :-1].float()
    lb = labels[:, 1:]
    w = weights[:, 1:].to(lg.device)
    ce = F.cross_entropy(lg.reshape(-1, lg.shape[-1]), lb.reshape(-1), ignore_index=-100,
                         reduction="none").view_as(w)
    return (ce * w).sum() / w.sum().clamp_min(1e-8)


def _unit_target(a: PoseAction) -> tuple[list[float], list[float]]:
    u = np.asarray(a.up_cam, np.float64)
    u = u / np.linalg.norm(u)
    f = np.asarray(a.forward_cam, np.float64)
    f = f - f.dot(u) * u
    f = f / np.linalg.norm(f)
    return u.tolist(), f.tolist()


def _order(n: int, seed: int) -> Any:
    """Endless shuffled indices (a new permutation each epoch)."""
    rng = np.random.default_rng(seed)
    while True:
        yield from rng.permutation(n).tolist()


def _lr_lambda(warmup: int) -> Any:
    return lambda step: min(1.0, (step + 1) / warmup) if warmup > 0 else 1.0


# ---------------------------------------------------------------------------------------------
# Stage 1: generic pretraining
# ---------------------------------------------------------------------------------------------


@contextlib.contextmanager
def deterministic_training(seed: int, threads: int) -> Iterator[None]:
    """Train reproducibly: deterministic torch algorithms, ``threads`` torch threads and the
    global torch generator seeded with ``seed`` (dropout, initialisation); everything restored
    afterwards. Data order comes from the configs' own seeded generators."""
    prev_threads = torch.get_num_threads()
    prev_det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(int(threads))
    torch.use_deterministic_algorithms(True)
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            yield
    finally:
        torch.use_deterministic_algorithms(prev_det)
        torch.set_num_threads(prev_threads)


#: Called after every optimiser step with the step index and that step's log row.
StepCallback = Callable[[int, dict[str, Any]], None]


def pretrain(bundle: MLLMBundle, dataset: Sequence[QAExample | Mapping[str, Any]],
             cfg: PretrainConfig | None = None, log_csv: str | Path | None = None,
             on_step: StepCallback | None = None) -> list[dict[str, Any]]:
    """Train every MLLM weight on generic questions (naming, point affordance); never a pose.

    The loss is the mean token cross-entropy of the answer and its ``<|im_end|>``. The pose head
    is not trained. The model is left in eval mode.

    Args:
        bundle: The (base, not LoRA-wrapped) MLLM; trained in place.
        dataset: :class:`QAExample` items (checked by :func:`assert_no_pose_targets`).
        cfg: Settings.
        log_csv: Where to write the log as CSV (optional; its wall times go to the sidecar
            :func:`robmrag.volatile.timings_path`).
        on_step: Called after every step with ``(step, row)`` (progress lines), optional.

    Returns:
        Log rows: ``step, loss, loss_lm, lr, seconds, n_naming, n_affordance``.
    """
    from peft import PeftModel

    cfg = cfg or PretrainConfig()
    if isinstance(bundle.model, PeftModel):
        raise ValueError("pretrain the base model, not a LoRA-wrapped one")
    if not dataset:
        raise ValueError("empty pretraining dataset")
    assert_no_pose_targets(dataset)
    data = [_as_qa(x) for x in dataset]
    model = bundle.model
    dev, dt = bundle.device, model_dtype(model)
    if bundle.pose_head is not None:
        bundle.pose_head.requires_grad_(False)
    model.requires_grad_(True)
    freeze_frozen_parts(model)  # a pretrained vision backbone stays as it is
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, _lr_lambda(cfg.warmup_steps))
    order = _order(len(data), cfg.seed)
    pad = int(bundle.tokenizer.pad_token_id)
    rows: list[dict[str, Any]] = []
    model.train()
    try:
        for step in range(cfg.steps):
            t0 = time.perf_counter()
            items = [data[next(order)] for _ in range(cfg.batch_size)]
            batch = collate([encode_with_answer(bundle, q.question, q.images, q.answer)
                             for q in items], pad, "right")
            out = model(**model_inputs(batch, dev, dt))
            loss = _weighted_ce(out.logits, batch["labels"].to(dev), batch["weights"])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.max_grad_norm > 0:
                torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            opt.step()
            sched.step()
            row = {
                "step": step, "loss": loss.item(), "loss_lm": loss.item(),
                "lr": float(opt.param_groups[0]["lr"]),
                "seconds": time.perf_counter() - t0,
                "n_naming": sum(q.kind == "naming" for q in items),
                "n_affordance": sum(q.kind == "affordance" for q in items),
            }
            if step % cfg.log_every == 0 or step == cfg.steps - 1:
                rows.append(row)
            if on_step is not None:
                on_step(step, row)
    finally:
        model.eval()
    bundle.meta = {**bundle.meta, "pretrain": {**asdict(cfg), "n_examples": len(data),
                                                "pose_targets": 0}}
    if log_csv is not None:
        write_log_csv(rows, log_csv)
    return rows


# ---------------------------------------------------------------------------------------------
# Stage 2: LoRA fine-tuning
# ---------------------------------------------------------------------------------------------


def trainable_parameter_names(bundle: MLLMBundle) -> list[str]:
    """Names of the trainable parameters (model, then ``pose_head.``-prefixed head)."""
    names = [n for n, p in bundle.model.named_parameters() if p.requires_grad]
    if bundle.pose_head is not None:
        names += [f"pose_head.{n}" for n, p in bundle.pose_head.named_parameters()
                  if p.requires_grad]
    return names


def add_lora(bundle: MLLMBundle, cfg: FinetuneConfig) -> None:
    """Wrap ``bundle.model`` with fresh LoRA adapters (peft) and give it a pose head if needed.

    Afterwards only the adapters and the pose head require gradients (asserted).
    """
    from peft import LoraConfig, PeftModel, get_peft_model

    if isinstance(bundle.model, PeftModel):
        raise ValueError("the model already has LoRA adapters")
    lcfg = LoraConfig(r=cfg.lora_rank, lora_alpha=cfg.lora_alpha, lora_dropout=cfg.lora_dropout,
                      target_modules=list(cfg.target_modules), bias="none")
    bundle.model = get_peft_model(bundle.model, lcfg)
    if bundle.pose_head is None:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            bundle.pose_head = PoseHead(text_hidden_size(bundle.model), cfg.pose_head_hidden)
    bundle.pose_head = bundle.pose_head.to(bundle.device)
    bundle.pose_head.requires_grad_(True)
    names = trainable_parameter_names(bundle)
    model_names = [n for n in names if not n.startswith("pose_head.")]
    assert model_names, f"LoRA targets {cfg.target_modules} matched no module"
    assert all("lora_" in n for n in model_names), \
        f"non-LoRA model parameters train: {[n for n in model_names if 'lora_' not in n][:5]}"


def finetune_lora(bundle: MLLMBundle, dataset: Sequence[PoseExample | Mapping[str, Any]],
                  cfg: FinetuneConfig | None = None, log_csv: str | Path | None = None,
                  on_step: StepCallback | None = None) -> list[dict[str, Any]]:
    """LoRA fine-tuning with ``L = L_MLM + lambda1 * L_point + lambda2 * L_dir``.

    See the module docstring for the exact losses. ``bundle.model`` becomes a ``PeftModel``
    (unless it already is one, whose adapters then continue to train) and a pose head is made
    when the bundle has none; only the adapters and the pose head train (asserted). The model is
    left in eval mode.

    Args:
        bundle: The MLLM; changed in place.
        dataset: :class:`PoseExample` items.
        cfg: Settings.
        log_csv: Where to write the log as CSV (optional; its wall times go to the sidecar
            :func:`robmrag.volatile.timings_path`).
        on_step: Called after every step with ``(step, row)`` (progress lines), optional.

    Returns:
        Log rows: ``step, loss, loss_mlm, loss_pose, loss_point, loss_dir, n_mlm, lr,
        seconds``.
    """
    from peft import PeftModel

    cfg = cfg or FinetuneConfig()
    if not dataset:
        raise ValueError("empty fine-tuning dataset")
    data = [_as_pose(x) for x in dataset]
    if not isinstance(bundle.model, PeftModel):
        add_lora(bundle, cfg)
    else:  # e.g. loaded with is_trainable=False: its adapters continue to train
        for n, p in bundle.model.named_parameters():
            p.requires_grad_("lora_" in n)
    if bundle.pose_head is None:
        bundle.pose_head = PoseHead(text_hidden_size(bundle.model), cfg.pose_head_hidden)
    bundle.pose_head = bundle.pose_head.to(bundle.device).requires_grad_(True)
    assert bundle.pose_head is not None
    model, head = bundle.model, bundle.pose_head
    dev, dt = bundle.device, model_dtype(model)
    params = [p for p in model.parameters() if p.requires_grad] + list(head.parameters())
    assert all(p.requires_grad for p in head.parameters())
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, _lr_lambda(cfg.warmup_steps))
    order = _order(len(data), cfg.seed)
    rng = np.random.default_rng(cfg.seed + 1)
    pad = int(bundle.tokenizer.pad_token_id)
    rows: list[dict[str, Any]] = []
    model.train()
    head.train()
    try:
        for step in range(cfg.steps):
            t0 = time.perf_counter()
            items = [data[next(order)] for _ in range(cfg.batch_size)]
            encs, is_mlm, pts, ups, fws = [], [], [], [], []
            for ex in items:
                h_, w_ = ex.input.size
                answer = format_answer(ex.target, h_, w_)
                text, images = build_prompt(ex.input)
                mlm = bool(rng.uniform() < cfg.mlm_prob)
                if mlm:
                    masked = mask_numbers(answer, cfg.n_masked, seed=int(rng.integers(2**31)))
                    text = f"{text}\n{MLM_QUESTION.format(masked=masked)}"
                encs.append(encode_with_answer(bundle, text, images, answer, 1.0,
                                               cfg.template_weight))
                is_mlm.append(mlm)
                u, f = _unit_target(ex.target)
                pts.append([ex.target.contact_px[0] / h_, ex.target.contact_px[1] / w_])
                ups.append(u)
                fws.append(f)
            batch = collate(encs, pad, "right")
            out = model(**model_inputs(batch, dev, dt), output_hidden_states=True)
            loss_mlm = _weighted_ce(out.logits, batch["labels"].to(dev), batch["weights"])
            plain = torch.tensor([not m for m in is_mlm], device=dev)
            if bool(plain.any()):
                rows_idx = torch.arange(len(items), device=dev)
                hid = out.hidden_states[-1][rows_idx, batch["last_prompt_index"].to(dev)]
                pred = head(hid[plain])
                tp = torch.tensor(pts, device=dev)[plain]
                tu = torch.tensor(ups, device=dev)[plain]
                tf = torch.tensor(fws, device=dev)[plain]
                loss_point = ((pred.point - tp) ** 2).sum(-1).mean()
                loss_dir = (2.0 - (pred.up * tu).sum(-1) - (pred.forward * tf).sum(-1)).mean()
            else:
                loss_point = loss_dir = torch.zeros((), device=dev)
            loss_pose = cfg.lambda1 * loss_point + cfg.lambda2 * loss_dir
            loss = loss_mlm + loss_pose
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.max_grad_norm > 0:
                torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            opt.step()
            sched.step()
            row = {
                "step": step, "loss": loss.item(), "loss_mlm": loss_mlm.item(),
                "loss_pose": loss_pose.item(), "loss_point": loss_point.item(),
                "loss_dir": loss_dir.item(), "n_mlm": int(sum(is_mlm)),
                "lr": float(opt.param_groups[0]["lr"]),
                "seconds": time.perf_counter() - t0,
            }
            if step % cfg.log_every == 0 or step == cfg.steps - 1:
                rows.append(row)
            if on_step is not None:
                on_step(step, row)
    finally:
        model.eval()
        head.eval()
    bundle.meta = {**bundle.meta, "finetune": {**asdict(cfg), "n_examples": len(data)}}
    if log_csv is not None:
        write_log_csv(rows, log_csv)
    return rows


def save_finetuned(bundle: MLLMBundle, out_dir: str | Path) -> Path:
    """Write the LoRA adapter (peft ``save_pretrained``) and ``pose_head.pt`` into ``out_dir``.

    Load it back with :func:`load_finetuned` or ``GeneratorConfig(checkpoint=...,
    adapter=out_dir)``.
    """
    from peft import PeftModel

    if not isinstance(bundle.model, PeftModel):
        raise ValueError("the bundle has no LoRA adapters: run finetune_lora first")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bundle.model.save_pretrained(str(out))
    _sort_target_modules(out)
    if bundle.pose_head is not None:
        bundle.pose_head.save(out)
    write_meta(out, {k: v for k, v in bundle.meta.items() if k != "image_side"})
    return out


def _sort_target_modules(out: Path) -> None:
    """Rewrite each ``adapter_config.json`` under ``out`` with ``target_modules`` sorted.

    peft keeps the target modules as a set and writes them in its iteration order, which
    changes with each process's string-hash seed; sorted, the same adapter has the same bytes
    (and so the same DVC hash) in every run. peft and vLLM read the list in any order.
    """
    for cfg in out.rglob("adapter_config.json"):
        data = json.loads(cfg.read_text())
        if isinstance(data.get("target_modules"), list):
            data["target_modules"] = sorted(data["target_modules"])
            cfg.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def load_finetuned(checkpoint: str | Path, adapter_dir: str | Path, device: str = "auto",
                   dtype: str = "auto") -> MLLMBundle:
    """The base checkpoint with the adapter and pose head of :func:`save_finetuned`."""
    return load_mllm(checkpoint, adapter=adapter_dir, device=device, dtype=dtype)


# ---------------------------------------------------------------------------------------------
# Benchmark
# ---------------------------------------------------------------------------------------------


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far, in MiB (``ru_maxrss``; KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_finetune(n_samples: int = 16, size: str = "xs", steps: int = 6, batch_size: int = 2,
                   image_side: int = 112, with_completion: bool = False, seed: int = 0,
                   target_modules: Sequence[str] | None = None,
                   device: str = "cpu") -> dict[str, Any]:
    """Time LoRA fine-tuning of the embedded model on synthetic samples (for the note).

    The first step (allocation, warm-up) is excluded from the per-sample time. Peak RSS is the
    process's ``ru_maxrss`` (so it includes whatever ran before in the process).

    Args:
        n_samples: Synthetic samples (cycled when ``steps * batch_size`` exceeds them).
        size: Embedded model size (``xs``, ``s``, ``m``).
        steps: Optimiser steps (>= 2).
        batch_size: Samples per step.
        image_side: Image side (2 images per sample, 3 with ``with_completion``).
        with_completion: Add a completion frame.
        seed: Seed.
        target_modules: LoRA targets (default
            :data:`~robmrag.generate.config.EMBEDDED_LORA_TARGETS`).
        device: Where to train (``cpu``, ``cuda``; the model is moved there after building).

    Returns:
        JSON-ready numbers: parameters (all / trainable), tokens per sample, seconds per sample
        (train step, forward + backward + update), tokenizer/model build seconds, peak RSS in MiB
        before and after, torch threads.
    """
    from robmrag.generate.embedded import build_embedded, count_parameters, default_corpus

    if steps < 2:
        raise ValueError("steps must be >= 2 (the first step is warm-up)")
    rss0 = peak_rss_mib()
    t0 = time.perf_counter()
    bundle = build_embedded(None, size=size, image_side=image_side,
                            corpus_texts=default_corpus(n_prompts=60, seed=seed), seed=seed)
    bundle.model.to(device)
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    t_build = time.perf_counter() - t0
    data = synthetic_pose_examples(n_samples, image_side, seed, with_completion)
    enc = encode_with_answer(bundle, *build_prompt(data[0].input),
                             format_answer(data[0].target, image_side, image_side))
    n_all = count_parameters(bundle.model)
    cfg = FinetuneConfig(steps=steps, batch_size=batch_size, seed=seed, warmup_steps=0,
                         target_modules=tuple(target_modules or EMBEDDED_LORA_TARGETS))
    t1 = time.perf_counter()
    rows = finetune_lora(bundle, data, cfg)
    t_train = time.perf_counter() - t1
    assert bundle.pose_head is not None
    n_train = count_parameters(bundle.model, True) + count_parameters(bundle.pose_head, True)
    secs = [r["seconds"] for r in rows[1:]]
    per_sample = float(np.mean(secs)) / batch_size
    return {
        "size": size,
        "parameters": n_all,
        "trainable_parameters": n_train,
        "images_per_sample": 3 if with_completion else 2,
        "image_side": image_side,
        "tokens_per_sample": int(enc["input_ids"].numel()),
        "batch_size": batch_size,
        "steps": steps,
        "seconds_per_sample": per_sample,
        "seconds_per_sample_std": float(np.std(secs)) / batch_size,
        "train_seconds_total": t_train,
        "build_seconds": t_build,
        "peak_rss_mib_before": rss0,
        "peak_rss_mib": peak_rss_mib(),
        "torch_threads": torch.get_num_threads(),
        "device": str(bundle.device),
        "cuda_peak_mib": (torch.cuda.max_memory_allocated() / 2**20
                          if str(bundle.device).startswith("cuda") else None),
        "target_modules": list(cfg.target_modules),
        "final_loss": rows[-1]["loss"],
        "finite": all(math.isfinite(r["loss"]) for r in rows),
    }
