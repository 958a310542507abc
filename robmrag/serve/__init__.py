"""Serving the project's models.

- :mod:`robmrag.serve.method`: an evaluation's inference service (``serve.mode: service``): a
  method's neural parts in one process or Ray actor for all its simulation workers.
- :mod:`robmrag.serve.inference` and :mod:`robmrag.serve.batching`: that service's transport
  and its dynamic batching.
- :mod:`robmrag.serve.openai_server`: an OpenAI-compatible server over the embedded MLLM, the
  protocol vLLM and SGLang speak.
"""
