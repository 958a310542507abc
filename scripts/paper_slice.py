"""Run a slice of the paper profile stage by stage and time it; writes one JSON file.

Usage (from the repository root; on the GPU machine or anywhere)::

    python scripts/paper_slice.py OUT.json STAGES [key=value ...]

``STAGES`` is a comma list of ``assets, testset, kb, pretrain, finetune, evaluate,
evaluate_all`` (``evaluate`` = the zero-shot setting with the training-free transfer generator;
``evaluate_all`` = the All setting with the fine-tuned embedded MLLM, which needs ``pretrain``
and ``finetune`` first). ``key=value`` overrides a dotted params key of ``profiles/paper.yaml``
(values parsed as YAML), e.g. ``testset.episodes_per_category=10``; ``SLICE_PROFILE=
profiles/tiny.yaml`` slices another profile (a check on CPU of what a GPU call will run). The
stages are called as the notebooks call them (``robmrag.stages.run_*``), without papermill, so
the times are the stages' own work. Each stage's wall time, its counts and a throughput
(evaluations: also the per-part medians and the inference service's batch statistics) are
written to ``OUT.json`` as soon as the stage ends; a stage's data stays in ``base.data_dir``, so
a later call with the next stages resumes from it.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml


def apply_overrides(raw: dict, overrides: list[str], who: str) -> None:
    """Set each ``dotted.key=value`` of ``overrides`` in the params dict ``raw`` (values parsed
    as YAML); ``who`` names the script in the error of a malformed one."""
    for o in overrides:
        if "=" not in o:
            raise SystemExit(f"{who}: override {o!r}: expected dotted.key=value")
        dotted, value = o.split("=", 1)
        *parents, key = dotted.split(".")
        node = raw
        for p in parents:
            node = node.setdefault(p, {})
        node[key] = yaml.safe_load(value)


def _hardware() -> dict[str, Any]:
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

    profile = Path(os.environ.get("SLICE_PROFILE", "profiles/paper.yaml"))
    raw = yaml.safe_load(profile.read_text())
    apply_overrides(raw, overrides, "paper_slice")
    P = config.params_from_dict(raw, file=f"{profile} (+ overrides)")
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

    def evaluate(setting: str) -> dict[str, Any]:
        t0 = time.perf_counter()
        r = S.run_evaluate(P, setting)
        root = Path(P.base.data_dir) / "evaluate" / setting
        m = json.loads(Path(r.metrics_path).read_text())
        return {"setting": setting, "episodes": len(r.rows),
                "episodes_per_s": round(len(r.rows) / (time.perf_counter() - t0), 2),
                "timings": m.get("timings"),
                # the service's batch sizes and call times, per training seed where trained
                "service": {str(f.relative_to(root)): json.loads(f.read_text())["parts"]
                            for f in sorted(root.rglob("service.json"))},
                "pooled": r.pooled.to_dict(orient="records")}

    def testset() -> dict[str, Any]:
        t0 = time.perf_counter()
        r = S.run_testset(P)
        n = len(r.episodes)
        trials = int(r.summary["trials"].sum()) if "trials" in r.summary else None
        return {"episodes": n, "trials": trials,
                "episodes_per_s": round(n / (time.perf_counter() - t0), 2)}

    def kb() -> dict[str, Any]:
        t0 = time.perf_counter()
        r = S.run_kb(P)
        n = len(r.kb)
        return {"records": n, "records_per_min": round(60 * n / (time.perf_counter() - t0), 1),
                "build": r.metrics.get("build"), "features": r.metrics.get("features")}

    def trained(run: Any) -> dict[str, Any]:
        m = run(P).metrics
        return {k: m.get(k) for k in ("steps", "seconds_per_step", "seeds", "device",
                                      "torch_threads", "validation") if k in m}

    #: Each stage of a slice: what it reports beside its wall time.
    stage_fns: dict[str, Callable[[], dict[str, Any]]] = {
        "assets": lambda: {"instances": len(S.run_assets(P).index)},
        "testset": testset,
        "kb": kb,
        "pretrain": lambda: trained(S.run_pretrain),
        "finetune": lambda: trained(S.run_finetune),
        "evaluate": lambda: evaluate("zero_shot"),
        "evaluate_all": lambda: evaluate("all"),
    }
    unknown = [n for n in stages if n not in stage_fns]
    if unknown:
        raise SystemExit(f"paper_slice: unknown stage(s) {unknown}; expected some of "
                         f"{list(stage_fns)}")
    for name in stages:
        t0 = time.perf_counter()
        try:
            done(name, t0, stage_fns[name]())
        except Exception as e:  # noqa: BLE001 -- record and stop: later stages need this one
            done(name, t0, {"error": f"{type(e).__name__}: {e}",
                            "trace": traceback.format_exc(-4)})
            break


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2].split(","), sys.argv[3:])
