"""Append-only JSONL logs behind a fingerprint header: how long stages resume after a crash.

Line 1 is ``{"fingerprint": ...}``; every other line is one finished item. A reader with another
fingerprint gets nothing (the inputs changed, start over); a line cut by a crash is skipped, so
that item is simply redone. A fingerprint covers the inputs and, through :func:`code_hash`, the
source of the code that computes the items: a re-run after a crash resumes, a re-run after a
code change starts over (DVC re-runs the stage then, and the log must not hand it old rows).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any

import numpy as np

_PACKAGE = Path(__file__).resolve().parent


def code_hash(*parts: str) -> str:
    """SHA-256 (16 hex) of the ``.py`` sources of these parts of the ``robmrag`` package.

    Args:
        parts: Subpackage folders or module files relative to the package (``"sim"``,
            ``"parallel.py"``); folders are read recursively, in sorted order.
    """
    h = hashlib.sha256()
    for part in parts:
        target = _PACKAGE / part
        files = sorted(target.rglob("*.py")) if target.is_dir() else [target]
        for f in files:
            h.update(str(f.relative_to(_PACKAGE)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def json_default(o: Any) -> Any:
    """``json.dumps(default=...)`` for the rows of a log: numpy scalars and arrays as Python."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def fingerprint(payload: dict, code: tuple[str, ...]) -> str:
    """The header fingerprint of a log: SHA-256 (16 hex) of ``payload`` (JSON, keys sorted,
    other objects as ``str``) together with :func:`code_hash` of the ``code`` parts."""
    blob = json.dumps({**payload, "code": code_hash(*code)}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def read_log(path: Path, fingerprint: str, key: Callable[[dict], Hashable],
             keep: Callable[[dict], bool] | None = None) -> dict[Hashable, dict]:
    """The finished items of a log written with ``fingerprint``, by ``key(row)``.

    Args:
        path: The log file (missing: nothing done).
        fingerprint: What the items must have been computed with.
        key: The item key of a row.
        keep: Rows for which this is false are dropped (redone), e.g. crashes.
    """
    if not path.exists():
        return {}
    lines = path.read_text().splitlines()
    try:
        if not lines or json.loads(lines[0]).get("fingerprint") != fingerprint:
            return {}
    except json.JSONDecodeError:
        return {}
    done: dict[Hashable, dict] = {}
    for line in lines[1:]:
        try:
            row = json.loads(line)
        except json.JSONDecodeError:  # cut by a crash: that item is redone
            continue
        if keep is None or keep(row):
            done[key(row)] = row
    return done
