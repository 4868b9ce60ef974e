"""ROBOTIS Dynamixel, Protocol 2.0: the host driver (through ``dynamixel_sdk``) and the emulator's codec.

The control table is the X-series' (XM430, XL430, XM540, XL330...), the
addresses the SDK's position-control examples use:

====================  =======  ====  ==========================================
register              address  size  use here
====================  =======  ====  ==========================================
Model Number          0        2     checked against ``model`` on connect
Operating Mode        11       1     3 position, 4 extended (multi-turn) position
Current Limit         38       2     (factory value in the emulator)
Max / Min Pos. Limit  48 / 52  4     read back and checked against the arm model
Torque Enable         64       1     on after goal := present
Hardware Error Status 70       1     read when a status packet has the alert bit
Goal Position         116      4     ONE Sync Write per tick
Present Load/Current  126      2     } ONE Sync Read of 10 bytes from 126 per tick
Present Velocity      128      4     } (0.229 rpm a unit)
Present Position      132      4     }
====================  =======  ====  ==========================================

A packet is ``FF FF FD 00 ID LEN_L LEN_H INST PARAMS CRC_L CRC_H``: LEN counts
INST, PARAMS and the CRC; inside INST..PARAMS every ``FF FF FD`` is followed by
a stuffed ``FD``; the CRC is CRC-16 with polynomial 0x8005, initial value 0, no
reflection (the "CRC-16/IBM" of ROBOTIS' manual, also known as CRC-16/BUYPASS),
over the whole packet as sent (stuffed) up to the CRC. A status packet's INST is
0x55, followed by an error byte (bit 7: alert, check Hardware Error Status;
bits 0..6: 1 result fail, 2 instruction, 3 CRC, 4 data range, 5 data length,
6 data limit, 7 access).
"""
from __future__ import annotations

import os
import select
import struct
import time

import serial

from ..protocol import seek_sync
from ..wire import poll_wait, wire_seconds
from .emulator import BusCodec, Request, put
from .robot import BusDriver, BusFailure

# ---------------------------------------------------------------------------------------------- protocol facts
HEADER = b"\xff\xff\xfd\x00"
BROADCAST = 0xFE
STATUS = 0x55
INSTRUCTIONS = {0x01: "ping", 0x02: "read", 0x03: "write", 0x08: "reboot", 0x82: "sync_read", 0x83: "sync_write",
                0x8A: "fast_sync_read", 0x92: "bulk_read"}
ALERT = 0x80
ERR_INSTRUCTION, ERR_ACCESS = 2, 7
ERRORS = {1: "result fail", 2: "instruction error", 3: "CRC error", 4: "data range error", 5: "data length error",
          6: "data limit error", 7: "access error"}

ADDR_MODEL, ADDR_FIRMWARE, ADDR_ID, ADDR_BAUD, ADDR_RETURN_DELAY = 0, 6, 7, 8, 9
ADDR_MODE, ADDR_CURRENT_LIMIT, ADDR_MAX_POS, ADDR_MIN_POS = 11, 38, 48, 52
ADDR_SHUTDOWN, ADDR_TORQUE, ADDR_HW_ERROR = 63, 64, 70
ADDR_GOAL, ADDR_LOAD, ADDR_VELOCITY, ADDR_POSITION = 116, 126, 128, 132
STATE_LEN = 10  # 126..135: load (2), velocity (4), position (4)
MODE_VALUE = {"position": 3, "extended": 4}
VELOCITY_RPM = 0.229  # rpm per Present Velocity unit
LOAD_FULL = 1000      # Present Load in 0.1 % of the maximum (XL430); current models: about the Current Limit
#: Hardware Error Status bits -> (fault kind, name), as the X-series e-Manual lists them.
HW_ERRORS = {0x01: ("servo_voltage", "input voltage error"), 0x02: ("servo_sensor", "motor hall sensor error"),
             0x04: ("servo_overheat", "overheating error"), 0x08: ("servo_encoder", "motor encoder error"),
             0x10: ("servo_electrical", "electrical shock error"), 0x20: ("servo_overload", "overload error")}
