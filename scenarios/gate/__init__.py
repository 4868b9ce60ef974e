"""The CI gate: smoothness and limit checks of a plan or a recorded log, and their JUnit report."""
from .checks import CHECKS, GateBounds, GateError, GateReport, check_log, check_plan, check_samples

__all__ = ["CHECKS", "GateBounds", "GateError", "GateReport", "check_log", "check_plan", "check_samples"]
