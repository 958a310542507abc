"""Prove the CUDA paths on a GPU machine and time them; writes one JSON file.

Usage (on the GPU machine, from the repository root, with gsplat importable)::

    python scripts/gpu_check.py OUT.json [compare,refine,finetune]

1. gsplat's CUDA rasterizer against the project's CPU path (robmrag.refine.render) on the same
   scenes: max / mean absolute differences and per-render times;
2. a K = 6 refinement of the synthetic cabinet at 336x336 (stride 2) on CUDA vs CPU;
3. the embedded MLLM's LoRA fine-tuning step on CUDA and on the host's CPU (sizes s and m);
4. ``sapien``: SAPIEN's render device and its per-picture time for a benchmark camera.
"""

from __future__ import annotations

import json
import math
import platform
import sys
import time
import traceback


def main(out_path: str) -> None:
    import numpy as np
    import torch

    res: dict = {"python": platform.python_version(), "torch": torch.__version__,
                 "cuda": torch.cuda.is_available(),
                 "device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None}

    def step(name, fn):  # type: ignore[no-untyped-def]
        t0 = time.perf_counter()
        try:
            res[name] = fn()
        except Exception as e:  # noqa: BLE001 -- record and go on
            res[name] = {"error": f"{type(e).__name__}: {e}", "trace": traceback.format_exc(-3)}
        res.setdefault("wall_s", {})[name] = round(time.perf_counter() - t0, 2)
        print(name, json.dumps(res[name], default=str)[:600], flush=True)
        with open(out_path, "w") as f:
            json.dump(res, f, indent=2, default=str)

    def compare():  # type: ignore[no-untyped-def]
        from robmrag.refine.render import compare_backends

        return [dict(n=n, side=s, **compare_backends(n, s, s)) for n, s in
                ((4000, 168), (6000, 336), (20000, 336))]

    def refine():  # type: ignore[no-untyped-def]
        from robmrag.refine.align import refine_reference
        from robmrag.refine.gaussians import RGBDLifter
        from robmrag.refine.render import intrinsics, render
        from robmrag.refine.synthetic import cabinet, raycast, sphere_camera

        boxes, markers = cabinet()
        side = 336
        K = intrinsics(side, side)
        c2w = sphere_camera(math.pi * 1.1, 0.6, 4.0)
        view = raycast(boxes, K, c2w, side, side, markers)
        target = raycast(boxes, K, sphere_camera(math.pi * 1.1 + 0.3, 0.6, 4.0), side, side)
        out = {}
        for backend in ("cuda", "cpu"):
            g = RGBDLifter(stride=2).reconstruct(view.rgb, view.depth, view.object_mask, K, c2w)
            render(g, K, c2w, side, side, backend=backend)
            if backend == "cuda":
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            for _ in range(10):
                render(g, K, c2w, side, side, backend=backend)
            if backend == "cuda":
                torch.cuda.synchronize()
            t_view = (time.perf_counter() - t0) / 10

            def imd(a, b):  # type: ignore[no-untyped-def]
                return float(np.linalg.norm(a.astype(np.float32) - b.astype(np.float32)))

            t0 = time.perf_counter()
            rr = refine_reference(view, (side / 2, side / 2), (1, 0, 0), (0, 1, 0), target.rgb,
                                  imd, reconstructor=RGBDLifter(stride=2), centre=np.zeros(3),
                                  backend=backend)
            out[backend] = {"n_gaussians": len(g), "render_view_ms": t_view * 1e3,
                            "refine_k6_ms": (time.perf_counter() - t0) * 1e3,
                            "chosen": rr.chosen}
        return out

    def sapien_render():  # type: ignore[no-untyped-def]
        """One 336x336 RGB + depth + segmentation picture of a benchmark episode: SAPIEN's
        render device and the per-picture time in a long-lived renderer."""
        import sapien

        from robmrag.sim.bench import bench_render_device

        out = {"sapien": sapien.__version__}
        summ = getattr(sapien.render, "get_device_summary", None)
        if summ is not None:
            out["device_summary"] = summ()
        out.update(bench_render_device(n_pictures=50))
        return out

    def finetune():  # type: ignore[no-untyped-def]
        from robmrag.generate.train import bench_finetune

        out = {}
        for size in ("s", "m"):
            for dev in ("cuda", "cpu"):
                out[f"{size}_{dev}"] = bench_finetune(16, size, 8, batch_size=4, device=dev)
        return out

    steps = sys.argv[2].split(",") if len(sys.argv) > 2 else ["compare", "refine", "finetune"]
    if "sapien" in steps:
        step("sapien_render", sapien_render)
    if "compare" in steps:
        step("gsplat_cuda_vs_cpu", compare)
    if "refine" in steps:
        step("refine_k6_336", refine)
    if "finetune" in steps:
        step("finetune", finetune)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "gpu_check.json")
