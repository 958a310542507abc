"""The same test set whatever the worker count and the backend (local processes, Ray actors)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

pytestmark = pytest.mark.sim


def _testset(proj: Path, workers: int, backend: str) -> list[dict]:
    from robmrag.config import load_params, params_from_dict
    from robmrag.stages.testset import run_testset

    raw, _ = load_params(Path(__file__).resolve().parents[2] / "profiles" / "tiny.yaml")
    raw["base"].update(workers=workers, backend=backend, data_dir=f"data-{backend}-{workers}",
                       reports_dir=None)  # <data_dir>/reports: never the project's reports
    raw["assets"]["categories"] = ["StorageFurniture", "Microwave"]
    raw["testset"]["episodes_per_category"] = 1
    cwd = os.getcwd()
    os.chdir(proj)
    try:
        P = params_from_dict(raw)
        run_testset(P)
        path = Path(P.base.data_dir) / "testset" / "episodes.jsonl"
        return [json.loads(line) for line in path.read_text().splitlines()]
    finally:
        os.chdir(cwd)


def test_process_and_ray_backends_give_the_same_test_set(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    from robmrag.assets import build_library

    for d in ("data-process-1", "data-ray-2"):
        build_library(tmp_path / d / "assets", {"StorageFurniture": 3, "Microwave": 3}, seed=0)
    one = _testset(tmp_path, 1, "process")
    ray_two = _testset(tmp_path, 2, "ray")
    assert len(one) == 2
    for e in one + ray_two:  # asset paths differ only by the data folder
        e["asset_dir"] = Path(e["asset_dir"]).name
    assert one == ray_two
