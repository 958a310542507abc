"""The method layer: a :class:`Method` protocol and the registry every evaluated method is in.

A method sees what a robot would (the observation: RGB, depth, camera, the instance mask; the
instruction) and returns a pose. Each entry of :data:`METHODS` has a name, a typed config (its
``options`` checked into a frozen dataclass, unknown keys rejected), what it stands in for, and a
builder; the evaluation looks methods up by :attr:`MethodSpec.method`. Adding a baseline is one
module with one ``@register_method`` and one params entry.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from robmrag.errors import ConfigError
from robmrag.sim.types import EpisodeSpec, Observation, PoseAction


class Method(Protocol):
    """What the evaluation runs: built once per worker, then ``predict`` per episode."""

    def predict(self, obs: Observation, episode: EpisodeSpec) -> tuple[PoseAction | None, dict]:
        """The pose for one observation (``None``: no usable action), and what the method did
        (fields of the episode's row; ``backends`` names what it used)."""
        ...

    def describe(self) -> dict[str, str]:
        """``method``, ``stands_in_for``, ``differs`` (how it differs from the original) and the
        backends it uses, for reports."""
        ...


@dataclass(frozen=True)
class MethodEntry:
    """One registered method.

    Attributes:
        name: Registry name (``MethodSpec.method``).
        build: ``build(P, spec, config) -> Method``.
        config: The typed config class of its ``options``.
        summary: One line: what it does.
        stands_in_for: The method of the paper's Table 1 (or the role) it stands for.
        differs: How it differs from that original.
        trained: Whether it needs trained weights (then it runs once per training seed).
        weights: ``weights(P, seed) -> [folders]`` it loads (fingerprinted), for a trained one.
        parts: ``parts(P, spec, only=None) -> {name: part}``: the neural parts it can run in
            an inference service (built in the service process; :mod:`robmrag.serve.method`),
            only those named in ``only`` where it is given (``serve.part_replicas`` puts parts
            in service processes of their own), or ``None`` (it always runs in its worker). A
            method with parts is built with ``build(P, spec, config, service=client)`` when
            ``serve.mode`` is ``service``.
        part_names: ``part_names(P, spec) -> names``: the parts ``parts`` builds for ``spec``
            (without building them), for a method with parts.
    """

    name: str
    build: Callable[[Any, Any, Any], Method]
    config: type
    summary: str
    stands_in_for: str
    differs: str
    trained: bool = False
    weights: Callable[[Any, int], list[Path]] | None = None
    parts: Callable[..., dict[str, Any]] | None = None
    part_names: Callable[[Any, Any], tuple[str, ...]] | None = None


METHODS: dict[str, MethodEntry] = {}


@dataclass(frozen=True)
class NoOptions:
    """A method without options."""


def register_method(name: str, *, config: type = NoOptions, summary: str, stands_in_for: str,
                    differs: str, trained: bool = False,
                    weights: Callable[[Any, int], list[Path]] | None = None,
                    parts: Callable[..., dict[str, Any]] | None = None,
                    part_names: Callable[[Any, Any], tuple[str, ...]] | None = None
                    ) -> Callable[[Callable], Callable]:
    """Register ``build(P, spec, config) -> Method`` as method ``name`` (``parts`` and
    ``part_names`` come together: :class:`MethodEntry`)."""
    if (parts is None) != (part_names is None):
        raise ValueError(f"method {name!r}: parts and part_names are given together")

    def deco(build: Callable) -> Callable:
        if name in METHODS:
            raise ValueError(f"method {name!r} registered twice")
        METHODS[name] = MethodEntry(name, build, config, summary, stands_in_for, differs,
                                    trained, weights, parts, part_names)
        return build

    return deco


def _load_all() -> None:
    """Import every module of :mod:`robmrag.methods` (each registers its entries): a new
    method is one new module there, nothing else to list."""
    import importlib
    import pkgutil

    import robmrag.methods as pkg

    for m in pkgutil.iter_modules(pkg.__path__):
        importlib.import_module(f"{pkg.__name__}.{m.name}")


def get_method(name: str) -> MethodEntry:
    """The entry of ``name``; an unknown name lists the registered ones."""
    _load_all()
    if name not in METHODS:
        raise ConfigError("method", f"one of {sorted(METHODS)}", got=name)
    return METHODS[name]


def list_methods() -> list[MethodEntry]:
    """Every registered method, by name."""
    _load_all()
    return [METHODS[k] for k in sorted(METHODS)]


def method_config(entry: MethodEntry, options: dict[str, Any], where: str) -> Any:
    """``options`` as the entry's typed config (unknown keys and bad values name ``where``)."""
    fields = {f.name for f in dataclasses.fields(entry.config)}
    unknown = sorted(set(options) - fields)
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}", f"an option of method {entry.name!r} among "
                          f"{sorted(fields)}", got=options[unknown[0]])
    return entry.config(**options)


def build_method(P: Any, spec: Any, service: Any = None) -> Method:
    """The method of ``spec`` (a :class:`robmrag.evaluate.method.MethodSpec`), built; with
    ``service`` (a client of an inference service holding the entry's ``parts``) its neural
    parts are called there."""
    entry = get_method(spec.method)
    cfg = method_config(entry, dict(spec.options), f"{spec.name}.options")
    if service is None:
        return entry.build(P, spec, cfg)
    if entry.parts is None:
        raise ValueError(f"method {entry.name!r} has no served parts; build it without a service")
    return entry.build(P, spec, cfg, service=service)


def code_fingerprint(entry: MethodEntry) -> str:
    """A hash of the source of the module that defines the entry's builder."""
    src = inspect.getsource(inspect.getmodule(entry.build))  # type: ignore[arg-type]
    return hashlib.sha256(src.encode()).hexdigest()[:16]


def method_fingerprint(P: Any, spec: Any, seed: int | None = None) -> str:
    """A hash of a method's code, config and weights (the rows of an evaluation resume only
    when it matches)."""
    entry = get_method(spec.method)
    h = hashlib.sha256()
    h.update(code_fingerprint(entry).encode())
    h.update(json.dumps(dataclasses.asdict(spec), sort_keys=True, default=str).encode())
    if entry.weights is not None and seed is not None:
        for folder in entry.weights(P, seed):
            for f in sorted(p for p in Path(folder).rglob("*") if p.is_file()):
                h.update(f"{f.relative_to(folder)}:{f.stat().st_size}".encode())
                h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()[:16]
