"""scripts/bench_encoder_parts.py: its preprocessing is the encoders' own, and it writes its rows."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.scripts import ROOT, load_script

bench = load_script("bench_encoder_parts")


@pytest.mark.parametrize("kind", ["image", "dense"])
def test_the_timed_preprocessing_is_what_the_encoder_hands_its_model(
        kind: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The tensor the script times making equals the one the encoder's batch method gives its
    model, so ``rest_ms`` is the model's time and the copies', not other preprocessing."""
    from robmrag.encoders import _effnet, build_from_config
    from robmrag.serve.inference import ENCODER_BATCH_METHODS

    enc = build_from_config(kind, {"name": "efficientnet-lite0", "device": "cpu"})
    rng = np.random.default_rng(1)
    images = [rng.integers(0, 255, (96, 128, 3), dtype=np.uint8) for _ in range(2)]
    seen = []
    forward = _effnet.forward_endpoints

    def spy(model, x, wanted):  # type: ignore[no-untyped-def]
        seen.append(x.detach().clone())
        return forward(model, x, wanted)

    monkeypatch.setattr(_effnet, "forward_endpoints", spy)
    getattr(enc, ENCODER_BATCH_METHODS[kind])(images)
    ours = bench._preprocess(enc, kind, images)
    assert len(seen) == 1 and tuple(ours.shape) == tuple(seen[0].shape)
    assert np.array_equal(ours.numpy(), seen[0].numpy())


def test_writes_a_row_per_part_and_batch(tmp_path: Path) -> None:
    out = tmp_path / "parts.json"
    bench.main([str(out), "--params", str(ROOT / "profiles/tiny.yaml"), "--batches", "1", "2",
                "--side", "64", "--repeats", "1"])
    res = json.loads(out.read_text())
    assert res["hardware"] == "cpu" and res["side_px"] == 64
    for kind in ("image", "dense"):
        rows = res["parts"][kind]["rows"]
        assert [r["batch"] for r in rows] == [1, 2] and res["parts"][kind]["device"] == "cpu"
        for r in rows:
            assert r["call_ms"] > 0 and r["preprocess_ms"] > 0
            assert r["rest_ms"] == pytest.approx(r["call_ms"] - r["preprocess_ms"], abs=1e-3)
