"""Frame codec of the arm's serial protocol (``docs/serial-protocol.md``).

Pure functions and a pure streaming parser: no port I/O here, so the codec
is tested on its own and the same bytes serve the host, the emulator and any
firmware test bench (DynamixelSDK keeps ``protocol2_packet_handler`` apart
from ``port_handler`` for the same reason).

Frame layout, little-endian::

    +------+------+---------+------+-----+--------+---------+--------+
    | 0xAA | 0x55 | version | type | seq | length | payload | CRC-16 |
    |  1   |  1   |    1    |  1   |  1  | 2 (LE) | length  | 2 (LE) |
    +------+------+---------+------+-----+--------+---------+--------+

The CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no
final xor; check value ``0x29B1`` for ``b"123456789"``) over everything after
the two sync bytes: version, type, seq, length and payload.

Units on the wire: joint angles int32 micro-radians, joint velocities int32
micro-radians per second, firmware time uint32 microseconds (wraps after
about 71.6 minutes), watchdog uint16 milliseconds.
"""
from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .errors import CodecError
from .wire import poll_wait, rtt_mean, wire_rate, wire_seconds  # noqa: F401 - the link's timing, as before

SYNC = b"\xAA\x55"
PROTOCOL_VERSION = 1
MAX_PAYLOAD = 240
HEADER_SIZE = 7           # sync(2) version type seq length(2)
OVERHEAD = HEADER_SIZE + 2  # + CRC
MAX_FRAME = OVERHEAD + MAX_PAYLOAD
MAX_FIRMWARE_ID = 32
URAD = 1e-6
#: The serial link's own metrics of a run (:meth:`hardware.serial_robot.SerialRobot.metrics`), so that a
#: scenario can bound them (``[expect] feedback_misses <= 5``): ticks whose FEEDBACK did not come in
#: time, the most in a row, sequence numbers missing from the firmware's frames, frames that failed
#: their CRC or length, FEEDBACK frames that answered an older setpoint.
LINK_METRICS = ("feedback_misses", "max_consecutive_misses", "link_gaps", "crc_errors", "late_frames")

# Message types. Host -> firmware below 0x40, firmware -> host from 0x80.
HELLO = 0x01
ENABLE = 0x02
DISABLE = 0x03
SETPOINT = 0x04
STOP = 0x05
CLEAR_FAULT = 0x06
GET_FEEDBACK = 0x07
HELLO_REPLY = 0x81
FEEDBACK = 0x82
ACK = 0x83
HEARTBEAT = 0x84

TYPE_NAMES = {
    HELLO: "HELLO", ENABLE: "ENABLE", DISABLE: "DISABLE", SETPOINT: "SETPOINT", STOP: "STOP",
    CLEAR_FAULT: "CLEAR_FAULT", GET_FEEDBACK: "GET_FEEDBACK",
    HELLO_REPLY: "HELLO_REPLY", FEEDBACK: "FEEDBACK", ACK: "ACK", HEARTBEAT: "HEARTBEAT",
}
EMPTY_TYPES = (ENABLE, DISABLE, STOP, CLEAR_FAULT, GET_FEEDBACK)

# ACK status codes.
ST_OK = 0
ST_FAULT_LATCHED = 1
ST_BAD_PAYLOAD = 2
ST_NOT_ENABLED = 3
ST_LIMIT = 4
ST_UNKNOWN_TYPE = 5
ST_VERSION = 6
STATUS_NAMES = {
    ST_OK: "OK", ST_FAULT_LATCHED: "FAULT_LATCHED", ST_BAD_PAYLOAD: "BAD_PAYLOAD",
    ST_NOT_ENABLED: "NOT_ENABLED", ST_LIMIT: "LIMIT", ST_UNKNOWN_TYPE: "UNKNOWN_TYPE",
    ST_VERSION: "VERSION",
}

# FEEDBACK state flags.
FLAG_SUCTION = 0x01       # pump/valve on
FLAG_GRIPPING = 0x02      # vacuum sensed (a block is held)
FLAG_GRIP_KNOWN = 0x04    # the firmware has a vacuum sensor (else FLAG_GRIPPING means nothing)
FLAG_ENABLED = 0x08       # torque on
FLAG_STREAMING = 0x10     # watchdog armed (setpoints are being streamed)

