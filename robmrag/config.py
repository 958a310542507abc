"""``params.yaml`` as frozen dataclasses: one per section, validated, with clear errors.

Every section of ``params.yaml`` maps onto one frozen dataclass (each field documented in its
class). Unknown sections and keys, wrong types and out-of-range values raise
:class:`robmrag.errors.ConfigError` naming the file, the dotted key and what was expected.
Stages read whole sections (``STAGE_SECTIONS``); DVC tracks them the same way in ``dvc.yaml``.

A *profile* (``small``, ``paper``, ``tiny``) is nothing but a set of values: ``profiles/*.yaml``
hold complete alternatives to ``params.yaml``; no code branches on the profile's name.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from robmrag.errors import ConfigError

#: The project's committed reports folder (``base.reports_dir`` of the ``data`` folder).
PROJECT_REPORTS = "reports"


@dataclass(frozen=True)
class BaseConfig:
    """Settings every stage shares.

    Attributes:
        profile: A label for reports only (``small``, ``paper``, ``tiny``); never branched on.
        seed: Master seed; every stage derives its own seeds from it.
        workers: Worker processes for simulation-heavy stages (long-lived, one renderer each).
        data_dir: Where stages write their data (relative to the project root).
        backend: Where the workers run: ``process`` (a local process pool) or ``ray`` (Ray
            actors; the optional ``ray`` extra). Results are the same either way
            (:mod:`robmrag.parallel`).
        ray_address: The Ray cluster to join (``auto``, ``ray://host:10001``), or ``null`` for a
            local Ray instance started per pool; read only with ``backend: ray``.
        train_seeds: Every trained setting (pretraining, LoRA fine-tuning and what evaluates
            them) runs once per seed; reports give the mean and the spread over the seeds
            (:mod:`robmrag.generate.checkpoints`). At least 3 for a reported number.
        train_threads: Torch threads of training. Training is deterministic for a given seed and
            thread count (deterministic algorithms, seeded data order); another count, machine
            or a GPU may change the bits, hence the seeds.
        task_timeout_s: A simulation task (a test-set or KB trial, an evaluation episode) that
            runs longer than this ends its worker and is retried once, then recorded as
            ``timeout`` (:mod:`robmrag.parallel`). 120 s is about 80 times a median episode on
            2 cores and well above a fresh worker's first picture (up to about 20 s on lavapipe).
        task_retries: A task whose worker process dies is retried this many times on a fresh
            worker, then recorded as ``crashed`` with the worker's exit code or signal.
        reference_cache: Keep RobMRAG's retrieved, refined reference of every observation in
            ``<data_dir>/cache/references`` and reuse it across training seeds, settings and
            ablation items that share the retrieval and refinement settings (content-addressed:
            the rows are the same either way; :mod:`robmrag.evaluate.reference_cache`).
        reports_dir: Where stages write their metrics, tables, figures and executed notebooks
            (:attr:`reports`). ``null``: ``reports`` with ``data_dir: data`` (the project's
            committed reports), else ``<data_dir>/reports``, so a run with another data folder
            never overwrites them; naming ``reports`` with another ``data_dir`` is an error.
    """

    profile: str = "small"
    seed: int = 0
    workers: int = 2
    data_dir: str = "data"
    backend: str = "process"
    ray_address: str | None = None
    train_seeds: tuple[int, ...] = (0, 1, 2)
    train_threads: int = 2
    task_timeout_s: float = 120.0
    task_retries: int = 2
    reference_cache: bool = True
    reports_dir: str | None = None

    @property
    def reports(self) -> Path:
        """The reports folder of this run (:attr:`reports_dir` resolved)."""
        if self.reports_dir is not None:
            return Path(self.reports_dir)
        data = Path(self.data_dir)
        return Path(PROJECT_REPORTS) if data == Path("data") else data / "reports"

    def __post_init__(self) -> None:
        if (self.reports_dir is not None and Path(self.reports_dir) == Path(PROJECT_REPORTS)
                and Path(self.data_dir) != Path("data")):
            raise ConfigError("base.reports_dir", f"a folder of this run's own when base.data_dir "
                              f"is not 'data' (null gives {Path(self.data_dir) / 'reports'}), so "
                              "that it does not overwrite the project's committed reports",
                              got=self.reports_dir)
        if self.workers < 1:
            raise ConfigError("base.workers", "an integer >= 1", got=self.workers)
        seeds = self.train_seeds
        if (not seeds or len(set(seeds)) != len(seeds)
                or any(isinstance(x, bool) or not isinstance(x, int) or x < 0 for x in seeds)):
            raise ConfigError("base.train_seeds", "a non-empty list of distinct integers >= 0",
                              got=seeds)
        if isinstance(self.train_threads, bool) or not isinstance(self.train_threads, int) \
                or self.train_threads < 1:
            raise ConfigError("base.train_threads", "an integer >= 1", got=self.train_threads)
        if not (isinstance(self.task_timeout_s, int | float) and self.task_timeout_s > 0):
            raise ConfigError("base.task_timeout_s", "a number of seconds > 0",
                              got=self.task_timeout_s)
        if isinstance(self.task_retries, bool) or not isinstance(self.task_retries, int) \
                or self.task_retries < 0:
            raise ConfigError("base.task_retries", "an integer >= 0", got=self.task_retries)
        if self.backend not in ("process", "ray"):
            raise ConfigError("base.backend", "one of process, ray", got=self.backend)


@dataclass(frozen=True)
class AssetsConfig:
    """The articulated objects (``assets`` stage).

    Attributes:
        source: ``procedural`` (generated here for all 30 categories) or ``partnet-mobility``
            (real PartNet-Mobility folders under ``partnet_root``).
        partnet_root: Folder holding PartNet-Mobility model folders (``<id>/mobility.urdf``).
        instances_per_category: Procedural instances generated per category.
        train_fraction: Fraction of a seen category's instances used for training (the KB and
            fine-tuning); the rest, and every instance of an unseen category, are test.
        split: How train and test instances differ (:mod:`robmrag.assets.library`): ``disjoint``
            holds whole structural families out of training (no test instance has a KB instance
            of its family); ``fraction`` is the released shuffle of instances. Procedural only.
        categories: Restrict the library to these categories (empty: all 30). Only for quick
            profiles (the smoke test's); every report states the categories it covers.
    """

    source: str = "procedural"
    partnet_root: str | None = None
    instances_per_category: int = 10
    train_fraction: float = 0.8
    split: str = "disjoint"
    categories: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        from robmrag.assets.categories import category_names

        unknown = [c for c in self.categories if c not in category_names()]
        if unknown:
            raise ConfigError("assets.categories", f"names among {category_names()}",
                              got=unknown)
        if self.source not in ("procedural", "partnet-mobility"):
            raise ConfigError("assets.source", "'procedural' or 'partnet-mobility'", got=self.source)
        if self.source == "partnet-mobility" and not self.partnet_root:
            raise ConfigError("assets.partnet_root", "a folder when source is partnet-mobility")
        if self.instances_per_category < 1:
            raise ConfigError("assets.instances_per_category", "an integer >= 1",
                              got=self.instances_per_category)
        if not 0.0 < self.train_fraction < 1.0:
            raise ConfigError("assets.train_fraction", "a number in (0, 1)", got=self.train_fraction)
        from robmrag.assets.library import SPLITS

        if self.split not in SPLITS:
            raise ConfigError("assets.split", f"one of {list(SPLITS)}", got=self.split)


@dataclass(frozen=True)
class TestsetConfig:
    """The frozen test episodes (``testset`` stage).

    Attributes:
        episodes_per_category: Accepted episodes wanted per category (the released set has 50+).
        max_candidates_per_episode: Candidate episodes drawn per wanted episode before giving
            up on a category (each gets ``episodes.max_trials`` oracle pulls); the acceptance rate
            is reported per category.
            The acceptance test itself is the ``episodes`` section's (``accept_*``).
        dir: The test set's folder: the testset stage writes it, every evaluation reads it
            (``null``: ``<data_dir>/testset``).
    """

    episodes_per_category: int = 8
    max_candidates_per_episode: int = 6
    dir: str | None = None

    def __post_init__(self) -> None:
        if self.episodes_per_category < 1:
            raise ConfigError("testset.episodes_per_category", "an integer >= 1",
                              got=self.episodes_per_category)
        if self.max_candidates_per_episode < 1:
            raise ConfigError("testset.max_candidates_per_episode", "an integer >= 1",
                              got=self.max_candidates_per_episode)


def _section_types() -> dict[str, type]:
    from robmrag.evaluate.ablate_config import AblateConfig
    from robmrag.evaluate.config import BaselinesConfig, EvaluateConfig
    from robmrag.generate.config import FinetuneConfig, GeneratorConfig, PretrainConfig
    from robmrag.kb.config import EncodersConfig, KBConfig
    from robmrag.refine.config import RefineConfig
    from robmrag.report.config import ReportConfig
    from robmrag.retrieval.config import RetrievalConfig
    from robmrag.serve.config import ServeConfig
    from robmrag.sim.config import CameraConfig, EpisodeSamplingConfig, RolloutConfig, SceneConfig

    return {
        "base": BaseConfig,
        "assets": AssetsConfig,
        "scene": SceneConfig,
        "camera": CameraConfig,
        "episodes": EpisodeSamplingConfig,
        "rollout": RolloutConfig,
        "testset": TestsetConfig,
        "encoders": EncodersConfig,
        "kb": KBConfig,
        "retrieval": RetrievalConfig,
        "refine": RefineConfig,
        "generator": GeneratorConfig,
        "pretrain": PretrainConfig,
        "finetune": FinetuneConfig,
        "evaluate": EvaluateConfig,
        "baselines": BaselinesConfig,
        "ablate": AblateConfig,
        "report": ReportConfig,
        "serve": ServeConfig,
    }


SIM_SECTIONS = ["scene", "camera", "episodes", "rollout"]

#: The params.yaml sections each stage reads (and DVC tracks for it).
STAGE_SECTIONS: dict[str, list[str]] = {
    "assets": ["base", "assets", *SIM_SECTIONS],
    "testset": ["base", "assets", *SIM_SECTIONS, "testset"],
    "kb": ["base", "assets", *SIM_SECTIONS, "encoders", "kb"],
    "split": ["base", "assets", "encoders", "kb", "retrieval", "testset"],
    "pretrain": ["base", "generator", "pretrain"],
    "finetune": ["base", *SIM_SECTIONS, "encoders", "retrieval", "generator", "finetune"],
    "evaluate": ["base", *SIM_SECTIONS, "encoders", "retrieval", "refine", "generator",
                 "evaluate", "serve"],
    "learn": ["base", *SIM_SECTIONS, "baselines"],
    "baseline": ["base", *SIM_SECTIONS, "encoders", "retrieval", "refine", "generator",
                 "baselines", "serve"],
    "ablate": ["base", *SIM_SECTIONS, "encoders", "retrieval", "refine", "generator",
               "evaluate", "baselines", "ablate", "serve"],
    "report": ["base", "ablate", "baselines", "report"],
}


@dataclass(frozen=True)
class Params:
    """All of ``params.yaml``."""

    base: BaseConfig
    assets: AssetsConfig
    scene: Any
    camera: Any
    episodes: Any
    rollout: Any
    testset: TestsetConfig
    encoders: Any
    kb: Any
    retrieval: Any
    refine: Any
    generator: Any
    pretrain: Any
    finetune: Any
    evaluate: Any
    baselines: Any
    ablate: Any
    report: Any
    serve: Any


def _coerce(value: Any, tp: Any, key: str, file: str | None) -> Any:
    """Check ``value`` against the annotation ``tp`` (turning lists into tuples)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, key, file)
            except ConfigError as e:
                errors.append(e.expected)
        raise ConfigError(key, " or ".join(errors), got=value, file=file)
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(key, "one of " + ", ".join(map(repr, args)), got=value, file=file)
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(key, f"a list ({tp})", got=value, file=file)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]", file) for i, v in enumerate(value))
        if args and len(args) != len(value):
            raise ConfigError(key, f"a list of {len(args)} values", got=value, file=file)
        return tuple(_coerce(v, a, f"{key}[{i}]", file) for i, (a, v) in
                     enumerate(zip(args or [Any] * len(value), value, strict=True)))
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(key, "a mapping", got=value, file=file)
        return dict(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(key, "a number", got=value, file=file)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, "an integer", got=value, file=file)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, "true or false", got=value, file=file)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(key, "a string", got=value, file=file)
        return value
    return value


