"""RobMRAG's evaluation with its neural parts in the workers and in one inference service.

Runs a setting's RobMRAG method (``zero_shot``: ``evaluate.zero_shot_generator``; ``all``: the
fine-tuned MLLM of the first training seed) on ``--episodes`` test episodes of the built test
set (every k-th, so that the categories are spread) twice, ``serve.mode: in_worker`` and
``service``, with the same workers, the reference cache off and fresh output folders. Writes the
wall times, episodes/s, the service's per-part batch sizes and median call times, whether every
row equals its in-worker twin (:func:`robmrag.serve.method.comparable_row`), and the machine.

    python scripts/bench_serve_eval.py reports/metrics/serve_eval_cpu.json --episodes 24

Reads ``data/kb`` and ``data/testset`` of ``--params`` (``dvc repro kb testset`` first); writes
nothing under ``data/``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--setting", default="zero_shot", choices=("zero_shot", "all"))
    ap.add_argument("--episodes", type=int, default=24)
    ap.add_argument("--workers", type=int, default=None, help="default base.workers")
    args = ap.parse_args(argv)
    from robmrag.config import load_params, testset_dir
    from robmrag.evaluate.runner import evaluate, load_episodes
    from robmrag.serve.method import comparable_row
    from robmrag.stages.evaluate import method_for

    _, P = load_params(args.params)
    P = dataclasses.replace(P, base=dataclasses.replace(P.base, reference_cache=False))
    workers = args.workers or P.base.workers
    eps = load_episodes(testset_dir(P))
    step = max(1, len(eps) // args.episodes)
    eps = eps[::step][:args.episodes]
    spec = method_for(P, args.setting)
    res: dict = {"what": f"RobMRAG {args.setting} ({spec.name}) on {len(eps)} test episodes, "
                         "neural parts in the workers vs one inference service",
                 "params": str(args.params), "profile": P.base.profile, "workers": workers,
                 "episodes": len(eps), "machine": platform.machine(),
                 "processor": platform.processor(), "cpu_count": os.cpu_count()}
    rows = {}
    with tempfile.TemporaryDirectory(prefix="bench_serve_") as tmp:
        for mode in ("in_worker", "service"):
            Pm = dataclasses.replace(P, serve=dataclasses.replace(P.serve, mode=mode))
            out = Path(tmp) / mode
            t0 = time.perf_counter()
            df = evaluate(Pm, spec, eps, out, "bench", workers=workers)
            wall = time.perf_counter() - t0
            rows[mode] = df.to_dict("records")
            key = f"success@{min(P.rollout.deltas):g}"
            res[mode] = {"wall_s": round(wall, 2), "episodes_per_s": round(len(eps) / wall, 3),
                         key: int(df[key].sum()),
                         "predict_ms_median": round(float(df.predict_ms.median()), 1)}
            stats = out / "service.json"
            if stats.exists():
                res[mode]["service"] = json.loads(stats.read_text())
    same, differ = 0, {}
    for a, b in zip(rows["in_worker"], rows["service"], strict=True):
        ca, cb = comparable_row(a), comparable_row(b)
        same += ca == cb
        for k in sorted(set(ca) | set(cb)):
            if ca.get(k) != cb.get(k):
                differ.setdefault(k, []).append([a["episode_id"], ca.get(k), cb.get(k)])
    res["rows_equal"] = f"{same}/{len(rows['service'])}"
    res["differing_fields"] = {k: {"rows": len(v), "first": v[:3]} for k, v in differ.items()}
    brief = {k: ({kk: vv for kk, vv in v.items() if kk != "service"} if isinstance(v, dict)
                 else v) for k, v in res.items()}
    print(json.dumps(brief, indent=1, default=str))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2, default=str) + "\n")


if __name__ == "__main__":
    main()
