"""How alike two procedural instances of a category are: a normalised distance over their shape
parameters (``meta.json`` ``params``), for the split report and the near-twin leakage check.

Parameters are flattened (``tank[1]``, ``rows`` as one string); the family label and the
normalising ``rescale`` are left out, so that the distance measures geometry and structure, not
names. Each flattened entry has a term (:func:`parameter_terms`): a numeric one ``|a - b| / range``
(its range over the category's instances being compared, capped at 1), a discrete one (handle
kind, hinge side, part list) 0 or 1, and one that only one of them has 1. A named parameter's term
is the mean of its entries' terms (``extent`` has 3 entries, ``part_layout`` 6 per part), and the
distance is the mean over the union of named parameters: 0 for identical parameters, 1 for nothing
in common. Every named quantity weighs the same, whatever its length: averaging the flattened
entries instead let a long list outweigh everything else (a mouse's 16 part-layout entries against
its 11 other terms) and diluted one family trait to at most 1/14 of a pair of pliers' distance.
What tells two families apart must be a parameter for the distance to see it: the generators write
such a trait (a washing machine's door outline, a door's inserts, a table's pedestals) into their
parameters, never only into the family label.

Folders without parameters (real PartNet-Mobility) get ``None``: the byte-level content hash of
:mod:`robmrag.kb.leakage` is then the only check.
"""

from __future__ import annotations

import itertools
import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

#: Parameters that name rather than measure.
IGNORED = ("family", "rescale")


def flatten_params(params: Mapping[str, Any] | None) -> dict[str, float | str]:
    """``params`` as ``name -> number or string``: numeric lists indexed, other lists joined."""
    out: dict[str, float | str] = {}
    for k, v in (params or {}).items():
        if k in IGNORED or isinstance(v, dict):
            continue
        if isinstance(v, bool):
            out[k] = str(v)
        elif isinstance(v, int | float):
            out[k] = float(v)
        elif isinstance(v, list | tuple):
            if v and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
                for i, x in enumerate(v):
                    out[f"{k}[{i}]"] = float(x)
            else:
                out[k] = ",".join(map(str, v))
        elif v is not None:
            out[k] = str(v)
    return out


def parameter_ranges(flat: Sequence[Mapping[str, float | str]]) -> dict[str, float]:
    """The range (max - min) of every numeric parameter over ``flat``."""
    vals: dict[str, list[float]] = {}
    for f in flat:
        for k, v in f.items():
            if isinstance(v, float):
                vals.setdefault(k, []).append(v)
    return {k: max(v) - min(v) for k, v in vals.items()}


def parameter_name(key: str) -> str:
    """The named parameter a flattened entry belongs to: ``part_layout[3]`` -> ``part_layout``."""
    return key.split("[", 1)[0]


def parameter_terms(a: Mapping[str, float | str], b: Mapping[str, float | str],
                    ranges: Mapping[str, float]) -> dict[str, float]:
    """Each flattened entry's term in [0, 1] (see the module docstring), over the union of both."""
    terms: dict[str, float] = {}
    for k in set(a) | set(b):
        if k not in a or k not in b:
            terms[k] = 1.0
        elif isinstance(a[k], float) and isinstance(b[k], float):
            r = ranges.get(k, 0.0)
            terms[k] = min(1.0, abs(a[k] - b[k]) / r) if r > 1e-12 else float(a[k] != b[k])
        else:
            terms[k] = float(a[k] != b[k])
    return terms


def named_terms(terms: Mapping[str, float]) -> dict[str, float]:
    """The terms of :func:`parameter_terms` per named parameter: the mean of its entries."""
    groups: dict[str, list[float]] = defaultdict(list)
    for k, v in terms.items():
        groups[parameter_name(k)].append(v)
    return {k: sum(v) / len(v) for k, v in groups.items()}


def param_distance(a: Mapping[str, float | str], b: Mapping[str, float | str],
                   ranges: Mapping[str, float]) -> float:
    """The normalised distance of two flattened parameter sets (see the module docstring)."""
    named = named_terms(parameter_terms(a, b, ranges))
    if not named:
        return math.nan
    return sum(named.values()) / len(named)


def nearest(queries: Mapping[str, Mapping[str, Any]], pool: Mapping[str, Mapping[str, Any]]
            ) -> dict[str, tuple[str | None, float]]:
    """For each query instance, its nearest ``pool`` instance and their distance.

    Args:
        queries: ``key -> params`` (``meta.json`` ``params``) of one category's test instances.
        pool: ``key -> params`` of the instances they are compared with (the KB's).

    Returns:
        ``key -> (nearest pool key, distance)``; ``(None, nan)`` when the pool is empty or the
        parameters are missing.
    """
    fq = {k: flatten_params(v) for k, v in queries.items()}
    fp = {k: flatten_params(v) for k, v in pool.items()}
    ranges = parameter_ranges([*fq.values(), *fp.values()])
    out: dict[str, tuple[str | None, float]] = {}
    for k, f in fq.items():
        best: tuple[str | None, float] = (None, math.nan)
        if f:
            for j, g in fp.items():
                if not g:
                    continue
                d = param_distance(f, g, ranges)
                if best[0] is None or d < best[1]:
                    best = (j, d)
        out[k] = best
    return out


def pair_distances(params: Mapping[str, Mapping[str, Any]]) -> list[float]:
    """The distances of every pair of ``params`` (one category's instances), for a scale."""
    flat = {k: flatten_params(v) for k, v in params.items()}
    ranges = parameter_ranges(list(flat.values()))
    return [param_distance(flat[a], flat[b], ranges)
            for a, b in itertools.combinations(sorted(flat), 2) if flat[a] and flat[b]]


def median_or_nan(xs: Sequence[float]) -> float:
    """The median of the finite values of ``xs`` (``nan`` if there are none)."""
    a = np.asarray([x for x in xs if x is not None and math.isfinite(x)], dtype=float)
    return float(np.median(a)) if a.size else math.nan
