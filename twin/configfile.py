"""Reading the twin's TOML files (profiles, scenes): one function, one way to name what is wrong.

Pure: no PyBullet. (The scenario files of :mod:`scenarios` have their own
reader with line numbers, :mod:`scenarios.tomlfile`; the twin cannot import
the package above it.)
"""
from __future__ import annotations

import tomllib

from .errors import ConfigError


def read_toml(file, source: str) -> dict:
    """The table in TOML file ``file`` (a :class:`pathlib.Path` or an :mod:`importlib.resources` file).

    A file that is not UTF-8 TOML is a :class:`ConfigError` naming ``source``;
    a missing file raises :class:`FileNotFoundError` for the caller to word.
    """
    raw = file.read_bytes()
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"not valid TOML: {e}", source=source) from e
