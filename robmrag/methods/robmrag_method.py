"""RobMRAG as a registered method (:class:`robmrag.evaluate.method.RobMRAGMethod`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from robmrag.methods.registry import NoOptions, register_method


def _weights(P: Any, seed: int) -> list[Path]:
    from robmrag.generate.checkpoints import finetune_dir, pretrain_dir

    return [p for p in (pretrain_dir(P, seed), finetune_dir(P, seed)) if p.is_dir()]


def _parts(P: Any, spec: Any, only: Any = None) -> dict[str, Any]:
    from robmrag.evaluate.method import robmrag_parts

    return robmrag_parts(P, spec, only)


def _part_names(P: Any, spec: Any) -> tuple[str, ...]:
    from robmrag.evaluate.method import robmrag_part_names

    return robmrag_part_names(P, spec)


@register_method("robmrag", summary="hierarchical multimodal retrieval, 3D-aware refinement and "
                                    "pose generation (transfer or MLLM)",
                 stands_in_for="RobMRAG (the paper's method)",
                 differs="stand-in encoders, RGB-D Gaussian lifting for TRELLIS, the embedded "
                         "MLLM for Qwen2-VL-7B (see the backends)",
                 trained=False, weights=_weights, parts=_parts,
                 part_names=_part_names)
def _robmrag(P: Any, spec: Any, cfg: NoOptions, service: Any = None) -> Any:
    from robmrag.evaluate.method import RobMRAGMethod

    return RobMRAGMethod(P, spec, service=service)
