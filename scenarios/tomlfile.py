"""Scenario, sweep and column-map files: read by the rig's one TOML reader, their text kept for line numbers.

Every such file is read through :class:`TomlFile` (which decodes with
:func:`twin.configfile.decode_toml`), so that every error about one names
the file, the key and the line.
"""
from __future__ import annotations

import re
from pathlib import Path

from twin.configfile import decode_toml
from twin.errors import ConfigError

from .errors import ScenarioFileError


def line_of(text: str, keypath: str) -> int | None:
    """Best-effort line number of ``keypath`` (``a.b.c``) in TOML ``text``."""
    parts = keypath.split(".")
    lines = text.splitlines()
    for split in range(len(parts) - 1, -1, -1):
        section, key = parts[:split], parts[split:]
        start = 0
        if section:
            hdr = re.compile(r"^\s*\[\s*" + r"\s*\.\s*".join(map(re.escape, section)) + r"\s*\]\s*(#.*)?$")
            hits = [i for i, ln in enumerate(lines) if hdr.match(ln)]
            if not hits:
                continue
            start = hits[0] + 1
        pat = re.compile(r"^\s*" + r"\s*\.\s*".join(map(re.escape, key)) + r"\s*=")
        for i in range(start, len(lines)):
            if section and re.match(r"^\s*\[", lines[i]):
                break
            if pat.match(lines[i]):
                return i + 1
        if section:
            return start  # the section header
    return None


class TomlFile:
    """One TOML file read whole, its text kept so that errors can point at lines.

    ``data`` is the parsed table and ``text`` the file's text.
    ``error_cls`` is the :class:`ScenarioFileError` (sub)class its read
    errors are raised as (a sweep file raises its own).
    """

    def __init__(self, path: Path, error_cls=ScenarioFileError):
        self.path = path
        try:
            raw = path.read_bytes()
        except IsADirectoryError as e:
            raise error_cls(path, "", "is a folder, not a TOML file") from e
        except OSError as e:
            raise error_cls(path, "", f"cannot read: {e.strerror}") from e
        if not raw.strip():
            raise error_cls(path, "", "the file is empty: nothing to read (an empty scenario would run the "
                                      "defaults without saying so)")
        try:
            self.text, self.data = decode_toml(raw)
        except ConfigError as e:
            raise error_cls(path, "", e.detail, e.line) from e

    def error(self, key: str, message: str) -> ScenarioFileError:
        return ScenarioFileError(self.path, key, message, line_of(self.text, key))
