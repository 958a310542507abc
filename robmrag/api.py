"""Small helpers of the public API (:mod:`robmrag`): what the stages built, loaded by params."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def load_params(path: str | Path = "params.yaml") -> Any:
    """``params.yaml`` (or a profile) as validated :class:`robmrag.config.Params`; a bad key or
    value raises :class:`robmrag.errors.ConfigError` naming the file, the key and what was
    expected."""
    from robmrag.config import load_params as _load

    return _load(path)[1]


def load_kb(P: Any) -> Any:
    """The knowledge base the kb stage built (``kb.dir``, default ``<data_dir>/kb``)."""
    import robmrag.kb
    from robmrag.config import kb_dir

    return robmrag.kb.load(kb_dir(P))


def test_episodes(P: Any, split: str | None = None) -> list[Any]:
    """The frozen test episodes (``testset.dir``, default ``<data_dir>/testset``) as
    :class:`robmrag.sim.types.EpisodeSpec`, optionally of one split (``seen`` / ``unseen``)."""
    from robmrag.config import testset_dir
    from robmrag.evaluate.runner import load_episodes
    from robmrag.sim.types import EpisodeSpec

    return [EpisodeSpec.from_dict({k: v for k, v in e.items() if k != "split"})
            for e in load_episodes(testset_dir(P), split)]


test_episodes.__test__ = False  # type: ignore[attr-defined]  # not a pytest test
