"""Config coercion, progress lines, the worker pool and the test-set round planner."""

from __future__ import annotations

import io
import os

import numpy as np  # imported before a worker's initializer runs, as an evaluation task's is
import pytest

from robmrag.config import BaseConfig, build_section, params_from_dict
from robmrag.errors import ConfigError
from robmrag.parallel import WorkerPool, run_tasks, threads_per_worker
from robmrag.progress import Progress
from robmrag.stages.testset import plan_round


def _square_plus_seed(x: int) -> int:
    return x * x + 1


def _blas_threads(_: int) -> list[int]:
    from threadpoolctl import threadpool_info

    assert np.ones(1).sum() == 1  # numpy, and with it its BLAS, was loaded before the cap
    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


def test_tuple_fields_are_coerced_and_checked() -> None:
    P = params_from_dict({"camera": {"dist_range": [3, 4]}, "rollout": {"deltas": [0.01, 0.2]}})
    assert P.camera.dist_range == (3.0, 4.0)
    assert P.rollout.deltas == (0.01, 0.2)
    with pytest.raises(ConfigError, match=r"'camera.dist_range': expected a list of 2 values"):
        params_from_dict({"camera": {"dist_range": [1, 2, 3]}})
    with pytest.raises(ConfigError, match=r"'camera.dist_range\[1\]': expected a number"):
        params_from_dict({"camera": {"dist_range": [1, "x"]}})
    with pytest.raises(ConfigError, match=r"'rollout.mode'"):
        params_from_dict({"rollout": {"mode": "wiggle"}})


def test_bools_are_not_numbers_and_sections_must_be_mappings() -> None:
    with pytest.raises(ConfigError, match="an integer"):
        build_section("base", BaseConfig, {"seed": True})
    with pytest.raises(ConfigError, match="a mapping"):
        build_section("base", BaseConfig, [1, 2])  # type: ignore[arg-type]


def test_progress_line_has_count_rate_and_eta() -> None:
    out = io.StringIO()
    p = Progress(4, "things", interval=0.0, unit="thing", stream=out)
    p.update(1)
    p.update(3, extra="ok 4/4")
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("things: 1/4 (25%)") and "thing/s" in lines[0] and "ETA" in lines[0]
    assert lines[-1].startswith("things: 4/4 (100%)") and lines[-1].endswith("| ok 4/4")


@pytest.mark.parametrize("workers", [1, 2])
def test_worker_pool_gives_every_result_whatever_the_worker_count(workers: int) -> None:
    got = dict(run_tasks(_square_plus_seed, range(7), workers=workers))
    assert got == {i: i * i + 1 for i in range(7)}


def test_worker_pool_serves_several_batches() -> None:
    with WorkerPool(_square_plus_seed, 1) as pool:
        a = dict(pool.imap([1, 2]))
        b = dict(pool.imap([3]))
    assert a == {0: 2, 1: 5} and b == {0: 10}


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: every pool has one thread")
def test_a_workers_loaded_blas_pool_gets_its_share_of_the_cores() -> None:
    # OpenBLAS sizes its pool (one thread per core) when numpy is imported, before the worker's
    # thread cap; the cap must reach the loaded pool, not only the environment variables
    pools = [n for _, got in run_tasks(_blas_threads, range(2), workers=2) for n in got]
    assert pools and set(pools) == {threads_per_worker(2)}


def test_plan_round_continues_each_category_in_trial_order() -> None:
    done = {("A", 0): {"accepted": True}, ("A", 1): {"accepted": False},
            ("B", 0): {"accepted": True}, ("B", 1): {"accepted": True}}
    todo = plan_round(done, ["A", "B", "C"], want=2, max_trials=5)
    assert ("B", 2) not in todo  # B has its 2
    assert todo[0] == ("A", 2) and all(t >= 2 for c, t in todo if c == "A")
    assert [t for c, t in todo if c == "C"] == [0, 1]
    full = {("A", t): {"accepted": False} for t in range(5)}
    assert plan_round(full, ["A"], want=2, max_trials=5) == []


