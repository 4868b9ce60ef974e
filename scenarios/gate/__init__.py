"""The CI gate: smoothness and limit checks of a plan or a recorded log, and their JUnit report.

:mod:`.measures` holds the pure measures (SPARC, LDLJ, jerk, smoothing), :mod:`.bounds` the bounds,
:mod:`.checks` the checks, :mod:`.report` the findings and the report."""
from .bounds import GateBounds
from .checks import CHECKS, check_log, check_plan, check_samples
from .errors import GateError
from .measures import ldlj, smooth, sparc
from .report import Finding, GateReport

__all__ = ["CHECKS", "Finding", "GateBounds", "GateError", "GateReport", "check_log", "check_plan", "check_samples",
           "ldlj", "smooth", "sparc"]
