"""The KB schema and store: round trip, bad records, schema versions, missing/corrupt images."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import robmrag.kb as K
from robmrag.kb.config import EncodersConfig, KBConfig
from robmrag.kb.features import KBFeatureMismatch, check_encoders
from robmrag.kb.schema import KBImageError, KBSchemaError, KBVersionError, empty_row


def _img(kb: Path, rel: str, color: tuple[int, int, int] = (200, 10, 10),
         size: tuple[int, int] = (48, 64)) -> str:
    p = kb / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((*size, 3), color, np.uint8)).save(p)
    return rel


def sim_row(kb: Path, rid: str = "sim/Door/pg0001/t0000") -> dict:
    """A valid simulation row with its files."""
    stem = rid.replace("/", "__")
    r = empty_row()
    depth = f"images/sim/Door/{stem}__depth.npy"
    (kb / depth).parent.mkdir(parents=True, exist_ok=True)
    np.save(kb / depth, np.full((48, 64), 2.5, np.float16))
    mask = f"images/sim/Door/{stem}__mask.png"
    Image.fromarray(np.full((48, 64), 255, np.uint8)).save(kb / mask)
    up = np.array([0.6, 0.0, 0.8])
    r.update(
        record_id=rid, source="sim", standin=False, category="Door", object_name="door",
        instance_id="pg0001", instruction="open the door", semantic="door", height=48, width=64,
        contact_row=20, contact_col=30, arrow_drow=0.6, arrow_dcol=0.8, arrow_len_px=30.0,
        image_obs=_img(kb, f"images/sim/Door/{stem}__obs.png"),
        image_ctc=_img(kb, f"images/sim/Door/{stem}__ctc.png", (0, 200, 0)),
        image_suc=_img(kb, f"images/sim/Door/{stem}__suc.png", (0, 0, 200)),
        meta_json=json.dumps({"scale": 1.0}), asset_dir="data/assets/Door/pg0001",
        asset_hash="abc", origin="test", up_x=up[0], up_y=up[1], up_z=up[2],
        fwd_x=0.0, fwd_y=1.0, fwd_z=0.0, cam2world=list(np.eye(4).ravel()),
        link_name="link_1", joint_name="joint_1", joint_type="revolute", dq=0.5, dq_rel=0.3,
        direction_dot=0.9, gripper_px=400,
        episode_json=json.dumps({
            "episode_id": rid, "category": "Door", "instance_id": "pg0001",
            "asset_dir": "data/assets/Door/pg0001", "scale": 1.0, "qpos": [0.0],
            "camera": {"theta": 3.14, "phi": 0.7, "dist": 5.0, "width": 64, "height": 48,
                       "fovy_deg": 35.0, "near": 0.01, "far": 100.0, "target": [0, 0, 0]},
            "seed": 1, "instruction": "open the door", "target_link": "link_1",
            "oracle_pixel": [20, 30]}),
        image_depth=depth, image_mask=mask, fx=75.0, fy=75.0, cx=32.0, cy=24.0,
    )
    return r


def standin_row(kb: Path, rid: str = "internet-standin/Toilet/ext-i0000/t0000") -> dict:
    """A valid 2D-only stand-in row with its files."""
    stem = rid.replace("/", "__")
    r = empty_row()
    r.update(
        record_id=rid, source="internet-standin", standin=True, category="Toilet",
        object_name="toilet", instance_id="ext-i0000", instruction="lift the lid of the toilet",
        semantic="lid", height=48, width=64, contact_row=10, contact_col=12, arrow_drow=-1.0,
        arrow_dcol=0.0, arrow_len_px=20.0,
        image_obs=_img(kb, f"images/internet-standin/Toilet/{stem}__obs.png"),
        image_ctc=_img(kb, f"images/internet-standin/Toilet/{stem}__ctc.png"),
        meta_json="{}", asset_dir="data/kb/standin_assets/x", asset_hash="def",
    )
    return r


def test_round_trip(tmp_path: Path) -> None:
    rows = [sim_row(tmp_path), standin_row(tmp_path)]
    K.write_index(rows, tmp_path)
    kb = K.load(tmp_path)
    assert len(kb) == 2 and kb.sources() == ["sim", "internet-standin"]
    s, st = kb[0], kb[1]
    assert isinstance(s, K.KBRecord) and s.has_3d and not st.has_3d
    assert s.contact_px == (20, 30) and s.up_cam == pytest.approx((0.6, 0.0, 0.8))
    assert s.intrinsics is not None and s.intrinsics[0, 0] == 75.0 and st.intrinsics is None
    assert s.cam2world is not None and np.allclose(s.cam2world, np.eye(4))
    assert s.episode.target_link == "link_1" and s.episode.camera.width == 64
    act = s.pose_action()
    assert act.contact_px == (20.0, 30.0)
    with pytest.raises(KBSchemaError, match="2D-only"):
        st.pose_action()
    assert st.standin and st.arrow == (-1.0, 0.0) and "suc" not in st.images
    assert kb.image(s, "ctc")[0, 0].tolist() == [0, 200, 0]
    assert kb.image(s, "mask").all() and kb.depth(s).dtype == np.float32
    assert kb.depth(st) is None
    # filtering keeps the rows aligned with the full index
    only = kb.filter(source="internet-standin")
    assert len(only) == 1 and only.rows.tolist() == [1] and only[0].record_id == st.record_id
    assert len(kb.filter(standin=False, has_3d=True, category="Door")) == 1
    assert len(kb.filter(category=["Toilet", "Door"])) == 2
    # the same load twice gives equal records
    assert K.load(tmp_path / "index.parquet")[0] == s


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"up_x": None}, r"'up_x'.*required for this source"),
        ({"contact_row": 99}, r"'contact_row'/'contact_col': expected a pixel inside"),
        ({"source": "youtube"}, r"'source': expected one of"),
        ({"standin": True}, r"'standin': expected False"),
        ({"instruction": "  "}, r"'instruction'"),
        ({"arrow_drow": 3.0}, r"unit 2D vector"),
        ({"height": "48"}, r"'height': expected an integer"),
        ({"meta_json": "[1]"}, r"'meta_json': expected a JSON object"),
        ({"cam2world": [1.0, 2.0]}, r"'cam2world': expected a list of 16"),
        ({"fy": None}, r"'fy' \(intrinsics fy\): required"),
    ],
)
def test_bad_sim_records_are_rejected(tmp_path: Path, change: dict, match: str) -> None:
    row = {**sim_row(tmp_path), **change}
    with pytest.raises(KBSchemaError, match=match) as e:
        K.write_index([row], tmp_path)
    assert "sim/Door/pg0001/t0000" in str(e.value)
    assert not (tmp_path / "index.parquet").exists()


def test_2d_only_records_must_not_carry_3d(tmp_path: Path) -> None:
    row = {**standin_row(tmp_path), "up_x": 1.0}
    with pytest.raises(KBSchemaError, match=r"'up_x': expected null \(a 2D-only source"):
        K.write_index([row], tmp_path)
    row = {**standin_row(tmp_path), "fx": 1.0, "fy": 1.0, "cx": 1.0, "cy": 1.0}
    with pytest.raises(KBSchemaError, match=r"'fx': expected null .*depth/intrinsics"):
        K.write_index([row], tmp_path)
    # a real external case may carry intrinsics (but never 3D gripper directions)
    real = {**standin_row(tmp_path), "source": "internet", "standin": False,
            "fx": 1.0, "fy": 1.0, "cx": 1.0, "cy": 1.0}
    K.write_index([real], tmp_path)
    with pytest.raises(KBSchemaError, match="all four intrinsics or none"):
        K.write_index([{**real, "cy": None}], tmp_path)
    with pytest.raises(KBSchemaError, match="a depth map needs the intrinsics"):
        K.write_index([{**real, "fx": None, "fy": None, "cx": None, "cy": None,
                        "image_depth": "d.npy"}], tmp_path)
    with pytest.raises(KBSchemaError, match="missing columns"):
        K.write_index([{k: v for k, v in real.items() if k != "origin"}], tmp_path)
    with pytest.raises(KBSchemaError, match="duplicate record_id"):
        K.write_index([real, real], tmp_path)


def test_older_schema_version_and_bad_dtype(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    K.write_index([sim_row(tmp_path)], tmp_path)
    path = tmp_path / "index.parquet"
    table = pq.read_table(path)
    old = table.replace_schema_metadata({"robmrag.kb.schema_version": "0"})
    pq.write_table(old, path)
    with pytest.raises(KBVersionError, match=r"schema version 0 \(older.*reads version 1.*dvc "
                                             r"repro kb"):
        K.load(tmp_path)
    pq.write_table(table.replace_schema_metadata({}), path)
    with pytest.raises(KBVersionError, match="no schema version"):
        K.load(tmp_path)
    bad = table.set_column(table.schema.get_field_index("contact_row"), "contact_row",
                           table.column("contact_row").cast("string"))
    pq.write_table(bad, path)
    with pytest.raises(KBSchemaError, match=r"'contact_row': expected dtype int64, got string"):
        K.load(tmp_path)
    pq.write_table(table.drop(["arrow_len_px"]), path)
    with pytest.raises(KBSchemaError, match=r"missing required columns \['arrow_len_px'\]"):
        K.load(tmp_path)
    with pytest.raises(FileNotFoundError, match="no KB index"):
        K.load(tmp_path / "nowhere")


def test_missing_and_corrupt_images_name_record_and_file(tmp_path: Path) -> None:
    K.write_index([sim_row(tmp_path), standin_row(tmp_path)], tmp_path)
    kb = K.load(tmp_path)
    s = kb[0]
    (tmp_path / s.images["ctc"]).unlink()
    with pytest.raises(KBImageError, match=r"record 'sim/Door/pg0001/t0000': ctc image .*"
                                           r"__ctc.png: file missing"):
        kb.image(s, "ctc")
    (tmp_path / s.images["obs"]).write_bytes(b"\x89PNG not really")
    with pytest.raises(KBImageError, match=r"obs image .*__obs.png: cannot be read"):
        kb.image(s, "obs")
    (tmp_path / s.images["depth"]).write_bytes(b"junk")
    with pytest.raises(KBImageError, match=r"depth .*__depth.npy: cannot be read"):
        kb.depth(s)
    with pytest.raises(KBImageError, match=r"has no suc file"):
        kb.image(kb[1], "suc")


def test_config_validation_and_encoder_mismatch() -> None:
    from robmrag.errors import ConfigError

    with pytest.raises(ConfigError, match=r"'kb.sim_categories': expected seen categories"):
        KBConfig(sim_categories=("Toilet",))
    with pytest.raises(ConfigError, match=r"'kb.robotic_standin_categories'.*unknown category"):
        KBConfig(robotic_standin_categories=("Spaceship",))
    with pytest.raises(ConfigError, match=r"'kb.depth_dtype'"):
        KBConfig(depth_dtype="int8")
    with pytest.raises(ConfigError, match=r"'encoders.text.name': expected one of"):
        EncodersConfig(text={"name": "bert"})
    with pytest.raises(ConfigError, match=r"'encoders.dense.colour'"):
        EncodersConfig(dense={"name": "efficientnet-lite0", "colour": 1})
    enc = EncodersConfig()
    info = {"encoders": {k: {"settings": v} for k, v in enc.as_dict().items()}}
    check_encoders(info, enc)
    check_encoders(info, EncodersConfig(text={"name": "minilm", "device": "auto"}))  # no effect
    with pytest.raises(KBFeatureMismatch, match=r"'encoders.text' was \{'name': 'minilm'\}.*"
                                                r"wordllama"):
        check_encoders(info, EncodersConfig(text={"name": "wordllama"}))
