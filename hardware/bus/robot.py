"""A planner ``Robot`` over a servo bus (Dynamixel, Feetech), through a small per-family driver.

The driver (:class:`BusDriver`) speaks the family's protocol through the
vendor's own SDK (``dynamixel_sdk``, ``scservo_sdk``); :class:`BusRobot` does
everything else the same way for every family:

On ``connect()``: open the port, ping every id (joints and a suction
register's id) and check the model numbers the description asks for, set the
operating mode (position, or multi-turn "extended"), read the position limits
from the control table and check that they cover the arm model's, read the
state (an alarm already set refuses the run), write goal := present and
enable the torque. Nothing moves before all of that passed.

One control tick, as the state machine drives it::

    read_feedback()     the state the last read returned
    send_setpoint(q,s)  the suction write (only when it changes), then ONE sync write of the six goals
    wait_tick()         ONE sync read of present position, velocity and load; alarms -> fault; pace

A tick whose read fails (no status, or a corrupted one) keeps the last state;
more than ``miss_budget`` such ticks in a row stop the run. Every fault is a
:class:`hardware.errors.HardwareFault` whose kind is in that module's list
and whose message names the joint, the id and where the description sets it.
``stop()`` writes goal := present and never touches the suction; ``close()``
leaves the torque on (the arm holds where it is) and the suction as it is.
"""
from __future__ import annotations

import abc
import errno
import importlib
import select
import time

import numpy as np
import serial

from planner.arm import DEFAULT_ARM, N_JOINTS, ArmModel
from planner.robot import Feedback, Pacer, Robot, check_setpoint

from ..errors import ConfigError, HardwareFault, SdkFault
from ..realtime import RealtimeThread, check_priority
from .description import BusDescription, default_bus

try:
    from termios import error as _TermiosError  # what pyserial raises for a pty whose other side closed
except ImportError:  # not POSIX
    class _TermiosError(Exception):
        pass

#: What a port that went away raises through a vendor SDK (TypeError: the SDK reading a closed port).
PORT_ERRORS = (serial.SerialException, OSError, TypeError, _TermiosError)
#: The feedback's extra keys: each joint's present load (signed fraction of the servo's maximum).
LOAD_KEYS = tuple(f"load{j}" for j in range(1, N_JOINTS + 1))
#: The vendor SDKs' own margin for a status packet (ms): twice a USB latency timer (16 ms) + 2 ms.
SDK_TIMEOUT_MS = 34.0

#: The driver class of each family, imported on first use (``module:Class``).
DRIVERS = {"dynamixel": "hardware.bus.dynamixel:DynamixelDriver",
           "feetech": "hardware.bus.feetech_driver:FeetechDriver"}


def load_class(spec: str):
    """``module:Class`` imported; a family whose module is missing is a ConfigError naming it."""
    module, _, name = spec.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except ModuleNotFoundError as e:
        if e.name != module:
            raise ConfigError(f"{module} needs {e.name}: pip install 'arm-twin-rig[bus]'") from e
        raise ConfigError(f"the servo-bus family of {module} is not in this version of the rig") from e


class BusFailure(Exception):
    """What a driver raises when one transaction fails: ``kind`` ("servo_silent", "bus_corrupt",
    "servo_refused", "device_gone") and the ``id`` at fault (None: the bus as a whole). BusRobot turns
    it into a HardwareFault naming the joint and the description's key, or rides it through."""

    def __init__(self, kind: str, text: str, id: int | None = None):
        super().__init__(text)
        self.kind, self.text, self.id = kind, text, id


