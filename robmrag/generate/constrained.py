"""Answer-format-constrained decoding: the MLLM writes only numbers into the canonical template.

``generator.decoding: answer_format`` makes greedy decoding follow the canonical answer of
:func:`~robmrag.generate.answer.format_answer` character by character::

    Contact point is (R.RR, C.CC), gripper up direction is [±D.DD, ±D.DD, ±D.DD], gripper forward direction is [±D.DD, ±D.DD, ±D.DD].

At every step the logits of the tokens that cannot continue that pattern are set to ``-inf``, so
the model still chooses every digit (and every minus sign and the split of the literal words into
tokens) by its own scores, but cannot leave the format; after the final ``.`` only the end token
is allowed. This is the structured-output decoding of grammar-constrained generation, restricted
to one template; it mirrors the masked-number training of :func:`~robmrag.generate.train.
finetune_lora` (the template is given, the numbers are predicted). The answer still goes through
:func:`~robmrag.generate.answer.parse_answer`, which can still reject it (a point coordinate above
1, a zero direction, forward parallel to up); ``generator.decoding: free`` (the paper's way)
leaves decoding unconstrained.

Pattern of one number (a "slot"): the point's two coordinates are ``[01].dd``, a direction's
components ``-?[01].dd``. The literal text between slots is taken from :func:`format_answer` of a
fixed action, so the pattern follows any change of the canonical format.

Implementation: a character NFA over the pattern (items = character sets, some optional); a
token is allowed in a state set if all its characters can be consumed from it. The allowed mask
depends only on the state set, so it is computed once per state set and cached (a template has a
few hundred), which keeps the per-step cost to a lookup even for a 150k-token vocabulary.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from transformers import LogitsProcessor

from robmrag.generate.answer import format_answer, number_spans
from robmrag.sim.types import PoseAction

DIGITS = frozenset("0123456789")


@dataclass(frozen=True)
class Item:
    """One position of the pattern: the characters it accepts; ``optional`` may be skipped."""

    chars: frozenset[str]
    optional: bool = False


def _slot(signed: bool) -> list[Item]:
    head = [Item(frozenset("-"), optional=True)] if signed else []
    return head + [Item(frozenset("01")), Item(frozenset(".")), Item(DIGITS), Item(DIGITS)]


def answer_pattern() -> list[Item]:
    """The canonical answer as a list of :class:`Item` (literal characters and number slots).

    The literals come from :func:`format_answer` of a fixed action; its first two numbers are the
    point (unsigned slots), the other six the direction components (signed slots).
    """
    text = format_answer(PoseAction((10.0, 20.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)), 100, 100)
    spans = number_spans(text, merge_spaced_digits=False)
    if len(spans) != 8:
        raise AssertionError(f"canonical answer has {len(spans)} numbers, expected 8: {text!r}")
    items: list[Item] = []
    pos = 0
    for k, (s, e) in enumerate(spans):
        items += [Item(frozenset(c)) for c in text[pos:s]]
        items += _slot(signed=k >= 2)
        pos = e
    items += [Item(frozenset(c)) for c in text[pos:]]
    return items


class AnswerAutomaton:
    """A character NFA over :func:`answer_pattern` (states: the index of the next item)."""

    def __init__(self, items: Sequence[Item] | None = None) -> None:
        self.items = list(items) if items is not None else answer_pattern()
        self.end = len(self.items)
        self.alphabet = frozenset().union(*(it.chars for it in self.items))

    def closure(self, states: frozenset[int]) -> frozenset[int]:
        """``states`` plus every state reachable by skipping optional items."""
        out = set(states)
        todo = list(states)
        while todo:
            i = todo.pop()
            if i < self.end and self.items[i].optional and i + 1 not in out:
                out.add(i + 1)
                todo.append(i + 1)
        return frozenset(out)

    @property
    def start(self) -> frozenset[int]:
        """The state set before any character."""
        return self.closure(frozenset({0}))

    def step(self, states: frozenset[int], text: str) -> frozenset[int]:
        """The state set after consuming ``text`` (empty: ``text`` cannot continue the answer)."""
        for ch in text:
            nxt = {i + 1 for i in states if i < self.end and ch in self.items[i].chars}
            if not nxt:
                return frozenset()
            states = self.closure(frozenset(nxt))
        return states

    def accepts(self, states: frozenset[int]) -> bool:
        """Whether the whole answer has been written."""
        return self.end in states

    def matches(self, text: str) -> bool:
        """Whether ``text`` is a complete answer of the pattern."""
        return self.accepts(self.step(self.start, text))


def token_strings(tokenizer: Any) -> list[str]:
    """Every token id's text (``decode([id])``; special tokens decode to their markers)."""
    n = len(tokenizer)
    return [tokenizer.decode([i], skip_special_tokens=False, clean_up_tokenization_spaces=False)
            for i in range(n)]


