"""Answer-format-constrained decoding (robmrag.generate.constrained)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from robmrag.generate.answer import format_answer, parse_answer
from robmrag.generate.config import GeneratorConfig
from robmrag.generate.constrained import AnswerAutomaton, AnswerFormatLogitsProcessor
from robmrag.generate.embedded import build_embedded, default_corpus
from robmrag.generate.mllm import MLLMGenerator
from robmrag.generate.train import synthetic_pose_examples
from robmrag.sim.types import PoseAction

SIDE = 56


def _random_action(rng: np.random.Generator) -> PoseAction:
    up = rng.normal(size=3)
    fwd = rng.normal(size=3)
    return PoseAction((float(rng.uniform(0, 99)), float(rng.uniform(0, 99))),
                      tuple(up / np.linalg.norm(up)), tuple(fwd / np.linalg.norm(fwd)))


def test_pattern_accepts_every_canonical_answer() -> None:
    nfa = AnswerAutomaton()
    rng = np.random.default_rng(0)
    for _ in range(200):
        assert nfa.matches(format_answer(_random_action(rng), 100, 100))


@pytest.mark.parametrize("text", [
    "",
    "Contact point is (0.58, 0.58)",  # unfinished
    "Contact point is (0.58, 0.58), gripper up direction is [0.0.0.0], gripper forward "
    "direction is [0.5, 0.1, 0.2].",  # a malformed number (a real pre-fix model output)
    "Contact point is (-0.58, 0.58), gripper up direction is [0.00, 0.00, 1.00], gripper "
    "forward direction is [1.00, 0.00, 0.00].",  # a negative point coordinate
    "Contact point is (1.15, 0.58), gripper up direction is [0.00, 0.00, 1.00], gripper "
    "forward direction is [1.00, 0.00, 0.00].",  # a normalised coordinate above 1
    "Contact point is (0.15, 0.58), gripper up direction is [0.00, 0.00, 1.41], gripper "
    "forward direction is [1.00, 0.00, 0.00].",  # a unit-vector component above 1
    "Contact point is (0.58, 0.58), gripper up direction is [0.00, 0.00, 1.00], gripper "
    "forward direction is [1.00, 0.00, 0.00].!",  # text after the end
    "contact point is (0.58, 0.58), gripper up direction is [0.00, 0.00, 1.00], gripper "
    "forward direction is [1.00, 0.00, 0.00].",  # other capitalisation
])
def test_pattern_rejects_malformed(text: str) -> None:
    assert not AnswerAutomaton().matches(text)


class _CharTokenizer:
    """Tokens: single characters, a few multi-character words, and an end marker."""

    def __init__(self) -> None:
        words = ["Contact", " point", " is", " gripper", " direction", "0.", "ab", "<e>"]
        self.vocab = [chr(c) for c in range(32, 127)] + words

    def __len__(self) -> int:
        return len(self.vocab)

    def decode(self, ids: list[int], **_: object) -> str:
        return "".join(self.vocab[i] for i in ids)


def test_processor_masks_all_but_pattern_continuations() -> None:
    tok = _CharTokenizer()
    eos = tok.vocab.index("<e>")
    proc = AnswerFormatLogitsProcessor(tok, prompt_length=2, eos_token_ids=[eos])
    prompt = [tok.vocab.index("a"), tok.vocab.index("b")]
    scores = torch.zeros(1, len(tok))
    out = proc(torch.tensor([prompt]), scores)
    allowed = {tok.vocab[i] for i in torch.nonzero(torch.isfinite(out[0])).flatten().tolist()}
    assert allowed == {"C", "Contact"}  # only the start of the template
    # inside the point's first number: after "(" only 0 / 1 (or "0." as one token)
    text = "Contact point is ("
    ids = prompt + [tok.vocab.index(c) for c in text]
    out = proc(torch.tensor([ids]), torch.zeros(1, len(tok)))
    allowed = {tok.vocab[i] for i in torch.nonzero(torch.isfinite(out[0])).flatten().tolist()}
    assert allowed == {"0", "1", "0."}
    ids = prompt + [tok.vocab.index(c) for c in text + "1."]
    out = proc(torch.tensor([ids]), torch.zeros(1, len(tok)))
    allowed = {tok.vocab[i] for i in torch.nonzero(torch.isfinite(out[0])).flatten().tolist()}
    assert allowed == {"0"}  # 1.00 at most
    # a direction component may start with a minus
    text = ("Contact point is (0.58, 0.58), gripper up direction is [")
    ids = prompt + [tok.vocab.index(c) for c in text]
    out = proc(torch.tensor([ids]), torch.zeros(1, len(tok)))
    allowed = {tok.vocab[i] for i in torch.nonzero(torch.isfinite(out[0])).flatten().tolist()}
    assert allowed == {"-", "0", "1", "0."}
    # after the complete answer: only the end token
    full = format_answer(PoseAction((10.0, 20.0), (0, 0, 1), (1, 0, 0)), 100, 100)
    ids = prompt + [tok.vocab.index(c) for c in full]
    out = proc(torch.tensor([ids]), torch.zeros(1, len(tok)))
    assert torch.nonzero(torch.isfinite(out[0])).flatten().tolist() == [eos]
    # a head wider than the tokenizer: the extra columns are blocked, the rest as before; two rows
    # in different states each get their own mask
    rows = [prompt + [tok.vocab.index(c) for c in "Contact point is (" + d] for d in ("1.", "0.")]
    wide = proc(torch.tensor(rows), torch.zeros(2, len(tok) + 5))
    after = [{tok.vocab[i] for i in torch.nonzero(torch.isfinite(w)).flatten().tolist()}
             for w in wide]
    assert after == [{"0"}, set("0123456789")]
    assert not torch.isfinite(wide[:, len(tok):]).any()


def _reference_states(nfa: AnswerAutomaton, tok: _CharTokenizer, ids: list[int],
                      eos: int) -> frozenset[int]:
    """The state set by walking the whole text from the start (up to the first end token)."""
    cut = ids[:ids.index(eos)] if eos in ids else ids
    return nfa.step(nfa.start, "".join(tok.vocab[i] for i in cut))


def test_processor_states_follow_decoding_step_by_step() -> None:
    """The processor's per-prefix states (one cached transition a step) equal a walk of the whole
    text from the start, while rows grow a token a step as in decoding, after an end token, on
    a prefix it has not seen (the longest walked one is extended), and after a new batch's first
    step forgets what it kept; its scores are the blocked masks' in one fill."""
    tok = _CharTokenizer()
    eos = tok.vocab.index("<e>")
    nfa = AnswerAutomaton()
    proc = AnswerFormatLogitsProcessor(tok, prompt_length=1, eos_token_ids=[eos])
    rng = np.random.default_rng(0)
    full = format_answer(PoseAction((10.0, 20.0), (0, 0, 1), (1, 0, 0)), 100, 100)
    good = [tok.vocab.index(c) for c in full]
    # rows: the canonical answer, one that leaves the pattern midway, one ended early then padded
    rows = [good + [eos, eos], good[:30] + [tok.vocab.index("x")] + good[31:] + [eos],
            good[:12] + [eos] + good[12:]]
    width = max(len(r) for r in rows)
    rows = [r + [eos] * (width - len(r)) for r in rows]
    for step in range(width + 1):
        batch = torch.tensor([[0] + r[:step] for r in rows])
        scores = torch.from_numpy(rng.normal(size=(len(rows), len(tok)))).float()
        out = proc(batch, scores)
        for j, r in enumerate(rows):
            want = _reference_states(nfa, tok, r[:step], eos)
            assert proc.state_of(r[:step]) == want
            blocked = proc.blocked(want, scores.device, len(tok))
            expect = scores[j].clone()
            expect[blocked] = float("-inf")
            assert torch.equal(out[j], expect)
    # a prefix never walked step by step, and one after the cache was forgotten
    for _ in range(20):
        ids = rng.choice(len(tok), size=int(rng.integers(0, 40))).tolist()
        assert proc.state_of(ids) == _reference_states(nfa, tok, ids, eos)
    proc(torch.tensor([[0]]), torch.zeros(1, len(tok)))  # a new batch's first step
    assert proc.state_of(good[:50]) == _reference_states(nfa, tok, good[:50], eos)


