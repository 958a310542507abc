"""Serving the project's models: an OpenAI-compatible server over the embedded MLLM
(:mod:`robmrag.serve.openai_server`), the protocol vLLM and SGLang speak."""
