"""The generator registry and the building blocks every category generator shares.

A generator is ``generate(rng, family) -> ObjectModel``: ``family`` names one of the structural
variants it was registered with (handle kind, hinge side, number and placement of doors, drawers
and lids, or a band of proportions disjoint from the other families' bands); it draws the
remaining shape parameters from ``rng`` and builds an articulated object of primitives. The asset
library chooses the family of every instance, so that a split can hold whole families out of
training (:mod:`robmrag.assets.library`). Conventions (the simulator relies on them):

- +z up; the object's front faces -x (the camera looks from the -x half-space, from above);
- designed directly at the normalised size (closed-state bbox diagonal about 1.0-2.0 URDF units),
  so that the fixed gaps below are real millimetres-to-centimetres; :func:`finalize` centres the
  closed-state bounding box at the origin and rescales only if the diagonal left [1.05, 1.95];
- root link ``base`` (empty), the static body ``link_0`` fixed to it, one link per movable part,
  parts are children of the body (siblings collide in PhysX, parent and child do not), ``GAP``
  between neighbouring parts;
- closed state = lower limit, and it is a stable rest under gravity: lids and bottom-hinged doors
  fall shut onto their lower limit; vertical sliders (buttons, pumps, caps, lids, levers) have
  their axis pointing up so that they rest at the lower limit (PhysX joint friction does not hold
  a part against a load along its own axis, and the simulator drives joints with stiffness 0).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from robmrag.assets.urdf import RGBA, Joint, Robot, Shape, box, cylinder

#: Gap between neighbouring parts (URDF units), so nothing starts interpenetrating.
GAP = 0.004
DIAG_RANGE = (1.05, 1.95)


@dataclass
class PartSpec:
    """What the generator knows about one movable part."""

    link: str
    joint: str
    semantic: str
    position: str | None = None


@dataclass
class ObjectModel:
    """A generated object: the URDF model, semantics of every link, and its shape parameters.

    Attributes:
        robot: The model (root ``base``).
        semantics: ``link -> (hinge|slider|static, semantic)`` for every link but the root.
        parts: The movable parts, in joint order.
        params: Shape parameters drawn from the rng (JSON-ready), written to ``meta.json``.
    """

    robot: Robot
    semantics: dict[str, tuple[str, str]]
    parts: list[PartSpec]
    params: dict = field(default_factory=dict)


GeneratorFn = Callable[[np.random.Generator, str], ObjectModel]
GENERATORS: dict[str, GeneratorFn] = {}
#: The structural families of each category's generator, in a fixed order.
FAMILIES: dict[str, tuple[str, ...]] = {}


def register_generator(category: str, families: tuple[str, ...]) -> Callable[[GeneratorFn], GeneratorFn]:
    """Register ``fn`` as the generator of ``category`` (a name in ``categories.yaml``), able to
    build each of ``families`` (at least one; names unique within the category)."""
    if not families or len(set(families)) != len(families):
        raise ValueError(f"{category}: expected distinct family names, got {families}")

    def deco(fn: GeneratorFn) -> GeneratorFn:
        if category in GENERATORS:
            raise ValueError(f"generator for {category!r} registered twice")
        GENERATORS[category] = fn
        FAMILIES[category] = tuple(families)
        return fn

    return deco


# -- colours -------------------------------------------------------------------------------------
PALETTES: dict[str, list[tuple[float, float, float]]] = {
    "wood": [(0.55, 0.37, 0.22), (0.68, 0.5, 0.32), (0.42, 0.28, 0.17), (0.8, 0.66, 0.48), (0.33, 0.22, 0.15)],
    "appliance": [(0.92, 0.92, 0.9), (0.8, 0.81, 0.83), (0.25, 0.25, 0.27), (0.62, 0.64, 0.66), (0.85, 0.8, 0.72)],
    "metal": [(0.7, 0.71, 0.73), (0.55, 0.56, 0.58), (0.82, 0.82, 0.8), (0.4, 0.41, 0.43)],
    "dark": [(0.12, 0.12, 0.13), (0.2, 0.2, 0.22), (0.28, 0.27, 0.3), (0.15, 0.17, 0.2)],
    "bright": [(0.82, 0.18, 0.16), (0.16, 0.42, 0.78), (0.2, 0.62, 0.3), (0.95, 0.72, 0.15), (0.55, 0.25, 0.65), (0.95, 0.5, 0.15), (0.1, 0.6, 0.65)],
    "plastic": [(0.9, 0.9, 0.9), (0.15, 0.15, 0.16), (0.6, 0.62, 0.65), (0.3, 0.45, 0.7), (0.75, 0.2, 0.2), (0.85, 0.85, 0.75)],
    "ceramic": [(0.96, 0.96, 0.95), (0.9, 0.9, 0.86), (0.85, 0.88, 0.9)],
}


def color(rng: np.random.Generator, palette: str, jitter: float = 0.04) -> RGBA:
    """A colour from ``palette``, slightly jittered."""
    base = np.asarray(PALETTES[palette][int(rng.integers(len(PALETTES[palette])))])
    c = np.clip(base + rng.uniform(-jitter, jitter, 3), 0.0, 1.0)
    return (round(float(c[0]), 3), round(float(c[1]), 3), round(float(c[2]), 3), 1.0)


def contrast(c: RGBA, amount: float = 0.35) -> RGBA:
    """A colour that stands out from ``c`` (darker if light, lighter if dark)."""
    lum = 0.3 * c[0] + 0.59 * c[1] + 0.11 * c[2]
    k = -amount if lum > 0.5 else amount
    return tuple(round(float(np.clip(v + k, 0, 1)), 3) for v in c[:3]) + (1.0,)  # type: ignore[return-value]


def u(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A rounded uniform draw (rounding keeps meta.json short and the bytes stable)."""
    return round(float(rng.uniform(lo, hi)), 4)


