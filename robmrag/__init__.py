"""robmrag: the reference implementation of RobMRAG as a reproducible benchmark.

Zero-shot robotic manipulation through multimodal retrieval-augmented generation with 3D
Gaussian-splatting pose refinement, evaluated in the SAPIEN simulator. Subpackages follow the
steps of the method: ``assets``, ``sim``, ``kb``, ``encoders``, ``retrieval``, ``refine``,
``generate``, ``evaluate`` and ``report``; ``config`` maps ``params.yaml`` onto frozen dataclasses.

The names below are the library's public entry points, imported on first use (``import robmrag``
stays light); README § "The library" shows them at work on one episode:

- :func:`load_params`: ``params.yaml`` as validated, frozen dataclasses;
- :func:`load_kb`, :func:`test_episodes`, :func:`load_asset`: what the stages built;
- :class:`SimWorld`, :func:`execute`: the simulator and one pull;
- :class:`RobMRAGMethod`, :class:`MethodSpec`: retrieval -> refinement -> generation;
- :func:`draw_episode`: one episode's pictures in a figure.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

__version__ = "0.1.0"

#: Public name -> the module that defines it.
_EXPORTS = {
    "load_params": "robmrag.api", "load_kb": "robmrag.api", "test_episodes": "robmrag.api",
    "load_asset": "robmrag.assets", "SimWorld": "robmrag.sim.world",
    "execute": "robmrag.sim.rollout", "RobMRAGMethod": "robmrag.evaluate.method",
    "MethodSpec": "robmrag.evaluate.method", "draw_episode": "robmrag.report.episodes",
}
__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'robmrag' has no attribute {name!r}")
