"""Exceptions that name the file, the key and what was expected."""

from __future__ import annotations


class RobMRAGError(Exception):
    """Base class of the project's own errors."""


class ConfigError(RobMRAGError, ValueError):
    """A configuration value is missing, unknown or out of range.

    The message names the file, the dotted key and what was expected.
    """

    def __init__(self, key: str, expected: str, *, got: object = None, file: str | None = None):
        self.key, self.expected, self.got, self.file = key, expected, got, file
        where = f"{file}: " if file else ""
        got_txt = "" if got is None else f" (got {got!r})"
        super().__init__(f"{where}'{key}': expected {expected}{got_txt}")


class AssetError(RobMRAGError, ValueError):
    """An asset folder is unusable: missing files, no movable joint, unknown category."""
