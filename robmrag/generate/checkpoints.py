"""Where the trained generator of each training seed lives: the one place that resolves it.

Every trained setting is trained once per seed of ``base.train_seeds`` (pretraining and LoRA
fine-tuning of seed ``s`` both use ``s``), because another machine, thread count or GPU will not
reproduce the bits of one run; reports give the mean and the spread over the seeds.

- the pretrained model of seed ``s``: ``generator.checkpoint`` when it is given (a real
  Qwen2-VL-class checkpoint, used as is for every seed), else the pretrain stage's
  ``<data_dir>/pretrain/seed<s>/model``;
- its LoRA adapter and pose head: ``generator.adapter`` when given, else the finetune stage's
  ``<data_dir>/finetune/seed<s>/adapter``;
- the train instances held out of both trainings to validate the MLLM on: the pretrain stage's
  ``<data_dir>/pretrain/validation.json`` (:func:`validation_split`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from robmrag.report.rows import seed_dir  # noqa: E402  (one rule for a seed's folder)


def pretrain_dir(P: Any, seed: int) -> Path:
    """The pretrain stage's output folder of ``seed``."""
    return seed_dir(Path(P.base.data_dir) / "pretrain", seed)


def finetune_dir(P: Any, seed: int) -> Path:
    """The finetune stage's output folder of ``seed``."""
    return seed_dir(Path(P.base.data_dir) / "finetune", seed)


def base_checkpoint(P: Any, seed: int, what: str = "the MLLM") -> Path:
    """The checkpoint the generator of ``seed`` starts from (see the module docstring).

    Raises:
        FileNotFoundError: Neither ``generator.checkpoint`` nor a pretrained model of ``seed``.
    """
    gen = getattr(P, "generator", None)
    if gen is not None and gen.checkpoint is not None:
        return Path(gen.checkpoint)
    p = pretrain_dir(P, seed) / "model"
    if not (p / "config.json").is_file():
        raise FileNotFoundError(f"{what}: no pretrained model of training seed {seed} at {p}: "
                                "run the pretrain stage first (dvc repro pretrain)")
    return p


def adapter(P: Any, seed: int, what: str = "the MLLM") -> Path:
    """The LoRA adapter (and pose head) of ``seed`` (see the module docstring).

    Raises:
        FileNotFoundError: Neither ``generator.adapter`` nor a fine-tuned adapter of ``seed``.
    """
    gen = getattr(P, "generator", None)
    p = Path(gen.adapter) if gen is not None and gen.adapter else finetune_dir(P, seed) / "adapter"
    if not (p / "adapter_config.json").is_file():
        raise FileNotFoundError(f"{what}: no fine-tuned adapter of training seed {seed} at {p}: "
                                "run the finetune stage first (dvc repro finetune)")
    return p


#: The held-out validation instances, written by the pretrain stage.
VALIDATION_FILE = "validation.json"


def validation_split_path(P: Any) -> Path:
    """``<data_dir>/pretrain/validation.json``."""
    return Path(P.base.data_dir) / "pretrain" / VALIDATION_FILE


def write_validation_split(P: Any, instances: list[str], rule: dict[str, Any]) -> Path:
    """Record the held-out validation instances (and the rule that drew them)."""
    path = validation_split_path(P)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"instances": list(instances), **rule}, indent=1) + "\n")
    return path


def validation_split(P: Any) -> list[str]:
    """The instance keys the pretrain stage held out (``[]`` when none were).

    Raises:
        FileNotFoundError: The pretrain stage has not run (no ``validation.json``).
    """
    path = validation_split_path(P)
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: run the pretrain stage first (dvc repro "
                                "pretrain); it records the held-out validation instances")
    return list(json.loads(path.read_text())["instances"])
