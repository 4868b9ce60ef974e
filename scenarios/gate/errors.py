"""The gate's error type, apart so that the measures, the checks and the report can all raise it."""
from __future__ import annotations

from ..errors import ScenarioError


class GateError(ScenarioError):
    """Bad input to the smoothness gate (shapes, labels, bounds, a log without the columns)."""
