"""Execute a plan on any Robot, tick by tick.

The state machine knows nothing about the backend. Per control tick it reads
feedback, sends the planned setpoint and suction, hands both to the
recorder, and waits for the next tick. On a :class:`RobotFault` it stops
streaming (``robot.stop()``: hold position, suction untouched, so a carried
block is not dropped), stamps the fault with the segment and time, and
re-raises it: one error type, on every backend.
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
    joint) away from the plan's first setpoint.
    """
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
    names = samples.segment_names
    total = len(samples)
    fb = robot.read_feedback()
    gap = np.abs(fb.q - samples.q[0])
    if np.any(gap > start_tolerance):
        j = int(np.argmax(gap))
        raise PlanError(f"run_plan: robot {robot.name!r} is at joint{j + 1} = {np.degrees(fb.q[j]):.1f} deg "
                        f"but the plan starts at {np.degrees(samples.q[0, j]):.1f} deg "
                        f"(tolerance {np.degrees(start_tolerance):.1f} deg); move it to the start pose first")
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
        try:
            robot.stop()
        except RobotFault as again:
            fault.add_note(f"robot.stop() after the fault failed too: {again}")
        raise
    return RunResult(ticks=total, duration=float(samples.t[-1]), last_feedback=fb)
