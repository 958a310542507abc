"""Fine-tune and validate the embedded MLLM under changed finetune settings, beside the pipeline.

The finetune stage (`robmrag.stages.run_finetune`) runs in a scratch data folder whose assets,
test set, KB and pretrained models are links to the pipeline's own (``data/`` of a finished
`dvc repro`), so nothing of the pipeline is touched or re-run. It prints and writes the held-out
validation (the fine-tuned MLLM against the transfer generator and the copied reference on the
held-out train instances' episodes, the stage's own `validation`), e.g. to see what a longer
training does for one seed:

    python scripts/finetune_probe.py /tmp/probe finetune.steps=3000 'base.train_seeds=[0]'

``key=value`` overrides a dotted key of ``--params`` (values parsed as YAML).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import yaml

#: The pipeline's folders that the probe reads and never writes.
LINKED = ("assets", "testset", "kb", "pretrain")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scratch", type=Path, help="the scratch folder (data and reports go here)")
    ap.add_argument("overrides", nargs="*", help="dotted key=value of the params")
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    args = ap.parse_args(argv)
    from paper_slice import apply_overrides  # scripts/ is sys.path[0] of a script

    from robmrag import config
    from robmrag.stages import run_finetune

    raw = yaml.safe_load(args.params.read_text())
    apply_overrides(raw, args.overrides, "finetune_probe")  # base.data_dir: the source
    source = Path(raw["base"]["data_dir"]).resolve()
    data = args.scratch / "data"
    data.mkdir(parents=True, exist_ok=True)
    for name in LINKED:
        if not (source / name).is_dir():
            raise SystemExit(f"finetune_probe: {source / name} is missing: run `dvc repro "
                             f"pretrain` first (the probe reuses {', '.join(LINKED)})")
        link = data / name
        if not link.exists():
            link.symlink_to(source / name, target_is_directory=True)
    raw["base"].update(data_dir=str(data), reports_dir=str(args.scratch / "reports"))
    P = config.params_from_dict(raw, file=f"{args.params} (+ {' '.join(args.overrides)})")
    t0 = time.perf_counter()
    metrics = run_finetune(P).metrics
    val = metrics.get("validation") or {}
    if not val.get("generators"):
        raise SystemExit(f"finetune_probe: nothing was validated: {val.get('note', val)} "
                         f"(the pretrain stage of {source} held no train instance out)")
    out = {"overrides": args.overrides, "seconds": round(time.perf_counter() - t0, 1),
           "n_episodes": val.get("n_episodes"),
           "success@0.01": {g: v["success@0.01"] for g, v in val["generators"].items()},
           "contact_err_mean": {g: v["contact_err_mean"] for g, v in val["generators"].items()},
           "paired_vs_transfer@0.01": {g: v.get("0.01") for g, v in val.get("paired", {}).items()}}
    (args.scratch / "probe.json").write_text(json.dumps(out, indent=2, default=str) + "\n")
    print(json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