def choice(rng: np.random.Generator, options):
    """One of ``options`` (any sequence)."""
    return options[int(rng.integers(len(options)))]


# -- handles -------------------------------------------------------------------------------------
def front_handle(
    kind: str,
    center: tuple[float, float, float],
    *,
    along: str,
    length: float,
    rgba: RGBA,
    face: str = "-x",
    size: float = 0.03,
) -> list[Shape]:
    """A handle on a surface whose outward normal is ``face`` (``-x`` front or ``+z`` top).

    ``center`` is the point on the surface; ``kind`` is ``bar`` (a grip on two standoffs),
    ``knob`` (a short cylinder with a cap), ``recess`` or ``none`` (no shapes). The visuals are named
    ``handle``.
    """
    cx, cy, cz = center
    if kind in ("none", "recess"):
        return []
    if face == "-x":
        n = np.array([-1.0, 0, 0])
    elif face == "+z":
        n = np.array([0, 0, 1.0])
    else:
        raise ValueError(face)
    c = np.array(center)
    shapes: list[Shape] = []
    if kind == "knob":
        r = size * 0.9
        stem = size * 1.2
        p = c + n * (stem / 2)
        axis = "x" if face == "-x" else "z"
        shapes.append(cylinder(r * 0.45, stem, tuple(p), axis=axis, name="handle", rgba=rgba))
        p2 = c + n * (stem + r * 0.4)
        shapes.append(cylinder(r, r * 0.8, tuple(p2), axis=axis, name="handle", rgba=rgba))
        return shapes
    # bar: two standoffs and a grip
    off = size * 1.6
    d = {"y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0]), "x": np.array([1.0, 0, 0])}[along]
    half = length / 2 - size / 2
    st = [size * 0.8] * 3
    for sgn in (-1, 1):
        p = c + d * sgn * half + n * (off / 2)
        sz = np.array(st)
        sz[np.argmax(np.abs(n))] = off
        shapes.append(box(tuple(sz), tuple(p), name="handle", rgba=rgba))
    grip = np.full(3, size)
    grip[np.argmax(np.abs(d))] = length
    shapes.append(box(tuple(grip), tuple(c + n * (off + size / 2)), name="handle", rgba=rgba))
    _ = cx, cy, cz
    return shapes


# -- assembly ------------------------------------------------------------------------------------
class Assembly:
    """Builds an :class:`ObjectModel`: a body link and movable parts attached to it."""

    def __init__(self, name: str):
        self.robot = Robot(name)
        self.robot.add_link("base")
        self.semantics: dict[str, tuple[str, str]] = {}
        self.parts: list[PartSpec] = []
        self._n = 0

    def _next(self) -> tuple[str, str]:
        name = f"link_{self._n}"
        jname = f"joint_{self._n}"
        self._n += 1
        return name, jname

    def body(self, shapes: list[Shape], semantic: str = "body") -> str:
        """The static body, fixed to ``base``."""
        name, jname = self._next()
        self.robot.add_link(name, *shapes)
        self.robot.add_joint(Joint(jname, "fixed", "base", name))
        self.semantics[name] = ("static", semantic)
        return name

    def static(self, parent: str, shapes: list[Shape], semantic: str, xyz=(0.0, 0.0, 0.0)) -> str:
        """A static link fixed to ``parent``."""
        name, jname = self._next()
        self.robot.add_link(name, *shapes)
        self.robot.add_joint(Joint(jname, "fixed", parent, name, tuple(float(v) for v in xyz)))
        self.semantics[name] = ("static", semantic)
        return name

    def part(
        self,
        parent: str,
        shapes: list[Shape],
        *,
        semantic: str,
        joint_type: str,
        xyz: tuple[float, float, float],
        axis: tuple[float, float, float],
        upper: float,
        lower: float = 0.0,
        rpy: tuple[float, float, float] = (0.0, 0.0, 0.0),
        position: str | None = None,
        friction: float = 0.0,
    ) -> str:
        """A movable part; ``shapes`` are in the joint frame (origin ``xyz`` in ``parent``)."""
        if not upper > lower:
            raise ValueError(f"{semantic}: expected upper > lower, got {lower}, {upper}")
        name, jname = self._next()
        self.robot.add_link(name, *shapes)
        self.robot.add_joint(
            Joint(
                jname,
                joint_type,
                parent,
                name,
                tuple(float(v) for v in xyz),
                tuple(float(v) for v in rpy),
                tuple(float(v) for v in axis),
                round(float(lower), 5),
                round(float(upper), 5),
                friction=friction,
            )
        )
        kind = "slider" if joint_type == "prismatic" else "hinge"
        self.semantics[name] = (kind, semantic)
        self.parts.append(PartSpec(name, jname, semantic, position))
        return name

    def build(self, params: dict) -> ObjectModel:
        return ObjectModel(self.robot, self.semantics, self.parts, params)


def finalize(model: ObjectModel) -> ObjectModel:
    """Centre the closed-state bbox at the origin; rescale if its diagonal left ``DIAG_RANGE``."""
    robot = model.robot
    lo, hi = robot.aabb()
    diag = float(np.linalg.norm(hi - lo))
    if not math.isfinite(diag) or diag <= 0:
        raise ValueError("empty model")
    s = 1.0
    if diag < DIAG_RANGE[0]:
        s = DIAG_RANGE[0] / diag
    elif diag > DIAG_RANGE[1]:
        s = DIAG_RANGE[1] / diag
    if s != 1.0:
        robot = robot.scaled(s)
        lo, hi = robot.aabb()
    robot = robot.translated(-(lo + hi) / 2)
    params = dict(model.params)
    params["rescale"] = round(s, 6)
    return ObjectModel(robot, model.semantics, model.parts, params)


# -- common pieces -------------------------------------------------------------------------------
def hollow_box(
    D: float, W: float, H: float, t: float, rgba: RGBA, *, open_face: str = "-x", z0: float = 0.0, name: str = "body"
) -> list[Shape]:
    """A box shell (x in [-D/2, D/2], y in [-W/2, W/2], z in [z0, z0+H]) with one face open."""
    shapes = []
    zc = z0 + H / 2
    faces = {
        "+x": ((t, W, H), (D / 2 - t / 2, 0, zc)),
        "-x": ((t, W, H), (-D / 2 + t / 2, 0, zc)),
        "+y": ((D, t, H), (0, W / 2 - t / 2, zc)),
        "-y": ((D, t, H), (0, -W / 2 + t / 2, zc)),
        "+z": ((D, W, t), (0, 0, z0 + H - t / 2)),
        "-z": ((D, W, t), (0, 0, z0 + t / 2)),
    }
    for f, (size, xyz) in faces.items():
        if f == open_face:
            continue
        # trim side walls so that shells do not double up on edges (cosmetic only)
        shapes.append(box(size, xyz, name=name, rgba=rgba))
    return shapes


def drawer_shapes(
    w: float,
    h: float,
    d: float,
    t: float,
    front_rgba: RGBA,
    box_rgba: RGBA,
    handle: str,
    handle_rgba: RGBA,
    inner_w: float | None = None,
    inner_h: float | None = None,
) -> list[Shape]:
    """A drawer in its joint frame: the back face of its front panel at x=0, centred in y and z.

    The front panel (``w`` x ``h``, thickness ``t``) lies in x in [-t, 0]; the tray
    (``inner_w`` x ``inner_h``) goes into +x for depth ``d``.
    """
    wt = max(0.012, t * 0.6)
    inner_w = inner_w if inner_w is not None else w - 2 * 0.02
    inner_h = inner_h if inner_h is not None else h * 0.8
    shapes = [
        box((t, w, h), (-t / 2, 0, 0), name="drawer_front", rgba=front_rgba),
        box((d, inner_w, wt), (d / 2, 0, -inner_h / 2 + wt / 2), name="drawer_box", rgba=box_rgba),
        box((d, wt, inner_h), (d / 2, inner_w / 2 - wt / 2, 0), name="drawer_box", rgba=box_rgba),
        box((d, wt, inner_h), (d / 2, -inner_w / 2 + wt / 2, 0), name="drawer_box", rgba=box_rgba),
        box((wt, inner_w, inner_h), (d - wt / 2, 0, 0), name="drawer_box", rgba=box_rgba),
    ]
    hl = min(w * 0.5, 0.3)
    shapes += front_handle(handle, (-t, 0, h * 0.12 if h > 0.25 else 0.0), along="y", length=hl, rgba=handle_rgba)
    return shapes


def side_door(
    a: Assembly,
    parent: str,
    *,
    x_front: float,
    y0: float,
    y1: float,
    z0: float,
    z1: float,
    t: float,
    hinge: str,
    rgba: RGBA,
    handle: str,
    handle_rgba: RGBA,
    upper: float,
    semantic: str = "door",
    position: str | None = None,
    extra: list[Shape] | None = None,
) -> str:
    """A side-hinged door covering y in [y0, y1], z in [z0, z1], its back face at ``x_front``.

    ``hinge`` is ``left`` (+y edge, as seen from the front camera) or ``right`` (-y edge). The
    hinge axis is the door's front outer edge, so the door swings out toward -x.
    """
    W, H = y1 - y0, z1 - z0
    xh = x_front - t  # the hinge line lies on the door's front face
    zc = (z0 + z1) / 2
    if hinge == "left":
        yh, axis, sgn = y1, (0.0, 0.0, -1.0), -1.0
    else:
        yh, axis, sgn = y0, (0.0, 0.0, 1.0), 1.0
    # shapes in the joint frame (origin on the hinge line at mid height)
    shapes = [box((t, W, H), (t / 2, sgn * W / 2, 0), name="door", rgba=rgba)]
    hy = sgn * (W - min(0.06, W * 0.12))
    hl = min(H * 0.45, 0.35)
    shapes += front_handle(handle, (0, hy, 0), along="z", length=hl, rgba=handle_rgba)
    if extra:
        shapes += extra
    return a.part(
        parent,
        shapes,
        semantic=semantic,
        joint_type="revolute",
        xyz=(xh, yh, zc),
        axis=axis,
        upper=upper,
        position=position,
    )


def lid_on_top(
    a: Assembly,
    parent: str,
    *,
    x0: float,
    x1: float,
    W: float,
    z: float,
    t: float,
    rgba: RGBA,
    upper: float,
    semantic: str = "lid",
    handle: str = "none",
    handle_rgba: RGBA | None = None,
    shape: str = "box",
    position: str | None = None,
    y_c: float = 0.0,
) -> str:
    """A lid lying on a horizontal surface at height ``z`` over x in [x0, x1], hinged at its back
    edge (x1, the +x side); it opens by lifting its front edge (axis +y)."""
    L = x1 - x0
    zb = z + GAP
    if shape == "cylinder":
        r = min(L, W) / 2
        shapes = [cylinder(r, t, (-L / 2, 0, t / 2), name=semantic, rgba=rgba)]
    else:
        shapes = [box((L, W, t), (-L / 2, 0, t / 2), name=semantic, rgba=rgba)]
    if handle != "none":
        hr = handle_rgba or contrast(rgba)
        # a tab on the front edge (graspable from the front and from above)
        shapes.append(box((0.05, min(0.2, W * 0.4), t * 0.8 + 0.01), (-L - 0.025, 0, t / 2), name="handle", rgba=hr))
    return a.part(
        parent,
        shapes,
        semantic=semantic,
        joint_type="revolute",
        xyz=(x1, y_c, zb),
        axis=(0.0, 1.0, 0.0),
        upper=upper,
        position=position,
    )


def vertical_labels(n: int) -> list[str | None]:
    """Position words for ``n`` parts stacked top to bottom (``None`` for a single part)."""
    table = {
        1: [None],
        2: ["top", "bottom"],
        3: ["top", "middle", "bottom"],
        4: ["top", "second", "third", "bottom"],
        5: ["top", "second", "middle", "fourth", "bottom"],
        6: ["top", "second", "third", "fourth", "fifth", "bottom"],
    }
    return list(table[n])


def horizontal_labels(n: int) -> list[str | None]:
    """Position words for ``n`` parts from the camera's left (+y) to its right (-y)."""
    table = {
        1: [None],
        2: ["left", "right"],
        3: ["left", "middle", "right"],
        4: ["leftmost", "inner left", "inner right", "rightmost"],
        5: ["leftmost", "inner left", "centre", "inner right", "rightmost"],
    }
    return list(table[n])


def shifted(shapes: list[Shape], dx: float = 0.0, dy: float = 0.0, dz: float = 0.0) -> list[Shape]:
    """The shapes moved by (dx, dy, dz)."""
    from dataclasses import replace

    return [replace(s, xyz=(s.xyz[0] + dx, s.xyz[1] + dy, s.xyz[2] + dz)) for s in shapes]