#: Model numbers of common X-series servos (for messages and the docs).
MODELS = {1020: "XM430-W350", 1030: "XM430-W210", 1060: "XL430-W250", 1070: "XC430-W150", 1120: "XM540-W270",
          1130: "XM540-W150", 1190: "XL330-M077", 1200: "XL330-M288", 1010: "XH430-W350", 1000: "XH430-W210"}


def _crc_table() -> list:
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x8005) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return table


_CRC = _crc_table()


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16, polynomial 0x8005, initial 0, MSB first: the Protocol 2.0 packet CRC."""
    table = _CRC
    for b in data:
        crc = ((crc & 0xFF) << 8) ^ table[(crc >> 8) ^ b]
    return crc


def stuff(body: bytes) -> bytes:
    """Insert an ``FD`` after every ``FF FF FD`` in INST..PARAMS (the header's own FF FF FD counts as the
    start: the bytes before ``body`` are the header, never stuffed)."""
    if b"\xff\xff\xfd" not in body:
        return body
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Remove the ``FD`` that follows each ``FF FF FD`` in INST..PARAMS."""
    if b"\xff\xff\xfd\xfd" not in body:
        return body
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if body[i] == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF \
                and i + 1 < len(body) and body[i + 1] == 0xFD:
            i += 1
        i += 1
    return bytes(out)


def packet(id: int, body: bytes) -> bytes:
    """A whole packet (instruction or status) around ``body`` = INST + PARAMS (stuffed here)."""
    s = stuff(body)
    n = len(s) + 2
    head = HEADER + bytes([id, n & 0xFF, n >> 8]) + s
    c = crc16(head)
    return head + bytes([c & 0xFF, c >> 8])


def tick_frame_sizes(n: int = 6, fast: bool = False) -> dict:
    """Bytes on the wire in one control tick with ``n`` servos: the goal Sync Write, the Sync Read
    instruction, and one status packet per servo (values without bytes to stuff); ``fast``: the Fast
    Sync Read instead, answered by one status packet for all ``n``."""
    ids = range(1, n + 1)
    write = packet(BROADCAST, bytes([0x83, ADDR_GOAL, 0, 4, 0]) + b"".join(bytes([i, 0, 8, 0, 0]) for i in ids))
    read = packet(BROADCAST, bytes([0x8A if fast else 0x82, ADDR_LOAD, 0, STATE_LEN, 0, *ids]))
    if fast:
        status = DynamixelCodec().fast_status([(i, 0, bytes(STATE_LEN)) for i in ids], n, STATE_LEN)
        return {"sync write (goal positions)": len(write), "fast sync read (instruction)": len(read),
                f"one status packet for {n}": len(status)}
    status = packet(1, bytes([STATUS, 0]) + bytes(STATE_LEN))
    return {"sync write (goal positions)": len(write), "sync read (instruction)": len(read),
            f"status packet x {n}": n * len(status)}


