"""Firmware emulator: speaks ``docs/serial-protocol.md`` on a pseudo-terminal.

The emulator stands where the arm's microcontroller stands. It opens a
pseudo-terminal (``os.openpty``), prints the slave's device path, and serves
the protocol until stopped; any pyserial client (``SerialRobot``) opens that
path as if it were ``/dev/ttyUSB0``. Behind the firmware sits a backend
(:mod:`hardware.backends`): an ideal first-order-lag servo, or any planner
``Robot`` such as the PyBullet twin (hardware in the loop).

In-process (tests)::

    with Emulator(IdealServo()) as emu:
        robot = SerialRobot(emu.port)

From the shell: ``rig emulate --ideal`` (the command line lives in
:mod:`scenarios.cli.emulate`, which also puts the twin behind the firmware;
:mod:`hardware` never imports the twin).

Fault injection (:class:`FaultConfig`, CLI flags, or a scenario ``[faults]``
table) happens "on the wire" or in the firmware, never in the host: what the
host sees is exactly what a bad cable, a slow link or a buggy firmware would
show it.
"""
from __future__ import annotations

import dataclasses
import operator
import os
import random
import select
import sys
import time
from dataclasses import dataclass

import numpy as np

from planner.arm import N_JOINTS, ArmModel

from . import protocol as P
from .backends import BackendError
from .errors import ConfigError
from .ptyserver import PtyServer, fine_timer_slack

DEFAULT_WATCHDOG_MS = 200
_LIMIT_TOL = 2e-6  # rad: a setpoint this far outside q_min..q_max is still applied (codec rounding)
def _floats(v) -> tuple:
    """A joint vector as a tuple of Python floats (an array's ``tolist`` is far cheaper than its items)."""
    return tuple(v.tolist()) if isinstance(v, np.ndarray) else tuple(v)


def check_fault_fields(cfg, where: str, seconds=()) -> None:
    """Every field of the fault dataclass ``cfg`` is None or a count >= 0 (seconds >= 0 for the fields
    named in ``seconds``); a :class:`ConfigError` naming ``where.field`` otherwise."""
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if v is None:
            continue
        if f.name in seconds:
            if not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0:
                raise ConfigError(f"{where}.{f.name}: expected seconds >= 0, got {v!r}")
        elif not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise ConfigError(f"{where}.{f.name}: expected an integer >= 0, got {v!r}")


