"""Where a served refinement's time goes: one K = 6 refinement at the paper profile's image size,
split into lifting, rendering and the IMD_k scorer, and the scorer split into its own steps.

The H100 slice (``reports/metrics/gpu_slice_zero_shot_h100.json``) gave a refinement median of
484 ms, 271 of them in the IMD of its 7 candidates, although one dense encoder call of one picture
takes 7.8 ms there (``bench_encoder_parts_gpu_h100.json``). This script times, on the machine it
runs on and with the library's own functions, what that scorer does for each candidate
(:func:`robmrag.evaluate.method.imd_scorer`): the dense features of the rendered picture, its
foreground cells on the feature grid, and the nearest-neighbour matching against the query's
cells (:func:`robmrag.retrieval.imd.instance_matching_distance`). The reference and the query
are two views of the synthetic cabinet (:mod:`robmrag.refine.synthetic`) at the profile's
``kb.feature_size`` and its first ``refine.k`` offsets. Usage (from the repository root)::

    python scripts/bench_refine_imd.py OUT.json [--params profiles/paper.yaml] [--threads 1 2]

``--threads``: torch threads, each in its own measurement (1 is an evaluation worker's or a
service replica's share of the cores when there are as many workers as cores). The scorer is
timed twice: with numpy's BLAS pool as numpy sized it at import, one thread per core
(``blas_threads``, beside torch's own pool; what every worker and replica had before
``robmrag.parallel.cap_threads`` reached loaded pools), and with that pool capped to one thread
(``scorer_blas1_ms``, through threadpoolctl, as a worker now has it when it has one core).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from bench_encoder_parts import _median_ms  # scripts/ is sys.path[0] of a script


def _blas_threads() -> int | None:
    """Threads of the BLAS library numpy loaded (``None`` when threadpoolctl cannot tell)."""
    from threadpoolctl import threadpool_info

    pools = [p["num_threads"] for p in threadpool_info() if p.get("user_api") == "blas"]
    return max(pools) if pools else None


def _with_blas_threads(n: int, fn: Any) -> Any:
    """``fn()`` with every loaded BLAS pool limited to ``n`` threads."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=n, user_api="blas"):
        return fn()


def scorer_steps(dense: Any, query_cells: np.ndarray, img: np.ndarray) -> dict[str, Any]:
    """The IMD scorer's steps for one candidate picture, one at a time, as
    :func:`robmrag.evaluate.method.imd_scorer` takes them (its picture already at the feature
    size): the dense features, the foreground cells, the matching. Returns each step's output
    (``imd`` is the scorer's value)."""
    from robmrag.encoders import mask_to_grid
    from robmrag.evaluate.method import _foreground
    from robmrag.retrieval.imd import instance_matching_distance, masked_cells

    feats = dense.features([img])[0]
    fg = _foreground(img)
    grid = mask_to_grid(fg, tuple(feats.shape[1:])) if fg.any() else None
    cells = masked_cells(feats, grid)
    return {"feats": feats, "cells": cells,
            "imd": float(instance_matching_distance(query_cells, cells))}