# ---------------------------------------------------------------------------------------------- emulator codec
class DynamixelCodec(BusCodec):
    """The servos' side of Protocol 2.0, for :class:`hardware.bus.emulator.BusEmulator`."""

    family = "dynamixel"
    broadcast = BROADCAST
    layout = {"model": (ADDR_MODEL, 2), "mode": (ADDR_MODE, 1), "torque": (ADDR_TORQUE, 1),
              "alarm": (ADDR_HW_ERROR, 1), "goal": (ADDR_GOAL, 4), "load": (ADDR_LOAD, 2),
              "velocity": (ADDR_VELOCITY, 4), "position": (ADDR_POSITION, 4), "min_limit": (ADDR_MIN_POS, 4),
              "max_limit": (ADDR_MAX_POS, 4)}
    table_size = 147
    eeprom_end = 64
    access_error = ERR_ACCESS
    instruction_error = ERR_INSTRUCTION
    default_model = 1020

    def __init__(self):
        super().__init__()
        self._buf = bytearray()
        self.bytes_skipped = 0

    def feed(self, data: bytes) -> list:
        buf, out = self._buf, []
        buf.extend(data)
        while True:
            skipped, found = seek_sync(buf, HEADER)
            self.bytes_skipped += skipped
            if not found or len(buf) < 7:
                return out
            n = buf[5] | (buf[6] << 8)
            if n < 3 or n > 1024:
                del buf[:1]
                continue
            if len(buf) < 7 + n:
                return out
            raw = bytes(buf[:7 + n])
            if crc16(raw[:-2]) != (raw[-2] | (raw[-1] << 8)):
                self.crc_errors += 1
                del buf[:1]
                continue
            del buf[:7 + n]
            self.packets += 1
            req = self._decode(raw[4], unstuff(raw[7:-2]), len(raw))
            if req is not None:
                out.append(req)

    @staticmethod
    def _decode(id: int, body: bytes, size: int) -> Request | None:
        if not body or body[0] == STATUS:
            return None  # a status packet (another servo's, or an echo): not for a servo
        inst, p = body[0], body[1:]
        kind = INSTRUCTIONS.get(inst, "unknown")
        w = lambda k: p[k] | (p[k + 1] << 8)  # noqa: E731
        try:
            if kind in ("ping", "reboot"):
                return Request(kind, id, size=size, instruction=inst)
            if kind == "read":
                return Request(kind, id, w(0), w(2), size=size, instruction=inst)
            if kind == "write":
                return Request(kind, id, w(0), len(p) - 2, bytes(p[2:]), size=size, instruction=inst)
            if kind in ("sync_read", "fast_sync_read"):
                return Request(kind, id, w(0), w(2), items=tuple(p[4:]), size=size, instruction=inst)
            if kind == "sync_write":
                addr, n = w(0), w(2)
                rows = p[4:]
                if n <= 0 or len(rows) % (n + 1):
                    return Request("unknown", id, size=size, instruction=inst)
                items = tuple((rows[k], bytes(rows[k + 1:k + 1 + n])) for k in range(0, len(rows), n + 1))
                return Request(kind, id, addr, n, items=items, size=size, instruction=inst)
            if kind == "bulk_read":
                if len(p) % 5:
                    return Request("unknown", id, size=size, instruction=inst)
                items = tuple((p[k], w(k + 1), w(k + 3)) for k in range(0, len(p), 5))
                return Request(kind, id, items=items, size=size, instruction=inst)
        except IndexError:
            return Request("unknown", id, size=size, instruction=inst)
        return Request("unknown", id, size=size, instruction=inst)

    def status(self, id: int, error: int, params: bytes) -> bytes:
        return packet(id, bytes([STATUS, error & 0xFF]) + bytes(params))

    def fast_status(self, blocks, count: int, length: int) -> bytes:
        """The one status packet answering a Fast Sync Read of ``count`` servos, ``length`` bytes each:
        ``blocks`` is ``[(id, error, data), ...]`` of the servos that answer, in the instruction's order.

        ``FF FF FD 00 FE LEN 55``, then per servo ``ERR ID DATA CRC``: each servo appends its part and the
        CRC of the packet so far, so the last CRC is the whole packet's. LEN is for all ``count`` servos (each
        knows the instruction, not who else answers): a silent servo leaves the packet short. No byte
        stuffing, as ``dynamixel_sdk`` reads it (its fast path does not remove any).
        """
        n = 1 + (length + 4) * count
        out = bytearray(HEADER + bytes([BROADCAST, n & 0xFF, n >> 8, STATUS]))
        for sid, error, data in blocks:
            out += bytes([error & 0xFF, sid]) + bytes(data)
            c = crc16(out)
            out += bytes([c & 0xFF, c >> 8])
        return bytes(out)

    def error_byte(self, alarm: int) -> int:
        return ALERT if alarm else 0

    def ping_params(self, mem: bytearray) -> bytes:
        return bytes(mem[ADDR_MODEL:ADDR_MODEL + 2]) + bytes([mem[ADDR_FIRMWARE]])

    def init_table(self, mem: bytearray, model: int, joint=None) -> None:
        put(mem, ADDR_MODEL, 2, model)
        put(mem, ADDR_FIRMWARE, 1, 48)
        put(mem, ADDR_ID, 1, 0 if joint is None else joint.id)
        put(mem, ADDR_BAUD, 1, 3)            # 1 Mbaud
        put(mem, ADDR_RETURN_DELAY, 1, 0)    # the emulator answers at once (factory: 250 = 500 us)
        put(mem, ADDR_MODE, 1, MODE_VALUE["position"])
        put(mem, ADDR_CURRENT_LIMIT, 2, LOAD_FULL)
        put(mem, ADDR_MAX_POS, 4, 4095)
        put(mem, ADDR_MIN_POS, 4, 0)
        put(mem, ADDR_SHUTDOWN, 1, 0x34)     # overload, electrical shock, overheating switch the torque off

    def velocity_raw(self, rev_s: float) -> int:
        return int(round(rev_s * 60.0 / VELOCITY_RPM))

    def load_raw(self, fraction: float) -> int:
        return int(round(fraction * LOAD_FULL))


