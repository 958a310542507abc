"""robmrag.assets: generators, loader, library and instructions (no SAPIEN)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from robmrag.assets import (
    GENERATORS,
    build_library,
    category_names,
    generate_asset,
    get_category,
    iter_assets,
    load_asset,
    load_library,
    make_instruction,
    part_position,
)
from robmrag.assets.urdf import parse_urdf
from robmrag.errors import AssetError

SEEDS = (0, 1, 2, 3)


def test_registry_covers_all_30_categories():
    assert sorted(GENERATORS) == sorted(category_names())
    assert len(GENERATORS) == 30


@pytest.mark.parametrize("category", sorted(GENERATORS))
def test_generate_and_round_trip(category, tmp_path):
    cat = get_category(category)
    for seed in SEEDS:
        folder = tmp_path / f"s{seed}"
        info = generate_asset(category, f"pg{seed:04d}", seed, folder)
        assert {p.name for p in folder.iterdir()} == {"mobility.urdf", "meta.json", "semantics.txt"}
        again = load_asset(folder)
        assert again == info
        assert info.category == category and info.source == "procedural"
        assert info.parts, f"{category}: no movable part"
        for p in info.parts:
            assert p.range > 0, p
            assert p.semantic in cat.parts, p
            if p.joint_type == "revolute":
                assert p.range <= 2 * np.pi + 1e-6
        assert 1.0 <= info.bbox_diagonal <= 2.0, info.bbox_diagonal
        meta = json.loads((folder / "meta.json").read_text())
        assert meta["generator"] == "robmrag-procedural" and meta["seed"] == seed
        assert meta["model_cat"] == category and meta["instance_id"] == f"pg{seed:04d}"
        lo, hi = np.array(meta["bbox"])
        assert np.allclose((lo + hi) / 2, 0, atol=1e-5), "closed bbox must be centred at the origin"
        robot = parse_urdf((folder / "mobility.urdf").read_text())
        assert len(robot.links) <= 13
        # every visual has a name and a colour
        text = (folder / "mobility.urdf").read_text()
        assert text.count("<visual name=") == text.count("<visual") and "rgba=" in text
        # semantics.txt: one line per non-root link
        lines = (folder / "semantics.txt").read_text().split("\n")
        assert len([ln for ln in lines if ln]) == len(robot.links) - 1


def test_generation_is_deterministic(tmp_path):
    for category in category_names():
        a = generate_asset(category, "x", 7, tmp_path / "a" / category)
        b = generate_asset(category, "x", 7, tmp_path / "b" / category)
        for f in ("mobility.urdf", "meta.json", "semantics.txt"):
            assert (a.root / f).read_bytes() == (b.root / f).read_bytes(), (category, f)
        c = generate_asset(category, "x", 8, tmp_path / "c" / category)
        assert (a.root / "mobility.urdf").read_bytes() != (c.root / "mobility.urdf").read_bytes(), category
        assert json.loads((a.root / "meta.json").read_text())["params"] != json.loads((c.root / "meta.json").read_text())["params"]


def test_many_distinct_instances(tmp_path):
    for category in ("StorageFurniture", "Table", "Refrigerator"):
        layouts, counts = set(), set()
        for seed in range(12):
            info = generate_asset(category, "x", seed, tmp_path / f"{category}{seed}")
            layouts.add(info.family)
            counts.add(len(info.parts))
        assert len(layouts) >= 3 and len(counts) >= 2, (category, layouts, counts)
    info = generate_asset("StorageFurniture", "x", 3, tmp_path / "pos")
    assert all(part_position(info, p.link_name) is None or isinstance(part_position(info, p.link_name), str) for p in info.parts)


def test_articulation_kinds(tmp_path):
    def kinds(category, seed=0):
        info = generate_asset(category, "x", seed, tmp_path / f"{category}{seed}")
        return {(p.semantic, p.joint_type) for p in info.parts}

    assert ("door", "revolute") in kinds("Oven")
    assert kinds("Bottle") == {("cap", "prismatic")}
    assert kinds("KitchenPot") == {("lid", "prismatic")}
    assert ("lid", "revolute") in kinds("Laptop")
    sf = set().union(*(kinds("StorageFurniture", s) for s in range(10)))
    assert {("drawer", "prismatic"), ("door", "revolute")} <= sf


def test_library_split_rules(tmp_path):
    df = build_library(tmp_path / "lib", 5, seed=3)
    assert list(df.columns) == ["category", "instance_id", "split", "path", "source", "n_parts",
                                "semantics", "family"]
    assert len(df) == 150
    for name in category_names():
        sub = df[df.category == name]
        if get_category(name).split == "unseen":
            assert (sub.split == "test").all()
        else:
            assert (sub.split == "test").sum() == 1 and (sub.split == "train").sum() == 4
    back = load_library(tmp_path / "lib")
    pd.testing.assert_frame_equal(back, df)
    infos = list(iter_assets(back, tmp_path / "lib", split="test", category="Safe"))
    assert len(infos) == 1 and infos[0].category == "Safe"
    # determinism of the whole library, bytes included
    build_library(tmp_path / "lib2", 5, seed=3)
    assert (tmp_path / "lib" / "index.csv").read_bytes() == (tmp_path / "lib2" / "index.csv").read_bytes()
    # a different seed shuffles differently
    df3 = build_library(tmp_path / "lib3", {"Safe": 10, "Door": 10}, seed=4)
    assert set(df3.category) == {"Safe", "Door"}
    assert (df3[df3.category == "Safe"].split == "test").sum() == 2


def test_library_minimum_one_test(tmp_path):
    df = build_library(tmp_path / "lib", {"Laptop": 2, "Mouse": 1}, seed=0)
    assert (df[df.category == "Laptop"].split == "test").sum() == 1
    assert (df[df.category == "Mouse"].split == "test").sum() == 1


def test_library_partnet_source(tmp_path):
    # a fake PartNet-Mobility root: procedural folders renamed to numeric ids, one foreign category
    root = tmp_path / "pm"
    for i, cat in enumerate(["Safe", "Safe", "Safe", "Oven"]):
        generate_asset(cat, "x", i, root / f"{100 + i}")
        meta = json.loads((root / f"{100 + i}" / "meta.json").read_text())
        for k in ("generator", "bbox_diagonal", "instance_id"):
            meta.pop(k)
        (root / f"{100 + i}" / "meta.json").write_text(json.dumps(meta))
    generate_asset("Safe", "x", 9, root / "999")
    (root / "999" / "meta.json").write_text(json.dumps({"model_cat": "Globe"}))
    df = build_library(tmp_path / "lib", {"Safe": 10, "Oven": 10}, seed=0,
                       source="partnet-mobility", partnet_root=root)
    assert sorted(df.instance_id) == ["100", "101", "102", "103"]
    assert set(df.source) == {"partnet-mobility"}
    assert (df[df.category == "Oven"].split == "test").all()
    assert (df[df.category == "Safe"].split == "test").sum() == 1
    info = next(iter_assets(df, tmp_path / "lib", category="Oven"))
    ref = generate_asset("Oven", "x", 3, tmp_path / "ref")
    assert info.bbox_diagonal == pytest.approx(ref.bbox_diagonal, rel=1e-4)  # computed from the URDF


def test_instructions_varied_and_not_bare():
    rng = np.random.default_rng(0)
    for name in category_names():
        cat = get_category(name)
        for sem in cat.parts:
            texts = {make_instruction(name, sem, rng) for _ in range(12)}
            assert len(texts) >= 2, (name, sem, texts)
            for t in texts:
                assert t.lower() not in {n.lower() for n in cat.names} | {name.lower()}
                assert any(n in t for n in cat.names), t
                assert len(t.split()) >= 3
    t = make_instruction("StorageFurniture", "drawer", np.random.default_rng(1), position="top")
    assert "top drawer" in t


# -- bad inputs ----------------------------------------------------------------------------------
def test_missing_urdf(tmp_path):
    (tmp_path / "a").mkdir()
    with pytest.raises(AssetError, match=r"mobility\.urdf.*expected"):
        load_asset(tmp_path / "a")


def test_unknown_category(tmp_path):
    generate_asset("Safe", "x", 0, tmp_path / "a")
    (tmp_path / "a" / "meta.json").write_text(json.dumps({"model_cat": "Spaceship"}))
    with pytest.raises(AssetError, match=r"meta\.json.*Spaceship.*expected one of"):
        load_asset(tmp_path / "a")
    with pytest.raises(AssetError, match="expected one of"):
        generate_asset("Spaceship", "x", 0, tmp_path / "b")


def test_no_movable_joint(tmp_path):
    info = generate_asset("Safe", "x", 0, tmp_path / "a")
    text = info.urdf_path.read_text().replace('type="revolute"', 'type="fixed"')
    info.urdf_path.write_text(text)
    with pytest.raises(AssetError, match=r"mobility\.urdf.*expected at least one revolute, prismatic or continuous"):
        load_asset(tmp_path / "a")


def test_malformed_semantics(tmp_path):
    generate_asset("Safe", "x", 0, tmp_path / "a")
    (tmp_path / "a" / "semantics.txt").write_text("link_1 door\n")
    with pytest.raises(AssetError, match=r"semantics\.txt:1: expected '<link>"):
        load_asset(tmp_path / "a")
    (tmp_path / "a" / "semantics.txt").write_text("link_77 hinge door\n")
    with pytest.raises(AssetError, match=r"semantics\.txt:1: link 'link_77'"):
        load_asset(tmp_path / "a")


def test_bad_urdf_and_meta(tmp_path):
    generate_asset("Safe", "x", 0, tmp_path / "a")
    (tmp_path / "a" / "mobility.urdf").write_text("<robot><link")
    with pytest.raises(AssetError, match=r"mobility\.urdf: expected well-formed XML"):
        load_asset(tmp_path / "a")
    generate_asset("Safe", "x", 0, tmp_path / "b")
    (tmp_path / "b" / "meta.json").unlink()
    with pytest.raises(AssetError, match=r"meta\.json: missing; expected"):
        load_asset(tmp_path / "b")
    with pytest.raises(AssetError, match="expected an asset folder"):
        load_asset(tmp_path / "nope")


def test_partnet_style_folder_with_meshes_and_continuous_joint(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    d = tmp_path / "40147"
    (d / "textured_objs").mkdir(parents=True)
    trimesh.creation.box(extents=(1.0, 0.5, 0.4)).export(d / "textured_objs" / "original-1.obj")
    trimesh.creation.box(extents=(0.1, 0.5, 0.4)).export(d / "textured_objs" / "original-2.obj")
    (d / "mobility.urdf").write_text(
        """<?xml version="1.0"?>
