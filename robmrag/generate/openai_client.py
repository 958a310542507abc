"""The MLLM generator behind an OpenAI-compatible server (``generator.backend: openai``).

People who run Qwen2-VL-7B or Qwen2.5-VL at scale serve it with vLLM or SGLang, which speak the
OpenAI chat-completions protocol and serve LoRA adapters by name. :class:`OpenAIGenerator`
answers a :class:`~robmrag.generate.prompt.GenerationInput` through such a server:

- the prompt is :func:`~robmrag.generate.prompt.build_prompt`'s, the user turn holding the images
  (PNG, base64 ``data:`` URLs) then the text, as the local path's chat template orders them;
- the model name of the request is ``generator.served_adapter`` for a fine-tuned setting (the
  LoRA adapter the server serves by that name) and ``generator.served_model`` otherwise;
- with ``decoding: answer_format`` the answer's regular expression
  (:func:`~robmrag.generate.constrained.answer_regex`, the same template as the local
  constrained decoder) goes in the server's structured-output field (``guided_regex`` for vLLM,
  ``regex`` for SGLang); greedy decoding (temperature 0);
- each request has a timeout; a timeout, a refused connection, a 429 or a 5xx answer is retried
  ``generator.retries`` times with backoff; what still fails comes back as an answer that does
  not parse, whose error names the cause, so the episode is a recorded failure, never a crash
  or a dropped row;
- the API key is read from the environment variable ``generator.api_key_env`` when the request
  is made and sent as ``Authorization: Bearer``; it is never stored in the object's repr, the
  params, an error message, a row or a log.

Only the standard library is used (no ``openai`` package).
"""

from __future__ import annotations

import base64
import io
import json
import os
import time
import urllib.error
import urllib.request
from typing import Any

import numpy as np

from robmrag.generate.answer import ParseResult, parse_answer
from robmrag.generate.config import GeneratorConfig
from robmrag.generate.mllm import GenerationResult
from robmrag.generate.prompt import GenerationInput, build_prompt

#: HTTP statuses worth another attempt.
RETRY_STATUSES = frozenset({408, 409, 425, 429, 500, 502, 503, 504})


def image_data_url(image: np.ndarray) -> str:
    """An RGB uint8 image as a PNG ``data:`` URL."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8), mode="RGB").save(buf, "PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def chat_request(text: str, images: list[np.ndarray], model: str, max_tokens: int,
                 regex: str | None, structured_output: str) -> dict[str, Any]:
    """The body of one ``/chat/completions`` request."""
    content: list[dict[str, Any]] = [{"type": "image_url", "image_url": {"url": image_data_url(im)}}
                                     for im in images]
    content.append({"type": "text", "text": text})
    body: dict[str, Any] = {"model": model, "messages": [{"role": "user", "content": content}],
                            "max_tokens": int(max_tokens), "temperature": 0.0, "n": 1}
    if regex is not None and structured_output != "none":
        body[structured_output] = regex
    return body


class RequestFailed(RuntimeError):
    """A request that failed after its retries (the message says why; never the key)."""


class OpenAIGenerator:
    """Answers from an OpenAI-compatible server (module docstring).

    Args:
        cfg: The ``generator`` section (``backend: openai``).
        fine_tuned: Ask for ``served_adapter`` (a fine-tuned setting) rather than the base model.
    """

    def __init__(self, cfg: GeneratorConfig, fine_tuned: bool = False) -> None:
        if cfg.backend != "openai":
            raise ValueError(f"OpenAIGenerator needs generator.backend: openai, got {cfg.backend!r}")
        self.cfg = cfg
        self.model = (cfg.served_adapter or cfg.served_model) if fine_tuned else cfg.served_model
        self.url = cfg.base_url.rstrip("/") + "/chat/completions"  # type: ignore[union-attr]
        from robmrag.generate.constrained import answer_regex

        self.regex = answer_regex() if cfg.decoding == "answer_format" else None
        self.requests = 0
        self.failures = 0

    def __repr__(self) -> str:
        return f"OpenAIGenerator(url={self.url!r}, model={self.model!r})"

    def describe(self) -> str:
        """What reports call it."""
        so = (f", answer format through {self.cfg.structured_output!r}" if self.regex and
              self.cfg.structured_output != "none" else "")
        return f"OpenAI-compatible server {self.cfg.base_url}, model {self.model!r}{so}"

    def _key(self) -> str | None:
        name = self.cfg.api_key_env
        return os.environ.get(name) if name else None

    def _post(self, body: dict[str, Any]) -> dict[str, Any]:
        data = json.dumps(body).encode()
        headers = {"Content-Type": "application/json"}
        key = self._key()
        if key:
            headers["Authorization"] = f"Bearer {key}"
        last = "no attempt"
        for attempt in range(self.cfg.retries + 1):
            if attempt:
                time.sleep(min(8.0, 0.5 * 2 ** (attempt - 1)))
            req = urllib.request.Request(self.url, data=data, headers=headers, method="POST")
            try:
                with urllib.request.urlopen(req, timeout=self.cfg.timeout_s) as resp:
                    return json.loads(resp.read().decode())
            except urllib.error.HTTPError as e:
                detail = e.read().decode(errors="replace")[:300]
                last = f"HTTP {e.code} from {self.url}: {detail}"
                if e.code not in RETRY_STATUSES:
                    break
            except (TimeoutError, urllib.error.URLError, ConnectionError, OSError) as e:
                reason = getattr(e, "reason", e)
                last = (f"timeout after {self.cfg.timeout_s:g} s" if isinstance(
                    reason, TimeoutError) or "timed out" in str(reason)
                        else f"{type(reason).__name__}: {reason}") + f" ({self.url})"
            except json.JSONDecodeError as e:
                last = f"not JSON from {self.url}: {e}"
                break
        if key:
            last = last.replace(key, "<api key>")
        raise RequestFailed(f"{last}; {attempt + 1} attempt(s)")

    def complete(self, text: str, images: list[np.ndarray]) -> tuple[str, int]:
        """The server's answer text to one prompt and its completion token count."""
        body = chat_request(text, images, str(self.model), self.cfg.max_new_tokens, self.regex,
                            self.cfg.structured_output)
        self.requests += 1
        out = self._post(body)
        try:
            answer = out["choices"][0]["message"]["content"] or ""
        except (KeyError, IndexError, TypeError) as e:
            raise RequestFailed(f"unexpected answer shape from {self.url}: "
                                f"{type(e).__name__} {e}") from e
        n = int((out.get("usage") or {}).get("completion_tokens") or 0)
        return str(answer).strip(), n

    def generate(self, inp: GenerationInput) -> GenerationResult:
        """Answer one input; a failed request is an answer that does not parse (its error
        says why)."""
        t0 = time.perf_counter()
        text, images = build_prompt(inp)
        h, w = inp.size
        try:
            answer, n = self.complete(text, images)
        except RequestFailed as e:
            self.failures += 1
            parse = ParseResult(action=None, ok=False, error=f"request failed: {e}",
                                format="unknown")
            return GenerationResult("", parse, None, 0, time.perf_counter() - t0)
        parse = parse_answer(answer, h, w, point_scale=self.cfg.point_scale,  # type: ignore[arg-type]
                             pick=self.cfg.pick)  # type: ignore[arg-type]
        return GenerationResult(answer, parse, None, n, time.perf_counter() - t0)

    def generate_batch(self, inputs: list[GenerationInput]) -> list[GenerationResult]:
        """Answer several inputs (one request each; the server batches concurrent ones)."""
        return [self.generate(inp) for inp in inputs]
