"""A small typed URDF model: build, write, parse, and measure articulated objects.

The procedural generators build a :class:`Robot` of primitive shapes (box, cylinder, sphere) and
write it with :meth:`Robot.to_urdf`; :func:`parse_urdf` reads any URDF (PartNet-Mobility meshes
included) back into the same model so that :func:`robmrag.assets.load_asset` can measure it.

Conventions (the simulator relies on them): +z up, the object's front faces -x, lengths in URDF
units. Every visual carries a ``name`` (SAPIEN keeps it as the render-shape name, so a ``handle``
can be told apart from the ``door`` it is on) and an inline ``<material>`` with an rgba colour
(SAPIEN 3's URDF loader turns it into the shape's ``RenderMaterial.base_color``).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

ShapeKind = Literal["box", "cylinder", "sphere", "mesh"]
UrdfJointType = Literal["fixed", "revolute", "prismatic", "continuous", "floating", "planar"]
Vec3 = tuple[float, float, float]
RGBA = tuple[float, float, float, float]

#: Limits of infinite or continuous joints are clipped to this, as the released code does.
LIMIT_CLIP = 10.0


def _fmt(x: float) -> str:
    """Deterministic short float text (same bytes for the same value)."""
    x = float(round(float(x), 6))
    if x == 0.0:
        return "0"
    s = f"{x:.6f}".rstrip("0").rstrip(".")
    return s


def _vec(v: Iterable[float]) -> str:
    return " ".join(_fmt(x) for x in v)


def rpy_matrix(rpy: Iterable[float]) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) as a 3x3 rotation matrix."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def transform(xyz: Iterable[float] = (0, 0, 0), rpy: Iterable[float] = (0, 0, 0)) -> np.ndarray:
    """4x4 homogeneous transform of a URDF ``<origin>``."""
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = np.asarray(tuple(xyz), dtype=float)
    return T


def axis_angle(axis: Iterable[float], angle: float) -> np.ndarray:
    """4x4 rotation about a unit axis (Rodrigues)."""
    a = np.asarray(tuple(axis), dtype=float)
    a = a / (np.linalg.norm(a) or 1.0)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)
    return T


@dataclass(frozen=True)
class Shape:
    """One geometry of a link, used as visual and/or collision.

    Attributes:
        kind: ``box`` (``size`` = full extents x, y, z), ``cylinder`` (``size`` = (radius, length, 0),
            axis along the shape's local z as URDF defines it), ``sphere`` (``size`` = (radius, 0, 0))
            or ``mesh`` (``filename`` relative to the URDF, ``size`` = the mesh scale).
        size: See ``kind``.
        xyz: Origin of the shape in the link frame.
        rpy: Orientation of the shape in the link frame.
        name: Visual name (kept by SAPIEN as the render-shape name), e.g. ``handle``.
        rgba: Colour of the visual's material.
        visual: Whether to write a ``<visual>``.
        collision: Whether to write a ``<collision>``.
        filename: Mesh file (``kind == "mesh"`` only).
    """

    kind: ShapeKind
    size: Vec3
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    name: str = ""
    rgba: RGBA = (0.7, 0.7, 0.7, 1.0)
    visual: bool = True
    collision: bool = True
    filename: str = ""

    def half_extents_world(self, R: np.ndarray) -> np.ndarray:
        """Half extents of the axis-aligned box of this primitive rotated by ``R`` (3x3)."""
        if self.kind == "box":
            return np.abs(R) @ (np.asarray(self.size) / 2.0)
        if self.kind == "cylinder":
            r, length = self.size[0], self.size[1]
            a = R[:, 2]
            return np.abs(a) * length / 2.0 + r * np.sqrt(np.clip(1.0 - a**2, 0.0, 1.0))
        if self.kind == "sphere":
            return np.full(3, self.size[0])
        raise ValueError("mesh extents need the mesh file: use Robot.aabb(mesh_loader=...)")


def box(size: Iterable[float], xyz: Iterable[float] = (0, 0, 0), *, name: str, rgba: RGBA, rpy=(0, 0, 0), **kw) -> Shape:
    """A box shape of full extents ``size``."""
    return Shape("box", tuple(float(s) for s in size), tuple(float(v) for v in xyz), tuple(float(v) for v in rpy), name, rgba, **kw)


def cylinder(radius: float, length: float, xyz: Iterable[float] = (0, 0, 0), *, axis: str = "z", name: str, rgba: RGBA, **kw) -> Shape:
    """A cylinder whose axis lies along the link's ``x``, ``y`` or ``z``."""
    rpy = {"z": (0.0, 0.0, 0.0), "x": (0.0, math.pi / 2, 0.0), "y": (math.pi / 2, 0.0, 0.0)}[axis]
    return Shape("cylinder", (float(radius), float(length), 0.0), tuple(float(v) for v in xyz), rpy, name, rgba, **kw)


def sphere(radius: float, xyz: Iterable[float] = (0, 0, 0), *, name: str, rgba: RGBA, **kw) -> Shape:
    """A sphere."""
    return Shape("sphere", (float(radius), 0.0, 0.0), tuple(float(v) for v in xyz), (0.0, 0.0, 0.0), name, rgba, **kw)


@dataclass
class Link:
    """A link: a name and its shapes."""

    name: str
    shapes: list[Shape] = field(default_factory=list)

    def add(self, *shapes: Shape) -> Link:
        self.shapes.extend(shapes)
        return self


@dataclass(frozen=True)
class Joint:
    """A URDF joint.

    Attributes:
        name: Joint name.
        type: ``fixed``, ``revolute``, ``prismatic`` (or ``continuous`` etc. when parsed).
        parent: Parent link name.
        child: Child link name.
        xyz: Origin of the joint (= of the child link frame) in the parent frame.
        rpy: Orientation of the joint frame in the parent frame.
        axis: Joint axis in the joint frame.
        lower: Lower limit (rad or URDF units); the closed state.
        upper: Upper limit.
        friction: ``<dynamics friction>`` (SAPIEN 3.0.3's URDF loader does not apply it).
        damping: ``<dynamics damping>``.
    """

    name: str
    type: str
    parent: str
    child: str
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    axis: Vec3 = (1.0, 0.0, 0.0)
    lower: float = 0.0
    upper: float = 0.0
    friction: float = 0.0
    damping: float = 0.0

    @property
    def movable(self) -> bool:
        """Revolute, continuous or prismatic (a 1-DoF joint)."""
        return self.type in ("revolute", "prismatic", "continuous")

    def clipped_limits(self) -> tuple[float, float]:
        """Limits with continuous/infinite ones clipped to +-10 (the released practice)."""
        if self.type == "continuous":
            return -LIMIT_CLIP, LIMIT_CLIP
        lo = self.lower if math.isfinite(self.lower) else -LIMIT_CLIP
        hi = self.upper if math.isfinite(self.upper) else LIMIT_CLIP
        return max(lo, -LIMIT_CLIP), min(hi, LIMIT_CLIP)

    def closed_q(self) -> float:
        """The joint value of the closed state used for measuring (lower limit; 0 if unlimited)."""
        if self.type == "continuous" or not math.isfinite(self.lower):
            return 0.0
        return self.lower

    def motion(self, q: float) -> np.ndarray:
        """4x4 motion of the child frame for joint value ``q``."""
        if self.type in ("revolute", "continuous"):
            return axis_angle(self.axis, q)
        if self.type == "prismatic":
            a = np.asarray(self.axis, dtype=float)
            T = np.eye(4)
            T[:3, 3] = a / (np.linalg.norm(a) or 1.0) * q
            return T
        return np.eye(4)


@dataclass
class Robot:
    """An articulated object: links (the first is the root) and joints."""

    name: str
    links: list[Link] = field(default_factory=list)
    joints: list[Joint] = field(default_factory=list)

    # -- building ---------------------------------------------------------------------------
    def link(self, name: str) -> Link:
        for lk in self.links:
            if lk.name == name:
                return lk
        raise KeyError(name)

    def add_link(self, name: str, *shapes: Shape) -> Link:
        lk = Link(name, list(shapes))
        self.links.append(lk)
        return lk

    def add_joint(self, joint: Joint) -> Joint:
        self.joints.append(joint)
        return joint

    @property
    def root(self) -> str:
        children = {j.child for j in self.joints}
        roots = [lk.name for lk in self.links if lk.name not in children]
        if len(roots) != 1:
            raise ValueError(f"expected exactly one root link, got {roots}")
        return roots[0]

    # -- kinematics -------------------------------------------------------------------------
    def link_poses(self, qpos: dict[str, float] | None = None) -> dict[str, np.ndarray]:
        """World 4x4 pose of every link; joints not in ``qpos`` sit at :meth:`Joint.closed_q`."""
        qpos = qpos or {}
        by_parent: dict[str, list[Joint]] = {}
        for j in self.joints:
            by_parent.setdefault(j.parent, []).append(j)
        poses = {self.root: np.eye(4)}
        stack = [self.root]
        while stack:
            p = stack.pop()
            for j in by_parent.get(p, []):
                q = qpos.get(j.name, j.closed_q())
                poses[j.child] = poses[p] @ transform(j.xyz, j.rpy) @ j.motion(q)
                stack.append(j.child)
        return poses

    def aabb(
        self,
        qpos: dict[str, float] | None = None,
        mesh_loader: Callable[[Shape], np.ndarray] | None = None,
        use: Literal["visual", "collision"] = "visual",
    ) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned box (lo, hi) of the object's shapes at ``qpos`` (closed by default).

        ``mesh_loader(shape)`` returns the (N, 3) vertices of a mesh shape in its own frame,
        already scaled; meshes without one are skipped.
        """
        poses = self.link_poses(qpos)
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for lk in self.links:
            if lk.name not in poses:
                continue
            for s in lk.shapes:
                if (use == "visual" and not s.visual) or (use == "collision" and not s.collision):
                    continue
                T = poses[lk.name] @ transform(s.xyz, s.rpy)
                if s.kind == "mesh":
                    if mesh_loader is None:
                        continue
                    v = mesh_loader(s)
                    if v is None or len(v) == 0:
                        continue
                    w = v @ T[:3, :3].T + T[:3, 3]
                    lo, hi = np.minimum(lo, w.min(0)), np.maximum(hi, w.max(0))
                else:
                    h = s.half_extents_world(T[:3, :3])
                    lo, hi = np.minimum(lo, T[:3, 3] - h), np.maximum(hi, T[:3, 3] + h)
        return lo, hi

    # -- normalising ------------------------------------------------------------------------
    def scaled(self, s: float) -> Robot:
        """A copy scaled uniformly by ``s`` (shapes, origins, prismatic limits)."""

        def sc(v):
            return tuple(float(x) * s for x in v)

        links = []
        for lk in self.links:
            shapes = []
            for sh in lk.shapes:
                shapes.append(replace(sh, size=sc(sh.size), xyz=sc(sh.xyz)))
            links.append(Link(lk.name, shapes))
        joints = []
        for j in self.joints:
            k = s if j.type == "prismatic" else 1.0
            joints.append(replace(j, xyz=sc(j.xyz), lower=j.lower * k, upper=j.upper * k))
        return Robot(self.name, links, joints)

    def translated(self, offset: Iterable[float]) -> Robot:
        """A copy with the whole object moved by ``offset`` in the root frame."""
        off = np.asarray(tuple(offset), dtype=float)
        root = self.root
        links = []
        for lk in self.links:
            if lk.name == root:
                lk = Link(lk.name, [replace(sh, xyz=tuple(float(x) for x in np.asarray(sh.xyz) + off)) for sh in lk.shapes])
            else:
                lk = Link(lk.name, list(lk.shapes))
            links.append(lk)
        joints = [
            replace(j, xyz=tuple(float(x) for x in np.asarray(j.xyz) + off)) if j.parent == root else j
            for j in self.joints
        ]
        return Robot(self.name, links, joints)

    # -- writing ----------------------------------------------------------------------------
    def to_urdf(self) -> str:
        """The URDF text (deterministic: the same model gives the same bytes)."""
        root = ET.Element("robot", name=self.name)
        for lk in self.links:
            le = ET.SubElement(root, "link", name=lk.name)
            for i, s in enumerate(lk.shapes):
                if s.visual:
                    ve = ET.SubElement(le, "visual", name=s.name or f"{lk.name}_{i}")
                    ET.SubElement(ve, "origin", xyz=_vec(s.xyz), rpy=_vec(s.rpy))
                    _geometry(ET.SubElement(ve, "geometry"), s)
                    me = ET.SubElement(ve, "material", name=f"{lk.name}_mat{i}")
                    ET.SubElement(me, "color", rgba=_vec(s.rgba))
                if s.collision:
                    ce = ET.SubElement(le, "collision", name=f"{s.name or lk.name}_{i}_col")
                    ET.SubElement(ce, "origin", xyz=_vec(s.xyz), rpy=_vec(s.rpy))
                    _geometry(ET.SubElement(ce, "geometry"), s)
        for j in self.joints:
            je = ET.SubElement(root, "joint", name=j.name, type=j.type)
            ET.SubElement(je, "origin", xyz=_vec(j.xyz), rpy=_vec(j.rpy))
            ET.SubElement(je, "parent", link=j.parent)
            ET.SubElement(je, "child", link=j.child)
            if j.type != "fixed":
                ET.SubElement(je, "axis", xyz=_vec(j.axis))
            if j.type in ("revolute", "prismatic"):
                ET.SubElement(je, "limit", lower=_fmt(j.lower), upper=_fmt(j.upper), effort="100", velocity="10")
            if j.type != "fixed" and (j.friction or j.damping):
                ET.SubElement(je, "dynamics", damping=_fmt(j.damping), friction=_fmt(j.friction))
        ET.indent(root, space="  ")
        return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _geometry(ge: ET.Element, s: Shape) -> None:
    if s.kind == "box":
        ET.SubElement(ge, "box", size=_vec(s.size))
    elif s.kind == "cylinder":
        ET.SubElement(ge, "cylinder", radius=_fmt(s.size[0]), length=_fmt(s.size[1]))
    elif s.kind == "sphere":
        ET.SubElement(ge, "sphere", radius=_fmt(s.size[0]))
    else:
        ET.SubElement(ge, "mesh", filename=s.filename, scale=_vec(s.size))


# -- parsing -------------------------------------------------------------------------------------
class UrdfParseError(ValueError):
    """The text is not a URDF this module understands (the message says what was expected)."""


def _floats(text: str | None, n: int, default: tuple[float, ...], what: str) -> tuple[float, ...]:
    if text is None or not text.strip():
        return default
    try:
        vals = tuple(float(x) for x in text.split())
    except ValueError as e:
        raise UrdfParseError(f"{what}: expected {n} numbers, got {text!r}") from e
    if n == 1 and len(vals) == 1:
        return vals
    if len(vals) != n:
        raise UrdfParseError(f"{what}: expected {n} numbers, got {text!r}")
    return vals


def _origin(el: ET.Element | None, what: str) -> tuple[Vec3, Vec3]:
    o = el.find("origin") if el is not None else None
    if o is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    return (
        _floats(o.get("xyz"), 3, (0.0, 0.0, 0.0), f"{what} origin xyz"),
        _floats(o.get("rpy"), 3, (0.0, 0.0, 0.0), f"{what} origin rpy"),
    )


def _parse_geom(el: ET.Element, what: str, name: str, rgba: RGBA, visual: bool) -> Shape | None:
    g = el.find("geometry")
    if g is None or len(g) == 0:
        return None
    xyz, rpy = _origin(el, what)
    kw = dict(xyz=xyz, rpy=rpy, name=name, rgba=rgba, visual=visual, collision=not visual)
    c = g[0]
    if c.tag == "box":
        return Shape("box", _floats(c.get("size"), 3, (0, 0, 0), f"{what} box size"), **kw)
    if c.tag == "cylinder":
        r = float(c.get("radius", 0))
        length = float(c.get("length", 0))
        return Shape("cylinder", (r, length, 0.0), **kw)
    if c.tag == "sphere":
        return Shape("sphere", (float(c.get("radius", 0)), 0.0, 0.0), **kw)
    if c.tag == "mesh":
        sc = _floats(c.get("scale"), 3, (1.0, 1.0, 1.0), f"{what} mesh scale")
        return Shape("mesh", sc, filename=c.get("filename", ""), **kw)
    return None


def parse_urdf(text: str) -> Robot:
    """Parse URDF text into a :class:`Robot` (visuals and collisions kept as separate shapes)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise UrdfParseError(f"expected well-formed XML ({e})") from e
    if root.tag != "robot":
        raise UrdfParseError(f"expected a <robot> root element, got <{root.tag}>")
    robot = Robot(root.get("name", "robot"))
    for le in root.findall("link"):
        name = le.get("name")
        if not name:
            raise UrdfParseError("expected every <link> to have a name")
        lk = robot.add_link(name)
        for i, ve in enumerate(le.findall("visual")):
            rgba: RGBA = (0.7, 0.7, 0.7, 1.0)
            col = ve.find("material/color")
            if col is not None and col.get("rgba"):
                rgba = _floats(col.get("rgba"), 4, rgba, f"link {name} visual color")  # type: ignore[assignment]
            s = _parse_geom(ve, f"link {name} visual {i}", ve.get("name", ""), rgba, True)
            if s is not None:
                lk.shapes.append(s)
        for i, ce in enumerate(le.findall("collision")):
            s = _parse_geom(ce, f"link {name} collision {i}", ce.get("name", ""), (0.7, 0.7, 0.7, 1.0), False)
            if s is not None:
                lk.shapes.append(s)
    link_names = {lk.name for lk in robot.links}
    for je in root.findall("joint"):
        name = je.get("name", "")
        jtype = je.get("type", "")
        p, c = je.find("parent"), je.find("child")
        if p is None or c is None:
            raise UrdfParseError(f"joint {name!r}: expected <parent link> and <child link>")
        parent, child = p.get("link", ""), c.get("link", "")
        if parent not in link_names or child not in link_names:
            raise UrdfParseError(f"joint {name!r}: parent {parent!r} / child {child!r} is not a <link>")
        xyz, rpy = _origin(je, f"joint {name}")
        ax = je.find("axis")
        axis = _floats(ax.get("xyz") if ax is not None else None, 3, (1.0, 0.0, 0.0), f"joint {name} axis")
        lower, upper = 0.0, 0.0
        lim = je.find("limit")
        if jtype in ("revolute", "prismatic"):
            if lim is None:
                lower, upper = -math.inf, math.inf
            else:
                lower = float(lim.get("lower", "-inf"))
                upper = float(lim.get("upper", "inf"))
        dyn = je.find("dynamics")
        friction = float(dyn.get("friction", 0)) if dyn is not None else 0.0
        damping = float(dyn.get("damping", 0)) if dyn is not None else 0.0
        robot.add_joint(Joint(name, jtype, parent, child, xyz, rpy, axis, lower, upper, friction, damping))  # type: ignore[arg-type]
    if not robot.links:
        raise UrdfParseError("expected at least one <link>")
    return robot
