"""One metrics JSON from the call files of a paper-profile slice (scripts/gpu_slice.sh).

Each call of ``scripts/gpu_slice.sh`` writes the ``scripts/paper_slice.py`` JSON of the stages it
ran (``call1.json``, ``call2.json``, ...). A stage that a later call resumed (its rows are
written as they come) appears in several; its wall time is then the sum over the calls, and the
summary says so. Usage (from the repository root)::

    python scripts/slice_summary.py OUT.json CALL1.json [CALL2.json ...] [--what TEXT]

``OUT.json`` gets the hardware of the first call that names a GPU, the overrides, every stage's
wall time (per call and in all) and counts, and for the evaluations the per-part medians, the
inference service's batch statistics and the pooled success rates. The zero-shot evaluation's
wall time is also written as ``zero_shot_<episodes>_wall_s`` (issue 16 asks for
``zero_shot_2100_wall_s``, the paper profile's 2,100 test episodes).
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path
from typing import Any

#: Stages of ``paper_slice.py`` that are evaluations: their per-episode medians are reported.
EVALUATIONS = {"evaluate": "zero_shot", "evaluate_all": "all"}


def summarize(calls: list[dict[str, Any]], what: str = "") -> dict[str, Any]:
    """The summary of a slice's call files, in call order (module docstring)."""
    if not calls:
        raise ValueError("slice_summary: no call files")
    hardware = next((c["hardware"] for c in calls if c.get("hardware", {}).get("gpu")),
                    calls[0].get("hardware"))
    overrides: dict[str, Any] = {}
    stages: dict[str, Any] = {}
    for i, call in enumerate(calls, start=1):
        overrides.update(call.get("overrides", {}))
        for name, info in call.get("stages", {}).items():
            prev = stages.get(name, {"wall_s_per_call": {}})
            # the last call's counts and results; an earlier call's error stays named
            s = {"wall_s_per_call": {**prev["wall_s_per_call"], f"call{i}": info.get("wall_s")},
                 "earlier_errors": prev.get("earlier_errors", [])
                 + ([prev["error"]] if "error" in prev else []),
                 **{k: v for k, v in info.items() if k != "wall_s"}}
            if not s["earlier_errors"]:
                del s["earlier_errors"]
            stages[name] = s
    for s in stages.values():
        walls = [w for w in s["wall_s_per_call"].values() if w is not None]
        s["wall_s"] = round(sum(walls), 1)
        s["calls"] = len(walls)
    out: dict[str, Any] = {"what": what, "hardware": hardware, "overrides": overrides,
                           "stages": stages}
    for stage, setting in EVALUATIONS.items():
        s = stages.get(stage)
        if s is None or "error" in s:
            continue
        n = s.get("episodes")
        out[f"{setting}_{n}_wall_s"] = s["wall_s"]
        out[f"{setting}_wall_note"] = (
            f"{n} episodes in one call, the workers' and the service's start-up included"
            if s["calls"] == 1 else
            f"{n} episodes over {s['calls']} calls (resumed), each call's start-up included")
        out[f"{setting}_per_part_ms_median"] = s.get("timings")
    errors = {k: v["error"] for k, v in stages.items() if "error" in v}
    if errors:
        out["errors"] = errors
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("calls", type=Path, nargs="+")
    ap.add_argument("--what", default="", help="what the slice was, with its commands")
    a = ap.parse_args(argv)
    for f in a.calls:
        if not f.is_file():
            raise SystemExit(f"slice_summary: {f}: no such call file")
    res = summarize([json.loads(f.read_text()) for f in a.calls], a.what)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    res["code"] = f"robmrag at commit {head}" if head else None
    a.out.write_text(json.dumps(res, indent=2, default=str) + "\n")
    for k, v in res.items():
        if k.endswith("_wall_s"):
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