def test_trial_log_resumes_only_with_the_same_fingerprint(tmp_path) -> None:
    import json

    from robmrag.stages.testset import _load_log

    log = tmp_path / "trials.jsonl"
    log.write_text(json.dumps({"fingerprint": "abc"}) + "\n"
                   + json.dumps({"category": "Box", "trial": 0, "accepted": True}) + "\n"
                   + '{"category": "Box", "tri')  # a line cut by a crash
    assert list(_load_log(log, "abc")) == [("Box", 0)]
    assert _load_log(log, "other") == {}


def test_position_word_ranks_parts_of_the_same_semantic() -> None:
    import numpy as np

    from robmrag.assets.model import AssetInfo, MovablePart
    from robmrag.stages.testset import position_word

    parts = tuple(MovablePart(f"d{i}", f"j{i}", "prismatic", "drawer", 0.0, 0.3) for i in range(3))
    asset = AssetInfo("StorageFurniture", "x", None, None, parts, "procedural", 1.5)  # type: ignore[arg-type]
    seg = np.full((30, 10), -1, dtype=np.int32)
    for i in range(3):
        seg[i * 10:(i + 1) * 10 - 2, 2:8] = i + 1
    obs = type("Obs", (), {"link_seg": seg, "link_names": ["body", "d0", "d1", "d2"]})()
    assert [position_word(obs, asset, f"d{i}") for i in range(3)] == ["top", "middle", "bottom"]


def test_scrub_paths_makes_project_paths_relative(tmp_path) -> None:
    from robmrag.nb import scrub_paths

    nb = tmp_path / "x.ipynb"
    nb.write_text(f'{{"text": "{tmp_path}/.venv/lib/site.py:21: Warning"}}')
    scrub_paths(nb, root=tmp_path)
    assert nb.read_text() == '{"text": ".venv/lib/site.py:21: Warning"}'
    # a venv outside the project (a worktree linking another checkout's .venv)
    project, venv = tmp_path / "wt", tmp_path / "main" / ".venv"
    project.mkdir()
    (tmp_path / "main").mkdir()
    venv.mkdir()
    (project / ".venv").symlink_to(venv)
    nb.write_text(f'{{"text": "{venv}/lib/auto.py:21: W", "b": "{project}/data/x"}}')
    scrub_paths(nb, root=project, venv=project / ".venv")
    assert nb.read_text() == '{"text": "<venv>/lib/auto.py:21: W", "b": "data/x"}'


def test_read_log_drops_rows_it_must_redo_and_rejects_a_bad_header(tmp_path) -> None:
    import json

    from robmrag.runlog import read_log

    log = tmp_path / "rows.jsonl"
    log.write_text('{"fingerprint": "f"}\n' + json.dumps({"id": 1, "failure": "crash"}) + "\n"
                   + json.dumps({"id": 2, "failure": None}) + "\n")
    keep = read_log(log, "f", key=lambda r: r["id"], keep=lambda r: r["failure"] != "crash")
    assert list(keep) == [2]
    log.write_text("not json\n")
    assert read_log(log, "f", key=lambda r: r["id"]) == {}


def test_ray_backend_gives_every_result_and_runs_the_initializer() -> None:
    pytest.importorskip("ray")
    with WorkerPool(_square_plus_offset, 2, _set_offset, (10,), backend="ray") as pool:
        a = dict(pool.imap(range(5)))
        b = dict(pool.imap([7]))
    assert a == {i: i * i + 10 for i in range(5)} and b == {0: 59}


def test_unknown_backend_is_an_error() -> None:
    with pytest.raises(ValueError, match="base.backend"):
        WorkerPool(_square_plus_seed, 2, backend="dask")
    with pytest.raises(ConfigError, match="base.backend"):
        build_section("base", BaseConfig, {"backend": "dask"})


def test_reports_follow_the_data_folder_and_never_overwrite_the_projects() -> None:
    from pathlib import Path

    assert build_section("base", BaseConfig, {}).reports == Path("reports")
    assert build_section("base", BaseConfig, {"data_dir": "runs/a"}).reports == Path(
        "runs/a/reports")
    assert build_section("base", BaseConfig, {"data_dir": "runs/a", "reports_dir": "out"}
                         ).reports == Path("out")
    with pytest.raises(ConfigError, match=r"base.reports_dir.*overwrite"):
        build_section("base", BaseConfig, {"data_dir": "runs/a", "reports_dir": "reports"})


