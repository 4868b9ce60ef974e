"""Exceptions of the twin package.

:class:`TwinError` is the root of everything the twin raises on purpose.
Configuration mistakes (a bad profile file, an impossible scene) are
:class:`ConfigError`; anything that stops a run once it is going is a
:class:`TwinFault`, which is also a :class:`planner.errors.RobotFault`, so the
state machine treats it like a fault of any other backend.
"""
from __future__ import annotations

from planner.errors import RobotFault


class TwinError(Exception):
    """Root of every error raised on purpose by :mod:`twin`."""


class ConfigError(TwinError, ValueError):
    """A profile, scene or constructor argument is wrong; the message names file, key and what was expected."""


class TwinFault(TwinError, RobotFault):
    """The twin cannot go on during a run (not connected, bad setpoint, physics blew up, ...)."""

    def __init__(self, message: str, *, kind: str = "fault"):
        RobotFault.__init__(self, message, kind=kind)
