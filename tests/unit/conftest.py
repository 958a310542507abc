"""Fixtures shared by the unit tests of the embedded MLLM (tests/unit/test_mllm.py,
tests/unit/test_vision_tower.py)."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture
def one_thread() -> None:
    """Torch on one thread (small models: threads cost more than they bring)."""
    torch.set_num_threads(1)


@pytest.fixture(scope="module")
def corpus() -> list[str]:
    """A small tokenizer corpus of the project's prompts and answers."""
    from robmrag.generate.embedded import default_corpus

    return default_corpus(n_prompts=16, seed=0)
