"""A servo bus on a pseudo-terminal: one control table per id, an ideal servo or the twin behind them.

The family-agnostic part of ``rig emulate --bus dynamixel|feetech``. A
:class:`BusCodec` (per family: :mod:`hardware.bus.dynamixel`,
:mod:`hardware.bus.feetech`) turns the bytes the host's SDK writes into
:class:`Request` objects and builds the status packets; :class:`BusEmulator`
keeps one control-table memory per id, answers pings, reads, writes and the
sync / bulk instructions, and moves the arm behind the ids: a
:class:`hardware.backends.ServoBackend` (an :class:`~hardware.backends.IdealServo`,
or any planner ``Robot`` such as the twin in a
:class:`~hardware.backends.RobotBackend`, which :mod:`scenarios.cli.emulate`
builds: :mod:`hardware` never imports the twin).

The arm is stepped one control period per received sync write of the goal
positions (while every joint's torque is on), as the rig's own emulator steps
once per SETPOINT, so a twin behind the bus matches the plain twin tick for
tick. ``baud`` models a half-duplex wire: an instruction occupies the wire for its
bytes (10 bits a byte) from when it arrives, then the status packets answering
it cross the wire one after the other, as :class:`hardware.emulator.Emulator`
models the UART for the rig's protocol; they reach the pty together when the
last one has crossed (as a USB adapter hands them over in one transfer). The
servos answer at once (a return delay of 0).

Faults (:class:`BusFaults`) happen on the wire or in a servo, never in the
host: an id that stops answering, alarm bits, an overload, corrupted status
packets, a closed port.
"""
from __future__ import annotations

import abc
import dataclasses
import math
import os
import random
import select
import struct
import sys
import time
from dataclasses import dataclass

import numpy as np

from planner.arm import ArmModel

from ..backends import BackendError
from ..emulator import check_fault_fields
from ..errors import ConfigError, UnknownServoIdError
from ..wire import wire_seconds
from ..ptyserver import PtyServer, fine_timer_slack
from .description import BusDescription, default_bus
from .robot import load_class

#: The emulator codec class of each family (``module:Class``).
CODECS = {"dynamixel": "hardware.bus.dynamixel:DynamixelCodec", "feetech": "hardware.bus.feetech:FeetechCodec"}

#: Names every codec's :attr:`BusCodec.layout` gives an ``(address, size)``.
LAYOUT_NAMES = ("model", "mode", "torque", "alarm", "goal", "load", "velocity", "position", "min_limit", "max_limit")


@dataclass(frozen=True)
class Request:
    """One instruction packet, decoded. ``kind``: "ping", "read", "write", "sync_write", "sync_read",
    "bulk_read", "reboot" or "unknown" (``instruction`` holds the code); ``id`` the packet's id;
    ``items``: sync_write ``((id, data), ...)``, sync_read ``(id, ...)``, bulk_read
    ``((id, address, length), ...)``; ``size``: its bytes on the wire."""

    kind: str
    id: int
    address: int = 0
    length: int = 0
    data: bytes = b""
    items: tuple = ()
    size: int = 0
    instruction: int = 0


