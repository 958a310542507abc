"""scripts/family_distances.py: how close instances of different families come, per category."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from robmrag.assets.similarity import flatten_params, param_distance, parameter_ranges
from tests.scripts import load_script

family_distances = load_script("family_distances")


def _write(root: Path, rel: str, params: dict) -> None:
    (root / rel).mkdir(parents=True)
    (root / rel / "meta.json").write_text(json.dumps({"params": params}))


def _library(tmp_path: Path) -> tuple[Path, Path]:
    """One category: a test family, a train family whose first instance is a near-twin of the
    test one except for its trait, and a stand-in of a third family far from both."""
    assets, kb = tmp_path / "assets", tmp_path / "kb"
    rows = ["category,instance_id,split,path,source,n_parts,semantics,family"]
    specs = [("pg0000", "test", "a", 0.50, [1.0, 1.0, 1.0]),
             ("pg0001", "test", "a", 0.40, [1.2, 1.0, 1.0]),
             ("pg0002", "train", "b", 0.55, [1.0, 1.0, 1.0]),
             ("pg0003", "train", "b", 0.10, [2.0, 1.0, 1.0])]
    for iid, split, fam, jaw, layout in specs:
        _write(assets, f"Pliers/{iid}", {"family": fam, "jaw": jaw, "layout": layout,
                                         "rescale": 1.0})
        rows.append(f"Pliers,{iid},{split},Pliers/{iid},procedural,1,leg,{fam}")
    (assets / "index.csv").write_text("\n".join(rows) + "\n")
    _write(kb, "standin_assets/robotic-standin/Pliers/ext-r0000",
           {"family": "c", "jaw": 0.9, "layout": [2.0, 3.0, 3.0], "rescale": 1.0})
    return assets, kb


def test_the_old_entry_mean_is_reported_beside_the_library_rule() -> None:
    a = flatten_params({"jaw": 0.5, "layout": [1.0, 1.0, 1.0], "hinge": "left"})
    b = flatten_params({"jaw": 0.3, "layout": [1.0, 1.0, 2.0], "extra": 1.0})
    ranges = parameter_ranges([a, b])
    # entries: jaw 1, layout 0, 0, 1, hinge 1, extra 1 -> 4/6; named: jaw 1, layout 1/3, hinge 1,
    # extra 1 -> the library's distance
    assert family_distances.entry_mean(a, b, ranges) == pytest.approx(4 / 6)
    assert param_distance(a, b, ranges) == pytest.approx((1 + 1 / 3 + 1 + 1) / 4)


def test_a_cross_family_near_twin_is_found_and_written(tmp_path: Path) -> None:
    assets, kb = _library(tmp_path)
    out = tmp_path / "out.json"
    assert family_distances.main([str(out), str(assets), "--kb", str(kb),
                                  "--threshold", "0.05"]) == 0
    rep = json.loads(out.read_text())
    cat = rep["categories"]["Pliers"]
    assert cat["instances"] == 5 and cat["families"] == ["a", "b", "c"]
    # pg0000 (family a) and pg0002 (family b) differ in the jaw only (0.05 of its 0.8 range)
    assert cat["min_cross_family"]["pair"] == ["pg0000 (a)", "pg0002 (b)"]
    assert cat["min_cross_family"]["largest_terms"]["jaw"] == pytest.approx(0.0625, abs=1e-3)
    assert rep["test_vs_kb_below"] == {"Pliers": [cat["test_vs_kb_below"][0]]}
    assert cat["test_vs_kb_below"][0].startswith("pg0000: pg0002 at ")
    # the stand-in is a KB candidate too: without it the pool is the train instances only
    assert family_distances.main([str(out), str(assets), "--threshold", "0.05"]) == 0
    assert json.loads(out.read_text())["categories"]["Pliers"]["instances"] == 4


def test_a_folder_without_an_index_is_named(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="index.csv: no such file"):
        family_distances.main([str(tmp_path / "o.json"), str(tmp_path)])