# SETPOINT flags.
SP_SUCTION = 0x01

# FEEDBACK fault bits (all latch until CLEAR_FAULT).
FAULT_WATCHDOG = 0x0001
FAULT_LIMIT = 0x0002
FAULT_SERVO = 0x0004
FAULT_OVERHEAT = 0x0008
FAULT_VACUUM = 0x0010
FAULT_ESTOP = 0x0020
FAULT_NAMES = {
    FAULT_WATCHDOG: "watchdog", FAULT_LIMIT: "setpoint_limit", FAULT_SERVO: "servo_error",
    FAULT_OVERHEAT: "overheat", FAULT_VACUUM: "vacuum_lost", FAULT_ESTOP: "estop",
}


def type_name(t: int) -> str:
    return TYPE_NAMES.get(t, f"0x{t:02X}")


def fault_names(bits: int) -> tuple:
    """Names of the set fault bits, in bit order; unknown bits as ``bitN``."""
    if not bits:
        return ()
    return tuple(FAULT_NAMES.get(1 << i, f"bit{i}") for i in range(16) if bits & (1 << i))


def crc16(data) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (``binascii.crc_hqx`` with init 0xFFFF)."""
    return binascii.crc_hqx(data, 0xFFFF)


# --------------------------------------------------------------------------- frames

class Frame(NamedTuple):
    """One decoded frame: header fields and the raw payload. A named tuple, as :class:`FeedbackMsg` is: a host at
    1 Mbaud parses one of each per round trip, and a frozen dataclass is several times slower to build."""

    version: int
    type: int
    seq: int
    payload: bytes

    @property
    def name(self) -> str:
        return type_name(self.type)

    @property
    def size(self) -> int:
        return OVERHEAD + len(self.payload)


_HEADER = struct.Struct("<BBBH")
_CRC = struct.Struct("<H")


def encode_frame(msg_type: int, seq: int, payload: bytes = b"", version: int = PROTOCOL_VERSION) -> bytes:
    """Bytes of one frame. Raises :class:`CodecError` on a field out of range."""
    if not (type(version) is int and type(msg_type) is int and type(seq) is int
            and 0 <= version <= 0xFF and 0 <= msg_type <= 0xFF and 0 <= seq <= 0xFF):
        for name, value in (("version", version), ("type", msg_type), ("seq", seq)):
            if not isinstance(value, (int, np.integer)) or not 0 <= value <= 0xFF:
                raise CodecError(f"encode_frame: {name} must be an int in 0..255, got {value!r}")
    if type(payload) is not bytes:
        payload = bytes(payload)
    if len(payload) > MAX_PAYLOAD:
        raise CodecError(f"encode_frame({type_name(msg_type)}): payload is {len(payload)} bytes, "
                         f"the maximum is {MAX_PAYLOAD}")
    body = _HEADER.pack(version, msg_type, seq, len(payload)) + payload
    return SYNC + body + _CRC.pack(binascii.crc_hqx(body, 0xFFFF))


def decode_frame(data) -> Frame:
    """Decode exactly one frame from ``data``. Raises :class:`CodecError` on anything wrong."""
    data = bytes(data)
    if len(data) < OVERHEAD:
        raise CodecError(f"decode_frame: {len(data)} bytes is shorter than the {OVERHEAD}-byte minimum frame")
    if data[:2] != SYNC:
        raise CodecError(f"decode_frame: expected sync bytes AA 55, got {data[:2].hex(' ').upper()}")
    version, msg_type, seq, length = struct.unpack_from("<BBBH", data, 2)
    if length > MAX_PAYLOAD:
        raise CodecError(f"decode_frame: length field {length} exceeds the maximum payload {MAX_PAYLOAD}")
    if len(data) != OVERHEAD + length:
        raise CodecError(f"decode_frame({type_name(msg_type)}): length field says a {OVERHEAD + length}-byte "
                         f"frame, got {len(data)} bytes")
    body = data[2:HEADER_SIZE + length]
    (crc_rx,) = struct.unpack_from("<H", data, HEADER_SIZE + length)
    crc = crc16(body)
    if crc != crc_rx:
        raise CodecError(f"decode_frame({type_name(msg_type)}): CRC mismatch, computed 0x{crc:04X}, "
                         f"frame carries 0x{crc_rx:04X}")
    return Frame(version, msg_type, seq, data[HEADER_SIZE:HEADER_SIZE + length])


def seek_sync(buf: bytearray, sync: bytes) -> tuple[int, bool]:
    """Drop the bytes before the first ``sync`` in ``buf``: ``(bytes dropped, found)``. Without a ``sync``
    the tail that may be its start (it may pair with the next chunk) is kept. Shared by the frame parsers
    of the rig's protocol and of the servo buses."""
    i = buf.find(sync)
    if i < 0:
        keep = next((k for k in range(min(len(sync) - 1, len(buf)), 0, -1) if buf.endswith(sync[:k])), 0)
        dropped = len(buf) - keep
        del buf[:dropped]
        return dropped, False
    del buf[:i]
    return i, True