# ---------------------------------------------------------------------------------------------- host driver
_KIND = {"COMM_RX_TIMEOUT": "servo_silent", "COMM_RX_CORRUPT": "bus_corrupt"}
#: Fast Sync Reads that fail in a row, each read again the plain way with success, before the driver reads the
#: plain way for good: firmware without it (it ignores the instruction), or one servo of older firmware among
#: newer ones (its part of the packet never comes). A second try keeps one stall of a loaded host from costing
#: a run the fast read.
FAST_TRIES = 2


def _signed(v: int, bits: int) -> int:
    return v - (1 << bits) if v >= 1 << (bits - 1) else v


def port_class(sdk):
    """The SDK's PortHandler, waiting for bytes instead of spinning: its readPort returns what has arrived
    and the SDK calls it in a loop until its packet timeout, with the port non-blocking (timeout 0); here
    a read waits in select() until a byte comes (at most 1 ms) and reads what is there, so the loop no
    longer takes a whole core from the servos' side of a shared machine (the emulator); a write goes to
    the descriptor at once; and ``clearPort`` leaves the input to the driver (see there). Bytes and
    results are the SDK's own; ``timeout_ms`` (None: the SDK's 34 ms margin) replaces the margin the SDK
    adds to a packet's wire time before it gives up on a status packet.

    It keeps the wire's time as the servos see it: what it wrote is on the wire until its bytes have
    crossed at the baud rate (8N1), and a status packet the driver announces (:meth:`expect`) cannot have
    all arrived before it has crossed too. From ``poll_before_s`` before then until ``poll_after_s``
    after, a read polls instead of sleeping: a process woken from select() runs its first microseconds
    slow (a cold core, cold caches; 30-60 us more a tick here), and what the tick does next (parse, the
    next goal) is the loop's own time between two packets. Bytes that come earlier still wake the sleep."""

    class WaitingPortHandler(sdk.PortHandler):
        timeout_ms = None
        poll_before_s = 3e-4
        poll_after_s = 1e-3
        _wire_free = 0.0  # (time.monotonic) when what was written has crossed the wire
        _due = 0.0        # when the status packet announced by expect() has crossed it too

        def _crossed(self, start: float, nbytes: int) -> float:
            return max(start, self._wire_free) + wire_seconds(nbytes, self.baudrate)

        def expect(self, nbytes: int) -> None:
            """The driver waits next for ``nbytes`` of status packets (after what it has just written)."""
            self._due = self._crossed(time.monotonic(), nbytes)

        def setupPort(self, cflag_baud):
            # the SDK's own setup (both SDKs alike), with pyserial's exclusive lock, which it takes right after
            # the device opens and before it sets the line or flushes the input. Neither SDK locks: a second
            # controller on the bus would interleave its packets with the first's on one arm, and a tty's
            # settings and input belong to every descriptor on it, so a lock taken after the SDK's open would
            # be too late (the first run's baud changed, its unread status bytes dropped).
            if self.is_open:
                self.closePort()
            self.ser = serial.Serial(port=self.port_name, baudrate=self.baudrate, bytesize=serial.EIGHTBITS,
                                     timeout=0, exclusive=True)
            self.is_open = True
            self.ser.reset_input_buffer()
            self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
            return True

        def clearPort(self):
            # before each packet: the output only (dynamixel_sdk also drops the input here, scservo_sdk does
            # not). The input is the driver's: BusDriver.discard_late_answers drops it before each read,
            # after counting a failed read's late answers, which a flush here would lose.
            self.ser.flush()

        def setPacketTimeout(self, packet_length):
            super().setPacketTimeout(packet_length)
            if self.timeout_ms is not None:
                self.packet_timeout = self.tx_time_per_byte * packet_length + self.timeout_ms

        def writePort(self, packet):
            # the bytes straight to the descriptor: pyserial's write (its timeout loop, its checks) was the
            # largest single cost of sending a packet here after the SDK's own CRC
            fd, data, sent = self.ser.fileno(), bytes(packet), 0
            self._wire_free = self._crossed(time.monotonic(), len(data))
            while sent < len(data):
                try:
                    sent += os.write(fd, data[sent:])
                except BlockingIOError:
                    select.select([], [fd], [], 0.01)
            return sent

        def readPort(self, length):
            fd = self.ser.fileno()
            wait = poll_wait(time.monotonic(), self._due, self.poll_before_s, self.poll_after_s, 0.001)
            if not select.select([fd], [], [], wait)[0]:
                return b""
            try:
                return os.read(fd, length)  # the port is non-blocking (the SDK opens it with timeout 0)
            except BlockingIOError:
                return b""

    return WaitingPortHandler


