"""Generation: the MLLM's answer format and its parser (no model imports at package import)."""

from robmrag.generate.answer import (
    ParseResult,
    format_answer,
    format_answer_binned,
    mask_numbers,
    number_spans,
    parse_answer,
)

__all__ = [
    "ParseResult",
    "format_answer",
    "format_answer_binned",
    "mask_numbers",
    "number_spans",
    "parse_answer",
]
