"""Every shipped profile's assets pass the twin rule against every KB candidate they could have.

The kb stage checks the instances its KB holds; this checks the worst case, every train instance
and every stand-in (``scripts/family_distances.py``'s pool), so that a profile cannot fail its kb
stage at any ``kb.sim_records_per_category`` (the paper profile once did:
``reports/metrics/paper_kb_twin_check_cpu.json``). Generating the paper profile's 1,200
instances takes about half a minute on one core.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from robmrag.config import load_params
from robmrag.stages.assets import run_assets
from robmrag.stages.kb import plan_groups
from tests.scripts import load_script

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
family_distances = load_script("family_distances")


@pytest.mark.parametrize("profile", ["params.yaml", "profiles/small.yaml", "profiles/paper.yaml"])
def test_no_test_instance_has_a_near_twin_among_all_kb_candidates(profile: str,
                                                                  tmp_path: Path) -> None:
    _, P = load_params(ROOT / profile)
    P = dataclasses.replace(P, base=dataclasses.replace(
        P.base, data_dir=str(tmp_path), reports_dir=str(tmp_path / "reports"), workers=1))
    run_assets(P)
    plan_groups(P, tmp_path / "kb")  # the kb stage's stand-ins, generated as it generates them
    cats = family_distances.collect(tmp_path / "assets", tmp_path / "kb")
    report = {c: family_distances.category_report(v, P.kb.twin_threshold)
              for c, v in cats.items()}
    assert sum(1 for v in cats.values() for i in v.values() if i["role"] == "test") > 0
    below = {c: r["test_vs_kb_below"] for c, r in report.items() if r["test_vs_kb_below"]}
    assert not below, f"{profile}: near-twins below {P.kb.twin_threshold}: {below}"