<robot name="x">
  <link name="base"/>
  <link name="link_0"><visual><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/original-1.obj"/></geometry></visual></link>
  <link name="link_1"><visual><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/original-2.obj"/></geometry></visual></link>
  <joint name="joint_0" type="fixed"><parent link="base"/><child link="link_0"/></joint>
  <joint name="joint_1" type="continuous"><origin xyz="-0.55 0 0"/><axis xyz="0 0 1"/><parent link="link_0"/><child link="link_1"/></joint>
</robot>
"""
    )
    (d / "meta.json").write_text(json.dumps({"model_cat": "Safe", "anno_id": "1"}))
    (d / "semantics.txt").write_text("link_0 static body\nlink_1 hinge door\n")
    info = load_asset(d)
    assert info.source == "partnet-mobility" and info.instance_id == "40147"
    (p,) = info.parts
    assert (p.joint_type, p.lower, p.upper, p.semantic) == ("revolute", -10.0, 10.0, "door")
    assert info.bbox_diagonal == pytest.approx(np.linalg.norm([1.1, 0.5, 0.4]), rel=1e-6)
    shutil.rmtree(d / "textured_objs")
    (d / "meta.json").write_text(json.dumps({"model_cat": "Safe", "bbox_diagonal": 1.5}))
    assert load_asset(d).bbox_diagonal == 1.5  # from meta.json, meshes not needed


def test_urdf_roundtrip_and_bbox():
    from robmrag.assets.urdf import Joint, Robot, box, cylinder

    r = Robot("t")
    r.add_link("a", box((1, 2, 3), (0, 0, 1.5), name="body", rgba=(1, 0, 0, 1)))
    r.add_link("b", cylinder(0.1, 1.0, (0, 0.5, 0), axis="y", name="handle", rgba=(0, 1, 0, 1)))
    r.add_joint(Joint("j", "revolute", "a", "b", (-0.5, 0, 1), axis=(0, 0, 1), lower=0, upper=1.5))
    lo, hi = r.aabb()
    assert np.allclose(lo, [-0.6, -1.0, 0.0]) and np.allclose(hi, [0.5, 1.0, 3.0])
    back = parse_urdf(r.to_urdf())
    assert back.joints[0].upper == 1.5 and [s.name for s in back.links[1].shapes if s.visual] == ["handle"]
    assert np.allclose(back.aabb()[0], lo) and np.allclose(back.aabb()[1], hi)
    lo2, hi2 = r.aabb({"j": np.pi / 2})
    assert hi2[0] == pytest.approx(0.5) and lo2[0] == pytest.approx(-1.5)


def test_paths_relative(tmp_path):
    df = build_library(tmp_path / "lib", {"Bottle": 2}, seed=0)
    assert all(not Path(p).is_absolute() for p in df.path)


def test_every_generator_builds_its_families(tmp_path):
    from robmrag.assets.generators import FAMILIES

    assert sorted(FAMILIES) == sorted(category_names())
    for category, fams in FAMILIES.items():
        assert len(fams) >= 3, (category, fams)
        for f in fams:
            info = generate_asset(category, "x", 3, tmp_path / category / f, family=f)
            assert info.family == f and info.meta["params"]["family"] == f
    with pytest.raises(AssetError, match="unknown family 'nope'"):
        generate_asset("Safe", "x", 0, tmp_path / "bad", family="nope")


def test_disjoint_split_holds_whole_families_out(tmp_path):
    from robmrag.assets.library import standin_families

    df = build_library(tmp_path / "lib", 12, seed=0, train_fraction=0.667)
    assert (df.family != "").all()
    for name in category_names():
        sub = df[df.category == name]
        test_f, train_f = set(sub[sub.split == "test"].family), set(sub[sub.split == "train"].family)
        if get_category(name).split == "seen":
            assert (sub.split == "test").sum() == 4 and (sub.split == "train").sum() == 8
            assert test_f and train_f and not test_f & train_f, name
            assert set(standin_families(df, name)) == train_f
        else:
            assert not train_f
            # three or more families: one is left to the stand-ins, never used by a test instance
            free = standin_families(df, name)
            assert len(free) == 1 and not set(free) & test_f, name
    # the released practice: families drawn per instance, shared between train and test
    frac = build_library(tmp_path / "frac", {"StorageFurniture": 12}, seed=0, train_fraction=0.667,
                         split="fraction")
    assert (frac.split == "test").sum() == 4 and frac.family.nunique() >= 3
    with pytest.raises(Exception, match="assets.split"):
        build_library(tmp_path / "x", {"Safe": 3}, seed=0, split="random")


def test_parts_carry_their_physics(tmp_path):
    from robmrag.assets.physics import physics_range

    info = generate_asset("StorageFurniture", "x", 2, tmp_path / "sf", family="columns")
    robot = parse_urdf((tmp_path / "sf" / "mobility.urdf").read_text())
    joints = {j.name: j for j in robot.joints}
    for p in info.parts:
        r = physics_range("StorageFurniture", p.semantic)
        assert r.mass_kg[0] <= p.mass <= r.mass_kg[1]
        assert p.friction == pytest.approx(joints[p.joint_name].friction)
        handle_force = p.friction / (p.lever if p.joint_type == "revolute" else 1.0)
        assert r.friction_n[0] - 1e-3 <= handle_force <= r.friction_n[1] + 1e-3
        if p.joint_type == "revolute":
            assert 0.1 < p.lever < 2.0
    # a hinge's torque grows with the scale of the episode (its lever does), its mass with s^3
    from robmrag.assets.physics import PartPhysics

    ph = PartPhysics(2.0, 3.0, 1.0).at_scale("revolute", 1.2)
    assert ph.mass == pytest.approx(2.0 * 1.2**3) and ph.friction == pytest.approx(3.6)
    assert PartPhysics(2.0, 3.0, 1.0).at_scale("prismatic", 1.2).friction == 3.0
