"""An OpenAI-compatible chat-completions server over the project's MLLM (the embedded model or
any local Qwen2-VL-class checkpoint, with LoRA adapters served by name).

It speaks the subset of the protocol that :class:`robmrag.generate.openai_client.OpenAIGenerator`
uses and vLLM / SGLang serve: ``POST /v1/chat/completions`` with a user turn of ``image_url``
parts (``data:`` URLs) and a text part, ``model`` naming the base model or an adapter,
``max_tokens``, greedy decoding, and the answer's regular expression in ``guided_regex`` (vLLM)
or ``regex`` (SGLang), which it enforces with the local constrained decoder (it knows that one
grammar, :func:`robmrag.generate.constrained.answer_regex`; any other is a 400). ``GET
/v1/models`` lists the names. Answers are the model's own: the same text the in-process
generator gives for the same input (``tests/unit/test_openai_backend.py``).

It listens on loopback (``127.0.0.1``) unless a host is given, and with an API key (read from
an environment variable) answers 401 to requests without it. Requests are served one at a time
(a lock around the model); it is a test and reference server, not a throughput server.

    robmrag serve --checkpoint data/pretrain/seed0/model \\
        --adapter robmrag=data/finetune/seed0/adapter --port 8000
"""

from __future__ import annotations

import base64
import io
import json
import threading
import time
import uuid
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import numpy as np


def decode_data_url(url: str) -> np.ndarray:
    """An RGB uint8 image from a ``data:image/...;base64,`` URL."""
    from PIL import Image

    if not url.startswith("data:") or ";base64," not in url:
        raise ValueError("only data: URLs with base64 images are served (no downloads)")
    raw = base64.b64decode(url.split(";base64,", 1)[1])
    return np.asarray(Image.open(io.BytesIO(raw)).convert("RGB"))


class _Handler(BaseHTTPRequestHandler):
    server: OpenAICompatibleServer  # type: ignore[assignment]

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 -- quiet by default
        if self.server.verbose:
            super().log_message(format, *args)

    def _send(self, status: int, payload: dict[str, Any]) -> None:
        body = json.dumps(payload).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def _error(self, status: int, message: str) -> None:
        self._send(status, {"error": {"message": message, "type": "invalid_request_error",
                                      "code": status}})

    def _authorised(self) -> bool:
        key = self.server.api_key
        if not key:
            return True
        if self.headers.get("Authorization", "") == f"Bearer {key}":
            return True
        self._error(401, "missing or wrong API key")
        return False

    def do_GET(self) -> None:  # noqa: N802 -- http.server's name
        if not self._authorised():
            return
        if self.path.rstrip("/") == "/v1/models":
            self._send(200, {"object": "list", "data": [
                {"id": name, "object": "model", "owned_by": "robmrag"}
                for name in self.server.models]})
        else:
            self._error(404, f"no route {self.path}")

    def do_POST(self) -> None:  # noqa: N802
        if not self._authorised():
            return
        if self.path.rstrip("/") != "/v1/chat/completions":
            self._error(404, f"no route {self.path}")
            return
        try:
            n = int(self.headers.get("Content-Length", "0"))
            body = json.loads(self.rfile.read(n).decode())
            status, payload = self.server.complete(body)
        except (ValueError, KeyError, TypeError) as e:
            status, payload = 400, {"error": {"message": f"{type(e).__name__}: {e}",
                                              "type": "invalid_request_error", "code": 400}}
        self._send(status, payload)


