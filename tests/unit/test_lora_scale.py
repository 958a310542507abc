"""scripts/lora_scale.py on its few-layer model (the real sizes run on a GPU or, in bf16, here)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.scripts import load_script


def _script():  # type: ignore[no-untyped-def]
    return load_script("lora_scale")


def test_tiny_run_trains_saves_a_peft_adapter_and_generates(tmp_path: Path) -> None:
    pytest.importorskip("peft")
    out = tmp_path / "lora.json"
    _script().main([str(out), "--sizes", "tiny", "--steps", "1", "--warmup", "0", "--batch", "1",
                    "--gen-batch", "2", "--dtype", "bf16", "--adapters", str(tmp_path / "adapters")])
    res = json.loads(out.read_text())
    assert res["hardware"].startswith("cpu: ") and res["peft"]
    tiny = res["sizes"]["tiny"]
    assert "error" not in tiny, tiny.get("trace")
    assert tiny["dtype"] == "bfloat16"  # --dtype bf16 on the CPU, as for the real sizes here
    assert 0 < tiny["trainable_parameters"] < tiny["parameters"]
    train = tiny["train"]
    assert train["s_per_sample"] > 0 and train["tokens_per_s"] > 0 and train["peak_rss_gib"] > 0
    assert train["sequence_tokens"] == 3 * 146 + 200 + 48  # 3 images of 144 tokens + markers
    # peft's layout, what `vllm serve --lora-modules name=path` loads, loaded back
    assert {"adapter_config.json", "adapter_model.safetensors"} <= set(tiny["adapter"]["files"])
    assert tiny["adapter"]["peft_type"] == "LORA" and tiny["adapter"]["r"] == 16
    assert tiny["adapter"]["reloaded"].startswith("PeftModel")
    gen = tiny["generate"]
    assert gen["batch_size"] == 2 and gen["new_tokens"] == 48 and gen["answers_per_s"] > 0

