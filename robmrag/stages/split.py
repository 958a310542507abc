"""The ``split`` stage: the split report of the KB against the test set (what it writes:
``reports/metrics/split.json`` and ``reports/figures/split.png``; :mod:`robmrag.kb.split_report`).

For each test instance: its nearest KB instance by shape parameters, and the retrieval's own IMD
of the best reference on each of its test episodes. It is its own stage (not the kb stage's end)
because the second measure runs the retrieval: a change of the ``retrieval`` section re-runs this
report, never the KB's simulated trials and features. The kb stage runs the parameter twin check
itself (it needs no retrieval) and fails there; this stage re-checks it on the report it writes.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robmrag.assets import load_library
from robmrag.config import Params, kb_dir, testset_dir

METRICS_PATH = Path("metrics/split.json")
FIGURE_PATH = Path("figures/split.png")


@dataclass
class SplitResult:
    """What the split notebook shows: the report and its figure (``None`` with no category)."""

    report: Any
    metrics_path: Path
    figure_path: Path | None


def run_split(P: Params) -> SplitResult:
    """Write the split report with the retrieval's IMD on every test episode, and check it.

    Args:
        P: The validated :class:`robmrag.config.Params` (``base``, ``assets``, ``encoders``,
            ``kb``, ``retrieval``, ``testset``).

    Raises:
        robmrag.kb.leakage.LeakageError: A test instance has a KB instance closer than
            ``kb.twin_threshold`` by shape parameters.
    """
    from robmrag.kb import load
    from robmrag.kb.split_report import (
        assert_no_twins,
        render_split_figure,
        retrieve_test_episodes,
        split_report,
    )

    lib_root = Path(P.base.data_dir) / "assets"
    index = load_library(lib_root)
    kb = load(kb_dir(P))
    retrieval = None
    eps_path = testset_dir(P) / "episodes.jsonl"
    if eps_path.is_file() and len(kb.df):
        from robmrag.retrieval import Retriever

        episodes = [json.loads(x) for x in eps_path.read_text().splitlines()]
        t0 = time.perf_counter()
        retrieval = retrieve_test_episodes(Retriever(kb, P.encoders, P.retrieval), episodes,
                                           eps_path.parent / "images", kb.df)
        print(f"split: retrieval on {sum(map(len, retrieval.values()))} test episodes in "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
    else:
        print(f"split: no test set at {eps_path}: parameter distances only", flush=True)
    rep = split_report(index, lib_root, kb.df, P.kb.twin_threshold, retrieval)
    out_file = P.base.reports / METRICS_PATH
    out_file.parent.mkdir(parents=True, exist_ok=True)
    out_file.write_text(json.dumps({"profile": P.base.profile, "split": P.assets.split,
                                      **rep.as_dict()}, indent=2, sort_keys=True) + "\n")
    fig = (render_split_figure(rep, P.base.reports / FIGURE_PATH, P.retrieval.tau_imd)
           if len(rep.categories) else None)
    assert_no_twins(rep)
    print(f"split: twin check passed (no test instance has a KB instance closer than "
          f"{P.kb.twin_threshold} by shape parameters); report in {out_file}", flush=True)
    return SplitResult(rep, out_file, fig)
