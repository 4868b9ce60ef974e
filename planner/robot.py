"""The Robot contract every backend implements, and an ideal kinematic backend.

Modelled on Gymnasium's ``Env``: a small base class with a context manager.
The state machine only ever talks to this interface, so the same plan runs on
the PyBullet twin, the serial link or a vendor SDK with no ``if sim:``.
:func:`planner.conformance.check_robot` checks a backend against it, the way
Gymnasium's ``check_env`` checks an ``Env``.

One control tick, as the state machine drives it::

    fb = robot.read_feedback()        # what the arm reports now
    robot.send_setpoint(q, suction)   # the command for this tick
    robot.wait_tick()                 # twin: step physics; serial: await feedback

The contract, the same on every backend (the safest choice for a real arm):

* ``connect()`` opens the backend; called again while connected it does
  nothing (no second handshake, no re-enable, no reset of the state): to
  start afresh, ``close()`` and ``connect()`` again.
* ``close()`` releases everything; it is safe to call twice, and before
  ``connect()``. It never changes the suction.
* ``read_feedback``, ``send_setpoint`` and ``wait_tick`` on a robot that is
  not connected raise :class:`RobotFault` with ``kind="not_connected"``
  (:meth:`Robot.require_connected`, the one check every backend calls).
* ``stop()`` stops motion and holds position; it never changes the suction,
  so a carried block is not dropped because the software gave up. On a
  robot that is not connected it does nothing (there is no stream to stop).
  It raises nothing but a :class:`RobotFault` (a vendor SDK whose stop
  fails); the serial link's STOP is best effort and never raises.
* A bad setpoint (wrong shape, not finite, outside the position limits) is
  refused with :class:`planner.errors.InputError` before anything is sent,
  on every backend (:func:`check_setpoint`); the robot stays usable.
* Anything that stops a run (a lost link, fault bits, a physics failure, a
  refusal by the firmware or the twin's rate check) is a
  :class:`planner.errors.RobotFault`.

Optional capabilities are declared here with harmless defaults, never probed
with ``hasattr``: :meth:`Robot.metrics` (``{}``), :meth:`Robot.snapshot`
(``None``: no picture) and :meth:`Robot.metric_names` (the names ``metrics``
can return, known from the class alone).
"""
from __future__ import annotations

import abc
import operator
import time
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


#: The ``kind`` of the :class:`RobotFault` raised when a robot is used before ``connect()`` or after ``close()``.
NOT_CONNECTED = "not_connected"