class OpenAICompatibleServer(ThreadingHTTPServer):
    """The server (module docstring).

    Args:
        models: ``name -> MLLMGenerator`` (the base model and each adapter under its name).
        host: Address to listen on (default loopback).
        port: Port (0: a free one; see :attr:`url`).
        api_key: Required ``Authorization: Bearer`` key, or ``None``.
        delay_s: Seconds to wait before each answer (tests of the client's timeout).
        verbose: Log each request to stderr.
    """

    daemon_threads = True

    def __init__(self, models: dict[str, Any], host: str = "127.0.0.1", port: int = 0,
                 api_key: str | None = None, delay_s: float = 0.0, verbose: bool = False
                 ) -> None:
        super().__init__((host, port), _Handler)
        self.models, self.api_key, self.delay_s, self.verbose = models, api_key, delay_s, verbose
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        from robmrag.generate.constrained import answer_regex

        self.regex = answer_regex()

    @property
    def url(self) -> str:
        """The API root, e.g. ``http://127.0.0.1:PORT/v1``."""
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/v1"

    def start(self) -> OpenAICompatibleServer:
        """Serve in a background thread; returns ``self``."""
        self._thread = threading.Thread(target=self.serve_forever, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the socket."""
        self.shutdown()
        self.server_close()

    def __enter__(self) -> OpenAICompatibleServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def complete(self, body: dict[str, Any]) -> tuple[int, dict[str, Any]]:
        """``(status, payload)`` of one chat-completions request body."""
        name = body.get("model")
        if name not in self.models:
            return 404, {"error": {"message": f"model {name!r} is not served; served: "
                                              f"{sorted(self.models)}", "code": 404}}
        messages = body["messages"]
        user = [m for m in messages if m.get("role") == "user"]
        if len(user) != 1:
            raise ValueError("expected exactly one user message")
        content = user[0]["content"]
        parts = [content] if isinstance(content, str) else content
        images, texts = [], []
        for p in parts:
            if isinstance(p, str):
                texts.append(p)
            elif p.get("type") == "text":
                texts.append(p["text"])
            elif p.get("type") == "image_url":
                url = p["image_url"]["url"] if isinstance(p["image_url"], dict) else p["image_url"]
                images.append(decode_data_url(url))
            else:
                raise ValueError(f"unsupported content part {p.get('type')!r}")
        regex = body.get("guided_regex") or body.get("regex") or (
            (body.get("structured_outputs") or {}).get("regex"))
        if regex is not None and regex != self.regex:
            return 400, {"error": {"message": "this server enforces only the answer format "
                                              "(robmrag.generate.constrained.answer_regex)",
                                   "code": 400}}
        if float(body.get("temperature", 0.0) or 0.0) > 0:
            raise ValueError("only greedy decoding (temperature 0) is served")
        if self.delay_s:
            time.sleep(self.delay_s)
        gen = self.models[name]
        with self._lock:
            text, n_prompt, n_new = gen.complete("\n".join(texts), images, regex is not None,
                                                 body.get("max_tokens"))
        return 200, {
            "id": f"chatcmpl-{uuid.uuid4().hex[:12]}", "object": "chat.completion",
            "created": int(time.time()), "model": name,
            "choices": [{"index": 0, "message": {"role": "assistant", "content": text},
                         "finish_reason": "stop"}],
            "usage": {"prompt_tokens": n_prompt, "completion_tokens": n_new,
                      "total_tokens": n_prompt + n_new}}


def build_server(checkpoint: str, adapters: dict[str, str] | None = None,
                 name: str = "robmrag-base", host: str = "127.0.0.1", port: int = 0,
                 api_key: str | None = None, device: str = "cpu", decoding: str = "free",
                 max_new_tokens: int = 128) -> OpenAICompatibleServer:
    """A server of ``checkpoint`` under ``name`` and each LoRA adapter under its own name."""
    from robmrag.generate.config import GeneratorConfig
    from robmrag.generate.mllm import MLLMGenerator

    def gen(adapter: str | None) -> MLLMGenerator:
        return MLLMGenerator(GeneratorConfig(checkpoint=checkpoint, adapter=adapter,
                                             device=device, max_new_tokens=max_new_tokens,
                                             decoding=decoding))

    models = {name: gen(None), **{k: gen(v) for k, v in (adapters or {}).items()}}
    return OpenAICompatibleServer(models, host=host, port=port, api_key=api_key)
