"""One function per pipeline stage: what each notebook calls (notebooks stay thin).

Imports are lazy so that a notebook pulls in only its own stage's dependencies.
"""

from __future__ import annotations

from typing import Any


def run_assets(P: Any) -> Any:
    """The ``assets`` stage; see :func:`robmrag.stages.assets.run_assets`."""
    from robmrag.stages.assets import run_assets as f

    return f(P)


def run_testset(P: Any) -> Any:
    """The ``testset`` stage; see :func:`robmrag.stages.testset.run_testset`."""
    from robmrag.stages.testset import run_testset as f

    return f(P)


def run_kb(P: Any) -> Any:
    """The ``kb`` stage; see :func:`robmrag.stages.kb.run_kb`."""
    from robmrag.stages.kb import run_kb as f

    return f(P)


def run_evaluate(P: Any, setting: str) -> Any:
    """The ``evaluate@<setting>`` stage; see :func:`robmrag.stages.evaluate.run_evaluate`."""
    from robmrag.stages.evaluate import run_evaluate as f

    return f(P, setting)
