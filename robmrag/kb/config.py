"""The ``kb`` and ``encoders`` sections of ``params.yaml`` as frozen, validated dataclasses.

``kb`` sizes the multi-source knowledge base (simulation records per seen category, the embedded
robotic and Internet *stand-ins*, an optional folder of real external cases) and its storage.
``encoders`` names the text / global-image / dense encoders (registry names of
:mod:`robmrag.encoders` plus their settings); the KB stage stores their features so that queries
never re-encode the KB, and records the settings in ``features.json`` so that a later mismatch
with ``params.yaml`` is detected (:func:`robmrag.kb.features.check_encoders`).

Invalid values raise :class:`robmrag.errors.ConfigError` naming the dotted key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from robmrag.errors import ConfigError

#: Sources of imported real cases (the stand-ins' sources are these plus ``-standin``).
EXTERNAL_SOURCES = ("robotic", "internet")


def _categories(key: str, names: tuple[str, ...], seen_only: bool = False) -> None:
    from robmrag.assets import get_category
    from robmrag.errors import AssetError

    if len(set(names)) != len(names):
        raise ConfigError(key, "distinct category names", got=list(names))
    for n in names:
        try:
            cat = get_category(n)
        except AssetError as e:
            raise ConfigError(key, str(e), got=n) from None
        if seen_only and cat.split != "seen":
            raise ConfigError(
                key,
                "seen categories only (the simulation source uses train instances of seen "
                "categories; unseen ones have test instances only)",
                got=n,
            )


def _int_at_least(key: str, v: Any, minimum: int) -> None:
    if not isinstance(v, int) or isinstance(v, bool) or v < minimum:
        raise ConfigError(key, f"an integer >= {minimum}", got=v)


@dataclass(frozen=True)
class KBConfig:
    """The multi-source manipulation knowledge base (``kb`` stage).

    Attributes:
        sim_records_per_category: Successful simulated pulls kept per seen category (paper
            scale: about 1000, i.e. about 20,000 in all).
        sim_categories: Seen categories of the simulation source; empty means all 20 seen ones.
        max_candidates_per_record: Candidate episodes drawn per wanted record before a group
            (source, category) gives up; each gets ``episodes.max_trials`` oracle pulls.
        standin_records_per_category: 2D-only records per category of each stand-in source.
        standin_instances_per_category: New procedural instances (ids ``ext-...``, generated
            into the KB folder, never library instances) per stand-in category.
        robotic_standin_categories: Categories of the embedded *robotic-data stand-in* (a
            HOI4D-like, 2D-only source rendered in another style: warm dim light, low camera).
        internet_standin_categories: Categories of the embedded *Internet-data stand-in*
            (animation-like: flat colours, pastel background, high camera, arrow sketches).
        standin_min_arrow_ratio: A stand-in's pull direction must keep at least this fraction
            of its length when projected into the image (an arrow pointing at the camera cannot
            be drawn); lower ratios reject the candidate.
        external_dir: A folder of real external cases to import (one JSON per case; format in
            :mod:`robmrag.kb.external`), or ``None``.
        external_source: Source of an imported case whose JSON does not say
            (``robotic`` or ``internet``).
        depth_dtype: dtype of the stored sim depth maps (``float16``: about 4 mm steps at 5 m,
            finer than a pixel's footprint; ``float32`` for exact values).
        dense_dtype: dtype of the stored dense feature maps (``float16`` halves their size).
        feature_size: Images are squashed to ``(feature_size, feature_size)`` before dense
            encoding when their size differs (real external images), so that every record's
            dense map has the same grid as a 336x336 observation's.
        feature_batch: Images per encoder call while computing features.
        browser_per_source: Records per source shown in the KB browser figure.
        twin_threshold: The kb stage fails when a test instance has a KB instance of its category
            closer than this by shape-parameter distance (:mod:`robmrag.assets.similarity`: the
            mean over named parameters of their normalised difference; 0.1 means they differ by
            a tenth of their range on average): a near-twin, not only a byte-identical one. A
            discrete parameter that differs counts 1, so an instance under 0.1 can still differ in
            one discrete value (a handle kind, a layout) when its category names more than ten
            parameters.
        dir: The KB's folder: the kb stage writes it, every evaluation reads it (``null``:
            ``<data_dir>/kb``). A KB built once can serve runs of other asset libraries.
    """

    sim_records_per_category: int = 12
    sim_categories: tuple[str, ...] = ()
    max_candidates_per_record: int = 4
    standin_records_per_category: int = 3
    standin_instances_per_category: int = 2
    robotic_standin_categories: tuple[str, ...] = (
        "Laptop", "StorageFurniture", "Safe", "Kettle", "Scissors", "WashingMachine")
    internet_standin_categories: tuple[str, ...] = (
        "Toilet", "Faucet", "Oven", "Table", "Refrigerator", "Microwave")
    standin_min_arrow_ratio: float = 0.15
    external_dir: str | None = None
    external_source: str = "internet"
    depth_dtype: str = "float16"
    dense_dtype: str = "float16"
    feature_size: int = 336
    feature_batch: int = 16
    browser_per_source: int = 6
    twin_threshold: float = 0.1
    dir: str | None = None

    def __post_init__(self) -> None:
        t = self.twin_threshold
        if isinstance(t, bool) or not isinstance(t, int | float) or not 0.0 <= t < 1.0:
            raise ConfigError("kb.twin_threshold", "a number in [0, 1)", got=t)
        _int_at_least("kb.sim_records_per_category", self.sim_records_per_category, 1)
        _int_at_least("kb.max_candidates_per_record", self.max_candidates_per_record, 1)
        _int_at_least("kb.standin_records_per_category", self.standin_records_per_category, 0)
        _int_at_least("kb.standin_instances_per_category", self.standin_instances_per_category, 1)
        _int_at_least("kb.feature_size", self.feature_size, 32)
        _int_at_least("kb.feature_batch", self.feature_batch, 1)
        _int_at_least("kb.browser_per_source", self.browser_per_source, 1)
        _categories("kb.sim_categories", tuple(self.sim_categories), seen_only=True)
        _categories("kb.robotic_standin_categories", tuple(self.robotic_standin_categories))
        _categories("kb.internet_standin_categories", tuple(self.internet_standin_categories))
        r = self.standin_min_arrow_ratio
        if isinstance(r, bool) or not isinstance(r, int | float) or not 0.0 <= r < 1.0:
            raise ConfigError("kb.standin_min_arrow_ratio", "a number in [0, 1)", got=r)
        if self.external_source not in EXTERNAL_SOURCES:
            raise ConfigError("kb.external_source", f"one of {list(EXTERNAL_SOURCES)}",
                              got=self.external_source)
        for key in ("depth_dtype", "dense_dtype"):
            if getattr(self, key) not in ("float16", "float32"):
                raise ConfigError(f"kb.{key}", "'float16' or 'float32'", got=getattr(self, key))

    def seen_sim_categories(self) -> list[str]:
        """The simulation source's categories, in the RobMRAG order."""
        from robmrag.assets import category_names

        want = set(self.sim_categories)
        return [c for c in category_names("seen") if not want or c in want]


