"""What stands behind the emulated firmware: an ideal servo, or any planner Robot.

A backend is the "physical arm" the emulator's firmware drives. Two kinds:

- :class:`IdealServo`: every joint tracks its setpoint with a first-order lag
  (time constant ``tau``), integrated exactly in real time between events.
- :class:`RobotBackend`: any :class:`planner.robot.Robot` (the PyBullet twin,
  :class:`planner.robot.KinematicRobot`, ...) stepped once per received
  SETPOINT, so the twin runs at the pace of the host (hardware in the loop).
  The firmware clock is then the robot's own clock.

Nothing here imports the twin: whoever wants the twin behind the firmware
builds the robot and hands it over (``rig emulate --twin``, in
:mod:`scenarios.cli.emulate`).
"""
from __future__ import annotations

import math

import numpy as np

from planner.arm import DEFAULT_ARM, N_JOINTS, ArmModel
from planner.robot import Robot

from .errors import ConfigError


class BackendError(Exception):
    """The backend refused a command or failed; the firmware latches FAULT_SERVO."""


class ServoBackend:
    """Interface of an emulator backend. Times are the emulator's monotonic seconds."""

    name = "backend"
    arm: ArmModel = DEFAULT_ARM

    def start(self, now: float) -> None:
        """Power on."""

    def setpoint(self, q: np.ndarray, suction: bool, now: float) -> None:
        """Apply one received setpoint."""
        raise NotImplementedError

    def hold(self, now: float) -> None:
        """Hold the current position (watchdog, STOP). Never changes the suction."""
        raise NotImplementedError

    def reboot(self, now: float) -> None:
        """Firmware reset: hold where the arm is, pump off (a real reboot drops the pump GPIO)."""
        raise NotImplementedError

    def state(self, now: float):
        """``(time_s, q, qd, suction, gripping_or_None)``."""
        raise NotImplementedError

    def close(self) -> None:
        """Release resources."""


class IdealServo(ServoBackend):
    """First-order-lag servo: ``dq/dt = (q_cmd - q) / tau`` per joint, suction instant."""

    name = "ideal"

    def __init__(self, arm: ArmModel = DEFAULT_ARM, tau: float = 0.02, q0=None):
        if not (isinstance(tau, (int, float)) and tau > 0):
            raise ConfigError(f"IdealServo(tau): must be > 0 s, got {tau!r}")
        self.arm = arm
        self.tau = float(tau)
        self._q = np.zeros(N_JOINTS) if q0 is None else np.asarray(q0, dtype=float).copy()
        self._cmd = self._q.copy()
        self._suction = False
        self._t0 = None
        self._last = None

    def start(self, now: float) -> None:
        self._t0 = self._last = now

    def _advance(self, now: float) -> None:
        dt = max(0.0, now - self._last)
        if dt:
            self._q = self._cmd + (self._q - self._cmd) * math.exp(-dt / self.tau)
            self._last = now

    def setpoint(self, q, suction, now):
        self._advance(now)
        self._cmd = np.asarray(q, dtype=float).copy()
        self._suction = bool(suction)

    def hold(self, now):
        self._advance(now)
        self._cmd = self._q.copy()

    def reboot(self, now):
        self.hold(now)
        self._suction = False

    def state(self, now):
        self._advance(now)
        return now - self._t0, self._q.copy(), (self._cmd - self._q) / self.tau, self._suction, None


class RobotBackend(ServoBackend):
    """Any planner :class:`Robot` behind the firmware, one ``wait_tick`` per SETPOINT.

    The emulator owns the robot: it connects it on start and closes it on
    close. Robot errors become :class:`BackendError` (FAULT_SERVO on the wire).
    """

    def __init__(self, robot: Robot):
        if not isinstance(robot, Robot):
            raise ConfigError(f"RobotBackend(robot): expected a planner.robot.Robot, got {type(robot).__name__}")
        self.robot = robot
        self.arm = robot.arm
        self.name = f"robot:{getattr(robot, 'name', type(robot).__name__)}"
        self._fb = None

    def start(self, now):
        self.robot.connect()
        self._fb = self.robot.read_feedback()

    def _call(self, what, fn, *args):
        try:
            return fn(*args)
        except Exception as e:  # a backend failure is a servo fault on the wire, not an emulator crash
            raise BackendError(f"{self.name}: {what} failed: {e}") from e

    def setpoint(self, q, suction, now):
        self._call("send_setpoint", self.robot.send_setpoint, np.asarray(q, dtype=float), bool(suction))
        self._call("wait_tick", self.robot.wait_tick)
        self._fb = self._call("read_feedback", self.robot.read_feedback)

    def hold(self, now):
        self._call("stop", self.robot.stop)
        self._fb = self._call("read_feedback", self.robot.read_feedback)

    def reboot(self, now):
        fb = self._call("read_feedback", self.robot.read_feedback)
        self.setpoint(fb.q, False, now)
        self.hold(now)

    def state(self, now):
        fb = self._fb
        return float(fb.time), np.asarray(fb.q, float), np.asarray(fb.qd, float), bool(fb.suction), fb.gripping

    def close(self):
        try:
            self.robot.close()
        except Exception:  # noqa: BLE001 - closing is best effort
            pass