#: The ``STATE_LEN`` bytes read at ``ADDR_LOAD``: load (2), velocity (4), position (4), signed.
_STATE = struct.Struct("<hii")
#: One servo's block of a Fast Sync Read's status: ERR, ID, the state, its CRC (not checked: the packet's is).
_FAST_BLOCK = struct.Struct("<BBhii2x")


def _state_of(d: bytes) -> tuple:
    """``(position, velocity, load, 0)`` (raw, signed) from the ``STATE_LEN`` bytes read at ``ADDR_LOAD``;
    the last is the alarm, filled in after the read."""
    load, velocity, position = _STATE.unpack(d)
    return position, velocity, load, 0


class DynamixelDriver(BusDriver):
    """Protocol 2.0 through ``dynamixel_sdk``: PortHandler, PacketHandler(2.0), GroupSyncWrite of Goal
    Position, GroupSyncRead of Present Load..Position (its status packets read with the SDK's readRx, so
    each one's error byte, and with it the alert bit, is seen)."""

    family = "dynamixel"

    def __init__(self, port: str, baud: int):
        super().__init__(port, baud)
        import dynamixel_sdk as sdk

        self.sdk = sdk
        self._port = None
        self.failures: dict = {}

    # ------------------------------------------------------------------ port
    def open(self) -> None:
        sdk = self.sdk
        port = self._open_sdk_port(port_class(sdk), "dynamixel_sdk",
                                   "9600 .. 4000000 in its own steps: 57600, 115200, 1000000, ...")
        self._port = port
        self._ph = sdk.PacketHandler(2.0)
        self._writer = sdk.GroupSyncWrite(port, self._ph, ADDR_GOAL, 4)
        self._reader = None

    def close(self) -> None:
        self._close_sdk_port(self._port)
        self._port = None

    def _check(self, what: str, id, result: int, error: int = 0) -> None:
        """A BusFailure for an SDK result that is not success, or a status that refuses the instruction."""
        sdk = self.sdk
        if result != sdk.COMM_SUCCESS:
            name = next((n for n in _KIND if getattr(sdk, n) == result), "")
            kind = _KIND.get(name, "device_gone" if result == sdk.COMM_TX_FAIL else "bus_corrupt")
            self.failures[kind] = self.failures.get(kind, 0) + 1
            text = self._ph.getTxRxResult(result).replace("[TxRxResult] ", "")
            raise BusFailure(kind, f"{what}: {text}", id)
        if error & ~ALERT:
            raise BusFailure("servo_refused", f"{what}: the servo answered {ERRORS.get(error & ~ALERT, 'error')} "
                             f"(error field 0x{error:02X})", id)

    def _sdk(self, fn, *args):
        return self.sdk_call(fn, *args)

    def status_counter(self):
        codec = DynamixelCodec()  # it counts every whole packet it sees, status packets too

        def count(data: bytes) -> int:
            codec.feed(data)
            return codec.packets + codec.crc_errors

        return count

    # ------------------------------------------------------------------ one servo
    def ping(self, id: int) -> int:
        model, result, error = self._sdk(self._ph.ping, self._port, id)
        self._check(f"ping of id {id}", id, result, error)
        return model

    def read_register(self, id: int, address: int, size: int) -> int:
        fn = {1: self._ph.read1ByteTxRx, 2: self._ph.read2ByteTxRx, 4: self._ph.read4ByteTxRx}[size]
        value, result, error = self._sdk(fn, self._port, id, address)
        self._check(f"read of {size} bytes at {address} from id {id}", id, result, error)
        return value

    def write_register(self, id: int, address: int, size: int, value: int) -> None:
        fn = {1: self._ph.write1ByteTxRx, 2: self._ph.write2ByteTxRx, 4: self._ph.write4ByteTxRx}[size]
        result, error = self._sdk(fn, self._port, id, address, int(value) & ((1 << (8 * size)) - 1))
        self._check(f"write of {value} at {address} to id {id}", id, result, error)

    def set_position_mode(self, id: int, mode: str) -> None:
        want = MODE_VALUE[mode]
        if self.read_register(id, ADDR_MODE, 1) != want:
            self.write_register(id, ADDR_TORQUE, 1, 0)  # the mode is in EEPROM: writable with the torque off
            self.write_register(id, ADDR_MODE, 1, want)

    def read_limits(self, id: int, mode: str):
        if mode == "extended":
            return None  # multi-turn: the servo ignores Min/Max Position Limit
        hi = _signed(self.read_register(id, ADDR_MAX_POS, 4), 32)
        lo = _signed(self.read_register(id, ADDR_MIN_POS, 4), 32)
        return lo, hi

    def torque(self, id: int, on: bool) -> None:
        self.write_register(id, ADDR_TORQUE, 1, 1 if on else 0)

    # ------------------------------------------------------------------ the tick
    def sync_write_goal(self, ids, ticks) -> None:
        w = self._writer
        w.clearParam()
        for i, t in zip(ids, ticks):
            w.addParam(i, list((int(t) & 0xFFFFFFFF).to_bytes(4, "little")))
        result = self._sdk(w.txPacket)
        self._check("sync write of the goal positions", None, result)

    #: Fast Sync Read: None until a read is answered by it (then True), False once given up (:data:`FAST_TRIES`).
    fast_read = None
    #: Fast reads that failed (or whose data could not be trusted) and were read again the plain way.
    fast_failures = 0
    _fast_run = 0        # fast reads failed in a row
    _plain_next = False  # the last fast read failed: the next read is plain, until one succeeds

    def sync_read_state(self, ids) -> dict:
        """Present load, velocity and position of ``ids`` (and any alarm), by Fast Sync Read where the
        servos answer it (one status packet for all of them: 92 bytes instead of 126 for six, and one packet
        for the SDK to take), else by Sync Read.

        A fast read that fails names no servo: the plain read follows at once, naming the one that failed
        (or reading the state, when the failure has passed), and the reads stay plain until one succeeds
        (a silent servo costs one status timeout a tick, not two). After :data:`FAST_TRIES` failed fast
        reads in a row whose plain reads worked, the fast read is not tried again: servos whose firmware
        lacks it ignore it. A fast packet whose data holds ``FF FF FD`` is read again the plain way too:
        the SDK's fast path removes no byte stuffing, so such data cannot be told from a stuffed packet."""
        ids = tuple(ids)
        if self.fast_read is not False and not self._plain_next:
            out = self._fast_read(ids)
            if out is not None:
                return out
        out = self._plain_read(ids)  # raises on a failure (the next read is plain again)
        self._plain_next = False
        if self._fast_run >= FAST_TRIES:
            self.fast_read = False
        return out

    def _fast_read(self, ids: tuple) -> dict | None:
        """The state by one Fast Sync Read, or None when it failed (counted) or its data is ambiguous."""
        sdk = self.sdk
        reader = self.sync_reader(ids, ADDR_LOAD, STATE_LEN)
        self.discard_late_answers()
        result = self._sdk(reader.fastSyncReadTxPacket)
        self._check("fast sync read of the present state", None, result)
        step = STATE_LEN + 4  # ERR ID DATA CRC per servo
        self._port.expect(8 + step * len(ids))  # header, id, length, instruction, then a block per servo
        data, result, _ = self._sdk(self._ph.fastSyncReadRx, self._port, BROADCAST, step * len(ids))
        d = bytes(data)
        blocks = list(_FAST_BLOCK.iter_unpack(d)) if len(d) == step * len(ids) else []  # (err, id, load, vel, pos)
        got = [b[1] for b in blocks]
        refused = any(b[0] & ~ALERT for b in blocks)  # the plain read names it
        if result != sdk.COMM_SUCCESS or got != list(ids) or refused:
            self.fast_failures += 1
            self._fast_run += 1
            self._plain_next = True
            return None
        if b"\xff\xff\xfd" in d:  # stuffed or not: only the plain read can tell (not a failure of the bus)
            self.fast_failures += 1
            return None
        self.fast_read = True
        self._fast_run = 0
        out = {i: (position, velocity, load, 0) for _, i, load, velocity, position in blocks}
        return self._with_alarms(out, [b[1] for b in blocks if b[0] & ALERT])

    def _plain_read(self, ids: tuple) -> dict:
        reader = self.sync_reader(ids, ADDR_LOAD, STATE_LEN)
        self.discard_late_answers()
        result = self._sdk(reader.txPacket)
        self._check("sync read of the present state", None, result)
        self._port.expect((11 + STATE_LEN) * len(ids))  # a status packet per servo
        out, alerts = {}, []
        for k, i in enumerate(ids):
            data, result, error = self._sdk(self._ph.readRx, self._port, i, STATE_LEN)
            try:
                self._check(f"sync read status of id {i}", i, result, error)
            except BusFailure as e:  # the packets of this read not taken yet may still come: the next read skips them
                self.read_failed(len(ids) - k - (e.kind != "servo_silent"), e)
                raise
            out[i] = _state_of(bytes(data))
            if error & ALERT:
                alerts.append(i)
        return self._with_alarms(out, alerts)

    def _with_alarms(self, out: dict, alerts: list) -> dict:
        for i in alerts:  # after the sync read's statuses: one read of Hardware Error Status per alerting id
            out[i] = out[i][:3] + (self.read_register(i, ADDR_HW_ERROR, 1) or ALERT << 8,)
        return out

    # ------------------------------------------------------------------ units and alarms
    def alarms(self, bits: int) -> list:
        found = [v for b, v in HW_ERRORS.items() if bits & b]
        return found or [("servo_error", f"alert without a Hardware Error Status bit (0x{bits:X})")]

    def velocity_rev_s(self, raw: int) -> float:
        return raw * VELOCITY_RPM / 60.0

    def load_fraction(self, raw: int) -> float:
        return raw / LOAD_FULL

    def metadata(self) -> dict:
        return {"protocol": 2.0, "sdk": f"dynamixel_sdk {getattr(self.sdk, '__version__', '')}".strip(),
                "failures": dict(self.failures), "fast_sync_read": bool(self.fast_read),
                "fast_read_failures": self.fast_failures}
