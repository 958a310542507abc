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

import pandas as pd
import pytest

from robmrag.assets.library import standin_families
from robmrag.config import load_params
from robmrag.kb.external import generate_standin_assets
from robmrag.stages.assets import run_assets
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
    index = pd.read_csv(tmp_path / "assets" / "index.csv")
    for src, cats in (("robotic-standin", P.kb.robotic_standin_categories),
                      ("internet-standin", P.kb.internet_standin_categories)):
        for c in cats:
            fams = standin_families(index, c)
            if fams is None or fams:
                generate_standin_assets(tmp_path / "kb", src, c,
                                        P.kb.standin_instances_per_category, P.base.seed, fams)
    cats = family_distances.collect(tmp_path / "assets", tmp_path / "kb")
    report = {c: family_distances.category_report(v, P.kb.twin_threshold)
              for c, v in cats.items()}
    assert sum(1 for v in cats.values() for i in v.values() if i["role"] == "test") > 0
    below = {c: r["test_vs_kb_below"] for c, r in report.items() if r["test_vs_kb_below"]}
    assert not below, f"{profile}: near-twins below {P.kb.twin_threshold}: {below}"
