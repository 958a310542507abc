"""Episode cases: written by a worker, read and drawn by the report's gallery."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from robmrag.evaluate.cases import case_episodes, load_case, save_case
from robmrag.report.episodes import gallery_figure, outcome_label, pick_cases

K = [[300.0, 0, 100], [0, 300.0, 100], [0, 0, 1]]


def _case(tmp_path, i: int, category: str, success: bool, failure: str | None, refined: bool):
    rng = np.random.default_rng(i)
    img = rng.integers(0, 255, (200, 200, 3), dtype=np.uint8)
    row = {"episode_id": f"e{i}", "category": category, "split": "seen", "instruction":
           "open the door", "pred_row": 80.0, "pred_col": 90.0, "pred_up": [0.0, 0.6, 0.8],
           "pred_fwd": [1.0, 0.0, 0.0], "success@0.01": success, "failure": failure, "dq": 0.2,
           "reference_id": "sim/x/1"}
    views = {"reference_rgb": img, "reference_pose": ((50.0, 60.0), (0.0, 1.0, 0.0),
                                                      (0.0, 0.0, 1.0)),
             "reference_intrinsics": np.asarray(K),
             "refined_rgb": img[::-1].copy() if refined else None,
             "refined_pose": ((55.0, 65.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)) if refined
             else None}
    obs = SimpleNamespace(rgb=img, intrinsics=np.asarray(K))
    return save_case(tmp_path / f"e{i}.npz", row, obs, img, views)


def test_a_case_round_trips_and_the_gallery_groups_outcomes(tmp_path) -> None:
    specs = [("Door", True, None, True), ("Safe", True, None, False),
             ("Door", False, "wrong_part", True), ("Box", False, "slipped", False),
             ("Box", False, "wrong_part", False)]
    paths = [_case(tmp_path, i, *s) for i, s in enumerate(specs)]
    c = load_case(paths[0])
    assert c["observation"].shape == (200, 200, 3) and "refined" in c
    assert c["meta"]["predicted_pose"][0] == [80.0, 90.0]
    assert "refined" not in load_case(paths[1])
    cases = [load_case(p) for p in paths]
    assert [outcome_label(x["meta"]["row"], 0.01) for x in cases] == [
        "success", "success", "wrong_part", "slipped", "wrong_part"]
    groups = pick_cases(cases, 0.01, per_group=2)
    assert list(groups) == ["success", "wrong_part", "slipped"]
    # one category before a second: Door then Box among the wrong_part cases
    assert [x["meta"]["row"]["category"] for x in groups["wrong_part"]] == ["Door", "Box"]
    png = gallery_figure(groups, tmp_path / "gallery.png", 0.01, "test")
    assert png.stat().st_size > 20_000


def test_the_gallery_keeps_the_first_episodes_of_each_category() -> None:
    eps = [{"episode_id": f"{c}{i}", "category": c} for c in "ab" for i in range(3)]
    assert case_episodes(eps, 2) == {"a0", "a1", "b0", "b1"}
    assert case_episodes(eps, 0) == set()
