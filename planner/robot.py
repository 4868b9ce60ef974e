"""The Robot contract every backend implements, and an ideal kinematic backend.

Modelled on Gymnasium's ``Env``: a small base class with a context manager.
The state machine only ever talks to this interface, so the same plan runs on
the PyBullet twin, the serial link or a vendor SDK with no ``if sim:``.

One control tick, as the state machine drives it::

    fb = robot.read_feedback()        # what the arm reports now
    robot.send_setpoint(q, suction)   # the command for this tick
    robot.wait_tick()                 # twin: step physics; serial: await feedback

A backend that cannot go on raises :class:`planner.errors.RobotFault`.
:meth:`Robot.stop` stops motion and holds position; it never changes the
suction, so a carried block is not dropped because the software gave up.
"""
from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from .arm import DEFAULT_ARM, N_JOINTS, ArmModel
from .errors import InputError, RobotFault


@dataclass
class Feedback:
    """One feedback sample from a backend.

    ``time``: backend clock (s); ``q``, ``qd``: measured joint angles (rad) and
    velocities (rad/s), shape ``(6,)``; ``suction``: the pump/valve is on;
    ``gripping``: a block is held (None when the backend cannot tell);
    ``faults``: names of active fault bits (empty when healthy);
    ``extra``: backend-specific probes (the twin puts block poses and
    contact flags here) as a flat ``{name: float}`` mapping.
    """

    time: float
    q: np.ndarray
    qd: np.ndarray
    suction: bool
    gripping: bool | None = None
    faults: tuple = ()
    extra: dict = field(default_factory=dict)


class Robot(abc.ABC):
    """A 6-joint arm with a suction cup, commanded one setpoint per control tick."""

    #: Seconds between control ticks.
    control_period: float = 0.01
    #: The arm this backend moves (its limits are enforced before any move).
    arm: ArmModel = DEFAULT_ARM
    #: Short backend name for logs ("twin", "serial", "kinematic", ...).
    name: str = "robot"

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the backend (load the scene, open the port, handshake)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release every resource. Safe to call twice."""

    @abc.abstractmethod
    def read_feedback(self) -> Feedback:
        """The latest measured state."""

    @abc.abstractmethod
    def send_setpoint(self, q: np.ndarray, suction: bool) -> None:
        """Command joint targets ``q`` (rad, ``(6,)``) and the suction for this tick."""

    @abc.abstractmethod
    def wait_tick(self) -> None:
        """Block until the next control tick (the twin advances physics here)."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop streaming and hold the current position. Never changes the suction."""

    def metadata(self) -> dict:
        """Backend facts for the log's metadata (profile, counters, versions)."""
        return {"backend": self.name, "control_period": self.control_period}

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def check_setpoint(arm: ArmModel, q) -> np.ndarray:
    """Validate one setpoint: shape ``(6,)``, finite, inside the position limits."""
    q = np.asarray(q, dtype=float)
    if q.shape != (N_JOINTS,):
        raise InputError(f"setpoint: expected 6 joint angles, got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InputError(f"setpoint: joint angles must be finite, got {q.tolist()}")
    if not arm.within_limits(q):
        j = int(np.argmax((q < arm.q_min - 1e-9) | (q > arm.q_max + 1e-9)))
        raise InputError(f"setpoint: joint{j + 1} = {np.degrees(q[j]):.2f} deg is outside "
                         f"[{np.degrees(arm.q_min[j]):.0f}, {np.degrees(arm.q_max[j]):.0f}] deg")
    return q


class KinematicRobot(Robot):
    """An ideal robot: measured = commanded one tick later, suction grips at once.

    For tests and quick runs, like ros2_control's mock hardware. ``q0`` is
    the initial joint vector (the rest pose by default).
    """

    name = "kinematic"

    def __init__(self, arm: ArmModel = DEFAULT_ARM, control_period: float = 0.01, q0=None):
        if not control_period > 0:
            raise InputError(f"KinematicRobot(control_period): must be > 0 s, got {control_period}")
        self.arm = arm
        self.control_period = float(control_period)
        self._q0 = np.zeros(N_JOINTS) if q0 is None else check_setpoint(arm, q0)
        self._connected = False

    def connect(self) -> None:
        self._t = 0.0
        self._q = self._q0.copy()
        self._qd = np.zeros(N_JOINTS)
        self._cmd = self._q.copy()
        self._suction = False
        self._cmd_suction = False
        self._connected = True

    def close(self) -> None:
        self._connected = False

    def _require(self) -> None:
        if not self._connected:
            raise RobotFault("kinematic robot: not connected (use it as a context manager or call connect())",
                             kind="not_connected")

    def read_feedback(self) -> Feedback:
        self._require()
        return Feedback(time=self._t, q=self._q.copy(), qd=self._qd.copy(), suction=self._suction,
                        gripping=self._suction)

    def send_setpoint(self, q, suction: bool) -> None:
        self._require()
        self._cmd = check_setpoint(self.arm, q).copy()
        self._cmd_suction = bool(suction)

    def wait_tick(self) -> None:
        self._require()
        self._qd = (self._cmd - self._q) / self.control_period
        self._q = self._cmd.copy()
        self._suction = self._cmd_suction
        self._t += self.control_period

    def stop(self) -> None:
        self._require()
        self._cmd = self._q.copy()
        self._qd = np.zeros(N_JOINTS)
