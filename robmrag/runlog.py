"""Append-only JSONL logs behind a fingerprint header: how long stages resume after a crash.

Line 1 is ``{"fingerprint": ...}``; every other line is one finished item. A reader with another
fingerprint gets nothing (the inputs changed, start over); a line cut by a crash is skipped, so
that item is simply redone.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Hashable
from pathlib import Path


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
