"""Where a served encoder call's time goes: preprocessing on the CPU against the model.

The inference service (robmrag/serve/inference.py) runs an encoder's batch method on a batch of
raw pictures: it resizes and normalizes them one after another on the CPU, then runs the model.
For each of the ``encoders`` section's image and dense encoders and each batch size this times,
in one process on the encoder's device:

- ``call_ms``: the batch method on raw ``--side`` px pictures, what a service call does;
- ``preprocess_ms``: the same resizing (``robmrag.encoders.preprocess.resize_image``, where the
  encoder resizes) and ``to_tensor`` normalization alone, on the CPU. Since 9eae061 an encoder on
  a GPU normalizes there (``to_tensor(device=)``), so on a GPU this is the CPU path that the
  committed ``bench_encoder_parts_gpu_h100.json`` (taken before) measured, not today's call;
- ``rest_ms``: the difference, the model, the copy to the device and back.

    python scripts/bench_encoder_parts.py OUT.json --params profiles/paper.yaml --batches 1 7 16
"""

from __future__ import annotations

import argparse
import functools
import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np


def _median_ms(fn: Any, repeats: int) -> float:
    fn()  # warm-up: CUDA kernels, allocator
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return round(float(np.median(times)) * 1e3, 3)


def _preprocess(enc: Any, kind: str, images: list[np.ndarray]) -> Any:
    """What the encoder's batch method does to ``images`` before its model runs."""
    from robmrag.encoders import _effnet
    from robmrag.encoders.preprocess import resize_image, to_tensor

    if kind == "image":
        imgs = [resize_image(im, enc.image_size, enc.resize_mode) for im in images]
    else:
        resize = getattr(enc, "resize", None)
        imgs = images if resize is None else [resize_image(im, resize, "squash") for im in images]
    return to_tensor(imgs, _effnet.MEAN_255, _effnet.STD_255, scale=1.0)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 7, 16])
    ap.add_argument("--side", type=int, default=336, help="the raw pictures' side, px")
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args(argv)
    import torch

    from robmrag.config import load_params
    from robmrag.encoders import build_from_config
    from robmrag.encoders.dense import EfficientNetLite0DenseEncoder
    from robmrag.encoders.image import EfficientNetLite0ImageEncoder
    from robmrag.serve.inference import ENCODER_BATCH_METHODS

    EFFNET = {"image": EfficientNetLite0ImageEncoder, "dense": EfficientNetLite0DenseEncoder}

    _, P = load_params(args.params)
    cfg = P.encoders.as_dict()
    rng = np.random.default_rng(0)
    res: dict[str, Any] = {
        "what": "median ms of one encoder batch call on raw pictures, and of its CPU "
                "preprocessing alone", "side_px": args.side, "repeats": args.repeats,
        "hardware": torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu",
        "machine": platform.machine(), "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(), "params": str(args.params), "parts": {}}
    for kind in ("image", "dense"):
        enc = build_from_config(kind, cfg[kind])
        method = getattr(enc, ENCODER_BATCH_METHODS[kind])
        if not isinstance(enc, EFFNET[kind]):
            res["parts"][kind] = {"skipped": f"{enc.describe()}: not an EfficientNet-Lite0 "
                                             "encoder, whose preprocessing this script repeats"}
            continue
        rows = []
        for b in args.batches:
            images = [rng.integers(0, 255, (args.side, args.side, 3), dtype=np.uint8)
                      for _ in range(b)]
            call = _median_ms(functools.partial(method, images), args.repeats)
            pre = _median_ms(functools.partial(_preprocess, enc, kind, images), args.repeats)
            rows.append({"batch": b, "call_ms": call, "preprocess_ms": pre,
                         "rest_ms": round(call - pre, 3),
                         "preprocess_share": round(pre / call, 3) if call else None})
            print(kind, rows[-1], flush=True)
        res["parts"][kind] = {"encoder": enc.describe(), "device": str(enc.device), "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