class AnswerFormatLogitsProcessor(LogitsProcessor):
    """A ``transformers`` logits processor that keeps greedy decoding inside the answer pattern.

    Args:
        tokenizer: The checkpoint's tokenizer.
        prompt_length: Length of the (left-padded) prompt rows; later positions are the answer.
        eos_token_ids: The end token(s); allowed only once the answer is complete, and then alone.
        automaton: The pattern (default: :func:`answer_pattern`).
        strings: Token strings (default: :func:`token_strings`; pass them to share the cost).
    """

    def __init__(self, tokenizer: Any, prompt_length: int, eos_token_ids: Sequence[int],
                 automaton: AnswerAutomaton | None = None,
                 strings: Sequence[str] | None = None) -> None:
        self.nfa = automaton or AnswerAutomaton()
        self.prompt_length = prompt_length
        self.eos = sorted({int(e) for e in eos_token_ids})
        strs = list(strings) if strings is not None else token_strings(tokenizer)
        self.strings = strs
        self.candidates = [(i, s) for i, s in enumerate(strs)
                           if s and i not in self.eos and set(s) <= self.nfa.alphabet]
        self._masks: dict[frozenset[int], torch.Tensor] = {}
        self.vocab = len(strs)

    def state_of(self, ids: Sequence[int]) -> frozenset[int]:
        """The NFA state set after the generated token ids (empty if they left the pattern)."""
        states = self.nfa.start
        for i in ids:
            if i in self.eos:
                break
            states = self.nfa.step(states, self.strings[i] if i < len(self.strings) else "\0")
            if not states:
                break
        return states

    def allowed(self, states: frozenset[int]) -> torch.Tensor:
        """Boolean mask over the vocabulary of the tokens allowed in ``states`` (cached)."""
        m = self._masks.get(states)
        if m is None:
            m = torch.zeros(self.vocab, dtype=torch.bool)
            if self.nfa.accepts(states) or not states:
                # complete (or already off the pattern, which cannot happen under the mask):
                # only the end token
                m[self.eos] = True
            else:
                for i, s in self.candidates:
                    if self.nfa.step(states, s):
                        m[i] = True
            self._masks[states] = m
        return m

    def __call__(self, input_ids: torch.LongTensor, scores: torch.FloatTensor
                 ) -> torch.FloatTensor:
        """Set the scores of disallowed tokens to ``-inf`` row by row."""
        gen = input_ids[:, self.prompt_length:].tolist()
        out = scores.clone()
        for r, ids in enumerate(gen):
            m = self.allowed(self.state_of(ids)).to(scores.device)
            if m.shape[0] < out.shape[1]:  # the model's head may be wider than the tokenizer
                m = torch.cat([m, torch.zeros(out.shape[1] - m.shape[0], dtype=torch.bool,
                                              device=m.device)])
            out[r, ~m[: out.shape[1]]] = float("-inf")
        return out


__all__ = [
    "AnswerAutomaton",
    "AnswerFormatLogitsProcessor",
    "Item",
    "answer_pattern",
    "token_strings",
]
