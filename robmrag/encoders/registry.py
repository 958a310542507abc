"""Name -> factory registries for the three kinds of encoder.

An entry is registered with a decorator and built by name with keyword arguments that come from
``params.yaml`` (``encoders.<kind>.name`` plus the other keys of ``encoders.<kind>``)::

    @register_text_encoder("minilm")
    class MiniLMTextEncoder(TextEncoder): ...

    enc = build_text_encoder("minilm", device="cpu")

An unknown name, or a keyword the factory does not take, raises :class:`robmrag.errors.ConfigError`
naming the known names or the accepted keywords.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any, Literal, TypeVar

from robmrag.errors import ConfigError

from .base import DenseEncoder, ImageEncoder, TextEncoder

Kind = Literal["text", "image", "dense"]
KINDS: tuple[Kind, ...] = ("text", "image", "dense")

F = TypeVar("F", bound=Callable[..., Any])

_REGISTRY: dict[str, dict[str, Callable[..., Any]]] = {kind: {} for kind in KINDS}


def _register(kind: Kind, name: str) -> Callable[[F], F]:
    def deco(factory: F) -> F:
        table = _REGISTRY[kind]
        if name in table and table[name] is not factory:
            raise ValueError(f"{kind} encoder {name!r} is already registered")
        table[name] = factory
        return factory

    return deco


def register_text_encoder(name: str) -> Callable[[F], F]:
    """Register a :class:`TextEncoder` class or factory under ``name``."""
    return _register("text", name)


def register_image_encoder(name: str) -> Callable[[F], F]:
    """Register an :class:`ImageEncoder` class or factory under ``name``."""
    return _register("image", name)


def register_dense_encoder(name: str) -> Callable[[F], F]:
    """Register a :class:`DenseEncoder` class or factory under ``name``."""
    return _register("dense", name)


def _ensure_builtins() -> None:
    # Importing these modules registers the built-in encoders (no heavy imports happen here).
    from . import dense, image, text  # noqa: F401


def list_encoders(kind: Kind | None = None) -> dict[str, list[str]] | list[str]:
    """Names of the registered encoders.

    Args:
        kind: ``"text"``, ``"image"`` or ``"dense"``; ``None`` for all kinds.

    Returns:
        A sorted list of names for one kind, or a dict ``kind -> names`` for all of them.
    """
    _ensure_builtins()
    if kind is None:
        return {k: sorted(_REGISTRY[k]) for k in KINDS}
    if kind not in _REGISTRY:
        raise ConfigError("encoders", f"a kind among {list(KINDS)}", got=kind)
    return sorted(_REGISTRY[kind])


def get_factory(kind: Kind, name: str) -> Callable[..., Any]:
    """The factory registered as ``name`` for ``kind``.

    Raises:
        robmrag.errors.ConfigError: ``name`` is not registered; the message lists the known names.
    """
    _ensure_builtins()
    table = _REGISTRY.get(kind)
    if table is None:
        raise ConfigError("encoders", f"a kind among {list(KINDS)}", got=kind)
    if name not in table:
        raise ConfigError(f"encoders.{kind}.name", f"one of {sorted(table)}", got=name)
    return table[name]


def accepted_kwargs(kind: Kind, name: str) -> dict[str, Any]:
    """Keyword arguments the factory ``name`` takes, with their defaults (``inspect.Parameter.empty`` if none)."""
    sig = inspect.signature(get_factory(kind, name))
    return {
        p.name: p.default
        for p in sig.parameters.values()
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
    }


def build_encoder(kind: Kind, name: str, **kwargs: Any) -> Any:
    """Build the encoder ``name`` of ``kind`` with ``kwargs``.

    Args:
        kind: ``"text"``, ``"image"`` or ``"dense"``.
        name: A registered name (see :func:`list_encoders`).
        **kwargs: Settings for the encoder (from ``params.yaml``).

    Returns:
        The built encoder.

    Raises:
        robmrag.errors.ConfigError: Unknown name, or a keyword the encoder does not take.
        robmrag.encoders.MissingWeightsError: The weights are not on the local disk.
    """
    factory = get_factory(kind, name)
    sig = inspect.signature(factory)
    try:
        sig.bind(**kwargs)
    except TypeError:
        raise ConfigError(
            f"encoders.{kind}",
            f"settings of {name!r} among {sorted(accepted_kwargs(kind, name))}",
            got=sorted(kwargs),
        ) from None
    return factory(**kwargs)


def build_text_encoder(name: str, **kwargs: Any) -> TextEncoder:
    """Build a registered :class:`TextEncoder` (see :func:`build_encoder`)."""
    return build_encoder("text", name, **kwargs)


def build_image_encoder(name: str, **kwargs: Any) -> ImageEncoder:
    """Build a registered :class:`ImageEncoder` (see :func:`build_encoder`)."""
    return build_encoder("image", name, **kwargs)


def build_dense_encoder(name: str, **kwargs: Any) -> DenseEncoder:
    """Build a registered :class:`DenseEncoder` (see :func:`build_encoder`)."""
    return build_encoder("dense", name, **kwargs)


def build_from_config(kind: Kind, cfg: Mapping[str, Any]) -> Any:
    """Build from a ``params.yaml`` section such as ``{"name": "minilm", "device": "cpu"}``.

    Args:
        kind: ``"text"``, ``"image"`` or ``"dense"``.
        cfg: The section; ``name`` picks the encoder, every other key is a setting.

    Raises:
        robmrag.errors.ConfigError: ``name`` missing or unknown, or an unknown setting.
    """
    settings = dict(cfg)
    name = settings.pop("name", None)
    if not isinstance(name, str):
        raise ConfigError(f"encoders.{kind}.name", f"one of {list_encoders(kind)}", got=name)
    return build_encoder(kind, name, **settings)
