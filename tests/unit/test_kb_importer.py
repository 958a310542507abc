"""The importer of real external cases: a tiny example folder, and malformed cases."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import robmrag.kb as K
from robmrag.kb.external import (
    ExternalCaseError,
    import_external_cases,
    read_external_cases,
    validate_case,
)


def _write_image(p: Path, size: tuple[int, int] = (60, 80), color: int = 90) -> None:
    p.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((*size, 3), color, np.uint8)).save(p)


@pytest.fixture
def cases(tmp_path: Path) -> Path:
    """Two cases: a HOI4D-like robotic one with depth, an Internet one with an arrow end."""
    root = tmp_path / "cases"
    _write_image(root / "hoi" / "kettle.png")
    _write_image(root / "hoi" / "kettle_done.png", color=120)
    np.save(root / "hoi" / "kettle_depth.npy", np.full((60, 80), 0.7, np.float32))
    (root / "hoi" / "kettle.json").write_text(json.dumps({
        "instruction": "lift the lid of the kettle", "image": "kettle.png", "category": "Kettle",
        "contact": [20, 30], "arrow": [-2.0, 0.0], "source": "robotic", "semantic": "lid",
        "completion_image": "kettle_done.png", "depth": "kettle_depth.npy",
        "intrinsics": [[100.0, 0.0, 40.0], [0.0, 100.0, 30.0], [0.0, 0.0, 1.0]],
        "origin": "HOI4D-like test case", "license": "CC BY-NC 4.0"}))
    _write_image(root / "web" / "mug.jpg")
    (root / "web" / "mug.json").write_text(json.dumps({
        "instruction": "open the lid of the mug", "image": "mug.jpg", "category": "Mug",
        "object_name": "travel mug", "contact": [10, 10], "arrow_end": [10, 40]}))
    return root


def test_import_example_folder(cases: Path, tmp_path: Path) -> None:
    kb_dir = tmp_path / "kb"
    rows = import_external_cases(cases, kb_dir)
    assert [r["record_id"] for r in rows] == ["robotic/hoi/kettle", "internet/web/mug"]
    K.write_index(rows, kb_dir)
    kb = K.load(kb_dir)
    kettle, mug = kb.get("robotic/hoi/kettle"), kb.get("internet/web/mug")
    assert not kettle.standin and not kettle.has_3d and kettle.arrow == (-1.0, 0.0)
    assert kettle.arrow_len_px == pytest.approx(0.18 * 60)
    assert kettle.intrinsics is not None and kettle.intrinsics[0, 2] == 40.0
    assert kb.depth(kettle).shape == (60, 80) and "suc" in kettle.images
    assert kettle.object_name == "kettle" and kettle.semantic == "lid"
    assert mug.category == "Mug" and mug.object_name == "travel mug" and mug.arrow == (0.0, 1.0)
    assert mug.arrow_len_px == pytest.approx(30.0) and mug.intrinsics is None
    assert mug.source == "internet" and "suc" not in mug.images
    # the contact frame gets the arrow sketch drawn; the observation stays clean
    obs, ctc = kb.image(mug, "obs"), kb.image(mug, "ctc")
    assert (obs == 90).all() and (ctc != obs).any()
    assert (ctc[10, 12:40] != 90).any()  # along the arrow


def _case(tmp: Path, **data: object) -> Path:
    _write_image(tmp / "img.png")
    base = {"instruction": "open the door", "image": "img.png", "category": "Door",
            "contact": [5, 5], "arrow": [1, 0]}
    base.update(data)
    for k in [k for k, v in base.items() if v is _DROP]:
        del base[k]
    f = tmp / "case.json"
    f.write_text(json.dumps(base))
    return f


_DROP = object()


@pytest.mark.parametrize(
    ("data", "key", "expected"),
    [
        ({"instruction": _DROP}, "instruction", "required key is missing"),
        ({"image": "nope.png"}, "image", "an existing image file"),
        ({"contact": [5]}, "contact", "a list of two numbers"),
        ({"contact": [500, 5]}, "contact", "inside the 60x80 image"),
        ({"arrow_end": [9, 9]}, "arrow", "exactly one of 'arrow'"),
        ({"arrow": [0, 0]}, "arrow", "a non-zero 2D direction"),
        ({"source": "tv"}, "source", "'robotic' or 'internet'"),
        ({"category": "toy car"}, "category", "CamelCase"),
        ({"category": "ToyCar"}, "object_name", "required when 'category' is not one of"),
        ({"intrinsics": [[1, 0], [0, 1]]}, "intrinsics", "a 3x3 matrix"),
        ({"colour": "red"}, "colour", "one of the keys"),
        ({"completion_image": "small.png"}, "completion_image", "the same size as 'image'"),
    ],
)
def test_malformed_cases_name_file_key_and_expectation(tmp_path: Path, data: dict, key: str,
                                                       expected: str) -> None:
    _write_image(tmp_path / "small.png", size=(10, 10))
    f = _case(tmp_path, **data)
    with pytest.raises(ExternalCaseError) as e:
        validate_case(f, json.loads(f.read_text()))
    msg = str(e.value)
    assert str(f) in msg and f"'{key}'" in msg and expected in msg, msg
    assert e.value.key == key


def test_depth_needs_intrinsics_and_the_image_size(tmp_path: Path) -> None:
    np.save(tmp_path / "d.npy", np.zeros((60, 80), np.float32))
    np.save(tmp_path / "bad.npy", np.zeros((5, 5), np.float32))
    f = _case(tmp_path, depth="d.npy")
    with pytest.raises(ExternalCaseError, match=r"'intrinsics': expected the camera intrinsics"):
        validate_case(f, json.loads(f.read_text()))
    f = _case(tmp_path, depth="bad.npy", intrinsics={"fx": 1, "fy": 1, "cx": 1, "cy": 1})
    with pytest.raises(ExternalCaseError, match=r"'depth': expected an HxW float array"):
        validate_case(f, json.loads(f.read_text()))


def test_bad_json_file_and_missing_folder(tmp_path: Path) -> None:
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(ExternalCaseError, match=r"broken.json: '<file>': expected valid JSON"):
        read_external_cases(tmp_path)
    (tmp_path / "broken.json").write_text("[1, 2]")
    with pytest.raises(ExternalCaseError, match=r"'<top level>': expected a JSON object"):
        read_external_cases(tmp_path)
    with pytest.raises(FileNotFoundError, match="kb.external_dir"):
        read_external_cases(tmp_path / "missing")
