"""Did a `dvc repro` reproduce an earlier run? Compare the working tree's run with a git revision's.

Compares three things, each with what varies by design set aside:

- the metrics JSON files and tables under ``reports/`` (``git diff`` against ``REV``): every JSON
  leaf that differs, except leaves whose key path names a wall time (:data:`TIMING`);
- every ``*.jsonl`` of the DVC outputs (rows, validation): the rows as a multiset, each without
  its wall times and the method ``fingerprint`` (which hashes the code, so it changes with any
  code change), against the same file of ``REV``'s run read from the DVC cache;
- every other file of the DVC outputs: byte for byte (md5 in the cached directory listings),
  and for ``.npz`` archives array by array; a file of an output directory that only one of the
  two runs has is named (``absent now``, ``only in this run``).

What it prints, per file that differs beyond that, is what differs. Run from the repository
root after the repro, before committing it (``REV`` defaults to ``HEAD``)::

    python scripts/compare_runs.py [REV] [--out compare.json]

It needs the earlier run's outputs in the DVC cache (``.dvc/cache``), as a repro on the same
checkout leaves them.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

#: Key paths of JSON leaves that hold wall times (or are derived from them).
TIMING = re.compile(r"(second|wall|_s$|_s_|_ms|time|elapsed|per_min|per_s$|/start$|/end$|minutes|"
                    r"rss|throughput|s/episode|_s/|step/s)", re.I)
#: Row fields set aside when rows are compared.
ROW_VOLATILE = re.compile(r"(wall|_ms|seconds|time|^fingerprint$)", re.I)


def leaves(x: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``(key path, value)`` of every leaf of a JSON value (``/a/b[2]``)."""
    if isinstance(x, dict):
        for k, v in x.items():
            yield from leaves(v, f"{prefix}/{k}")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from leaves(v, f"{prefix}[{i}]")
    else:
        yield prefix, x


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def json_differences(old: Any, new: Any, timing: re.Pattern[str] = TIMING
                     ) -> tuple[list[str], int]:
    """The leaves that differ outside wall-time leaves (``path: old -> new``), and how many
    wall-time leaves differ."""
    a, b = dict(leaves(old)), dict(leaves(new))
    diff = sorted(k for k in set(a) | set(b) if not _same(a.get(k), b.get(k)))
    results = [f"{k}: {a.get(k)} -> {b.get(k)}" for k in diff if not timing.search(k)]
    return results, len(diff) - len(results)


def _strip(x: Any, volatile: re.Pattern[str]) -> Any:
    if isinstance(x, dict):
        return {k: _strip(v, volatile) for k, v in x.items() if not volatile.search(k)}
    if isinstance(x, list):
        return [_strip(v, volatile) for v in x]
    return x


def rows_equal(old_text: str, new_text: str, volatile: re.Pattern[str] = ROW_VOLATILE) -> bool:
    """Whether two JSON-lines texts hold the same rows (in any order), each row without its
    ``volatile`` fields."""
    def rows(text: str) -> list[str]:
        return sorted(json.dumps(_strip(json.loads(ln), volatile), sort_keys=True)
                      for ln in text.splitlines() if ln.strip())

    return rows(old_text) == rows(new_text)


def csv_differences(old_text: str, new_text: str, timing: re.Pattern[str] = TIMING
                    ) -> list[str]:
    """Cells of a CSV table that differ (``row i, column: old -> new``), outside wall-time
    columns; a changed header or row count is one entry."""
    import csv
    import io

    a = list(csv.reader(io.StringIO(old_text)))
    b = list(csv.reader(io.StringIO(new_text)))
    if not a or not b or a[0] != b[0] or len(a) != len(b):
        return [f"header or shape: {a[:1]} x {len(a)} rows -> {b[:1]} x {len(b)} rows"]
    cols = [i for i, c in enumerate(a[0]) if not timing.search(c)]
    return [f"row {r}, {a[0][i]}: {ra[i]} -> {rb[i]}" for r, (ra, rb) in
            enumerate(zip(a[1:], b[1:], strict=True), 1) for i in cols if ra[i] != rb[i]]


def _git(*args: str) -> str | None:
    r = subprocess.run(["git", *args], capture_output=True, text=True)
    return r.stdout if r.returncode == 0 else None


def _cached(cache: Path, md5: str) -> Path:
    return cache / "files" / "md5" / md5[:2] / md5[2:]


def _outs(lock: dict[str, Any]) -> dict[str, str]:
    return {o["path"]: o["md5"] for s in lock.get("stages", {}).values()
            for o in s.get("outs", []) if "md5" in o}