def _frame_at(buf, start: int):
    """The candidate frame at ``start`` of ``buf`` (a sync found there): a :class:`Frame`, ``"short"`` (more
    bytes needed), ``"badlen"`` (a length over :data:`MAX_PAYLOAD`) or ``"bad"`` (its CRC fails)."""
    if len(buf) - start < HEADER_SIZE:
        return "short"
    length = buf[start + 5] | (buf[start + 6] << 8)
    if length > MAX_PAYLOAD:
        return "badlen"
    end = start + OVERHEAD + length
    if len(buf) < end:
        return "short"
    body = bytes(buf[start + 2:end - 2])
    if binascii.crc_hqx(body, 0xFFFF) != (buf[end - 2] | (buf[end - 1] << 8)):
        return "bad"
    return Frame(body[0], body[1], body[2], body[5:])


class FrameParser:
    """Streaming frame parser over arbitrary byte chunks.

    ``feed(chunk)`` returns the complete, CRC-valid frames found so far, in
    order. Garbage between frames is skipped; a bad CRC or an impossible
    length discards only the first sync byte, so a good frame that starts
    inside the bad one is still found. While the frame at the head of the
    buffer is incomplete, a complete valid frame further on proves the head
    was noise and is delivered at once (no waiting for a bogus length),
    unless that frame lies inside the head's payload and the head's header is
    plausible (:func:`plausible_header`): then it may be bytes of the head's
    payload that look like a frame, and the head is waited for (its CRC then
    decides; until enough bytes come, the frames inside wait with it).

    Counters: ``frames`` (good frames), ``crc_errors``, ``length_errors``,
    ``bytes_skipped`` (garbage and discarded candidates), ``gaps`` (missing
    sequence numbers, mod 256, over all frames received) and ``gap_events``.
    """

    def __init__(self):
        self._buf = bytearray()
        self.frames = 0
        self.crc_errors = 0
        self.length_errors = 0
        self.bytes_skipped = 0
        self.gaps = 0
        self.gap_events = 0
        self.last_seq: int | None = None

    def reset_sequence(self) -> None:
        """Forget the last sequence number (after a reconnect or a firmware reboot)."""
        self.last_seq = None

    def counters(self) -> dict:
        return {"frames": self.frames, "crc_errors": self.crc_errors, "length_errors": self.length_errors,
                "bytes_skipped": self.bytes_skipped, "gaps": self.gaps, "gap_events": self.gap_events}

    def _check(self, start: int):
        """Candidate at ``start`` of the buffer (sync found there): see :func:`_frame_at`."""
        return _frame_at(self._buf, start)

    def _emit(self, frame: Frame, out: list) -> None:
        self._count(frame.seq)
        out.append(frame)

    def _count(self, seq: int) -> None:
        if self.last_seq is not None:
            missing = (seq - self.last_seq - 1) & 0xFF
            if missing:
                self.gaps += missing
                self.gap_events += 1
        self.last_seq = seq
        self.frames += 1

    def feedback6(self, chunk):
        """``chunk`` decoded, when it is one whole, valid FEEDBACK of six joints in this protocol version and
        nothing else, with nothing buffered: what a host reads every tick, counted as :meth:`feed` counts it and
        the :class:`FeedbackMsg` ``decode_message`` gives, in one unpack. None otherwise (nothing counted):
        :meth:`feed` it."""
        if self._buf or type(chunk) is not bytes or len(chunk) != _FEEDBACK6_FRAME.size:
            return None
        v = _FEEDBACK6_FRAME.unpack(chunk)
        if v[0] != SYNC or v[1] != PROTOCOL_VERSION or v[2] != FEEDBACK or v[4] != _FEEDBACK6.size \
                or binascii.crc_hqx(chunk[2:-2], 0xFFFF) != v[21]:
            return None
        self._count(v[3])
        return _feedback6(v, 5)

    def feed(self, chunk) -> list:
        if not self._buf and type(chunk) is bytes and chunk.startswith(SYNC):
            # one whole, valid frame and nothing else (a reply read as it came): what the loop below finds,
            # without copying it into the buffer and out again
            res = _frame_at(chunk, 0)
            if type(res) is Frame and res.size == len(chunk):
                out: list = []
                self._emit(res, out)
                return out
        self._buf += chunk
        buf = self._buf
        out: list = []
        while buf:
            skipped, found = seek_sync(buf, SYNC)
            self.bytes_skipped += skipped
            if not found:
                return out
            res = self._check(0)
            if type(res) is Frame:
                del buf[:OVERHEAD + len(res.payload)]
                self._emit(res, out)
                continue
            if res in ("bad", "badlen"):
                if res == "bad":
                    self.crc_errors += 1
                else:
                    self.length_errors += 1
                self.bytes_skipped += 1
                del buf[:1]
                continue
            # head candidate incomplete: is there a complete valid frame further on?
            head_end = OVERHEAD + (buf[5] | (buf[6] << 8)) if len(buf) >= HEADER_SIZE else len(buf)
            head_typed = len(buf) >= HEADER_SIZE and plausible_header(buf[2], buf[3], buf[5] | (buf[6] << 8))
            j = buf.find(SYNC, 1)
            while j >= 0:
                later = self._check(j)
                if isinstance(later, Frame) and head_typed and j + later.size <= head_end:
                    later = None  # inside a plausible head's payload: not proof that the head is noise
                if isinstance(later, Frame):
                    self.bytes_skipped += j
                    del buf[:j]
                    break
                j = buf.find(SYNC, j + 1)
            else:
                return out
        return out


