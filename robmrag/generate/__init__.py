"""Generation: the MLLM's answer format and its parser (no model imports at package import).

The model side (prompt, generator, embedded model, training, configs) is exported lazily: the
names below load their module (and torch / transformers) on first access.
"""

from __future__ import annotations

import importlib
from typing import Any

from robmrag.generate.answer import (
    ParseResult,
    format_answer,
    format_answer_binned,
    mask_numbers,
    number_spans,
    parse_answer,
)

#: Lazily imported names and their modules.
_LAZY = {
    "GenerationInput": "robmrag.generate.prompt",
    "build_prompt": "robmrag.generate.prompt",
    "GeneratorConfig": "robmrag.generate.config",
    "PretrainConfig": "robmrag.generate.config",
    "FinetuneConfig": "robmrag.generate.config",
    "EMBEDDED_LORA_TARGETS": "robmrag.generate.config",
    "MLLMGenerator": "robmrag.generate.mllm",
    "MLLMBundle": "robmrag.generate.mllm",
    "GenerationResult": "robmrag.generate.mllm",
    "CheckpointError": "robmrag.generate.mllm",
    "load_mllm": "robmrag.generate.mllm",
    "build_embedded": "robmrag.generate.embedded",
    "build_tokenizer": "robmrag.generate.embedded",
    "build_small_qwen2vl": "robmrag.generate.embedded",
    "PoseHead": "robmrag.generate.embedded",
    "QAExample": "robmrag.generate.train",
    "PoseExample": "robmrag.generate.train",
    "pretrain": "robmrag.generate.train",
    "finetune_lora": "robmrag.generate.train",
    "save_finetuned": "robmrag.generate.train",
    "load_finetuned": "robmrag.generate.train",
    "bench_finetune": "robmrag.generate.train",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ParseResult",
    "format_answer",
    "format_answer_binned",
    "mask_numbers",
    "number_spans",
    "parse_answer",
    *_LAZY,
]
