"""The MLLM answer: one canonical text format, a binned training format, and a tolerant parser.

Formats
-------
**Canonical** (what :func:`format_answer` writes and what the RobMRAG zero-shot prompt asks for)::

    Contact point is (0.65, 0.52), gripper up direction is [0.75, -0.43, 0.68], gripper forward direction is [-0.27, 0.71, 0.60].

* The point is **normalised (row / H, col / W)**, two decimals.
* The directions are unit vectors in the SAPIEN camera frame (x forward, y left, z up), two
  decimals; forward is orthogonalised against up before writing.

**Binned** (what :func:`format_answer_binned` writes; the released RobMRAG fine-tuning target,
``collect_train_data/get_train_data.py``)::

    The contact point is (6 0,4 5), the gripper up direction is [8,- 4,7], the gripper forward direction is [- 3,7,6].

* The point is ``round(row / H * 100)`` and ``round(col / W * 100)``, integers 0-100.
* The directions are ``round(v * 10)``, integers -10..10.
* Every number is written with its characters separated by single spaces (``32 -> "3 2"``,
  ``-4 -> "- 4"``), as the released ``tokenize_scaled`` does.

Row/column convention
---------------------
The first coordinate of the point, whatever it is called in the answer (``x``, the first element
of ``(x, y)``, ``row``), is the **row**; the second is the **column**. This is what the released
ManipLLM and RobMRAG code does (``pixel_locs`` is ``(row, col)``; the parser reads ``(x, y)`` as
``(row, col)``), even though the zero-shot prompt calls them "x, y". Only keys that explicitly say
otherwise (``col=..., row=...`` or ``y=..., x=...`` written in that order) are swapped back.

What :func:`parse_answer` accepts
---------------------------------
* The canonical format, with any wording, capitalisation, extra prose, markdown (``**``, ``` `` ```),
  code fences, JSON (``{"contact_point": [..], "up": [..]}``), line breaks.
* The point as ``(r, c)``, ``[r, c]``, ``{r, c}``, ``x=r, y=c``, ``(x: r, y: c)``,
  ``row=r, col=c`` or bare numbers right after a label (``Contact point: 0.65, 0.52``).
* Point scale (``point_scale="auto"``), decided per answer:

  - ``binned`` when a point or direction number is written with space-separated digits
    (``6 0``), or the point is two integers <= 100 written without any space, ``(60,45)``:
    point / 100;
  - else ``pixels`` when any coordinate is > 1 (the released rule), including the ManipLLM
    format ``(125, 169)`` (pixels of the 336 x 336 input);
  - else normalised: ``(row / H, col / W)``.

  Pass ``point_scale`` explicitly to override the guess (e.g. ``"binned"`` for a fine-tuned model
  whose answer happens to have single-digit numbers).
* Directions: any scale (unit floats, ManipLLM 0.02 bins ``[47, 1, 10]``, binned tenths
  ``[8,- 4,7]``); they are all just rescaled by renormalisation. ``[x y z]`` without commas,
  ``- 4`` with a space after the sign, the unicode minus (U+2212) and other dashes used as minus.
* Labels: a vector is the up or the forward direction by the nearest preceding label ("up",
  "forward", "approach" counts as up), in any order; unlabelled 3-vectors fill up then forward, in
  order. A 2-vector is the point.
* With several candidates for a field (an echoed example, a chain of thought), ``pick="first"``
  takes the first, as the released parser does; ``pick="last"`` takes the last.

Failures are results, never exceptions: ``ParseResult(ok=False, error=...)`` for an empty answer,
no numbers, a missing field, a field with the wrong number of components, a non-numeric
component (``<mask>``), NaN/inf, a point outside the image, a zero direction, or forward parallel
to up.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Literal

from robmrag.sim.types import PoseAction

__all__ = [
    "ParseResult",
    "format_answer",
    "format_answer_binned",
    "mask_numbers",
    "number_spans",
    "parse_answer",
]

PointScale = Literal["auto", "normalized", "pixels", "binned"]
"""How the point's numbers are read (see the module docstring)."""

_EPS_NORM = 1e-9
_PARALLEL_TOL = 1e-3  # |forward - (forward . up) up| below this (unit vectors): parallel.


# ---------------------------------------------------------------------------------------------
# Shared vector helpers
# ---------------------------------------------------------------------------------------------


def _norm(v: tuple[float, ...]) -> float:
    return math.sqrt(sum(x * x for x in v))