def _npz_equal(a: Path, b: Path) -> bool:
    import numpy as np

    za, zb = np.load(a, allow_pickle=False), np.load(b, allow_pickle=False)
    return set(za.files) == set(zb.files) and all(
        k == "fingerprint" or np.array_equal(za[k], zb[k]) for k in za.files)


def compare_outputs(old_lock: dict[str, Any], new_lock: dict[str, Any], cache: Path,
                    root: Path = Path(".")) -> dict[str, str]:
    """Per DVC output file that differs from the old run's beyond what varies by design: why."""
    found: dict[str, str] = {}
    old, new = _outs(old_lock), _outs(new_lock)
    for path, md5 in sorted(new.items()):
        if path.startswith("reports/") or old.get(path) == md5:
            continue
        if path not in old:
            found[path] = "a new output"
            continue
        if not md5.endswith(".dir"):
            found[path] = "a changed file"
            continue
        listing = _cached(cache, old[path])
        if not listing.is_file():
            found[path] = f"the old run's listing is not in the cache ({listing})"
            continue
        before = {e["relpath"]: e["md5"] for e in json.loads(listing.read_text())}
        for rel, m in sorted(before.items()):
            p = root / path / rel
            if not p.is_file():
                found[f"{path}/{rel}"] = "absent now"
            elif hashlib.md5(p.read_bytes()).hexdigest() == m:
                continue
            elif rel.endswith(".jsonl"):
                if not rows_equal(_cached(cache, m).read_text(), p.read_text()):
                    found[f"{path}/{rel}"] = "other rows (beyond wall times and fingerprints)"
            elif rel.endswith(".npz"):
                if not _npz_equal(_cached(cache, m), p):
                    found[f"{path}/{rel}"] = "other arrays"
            else:
                found[f"{path}/{rel}"] = "other bytes"
        for rel in sorted(set(_listing(cache, md5, root / path)) - set(before)):
            found[f"{path}/{rel}"] = "only in this run"
    return found


def _listing(cache: Path, md5: str, folder: Path) -> list[str]:
    """The files of a DVC output directory: its cached listing (``md5``), or, where the cache
    lacks it (before ``dvc commit``), the files in ``folder``."""
    listing = _cached(cache, md5)
    if listing.is_file():
        return [e["relpath"] for e in json.loads(listing.read_text())]
    return [p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()]


def compare_reports(rev: str) -> dict[str, Any]:
    """Per changed metrics JSON or table under ``reports/``: the differing result leaves
    (JSON) or lines (tables)."""
    out: dict[str, Any] = {}
    names = (_git("diff", "--name-only", rev, "--", "reports/metrics", "reports/tables") or "")
    for name in names.split():
        old, p = _git("show", f"{rev}:{name}"), Path(name)
        if old is None or not p.is_file():
            out[name] = "added" if old is None else "removed"
        elif name.endswith(".json"):
            results, n_timing = json_differences(json.loads(old), json.loads(p.read_text()))
            out[name] = results or f"wall times only ({n_timing} leaves)"
        elif name.endswith(".csv"):
            out[name] = csv_differences(old, p.read_text()) or "wall-time columns only"
        elif name.endswith((".md", ".tex")):
            n = sum(a != b for a, b in zip(old.splitlines(), p.read_text().splitlines(),
                                           strict=False))
            out[name] = f"rendered table: {n} lines differ (compare its .csv)"
    return out


def main(argv: list[str] | None = None) -> int:
    import yaml

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rev", nargs="?", default="HEAD", help="the earlier run's git revision")
    ap.add_argument("--out", type=Path, help="also write the findings here as JSON")
    ap.add_argument("--cache", type=Path, default=Path(".dvc/cache"))
    a = ap.parse_args(argv)
    old_lock = _git("show", f"{a.rev}:dvc.lock")
    if old_lock is None:
        sys.exit(f"compare_runs: no dvc.lock at {a.rev}")
    res = {"rev": a.rev, "reports": compare_reports(a.rev),
           "outputs": compare_outputs(yaml.safe_load(old_lock),
                                      yaml.safe_load(Path("dvc.lock").read_text()), a.cache)}
    for name, what in res["reports"].items():
        print(f"{name}: {what if isinstance(what, str) else '; '.join(what[:4])}")
    for name, what in res["outputs"].items():
        print(f"{name}: {what}")
    if not res["outputs"]:
        print("DVC outputs: every file equal to the earlier run's, or equal rows apart from wall "
              "times and fingerprints")
    if a.out:
        a.out.write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
