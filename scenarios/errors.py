"""Exceptions of the scenarios package: one root, small named subclasses."""
from __future__ import annotations


class ScenarioError(Exception):
    """Root of every error raised on purpose by :mod:`scenarios`."""


class ScenarioFileError(ScenarioError):
    """A scenario (or profile, sweep) file is malformed: names the file, key path and line."""

    def __init__(self, path, key: str, message: str, line: int | None = None):
        where = f"{path}" + (f":{line}" if line else "")
        super().__init__(f"{where}: {key}: {message}" if key else f"{where}: {message}")
        self.path, self.key, self.line = path, key, line


class LogError(ScenarioError):
    """A log cannot be read or is not valid: names the file, row and column."""