def _orthonormal_pair(
    up: tuple[float, ...], forward: tuple[float, ...]
) -> tuple[tuple[float, float, float], tuple[float, float, float]] | str:
    """Unit up and forward orthogonalised against it (Gram-Schmidt), or an error message."""
    for name, v in (("up", up), ("forward", forward)):
        if len(v) != 3:
            return f"{name} direction has {len(v)} components, expected 3"
        if not all(math.isfinite(x) for x in v):
            return f"{name} direction has a non-finite component: {list(v)}"
        if _norm(v) < _EPS_NORM:
            return f"{name} direction is the zero vector"
    nu = _norm(up)
    u = tuple(x / nu for x in up)
    nf = _norm(forward)
    f = tuple(x / nf for x in forward)
    d = sum(a * b for a, b in zip(f, u, strict=True))
    fp = tuple(a - d * b for a, b in zip(f, u, strict=True))
    nfp = _norm(fp)
    if nfp < _PARALLEL_TOL:
        return "forward direction is parallel to up direction"
    fo = tuple(x / nfp for x in fp)
    return (u[0], u[1], u[2]), (fo[0], fo[1], fo[2])


def _check_size(height: int, width: int) -> None:
    if int(height) <= 0 or int(width) <= 0:
        raise ValueError(f"image size must be positive, got height={height}, width={width}")