class BusCodec(abc.ABC):
    """One family's side of the bus for the emulator: parse instruction packets, build status packets,
    and the control-table layout (addresses and sizes of :data:`LAYOUT_NAMES`)."""

    family = "bus"
    broadcast = 0xFE
    layout: dict = {}
    table_size = 256
    #: Addresses below this are EEPROM: a write there while the torque is on is refused.
    eeprom_end = 0

    def __init__(self):
        self.crc_errors = 0
        self.packets = 0

    @abc.abstractmethod
    def feed(self, data: bytes) -> list:
        """The complete instruction packets in ``data`` (and earlier bytes), as :class:`Request`."""

    @abc.abstractmethod
    def status(self, id: int, error: int, params: bytes) -> bytes:
        """A status packet from ``id`` with ``error`` and ``params``."""

    @abc.abstractmethod
    def error_byte(self, alarm: int) -> int:
        """The status packet's error field for a servo whose alarm register holds ``alarm``."""

    @abc.abstractmethod
    def ping_params(self, mem: bytearray) -> bytes:
        """What a ping's status carries."""

    @abc.abstractmethod
    def init_table(self, mem: bytearray, model: int, joint=None) -> None:
        """Factory defaults (model number, limits, mode) in a new servo's memory."""

    @abc.abstractmethod
    def velocity_raw(self, rev_s: float) -> int:
        """A motor speed (rev/s) in the present-velocity register's unit."""

    @abc.abstractmethod
    def load_raw(self, fraction: float) -> int:
        """A load (signed fraction of the maximum) in the present-load register's unit."""

    #: Error fields of refusals: access (EEPROM while torque on), an unknown instruction.
    access_error = 0
    instruction_error = 0
    default_model = 0
    #: Layout names whose registers hold signed values.
    signed = ("goal", "position", "velocity", "load")

    def value(self, mem: bytearray, name: str) -> int:
        """The layout's register ``name`` as a number (the signed ones in two's complement; a family whose
        servos encode signs otherwise, e.g. Feetech's sign-magnitude, overrides this and :meth:`set_value`)."""
        address, size = self.layout[name]
        return get(mem, address, size, signed=name in self.signed)

    def set_value(self, mem: bytearray, name: str, value: int) -> None:
        """Store ``value`` in the layout's register ``name`` (see :meth:`value`)."""
        put(mem, *self.layout[name], value)


_FORMATS = {(1, False): "<B", (2, False): "<H", (4, False): "<I", (1, True): "<b", (2, True): "<h", (4, True): "<i"}
_MASK = {1: 0xFF, 2: 0xFFFF, 4: 0xFFFFFFFF}


def get(mem: bytearray, address: int, size: int, signed: bool = False) -> int:
    """A little-endian register of 1, 2 or 4 bytes."""
    return struct.unpack_from(_FORMATS[size, signed], mem, address)[0]


def put(mem: bytearray, address: int, size: int, value: int) -> None:
    """Store a little-endian register of 1, 2 or 4 bytes (two's complement for negative values)."""
    struct.pack_into(_FORMATS[size, False], mem, address, int(value) & _MASK[size])


@dataclass
class BusFaults:
    """Faults the bus emulator injects; counts are arm ticks (goal sync writes that moved the arm).

    ``silent_id`` stops answering from tick ``silent_after`` on (0: from the start)  -> servo_silent
    ``alarm_id`` sets ``alarm_bits`` (default 0x04, overheating) at ``alarm_after``    -> servo_overheat, ...
    ``overload_id`` reads full load and sets the overload bit at ``overload_after``    -> servo_overload
    ``corrupt_after`` every status packet from then on has a flipped checksum bit      -> bus_corrupt
    ``corrupt_every`` every Nth status packet is corrupted (the host rides through)
    ``disconnect_after`` the port closes                                               -> device_gone
    """

    silent_id: int | None = None
    silent_after: int = 0
    alarm_id: int | None = None
    alarm_after: int = 0
    alarm_bits: int = 0x04
    overload_id: int | None = None
    overload_after: int = 0
    overload_bits: int = 0x20
    corrupt_after: int | None = None
    corrupt_every: int = 0
    disconnect_after: int | None = None
    seed: int = 0

    def __post_init__(self):
        check_fault_fields(self, "bus faults")

    def active(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name.endswith(("_id", "corrupt_after", "corrupt_every", "disconnect_after"))
                and getattr(self, f.name) not in (None, 0)}


