"""What every asset looks like to the rest of the package, procedural or PartNet-Mobility.

An asset is a folder in the PartNet-Mobility layout:

- ``mobility.urdf``: the articulated object (root link fixed, one movable link per 1-DoF joint);
- ``meta.json``: at least ``{"model_cat": <category>}``; the procedural generator adds
  ``"generator": "robmrag-procedural"``, ``"instance_id"``, ``"seed"`` and its shape parameters;
- ``semantics.txt``: one line per link, ``<link_name> <hinge|slider|free|static> <semantic>``,
  as PartNet-Mobility writes it.

:func:`robmrag.assets.load_asset` turns such a folder into an :class:`AssetInfo`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

JointType = Literal["revolute", "prismatic"]
AssetSource = Literal["procedural", "partnet-mobility"]


@dataclass(frozen=True)
class MovablePart:
    """A movable link and the 1-DoF joint that moves it.

    Attributes:
        link_name: The URDF child link of the joint.
        joint_name: The URDF joint.
        joint_type: ``revolute`` (angle, rad) or ``prismatic`` (length, m, in URDF units).
        semantic: What the part is, e.g. ``drawer``, ``door``, ``lid``, ``button``.
        lower: Lower joint limit (infinite limits are clipped to +-10, as the released code does).
        upper: Upper joint limit.
        friction: Coulomb friction of the joint at scale 1 in joint units (N or N*m), from the
            URDF's ``<dynamics friction>``; ``None`` where the URDF gives none.
        mass: Mass of the part at scale 1 (kg), from ``meta.json``; ``None`` where not given.
        drag: Viscous drag on the part (N per m/s), from ``meta.json``; ``None`` where not given.
        lever: Distance from a hinge's axis to the part's far edge at scale 1 (URDF units), from
            ``meta.json``; ``None`` where not given.
    """

    link_name: str
    joint_name: str
    joint_type: JointType
    semantic: str
    lower: float
    upper: float
    friction: float | None = None
    mass: float | None = None
    drag: float | None = None
    lever: float | None = None

    @property
    def range(self) -> float:
        """``upper - lower``."""
        return self.upper - self.lower


@dataclass(frozen=True)
class AssetInfo:
    """One articulated object instance.

    Attributes:
        category: Category name from ``robmrag/data/categories.yaml``.
        instance_id: Unique within the category (the PartNet-Mobility id for real assets).
        root: The asset folder.
        urdf_path: ``root / "mobility.urdf"``.
        parts: The movable parts, in URDF joint order.
        source: ``procedural`` or ``partnet-mobility``.
        bbox_diagonal: Diagonal of the axis-aligned bounding box of the object at its closed state
            and unit scale, in URDF units; the camera distance is scaled by it.
        meta: The rest of ``meta.json``.
    """

    category: str
    instance_id: str
    root: Path
    urdf_path: Path
    parts: tuple[MovablePart, ...]
    source: AssetSource
    bbox_diagonal: float
    meta: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def key(self) -> str:
        """``<Category>/<instance_id>``: unique over the whole library."""
        return f"{self.category}/{self.instance_id}"

    @property
    def family(self) -> str:
        """The structural family of a procedural instance (``meta.json``); ``""`` otherwise."""
        return str(self.meta.get("family", ""))

    def part(self, link_name: str) -> MovablePart:
        """The movable part whose link is ``link_name`` (``KeyError`` if it is not movable)."""
        for p in self.parts:
            if p.link_name == link_name:
                return p
        raise KeyError(f"{self.key}: link {link_name!r} is not a movable part")