def test_constrained_random_model_always_writes_the_format(tmp_path: Path) -> None:
    """A random (untrained) embedded model under answer_format decoding: every answer matches
    the template; unconstrained, the same model writes no parseable answer."""
    torch.set_num_threads(1)
    build_embedded(tmp_path, size="xs", image_side=SIDE,
                   corpus_texts=default_corpus(n_prompts=16, seed=0), seed=0,
                   pose_head_hidden=32)
    inputs = [ex.input for ex in synthetic_pose_examples(3, SIDE, seed=3)]
    cfg = GeneratorConfig(checkpoint=str(tmp_path), device="cpu", dtype="float32",
                          max_new_tokens=160, batch_size=3, decoding="answer_format")
    res = MLLMGenerator(cfg).generate_batch(inputs)
    nfa = AnswerAutomaton()
    for r, inp in zip(res, inputs, strict=True):
        assert nfa.matches(r.text), r.text
        p = parse_answer(r.text, *inp.size)
        assert p.ok == r.parse.ok
    free = MLLMGenerator(GeneratorConfig(checkpoint=str(tmp_path), device="cpu",
                                         dtype="float32", max_new_tokens=40,
                                         decoding="free")).generate_batch(inputs)
    assert not any(nfa.matches(r.text) for r in free)


def test_decoding_is_validated() -> None:
    from robmrag.errors import ConfigError

    with pytest.raises(ConfigError, match="generator.decoding"):
        GeneratorConfig(decoding="beam")