class BusDriver(abc.ABC):
    """One family's protocol over the vendor SDK. Ticks, raw velocity and raw load as the servo reports
    them; every failed transaction raises :class:`BusFailure` (or HardwareFault for the port itself)."""

    family = "bus"
    #: How long a status packet may take (ms); None: the SDK's own timeout. BusRobot sets it from the
    #: description's ``timeout_ms`` before ``open()``.
    timeout_ms = None

    def __init__(self, port: str, baud: int):
        self.port, self.baud = port, baud

    def _open_sdk_port(self, port_handler_class, sdk_name: str, bauds: str):
        """``port_handler_class(self.port)`` (a vendor SDK's PortHandler) opened at ``self.baud`` with
        ``timeout_ms``; HardwareFault ``port_unavailable`` when it cannot be opened or the SDK does not
        know the baud (``bauds``: the ones it knows, for the message)."""
        port = port_handler_class(self.port)
        port.timeout_ms = self.timeout_ms
        try:
            ok = port.setBaudRate(self.baud)
        except (serial.SerialException, OSError, ValueError) as e:
            if getattr(e, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK):  # the lock (port_class) is held
                raise HardwareFault(f"{self.family} bus {self.port}: the port is in use (exclusive lock held by "
                                    "another process, or another connection in this one); stop the other rig "
                                    "run or client of this port first", kind="port_busy") from e
            raise HardwareFault(f"{self.family} bus {self.port}: cannot open the port: {e}",
                                kind="port_unavailable") from e
        if not ok:
            raise HardwareFault(f"{self.family} bus {self.port}: {sdk_name} cannot set {self.baud} baud (it knows "
                                f"{bauds})", kind="port_unavailable")
        return port

    @staticmethod
    def _close_sdk_port(port) -> None:
        """Close a vendor SDK's PortHandler (None: nothing open); a dead port closes without a word."""
        if port is not None:
            try:
                port.closePort()
            except Exception:  # noqa: BLE001 - closing a dead port
                pass

    def gone(self, e: BaseException) -> HardwareFault:
        """The fault for a port that went away under the SDK (one of :data:`PORT_ERRORS`)."""
        return HardwareFault(f"{self.family} bus {self.port}: the device went away ({type(e).__name__}: {e})",
                             kind="device_gone")

    def sdk_call(self, fn, *args):
        """``fn(*args)``, a call of the vendor SDK (``self.sdk``). What it raises is a fault: a port that went
        away under it ``device_gone`` (a serial or OS error, or a TypeError once the port is closed: the SDK
        on a dead port), anything else an :class:`SdkFault` naming the call and the exception."""
        try:
            return fn(*args)
        except (serial.SerialException, OSError, _TermiosError) as e:
            raise self.gone(e) from e
        except Exception as e:  # noqa: BLE001 - the SDK's own: reported as what it is, not as a lost device
            if isinstance(e, TypeError) and not self._port_open():
                raise self.gone(e) from e
            owner = getattr(fn, "__self__", None)
            call = f"{type(owner).__name__}.{fn.__name__}" if owner is not None and hasattr(fn, "__name__") \
                else getattr(fn, "__qualname__", repr(fn))
            raise SdkFault(f"{self.family} bus {self.port}", getattr(self.sdk, "__name__", "the SDK"), call,
                           e, port_open=self._port_open()) from e

    def _port_open(self) -> bool:
        """Whether the SDK's port is still open (its pyserial port has a file descriptor)."""
        ser = getattr(getattr(self, "_port", None), "ser", None)
        return bool(ser is not None and getattr(ser, "is_open", False) and getattr(ser, "fd", 0) is not None)

    # ------------------------------------------------------------------ the state read
    _reader = _reader_ids = None

    def sync_reader(self, ids: tuple, address: int, length: int):
        """The vendor SDK's GroupSyncRead of ``length`` bytes from ``address`` on ``ids`` (``self.sdk``, on
        ``self._port`` with ``self._ph``), made once and again only when the ids change."""
        if self._reader is None or self._reader_ids != ids:
            self._reader = self.sdk.GroupSyncRead(self._port, self._ph, address, length)
            for i in ids:
                self._reader.addParam(i)
            self._reader_ids = ids
        return self._reader

    # ------------------------------------------------------------------ late answers
    #: Status packets of a failed read that may still come, and that read's failure.
    _late = 0
    _late_failure = None

    def status_counter(self):
        """A fresh counter of this family's packets as they come off the wire: a function that takes bytes
        and returns how many whole packets (good, or failing their check) it has seen so far."""
        raise NotImplementedError(f"{type(self).__name__}.status_counter")

    def read_failed(self, left: int, failure: BusFailure) -> None:
        """A read failed (``failure``) with ``left`` of its status packets not taken: the next read waits."""
        self._late, self._late_failure = left, failure

    def discard_late_answers(self) -> None:
        """Before a read: status packets must answer it, never an earlier one. A read that failed (a status
        packet late or corrupted) leaves the packets it did not take on their way: wait for them (at most
        one status timeout, counted by :meth:`status_counter`) and drop them with anything else in the
        input; the servos answer in order, so what comes next answers this read. While some are still to
        come, no read is sent: the tick fails with the old read's failure (a miss within BusRobot's budget;
        a servo that never answers again uses the budget up) and the next tick waits on. The SDKs' own
        ``clearPort`` flushes only the output: without this a late answer is taken for the current one
        (seen on a loaded machine: three ticks a tick behind, 1e-2 rad off)."""
        try:
            ser = self._port.ser
            if self._late:
                count, fd = self.status_counter(), ser.fileno()
                deadline = time.monotonic() + (self.timeout_ms or SDK_TIMEOUT_MS) / 1000
                seen = 0
                while seen < self._late:
                    left = deadline - time.monotonic()
                    if left <= 0 or not select.select([fd], [], [], left)[0]:
                        break
                    seen = count(ser.read(ser.in_waiting or 1))
                self._late -= min(self._late, seen)
            if not self._late:
                ser.reset_input_buffer()
        except PORT_ERRORS as e:
            raise self.gone(e) from e
        if self._late:  # a read now would take the old read's answers for its own: the old failure stands
            e = self._late_failure
            raise BusFailure(e.kind, f"{e.text} (and {self._late} status packets of that read are still to come)",
                             e.id)

    @abc.abstractmethod
    def open(self) -> None:
        """Open the port at the baud rate (HardwareFault ``port_unavailable`` / ``port_busy``)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Close the port; safe twice."""

    @abc.abstractmethod
    def ping(self, id: int) -> int:
        """The model number ``id`` reports."""

    @abc.abstractmethod
    def read_limits(self, id: int, mode: str):
        """``(min_ticks, max_ticks)`` from the control table in ``mode`` ("position"), None when the
        mode has no position limits ("extended")."""

    @abc.abstractmethod
    def set_position_mode(self, id: int, mode: str) -> None:
        """Put ``id`` in position control (``mode`` "position" or "extended"), if it is not already."""

    @abc.abstractmethod
    def torque(self, id: int, on: bool) -> None:
        """Torque enable / disable."""

    @abc.abstractmethod
    def sync_write_goal(self, ids, ticks) -> None:
        """ONE sync write of the goal positions ``ticks`` to ``ids``."""

    @abc.abstractmethod
    def sync_read_state(self, ids) -> dict:
        """ONE sync (or bulk) read: ``{id: (pos_ticks, vel_raw, load_raw, alarm_bits)}``."""

    @abc.abstractmethod
    def read_register(self, id: int, address: int, size: int) -> int:
        """One register (unsigned)."""

    @abc.abstractmethod
    def write_register(self, id: int, address: int, size: int, value: int) -> None:
        """One register, acknowledged."""

    @abc.abstractmethod
    def alarms(self, bits: int) -> list:
        """``[(kind, name), ...]`` for a servo's alarm bits (kinds from hardware.errors' list)."""

    @abc.abstractmethod
    def velocity_rev_s(self, raw: int) -> float:
        """A raw present velocity as motor revolutions per second."""

    @abc.abstractmethod
    def load_fraction(self, raw: int) -> float:
        """A raw present load/current as a signed fraction of the servo's maximum."""

    def metadata(self) -> dict:
        """Counters for the log's metadata."""
        return {}