# --------------------------------------------------------------------------- messages

_I32_MAX = 2**31 - 1
_TO_URAD = URAD.__rtruediv__     # v -> v / URAD for a number v (NotImplemented for anything else), in C for map()
_FROM_URAD = (1e6).__rtruediv__  # v -> v / 1e6: a wire integer back to radians (decode), in C for map()
_STRUCTS: dict = {}
_FEEDBACK6 = struct.Struct("<IB6i6iBH")  # the FEEDBACK payload of six joints
_FEEDBACK6_FRAME = struct.Struct("<2sBBBH" + _FEEDBACK6.format[1:] + "H")  # the whole frame: sync, header, payload, CRC
_SETPOINT6 = struct.Struct("<BBBH6iB")  # a SETPOINT frame of six joints from its version byte to its flags


def _feedback6(vals: tuple, i: int) -> FeedbackMsg:
    """The FeedbackMsg of six joints whose payload fields (``_FEEDBACK6``'s) start at ``vals[i]``."""
    qqd = tuple(map(_FROM_URAD, vals[i + 2:i + 14]))
    return FeedbackMsg(vals[i], vals[i + 1], qqd[:6], qqd[6:], vals[i + 14], vals[i + 15])


def _struct(fmt: str) -> struct.Struct:
    s = _STRUCTS.get(fmt)
    if s is None:
        s = _STRUCTS[fmt] = struct.Struct(fmt)
    return s


