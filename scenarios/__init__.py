"""Scenario files, the runner, logs, compare, the smoothness gate, plots and the ``rig`` CLI.

This package ties the pure :mod:`planner` to the backends (:mod:`twin`,
:mod:`hardware`); it is the only one that imports all of them.
"""
from .errors import LogError, ScenarioError, ScenarioFileError

__all__ = ["ScenarioError", "ScenarioFileError", "LogError"]
