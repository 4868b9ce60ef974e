"""A planner ``Robot`` over the arm's serial protocol, on any pyserial URL.

``SerialRobot("/dev/ttyUSB0")``, ``SerialRobot("/dev/pts/7")`` (a ``rig
emulate`` pty), ``SerialRobot("socket://host:port")``: the port is opened with
``serial.serial_for_url`` and an exclusive lock, so two runs cannot share an
arm. The control thread reads the port itself while it waits for a reply: it
sleeps in ``select`` on the port's descriptor until bytes come or the deadline
passes (on a tty or pty, polling instead around when the FEEDBACK is
expected: see ``poll_before_s``), reads what is there and feeds a :class:`hardware.protocol.FrameParser`.
No reader thread: handing each frame from one over a queue cost a second
thread wake-up and a GIL hand-off per round trip (``benchmarks/bench_serial.py``
measures the link). Between ticks the OS buffers what arrives (a tty keeps
tens of kB: minutes of heartbeats while a port is held open idle). A plain POSIX
port (tty, pty) is read and written with ``os.read``/``os.write`` on the
descriptor pyserial opened; a port without a descriptor (``loop://``,
``rfc2217://``) is polled through ``read`` with a short port timeout. An I/O
error is kept and reported by every later call. Framing stays in
:mod:`hardware.protocol`.

One control tick, as the state machine drives it::

    read_feedback()     latest FEEDBACK (raises a pending fault); right after an unpaced wait_tick, the
                        one it took (bytes that came since are read at the next wait, not with a read
                        of their own: at 1 Mbaud that read is part of the round trip)
    send_setpoint(q,s)  one SETPOINT frame
    wait_tick()         wait for the FEEDBACK that answers it, then pace to the control period

Every fault is a :class:`hardware.errors.HardwareFault` (a planner
``RobotFault``) whose ``kind`` and message say what happened. Nothing here
ever commands the suction off: ``stop()`` sends STOP (hold, suction as is).
"""
from __future__ import annotations

import collections
import errno
import os
import select
import time

import numpy as np
import serial

try:
    from serial.serialposix import Serial as _PosixSerial
except ImportError:  # not a POSIX system
    _PosixSerial = None

from planner.arm import DEFAULT_ARM, N_JOINTS, ArmModel
from planner.robot import Feedback, Pacer, Robot, setpoint_list

from . import protocol as P
from .errors import ConfigError, HardwareFault
from .realtime import RealtimeThread, check_priority

#: seconds a read waits on a port without a descriptor to ``select`` on (loop://, rfc2217://)
_POLL = 0.005


