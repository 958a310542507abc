"""params.yaml, the profiles, dvc.yaml, the runner and the notebooks agree with each other."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from robmrag.config import STAGE_SECTIONS, load_params, params_from_dict
from robmrag.errors import ConfigError
from robmrag.nb import find_notebook

ROOT = Path(__file__).resolve().parents[2]


def _dvc() -> dict:
    return yaml.safe_load((ROOT / "dvc.yaml").read_text())


def test_params_and_profiles_validate_and_share_keys() -> None:
    raw, _ = load_params(ROOT / "params.yaml")
    profiles = sorted((ROOT / "profiles").glob("*.yaml"))
    assert {p.stem for p in profiles} >= {"small", "paper", "tiny"}
    for p in profiles:
        other, _ = load_params(p)
        assert set(other) == set(raw), p
        for section in raw:
            assert set(other[section] or {}) == set(raw[section] or {}), f"{p}: {section}"
    small, _ = load_params(ROOT / "profiles" / "small.yaml")
    assert small == raw, "params.yaml must be the small profile (profiles/small.yaml)"


def test_every_stage_runs_its_notebook_and_tracks_its_sections() -> None:
    stages = _dvc()["stages"]
    for name, stage in stages.items():
        base = name.split("@")[0]
        stage = stage.get("do", stage)  # foreach / matrix stages
        assert base in STAGE_SECTIONS, f"dvc stage {name} has no STAGE_SECTIONS entry"
        cmd = stage["cmd"] if isinstance(stage["cmd"], str) else " ".join(stage["cmd"])
        assert re.search(rf"robmrag\.nb {base}\b", cmd), cmd
        nb = find_notebook(base, ROOT / "notebooks")
        deps = [d if isinstance(d, str) else next(iter(d)) for d in stage["deps"]]
        assert str(nb.relative_to(ROOT)) in deps, f"{name}: notebook not in deps"
        tracked = [p if isinstance(p, str) else next(iter(p)) for p in stage.get("params", [])]
        assert sorted(tracked) == sorted(STAGE_SECTIONS[base]), name


def test_notebook_parameter_cells_name_the_stage_sections() -> None:
    for stage, sections in STAGE_SECTIONS.items():
        text = find_notebook(stage, ROOT / "notebooks").read_text()
        cell = text.split('# %% tags=["parameters"]', 1)
        assert len(cell) == 2, f"{stage}: no parameters cell"
        body = cell[1].split("# %%", 1)[0]
        names = set(re.findall(r"^(\w+)\s*[:=]", body, flags=re.M))
        assert set(sections) | {"params_file"} <= names, (stage, names)


def test_unknown_section_key_and_bad_value_name_file_and_key(tmp_path: Path) -> None:
    raw, _ = load_params(ROOT / "params.yaml")
    bad = tmp_path / "params.yaml"
    bad.write_text(yaml.safe_dump({**raw, "testset": {**raw["testset"], "episodes_per_categroy": 3}}))
    with pytest.raises(ConfigError, match=r"params.yaml: 'testset.episodes_per_categroy'"):
        load_params(bad)
    with pytest.raises(ConfigError, match=r"'base.workers': expected an integer >= 1"):
        params_from_dict({"base": {"workers": 0}})
    with pytest.raises(ConfigError, match=r"'assets.instances_per_category': expected an integer"):
        params_from_dict({"assets": {"instances_per_category": "ten"}})
    with pytest.raises(ConfigError, match=r"'evaluatee'"):
        params_from_dict({"evaluatee": {}})
