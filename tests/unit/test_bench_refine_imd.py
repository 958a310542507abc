"""scripts/bench_refine_imd.py: the steps it times are the refinement scorer's, and it writes
one row per thread count."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from tests.scripts import ROOT, load_script

bench = load_script("bench_refine_imd")


def test_the_timed_steps_give_the_scorers_value() -> None:
    from robmrag.encoders import build_dense_encoder, mask_to_grid
    from robmrag.evaluate.method import imd_scorer
    from robmrag.retrieval.imd import masked_cells

    dense = build_dense_encoder("efficientnet-lite0", device="cpu")
    rng = np.random.default_rng(3)
    query = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    qf = dense.features([query])[0]
    mask = np.zeros((64, 64), dtype=bool)
    mask[16:48, 8:40] = True
    query_cells = masked_cells(qf, mask_to_grid(mask, tuple(qf.shape[1:])))
    cand = np.full((64, 64, 3), 255, dtype=np.uint8)
    cand[10:50, 20:60] = rng.integers(0, 200, (40, 40, 3), dtype=np.uint8)
    steps = bench.scorer_steps(dense, query_cells, cand)
    assert steps["imd"] == imd_scorer(dense, 64, query_cells)(cand, None)
    assert 0 < len(steps["cells"]) < qf.shape[1] * qf.shape[2]  # the foreground cells only


def test_writes_a_row_per_thread_count(tmp_path: Path) -> None:
    out = tmp_path / "imd.json"
    bench.main([str(out), "--params", str(ROOT / "profiles/tiny.yaml"), "--threads", "1", "2",
                "--repeats", "1", "--side", "96"])
    res = json.loads(out.read_text())
    k = yaml.safe_load((ROOT / "profiles/tiny.yaml").read_text())["refine"]["k"]
    assert [r["threads"] for r in res["rows"]] == [1, 2]
    for r in res["rows"]:
        assert r["side_px"] == 96 and r["candidates"] == k + 1  # the K offsets and the original
        assert r["dense_features_1_picture_ms"] > 0 and r["nn_matching_ms"] > 0
        assert r["scorer_ms"] > 0 and r["refine_k_ms"] > 0 and r["scorer_blas1_ms"] > 0
        assert r["blas_threads"] is None or r["blas_threads"] >= 1


def test_blas_threads_are_capped_only_inside_the_block() -> None:
    before = bench._blas_threads()
    assert bench._with_blas_threads(1, bench._blas_threads) in (None, 1)
    assert bench._blas_threads() == before