def _unit_action(
    action: PoseAction,
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    pair = _orthonormal_pair(
        tuple(map(float, action.up_cam)), tuple(map(float, action.forward_cam))
    )
    if isinstance(pair, str):
        raise ValueError(f"cannot format action: {pair}")
    return pair


# ---------------------------------------------------------------------------------------------
# Formatting
# ---------------------------------------------------------------------------------------------


def _f2(v: float) -> str:
    """Two decimals, never ``-0.00``."""
    return f"{round(v, 2) + 0.0:.2f}"


def format_answer(action: PoseAction, height: int, width: int) -> str:
    """Write an action in the canonical answer format.

    Args:
        action: The action; ``contact_px`` is (row, col) in pixels.
        height: Image height H in pixels (the point is written as row / H).
        width: Image width W in pixels (the point is written as col / W).

    Returns:
        ``Contact point is (r, c), gripper up direction is [x, y, z], gripper forward direction
        is [x, y, z].`` with the point normalised and the directions unit (forward orthogonalised
        to up), all to two decimals.

    Raises:
        ValueError: Non-positive image size, a zero/non-finite direction, or forward parallel
            to up (a programming error, unlike a bad answer).
    """
    _check_size(height, width)
    up, fwd = _unit_action(action)
    r, c = (float(x) for x in action.contact_px)
    return (
        f"Contact point is ({_f2(r / height)}, {_f2(c / width)}), "
        f"gripper up direction is [{', '.join(_f2(x) for x in up)}], "
        f"gripper forward direction is [{', '.join(_f2(x) for x in fwd)}]."
    )


def _tokenize_scaled(v: float, scale: int) -> str:
    """The released ``tokenize_scaled``: ``round(v * scale)`` with characters space-separated."""
    return " ".join(str(int(round(v * scale))))


def format_answer_binned(action: PoseAction, height: int, width: int) -> str:
    """Write an action in the released RobMRAG fine-tuning (binned, tokenised) format.

    Args:
        action: The action; ``contact_px`` is (row, col) in pixels.
        height: Image height H in pixels.
        width: Image width W in pixels.

    Returns:
        ``The contact point is (6 0,4 5), the gripper up direction is [8,- 4,7], the gripper
        forward direction is [- 3,7,6].``: point ``round(row / H * 100)``, ``round(col / W *
        100)``; directions (unit, forward orthogonalised) ``round(v * 10)``; each number's
        characters separated by spaces.

    Raises:
        ValueError: As :func:`format_answer`.
    """
    _check_size(height, width)
    up, fwd = _unit_action(action)
    r, c = (float(x) for x in action.contact_px)
    pr, pc = _tokenize_scaled(r / height, 100), _tokenize_scaled(c / width, 100)
    return (
        f"The contact point is ({pr},{pc}), "
        f"the gripper up direction is [{','.join(_tokenize_scaled(x, 10) for x in up)}], "
        f"the gripper forward direction is [{','.join(_tokenize_scaled(x, 10) for x in fwd)}]."
    )


# ---------------------------------------------------------------------------------------------
# Number spans (masked-number language modelling)
# ---------------------------------------------------------------------------------------------

_SPAN_RE = re.compile(
    r"(?<![\w.])(?:[-+\u2212] ?)?(?:\d(?: \d)+(?![\d.])|\d+(?:\.\d+)?|\.\d+)(?!\w)"
)
_SPAN_RE_NOMERGE = re.compile(r"(?<![\w.])(?:[-+\u2212] ?)?(?:\d+(?:\.\d+)?|\.\d+)(?!\w)")


def number_spans(text: str, merge_spaced_digits: bool = True) -> list[tuple[int, int]]:
    """Character spans ``[start, end)`` of the numbers in an answer.

    A number includes its sign (also ``"- 4"`` with one space, and the unicode minus). With
    ``merge_spaced_digits`` (the binned format), single digits separated by single spaces are one
    number (``"6 0"`` is 60, ``"- 1 0"`` is -10). Digits glued to letters (``Qwen2``) are not
    numbers.

    Args:
        text: The answer.
        merge_spaced_digits: Treat ``"6 0"`` as one number.

    Returns:
        Non-overlapping spans in text order; ``text[s:e]`` is the number's text.
    """
    rx = _SPAN_RE if merge_spaced_digits else _SPAN_RE_NOMERGE
    return [m.span() for m in rx.finditer(text)]


def mask_numbers(
    text: str,
    k: int,
    seed: int | None = None,
    mask: str = "<mask>",
    merge_spaced_digits: bool = True,
) -> str:
    """Replace ``k`` randomly chosen numbers of an answer by ``mask`` (masked-number LM input).

    Args:
        text: The answer.
        k: How many numbers to mask (all of them if there are fewer).
        seed: Seed of the choice.
        mask: The replacement token.
        merge_spaced_digits: As :func:`number_spans`.

    Returns:
        The text with the chosen numbers replaced.
    """
    import random

    spans = number_spans(text, merge_spaced_digits)
    chosen = sorted(random.Random(seed).sample(spans, min(k, len(spans))), reverse=True)
    for s, e in chosen:
        text = text[:s] + mask + text[e:]
    return text


# ---------------------------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ParseResult:
    """The outcome of parsing one answer.

    Attributes:
        action: The parsed action (point in pixels (row, col) clipped to the image, unit up,
            unit forward orthogonal to up), or ``None`` on failure.
        ok: Whether an action was parsed.
        error: Why it failed (``None`` on success).
        format: The format recognised: ``canonical`` (exactly the canonical template),
            ``normalized`` (normalised point, any wording), ``pixels`` (pixel point),
            ``manipllm`` (integer pixel point and integer 0.02 direction bins), ``binned``
            (point x 100, directions x 10, the released fine-tuning format) or ``unknown``.
        notes: Non-fatal remarks (several candidates for a field, a point clipped to the image).
    """

    action: PoseAction | None
    ok: bool
    error: str | None
    format: str
    notes: tuple[str, ...] = field(default=())


_MINUS_CHARS = "\u2212\u2012\u2013\u2010\u2011\ufe63\uff0d"
_TRANSLATE = str.maketrans(
    {
        **{ch: "-" for ch in _MINUS_CHARS},
        "\uff08": "(",
        "\uff09": ")",
        "\uff0c": ",",
        "\uff1a": ":",
        "\uff3b": "[",
        "\uff3d": "]",
        "*": " ",
        "`": " ",
        "\u00a0": " ",
    }
)

_BRACKET_RE = re.compile(r"[(\[{]([^()\[\]{}]*)[)\]}]")
_KEY_PREFIX_RE = re.compile(r"""^["']?([A-Za-z_][A-Za-z0-9_ ]{0,30}?)["']?\s*[:=]\s*""")
_BARE_KEY_RE = re.compile(r"^(x|y|z|row|col|column|r|c)\s+(?=[-+.\d])", re.I)
_PART_RE = re.compile(
    r"^(?P<sign>[-+])?\s*(?:(?P<spaced>\d(?:\s+\d)+)|(?P<num>(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?)"
    r"|(?P<special>nan|inf|infinity))\s*(?:px|pixels?)?$",
    re.I,
)
_NUM = r"[-+]?(?:\d+\.\d+|\.\d+|\d+)"
_KV_RE = re.compile(rf"(?<![A-Za-z_])(x|y|z|row|col|column)\s*[:=]\s*({_NUM})(?![\w]|\.\d)", re.I)
_KV_GAP_RE = re.compile(r"^\s*[,;]?\s*(?:and\s+)?$", re.I)
_BARE_RE = re.compile(
    rf"(?<![\w.]){_NUM}(?![\w]|\.\d)(?:(?:[ \t]*[,;][ \t]*|[ \t]+){_NUM}(?![\w]|\.\d))+"
)
_BARE_NUM_RE = re.compile(rf"(?<![\w.]){_NUM}(?![\w]|\.\d)")
_LABEL_RE = re.compile(
    r"(?P<forward>(?<![a-z])(?:forward|fwd)(?![a-z]))"
    r"|(?P<up>(?<![a-z])(?:up|upward|approach)(?![a-z]))"
    r"|(?P<point>contact|grasp(?:ing)?[\s_-]*(?:point|position|location|pixel)"
    r"|(?<![a-z])(?:point|pixel|location|position|coordinates?)(?![a-z]))",
    re.I,
)
_CANONICAL_RE = re.compile(
    rf"^contact point is \(\s*{_NUM}\s*,\s*{_NUM}\s*\)\s*,\s*gripper up direction is "
    rf"\[\s*{_NUM}\s*,\s*{_NUM}\s*,\s*{_NUM}\s*\]\s*,\s*gripper forward direction is "
    rf"\[\s*{_NUM}\s*,\s*{_NUM}\s*,\s*{_NUM}\s*\]\s*\.?$",
    re.I,
)

_FIELD_NAMES = {"point": "contact point", "up": "up direction", "forward": "forward direction"}


@dataclass
class _Group:
    """A run of numbers found in the answer."""

    start: int
    end: int
    values: list[float]
    spaced: bool = False  # some number written with space-separated digits ("6 0")
    compact: bool = False  # written without any whitespace, e.g. "(60,45)"
    integers: bool = True  # every number written without a decimal point
    keys: list[str] = field(default_factory=list)
    bad: str | None = None  # a non-numeric component
    n_parts: int = 0  # components written, numeric or not
    bare: bool = False  # not in brackets nor key=value: only used right after a label
    label: str | None = None


def _parse_part(part: str) -> tuple[float, bool, bool, str | None] | None:
    """One comma-separated component -> (value, spaced, integer, key), or None if not numeric."""
    key = None
    part = part.strip()
    m = _KEY_PREFIX_RE.match(part)
    if m:
        key = m.group(1).strip().lower()
        part = part[m.end() :]
    else:
        m = _BARE_KEY_RE.match(part)
        if m:
            key = m.group(1).lower()
            part = part[m.end() :]
    m = _PART_RE.match(part.strip())
    if not m:
        return None
    sign = -1.0 if m.group("sign") == "-" else 1.0
    if m.group("spaced"):
        return sign * float(re.sub(r"\s+", "", m.group("spaced"))), True, True, key
    if m.group("special"):
        sp = m.group("special").lower()
        return (math.nan if sp == "nan" else sign * math.inf), False, False, key
    num = m.group("num")
    integer = "." not in num and "e" not in num.lower()
    return sign * float(num), False, integer, key


def _group_from_content(start: int, end: int, content: str) -> _Group | None:
    """Parse the inside of a bracket pair; None when it holds no number at all."""
    if not re.search(r"\d|nan|inf|mask", content, re.I):
        return None
    if re.search(r"[,;]", content):
        parts = [p for p in re.split(r"[,;]", content) if p.strip()]
    else:
        # numpy style "[0.75 -0.43 0.68]"; glue a lone sign to the next token ("- 4").
        toks = content.split()
        parts = []
        for t in toks:
            if parts and parts[-1] in ("-", "+"):
                parts[-1] += t
            else:
                parts.append(t)
    g = _Group(start, end, [], compact=not re.search(r"\s", content), n_parts=len(parts))
    for p in parts:
        r = _parse_part(p)
        if r is None:
            g.bad = f"non-numeric component {p.strip()!r}"
            continue
        v, spaced, integer, key = r
        g.values.append(v)
        g.spaced |= spaced
        g.integers &= integer
        if key is not None:
            g.keys.append(key)
    return g


def _find_groups(text: str) -> list[_Group]:
    groups: list[_Group] = []
    masked = list(text)
    for m in _BRACKET_RE.finditer(text):
        g = _group_from_content(m.start(), m.end(), m.group(1))
        if g is not None:
            groups.append(g)
        masked[m.start() : m.end()] = "\x00" * (m.end() - m.start())
    rest = "".join(masked)
    # x=..., y=... (outside brackets)
    kvs = list(_KV_RE.finditer(rest))
    i = 0
    while i < len(kvs):
        chain = [kvs[i]]
        while (
            i + len(chain) < len(kvs)
            and len(chain) < 3
            and _KV_GAP_RE.match(rest[chain[-1].end() : kvs[i + len(chain)].start()])
        ):
            chain.append(kvs[i + len(chain)])
        if len(chain) >= 2:
            vals = [float(m.group(2)) for m in chain]
            g = _Group(chain[0].start(), chain[-1].end(), vals, n_parts=len(vals))
            g.keys = [m.group(1).lower() for m in chain]
            g.integers = all("." not in m.group(2) for m in chain)
            groups.append(g)
            s, e = chain[0].start(), chain[-1].end()
            rest = rest[:s] + "\x00" * (e - s) + rest[e:]
        i += len(chain)
    # bare runs of numbers ("Contact point: 0.65, 0.52"); kept only right after a label.
    for m in _BARE_RE.finditer(rest):
        nums = _BARE_NUM_RE.findall(m.group(0))
        if len(nums) in (2, 3):
            g = _Group(m.start(), m.end(), [float(x) for x in nums], bare=True, n_parts=len(nums))
            g.integers = all("." not in x for x in nums)
            groups.append(g)
    groups.sort(key=lambda g: g.start)
    return groups


def _label_groups(text: str, groups: list[_Group]) -> None:
    """Label each group from the labels between it and the previous group.

    Arity decides between labels in the same stretch of text: a 2-vector takes a point label
    (an "up" in "pick up the handle at (..)" is prose); a 3-vector takes the last up/forward label
    (a "coordinates" in "up direction in camera coordinates: [..]" is prose), else a point label
    (a 3D contact point, reported as such).
    """
    prev_end = 0
    for g in groups:
        labels = [m.lastgroup for m in _LABEL_RE.finditer(text[prev_end : g.start])]
        n = g.n_parts
        dirs = [lab for lab in labels if lab in ("up", "forward")]
        if n == 2:
            g.label = "point" if "point" in labels else None
        elif n == 3:
            g.label = dirs[-1] if dirs else ("point" if "point" in labels else None)
        else:
            g.label = labels[-1] if labels else None
        prev_end = g.end


def _point_order(g: _Group) -> tuple[float, float]:
    """(row, col) of a 2-group, honouring explicit col/row or y/x keys written in that order."""
    a, b = g.values
    if len(g.keys) == 2:
        k0, k1 = g.keys
        if (k0 in ("col", "column", "c") and k1 in ("row", "r")) or (k0 == "y" and k1 == "x"):
            return b, a
    return a, b


def _fail(error: str, fmt: str = "unknown", notes: list[str] | None = None) -> ParseResult:
    return ParseResult(None, False, error, fmt, tuple(notes or ()))


def parse_answer(
    text: str | None,
    height: int,
    width: int,
    point_scale: PointScale = "auto",
    pick: Literal["first", "last"] = "first",
) -> ParseResult:
    """Parse an MLLM answer into an action; never raises on a bad answer.

    See the module docstring for the formats accepted and the (row, col) convention.

    Args:
        text: The model's answer.
        height: Image height H in pixels.
        width: Image width W in pixels.
        point_scale: ``auto`` (guess per answer), ``normalized`` (row/H, col/W), ``pixels`` or
            ``binned`` (normalised x 100).
        pick: Which candidate to take when a field appears several times.

    Returns:
        A :class:`ParseResult`; ``ok=False`` with ``error`` saying why on failure.

    Raises:
        ValueError: Non-positive image size or an unknown ``point_scale``/``pick`` (programming
            errors).
    """
    _check_size(height, width)
    if point_scale not in ("auto", "normalized", "pixels", "binned"):
        raise ValueError(f"unknown point_scale {point_scale!r}")
    if pick not in ("first", "last"):
        raise ValueError(f"unknown pick {pick!r}")
    if text is None or not str(text).strip():
        return _fail("empty answer")
    raw = str(text)
    t = raw.translate(_TRANSLATE)
    groups = _find_groups(t)
    if not groups and not re.search(r"\d", t):
        return _fail("no numbers in answer")
    _label_groups(t, groups)

    notes: list[str] = []
    cands: dict[str, list[_Group]] = {"point": [], "up": [], "forward": []}
    bad: dict[str, list[str]] = {"point": [], "up": [], "forward": []}
    unl2: list[_Group] = []
    unl3: list[_Group] = []
    for g in groups:
        n = len(g.values)
        lab = g.label
        if g.bare and (lab is None or (lab == "point") != (n == 2)):
            continue
        if g.bad is not None:
            if lab is not None:  # a valid labelled candidate, if any, wins over this one
                bad[lab].append(f"{_FIELD_NAMES[lab]} has a {g.bad}")
            elif g.n_parts == 2:
                unl2.append(g)
            elif g.n_parts == 3:
                unl3.append(g)
            continue
        if lab == "point":
            if n == 2:
                cands["point"].append(g)
            else:
                bad["point"].append(f"contact point has {n} numbers, expected 2")
        elif lab in ("up", "forward"):
            if n == 3:
                cands[lab].append(g)
            else:
                bad[lab].append(f"{_FIELD_NAMES[lab]} has {n} numbers, expected 3")
        elif n == 2:
            unl2.append(g)
        elif n == 3:
            unl3.append(g)

    def choose(lst: list[_Group], name: str) -> _Group | None:
        if not lst:
            return None
        if len(lst) > 1:
            notes.append(f"{len(lst)} candidates for the {_FIELD_NAMES[name]}; used the {pick}")
        return lst[0] if pick == "first" else lst[-1]

    point = choose(cands["point"] or unl2, "point")
    up = choose(cands["up"], "up")
    fwd = choose(cands["forward"], "forward")
    free = list(unl3) if pick == "first" else list(reversed(unl3))
    if pick == "first":
        if up is None and free:
            up = free.pop(0)
        if fwd is None and free:
            fwd = free.pop(0)
    else:  # last: forward is the last free vector, up the one before it
        if fwd is None and free:
            fwd = free.pop(0)
        if up is None and free:
            up = free.pop(0)

    # --- format ---
    pgroups = [g for g in (point, up, fwd) if g is not None]
    if point_scale != "auto":
        scale = point_scale
    elif point is not None and (
        any(g.spaced for g in pgroups)
        or (point.compact and point.integers and all(0 <= v <= 100 for v in point.values))
    ):
        scale = "binned"
    elif point is not None and any(v > 1 for v in point.values):
        scale = "pixels"
    else:
        scale = "normalized"
    fmt = scale
    if scale == "pixels" and point is not None and point.integers:
        dirs = [g for g in (up, fwd) if g is not None]
        if (
            dirs
            and all(g.integers for g in dirs)
            and any(abs(v) > 1 for g in dirs for v in g.values)
        ):
            fmt = "manipllm"
    if scale == "normalized" and _CANONICAL_RE.match(t.strip()):
        fmt = "canonical"

    # --- missing fields ---
    for name, g in (("point", point), ("up", up), ("forward", fwd)):
        if g is None:
            if bad[name]:
                return _fail(bad[name][0], fmt if pgroups else "unknown", notes)
            n3 = len(unl3) + len(cands["up"]) + len(cands["forward"])
            extra = f" (found {n3} 3-vector{'s' if n3 != 1 else ''})" if name != "point" else ""
            return _fail(
                f"no {_FIELD_NAMES[name]} found{extra}", fmt if pgroups else "unknown", notes
            )
    assert point is not None and up is not None and fwd is not None
    for name, g in (("point", point), ("up", up), ("forward", fwd)):
        if g.bad is not None:
            return _fail(f"{_FIELD_NAMES[name]} has a {g.bad}", fmt, notes)

    # --- point ---
    r, c = _point_order(point)
    if not (math.isfinite(r) and math.isfinite(c)):
        return _fail(f"contact point is not finite: ({r}, {c})", fmt, notes)
    if scale == "binned":
        r, c = r / 100.0 * height, c / 100.0 * width
    elif scale == "normalized":
        r, c = r * height, c * width
    if scale == "pixels":
        inside = 0.0 <= r < height and 0.0 <= c < width
    else:  # a normalised 1.00 is the last row/column (335/336 rounds to 1.00)
        inside = 0.0 <= r <= height and 0.0 <= c <= width
    if not inside:
        return _fail(
            f"contact point (row {r:.1f}, col {c:.1f}) px is outside the {height}x{width} image "
            f"(read as {scale})",
            fmt,
            notes,
        )
    rc, cc = min(r, height - 1.0), min(c, width - 1.0)
    if (rc, cc) != (r, c):
        notes.append(f"contact point ({r:.1f}, {c:.1f}) clipped to the last row/column")

    # --- directions ---
    pair = _orthonormal_pair(tuple(up.values), tuple(fwd.values))
    if isinstance(pair, str):
        return _fail(pair, fmt, notes)
    u, f = pair
    return ParseResult(PoseAction((rc, cc), u, f), True, None, fmt, tuple(notes))