class SerialRobot(Robot):
    """The arm (or ``rig emulate``) behind a serial link.

    ``url``: any pyserial URL or device path. ``baudrate``: line rate (a pty
    ignores it). ``control_period``: seconds per tick. ``feedback_timeout``:
    how long one tick waits for its FEEDBACK (default ``max(0.02, 2 *
    control_period)``); ``miss_budget``: consecutive ticks without it before a
    fault (default 10). ``watchdog_ms``: asked of the firmware in HELLO (0:
    keep its default, 200 ms). ``clear_faults``: on connect, clear faults the
    firmware latched (e.g. a watchdog trip of an earlier run); otherwise such a
    firmware refuses the run. ``pace``: sleep to the control period after each
    feedback (False: as fast as the link answers, for benchmarks).
    ``exclusive``: lock the port (default True). ``realtime``: a SCHED_FIFO
    priority (1-99) for the thread that connects, until close (0: off; see
    :mod:`hardware.realtime`).
    """

    name = "serial"

    def __init__(self, url: str, arm: ArmModel = DEFAULT_ARM, control_period: float = 0.01, *,
                 baudrate: int = 1_000_000, feedback_timeout: float | None = None, miss_budget: int = 10,
                 watchdog_ms: int = 0, handshake_timeout: float = 1.0, clear_faults: bool = False,
                 pace: bool = True, exclusive: bool = True, realtime: int = 0):
        if not isinstance(url, str) or not url:
            raise ConfigError(f"SerialRobot(url): expected a device path or pyserial URL, got {url!r}")
        if not (isinstance(control_period, (int, float)) and control_period > 0):
            raise ConfigError(f"SerialRobot(control_period): expected seconds > 0, got {control_period!r}")
        if feedback_timeout is None:
            feedback_timeout = max(0.02, 2.0 * control_period)
        if not feedback_timeout > 0:
            raise ConfigError(f"SerialRobot(feedback_timeout): expected seconds > 0, got {feedback_timeout!r}")
        if not isinstance(miss_budget, int) or miss_budget < 0:
            raise ConfigError(f"SerialRobot(miss_budget): expected an integer >= 0, got {miss_budget!r}")
        if not isinstance(watchdog_ms, int) or not (watchdog_ms == 0 or 10 <= watchdog_ms <= 60000):
            raise ConfigError(f"SerialRobot(watchdog_ms): expected 0 (firmware default) or 10..60000, got {watchdog_ms!r}")
        self.url = url
        self.arm = arm
        self.control_period = float(control_period)
        self.baudrate = int(baudrate)
        self.feedback_timeout = float(feedback_timeout)
        self.miss_budget = miss_budget
        self.watchdog_ms = watchdog_ms
        self.handshake_timeout = float(handshake_timeout)
        self.clear_faults = bool(clear_faults)
        self.pace = bool(pace)
        self.exclusive = bool(exclusive)
        self.realtime = check_priority(realtime, "SerialRobot(realtime)")
        self._rt = RealtimeThread(self.realtime)
        self._ser = None
        self._fd = self._raw = None
        self._running = False
        self.hello: P.HelloReply | None = None
        self._reset_counters()

    # ------------------------------------------------------------------ counters
    def _reset_counters(self):
        self._parser = P.FrameParser()
        #: parsed, not yet taken by _next: Frames, or FeedbackMsgs decoded as they were read
        self._frames: collections.deque = collections.deque()
        self._lost: BaseException | None = None  # the read error that ended the link
        self._tx_seq = 0
        self._sp_seq = None
        # when the FEEDBACK answering the last SETPOINT is expected (time.monotonic): sent at ``_t_sent``,
        # plus the round trip seen so far (a running mean; the wire time of the two frames to begin with)
        self._t_sent = self._due = 0.0
        self._rtt = P.wire_seconds(P.frame_size(P.SETPOINT) + P.frame_size(P.FEEDBACK), self.baudrate)
        self.frames_sent = 0
        self.bytes_out = 0
        self.bytes_in = 0
        self.timeouts = 0
        self.late_frames = 0
        self._pacer = Pacer(self.control_period)
        self.max_consecutive_misses = 0
        self._misses = 0
        self._fb: P.FeedbackMsg | None = None
        self._fb_time = None
        self._t_wrap = 0
        self._last_t_us = None
        self._window = self._window_start()
        self._fresh = False  # whether an unpaced wait_tick took its FEEDBACK just now (nothing written since)
        self.stop_acked = None

    @property
    def overruns(self) -> int:
        """Ticks that came more than a control period late (the pacing restarted from then)."""
        return self._pacer.overruns

    def _window_start(self) -> tuple:
        """The link's counters when the last tick got its FEEDBACK, for :meth:`_timeout_fault` (taken every
        tick: a tuple): ``(time.monotonic, bytes in, frames, CRC and length errors, late frames, gaps)``."""
        p = self._parser
        return time.monotonic(), self.bytes_in, p.frames, p.crc_errors + p.length_errors, self.late_frames, p.gaps

    def metadata(self) -> dict:
        p = self._parser
        h = self.hello
        return {"backend": self.name, "control_period": self.control_period, "port": self.url,
                "baudrate": self.baudrate, "protocol_version": P.PROTOCOL_VERSION,
                "firmware_id": h.firmware_id if h else None, "boot_id": h.boot_id if h else None,
                "watchdog_ms": h.watchdog_ms if h else None,
                "frames_sent": self.frames_sent, "frames_received": p.frames, "crc_errors": p.crc_errors,
                "length_errors": p.length_errors, "gaps": p.gaps, "gap_events": p.gap_events,
                "timeouts": self.timeouts, "late_frames": self.late_frames, "bytes_out": self.bytes_out,
                "bytes_in": self.bytes_in, "bytes_skipped": p.bytes_skipped, "overruns": self.overruns,
                "max_consecutive_misses": self.max_consecutive_misses, "realtime": self.realtime}

    @classmethod
    def metric_names(cls, n_blocks: int) -> frozenset:
        return frozenset(P.LINK_METRICS)

    def metrics(self) -> dict:
        """The link's health over the run (:data:`hardware.protocol.LINK_METRICS`), for ``[expect]``."""
        p = self._parser
        return {"feedback_misses": float(self.timeouts), "max_consecutive_misses": float(self.max_consecutive_misses),
                "link_gaps": float(p.gaps), "crc_errors": float(p.crc_errors + p.length_errors),
                "late_frames": float(self.late_frames)}

    # ------------------------------------------------------------------ port
    @property
    def connected(self) -> bool:
        """The port is open, the handshake done and no STOP went unanswered."""
        return self._ser is not None and self._running

    def _fault(self, kind: str, text: str) -> HardwareFault:
        return HardwareFault(f"serial {self.url}: {text}", kind=kind)

    def _open(self):
        try:
            ser = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.05, write_timeout=1.0,
                                        exclusive=self.exclusive)
        except serial.SerialException as e:
            if getattr(e, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK):  # pyserial keeps flock's errno
                raise self._fault("port_busy", "the port is in use by another process (exclusive lock held); "
                                  "stop the other rig run or client of this port first") from e
            raise self._fault("port_unavailable", f"cannot open the port: {e}") from e
        except (ValueError, OSError) as e:
            raise self._fault("port_unavailable", f"cannot open the port: {e}") from e
        return ser

    def _start_port(self):
        """Open the port with fresh counters; the control thread reads it from now on."""
        self._reset_counters()
        self._ser = self._open()
        try:
            self._fd = self._ser.fileno()
        except (AttributeError, OSError, ValueError, serial.SerialException):
            self._fd = None
        if self._fd is None:
            self._ser.timeout = _POLL
        # a plain POSIX port (a tty, a pty: pyserial opens it non-blocking) is read and written with os.read and
        # os.write on its descriptor: pyserial's read() and write() wrap each in a select() and Timeout objects
        self._raw = self._fd if _PosixSerial is not None and type(self._ser) is _PosixSerial else None

    def _read_some(self, timeout: float) -> bytes:
        """What the port has; when it has nothing, wait up to ``timeout`` s for bytes."""
        fd = self._raw
        if fd is not None:
            waited = timeout > 0
            if waited and not self._readable(fd, timeout):
                return b""
            try:
                data = os.read(fd, 4096)  # b"" when nothing is there (pyserial sets VMIN = VTIME = 0)
            except BlockingIOError:
                return b""
            if waited and not data:  # readable with nothing to read: a hang-up (pyserial's read() says the same)
                raise serial.SerialException("device reports readiness to read but returned no data "
                                             "(device disconnected or multiple access on port?)")
            return data
        ser = self._ser
        n = ser.in_waiting
        if n or timeout <= 0:
            return ser.read(n) if n else b""
        if self._fd is None:  # no descriptor to wait on: read() waits up to the port's own timeout
            head = ser.read(1)
            n = ser.in_waiting if head else 0
            return head + ser.read(n) if n else head
        if not select.select([self._fd], [], [], timeout)[0]:
            return b""
        return ser.read(ser.in_waiting or 1)  # readable with nothing waiting is a hang-up: read() raises it

    #: From this long (s) before the FEEDBACK that answers a SETPOINT is expected until ``poll_after_s``
    #: after, a wait for bytes polls instead of sleeping in select (:func:`hardware.wire.poll_wait`, as
    #: the servo-bus port does: 5 % of a 1 Mbaud round trip each wake-up). Bytes that come earlier still
    #: wake the sleep; 0 and 0: sleep throughout.
    poll_before_s = 3e-4
    poll_after_s = 1e-3

    def _readable(self, fd: int, timeout: float) -> bool:
        """Whether ``fd`` has bytes within ``timeout`` s: asleep in select, but polling around ``_due``."""
        end = time.monotonic() + timeout
        while True:
            now = time.monotonic()
            left = end - now
            if left <= 0:
                return False
            if select.select([fd], [], [], P.poll_wait(now, self._due, self.poll_before_s, self.poll_after_s, left))[0]:
                return True

    def _pull(self, timeout: float) -> None:
        """Parse what arrives within ``timeout`` s into ``_frames``. Raises device_gone on a read error, then on
        every later call (the same loss)."""
        if self._lost is None:
            try:
                data = self._read_some(timeout)
            except Exception as e:  # noqa: BLE001 - whatever the URL handler raises, the link is lost
                self._lost = e
            else:
                if data:
                    self.bytes_in += len(data)
                    msg = self._parser.feedback6(data)  # this tick's FEEDBACK read as it came: decoded at once
                    if msg is None:
                        self._frames.extend(self._parser.feed(data))
                    else:
                        self._frames.append(msg)
                return
        e = self._lost
        raise self._fault("device_gone", f"the device went away ({type(e).__name__}: {e})") from e

    def _write(self, msg, what: str) -> int:
        return self._write_frame(P.encode_message(msg, self._tx_seq), what)

    def _write_frame(self, data: bytes, what: str) -> int:
        """Write one frame encoded with sequence number ``_tx_seq``; returns that number."""
        seq = self._tx_seq
        try:
            rest = data
            if self._raw is not None:
                try:
                    rest = data[os.write(self._raw, data):]
                except BlockingIOError:
                    pass
            if rest:  # what did not fit in the output buffer: pyserial waits for it with its write timeout
                self._ser.write(rest)
        except (serial.SerialException, OSError) as e:
            raise self._fault("device_gone", f"the device went away: writing {what} failed: {e}") from e
        self._tx_seq = (seq + 1) & 0xFF
        self._fresh = False
        self.frames_sent += 1
        self.bytes_out += len(data)
        return seq

    # ------------------------------------------------------------------ frames
    def _next(self, timeout: float):
        """The next decoded message (or None on timeout). Raises device_gone on a read error."""
        frames = self._frames
        if not frames:
            deadline = time.monotonic() + timeout
            self._pull(timeout)
            while not frames:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._pull(left)
        frame = frames.popleft()
        if type(frame) is P.FeedbackMsg:  # decoded as it was read (FrameParser.feedback6)
            return frame
        if frame.version != P.PROTOCOL_VERSION:
            if frame.type == P.HELLO_REPLY:
                raise self._fault("handshake", f"the firmware speaks protocol version {frame.version}, "
                                  f"this host speaks {P.PROTOCOL_VERSION}")
            return ("bad_version", frame)
        try:
            return P.decode_message(frame)
        except P.CodecError as e:
            return ("bad_payload", frame, e)

    def _fb_seconds(self, t_us: int) -> float:
        if self._last_t_us is not None and t_us < self._last_t_us:
            if self._last_t_us - t_us > 2**31:
                self._t_wrap += 2**32
            elif self._running:
                raise self._fault("firmware_reset", f"the firmware clock went backwards from "
                                  f"{self._last_t_us / 1e6:.6f} s to {t_us / 1e6:.6f} s: the firmware restarted")
        self._last_t_us = t_us
        return (self._t_wrap + t_us) / 1e6

    def _check_faults(self, bits: int, where: str):
        if bits and self._running:
            names = ", ".join(P.fault_names(bits))
            if bits & P.FAULT_WATCHDOG:
                raise self._fault("watchdog", f"{where} reports the firmware watchdog fault ({names}): it saw no "
                                  f"SETPOINT for {self.hello.watchdog_ms} ms and holds position with the suction "
                                  f"as it was; check the arm, then clear it: rig clear-faults --port {self.url}")
            raise self._fault("fault_bits", f"{where} reports firmware fault bits 0x{bits:04X} ({names}); the "
                              "firmware holds position: clear the cause, then the fault (rig clear-faults --port "
                              f"{self.url})")

    def _dispatch(self, msg):
        """Apply one message from the firmware during a run."""
        if isinstance(msg, P.FeedbackMsg):
            t = self._fb_seconds(msg.time_us)
            if self._sp_seq is not None and self._running:
                ahead = (msg.ack_seq - self._sp_seq) & 0xFF
                if 0 < ahead < 128:
                    raise self._fault("sequence_jump", f"FEEDBACK acknowledges SETPOINT #{msg.ack_seq} but the last "
                                      f"one sent was #{self._sp_seq}: the firmware's sequence jumped")
                if ahead:
                    self.late_frames += 1
            self._fb, self._fb_time = msg, t
            if msg.faults:
                self._check_faults(msg.faults, f"FEEDBACK #{msg.ack_seq}")
        elif isinstance(msg, P.Heartbeat):
            self._fb_seconds(msg.time_us)
            self._check_faults(msg.faults, "HEARTBEAT")
        elif isinstance(msg, P.HelloReply):
            if self._running and self.hello is not None and msg.boot_id != self.hello.boot_id:
                raise self._fault("firmware_reset", f"the firmware rebooted (HELLO_REPLY with boot id "
                                  f"0x{msg.boot_id:08X}, was 0x{self.hello.boot_id:08X}); torque and pump are off "
                                  "after a reboot: check the arm before a new run")
        elif isinstance(msg, P.Ack):
            if msg.status != P.ST_OK and self._running:
                hint = " (torque is off: was the firmware reset?)" if msg.status == P.ST_NOT_ENABLED else ""
                raise self._fault("refused", f"the firmware refused {P.type_name(msg.acked_type)} "
                                  f"#{msg.acked_seq}: {msg.status_name}{hint}")

    def _request(self, msg, what: str, match, timeout: float, retries: int = 0, kind: str = "handshake"):
        """Send ``msg`` and return the first reply for which ``match(reply)`` is true."""
        seen = []
        for attempt in range(retries + 1):
            seq = self._write(msg, what)
            deadline = time.monotonic() + timeout
            while True:
                reply = self._next(deadline - time.monotonic())
                if reply is None:
                    break
                if match(reply, seq):
                    return reply
                seen.append(reply)
                if isinstance(reply, P.FeedbackMsg):
                    self._fb, self._fb_time = reply, self._fb_seconds(reply.time_us)
        names = sorted({r[0] if type(r) is tuple else type(r).__name__ for r in seen})  # (a message is a named tuple)
        hint = ""
        if any(isinstance(r, P.Hello) for r in seen):
            hint = "; it echoed our own HELLO back: the port is a loopback (loop://), not a firmware"
        elif not self.bytes_in:
            hint = (f"; not a single byte came back: is the firmware (or `rig emulate`) serving this port, "
                    f"at {self.baudrate} baud?")
        raise self._fault(kind, f"no reply to {what} within {timeout:.2f} s x {retries + 1} "
                          f"({self.bytes_in} bytes, {self._parser.frames} frames received: {names or 'none'}, "
                          f"{self._parser.crc_errors} CRC errors){hint}")

    @staticmethod
    def _is_ack(msg_type):
        return lambda r, seq: isinstance(r, P.Ack) and r.acked_type == msg_type and r.acked_seq == seq

    # ------------------------------------------------------------------ Robot API
    def connect(self) -> None:
        """Open the port and handshake (HELLO, limits, faults, ENABLE); does nothing while the port is open."""
        if self._ser is not None:
            return
        with self._rt.entered():  # before the port: a priority the system refuses touches nothing
            self._start_port()
        try:
            self._ser.reset_input_buffer()
            self._handshake()
        except BaseException:
            self.close()
            raise

    def _handshake(self):
        hello = self._request(P.Hello(N_JOINTS, self.watchdog_ms), "HELLO",
                              lambda r, s: isinstance(r, P.HelloReply), self.handshake_timeout, retries=2)
        if hello.n_joints != N_JOINTS:
            raise self._fault("handshake", f"HELLO_REPLY.n_joints: the firmware ({hello.firmware_id!r}) drives "
                              f"{hello.n_joints} joints, the arm model {self.arm.name!r} has {N_JOINTS}")
        for j in range(N_JOINTS):
            lo, hi = hello.q_min[j], hello.q_max[j]
            if self.arm.q_min[j] < lo - 2e-6 or self.arm.q_max[j] > hi + 2e-6:
                raise self._fault("handshake", f"HELLO_REPLY joint limits: joint{j + 1} of the arm model "
                                  f"{self.arm.name!r} allows [{np.degrees(self.arm.q_min[j]):.2f}, "
                                  f"{np.degrees(self.arm.q_max[j]):.2f}] deg but the firmware enforces "
                                  f"[{np.degrees(lo):.2f}, {np.degrees(hi):.2f}] deg")
        if self.feedback_timeout >= hello.watchdog_ms / 2000.0:
            raise ConfigError(f"serial {self.url}: feedback_timeout {self.feedback_timeout * 1000:.0f} ms is not below "
                              f"half the firmware watchdog ({hello.watchdog_ms} ms): one lost FEEDBACK would pause "
                              "the setpoint stream long enough to trip the watchdog; use a feedback_timeout <= "
                              f"{hello.watchdog_ms / 2000.0 * 0.8:.3f} s or ask for a longer watchdog (watchdog_ms=...)")
        self.hello = hello
        fb = self._request(P.Empty(P.GET_FEEDBACK), "GET_FEEDBACK", lambda r, s: isinstance(r, P.FeedbackMsg),
                           self.handshake_timeout, retries=1)
        if fb.faults:
            names = ", ".join(P.fault_names(fb.faults))
            if not self.clear_faults:
                raise self._fault("fault_latched", f"the firmware has latched fault(s) {names} and refuses a new "
                                  f"run until they are cleared: check the arm, then run rig clear-faults --port "
                                  f"{self.url} (from Python: SerialRobot(..., clear_faults=True))")
            self._request(P.Empty(P.CLEAR_FAULT), "CLEAR_FAULT", self._is_ack(P.CLEAR_FAULT), self.handshake_timeout)
            fb = self._request(P.Empty(P.GET_FEEDBACK), "GET_FEEDBACK", lambda r, s: isinstance(r, P.FeedbackMsg),
                               self.handshake_timeout, retries=1)
        ack = self._request(P.Empty(P.ENABLE), "ENABLE", self._is_ack(P.ENABLE), self.handshake_timeout)
        if ack.status == P.ST_FAULT_LATCHED:
            raise self._fault("fault_latched", f"the firmware refused ENABLE: a fault is latched; check the arm, "
                              f"then run rig clear-faults --port {self.url} (from Python: SerialRobot(..., clear_faults=True))")
        if ack.status != P.ST_OK:
            raise self._fault("refused", f"the firmware refused ENABLE: {ack.status_name}")
        self._fb = fb
        self._fb_time = self._fb_seconds(fb.time_us)
        self._running = True
        self._misses = 0
        self._window = self._window_start()

    def _drain(self):
        """Dispatch every frame there is, reading the port once each time none is left, until it has no more."""
        frames = self._frames
        while True:
            if not frames:
                self._pull(0)
                if not frames:
                    return
            self._dispatch(self._next(0))

    def read_feedback(self) -> Feedback:
        self.require_connected()
        if self._fresh:  # an unpaced wait_tick has just read this tick's FEEDBACK: what came since, next tick
            self._fresh = False
            while self._frames:
                self._dispatch(self._next(0))
        else:
            self._drain()
        fb = self._fb
        return Feedback(time=self._fb_time, q=np.array(fb.q), qd=np.array(fb.qd), suction=fb.suction,
                        gripping=fb.gripping, faults=P.fault_names(fb.faults),
                        extra={"ack_seq": float(fb.ack_seq), "fw_enabled": float(bool(fb.flags & P.FLAG_ENABLED))})

    def send_setpoint(self, q, suction: bool) -> None:
        self.require_connected()
        self._sp_seq = self._write_frame(P.encode_setpoint(setpoint_list(self.arm, q), suction,
                                                           self._tx_seq), "SETPOINT")
        self._t_sent = t = time.monotonic()
        self._due = t + self._rtt

    def wait_tick(self) -> None:
        self.require_connected()
        target = self._sp_seq
        deadline = time.monotonic() + self.feedback_timeout
        got = target is None
        while not got:
            msg = self._next(deadline - time.monotonic())
            if msg is None:
                break
            self._dispatch(msg)
            got = isinstance(msg, P.FeedbackMsg) and msg.ack_seq == target
        if got:
            if target is not None:  # the round trip of this SETPOINT (one slow tick counts at most 4x the mean)
                self._rtt = P.rtt_mean(self._rtt, time.monotonic() - self._t_sent)
            self._misses = 0
            self._window = self._window_start()
            self._fresh = not self.pace  # paced, the pacer's sleep lets frames come: read_feedback reads them
        else:
            self.timeouts += 1
            self._misses += 1
            self.max_consecutive_misses = max(self.max_consecutive_misses, self._misses)
            if self._misses > self.miss_budget:
                raise self._timeout_fault()
        if self.pace:
            self._pacer.wait()

    def _timeout_fault(self) -> HardwareFault:
        (t0, bytes0, frames0, crc0, late0, gaps0), p = self._window, self._parser
        span = time.monotonic() - t0
        nbytes, frames = self.bytes_in - bytes0, p.frames - frames0
        crc = p.crc_errors + p.length_errors - crc0
        late = self.late_frames - late0
        gaps = p.gaps - gaps0
        what = (f"{self._misses} consecutive ticks without the FEEDBACK answering them "
                f"(budget {self.miss_budget}, {self.feedback_timeout * 1000:.0f} ms each, {span:.2f} s, "
                f"last SETPOINT #{self._sp_seq})")
        if late:
            return self._fault("feedback_late", f"{what}: {late} FEEDBACK frames arrived answering older "
                               "setpoints; the link or firmware is slower than the control period")
        if frames == 0 and crc == 0:
            return self._fault("device_silent", f"{what}: not a single frame ({nbytes} stray bytes) from the "
                               "device in that time, not even a HEARTBEAT; the firmware is stalled, powered off "
                               "or its TX line is broken")
        if frames == 0 and crc:
            return self._fault("link_corrupt", f"{what}: {nbytes} bytes arrived but {crc} frames failed their "
                               "CRC and none was valid; check the cable, ground and baud rate")
        return self._fault("feedback_timeout", f"{what}: the firmware is alive ({frames} frames, e.g. "
                           f"heartbeats) but its FEEDBACK frames are lost ({gaps} sequence numbers missing, "
                           f"{crc} CRC errors)")

    def latched_faults(self) -> tuple:
        """Open the port and ask the firmware (HELLO, GET_FEEDBACK) which faults it has latched, without
        enabling torque; the port stays open for :meth:`clear_fault`. The names, () when none."""
        if self._ser is None:
            self._start_port()
            try:
                self.hello = self._request(P.Hello(N_JOINTS, self.watchdog_ms), "HELLO",
                                           lambda r, s: isinstance(r, P.HelloReply), self.handshake_timeout,
                                           retries=2)
            except BaseException:
                self.close()
                raise
        fb = self._request(P.Empty(P.GET_FEEDBACK), "GET_FEEDBACK", lambda r, s: isinstance(r, P.FeedbackMsg),
                           self.handshake_timeout, retries=1)
        return P.fault_names(fb.faults)

    def clear_fault(self) -> None:
        """Send CLEAR_FAULT (after checking the arm) without a full reconnect."""
        self.require_connected(self._ser is not None, "clear_fault() needs an open port")
        self._request(P.Empty(P.CLEAR_FAULT), "CLEAR_FAULT", self._is_ack(P.CLEAR_FAULT), self.handshake_timeout,
                      kind="no_reply")

    def stop(self) -> None:
        """Send STOP (hold position, suction unchanged). Best effort: never raises on a dead link."""
        if self._ser is None:
            return
        was = self._running
        self._running = False  # no fault raising from here on
        try:
            ack = self._request(P.Empty(P.STOP), "STOP", self._is_ack(P.STOP), 0.2, kind="no_reply")
            self.stop_acked = ack.status == P.ST_OK
        except HardwareFault:
            self.stop_acked = False
        self._running = was and self.stop_acked
        self._sp_seq = None
        self._pacer.reset()

    def close(self) -> None:
        if self._ser is None:
            return
        try:
            if self._running:
                self.stop()
        finally:
            self._running = False
            try:
                self._ser.close()
            except Exception:  # noqa: BLE001 - closing a dead port
                pass
            self._ser = None
            self._fd = self._raw = None
            self._rt.leave()
