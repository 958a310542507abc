"""generator.backend: openai against the project's own OpenAI-compatible server on loopback,
which serves the embedded model: the same answers as the in-process generator, LoRA adapters by
name, the answer format through the structured-output field, timeouts, bounded retries, and an
API key that never shows."""

from __future__ import annotations

import logging
import re
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from robmrag.errors import ConfigError
from robmrag.generate.answer import format_answer
from robmrag.generate.config import GeneratorConfig
from robmrag.generate.constrained import AnswerAutomaton, answer_regex
from robmrag.generate.embedded import build_embedded, default_corpus
from robmrag.generate.mllm import MLLMGenerator
from robmrag.generate.openai_client import OpenAIGenerator
from robmrag.generate.train import synthetic_pose_examples
from robmrag.serve.openai_server import OpenAICompatibleServer
from robmrag.sim.types import PoseAction

SIDE = 56
KEY_ENV = "ROBMRAG_TEST_API_KEY"
KEY = "sk-test-9f8e7d6c5b4a"


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("embedded")
    build_embedded(out, size="xs", image_side=SIDE, corpus_texts=default_corpus(n_prompts=16, seed=0),
                   seed=0, pose_head_hidden=16)
    return out


@pytest.fixture(scope="module")
def local(checkpoint: Path) -> MLLMGenerator:
    return MLLMGenerator(GeneratorConfig(checkpoint=str(checkpoint), device="cpu",
                                         dtype="float32", max_new_tokens=96,
                                         decoding="answer_format"))


def _client(url: str, **kw: object) -> OpenAIGenerator:
    cfg = GeneratorConfig(checkpoint=None, backend="openai", base_url=url,
                          served_model=str(kw.pop("served_model", "base")),
                          max_new_tokens=96, decoding="answer_format", **kw)  # type: ignore[arg-type]
    return OpenAIGenerator(cfg, fine_tuned=bool(cfg.served_adapter))


def _inputs(n: int = 2) -> list:
    return [ex.input for ex in synthetic_pose_examples(n, SIDE, seed=5)]


def test_the_answer_regex_is_the_constrained_decoders_template() -> None:
    regex, nfa = answer_regex(), AnswerAutomaton()
    rng = np.random.default_rng(0)
    for _ in range(50):
        up = rng.normal(size=3)
        fwd = np.cross(up, rng.normal(size=3))
        text = format_answer(PoseAction((float(rng.uniform(0, 99)), float(rng.uniform(0, 99))),
                                        tuple(up / np.linalg.norm(up)),
                                        tuple(fwd / np.linalg.norm(fwd))), 100, 100)
        assert re.fullmatch(regex, text) and nfa.matches(text)
        for bad in (text.replace(".", ",", 1), text[:-1], text + " ok"):
            assert bool(re.fullmatch(regex, bad)) == nfa.matches(bad)


def test_served_answers_equal_the_in_process_generator(local: MLLMGenerator) -> None:
    """The client talks HTTP to the loopback server; the server runs the same model with the
    same constrained greedy decoding: every answer is the in-process one, adapters by name."""
    with OpenAICompatibleServer({"base": local, "robmrag-lora": local}) as server:
        assert server.url.startswith("http://127.0.0.1:")
        base = _client(server.url)
        lora = _client(server.url, served_adapter="robmrag-lora")
        assert lora.model == "robmrag-lora" and base.model == "base"
        for inp in _inputs(2):
            want = local.generate(inp)
            for client in (base, lora):
                got = client.generate(inp)
                assert got.text == want.text and got.parse.ok == want.parse.ok
                assert re.fullmatch(answer_regex(), got.text), got.text
                assert got.n_new_tokens > 0


def test_unknown_model_and_timeouts_are_failed_answers_after_bounded_retries(
        local: MLLMGenerator) -> None:
    inp = _inputs(1)[0]
    with OpenAICompatibleServer({"base": local}) as server:
        got = _client(server.url, served_model="nope", retries=3).generate(inp)
        assert not got.parse.ok and "HTTP 404" in got.parse.error and "1 attempt" in \
            got.parse.error  # a 404 is not retried
    with OpenAICompatibleServer({"base": local}, delay_s=1.5) as server:
        client = _client(server.url, timeout_s=0.3, retries=1)
        t0 = time.perf_counter()
        got = client.generate(inp)
        assert not got.parse.ok and "timeout after 0.3 s" in got.parse.error, got.parse.error
        assert "2 attempt(s)" in got.parse.error and time.perf_counter() - t0 >= 0.6
    # nothing listens: a refused connection, retried, then a failed answer
    got = _client(server.url, retries=1, timeout_s=1.0).generate(inp)
    assert not got.parse.ok and "request failed" in got.parse.error


def test_the_api_key_comes_from_the_environment_and_never_shows(
        local: MLLMGenerator, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture,
        capsys: pytest.CaptureFixture[str]) -> None:
    inp = _inputs(1)[0]
    caplog.set_level(logging.DEBUG)
    with OpenAICompatibleServer({"base": local}, api_key=KEY, verbose=True) as server:
        monkeypatch.setenv(KEY_ENV, KEY)
        client = _client(server.url, api_key_env=KEY_ENV)
        ok = client.generate(inp)
        assert ok.text and ok.parse.ok == local.generate(inp).parse.ok
        monkeypatch.setenv(KEY_ENV, KEY + "-wrong")
        bad = client.generate(inp)
        assert not bad.parse.ok and "HTTP 401" in bad.parse.error
        monkeypatch.delenv(KEY_ENV)
        assert "HTTP 401" in client.generate(inp).parse.error
    shown = " ".join([repr(client), client.describe(), repr(client.cfg), ok.text,
                      str(ok.parse), str(bad.parse), caplog.text, *capsys.readouterr()])
    assert KEY not in shown


def test_openai_settings_are_checked_and_name_the_key() -> None:
    with pytest.raises(ConfigError, match="generator.base_url"):
        GeneratorConfig(backend="openai", served_model="m")
    with pytest.raises(ConfigError, match="generator.served_model"):
        GeneratorConfig(backend="openai", base_url="http://127.0.0.1:8000/v1")
    with pytest.raises(ConfigError, match="generator.api_key_env") as e:
        GeneratorConfig(api_key_env="sk-a-key-pasted-by-mistake")
    assert "sk-a-key" not in str(e.value)
    with pytest.raises(ConfigError, match="generator.structured_output"):
        GeneratorConfig(structured_output="grammar")
