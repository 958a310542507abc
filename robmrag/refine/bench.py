"""Timings of the refinement on CPU, and the CPU-vs-CUDA comparison.

Usage::

    python -m robmrag.refine.bench            # CPU timings, one thread
    python -m robmrag.refine.bench --compare  # CPU vs CUDA (needs a GPU and gsplat's CUDA build)
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from robmrag.refine.align import refine_reference
from robmrag.refine.gaussians import RGBDLifter
from robmrag.refine.render import compare_backends, intrinsics, render
from robmrag.refine.synthetic import cabinet, raycast, sphere_camera


def _median_time(fn, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def benchmark_cpu(
    profiles: tuple[tuple[int, int], ...] = ((112, 1), (168, 1), (168, 2), (336, 2)),
    threads: int = 1,
    repeats: int = 5,
) -> list[dict[str, float]]:
    """Time lifting, one render and a K = 6 refinement of the synthetic cabinet on the CPU.

    Args:
        profiles: ``(image side, lifter stride)`` pairs.
        threads: torch CPU threads during the measurement (restored afterwards).
        repeats: Repeats per measurement (the median is reported).

    Returns:
        One dict per profile: ``side, stride, n_gaussians, reconstruct_s, render_s, refine_s``.
    """
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    rows = []
    try:
        boxes, markers = cabinet()
        for side, stride in profiles:
            K = intrinsics(side, side)
            c2w = sphere_camera(math.pi * 1.1, 0.6, 4.0)
            view = raycast(boxes, K, c2w, side, side, markers)
            lifter = RGBDLifter(stride=stride)
            g = lifter.reconstruct(view.rgb, view.depth, view.object_mask, K, c2w)
            render(g, K, c2w, side, side, backend="cpu")  # warm-up
            t_rec = _median_time(
                lambda lifter=lifter, view=view, K=K, c2w=c2w: lifter.reconstruct(
                    view.rgb, view.depth, view.object_mask, K, c2w
                ),
                repeats,
            )
            t_ren = _median_time(
                lambda g=g, K=K, c2w=c2w, side=side: render(g, K, c2w, side, side, backend="cpu"),
                repeats,
            )
            target = raycast(boxes, K, sphere_camera(math.pi * 1.1 + 0.3, 0.6, 4.0), side, side)

            def imd(a: np.ndarray, b: np.ndarray) -> float:
                return float(np.linalg.norm(a.astype(np.float32) - b.astype(np.float32)))

            t_ref = _median_time(
                lambda view=view, side=side, target=target, stride=stride: refine_reference(
                    view,
                    (side / 2, side / 2),
                    (1, 0, 0),
                    (0, 1, 0),
                    target.rgb,
                    imd,
                    reconstructor=RGBDLifter(stride=stride),
                    centre=np.zeros(3),
                    backend="cpu",
                ),  # fmt: skip
                max(1, repeats // 2),
            )
            row = {
                "side": side,
                "stride": stride,
                "n_gaussians": len(g),
                "reconstruct_s": t_rec,
                "render_s": t_ren,
                "refine_s": t_ref,
            }
            rows.append(row)
            print(
                f"{side}x{side} stride {stride}: {len(g)} Gaussians, reconstruct "
                f"{t_rec * 1e3:.1f} ms, render {t_ren * 1e3:.1f} ms, refine K=6 (7 renders) "
                f"{t_ref * 1e3:.0f} ms  [{threads} thread(s)]"
            )
    finally:
        torch.set_num_threads(old)
    return rows


def main(argv: list[str] | None = None) -> None:
    """Command line: CPU timings, or ``--compare`` for CPU vs CUDA."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--compare", action="store_true", help="compare CPU and CUDA renders")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    if args.compare:
        for n, side in ((4000, 168), (6000, 336)):
            compare_backends(n, side, side)
    else:
        benchmark_cpu(threads=args.threads)


if __name__ == "__main__":  # pragma: no cover
    main()
