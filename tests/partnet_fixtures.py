"""PartNet-Mobility-layout fixture folders, laid out as the real dataset lays them out.

``<id>/mobility.urdf`` with the dataset's rotated fixed base joint (``base`` -> ``link_N`` with
``rpy="1.570796326794897 0 -1.570796326794897"``: the models are y-up), every link's geometry as
meshes ``textured_objs/original-K.obj`` (visual and collision), ``meta.json`` with ``model_cat``
(and ``anno_id``), ``semantics.txt`` with PartNet's labels (``link_0 hinge rotation_door``),
``link_N`` names. The body is a box shell, the part a panel hinged on one side (``hinge``) or a
drawer front that slides (``slider``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path


def _box_obj(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> str:
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    v = [(x, y, z) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
    faces = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    return ("".join(f"v {a:.5f} {b:.5f} {c:.5f}\n" for a, b, c in v)
            + "".join("f " + " ".join(map(str, f)) + "\n" for f in faces))


def write_partnet_model(root: Path, pid: str, category: str, kind: str = "hinge",
                        label: str = "rotation_door", semantics: bool = True,
                        meshes: bool = True, movable: bool = True,
                        model_cat: str | None = None) -> Path:
    """One model folder ``root/pid``; ``kind`` ``hinge`` (revolute) or ``slider`` (prismatic).

    ``semantics=False`` leaves out ``semantics.txt``, ``meshes=False`` the part's mesh file,
    ``movable=False`` makes the part's joint fixed, ``model_cat`` overrides the category written.
    """
    d = root / pid
    (d / "textured_objs").mkdir(parents=True, exist_ok=True)
    # y-up model coordinates, as the dataset's: the front faces +z, the body a 0.6-unit box
    body = [((-0.3, -0.4, -0.3), (0.3, 0.4, -0.28)), ((-0.3, -0.4, -0.3), (-0.28, 0.4, 0.3)),
            ((0.28, -0.4, -0.3), (0.3, 0.4, 0.3)), ((-0.3, 0.38, -0.3), (0.3, 0.4, 0.3)),
            ((-0.3, -0.4, -0.3), (0.3, -0.38, 0.3))]
    for k, (lo, hi) in enumerate(body):
        (d / "textured_objs" / f"original-{k + 1}.obj").write_text(_box_obj(lo, hi))
    part_file = d / "textured_objs" / "original-9.obj"
    if kind == "hinge":  # the panel's frame on the hinge line x = -0.3, z = 0.3
        part_file.write_text(_box_obj((0.0, -0.38, 0.0), (0.58, 0.38, 0.02)))
        origin, axis, joint = "-0.3 0 0.3", "0 1 0", "revolute"
        limit = f'<limit lower="0" upper="{math.pi / 2:.6f}"/>'
    else:
        part_file.write_text(_box_obj((-0.28, -0.2, 0.28), (0.28, 0.2, 0.32)))
        origin, axis, joint = "0 0 0", "0 0 1", "prismatic"
        limit = '<limit lower="0" upper="0.3"/>'
    if not meshes:
        part_file.unlink()
    if not movable:
        joint, limit = "fixed", ""

    def geo(files: list[str]) -> str:
        return "".join(
            f'<{t} name="{Path(f).stem}-{t}"><origin xyz="0 0 0"/><geometry>'
            f'<mesh filename="textured_objs/{f}"/></geometry></{t}>'
            for f in files for t in ("visual", "collision"))

    body_files = [f"original-{k + 1}.obj" for k in range(len(body))]
    urdf = f"""<?xml version="1.0" ?>
<robot name="partnet_{pid}">
  <link name="base"/>
  <link name="link_0">{geo(["original-9.obj"])}</link>
  <joint name="joint_0" type="{joint}">
    <origin xyz="{origin}"/><axis xyz="{axis}"/><child link="link_0"/><parent link="link_1"/>
    {limit}
  </joint>
  <link name="link_1">{geo(body_files)}</link>
  <joint name="joint_1" type="fixed">
    <origin rpy="1.570796326794897 0 -1.570796326794897" xyz="0 0 0"/>
    <child link="link_1"/><parent link="base"/>
  </joint>
</robot>
"""
    (d / "mobility.urdf").write_text(urdf)
    (d / "meta.json").write_text(json.dumps({"model_cat": model_cat or category,
                                             "anno_id": f"a{pid}", "version": "1"}))
    if semantics:
        (d / "semantics.txt").write_text(
            f"link_0 {'hinge' if kind == 'hinge' else 'slider'} {label}\nlink_1 static body\n")
    return d
