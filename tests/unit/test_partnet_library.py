"""A PartNet-Mobility root laid out as the real dataset: the scan accounts for every folder, a
partial library says what it found and lacks before writing anything, the released split by id,
and PartNet's part labels in the instructions."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from robmrag.assets import build_library, load_asset, make_instruction
from robmrag.assets.instructions import part_joint_type
from robmrag.assets.library import INDEX_FILE, scan_partnet
from robmrag.errors import AssetError, ConfigError
from tests.partnet_fixtures import write_partnet_model

#: Real ids of the released lists (robmrag/data/released_splits/).
SAFE_TRAIN, SAFE_TEST = ("101584", "101612"), "101611"
TOASTER_TRAIN, PRINTER_TRAIN, PRINTER_TEST = "103561", "104027", "103866"


def _library(root: Path) -> None:
    """Safe (3, hinged doors), Microwave (2), a Globe, and broken folders of every kind."""
    for pid in (*SAFE_TRAIN, SAFE_TEST):
        write_partnet_model(root, pid, "Safe")
    write_partnet_model(root, "7128", "Microwave", label="door", semantics=False)
    write_partnet_model(root, "7366", "Microwave", kind="slider", label="slider_drawer")
    write_partnet_model(root, "20001", "Globe", model_cat="Globe")  # not one of the 30
    write_partnet_model(root, "20002", "Safe", meshes=False)  # a mesh file missing
    write_partnet_model(root, "20003", "Safe", movable=False)  # no movable joint
    (root / "20004").mkdir()  # no meta.json


def test_a_real_layout_folder_loads_with_its_labels(tmp_path: Path) -> None:
    d = write_partnet_model(tmp_path, SAFE_TEST, "Safe", label="rotation_door")
    a = load_asset(d)
    assert a.category == "Safe" and a.source == "partnet-mobility" and a.instance_id == SAFE_TEST
    (part,) = a.parts
    assert (part.link_name, part.semantic, part.joint_type) == ("link_0", "rotation_door",
                                                                "revolute")
    assert part_joint_type(a, part) == "revolute"
    assert 0.8 < a.bbox_diagonal < 1.4  # from the meshes under textured_objs/


def test_the_scan_accounts_for_every_folder(tmp_path: Path) -> None:
    _library(tmp_path)
    with pytest.warns(UserWarning, match=r"model_cat \['Globe'\]"):
        found, report, _ = scan_partnet(tmp_path, ["Safe", "Microwave"])
    assert sorted(r["folder"] for r in report) == sorted(p.name for p in tmp_path.iterdir())
    by = {r["folder"]: r for r in report}
    assert {k: len(v) for k, v in found.items()} == {"Safe": 3, "Microwave": 2}
    assert "not one of the 30" in by["20001"]["reason"]
    assert by["20002"]["reason"].startswith("missing meshes: textured_objs/original-9.obj")
    assert "movable part" in by["20003"]["reason"] and by["20004"]["reason"] == "no meta.json"
    assert by["7128"]["status"] == "loaded" and "no semantics.txt" in by["7128"]["notes"][0]
    found, report, _ = scan_partnet(tmp_path, ["Safe"])
    assert {r["folder"]: r["reason"] for r in report}["7366"].startswith("category not selected")


def test_a_partial_library_says_what_it_lacks_before_writing(tmp_path: Path) -> None:
    _library(tmp_path / "pm")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        folders: list[dict] = []
        with pytest.raises(AssetError, match=r"found \['Safe', 'Microwave'\], lacking \['Door'.*"
                                             r"assets.categories: \[Safe, Microwave\]"):
            build_library(tmp_path / "lib", 8, seed=0, source="partnet-mobility",
                          partnet_root=tmp_path / "pm", report_rows=folders)
        assert not (tmp_path / "lib" / INDEX_FILE).exists()
        # the folder scan still reaches the caller (the assets stage writes it as its report)
        assert {r["status"] for r in folders} == {"loaded", "skipped"}
        df = build_library(tmp_path / "lib", {"Safe": 8, "Microwave": 8}, seed=0,
                           source="partnet-mobility", partnet_root=tmp_path / "pm",
                           split="fraction")
    assert (tmp_path / "lib" / INDEX_FILE).exists()
    assert df.groupby("category").size().to_dict() == {"Microwave": 2, "Safe": 3}


def test_the_released_split_goes_by_id(tmp_path: Path) -> None:
    root = tmp_path / "pm"
    for pid in (*SAFE_TRAIN, SAFE_TEST, "99999", "11111"):  # 11111 is a released Scissors id
        write_partnet_model(root, pid, "Safe")
    write_partnet_model(root, TOASTER_TRAIN, "Toaster", label="lever")
    write_partnet_model(root, PRINTER_TRAIN, "Printer", label="lid")
    write_partnet_model(root, PRINTER_TEST, "Printer", label="lid")
    rows: list[dict] = []
    df = build_library(tmp_path / "lib", {"Safe": 9, "Toaster": 9, "Printer": 9}, seed=0,
                       source="partnet-mobility", partnet_root=root, split="released",
                       report_rows=rows)
    roles = dict(zip(df.instance_id, df.split, strict=True))
    assert roles == {SAFE_TRAIN[0]: "train", SAFE_TRAIN[1]: "train", SAFE_TEST: "test",
                     TOASTER_TRAIN: "train", PRINTER_TEST: "test"}
    why = {r["folder"]: r["reason"] for r in rows}
    assert why["99999"] == "released split: not among the released split's ids"
    assert why["11111"].endswith("give id 11111 as Scissors, meta.json as Safe")
    assert "unseen category" in why[PRINTER_TRAIN]
    with pytest.raises(ConfigError, match="assets.split"):
        build_library(tmp_path / "lib2", 2, seed=0, split="released")


def test_partnet_labels_name_the_part_and_unknown_ones_warn() -> None:
    rng = np.random.default_rng(0)
    assert "door" in make_instruction("StorageFurniture", "rotation_door", rng)
    assert "drawer" in make_instruction("Table", "slider_drawer", rng)
    assert "screen" in make_instruction("Laptop", "shaft", rng)
    assert make_instruction("Door", "door", rng, joint_type="prismatic").startswith(
        ("slide", "push"))
    with pytest.warns(UserWarning, match="unknown part label 'frobnicator'"):
        text = make_instruction("Safe", "frobnicator", rng)
    assert "frobnicator" in text


def test_the_asset_report_is_json(tmp_path: Path) -> None:
    """What the assets stage writes for every folder (the stage's own test renders the gallery:
    tests/sim/test_assets_sim.py)."""
    _library(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, report, _ = scan_partnet(tmp_path, ["Safe", "Microwave"])
    json.dumps(report)  # serialisable as written
    assert {r["status"] for r in report} == {"loaded", "skipped"}


def test_instances_no_oracle_opened_are_named() -> None:
    from robmrag.stages.testset import unopened_instances

    done = {("Safe", 0): {"category": "Safe", "instance_id": "a", "accepted": False,
                          "rejection": "below_acceptance", "failure": "no_motion"},
            ("Safe", 1): {"category": "Safe", "instance_id": "a", "accepted": False,
                          "rejection": "below_acceptance", "failure": "no_motion"},
            ("Safe", 2): {"category": "Safe", "instance_id": "b", "accepted": True}}
    (row,) = unopened_instances(done)
    assert row["instance_id"] == "a" and row["trials"] == 2 and sum(row["reasons"].values()) == 2


def test_a_procedural_library_has_no_folder_report(tmp_path: Path) -> None:
    rows: list[dict] = []
    df = build_library(tmp_path, {"Safe": 3}, seed=0, write_index=False, report_rows=rows)
    assert len(df) == 3 and rows == [] and not (tmp_path / INDEX_FILE).exists()