def _encoder_section(kind: str, value: Any) -> dict:
    from robmrag.encoders import list_encoders

    if not isinstance(value, dict):
        raise ConfigError(f"encoders.{kind}", "a mapping with 'name' and the encoder's settings",
                          got=value)
    name = value.get("name")
    known = list_encoders(kind)  # type: ignore[arg-type]
    if name not in known:
        raise ConfigError(f"encoders.{kind}.name", f"one of {known}", got=name)
    from robmrag.encoders import accepted_kwargs

    accepted = accepted_kwargs(kind, name)  # type: ignore[arg-type]
    unknown = sorted(set(value) - {"name"} - set(accepted))
    if unknown:
        raise ConfigError(f"encoders.{kind}.{unknown[0]}",
                          f"a setting of {name!r} among {sorted(accepted)}", got=value[unknown[0]])
    return dict(value)


@dataclass(frozen=True)
class EncodersConfig:
    """The encoders retrieval uses (and whose KB features the ``kb`` stage stores).

    Each field is a mapping ``{name: <registry name>, <setting>: <value>, ...}`` handed to
    :func:`robmrag.encoders.build_from_config`; names and settings are checked against the
    registry here (without loading any weights).

    Attributes:
        text: Dense text encoder (instruction and object-name embeddings; the paper's
            "pre-trained language encoder"; embedded default ``minilm``).
        image: Global image encoder of the visual filter (the paper's CLIP; embedded default
            ``efficientnet-lite0``, a stand-in).
        dense: Dense per-pixel encoder of the Instance Matching Distance (embedded default
            ``efficientnet-lite0``).
    """

    text: dict = field(default_factory=lambda: {"name": "minilm"})
    image: dict = field(default_factory=lambda: {"name": "efficientnet-lite0"})
    dense: dict = field(default_factory=lambda: {"name": "efficientnet-lite0"})

    def __post_init__(self) -> None:
        for kind in ("text", "image", "dense"):
            object.__setattr__(self, kind, _encoder_section(kind, getattr(self, kind)))

    def as_dict(self) -> dict[str, dict]:
        """``{kind: settings}``, as recorded in ``features.json``."""
        return {k: dict(getattr(self, k)) for k in ("text", "image", "dense")}
