"""Shared fixtures of the simulator tests: a small cabinet URDF and one long-lived SimWorld.

The fixture cabinet faces -x, +z up, bbox centred at the origin (about 0.55 x 0.8 x 0.6 units):
the top compartment holds a prismatic drawer (``drawer``, joint ``drawer_joint``, slides along -x
up to 0.35) with a bar handle; the bottom compartment is closed by a revolute door (``door``, joint
``door_joint``) hinged on its +y edge about -z so that it opens outwards (towards -x) up to pi/2.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from robmrag.assets.model import AssetInfo, MovablePart

_BOX = (
    '<{kind}><origin xyz="{x:.4f} {y:.4f} {z:.4f}"/>'
    '<geometry><box size="{sx:.4f} {sy:.4f} {sz:.4f}"/></geometry>{mat}</{kind}>'
)


def _boxes(boxes: list[tuple[tuple[float, ...], tuple[float, ...]]], colour: str) -> str:
    out = []
    for (x, y, z), (sx, sy, sz) in boxes:
        kw = dict(x=x, y=y, z=z, sx=sx, sy=sy, sz=sz)
        mat = f'<material name="m{colour.replace(" ", "_")}"><color rgba="{colour} 1"/></material>'
        out.append(_BOX.format(kind="visual", mat=mat, **kw))
        out.append(_BOX.format(kind="collision", mat="", **kw))
    return "\n".join(out)


def _span(lo: float, hi: float) -> tuple[float, float]:
    return (lo + hi) / 2, hi - lo


def _box(xr: tuple[float, float], yr: tuple[float, float], zr: tuple[float, float]):
    (cx, sx), (cy, sy), (cz, sz) = _span(*xr), _span(*yr), _span(*zr)
    return (cx, cy, cz), (sx, sy, sz)


def cabinet_urdf() -> str:
    """The fixture cabinet as URDF text (boxes only)."""
    base = [
        _box((-0.25, 0.25), (-0.40, 0.40), (0.28, 0.30)),  # top
        _box((-0.25, 0.25), (-0.40, 0.40), (-0.30, -0.28)),  # bottom
        _box((-0.25, 0.25), (0.38, 0.40), (-0.28, 0.28)),  # left side (+y)
        _box((-0.25, 0.25), (-0.40, -0.38), (-0.28, 0.28)),  # right side (-y)
        _box((0.23, 0.25), (-0.38, 0.38), (-0.28, 0.28)),  # back
        _box((-0.25, 0.23), (-0.38, 0.38), (-0.01, 0.01)),  # shelf
    ]
    drawer = [
        _box((-0.275, -0.255), (-0.375, 0.375), (0.015, 0.275)),  # front panel
        _box((-0.255, 0.20), (-0.36, 0.36), (0.02, 0.03)),  # bottom
        _box((-0.255, 0.20), (0.35, 0.36), (0.03, 0.20)),  # side
        _box((-0.255, 0.20), (-0.36, -0.35), (0.03, 0.20)),  # side
        _box((0.19, 0.20), (-0.35, 0.35), (0.03, 0.20)),  # back
        _box((-0.305, -0.275), (-0.10, 0.10), (0.13, 0.16)),  # handle bar
    ]
    # the door link frame sits on the hinge line (x=-0.265, y=+0.395)
    door = [
        _box((-0.01, 0.01), (-0.77, -0.005), (-0.275, -0.015)),  # panel
        _box((-0.04, -0.01), (-0.72, -0.69), (-0.20, -0.09)),  # handle
    ]
    return f"""<?xml version="1.0"?>
<robot name="fixture_cabinet">
  <link name="base">
{_boxes(base, "0.6 0.5 0.4")}
  </link>
  <link name="drawer">
{_boxes(drawer, "0.3 0.5 0.8")}
  </link>
  <link name="door">
{_boxes(door, "0.8 0.4 0.3")}
  </link>
  <joint name="drawer_joint" type="prismatic">
    <parent link="base"/><child link="drawer"/>
    <origin xyz="0 0 0"/><axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.35" effort="100" velocity="1"/>
  </joint>
  <joint name="door_joint" type="revolute">
    <parent link="base"/><child link="door"/>
    <origin xyz="-0.265 0.395 0"/><axis xyz="0 0 -1"/>
    <limit lower="0" upper="{math.pi / 2:.6f}" effort="100" velocity="1"/>
  </joint>
</robot>
"""


def write_cabinet(root: Path) -> AssetInfo:
    """Write the fixture cabinet into ``root`` (PartNet-Mobility layout) and describe it."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "mobility.urdf").write_text(cabinet_urdf())
    (root / "meta.json").write_text('{"model_cat": "StorageFurniture"}')
    (root / "semantics.txt").write_text("base static body\ndrawer slider drawer\ndoor hinge door\n")
    parts = (
        MovablePart("drawer", "drawer_joint", "prismatic", "drawer", 0.0, 0.35),
        MovablePart("door", "door_joint", "revolute", "door", 0.0, math.pi / 2),
    )
    diag = math.sqrt(0.555**2 + 0.8**2 + 0.6**2)
    return AssetInfo(
        category="StorageFurniture",
        instance_id="fixture0",
        root=root,
        urdf_path=root / "mobility.urdf",
        parts=parts,
        source="procedural",
        bbox_diagonal=diag,
    )


@pytest.fixture(scope="session")
def cabinet(tmp_path_factory: pytest.TempPathFactory) -> AssetInfo:
    """The fixture cabinet asset."""
    return write_cabinet(tmp_path_factory.mktemp("cabinet"))


@pytest.fixture(scope="session")
def world():
    """One SimWorld for the whole session (the renderer's first picture costs seconds)."""
    pytest.importorskip("sapien")
    from robmrag.sim.world import SimWorld

    return SimWorld()
