"""The method layer: every evaluated method behind one protocol, looked up by name.

- :mod:`~robmrag.methods.registry`: :class:`~robmrag.methods.registry.Method`,
  :func:`~robmrag.methods.registry.register_method`, :func:`build_method`, :func:`list_methods`;
- :mod:`~robmrag.methods.robmrag_method`: RobMRAG itself;
- :mod:`~robmrag.methods.baselines`: the training-free baselines (a random-pixel floor, a depth
  heuristic, random-reference transfer, RAM-style transfer);
- :mod:`~robmrag.methods.geometry`: what a method may compute from depth (normals, protrusion).
"""

from robmrag.methods.registry import (
    METHODS,
    Method,
    MethodEntry,
    build_method,
    get_method,
    list_methods,
    method_fingerprint,
    register_method,
)

__all__ = ["METHODS", "Method", "MethodEntry", "build_method", "get_method", "list_methods",
           "method_fingerprint", "register_method"]
