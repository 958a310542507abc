"""Do the query encoders give the same rows alone and in a batch? (issue 16, item 1)

A batching inference service reproduces the in-worker path's rows only where the batched
function is batch-invariant bit for bit (:func:`robmrag.serve.batching.batch_invariant`). This
checks the encoders of the ``encoders`` section of a params file on random 336 x 336 images and
a few instructions, at one torch thread, and writes what it found.

    python scripts/batch_invariance.py reports/metrics/batch_invariance_cpu.json --batch 4
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import numpy as np

INSTRUCTIONS = ["open the drawer", "pull the door open", "lift the lid of the box", "open it",
                "open the left door of the cabinet", "push the button"]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--images", type=int, default=8)
    args = ap.parse_args(argv)
    import torch

    from robmrag.config import load_params
    from robmrag.serve.batching import batch_invariant
    from robmrag.serve.inference import encoder_parts

    torch.set_num_threads(1)
    _, P = load_params(args.params)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (336, 336, 3), dtype=np.uint8) for _ in range(args.images)]
    res: dict = {"what": "encoder rows alone vs in batches, bit for bit", "batch": args.batch,
                 "torch": torch.__version__, "machine": platform.machine(),
                 "processor": platform.processor() or "unknown", "encoders": {}}
    encoders = P.encoders.as_dict()
    for kind, fn in encoder_parts(encoders).items():  # the service's own rule per encoder
        items = INSTRUCTIONS if kind == "text" else images
        alone = np.stack([np.asarray(fn([x])[0], dtype=np.float64) for x in items])
        together = np.concatenate([np.asarray(fn(list(items[i:i + args.batch])),
                                              dtype=np.float64)
                                   for i in range(0, len(items), args.batch)])
        res["encoders"][kind] = {
            "encoder": encoders[kind], "inputs": len(items),
            "invariant": batch_invariant(fn, items, args.batch),
            "max_abs_diff": float(np.abs(alone - together).max())}
        print(kind, res["encoders"][kind], flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