class BusEmulator(PtyServer):
    """The servos of a bus description on a pseudo-terminal, served from a background thread.

    ``codec``: a :class:`BusCodec` or a family name; ``description``: the
    :class:`BusDescription` whose ids, ticks and suction the emulated arm has
    (default: the rig's arm for that family); ``backend``: a ServoBackend or
    a planner Robot (default IdealServo); ``baud``: model the wire at this
    rate (None: unlimited); ``models``: ``{id: model number}`` (default: the
    description's, else the codec's default); ``limits``: ``{id: (min, max)}``
    ticks in the position-limit registers (default the codec's factory values); ``fast_read``: answer a
    Fast Sync Read (families that have one; False: ignore it, as older firmware does).
    ``start()`` returns the pty path (also ``.port``); ``events`` lists what happened.
    """

    label = "bus emulator"

    def __init__(self, codec, description: BusDescription | None = None, backend=None, *,
                 arm: ArmModel | None = None, baud: int | None = None, faults=None, models=None, limits=None,
                 fast_read: bool = True, verbose: bool = False):
        if isinstance(codec, str):
            if codec not in CODECS:
                raise ConfigError(f"BusEmulator(codec): expected one of {sorted(CODECS)}, got {codec!r}")
            codec = load_class(CODECS[codec])()
        self.codec = codec
        #: whether the servos answer a Fast Sync Read (Protocol 2.0 firmware that has it; False: like older
        #: firmware, they ignore the instruction and the host's read times out)
        self.fast_read = bool(fast_read) and hasattr(codec, "fast_status")
        self.bus = description or default_bus(codec.family)
        self._init_backend(backend, arm, baud, "BusEmulator")
        self.faults = faults if isinstance(faults, BusFaults) else BusFaults(**(faults or {}))
        suction = self.bus.suction.id if self.bus.suction.kind == "register" else None
        for name in ("silent_id", "alarm_id", "overload_id"):  # a fault on no servo would never happen, nor
            sid = getattr(self.faults, name)  # an alarm or a load on the suction's (the host reads the joints')
            joints_only = name != "silent_id"
            if sid is not None and sid not in (*self.bus.ids, *(() if joints_only else (suction,))):
                raise UnknownServoIdError(name, sid, self.bus.ids, codec.family, suction, joints_only)
        self.verbose = verbose
        self.events: list = []
        self._init_pty()
        self._rng = random.Random(self.faults.seed)
        self.mem: dict = {}
        for jm in self.bus.joints:
            self._add_servo(jm.id, (models or {}).get(jm.id, jm.model), jm, (limits or {}).get(jm.id))
        sm = self.bus.suction
        if sm.kind == "register" and sm.id not in self.mem:
            self._add_servo(sm.id, (models or {}).get(sm.id, sm.model), None, None)
        self.ticks = self.statuses = self.corrupted = 0
        self.suction = False

    def _add_servo(self, sid, model, joint, limits) -> None:
        mem = bytearray(self.codec.table_size)
        self.codec.init_table(mem, self.codec.default_model if model is None else model, joint)
        if limits is not None:
            for name, v in zip(("min_limit", "max_limit"), limits):
                put(mem, *self.codec.layout[name], v)
        self.mem[sid] = mem

    # ------------------------------------------------------------------ lifecycle (PtyServer)
    def _started(self, now: float) -> None:
        self._tx: list = []  # (due, bytes)
        self._wire_free = now
        self.backend.start(now)
        self._present(now)

    def _closed(self) -> None:
        self.backend.close()

    def _event(self, text: str) -> None:
        self.events.append((time.monotonic(), text))
        if self.verbose:
            print(f"bus emulator: {text}", file=sys.stderr, flush=True)

    def snapshot(self) -> dict:
        """The emulated arm and servos, for tests."""
        with self._lock:
            t, q, qd, suction, gripping = self.backend.state(time.monotonic())
            lay = self.codec.layout
            return {"time": t, "q": np.array(q), "suction": suction, "ticks": self.ticks, "statuses": self.statuses,
                    "corrupted": self.corrupted, "crc_errors": self.codec.crc_errors,
                    "torque": {i: get(m, *lay["torque"]) for i, m in self.mem.items()},
                    "goal": {i: self.codec.value(m, "goal") for i, m in self.mem.items()},
                    "mode": {i: get(m, *lay["mode"]) for i, m in self.mem.items()}}

    # ------------------------------------------------------------------ the servos
    def _answers(self, sid: int) -> bool:
        f = self.faults
        return sid in self.mem and not (f.silent_id == sid and self.ticks >= f.silent_after)

    def _status(self, sid: int, params: bytes = b"", error: int | None = None) -> bytes:
        if error is None:
            error = self.codec.error_byte(get(self.mem[sid], *self.codec.layout["alarm"]))
        return self.codec.status(sid, error, params)

    def _read(self, sid, address, length) -> bytes:
        return bytes(self.mem[sid][address:address + length])

    def _write(self, sid, address, data: bytes) -> int | None:
        """Store ``data``; the error field when the servo refuses it (None: accepted)."""
        mem, lay = self.mem[sid], self.codec.layout
        end = address + len(data)
        if end > len(mem):
            return self.codec.access_error
        if address < self.codec.eeprom_end and get(mem, *lay["torque"]):
            return self.codec.access_error
        mem[address:end] = data
        sm = self.bus.suction
        if sm.kind == "register" and sid == sm.id and address <= sm.address < end:
            on = get(mem, sm.address, sm.size) == sm.on
            if on != self.suction:
                self._event(f"suction {'on' if on else 'off'} (id {sid} register {sm.address})")
            self.suction = on
        return None

    def _handle(self, req: Request, now: float) -> list:
        """The status packets that answer ``req`` (none for broadcasts and silent ids)."""
        c, out = self.codec, []
        if req.kind == "sync_write":
            for sid, data in req.items:
                if self._answers(sid):
                    self._write(sid, req.address, data)
            goal = c.layout["goal"][0]
            if req.address <= goal < req.address + req.length:
                self._step(now)
            return out
        if req.kind == "sync_read":
            return [self._status(sid, self._read(sid, req.address, req.length)) for sid in req.items
                    if self._answers(sid)]
        if req.kind == "fast_sync_read" and self.fast_read:
            alarm = c.layout["alarm"]
            blocks = [(sid, c.error_byte(get(self.mem[sid], *alarm)), self._read(sid, req.address, req.length))
                      for sid in req.items if self._answers(sid)]
            return [c.fast_status(blocks, len(req.items), req.length)] if blocks else []
        if req.kind == "bulk_read":
            return [self._status(sid, self._read(sid, a, n)) for sid, a, n in req.items if self._answers(sid)]
        if req.id == c.broadcast or not self._answers(req.id):
            return out
        sid = req.id
        if req.kind == "ping":
            out.append(self._status(sid, c.ping_params(self.mem[sid])))
        elif req.kind == "read":
            out.append(self._status(sid, self._read(sid, req.address, req.length)))
        elif req.kind == "write":
            out.append(self._status(sid, b"", self._write(sid, req.address, req.data)))
        elif req.kind == "reboot":
            lay = c.layout
            put(self.mem[sid], *lay["alarm"], 0)
            put(self.mem[sid], *lay["torque"], 0)
            self._event(f"id {sid} rebooted: alarm cleared, torque off")
            out.append(self._status(sid))
        else:
            out.append(self._status(sid, b"", c.instruction_error))
        return out

    def _step(self, now: float) -> None:
        """Move the arm one control period towards the goals (only while every joint's torque is on)."""
        lay = self.codec.layout
        if not all(get(self.mem[jm.id], *lay["torque"]) for jm in self.bus.joints):
            return
        q = self.bus.to_rad([self.codec.value(self.mem[jm.id], "goal") for jm in self.bus.joints])
        q = np.clip(q, self.arm.q_min, self.arm.q_max)  # a goal just past a limit by rounding
        try:
            self.backend.setpoint(q, self.suction, now)
        except BackendError as e:
            self._event(f"the arm behind the bus failed: {e}")
            self.backend.hold(now)
        self.ticks += 1
        self._present(now)
        self._inject(now)

    def _present(self, now: float) -> None:
        """The present position, velocity and load registers from the arm's state."""
        lay, c = self.codec.layout, self.codec
        alarm = lay["alarm"]
        _, q, qd, _, _ = self.backend.state(now)
        for jm, ticks, rev_s in zip(self.bus.joints, self.bus.to_ticks(q), self.bus.rad_s_to_motor_rev_s(qd).tolist()):
            mem = self.mem[jm.id]
            c.set_value(mem, "position", ticks)
            c.set_value(mem, "velocity", c.velocity_raw(rev_s))
            overloaded = self.faults.overload_id == jm.id and get(mem, *alarm)
            c.set_value(mem, "load", c.load_raw(1.0 if overloaded else 0.0))

    def _inject(self, now: float) -> None:
        f, n, lay = self.faults, self.ticks, self.codec.layout
        for sid, after, bits, what in ((f.alarm_id, f.alarm_after, f.alarm_bits, "alarm"),
                                       (f.overload_id, f.overload_after, f.overload_bits, "overload")):
            if sid is not None and n == max(after, 1) and sid in self.mem:
                put(self.mem[sid], *lay["alarm"], bits)
                put(self.mem[sid], *lay["torque"], 0)
                self._event(f"injected: id {sid} {what} 0x{bits:02X} after {n} ticks, its torque off")
                self.backend.hold(now)
                self._present(now)
        if f.silent_id is not None and n == f.silent_after and n:
            self._event(f"injected: id {f.silent_id} stops answering after {n} ticks")
        if f.disconnect_after is not None and n == f.disconnect_after:
            self._event(f"injected: port closed after {n} ticks")
            self._flush(math.inf)
            self.disconnect()

    # ------------------------------------------------------------------ wire
    def _wire(self, start: float, nbytes: int) -> float:
        """When ``nbytes`` put on the wire at ``start`` (or once it is free) have been sent."""
        if not self.baud:
            return start
        begin = max(start, self._wire_free)
        self._wire_free = begin + wire_seconds(nbytes, self.baud)
        return self._wire_free

    def _reply(self, packets: list, start: float) -> None:
        """Queue the status packets answering one instruction: each crosses the wire in turn from ``start``,
        and they reach the pty together once the last has crossed (as a USB adapter hands over what it
        received in one transfer), so the host never sees a byte before the wire could have carried it."""
        f, out, due = self.faults, [], start
        for packet in packets:
            self.statuses += 1
            if (f.corrupt_after is not None and self.ticks >= f.corrupt_after) or \
                    (f.corrupt_every and self.statuses % f.corrupt_every == 0):
                b = bytearray(packet)
                b[-1] ^= 1 << self._rng.randrange(8)  # the checksum/CRC's last byte: the packet fails its check
                packet = bytes(b)
                self.corrupted += 1
            due = self._wire(start, len(packet))
            out.append(packet)
        if out:
            self._tx.append((due, b"".join(out)))

    def _flush(self, now: float) -> None:
        while self._tx and self._tx[0][0] <= now and self._master is not None:
            data = self._tx[0][1]
            try:
                n = os.write(self._master, data)
            except BlockingIOError:
                return
            if n < len(data):
                self._tx[0] = (self._tx[0][0], data[n:])
                return
            self._tx.pop(0)

    def _loop(self) -> None:
        if self.baud:
            fine_timer_slack()  # the wire's wake-ups on time (the default slack: up to 50 us late each)
        spin, listen = (self.spin_s, self.listen_s) if self.baud else (0.0, 0.0)
        listen_until = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self._tx:
                timeout = max(0.0, min(0.005, self._tx[0][0] - now - spin))
            else:
                timeout = 0.0 if now < listen_until else 0.005
            r, _, _ = select.select([self._master, self._wake_r], [], [], timeout)
            if spin and not r:
                with self._lock:
                    due = self._tx[0][0] if self._tx else None
                self._awake_until(due)  # (a fault injected meanwhile waits for no status packet)
            now = time.monotonic()
            with self._lock:
                if self._master is None:
                    return
                if self._master in r:
                    try:
                        data = os.read(self._master, 4096)
                    except (BlockingIOError, InterruptedError, OSError):
                        data = b""
                    for req in self.codec.feed(data):
                        # handled at once (the servos' own time is not modelled), answered from when its
                        # last byte has arrived and the wire is free
                        self._reply(self._handle(req, now), self._wire(now, req.size))
                        if self._stop.is_set():
                            return
                waiting = len(self._tx)
                self._flush(time.monotonic())
                replied = listen and len(self._tx) < waiting
            if replied:  # (the lock free: the yield may hand the core over for a moment)
                listen_until = self._listen_after_reply()