def _rad_to_urad(q, field_name: str) -> list:
    """Radians to int32 micro-radians, rounded half to even (``np.rint(q / 1e-6)``).

    Plain Python per value: on six joints NumPy's per-call overhead was most of
    a frame's encoding time. ``round`` of the same float quotient rounds half to
    even exactly like ``np.rint``, so the bytes are the same; anything that is
    not a plain sequence of finite numbers in range takes the NumPy path, which
    raises the error that names the field.
    """
    try:
        u = list(map(round, map(_TO_URAD, q.tolist() if isinstance(q, np.ndarray) else q)))
        if u and (max(u) > _I32_MAX or min(u) < -_I32_MAX):
            u = None
    except (TypeError, ValueError, OverflowError):  # round(NotImplemented) for a non-number, of nan, of inf
        u = None
    return _rad_to_urad_checked(q, field_name) if u is None else u


def _rad_to_urad_checked(q, field_name: str) -> list:
    arr = np.asarray(q, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise CodecError(f"{field_name}: values must be finite, got {arr.tolist()}")
    u = np.rint(arr / URAD)
    if np.any(np.abs(u) > _I32_MAX):
        raise CodecError(f"{field_name}: {arr.tolist()} overflows int32 micro-radians (|value| <= 2147 rad)")
    return [int(v) for v in u]


@dataclass(frozen=True)
class Hello:
    """HELLO (host -> firmware): the joint count the host expects, the watchdog it asks for."""

    n_joints: int
    watchdog_ms: int = 0  # 0: keep the firmware's default


@dataclass(frozen=True)
class HelloReply:
    """HELLO_REPLY (firmware -> host): also sent unsolicited once after every boot."""

    version: int
    n_joints: int
    watchdog_ms: int
    boot_id: int
    q_min: tuple
    q_max: tuple
    firmware_id: str


@dataclass(frozen=True)
class Setpoint:
    q: tuple
    suction: bool


class FeedbackMsg(NamedTuple):
    """FEEDBACK (firmware -> host): the firmware's clock (us), the SETPOINT it answers, joints (rad, rad/s), flags
    and latched fault bits. A named tuple (see :class:`Frame`)."""

    time_us: int
    ack_seq: int
    q: tuple
    qd: tuple
    flags: int
    faults: int

    @property
    def suction(self) -> bool:
        return bool(self.flags & FLAG_SUCTION)

    @property
    def gripping(self):
        return bool(self.flags & FLAG_GRIPPING) if self.flags & FLAG_GRIP_KNOWN else None


@dataclass(frozen=True)
class Ack:
    acked_type: int
    acked_seq: int
    status: int

    @property
    def status_name(self) -> str:
        return STATUS_NAMES.get(self.status, f"status {self.status}")


@dataclass(frozen=True)
class Heartbeat:
    """HEARTBEAT (firmware -> host, every 100 ms by default): alive, clock, fault bits, state flags."""

    time_us: int
    faults: int
    flags: int


@dataclass(frozen=True)
class Empty:
    """ENABLE, DISABLE, STOP, CLEAR_FAULT, GET_FEEDBACK: no payload."""

    type: int = field(default=STOP)


def encode_payload(msg) -> tuple:
    """``(type, payload bytes)`` of a message object."""
    if isinstance(msg, Setpoint):
        return SETPOINT, _struct(f"<{len(msg.q)}iB").pack(*_rad_to_urad(msg.q, "SETPOINT.q"),
                                                          SP_SUCTION if msg.suction else 0)
    if isinstance(msg, FeedbackMsg):
        n = len(msg.q)
        if len(msg.qd) != n:
            raise CodecError(f"FEEDBACK: q has {n} joints but qd has {len(msg.qd)}")
        return FEEDBACK, _struct(f"<IB{n}i{n}iBH").pack(msg.time_us & 0xFFFFFFFF, msg.ack_seq & 0xFF,
                                     *_rad_to_urad(msg.q, "FEEDBACK.q"), *_rad_to_urad(msg.qd, "FEEDBACK.qd"),
                                     msg.flags & 0xFF, msg.faults & 0xFFFF)
    if isinstance(msg, Hello):
        return HELLO, struct.pack("<BH", msg.n_joints, msg.watchdog_ms)
    if isinstance(msg, HelloReply):
        n = msg.n_joints
        if len(msg.q_min) != n or len(msg.q_max) != n:
            raise CodecError(f"HELLO_REPLY: n_joints is {n} but limits have {len(msg.q_min)}/{len(msg.q_max)} values")
        fid = msg.firmware_id.encode("utf-8")
        if len(fid) > MAX_FIRMWARE_ID:
            raise CodecError(f"HELLO_REPLY.firmware_id: {len(fid)} bytes, the maximum is {MAX_FIRMWARE_ID}")
        lim = []
        for lo, hi in zip(_rad_to_urad(msg.q_min, "HELLO_REPLY.q_min"), _rad_to_urad(msg.q_max, "HELLO_REPLY.q_max")):
            lim += [lo, hi]
        return HELLO_REPLY, (struct.pack("<BBHI", msg.version, n, msg.watchdog_ms, msg.boot_id & 0xFFFFFFFF)
                             + struct.pack(f"<{2 * n}i", *lim) + bytes([len(fid)]) + fid)
    if isinstance(msg, Heartbeat):
        return HEARTBEAT, struct.pack("<IHB", msg.time_us & 0xFFFFFFFF, msg.faults & 0xFFFF, msg.flags & 0xFF)
    if isinstance(msg, Ack):
        return ACK, struct.pack("<BBB", msg.acked_type, msg.acked_seq, msg.status)
    if isinstance(msg, Empty):
        if msg.type not in EMPTY_TYPES:
            raise CodecError(f"Empty message: type {type_name(msg.type)} carries a payload")
        return msg.type, b""
    raise CodecError(f"encode_payload: not a protocol message: {msg!r}")


def encode_message(msg, seq: int) -> bytes:
    """Bytes of one frame carrying ``msg`` with sequence number ``seq``."""
    if type(msg) is Setpoint:
        return encode_setpoint(msg.q, msg.suction, seq)
    t, payload = encode_payload(msg)
    return encode_frame(t, seq & 0xFF, payload)


def encode_setpoint(q, suction: bool, seq: int) -> bytes:
    """Bytes of one SETPOINT frame, ``encode_message(Setpoint(tuple(q), suction), seq)``, packed in one go
    (header and payload in one struct, no message object): the host sends one every control tick, and at
    1 Mbaud its time from a FEEDBACK to the next SETPOINT is part of the round trip."""
    if not hasattr(q, "__len__"):
        raise CodecError(f"SETPOINT.q: expected a sequence of joint angles, got {q!r}")
    u = _rad_to_urad(q, "SETPOINT.q")
    n = len(u)
    if 4 * n + 1 > MAX_PAYLOAD:
        raise CodecError(f"encode_frame(SETPOINT): payload is {4 * n + 1} bytes, the maximum is {MAX_PAYLOAD}")
    body = (_SETPOINT6 if n == 6 else _struct(f"<BBBH{n}iB")).pack(PROTOCOL_VERSION, SETPOINT, seq & 0xFF, 4 * n + 1,
                                                                   *u, SP_SUCTION if suction else 0)
    return SYNC + body + _CRC.pack(binascii.crc_hqx(body, 0xFFFF))


#: payload lengths each message type's layout allows: (test of the length, what is expected)
PAYLOAD_LENGTHS = {
    SETPOINT: (lambda n: n >= 5 and (n - 1) % 4 == 0, "4*n_joints + 1"),
    FEEDBACK: (lambda n: n >= 16 and (n - 8) % 8 == 0, "8*n_joints + 8"),
    HELLO: (lambda n: n == 3, "3"),
    HELLO_REPLY: (lambda n: n >= 9, "at least 9"),
    HEARTBEAT: (lambda n: n == 7, "7"),
    ACK: (lambda n: n == 3, "3"),
    **{t: (lambda n: n == 0, "0") for t in EMPTY_TYPES},
}


def plausible_header(version: int, msg_type: int, length: int) -> bool:
    """Whether a header could start a real frame: this protocol's version, a known type, a length its
    layout allows (see :data:`PAYLOAD_LENGTHS`)."""
    rule = PAYLOAD_LENGTHS.get(msg_type)
    return version == PROTOCOL_VERSION and rule is not None and rule[0](length)


def _need(frame: Frame, size_ok: bool, expected: str):
    if not size_ok:
        raise CodecError(f"{frame.name}: payload is {len(frame.payload)} bytes, expected {expected}")


def decode_message(frame: Frame):
    """The message object carried by ``frame``. Raises :class:`CodecError` on a bad payload."""
    p, t = frame.payload, frame.type
    if frame.version != PROTOCOL_VERSION:
        raise CodecError(f"{frame.name}: protocol version {frame.version}, this host speaks {PROTOCOL_VERSION}")
    if t == FEEDBACK and len(p) == _FEEDBACK6.size:  # the host's every tick: six joints, the layout's own size
        return _feedback6(_FEEDBACK6.unpack(p), 0)
    if t == SETPOINT:
        _need(frame, PAYLOAD_LENGTHS[t][0](len(p)), PAYLOAD_LENGTHS[t][1])
        n = (len(p) - 1) // 4
        vals = _struct(f"<{n}iB").unpack(p)
        return Setpoint(tuple(map(_FROM_URAD, vals[:n])), bool(vals[n] & SP_SUCTION))
    if t == FEEDBACK:
        _need(frame, PAYLOAD_LENGTHS[t][0](len(p)), PAYLOAD_LENGTHS[t][1])
        n = (len(p) - 8) // 8
        vals = _struct(f"<IB{n}i{n}iBH").unpack(p)
        return FeedbackMsg(vals[0], vals[1], tuple(map(_FROM_URAD, vals[2:2 + n])),
                           tuple(map(_FROM_URAD, vals[2 + n:2 + 2 * n])), vals[-2], vals[-1])
    if t == HELLO:
        _need(frame, PAYLOAD_LENGTHS[t][0](len(p)), PAYLOAD_LENGTHS[t][1])
        n, wd = struct.unpack("<BH", p)
        return Hello(n, wd)
    if t == HELLO_REPLY:
        _need(frame, PAYLOAD_LENGTHS[t][0](len(p)), PAYLOAD_LENGTHS[t][1])
        version, n, wd, boot = struct.unpack_from("<BBHI", p)
        _need(frame, len(p) >= 9 + 8 * n, f"at least {9 + 8 * n} for {n} joints")
        lim = struct.unpack_from(f"<{2 * n}i", p, 8)
        id_len = p[8 + 8 * n]
        _need(frame, len(p) == 9 + 8 * n + id_len, f"{9 + 8 * n + id_len} (firmware id of {id_len} bytes)")
        fid = p[9 + 8 * n:].decode("utf-8", errors="replace")
        return HelloReply(version, n, wd, boot, tuple(v / 1e6 for v in lim[0::2]),
                          tuple(v / 1e6 for v in lim[1::2]), fid)
    if t == HEARTBEAT:
        _need(frame, PAYLOAD_LENGTHS[t][0](len(p)), PAYLOAD_LENGTHS[t][1])
        return Heartbeat(*struct.unpack("<IHB", p))
    if t == ACK:
        _need(frame, PAYLOAD_LENGTHS[t][0](len(p)), PAYLOAD_LENGTHS[t][1])
        return Ack(*struct.unpack("<BBB", p))
    if t in EMPTY_TYPES:
        _need(frame, PAYLOAD_LENGTHS[t][0](len(p)), PAYLOAD_LENGTHS[t][1])
        return Empty(t)
    raise CodecError(f"unknown message type 0x{t:02X} (seq {frame.seq}, {len(p)}-byte payload)")


def frame_size(msg_type: int, n_joints: int = 6, firmware_id_len: int = 16) -> int:
    """Size in bytes of a frame of ``msg_type`` on the wire."""
    payload = {SETPOINT: 4 * n_joints + 1, FEEDBACK: 8 * n_joints + 8, HELLO: 3, ACK: 3, HEARTBEAT: 7,
               HELLO_REPLY: 9 + 8 * n_joints + firmware_id_len}.get(msg_type, 0)
    return OVERHEAD + payload
