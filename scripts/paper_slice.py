"""Run a slice of the paper profile stage by stage and time it; writes one JSON file.

Usage (from the repository root; on the GPU machine or anywhere)::

    python scripts/paper_slice.py OUT.json STAGES [key=value ...]

``STAGES`` is a comma list of ``assets, testset, kb, evaluate`` (``evaluate`` = the zero-shot
setting with the training-free transfer generator). ``key=value`` overrides a dotted params key
of ``profiles/paper.yaml`` (values parsed as YAML), e.g. ``testset.episodes_per_category=10``.
The stages are called as the notebooks call them (``robmrag.stages.run_*``), without papermill,
so the times are the stages' own work. Each stage's wall time, its counts and a throughput are
written to ``OUT.json`` as soon as the stage ends; a stage's data stays in ``base.data_dir``, so a
later call with the next stages resumes from it.
"""

from __future__ import annotations

import json
import platform
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import yaml


def _set(raw: dict, dotted: str, value: Any) -> None:
    *parents, key = dotted.split(".")
    node = raw
    for p in parents:
        node = node.setdefault(p, {})
    node[key] = value


def _hardware() -> dict[str, Any]:
    import os

    import torch

    hw: dict[str, Any] = {"python": platform.python_version(), "torch": torch.__version__,
                          "cpu_count": os.cpu_count(), "cuda": torch.cuda.is_available()}
    if torch.cuda.is_available():
        hw["gpu"] = torch.cuda.get_device_name(0)
    try:
        import sapien

        hw["sapien"] = sapien.__version__
        sapien.render.SapienRenderer()
        hw["sapien_device_summary"] = sapien.render.get_device_summary()
    except Exception as e:  # noqa: BLE001 -- recorded, not fatal
        hw["sapien_error"] = f"{type(e).__name__}: {e}"
    return hw


def main(out_path: str, stages: list[str], overrides: list[str]) -> None:
    from robmrag import config
    from robmrag import stages as S

    raw = yaml.safe_load(Path("profiles/paper.yaml").read_text())
    for o in overrides:
        k, v = o.split("=", 1)
        _set(raw, k, yaml.safe_load(v))
    P = config.params_from_dict(raw, file="profiles/paper.yaml (+ overrides)")
    out = Path(out_path)
    res: dict[str, Any] = json.loads(out.read_text()) if out.is_file() else {}
    res.setdefault("hardware", _hardware())
    res.setdefault("overrides", {})
    res["overrides"].update(dict(o.split("=", 1) for o in overrides))
    res.setdefault("stages", {})

    def done(name: str, t0: float, info: dict[str, Any]) -> None:
        wall = time.perf_counter() - t0
        res["stages"][name] = {"wall_s": round(wall, 1), **info}
        out.write_text(json.dumps(res, indent=2, default=str))
        print(name, json.dumps(res["stages"][name], default=str), flush=True)

    for name in stages:
        t0 = time.perf_counter()
        try:
            if name == "assets":
                r = S.run_assets(P)
                done(name, t0, {"instances": len(r.index)})
            elif name == "testset":
                r = S.run_testset(P)
                n = len(r.episodes)
                trials = int(r.summary["trials"].sum()) if "trials" in r.summary else None
                done(name, t0, {"episodes": n, "trials": trials,
                                "episodes_per_s": round(n / (time.perf_counter() - t0), 2)})
            elif name == "kb":
                r = S.run_kb(P)
                n = len(r.kb)
                done(name, t0, {"records": n, "records_per_min": round(
                    60 * n / (time.perf_counter() - t0), 1),
                    "build": r.metrics.get("build"), "features": r.metrics.get("features")})
            elif name == "evaluate":
                r = S.run_evaluate(P, "zero_shot")
                n = len(r.rows)
                done(name, t0, {"episodes": n, "episodes_per_s": round(
                    n / (time.perf_counter() - t0), 2),
                    "pooled": r.pooled.to_dict(orient="records")})
            else:
                raise ValueError(f"unknown stage {name!r}")
        except Exception as e:  # noqa: BLE001 -- record and stop: later stages need this one
            done(name, t0, {"error": f"{type(e).__name__}: {e}",
                            "trace": traceback.format_exc(-4)})
            break


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2].split(","), sys.argv[3:])