class BusRobot(Robot):
    """The arm on a servo bus (see the module docstring).

    ``description``: a :class:`BusDescription` (or a family name: the rig's
    own arm's description); ``port`` overrides its port; ``driver``: a
    :class:`BusDriver` (default: the family's, from :data:`DRIVERS`);
    ``pace``: sleep to the control period each tick (False: as fast as the
    bus answers, for benchmarks); ``realtime``: a SCHED_FIFO priority (1-99)
    for the thread that connects, until close (0: off; see :mod:`hardware.realtime`).
    """

    def __init__(self, description, arm: ArmModel = DEFAULT_ARM, control_period: float = 0.01, *,
                 port: str | None = None, driver: BusDriver | None = None, pace: bool = True, realtime: int = 0):
        if isinstance(description, str):
            description = default_bus(description)
        if not isinstance(description, BusDescription):
            raise ConfigError(f"BusRobot(description): expected a BusDescription, got {type(description).__name__}")
        description = description.with_port(port)
        if not description.port:
            raise ConfigError(f"BusRobot: no port for the {description.family} bus: pass --port URL (a device "
                              "path or a pty) or set backend.port")
        if not (isinstance(control_period, (int, float)) and control_period > 0):
            raise ConfigError(f"BusRobot(control_period): expected seconds > 0, got {control_period!r}")
        self.bus = description
        self.name = description.family
        self.arm = arm
        self.control_period = float(control_period)
        self.pace = bool(pace)
        self.realtime = check_priority(realtime, "BusRobot(realtime)")
        self._rt = RealtimeThread(self.realtime)
        self.driver = driver if driver is not None else load_class(DRIVERS[description.family])(
            description.port, description.baud)
        if description.timeout_ms is not None:
            self.driver.timeout_ms = description.timeout_ms
        self._open = False
        self._running = False
        self._relay = None
        self._pacer = Pacer(self.control_period)
        self.reads = self.writes = self.misses = self.max_consecutive_misses = 0
        self.models: dict = {}

    # ------------------------------------------------------------------ helpers
    @property
    def connected(self) -> bool:
        return self._open and self._running

    def _fault(self, kind: str, text: str) -> HardwareFault:
        return HardwareFault(f"{self.name} bus {self.bus.port}: {text}", kind=kind)

    def _joint_of(self, sid) -> str:
        for j, jm in enumerate(self.bus.joints, start=1):
            if jm.id == sid:
                return f"joint{j}"
        return "suction"

    def _failure(self, e: BusFailure, doing: str) -> HardwareFault:
        """A driver failure as the run's fault, naming the joint and where its id is written."""
        if e.id is None:
            return self._fault(e.kind, f"{doing}: {e.text}")
        name = self._joint_of(e.id)
        hint = {"servo_silent": "; check the id, the baud rate, the cable and the servo power",
                "bus_corrupt": "; check the cable, the ground and the baud rate"}.get(e.kind, "")
        return self._fault(e.kind, f"{doing}: {name} (id {e.id}, set at {self.bus.where(name + '.id')}): "
                           f"{e.text}{hint}")

    def _call(self, doing: str, fn, *args):
        """One driver transaction; a corrupted status is retried twice (every transaction here may be
        repeated: reads, and writes of the same value) before it fails the call."""
        for attempt in range(3):
            try:
                return fn(*args)
            except BusFailure as e:
                if e.kind != "bus_corrupt" or attempt == 2:
                    raise self._failure(e, doing) from e

    # ------------------------------------------------------------------ connect
    def connect(self) -> None:
        """Open, ping, check models, set position mode, check limits, read, goal := present, torque on."""
        if self._open:
            return
        self.reads = self.writes = self.misses = self.max_consecutive_misses = 0
        self._misses = 0
        self._pacer = Pacer(self.control_period)
        with self._rt.entered():  # before the port: a priority the system refuses touches nothing
            self.driver.open()
        self._open = True
        try:
            self._bring_up()
        except BaseException:
            self.close()
            raise
        self._running = True

    def _bring_up(self) -> None:
        bus = self.bus
        for j, jm in enumerate(bus.joints, start=1):
            self._check_model(f"joint{j}", jm.id, jm.model)
        sm = bus.suction
        if sm.kind == "register":
            if sm.id not in bus.ids:
                self._check_model("suction", sm.id, sm.model)
            self._suction = bool(self._call("reading the suction register", self.driver.read_register,
                                            sm.id, sm.address, sm.size) == sm.on)
        else:
            self._suction = False
        if sm.kind == "relay":
            self._relay = self._open_relay(sm)
        for j, jm in enumerate(bus.joints, start=1):
            self._call("setting the operating mode", self.driver.set_position_mode, jm.id, jm.mode)
            self._check_limits(j, jm)
        self._t0 = time.monotonic()
        self._read("reading the state on connect", raise_misses=True)
        ticks = [self._pos[jm.id] for jm in bus.joints]
        self._call("writing goal := present", self.driver.sync_write_goal, bus.ids, ticks)
        for jm in bus.joints:
            self._call("enabling the torque", self.driver.torque, jm.id, True)
        self._cmd = self._q.copy()

    def _check_model(self, name: str, sid: int, want) -> None:
        model = self._call("pinging on connect", self.driver.ping, sid)
        self.models[name] = model
        if want is not None and model != want:
            raise self._fault("servo_model", f"{name} (id {sid}) reports model number {model}, but "
                              f"{self.bus.where(name + '.model')} expects {want}: is the id on the right servo?")

    def _check_limits(self, j: int, jm) -> None:
        lim = self._call("reading the position limits", self.driver.read_limits, jm.id, jm.mode)
        lo_arm, hi_arm = self.arm.q_min[j - 1], self.arm.q_max[j - 1]
        if lim is None:
            return
        a, b = jm.to_rad(lim[0]), jm.to_rad(lim[1])
        lo, hi = min(a, b), max(a, b)
        if lo_arm < lo - 1e-9 or hi_arm > hi + 1e-9:
            raise self._fault("servo_limits", f"joint{j} (id {jm.id}): the servo's position limits [{lim[0]}, "
                              f"{lim[1]}] ticks are [{np.degrees(lo):.1f}, {np.degrees(hi):.1f}] deg with "
                              f"{self.bus.where(f'joint{j}.zero')} and its direction, but the arm model "
                              f"{self.arm.name!r} moves it over [{np.degrees(lo_arm):.1f}, {np.degrees(hi_arm):.1f}] "
                              f"deg: widen the servo's Min/Max Position Limit, or set mode = \"extended\"")

    def _open_relay(self, sm):
        try:
            return serial.serial_for_url(sm.port, baudrate=sm.baud, timeout=0.1, write_timeout=0.5)
        except (serial.SerialException, ValueError, OSError) as e:
            raise self._fault("port_unavailable", f"cannot open the suction relay at {sm.port} "
                              f"({self.bus.where('suction.port')}): {e}") from e

    # ------------------------------------------------------------------ state
    def _read(self, doing: str, raise_misses: bool = False) -> bool:
        """One sync read into the state; False (and a miss counted) when it failed within the budget."""
        ids = self.bus.ids
        try:
            state = self.driver.sync_read_state(ids)
        except BusFailure as e:
            self.misses += 1
            self._misses += 1
            self.max_consecutive_misses = max(self.max_consecutive_misses, self._misses)
            if raise_misses or self._misses > self.bus.miss_budget:
                fault = self._failure(e, doing)
                if not raise_misses:
                    fault = self._fault(fault.kind, f"{self._misses} ticks in a row without a good read "
                                        f"(miss budget {self.bus.miss_budget}): {fault}")
                raise fault from e
            return False
        self.reads += 1
        self._misses = 0
        self._time = time.monotonic() - self._t0
        rows = [state[i] for i in ids]
        d, ticks = self.driver, [r[0] for r in rows]
        self._pos = dict(zip(ids, ticks))
        self._q = self.bus.to_rad(ticks)
        self._qd = self.bus.motor_rev_s_to_rad_s([d.velocity_rev_s(r[1]) for r in rows])
        self._load = np.array([d.load_fraction(r[2]) for r in rows], dtype=float)
        for j, (jm, r) in enumerate(zip(self.bus.joints, rows), start=1):
            if r[3]:
                self._alarm(j, jm, r[3])
        return True

    def _alarm(self, j: int, jm, bits: int) -> None:
        found = self.driver.alarms(bits)
        kind = found[0][0] if found else "servo_error"
        names = ", ".join(n for _, n in found) or f"0x{bits:02X}"
        load = f"; present load {100 * self._load[j - 1]:+.0f} % of its maximum" if kind == "servo_overload" else ""
        raise self._fault(kind, f"joint{j} (id {jm.id}, {self.bus.where(f'joint{j}.id')}) reports alarm "
                          f"0x{bits:02X} ({names}){load}; the servo may have switched its torque off (its "
                          "shutdown setting): support the arm, clear the cause, then reboot the servo or "
                          "power-cycle it")

    # ------------------------------------------------------------------ Robot API
    def read_feedback(self) -> Feedback:
        self.require_connected()
        extra = dict(zip(LOAD_KEYS, self._load.tolist()))
        return Feedback(time=self._time, q=self._q.copy(), qd=self._qd.copy(), suction=self._suction,
                        gripping=None, extra=extra)

    def send_setpoint(self, q, suction: bool) -> None:
        self.require_connected()
        q = check_setpoint(self.arm, q)
        if bool(suction) != self._suction:
            self._switch_suction(bool(suction))
        self._call("writing the goal positions", self.driver.sync_write_goal, self.bus.ids, self.bus.to_ticks(q))
        self.writes += 1
        self._cmd = q.copy()

    def _switch_suction(self, on: bool) -> None:
        sm = self.bus.suction
        if sm.kind == "none":
            raise self._fault("servo_refused", "the plan turns the suction on but the bus description has no "
                              f"[suction] table ({self.bus.where('suction')}): say how the pump switches")
        if sm.kind == "register":
            self._call(f"switching the suction {'on' if on else 'off'}", self.driver.write_register, sm.id,
                       sm.address, sm.size, sm.on if on else sm.off)
        else:
            try:
                self._relay.write(sm.on if on else sm.off)
                self._relay.flush()
            except (serial.SerialException, OSError) as e:
                raise self._fault("device_gone", f"the suction relay at {sm.port} went away: {e}") from e
        self._suction = on

    def wait_tick(self) -> None:
        self.require_connected()
        self._read("reading the state")
        if self.pace:
            self._pacer.wait()

    def stop(self) -> None:
        """Goal := present (best effort: the last good read when the bus fails); the suction is untouched."""
        if not self._open or not hasattr(self, "_pos"):
            return
        try:
            self._read("reading the state to hold it", raise_misses=True)
        except HardwareFault:
            pass  # hold where the last good read put the arm
        try:
            self.driver.sync_write_goal(self.bus.ids, [self._pos[jm.id] for jm in self.bus.joints])
        except (BusFailure, HardwareFault):
            pass
        self._cmd = self._q.copy()
        self._pacer.reset()

    def close(self) -> None:
        if not self._open:
            return
        self._running = False
        self._open = False
        for dev in (self._relay,):
            if dev is not None:
                try:
                    dev.close()
                except Exception:  # noqa: BLE001 - closing a dead port
                    pass
        self._relay = None
        try:
            self.driver.close()
        finally:
            self._rt.leave()

    # ------------------------------------------------------------------ reporting
    def metadata(self) -> dict:
        b = self.bus
        return {"backend": self.name, "control_period": self.control_period, "port": b.port, "baudrate": b.baud,
                "ids": b.ids, "models": dict(self.models), "suction": b.suction.kind, "reads": self.reads,
                "writes": self.writes, "read_misses": self.misses,
                "max_consecutive_misses": self.max_consecutive_misses, "overruns": self._pacer.overruns,
                "realtime": self.realtime, **self.driver.metadata()}

    @classmethod
    def metric_names(cls, n_blocks: int) -> frozenset:
        return frozenset({"bus_read_misses", "max_consecutive_misses"})

    def metrics(self) -> dict:
        return {"bus_read_misses": float(self.misses), "max_consecutive_misses": float(self.max_consecutive_misses)}


__all__ = ["BusRobot", "BusDriver", "BusFailure", "DRIVERS", "load_class"]
