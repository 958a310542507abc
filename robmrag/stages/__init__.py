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


def run_split(P: Any) -> Any:
    """The ``split`` stage; see :func:`robmrag.stages.split.run_split`."""
    from robmrag.stages.split import run_split as f

    return f(P)


def run_pretrain(P: Any) -> Any:
    """The ``pretrain`` stage; see :func:`robmrag.stages.pretrain.run_pretrain`."""
    from robmrag.stages.pretrain import run_pretrain as f

    return f(P)


def run_finetune(P: Any) -> Any:
    """The ``finetune`` stage; see :func:`robmrag.stages.finetune.run_finetune`."""
    from robmrag.stages.finetune import run_finetune as f

    return f(P)


def run_evaluate(P: Any, setting: str) -> Any:
    """The ``evaluate@<setting>`` stage; see :func:`robmrag.stages.evaluate.run_evaluate`."""
    from robmrag.stages.evaluate import run_evaluate as f

    return f(P, setting)


def run_learn(P: Any, name: str) -> Any:
    """The ``learn@<method>`` stage; see :func:`robmrag.stages.learn.run_learn`."""
    from robmrag.stages.learn import run_learn as f

    return f(P, name)


def run_baseline(P: Any, name: str) -> Any:
    """The ``baseline@<method>`` stage; see :func:`robmrag.stages.baseline.run_baseline`."""
    from robmrag.stages.baseline import run_baseline as f

    return f(P, name)


def run_ablate(P: Any, item: str) -> Any:
    """The ``ablate@<item>`` stage; see :func:`robmrag.stages.ablate.run_ablate`."""
    from robmrag.stages.ablate import run_ablate as f

    return f(P, item)


def run_report(P: Any) -> Any:
    """The ``report`` stage; see :func:`robmrag.stages.report.run_report`."""
    from robmrag.stages.report import run_report as f

    return f(P)
