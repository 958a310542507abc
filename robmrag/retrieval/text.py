"""Textual semantic retrieval: sparse BM25 (priority 1) and dense text cosine (priorities 2, 3).

Sparse retrieval runs over object names; dense retrieval over object groups.

**Object groups.** Records are grouped by their lower-cased ``object_name`` (the KB's noun for the
object, e.g. ``cabinet``). A group's *names* are its object name plus, when its records' category
is in ``robmrag/data/categories.yaml``, that category's ``names`` (synonyms: ``fridge`` for
``refrigerator``). The categories of KB records are KB metadata; the query's category is never
used.

**Sparse match (priority 1), precisely.** Texts are lower-cased and split into alphanumeric
tokens; a possessive ``'s`` is split off and remembered; every token is stemmed by
:func:`stem` (simple English plurals: ``drawers -> drawer``, ``boxes -> box``,
``batteries -> battery``). One BM25 (Okapi, ``rank-bm25``) document is built per name. A group
*matches* the query when

1. one of its names occurs in the query as a contiguous token phrase (all its tokens, in order),
   and the occurrence is not inside a longer matched name's occurrence (``microwave oven`` hides
   ``oven``; ``pump bottle`` hides ``bottle``);
2. the occurrence is not a *part reading*: a one-token name that is also a part word (the KB's
   ``semantic`` values and the registry's ``parts``, e.g. ``door``, ``screen``) is the manipulated
   part, not the object, when it is followed by a preposition (``the door of the oven``), preceded
   by a possessive (``the oven's door``), or when another, non-part name also occurs;
3. its BM25 score (the best score of its names' documents for the whole query) is > 0.

The best-scoring matching group wins (ties: all); its records are the candidates.

**Dense (priorities 2, 3).** The query instruction's embedding is compared (cosine; rows are unit
vectors) with each record's stored ``text_instruction`` (``dense_field = instruction``), its
``text_object`` (``object``) or the larger of both (``max``). A group's score is its best record's;
the records of the ``dense_top_groups`` best groups are the candidates.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

#: Words after which a part word names the part, not the object ("the door of the ...").
PREPOSITIONS = frozenset({"of", "on", "off", "from", "out", "in", "at", "to", "for", "with"})
_TOKEN = re.compile(r"[a-z0-9]+(?:'s)?")


def stem(token: str) -> str:
    """Strip a simple English plural (the same rule is applied to queries and names).

    Args:
        token: A lower-case token.

    Returns:
        ``batteries -> battery``, ``boxes/switches/glasses -> box/switch/glass``,
        ``drawers -> drawer``; words ending in ``ss``/``us``/``is`` and short words unchanged.
    """
    t = token
    if len(t) <= 3:
        return t
    if t.endswith("ies") and len(t) > 4:
        return t[:-3] + "y"
    if t.endswith(("sses", "xes", "ches", "shes", "zes")):
        return t[:-2]
    if t.endswith(("ss", "us", "is")):
        return t
    if t.endswith("s"):
        return t[:-1]
    return t


@dataclass(frozen=True)
class Token:
    """A query token.

    Attributes:
        text: The stemmed token.
        possessive: Whether it carried a possessive ``'s``.
    """

    text: str
    possessive: bool = False


def tokenize(text: str) -> list[Token]:
    """Lower-case, split into alphanumeric tokens, split off ``'s`` and stem.

    Args:
        text: Any text (curly apostrophes are accepted).

    Returns:
        The tokens in order.
    """
    s = text.lower().replace("\u2019", "'").replace("`", "'")
    out = []
    for m in _TOKEN.findall(s):
        pos = m.endswith("'s")
        out.append(Token(stem(m[:-2] if pos else m), pos))
    return out


def name_tokens(name: str) -> tuple[str, ...]:
    """The stemmed tokens of an object name (``"Trash cans" -> ("trash", "can")``)."""
    return tuple(t.text for t in tokenize(name))


@dataclass
class SparseMatch:
    """The outcome of :meth:`SparseIndex.match`.

    Attributes:
        groups: Matched groups, best first: ``(group, bm25 score, matched name)``.
        rejected: Name occurrences dropped, with the reason (part reading, hidden by a longer
            name).
        winners: The group(s) whose records are the candidates (best score, ties included).
    """

    groups: list[tuple[str, float, str]] = field(default_factory=list)
    rejected: list[dict] = field(default_factory=list)
    winners: list[str] = field(default_factory=list)


class SparseIndex:
    """BM25 over the object names of a set of groups, with the phrase match rule above.

    Args:
        group_names: ``group -> names`` (the first is the group's own object name).
        part_words: Words that name manipulated parts (one-token part readings are rejected).
        k1: BM25 k1.
        b: BM25 b.
        epsilon: BM25Okapi IDF floor.
    """

    def __init__(self, group_names: Mapping[str, Sequence[str]], part_words: set[str] | frozenset[str],
                 k1: float = 1.5, b: float = 0.75, epsilon: float = 0.25) -> None:
        """Build it (see the class docstring)."""
        from rank_bm25 import BM25Okapi

        self.docs: list[tuple[str, ...]] = []
        self.doc_names: list[str] = []
        self.doc_groups: list[list[str]] = []
        seen: dict[tuple[str, ...], int] = {}
        for g, names in group_names.items():
            for n in names:
                toks = name_tokens(n)
                if not toks:
                    continue
                if toks in seen:
                    if g not in self.doc_groups[seen[toks]]:
                        self.doc_groups[seen[toks]].append(g)
                    continue
                seen[toks] = len(self.docs)
                self.docs.append(toks)
                self.doc_names.append(n)
                self.doc_groups.append([g])
        self.part_words = frozenset(stem(w.lower()) for w in part_words)
        self.bm25 = BM25Okapi([list(d) for d in self.docs], k1=k1, b=b, epsilon=epsilon) \
            if self.docs else None

    def __len__(self) -> int:
        """Number of items."""
        return len(self.docs)

    def _occurrences(self, q: list[Token]) -> list[tuple[int, int, int]]:
        """``(start, end, doc)`` of every contiguous name occurrence in the query."""
        words = [t.text for t in q]
        occ = []
        for d, toks in enumerate(self.docs):
            n = len(toks)
            for s in range(len(words) - n + 1):
                if tuple(words[s:s + n]) == toks:
                    occ.append((s, s + n, d))
        return occ

    def match(self, query: str) -> SparseMatch:
        """Apply the sparse match rule (module docstring) to ``query``.

        Args:
            query: The instruction.

        Returns:
            The matched groups with BM25 scores, the rejected occurrences and the winners.
        """
        out = SparseMatch()
        if self.bm25 is None:
            return out
        q = tokenize(query)
        occ = self._occurrences(q)
        # 1. maximal munch: drop an occurrence strictly inside a longer one
        kept = []
        for s, e, d in occ:
            inside = [(s2, e2, d2) for s2, e2, d2 in occ
                      if (e2 - s2) > (e - s) and s2 <= s and e <= e2]
            if inside:
                out.rejected.append({"name": self.doc_names[d], "reason":
                                     f"inside {self.doc_names[inside[0][2]]!r}"})
            else:
                kept.append((s, e, d))

        # 2. part readings of one-token part words
        def is_part_word(d: int) -> bool:
            return len(self.docs[d]) == 1 and self.docs[d][0] in self.part_words

        has_object = any(not is_part_word(d) for _, _, d in kept)
        final = []
        for s, e, d in kept:
            if is_part_word(d):
                reason = None
                if e < len(q) and q[e].text in PREPOSITIONS:
                    reason = f"part word followed by {q[e].text!r}"
                elif s > 0 and q[s - 1].possessive:
                    reason = "part word after a possessive"
                elif has_object:
                    reason = "part word beside an object name"
                if reason:
                    out.rejected.append({"name": self.doc_names[d], "reason": reason})
                    continue
            final.append(d)
        if not final:
            return out
        # 3. BM25 scores of the matched names' documents
        scores = self.bm25.get_scores([t.text for t in q])
        best: dict[str, tuple[float, str]] = {}
        for d in set(final):
            for g in self.doc_groups[d]:
                sc = float(scores[d])
                if g not in best or sc > best[g][0]:
                    best[g] = (sc, self.doc_names[d])
        ranked = sorted(((g, sc, n) for g, (sc, n) in best.items() if sc > 0),
                        key=lambda x: (-x[1], x[0]))
        out.groups = ranked
        if ranked:
            top = ranked[0][1]
            out.winners = [g for g, sc, _ in ranked if np.isclose(sc, top)]
        return out


class DenseGroups:
    """Group-wise dense text search over one scope (a fixed set of KB rows).

    Args:
        rows: KB row positions of the scope.
        groups: The group of each of those rows.
        instr: ``(len(rows), D)`` unit instruction embeddings (``None`` when not used).
        obj: ``(len(rows), D)`` unit object-name embeddings (``None`` when not used).
        field_: ``instruction``, ``object`` or ``max``.
    """

    def __init__(self, rows: np.ndarray, groups: Sequence[str], instr: np.ndarray | None,
                 obj: np.ndarray | None, field_: str) -> None:
        """Build it (see the class docstring)."""
        order = np.argsort(np.asarray(groups, dtype=object).astype(str), kind="stable")
        self.rows = np.asarray(rows, dtype=np.int64)[order]
        g_sorted = [groups[i] for i in order]
        self.names: list[str] = []
        starts = []
        for i, g in enumerate(g_sorted):
            if not self.names or self.names[-1] != g:
                self.names.append(g)
                starts.append(i)
        self.starts = np.asarray(starts, dtype=np.int64)
        self.field = field_
        self.instr = None if instr is None else np.ascontiguousarray(instr[order], np.float32)
        self.obj = None if obj is None else np.ascontiguousarray(obj[order], np.float32)

    def __len__(self) -> int:
        """Number of items."""
        return len(self.rows)

    def scores(self, q: np.ndarray) -> np.ndarray:
        """Per-row cosine of the unit query vector ``q`` (scope order)."""
        parts = []
        if self.field in ("instruction", "max") and self.instr is not None:
            parts.append(self.instr @ q)
        if self.field in ("object", "max") and self.obj is not None:
            parts.append(self.obj @ q)
        return parts[0] if len(parts) == 1 else np.maximum(parts[0], parts[1])

    def search(self, q: np.ndarray, top_groups: int) -> tuple[list[tuple[str, float]], np.ndarray,
                                                              np.ndarray]:
        """Rank the groups by their best row's cosine.

        Args:
            q: Unit query embedding.
            top_groups: Groups whose rows are returned.

        Returns:
            ``(ranked groups [(name, score)], KB rows of the top groups, their row cosines)``.
        """
        if not len(self.rows):
            return [], np.zeros(0, np.int64), np.zeros(0, np.float32)
        s = self.scores(np.asarray(q, np.float32))
        g = np.maximum.reduceat(s, self.starts)
        order = np.argsort(-g, kind="stable")
        ranked = [(self.names[i], float(g[i])) for i in order]
        ends = np.append(self.starts[1:], len(self.rows))
        pick = order[:top_groups]
        idx = np.concatenate([np.arange(self.starts[i], ends[i]) for i in pick])
        return ranked, self.rows[idx], s[idx]
