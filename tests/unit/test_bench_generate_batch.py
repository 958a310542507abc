"""scripts/bench_generate_batch.py: a row per batch size, with the answers compared."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.scripts import ROOT, load_script

bench = load_script("bench_generate_batch")


def test_writes_a_row_per_batch_size_and_compares_the_answers(tmp_path: Path,
                                                               corpus: list[str]) -> None:
    from robmrag.generate.embedded import build_embedded

    ckpt = tmp_path / "m"
    build_embedded(ckpt, size="xs", image_side=56, corpus_texts=corpus, seed=0,
                   pose_head_hidden=16)
    out = tmp_path / "b.json"
    bench.main([str(out), "--checkpoint", str(ckpt), "--batches", "1", "3", "--n", "3",
                "--repeats", "1", "--params", str(ROOT / "profiles" / "tiny.yaml")])
    got = json.loads(out.read_text())
    assert [r["batch_size"] for r in got["rows"]] == [1, 3] and got["device"] == "cpu"
    assert all(r["answers_per_s"] > 0 and r["answer_tokens_mean"] > 0 for r in got["rows"])
    assert isinstance(got["sample_answer"], str)
    # the step clock: a first step (prompts and prefill), later steps, the constraint inside them
    for r in got["rows"]:
        assert r["first_step_s"] > 0 and r["step_ms"] > r["constraint_ms"] > 0, r
    # the first batch size compares with itself; a left-padded batch answers as each alone
    assert [r["same_answers_as_first"] for r in got["rows"]] == [3, 3]


def test_times_an_untrained_model_of_a_named_size(tmp_path: Path) -> None:
    out = tmp_path / "u.json"
    bench.main([str(out), "--untrained-size", "xs", "--batches", "2", "--n", "2",
                "--repeats", "1", "--params", str(ROOT / "profiles" / "tiny.yaml")])
    got = json.loads(out.read_text())
    assert got["checkpoint"].startswith("UNTRAINED embedded xs")
    assert got["rows"][0]["same_answers_as_first"] == 2 and got["rows"][0]["answers_per_s"] > 0


def test_the_step_clock_times_nothing_where_no_step_called_the_constraint() -> None:
    """Free decoding hands generate no processor: the clock reports no step rather than 0."""
    from types import SimpleNamespace

    gen = SimpleNamespace(_answer_constraint=lambda *a: None, _generate_chunk=lambda inputs: [])
    clock = bench.StepClock(gen)
    gen._generate_chunk([])
    assert len(clock.chunks) == 1
    assert clock.summary() == {"first_step_s": None, "step_ms": None, "constraint_ms": None}


def test_an_unknown_untrained_size_is_refused_by_name(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="--untrained-size 'xxl'"):
        bench.main([str(tmp_path / "u.json"), "--untrained-size", "xxl", "--params",
                    str(ROOT / "profiles" / "tiny.yaml")])


def test_an_adapter_is_refused_on_an_untrained_model(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="--adapter goes with --checkpoint"):
        bench.main([str(tmp_path / "u.json"), "--untrained-size", "xs", "--adapter",
                    str(tmp_path), "--params", str(ROOT / "profiles" / "tiny.yaml")])
