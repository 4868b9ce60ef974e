"""Exceptions of the planner package.

Everything the planner raises on purpose derives from :class:`PlannerError`,
so a caller can catch one type. Each message names what was wrong (the pose,
the joint, the limit, the segment) and what was expected.
"""
from __future__ import annotations


class PlannerError(Exception):
    """Root of every error raised on purpose by :mod:`planner`."""


class InputError(PlannerError, ValueError):
    """An argument has the wrong shape, type or value.

    ``key`` is the field at fault when there is one (``"line_samples"``,
    ``"durations.to_a"``, ``"picks[0]"``) and ``detail`` what is wrong with it,
    so that a caller can point at its own copy of the field (a scenario file's
    line) without reading the message; both None otherwise.
    """

    def __init__(self, message: str, *, key: str | None = None, detail: str | None = None):
        super().__init__(message)
        self.key, self.detail = key, detail

    @classmethod
    def of_field(cls, owner: str, key: str, detail: str) -> "InputError":
        """The error for field ``key`` of ``owner``: the message reads ``"{owner}.{key}: {detail}"``."""
        return cls(f"{owner}.{key}: {detail}", key=key, detail=detail)


class IKError(PlannerError):
    """A pose has no inverse-kinematics solution the caller can use.

    ``reason`` is one of ``"out_of_reach"``, ``"wrist_singular"``,
    ``"joint_limits"`` or ``"branch_flip"``; ``pose`` is the offending
    ``[x, y, z, rx, ry, rz]`` and ``index`` its position in a batch (or None).
    """

    def __init__(self, message: str, *, reason: str, pose=None, index=None):
        super().__init__(message)
        self.reason = reason
        self.pose = pose
        self.index = index


class PlanError(PlannerError):
    """A task cannot be turned into a plan (bad waypoint, bad duration, ...)."""


class LimitError(PlanError):
    """A plan breaks a joint position, velocity or acceleration limit.

    ``violations`` holds every :class:`planner.limits.Violation` found.
    """

    def __init__(self, message: str, violations):
        super().__init__(message)
        self.violations = list(violations)


class RobotFault(PlannerError):
    """A backend (twin, serial link, vendor SDK) cannot go on.

    Every backend raises this one type for anything that stops a run: a
    feedback timeout, a lost device, fault bits, a physics failure. The state
    machine answers it the same way on every backend: stop streaming, leave
    the suction as it is, and re-raise. ``segment`` and ``time`` are filled in
    by the state machine when the fault happens during a run.
    """

    def __init__(self, message: str, *, kind: str = "fault"):
        super().__init__(message)
        self.kind = kind
        self.segment: str | None = None
        self.time: float | None = None

    def __str__(self) -> str:
        base = super().__str__()
        if self.segment is not None:
            return f"{base} (during segment {self.segment!r} at t={self.time:.3f} s)"
        return base
