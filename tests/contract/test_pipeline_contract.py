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


def _module_file(module: str) -> Path | None:
    """The file of a ``robmrag`` module (package ``__init__.py`` or module ``.py``)."""
    base = ROOT / Path(*module.split("."))
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None


def _robmrag_imports(path: Path) -> set[str]:
    """Every ``robmrag`` module a file imports, at any level (functions included)."""
    import ast

    mods: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            mods |= {a.name for a in node.names if a.name.split(".")[0] == "robmrag"}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                and node.module.split(".")[0] == "robmrag":
            mods.add(node.module)
            # ``from robmrag.x import y`` may import the submodule robmrag.x.y
            mods |= {f"{node.module}.{a.name}" for a in node.names
                     if _module_file(f"{node.module}.{a.name}") is not None}
    return mods


def stage_code(start: list[Path]) -> set[Path]:
    """The ``robmrag`` files a stage's notebook and stage module reach by importing, at any
    level. Imports *from* a ``config`` module are not followed (those only validate
    ``params.yaml`` sections, which DVC tracks as params), nor those of ``robmrag.stages``'
    dispatcher (one lazy import per stage)."""
    seen: set[Path] = set()
    todo = list(start)
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        if (f.name == "config.py" and f != start[0]) or f == ROOT / "robmrag/stages/__init__.py":
            continue  # config validation, and the stages' lazy dispatcher (each stage's own
            # module is a start)
        for m in _robmrag_imports(f):
            # a package's __init__ runs when any of its submodules is imported
            parts = m.split(".")
            for k in range(1, len(parts) + 1):
                mf = _module_file(".".join(parts[:k]))
                if mf is not None and mf not in seen:
                    todo.append(mf)
    return {f for f in seen if ROOT / "robmrag" in f.parents}


def test_every_stage_depends_on_the_code_it_imports() -> None:
    """A stage's dvc.yaml deps cover every robmrag file its notebook and stage module import
    (transitively), so that a change there re-runs it."""
    stages = _dvc()["stages"]
    for name, stage in stages.items():
        base = name.split("@")[0]
        stage = stage.get("do", stage)
        deps = [d if isinstance(d, str) else next(iter(d)) for d in stage["deps"]]
        nb = find_notebook(base, ROOT / "notebooks")
        start = [nb] + [p for p in (ROOT / "robmrag" / "stages" / f"{base}.py",) if p.is_file()]
        missing = sorted(
            str(f.relative_to(ROOT)) for f in stage_code(start)
            if f.name != "__init__.py" or f.parent.name != "robmrag"
            if not any(str(f.relative_to(ROOT)) == d or str(f.relative_to(ROOT)).startswith(
                d.rstrip("/") + "/") for d in deps))
        assert not missing, f"dvc stage {name}: deps miss code it imports: {missing}"


def test_the_deps_contract_catches_a_missing_package(tmp_path: Path) -> None:
    """The check above fails when a stage's imported package is not among its deps."""
    f = tmp_path / "nb.py"
    f.write_text("from robmrag.kb.leakage import check_leakage\n")
    code = {str(p.relative_to(ROOT)) for p in stage_code([f])}
    assert "robmrag/kb/leakage.py" in code and "robmrag/kb/__init__.py" in code