def build_section(name: str, cls: type, data: dict | None, file: str | None = None) -> Any:
    """Build the dataclass ``cls`` of section ``name`` from ``data``, rejecting unknown keys."""
    data = data or {}
    if not isinstance(data, dict):
        raise ConfigError(name, "a mapping of keys to values", got=data, file=file)
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - fields)
    if unknown:
        raise ConfigError(f"{name}.{unknown[0]}", f"one of the keys {sorted(fields)}",
                          got=data[unknown[0]], file=file)
    kwargs = {k: _coerce(v, hints[k], f"{name}.{k}", file) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError as e:
        if e.file is None:
            raise ConfigError(e.key, e.expected, got=e.got, file=file) from None
        raise


def params_from_dict(raw: dict, file: str | None = None) -> Params:
    """Validate a whole params mapping; sections that are absent take their defaults."""
    sections = _section_types()
    if not isinstance(raw, dict):
        raise ConfigError("<top level>", "a mapping of sections", got=type(raw).__name__, file=file)
    unknown = sorted(set(raw) - set(sections))
    if unknown:
        raise ConfigError(unknown[0], f"one of the sections {sorted(sections)}", file=file)
    built = {n: build_section(n, cls, raw.get(n), file) for n, cls in sections.items()}
    return Params(**built)


def kb_dir(P: Params) -> Path:
    """The KB's folder: ``kb.dir``, else ``<data_dir>/kb`` (the one place of this rule)."""
    return Path(P.kb.dir) if P.kb.dir else Path(P.base.data_dir) / "kb"


def testset_dir(P: Params) -> Path:
    """The test set's folder: ``testset.dir``, else ``<data_dir>/testset``."""
    return Path(P.testset.dir) if P.testset.dir else Path(P.base.data_dir) / "testset"


def load_params(path: str | Path = "params.yaml") -> tuple[dict, Params]:
    """Read and validate ``params.yaml``; return the raw mapping and the typed :class:`Params`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("<file>", f"a params file at {path}", file=str(path))
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError("<syntax>", f"valid YAML ({e})", file=str(path)) from None
    return raw, params_from_dict(raw, file=str(path))


def from_sections(**sections: dict) -> Params:
    """Build :class:`Params` from section dicts, as notebooks receive them from the runner."""
    return params_from_dict({k: v for k, v in sections.items() if v is not None})
