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
:func:`~robmrag.generate.answer.parse_answer`, which can still reject it (a zero direction,
forward parallel to up, a point on the image's far edge); ``generator.decoding: free`` (the
paper's way) leaves decoding unconstrained.

Pattern of one number (a "slot"): ``0.dd`` or ``1.00`` (the point's normalised coordinates and
the unit directions' components all lie in ``[-1, 1]``), direction components with an optional
``-``. The literal text between slots is taken from :func:`format_answer` of a fixed action, so
the pattern follows any change of the canonical format.

Implementation: a character NFA (states with character-set edges and epsilon edges); a token is
allowed in a state set if all its characters can be consumed from it. The allowed mask depends
only on the state set, so it is computed once per state set and cached (a template has a few
hundred), which keeps the per-step cost to a lookup even for a 150k-token vocabulary. A row's
state set is found from its previous step's (kept per generated prefix) and one cached
transition, so a step costs the same early and late in the answer; the rows' masks are applied in
one ``masked_fill`` (no boolean indexing, which on a GPU waits for the device row by row).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from transformers import LogitsProcessor

from robmrag.generate.answer import format_answer, number_spans
from robmrag.sim.types import PoseAction

DIGITS = frozenset("0123456789")


class AnswerAutomaton:
    """A character NFA of the canonical answer (see the module docstring).

    States are integers; ``edges[s]`` lists ``(characters, next_state)`` and ``eps[s]`` the
    states reachable from ``s`` without a character. :meth:`step` consumes text from a state
    set; the answer is complete when :attr:`end` is in the set.
    """

    def __init__(self) -> None:
        self.edges: list[list[tuple[frozenset[str], int]]] = []
        self.eps: list[list[int]] = []
        start = self._new()
        end = self._build(start)
        self.start_state, self.end = start, end
        self.alphabet = frozenset().union(*(cs for es in self.edges for cs, _ in es))

    # ------------------------------------------------------------------------- construction
    def _new(self) -> int:
        self.edges.append([])
        self.eps.append([])
        return len(self.edges) - 1

    def _chain(self, s: int, charsets: Sequence[frozenset[str]]) -> int:
        for cs in charsets:
            n = self._new()
            self.edges[s].append((cs, n))
            s = n
        return s

    def _number(self, s: int, signed: bool) -> int:
        """``[-]0.dd`` or ``[-]1.00`` from ``s``; returns the state after it."""
        if signed:
            m = self._new()
            self.edges[s].append((frozenset("-"), m))
            self.eps[s].append(m)
            s = m
        end = self._new()
        one = frozenset
        for head, tail in (("0", (DIGITS, DIGITS)), ("1", (one("0"), one("0")))):
            e = self._chain(s, (one(head), one("."), *tail))
            self.eps[e].append(end)
        return end

    def _build(self, s: int) -> int:
        text = format_answer(PoseAction((10.0, 20.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)), 100, 100)
        spans = number_spans(text, merge_spaced_digits=False)
        if len(spans) != 8:
            raise AssertionError(f"canonical answer has {len(spans)} numbers, expected 8: "
                                 f"{text!r}")
        pos = 0
        for k, (a, b) in enumerate(spans):
            s = self._chain(s, [frozenset(c) for c in text[pos:a]])
            s = self._number(s, signed=k >= 2)  # the point first, then six components
            pos = b
        return self._chain(s, [frozenset(c) for c in text[pos:]])

    # ------------------------------------------------------------------------- running
    def closure(self, states: frozenset[int]) -> frozenset[int]:
        """``states`` plus every state reachable from them by epsilon edges."""
        out = set(states)
        todo = list(states)
        while todo:
            for n in self.eps[todo.pop()]:
                if n not in out:
                    out.add(n)
                    todo.append(n)
        return frozenset(out)

    @property
    def start(self) -> frozenset[int]:
        """The state set before any character."""
        return self.closure(frozenset({self.start_state}))

    def step(self, states: frozenset[int], text: str) -> frozenset[int]:
        """The state set after consuming ``text`` (empty: ``text`` cannot continue the answer)."""
        for ch in text:
            nxt = {n for s in states for cs, n in self.edges[s] if ch in cs}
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


def answer_regex() -> str:
    """The canonical answer as a regular expression: the same template and number slots as
    :class:`AnswerAutomaton` (what an OpenAI-compatible server's structured-output option, vLLM's
    ``guided_regex`` or SGLang's ``regex``, enforces instead of the local logits processor)."""
    def escape(t: str) -> str:  # metacharacters only (servers' regex dialects vary on the rest)
        return "".join("\\" + c if c in ".^$*+?{}[]\\|()" else c for c in t)

    text = format_answer(PoseAction((10.0, 20.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)), 100, 100)
    spans = number_spans(text, merge_spaced_digits=False)
    out, pos = [], 0
    for k, (a, b) in enumerate(spans):
        out.append(escape(text[pos:a]))
        out.append(("-?" if k >= 2 else "") + r"(?:0\.[0-9]{2}|1\.00)")
        pos = b
    out.append(escape(text[pos:]))
    return "".join(out)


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
        automaton: The pattern (default: :class:`AnswerAutomaton`).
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
        # the disallowed mask as the scores want it: on their device, at their width
        self._blocked: dict[tuple[frozenset[int], str, int], torch.Tensor] = {}
        self.vocab = len(strs)
        # (state set, token id) -> state set; a generated prefix -> (state set, ended)
        self._next: dict[tuple[frozenset[int], int], frozenset[int]] = {}
        self._prefix: dict[tuple[int, ...], tuple[frozenset[int], bool]] = {}

    def state_of(self, ids: Sequence[int]) -> frozenset[int]:
        """The NFA state set after the generated token ids (empty if they left the pattern);
        tokens after an end token are ignored."""
        return self._walk(tuple(ids))[0]

    def _walk(self, key: tuple[int, ...]) -> tuple[frozenset[int], bool]:
        """``(state set, ended)`` after the prefix ``key``, from the longest prefix already
        walked (during decoding: the previous step's), each new token one cached transition."""
        n = len(key)
        while n and key[:n] not in self._prefix:
            n -= 1
        states, ended = self._prefix[key[:n]] if n else (self.nfa.start, False)
        for k in range(n, len(key)):
            i = key[k]
            if not ended and states:
                if i in self.eos:
                    ended = True
                else:
                    nxt = self._next.get((states, i))
                    if nxt is None:
                        nxt = self.nfa.step(states, self.strings[i] if i < len(self.strings)
                                            else "\0")
                        self._next[(states, i)] = nxt
                    states = nxt
            self._prefix[key[:k + 1]] = (states, ended)
        return states, ended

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
        """Set the scores of the tokens each row's state disallows to ``-inf`` (one fill for
        the batch)."""
        gen = input_ids[:, self.prompt_length:].tolist()
        if not gen or not gen[0] or len(self._prefix) > 100_000:
            self._prefix = {}  # a new batch's first step (or a bound on what is kept)
        width = scores.shape[1]
        rows = [self.blocked(self.state_of(ids), scores.device, width) for ids in gen]
        return scores.masked_fill(torch.stack(rows), float("-inf"))

    def blocked(self, states: frozenset[int], device: torch.device, width: int) -> torch.Tensor:
        """The negation of :meth:`allowed` at ``width`` columns on ``device`` (cached, so that a
        decoding step on a GPU copies no mask). Columns past the tokenizer's vocabulary (a model
        head may be wider) are blocked."""
        key = (states, str(device), int(width))
        b = self._blocked.get(key)
        if b is None:
            m = self.allowed(states)[:width]
            b = torch.ones(width, dtype=torch.bool)
            b[: m.shape[0]] = ~m
            b = b.to(device)
            self._blocked[key] = b
        return b


__all__ = [
    "AnswerAutomaton",
    "AnswerFormatLogitsProcessor",
    "token_strings",
]
