"""The CI gate: smoothness and limit checks of a plan or a recorded log, and their JUnit report.

:mod:`.measures` holds the pure measures (SPARC, LDLJ, jerk, smoothing), :mod:`.checks` the checks and
their bounds, :mod:`.report` the findings and the report."""
from .checks import CHECKS, GateBounds, check_log, check_plan, check_samples
from .errors import GateError
from .measures import ldlj, smooth, sparc
from .report import Finding, GateReport

__all__ = ["CHECKS", "Finding", "GateBounds", "GateError", "GateReport", "check_log", "check_plan", "check_samples",
           "ldlj", "smooth", "sparc"]