def test_the_kb_and_the_test_set_can_come_from_named_folders() -> None:
    from pathlib import Path

    from robmrag.config import kb_dir, testset_dir

    P = params_from_dict({"base": {"data_dir": "runs/b"}})
    assert (kb_dir(P), testset_dir(P)) == (Path("runs/b/kb"), Path("runs/b/testset"))
    P = params_from_dict({"base": {"data_dir": "runs/b"}, "kb": {"dir": "shared/kb"},
                          "testset": {"dir": "shared/testset"}})
    assert (kb_dir(P), testset_dir(P)) == (Path("shared/kb"), Path("shared/testset"))


_OFFSET = 0


def _set_offset(v: int) -> None:
    global _OFFSET
    _OFFSET = v


def _square_plus_offset(x: int) -> int:
    return x * x + _OFFSET


def test_sim_scaling_figure_is_drawn(tmp_path) -> None:
    from robmrag.benchmarks import plot_sim_scaling

    res = {"host": {"cpus": 2, "machine": "x86_64", "render_device": "GPU: llvmpipe"},
           "points": [{"workers": 1, "n": 4, "episodes_per_s": 2.0},
                      {"workers": 2, "n": 4, "episodes_per_s": 3.9}]}
    out = plot_sim_scaling(res, tmp_path / "s.png")
    assert out.stat().st_size > 5_000


def test_code_hash_follows_the_source(tmp_path, monkeypatch) -> None:
    import robmrag.runlog as R

    assert R.code_hash("sim", "config.py") == R.code_hash("sim", "config.py")
    assert R.code_hash("sim") != R.code_hash("kb")
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "a.py").write_text("x = 1\n")
    (tmp_path / "b.py").write_text("y = 2\n")
    monkeypatch.setattr(R, "_PACKAGE", tmp_path)
    before = R.code_hash("pkg", "b.py")
    (tmp_path / "pkg" / "a.py").write_text("x = 2\n")
    assert R.code_hash("pkg", "b.py") != before


def test_log_fingerprint_covers_payload_and_code(tmp_path, monkeypatch) -> None:
    import robmrag.runlog as R

    (tmp_path / "m.py").write_text("a = 1\n")
    monkeypatch.setattr(R, "_PACKAGE", tmp_path)
    fp = R.fingerprint({"seed": 0}, ("m.py",))
    assert fp == R.fingerprint({"seed": 0}, ("m.py",))
    assert fp != R.fingerprint({"seed": 1}, ("m.py",))
    (tmp_path / "m.py").write_text("a = 2\n")
    assert fp != R.fingerprint({"seed": 0}, ("m.py",))


def test_json_default_writes_numpy_values_and_refuses_others() -> None:
    import json

    import numpy as np

    from robmrag.runlog import json_default

    row = {"n": np.int64(3), "x": np.float32(0.5), "ok": np.bool_(True), "v": np.arange(3)}
    assert json.loads(json.dumps(row, default=json_default)) == {"n": 3, "x": 0.5, "ok": True,
                                                                 "v": [0, 1, 2]}
    with pytest.raises(TypeError, match="set"):
        json.dumps({"s": {1}}, default=json_default)


def test_save_figure_makes_folders_writes_and_closes(tmp_path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from robmrag.plotting import save_figure

    fig, ax = plt.subplots(figsize=(2, 1))
    ax.plot([0, 1], [1, 0])
    fig.suptitle("t")
    out = save_figure(fig, tmp_path / "a" / "b" / "f.png", dpi=50, rect=(0, 0, 1, 0.9))
    assert out == tmp_path / "a" / "b" / "f.png"
    assert Image.open(out).size == (100, 50)
    assert not plt.fignum_exists(fig.number)


def test_bench_retrieval_writes_its_json_and_figure(tmp_path) -> None:
    import json

    from robmrag.benchmarks import bench_retrieval_cli

    res = bench_retrieval_cli(figure=tmp_path / "r.png", metrics=tmp_path / "r.json",
                                   sizes=(200, 400), n_queries=2)
    saved = json.loads((tmp_path / "r.json").read_text())
    assert saved["scaling"]["sizes"] == [200, 400]
    assert all(v is not None and v > 0 for v in saved["scaling"]["search_excl_imd"])
    assert set(saved["synthetic"]) == {"200", "400"} and saved["host"]["cpus"] >= 1
    assert (tmp_path / "r.png").stat().st_size > 5_000 and res["figure"] == str(tmp_path / "r.png")
