"""Execute a plan on any Robot, tick by tick.

The state machine knows nothing about the backend. Per control tick it reads
feedback, sends the planned setpoint and suction, hands both to the
recorder, and waits for the next tick. Every way out of :func:`run_plan`
by an exception (a :class:`RobotFault`, a recorder's error, a bad setpoint,
``KeyboardInterrupt``) stops the robot first (``robot.stop()``: hold
position, suction untouched, so a carried block is not dropped) and then
re-raises that exception. A fault during the stream is stamped with the
segment and time it happened at: one error type, on every backend.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from .errors import InputError, PlanError, RobotFault
from .limits import raise_if_violated
from .robot import Feedback, Robot
from .task import Plan, Samples


@dataclass
class Tick:
    """What the state machine did at one control tick.

    ``index``: tick number; ``t``: plan time (s); ``segment``/``block``: the
    label; ``q_cmd``: commanded joints (rad) and ``qd_cmd`` their planned
    velocity; ``suction_cmd``: commanded suction; ``feedback``: what the
    robot reported just before this command was sent.
    """

    index: int
    t: float
    segment: str
    block: int
    q_cmd: np.ndarray
    qd_cmd: np.ndarray
    suction_cmd: bool
    feedback: Feedback


@dataclass
class RunResult:
    """How a run ended: ``ticks`` executed and the last feedback."""

    ticks: int
    duration: float
    last_feedback: Optional[Feedback]


def run_plan(plan: Plan | Samples, robot: Robot, recorder: Callable[[Tick], None] | None = None,
             *, progress: Callable[[int, int], None] | None = None, check_limits: bool = True,
             start_tolerance: float = np.radians(2.0)) -> RunResult:
    """Stream ``plan`` to a connected ``robot``, one setpoint per control tick.

    ``plan``: a :class:`Plan` (sampled at ``robot.control_period``) or
    :class:`Samples` already sampled at that period. ``recorder(tick)`` is
    called every tick; ``progress(done, total)`` every tick too (keep it
    cheap). The plan is limit-checked first unless ``check_limits=False``,
    and refused if the robot is more than ``start_tolerance`` (rad, any
    joint) away from the plan's first setpoint. Whatever exception ends
    the call, ``robot.stop()`` runs first (hold, suction untouched) and the
    exception is re-raised; a :class:`RobotFault` from the stream carries
    the ``segment`` and ``time`` it happened at.
    """
    try:
        samples = _checked_samples(plan, robot, check_limits)
        fb = robot.read_feedback()
        _check_start(robot, fb, samples, start_tolerance)
        fb = _stream(samples, robot, fb, recorder, progress)
    except BaseException as exc:
        _stop_after(robot, exc)
        raise
    return RunResult(ticks=len(samples), duration=float(samples.t[-1]), last_feedback=fb)


def _checked_samples(plan, robot: Robot, check_limits: bool) -> Samples:
    samples = plan.sample(robot.control_period) if isinstance(plan, Plan) else plan
    if not isinstance(samples, Samples):
        raise InputError(f"run_plan(plan): expected a Plan or Samples, got {type(plan).__name__}")
    if abs(samples.control_period - robot.control_period) > 1e-12:
        raise InputError(f"run_plan: samples are at {samples.control_period} s but robot "
                         f"{robot.name!r} ticks every {robot.control_period} s")
    if check_limits:
        from .limits import check_limits as _check

        raise_if_violated(_check(samples.t, samples.q, samples.control_period, robot.arm,
                                 samples.segment_names, samples.segment, samples.block), "plan")
    return samples


def _check_start(robot: Robot, fb: Feedback, samples: Samples, start_tolerance: float) -> None:
    gap = np.abs(fb.q - samples.q[0])
    if np.any(gap > start_tolerance):
        j = int(np.argmax(gap))
        raise PlanError(f"run_plan: robot {robot.name!r} is at joint{j + 1} = {np.degrees(fb.q[j]):.1f} deg "
                        f"but the plan starts at {np.degrees(samples.q[0, j]):.1f} deg "
                        f"(tolerance {np.degrees(start_tolerance):.1f} deg); move it to the start pose first")


def _stream(samples: Samples, robot: Robot, fb: Feedback, recorder, progress) -> Feedback:
    """The control loop; a RobotFault is stamped with the segment and time of the tick it happened in."""
    names = samples.segment_names
    total = len(samples)
    k = 0
    try:
        for k in range(total):
            if k:
                fb = robot.read_feedback()
            seg = int(samples.segment[k])
            robot.send_setpoint(samples.q[k], bool(samples.suction[k]))
            if recorder is not None:
                recorder(Tick(k, float(samples.t[k]), names[seg], int(samples.block[k]), samples.q[k],
                              samples.qd[k], bool(samples.suction[k]), fb))
            robot.wait_tick()
            if progress is not None:
                progress(k + 1, total)
    except RobotFault as fault:
        fault.segment = names[int(samples.segment[k])]
        fault.time = float(samples.t[k])
        raise
    return fb


def _stop_after(robot: Robot, exc: BaseException) -> None:
    """``robot.stop()`` on the way out of a failed run; a failure of the stop itself becomes a note on ``exc``."""
    try:
        robot.stop()
    except Exception as again:  # noqa: BLE001 - the first error is the one to report
        what = "fault" if isinstance(exc, RobotFault) else type(exc).__name__
        exc.add_note(f"robot.stop() after the {what} failed too: {again}")