@dataclass
class FaultConfig:
    """Faults the emulator injects. Counts are in received SETPOINT frames.

    ``None``/0 disables a fault. Faults that stop a run, and the host error
    each one produces (``HardwareFault.kind``):

    ``drop_after``           from the Nth setpoint on, every FEEDBACK is lost   -> feedback_timeout
    ``corrupt_after``        from the Nth setpoint on, every frame has a flipped byte -> link_corrupt
    ``latency``              every outgoing frame is delayed by this many seconds -> feedback_late
                             (from setpoint ``latency_after`` on; below the host's budget it only slows)
    ``stall_after``          the firmware goes silent (reads and sends nothing)  -> device_silent
                             for ``stall_for`` seconds (None: for good)
    ``disconnect_after``     the port closes mid-motion                         -> device_gone
    ``reset_after``          the firmware reboots (new boot id, torque and pump off,
                             unsolicited HELLO_REPLY)                            -> firmware_reset
    ``watchdog_trip_after``  incoming setpoints are lost until the watchdog trips -> watchdog
    ``fault_bits_after``     the firmware latches ``fault_bits`` (default servo_error) -> fault_bits
    ``sequence_jump_after``  FEEDBACK acknowledges a setpoint 17 ahead of the last   -> sequence_jump

    Sporadic faults the host rides through (counted in its metadata):
    ``drop_every`` (every Nth FEEDBACK lost: gaps and timeouts) and
    ``corrupt_every`` (every Nth outgoing frame gets a flipped byte: CRC errors).
    """

    drop_every: int = 0
    drop_after: int | None = None
    corrupt_every: int = 0
    corrupt_after: int | None = None
    latency: float = 0.0
    latency_after: int = 0
    stall_after: int | None = None
    stall_for: float | None = None
    disconnect_after: int | None = None
    reset_after: int | None = None
    watchdog_trip_after: int | None = None
    fault_bits_after: int | None = None
    fault_bits: int = P.FAULT_SERVO
    sequence_jump_after: int | None = None
    seed: int = 0

    def __post_init__(self):
        check_fault_fields(self, "faults", seconds=("latency", "stall_for"))
        if not 0 < self.fault_bits <= 0xFFFF:
            raise ConfigError(f"faults.fault_bits: expected a 16-bit mask > 0, got {self.fault_bits!r}")

    @classmethod
    def from_dict(cls, d: dict, source: str = "faults") -> "FaultConfig":
        """From a scenario table; unknown keys are errors that name ``source`` and the key."""
        if not isinstance(d, dict):
            raise ConfigError(f"{source}: expected a table of fault settings, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"{source}: unknown key(s) {', '.join(unknown)}; expected some of "
                              f"{', '.join(sorted(names))}")
        try:
            return cls(**d)
        except ConfigError as e:
            raise ConfigError(f"{source}: {e}") from e

    def active(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("seed", "fault_bits", "latency_after", "stall_for"):
                continue
            if v not in (None, 0, 0.0):
                out[f.name] = v
        return out


class Emulator(PtyServer):
    """The emulated firmware, served from a background thread on a pseudo-terminal.

    ``backend``: a :class:`ServoBackend` or any planner ``Robot`` (wrapped in
    :class:`RobotBackend`); default :class:`IdealServo`. ``baud``: emulate a
    UART at this rate in both directions (8N1, 10 bits a byte), None for
    unlimited. ``watchdog_ms``: default watchdog (a HELLO may ask for another).
    ``faults``: :class:`FaultConfig` or a dict. ``firmware_id``: reported in
    HELLO_REPLY. ``protocol_version`` and ``advertise_joints`` let tests play
    an incompatible firmware.

    ``start()`` returns the device path (also ``.port``); ``close()`` stops
    the thread and closes the pty. Use it as a context manager.
    ``snapshot()`` returns the firmware state for tests; ``events`` is a list
    of ``(time, text)`` of everything notable (faults injected, watchdog trips).
    """

    def __init__(self, backend=None, *, arm: ArmModel | None = None, baud: int | None = None,
                 watchdog_ms: int = DEFAULT_WATCHDOG_MS, faults=None, firmware_id: str = "rig-emulator 1",
                 protocol_version: int = P.PROTOCOL_VERSION, advertise_joints: int | None = None,
                 heartbeat_ms: int = 100, verbose: bool = False):
        self._init_backend(backend, arm, baud, "Emulator")
        if not isinstance(watchdog_ms, int) or not 10 <= watchdog_ms <= 60000:
            raise ConfigError(f"Emulator(watchdog_ms): expected 10..60000 ms, got {watchdog_ms!r}")
        self.default_watchdog_ms = watchdog_ms
        if faults is None:
            faults = FaultConfig()
        elif isinstance(faults, dict):
            faults = FaultConfig.from_dict(faults)
        self.faults = faults
        self.firmware_id = firmware_id
        self.protocol_version = protocol_version
        self.n_joints = advertise_joints or N_JOINTS
        # the limits check of every SETPOINT, as plain floats (``arm.within_limits(q, tol=2e-6)``, without
        # NumPy's per-call cost on six values)
        self._q_lo = (self.arm.q_min - _LIMIT_TOL).tolist()
        self._q_hi = (self.arm.q_max + _LIMIT_TOL).tolist()
        self._answer_from = None
        if not isinstance(heartbeat_ms, int) or heartbeat_ms < 0:
            raise ConfigError(f"Emulator(heartbeat_ms): expected an integer >= 0 (0: off), got {heartbeat_ms!r}")
        self.heartbeat_ms = heartbeat_ms
        self.verbose = verbose
        self.events: list = []
        self._init_pty()
        self._rng = random.Random(faults.seed)

    # ------------------------------------------------------------------ lifecycle (PtyServer)
    def _started(self, now: float) -> None:
        self._boot(now, announce=False)

    def _closed(self) -> None:
        self.backend.close()

    # ------------------------------------------------------------------ state
    def _boot(self, now: float, announce: bool) -> None:
        self.boot_id = self._rng.getrandbits(32)
        self.boot_time = now
        self.tx_seq = 0
        self.enabled = False
        self.streaming = False
        self.fault_bits = 0
        self.watchdog_ms = self.default_watchdog_ms
        self.last_setpoint_time = None
        self.last_setpoint_seq = 0
        self._parser = P.FrameParser()
        self._tx_queue: list = []  # (due_time, bytes)
        self._rx_queue: list = []  # (due_time, Frame)
        self._tx_free = self._rx_free = now
        self._next_heartbeat = now + self.heartbeat_ms / 1000.0
        if not hasattr(self, "setpoints"):
            self.setpoints = 0
            self.frames_in = self.frames_out = self.frames_dropped = self.frames_corrupted = 0
            self.feedback_out = 0
            self.stalled_until = None
            self.watchdog_trips = 0
            self.hold_q = None
            self._rx_lost = False
            self.backend.start(now)
        if announce:
            self._send(self._hello_reply(), now)

    def snapshot(self) -> dict:
        """Firmware state, for tests and the CLI's status line."""
        with self._lock:
            now = time.monotonic()
            t, q, qd, suction, gripping = self.backend.state(now)
            return {"time": t, "q": np.array(q), "qd": np.array(qd), "suction": suction, "gripping": gripping,
                    "enabled": self.enabled, "streaming": self.streaming, "fault_bits": self.fault_bits,
                    "faults": P.fault_names(self.fault_bits), "setpoints": self.setpoints,
                    "watchdog_ms": self.watchdog_ms, "watchdog_trips": self.watchdog_trips,
                    "boot_id": self.boot_id, "frames_in": self.frames_in, "frames_out": self.frames_out,
                    "frames_dropped": self.frames_dropped, "frames_corrupted": self.frames_corrupted,
                    "crc_errors": self._parser.crc_errors, "hold_q": None if self.hold_q is None else
                    self.hold_q.copy()}

    def _event(self, now: float, text: str) -> None:
        self.events.append((now, text))
        if self.verbose:
            print(f"emulator: {text}", file=sys.stderr, flush=True)

    # ------------------------------------------------------------------ wire
    def _hello_reply(self):
        n = self.n_joints
        qmin = list(self.arm.q_min[:n]) + [0.0] * max(0, n - N_JOINTS)
        qmax = list(self.arm.q_max[:n]) + [0.0] * max(0, n - N_JOINTS)
        return P.HelloReply(self.protocol_version, n, self.watchdog_ms, self.boot_id, tuple(qmin), tuple(qmax),
                            self.firmware_id)

    def _feedback(self, now: float):
        t, q, qd, suction, gripping = self.backend.state(now)
        return P.FeedbackMsg(int(round(t * 1e6)) & 0xFFFFFFFF, self.last_setpoint_seq, _floats(q), _floats(qd),
                             self._flags(suction, gripping), self.fault_bits)

    def _flags(self, suction, gripping) -> int:
        flags = (P.FLAG_SUCTION if suction else 0) | (P.FLAG_ENABLED if self.enabled else 0) \
            | (P.FLAG_STREAMING if self.streaming else 0)
        if gripping is not None:
            flags |= P.FLAG_GRIP_KNOWN | (P.FLAG_GRIPPING if gripping else 0)
        return flags

    def _heartbeat(self, now: float):
        t, _, _, suction, gripping = self.backend.state(now)
        return P.Heartbeat(int(round(t * 1e6)) & 0xFFFFFFFF, self.fault_bits, self._flags(suction, gripping))

    def _send(self, msg, now: float) -> None:
        t, payload = P.encode_payload(msg)
        data = P.encode_frame(t, self.tx_seq, payload, version=self.protocol_version)
        self.tx_seq = (self.tx_seq + 1) & 0xFF
        f = self.faults
        n = self.setpoints
        if t == P.FEEDBACK:
            self.feedback_out += 1
        if t == P.FEEDBACK and ((f.drop_every and self.feedback_out % f.drop_every == 0)
                                or (f.drop_after is not None and n >= f.drop_after)):
            self.frames_out += 1
            self.frames_dropped += 1
            return
        self.frames_out += 1
        if (f.corrupt_every and self.frames_out % f.corrupt_every == 0) or \
                (f.corrupt_after is not None and n >= f.corrupt_after):
            b = bytearray(data)
            i = self._rng.randrange(2, len(b))
            b[i] ^= 1 << self._rng.randrange(8)
            data = bytes(b)
            self.frames_corrupted += 1
        # the firmware answers the moment the frame it answers is in: the wire time of the reply starts then,
        # not when this Python emulator got round to it (its own processing time is not the firmware's)
        due = now if self._answer_from is None else min(now, self._answer_from)
        if f.latency and n >= f.latency_after:
            due += f.latency
        if self.baud:
            start = max(due, self._tx_free)
            due = start + P.wire_seconds(len(data), self.baud)
            self._tx_free = due
        self._tx_queue.append((due, data))

    def _flush_tx(self, now: float) -> None:
        q = self._tx_queue
        while q and q[0][0] <= now:
            data = q[0][1]
            try:
                written = os.write(self._master, data)
            except BlockingIOError:
                return  # host not reading: retry next loop
            if written < len(data):
                q[0] = (q[0][0], data[written:])
                return
            q.pop(0)

    # ------------------------------------------------------------------ firmware logic
    def _ack(self, frame, status: int, now: float) -> None:
        self._send(P.Ack(frame.type, frame.seq, status), now)

    def _latch(self, bits: int, now: float, why: str) -> None:
        self.backend.hold(now)
        self.hold_q = self.backend.state(now)[1]
        self.streaming = False
        self.fault_bits |= bits
        self._event(now, f"fault latched ({', '.join(P.fault_names(bits))}): {why}")
        self._send(self._feedback(now), now)

    def _handle(self, frame: P.Frame, now: float) -> None:
        self.frames_in += 1
        if frame.version != self.protocol_version:
            if frame.type == P.HELLO:
                self._send(self._hello_reply(), now)
            else:
                self._ack(frame, P.ST_VERSION, now)
            return
        if frame.version != P.PROTOCOL_VERSION:  # an emulator playing another version decodes it as ours
            frame = P.Frame(P.PROTOCOL_VERSION, frame.type, frame.seq, frame.payload)
        try:
            msg = P.decode_message(frame)
        except P.CodecError:
            known = frame.type in P.TYPE_NAMES
            self._ack(frame, P.ST_BAD_PAYLOAD if known else P.ST_UNKNOWN_TYPE, now)
            return
        t = frame.type
        if t == P.HELLO:
            if msg.watchdog_ms:
                if not 10 <= msg.watchdog_ms <= 60000:
                    self._ack(frame, P.ST_BAD_PAYLOAD, now)
                    return
                self.watchdog_ms = msg.watchdog_ms
            self._send(self._hello_reply(), now)
        elif t == P.ENABLE:
            if self.fault_bits:
                self._ack(frame, P.ST_FAULT_LATCHED, now)
            else:
                self.enabled = True
                self._ack(frame, P.ST_OK, now)
        elif t == P.DISABLE:
            self.backend.hold(now)
            self.enabled = self.streaming = False
            self._ack(frame, P.ST_OK, now)
        elif t == P.STOP:
            self.backend.hold(now)
            self.hold_q = self.backend.state(now)[1]
            self.streaming = False
            self._event(now, "STOP: holding position, suction unchanged")
            self._ack(frame, P.ST_OK, now)
        elif t == P.CLEAR_FAULT:
            if self.fault_bits:
                self._event(now, f"CLEAR_FAULT: cleared {', '.join(P.fault_names(self.fault_bits))}")
            self.fault_bits = 0
            self._ack(frame, P.ST_OK, now)
        elif t == P.GET_FEEDBACK:
            self._send(self._feedback(now), now)
        elif t == P.SETPOINT:
            self._setpoint(frame, msg, now)
        else:  # a firmware -> host type sent to the firmware
            self._ack(frame, P.ST_UNKNOWN_TYPE, now)

    def _setpoint(self, frame, msg, now: float) -> None:
        f = self.faults
        n = self.setpoints
        if f.watchdog_trip_after is not None and n >= f.watchdog_trip_after and not self.fault_bits:
            if not self._rx_lost:
                self._rx_lost = True
                self._event(now, f"injected: setpoints lost from #{n} on, until the watchdog trips")
            return
        if len(msg.q) != self.n_joints:
            self._ack(frame, P.ST_BAD_PAYLOAD, now)
            return
        if not self.enabled:
            self._ack(frame, P.ST_NOT_ENABLED, now)
            return
        self.last_setpoint_seq = frame.seq
        if f.sequence_jump_after is not None and n >= f.sequence_jump_after:
            self.last_setpoint_seq = (frame.seq + 17) & 0xFF
        if self.fault_bits:
            self._send(self._feedback(now), now)  # not applied: the host sees the latched fault
            return
        q = np.asarray(msg.q, dtype=float)
        if not (all(map(operator.le, self._q_lo, msg.q)) and all(map(operator.le, msg.q, self._q_hi))):
            j = int(np.argmax((q < self.arm.q_min - _LIMIT_TOL) | (q > self.arm.q_max + _LIMIT_TOL)))
            self._latch(P.FAULT_LIMIT, now, f"setpoint joint{j + 1} = {q[j]:.6f} rad outside "
                        f"[{self.arm.q_min[j]:.6f}, {self.arm.q_max[j]:.6f}]")
            return
        self.setpoints += 1
        self.last_setpoint_time = now
        self.streaming = True
        try:
            self.backend.setpoint(q, msg.suction, now)
        except BackendError as e:
            self._latch(P.FAULT_SERVO, now, str(e))
            return
        self._send(self._feedback(now), now)
        self._after_setpoint(now)

    def _after_setpoint(self, now: float) -> None:
        f, n = self.faults, self.setpoints
        if f.fault_bits_after is not None and n == f.fault_bits_after:
            self._latch(f.fault_bits, now, f"injected after {n} setpoints")
        if f.reset_after is not None and n == f.reset_after:
            self._event(now, f"injected: firmware reset after {n} setpoints")
            self.backend.reboot(now)
            self._boot(now, announce=True)
            self.setpoints = n + 1  # do not reset again
        if f.stall_after is not None and n == f.stall_after:
            self.stalled_until = float("inf") if f.stall_for is None else now + f.stall_for
            self._event(now, f"injected: firmware stalls after {n} setpoints"
                        + ("" if f.stall_for is None else f" for {f.stall_for} s"))
        if f.disconnect_after is not None and n == f.disconnect_after:
            self._event(now, f"injected: port closed (disconnect) after {n} setpoints")
            self._flush_tx(now + 1e9)
            self.disconnect()

    def _check_watchdog(self, now: float) -> None:
        if self.streaming and self.last_setpoint_time is not None and \
                now - self.last_setpoint_time > self.watchdog_ms / 1000.0:
            self.watchdog_trips += 1
            self._rx_lost = False
            self._latch(P.FAULT_WATCHDOG, now, f"no SETPOINT for {1000 * (now - self.last_setpoint_time):.0f} ms "
                        f"(watchdog {self.watchdog_ms} ms): holding position, suction unchanged")

    # ------------------------------------------------------------------ loop
    # (with a wire modelled: awake ``spin_s`` before a frame's last byte is due, in or out, and listening
    # ``listen_s`` after one is sent: PtyServer)
    def _wire_due(self):
        with self._lock:
            due = [q[0][0] for q in (self._tx_queue, self._rx_queue) if q]
        return min(due) if due else None

    def _sleep_for(self, now: float, listen_until: float) -> float:
        """How long the loop may sleep in select from ``now``: until ``spin_s`` before the next frame's last
        byte is due (with a wire model), 0 while listening with no frame queued, at most until the next
        heartbeat, at most 5 ms; during an injected stall (nothing is read or sent) until it ends."""
        timeout = 0.005
        if self.stalled_until is not None:
            return max(0.0, min(timeout, self.stalled_until - now))
        due = self._wire_due()
        if due is not None:
            timeout = max(0.0, min(timeout, due - now - (self.spin_s if self.baud else 0.0)))
        elif self.baud and now < listen_until:
            timeout = 0.0
        if self.heartbeat_ms:
            timeout = max(0.0, min(timeout, self._next_heartbeat - now))
        return timeout

    def _loop(self) -> None:
        if self.baud:
            fine_timer_slack()
        spin, listen = (self.spin_s, self.listen_s) if self.baud else (0.0, 0.0)
        listen_until = 0.0
        while not self._stop.is_set():
            timeout = self._sleep_for(time.monotonic(), listen_until)
            r, _, _ = select.select([self._master, self._wake_r], [], [], timeout)
            if spin and not r:
                self._awake_until(self._wire_due())
            now = time.monotonic()
            with self._lock:
                if self._master is None:
                    return
                data = b""
                if self._master in r:
                    try:
                        data = os.read(self._master, 4096)
                    except (BlockingIOError, InterruptedError):
                        data = b""
                    except OSError:  # EIO: nobody has the slave open (we keep it open, so rare)
                        data = b""
                if self.stalled_until is not None:
                    if now < self.stalled_until:
                        continue
                    self.stalled_until = None
                    self._event(now, "stall over")
                    self.last_setpoint_time = now if self.streaming else None
                if data:
                    for frame in self._parser.feed(data):
                        if self.baud:
                            start = max(now, self._rx_free)
                            self._rx_free = start + P.wire_seconds(frame.size, self.baud)
                            self._rx_queue.append((self._rx_free, frame))
                        else:
                            self._handle(frame, now)
                            if self._stop.is_set():
                                return
                while self._rx_queue and self._rx_queue[0][0] <= now:
                    self._answer_from, frame = self._rx_queue.pop(0)
                    try:
                        self._handle(frame, now)
                    finally:
                        self._answer_from = None
                    if self._stop.is_set():
                        return
                self._check_watchdog(now)
                if self.heartbeat_ms and now >= self._next_heartbeat and self.stalled_until is None:
                    self._next_heartbeat = max(self._next_heartbeat + self.heartbeat_ms / 1000.0, now)
                    self._send(self._heartbeat(now), now)
                waiting = len(self._tx_queue)
                self._flush_tx(now)
                replied = listen and len(self._tx_queue) < waiting
            if replied:  # (the lock free: the yield may hand the core over for a moment)
                listen_until = self._listen_after_reply()