def measure(params: dict[str, Any], threads: int, repeats: int,
            side: int | None = None) -> dict[str, Any]:
    """One row: the scorer's steps and one whole refinement, median ms, at ``threads``
    (``side``: the picture side instead of the profile's ``kb.feature_size``)."""
    from robmrag.encoders import build_dense_encoder, mask_to_grid
    from robmrag.evaluate.method import _foreground, imd_scorer
    from robmrag.refine.align import refine_reference
    from robmrag.refine.gaussians import RGBDLifter
    from robmrag.refine.render import intrinsics, render, to_uint8
    from robmrag.refine.synthetic import cabinet, raycast, sphere_camera
    from robmrag.retrieval.imd import instance_matching_distance, masked_cells

    torch.set_num_threads(threads)
    side = int(params["kb"]["feature_size"]) if side is None else int(side)
    stride = int(params["refine"]["stride"])
    dense_cfg = {k: v for k, v in params["encoders"]["dense"].items() if k != "name"}
    dense_cfg["device"] = "cpu"
    dense = build_dense_encoder(params["encoders"]["dense"]["name"], **dense_cfg)
    boxes, markers = cabinet()
    K = intrinsics(side, side)
    ref = raycast(boxes, K, sphere_camera(math.pi * 1.1, 0.6, 4.0), side, side, markers)
    query = raycast(boxes, K, sphere_camera(math.pi * 1.1 + 0.3, 0.6, 4.0), side, side, markers)
    qf = dense.features([query.rgb])[0]
    query_cells = masked_cells(qf, mask_to_grid(query.object_mask, tuple(qf.shape[1:])))
    lifter = RGBDLifter(stride=stride, backend="cpu")
    g = lifter.reconstruct(ref.rgb, ref.depth, ref.object_mask, K, ref.cam2world)
    img = to_uint8(render(g, K, ref.cam2world, side, side, backend="cpu").rgb)
    steps = scorer_steps(dense, query_cells, img)
    feats, cand_cells = steps["feats"], steps["cells"]
    scorer = imd_scorer(dense, side, query_cells)
    if scorer(img, None) != steps["imd"]:
        raise RuntimeError("bench_refine_imd: the steps timed here are not the scorer's")
    offsets = [tuple(o) for o in params["refine"]["offsets"][: int(params["refine"]["k"])]]

    def refine() -> Any:
        return refine_reference(ref, (side / 2, side / 2), (1, 0, 0), (0, 1, 0), None, scorer,
                                offsets, reconstructor=lifter, centre=np.zeros(3), backend="cpu")

    refine()  # warm-up
    one_run = refine()
    return {
        "threads": threads, "side_px": side, "lifter_stride": stride, "gaussians": len(g),
        "query_cells": int(len(query_cells)), "candidate_cells": int(len(cand_cells)),
        "feature_dim": int(feats.shape[0]),
        "scorer_ms": _median_ms(lambda: scorer(img, None), repeats),
        # numpy's BLAS (the matching's matrix product) keeps its own thread pool, sized at import
        # from the core count, whatever torch.set_num_threads says; capped here to one thread
        "blas_threads": _blas_threads(),
        "scorer_blas1_ms": _with_blas_threads(
            1, lambda: _median_ms(lambda: scorer(img, None), repeats)),
        "dense_features_1_picture_ms": _median_ms(lambda: dense.features([img]), repeats),
        "dense_features_7_pictures_one_call_ms": _median_ms(
            lambda: dense.features([img] * 7), max(1, repeats // 2)),
        "foreground_cells_ms": _median_ms(
            lambda: masked_cells(feats, mask_to_grid(_foreground(img), tuple(feats.shape[1:]))),
            repeats),
        "nn_matching_ms": _median_ms(
            lambda: instance_matching_distance(query_cells, cand_cells), repeats),
        "refine_k_ms": _median_ms(refine, max(1, repeats // 2)),
        "refine_parts_ms_one_run": {k: round(1e3 * v, 1) for k, v in one_run.timings.items()},
        "candidates": len(one_run.imds) + 1,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--params", type=Path, default=Path("profiles/paper.yaml"))
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--side", type=int, default=None,
                    help="picture side (default: the profile's kb.feature_size)")
    a = ap.parse_args(argv)
    params = yaml.safe_load(a.params.read_text())
    rows = []
    for n in a.threads:
        row = measure(params, n, a.repeats, a.side)
        print(json.dumps(row), flush=True)
        rows.append(row)
    res = {
        "what": "median ms of a K-offset refinement's IMD scorer steps on CPU "
                "(scripts/bench_refine_imd.py docstring), the synthetic cabinet",
        "params": str(a.params), "machine": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(), "torch": torch.__version__,
        "rows": rows,
        "command": "python scripts/bench_refine_imd.py " + " ".join(argv or sys.argv[1:]),
    }
    a.out.write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
