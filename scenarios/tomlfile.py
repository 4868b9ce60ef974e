"""The one TOML reader of the rig: a file read with :mod:`tomllib`, its text kept for line numbers.

Scenario, sweep and column-map files are read through :class:`TomlFile`,
so that every error about them names the file, the key and the line.
"""
from __future__ import annotations

import re
import tomllib
from pathlib import Path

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
        except OSError as e:
            raise error_cls(path, "", f"cannot read: {e.strerror}") from e
        if raw.startswith(b"\xef\xbb\xbf"):
            raise error_cls(path, "", "the file starts with a UTF-8 byte order mark (BOM), which TOML does "
                                      "not allow: save it as UTF-8 without BOM", 1)
        try:
            self.text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            line = raw[:e.start].count(b"\n") + 1
            raise error_cls(path, "", f"not UTF-8 text: byte {raw[e.start]:#04x} at offset {e.start}", line) from e
        if not self.text.strip():
            raise error_cls(path, "", "the file is empty: nothing to read (an empty scenario would run the "
                                      "defaults without saying so)")
        try:
            self.data = tomllib.loads(self.text)
        except tomllib.TOMLDecodeError as e:
            raise error_cls(path, "", f"not valid TOML: {e}") from e

    def error(self, key: str, message: str) -> ScenarioFileError:
        return ScenarioFileError(self.path, key, message, line_of(self.text, key))