class Robot(abc.ABC):
    """A 6-joint arm with a suction cup, commanded one setpoint per control tick (see the module docstring)."""

    #: Seconds between control ticks.
    control_period: float = 0.01
    #: The arm this backend moves (its limits are enforced before any move).
    arm: ArmModel = DEFAULT_ARM
    #: Short backend name for logs ("twin", "serial", "kinematic", ...).
    name: str = "robot"

    @property
    @abc.abstractmethod
    def connected(self) -> bool:
        """True between a successful ``connect()`` and ``close()`` (and while the backend can stream)."""

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the backend (load the scene, open the port, handshake). Does nothing when already connected."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release every resource. Safe to call twice and before ``connect()``; never changes the suction."""

    @abc.abstractmethod
    def read_feedback(self) -> Feedback:
        """The latest measured state."""

    @abc.abstractmethod
    def send_setpoint(self, q: np.ndarray, suction: bool) -> None:
        """Command joint targets ``q`` (rad, ``(6,)``) and the suction for this tick.

        A bad ``q`` raises :class:`InputError` (use :func:`check_setpoint`) and nothing is sent.
        """

    @abc.abstractmethod
    def wait_tick(self) -> None:
        """Block until the next control tick (the twin advances physics here)."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop streaming and hold the current position. Never changes the suction; a no-op when not connected."""

    def _fault(self, kind: str, text: str) -> RobotFault:
        """The backend's fault for ``text`` (not raised): its own RobotFault subclass and message prefix."""
        return RobotFault(f"{self.name} robot: {text}", kind=kind)

    def require_connected(self, is_open: bool | None = None,
                          hint: str = "use it as a context manager or call connect()") -> None:
        """Raise ``RobotFault(kind="not_connected")`` unless :attr:`connected` (or ``is_open``, for a
        method that needs less than a whole connection); every backend's methods call it."""
        if not (self.connected if is_open is None else is_open):
            raise self._fault(NOT_CONNECTED, f"not connected ({hint})")

    def metadata(self) -> dict:
        """Backend facts for the log's metadata (profile, counters, versions)."""
        return {"backend": self.name, "control_period": self.control_period}

    # ------------------------------------------------------------------ optional capabilities
    @classmethod
    def metric_names(cls, n_blocks: int) -> frozenset:
        """Every name :meth:`metrics` can return for a task of ``n_blocks`` blocks (no robot needed)."""
        return frozenset()

    def metrics(self) -> dict:
        """The backend's own summary of the run so far (flat ``name -> float``); none by default."""
        return {}

    def snapshot(self, path, **view) -> str | None:
        """Write a picture of the scene to ``path`` and return the path; None when the backend has no picture."""
        return None

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def check_setpoint(arm: ArmModel, q) -> np.ndarray:
    """Validate one setpoint: shape ``(6,)``, finite, inside the position limits; :class:`InputError` if not.

    ``q`` an array of six float64 inside the limits (what the state machine sends every tick) is returned
    as it is after comparing each angle with its bounds as Python floats (NaN fails them and takes the full
    check's message)."""
    if _inside(arm, q) is not None:
        return q
    try:
        q = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as e:
        raise InputError(f"setpoint: expected 6 joint angles (numbers), got {q!r}") from e
    if q.shape != (N_JOINTS,):
        raise InputError(f"setpoint: expected 6 joint angles, got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InputError(f"setpoint: joint angles must be finite, got {q.tolist()}")
    if not arm.within_limits(q):
        j = int(np.argmax((q < arm.q_min - 1e-9) | (q > arm.q_max + 1e-9)))
        raise InputError(f"setpoint: joint{j + 1} = {np.degrees(q[j]):.2f} deg is outside "
                         f"[{np.degrees(arm.q_min[j]):.0f}, {np.degrees(arm.q_max[j]):.0f}] deg")
    return q


def setpoint_list(arm: ArmModel, q) -> list:
    """:func:`check_setpoint` of ``q`` as a list of six Python floats (what a wire codec packs)."""
    v = _inside(arm, q)
    return check_setpoint(arm, q).tolist() if v is None else v


def _inside(arm: ArmModel, q) -> list | None:
    """``q`` as a list when it is an array of six float64 inside the limits (compared as Python floats; NaN fails
    them), else None: the full check decides."""
    if type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (N_JOINTS,):
        v = q.tolist()
        lo, hi = arm.limit_lists
        if all(map(operator.le, lo, v)) and all(map(operator.le, v, hi)):
            return v
    return None


class Pacer:
    """Paces a loop to a fixed ``period``: :meth:`wait` returns at ``t0 + period``, ``t0 + 2 period``, ...

    The first call (and the first after :meth:`reset`) starts the clock
    without sleeping. A call that comes more than one period late does not
    sleep either: it restarts the clock from now and counts an ``overrun``
    (no burst of catch-up ticks). Used by the backends that talk to real
    hardware (the serial link, a vendor SDK).
    """

    def __init__(self, period: float):
        self.period = float(period)
        self.overruns = 0
        self._next = None

    def reset(self) -> None:
        """Forget the schedule: the next :meth:`wait` starts the clock again (overruns are kept)."""
        self._next = None

    def wait(self) -> None:
        """Sleep until the next tick of the schedule (see the class docstring)."""
        now = time.monotonic()
        if self._next is None or now > self._next + self.period:
            if self._next is not None:
                self.overruns += 1
            self._next = now + self.period
        else:
            time.sleep(max(0.0, self._next - now))
            self._next += self.period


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

    @property
    def connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        if self._connected:
            return
        self._t = 0.0
        self._q = self._q0.copy()
        self._qd = np.zeros(N_JOINTS)
        self._cmd = self._q.copy()
        self._suction = False
        self._cmd_suction = False
        self._connected = True

    def close(self) -> None:
        self._connected = False

    def read_feedback(self) -> Feedback:
        self.require_connected()
        return Feedback(time=self._t, q=self._q.copy(), qd=self._qd.copy(), suction=self._suction,
                        gripping=self._suction)

    def send_setpoint(self, q, suction: bool) -> None:
        self.require_connected()
        self._cmd = check_setpoint(self.arm, q).copy()
        self._cmd_suction = bool(suction)

    def wait_tick(self) -> None:
        self.require_connected()
        self._qd = (self._cmd - self._q) / self.control_period
        self._q = self._cmd.copy()
        self._suction = self._cmd_suction
        self._t += self.control_period

    def stop(self) -> None:
        if not self._connected:
            return
        self._cmd = self._q.copy()
        self._qd = np.zeros(N_JOINTS)
