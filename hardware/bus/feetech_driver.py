"""Feetech STS/SMS servos from the host's side: :class:`FeetechDriver`, a :class:`~hardware.bus.robot.BusDriver`
over the vendor's SDK, ``scservo_sdk`` (feetech-servo-sdk), and :class:`FeetechRobot`, the BusRobot on it.

``FeetechRobot(port=...)`` (``BusRobot("feetech", ...)``) uses the driver for every transaction: PortHandler on
the port, PacketHandler(0) (STS/SMS: two-byte registers little-endian), ``ping``, the ``read``/``write``
calls, one GroupSyncWrite of Goal Position and one GroupSyncRead of Present Position .. Present Load per
tick. The packet layout, the control table and the sign-magnitude values are :mod:`hardware.bus.feetech`'s.
"""
from __future__ import annotations

from ..errors import CodecError, ConfigError
from .dynamixel import port_class
from .feetech import (BAUD_RATES, ERR_OVERCURRENT, ERR_OVERHEAT, ERR_OVERLOAD, ERR_SENSOR, ERR_VOLTAGE, LOAD_FULL,
                      MODE_POSITION, MULTI_TURN_TICKS, STEPS_PER_REV, PacketParser, register, span)
from .robot import BusDriver, BusFailure, BusRobot

#: Status-register bits -> (fault kind, name): the kinds of hardware.errors' list.
ALARMS = {ERR_VOLTAGE: ("servo_voltage", "input voltage out of range"),
          ERR_SENSOR: ("servo_sensor", "magnetic encoder (sensor) error"),
          ERR_OVERHEAT: ("servo_overheat", "overheating"),
          ERR_OVERCURRENT: ("servo_electrical", "over-current"),
          ERR_OVERLOAD: ("servo_overload", "overload")}
_RESULT_KINDS = {"COMM_RX_TIMEOUT": "servo_silent", "COMM_RX_CORRUPT": "bus_corrupt", "COMM_TX_FAIL": "device_gone"}
_STATE = span("present_position", "present_load")  # 56..61: position, speed, load in ONE sync read


class FeetechDriver(BusDriver):
    """STS/SMS servos through ``scservo_sdk``: PortHandler, PacketHandler(0) (little-endian), a
    GroupSyncWrite of Goal Position and a GroupSyncRead of Present Position .. Present Load, whose status
    packets are read with the SDK's ``readRx`` so that each one's error byte (the servo's alarm bits)
    is seen. A status packet's error byte never refuses an instruction: it reports the alarms."""

    family = "feetech"

    def __init__(self, port: str, baud: int):
        super().__init__(port, baud)
        import scservo_sdk

        self.sdk = scservo_sdk
        self._port = None
        self.failures: dict = {}

    def open(self) -> None:
        sdk = self.sdk
        port = self._open_sdk_port(port_class(sdk), "scservo_sdk",
                                   f"{', '.join(map(str, sorted(BAUD_RATES.values())))} and a few slower ones")
        self._port = port
        self._ph = sdk.PacketHandler(0)  # STS/SMS: two-byte registers little-endian
        self._writer = sdk.GroupSyncWrite(port, self._ph, register("goal_position").address, 2)
        self._reader = self._reader_ids = None

    def close(self) -> None:
        self._close_sdk_port(self._port)
        self._port = None

    def _do(self, what: str, id, fn, *args):
        """``fn(*args)`` of the SDK; its result code (the last or only value) checked: BusFailure if not success."""
        sdk = self.sdk
        out = self.sdk_call(fn, *args)
        result = out if isinstance(out, int) else out[1] if len(out) == 3 else out[0]
        if result != sdk.COMM_SUCCESS:
            name = next((n for n in _RESULT_KINDS if getattr(sdk, n) == result), "")
            kind = _RESULT_KINDS.get(name, "bus_corrupt")
            self.failures[kind] = self.failures.get(kind, 0) + 1
            raise BusFailure(kind, f"{what}: {self._ph.getTxRxResult(result).replace('[TxRxResult] ', '')}", id)
        return out

    # ------------------------------------------------------------------ one servo
    def ping(self, id: int) -> int:
        return self._do(f"ping of id {id}", id, self._ph.ping, self._port, id)[0]

    def read_register(self, id: int, address: int, size: int) -> int:
        fn = {1: self._ph.read1ByteTxRx, 2: self._ph.read2ByteTxRx}[size]
        return self._do(f"read of {size} bytes at {address} from id {id}", id, fn, self._port, id, address)[0]

    def write_register(self, id: int, address: int, size: int, value: int) -> None:
        fn = {1: self._ph.write1ByteTxRx, 2: self._ph.write2ByteTxRx}[size]
        self._do(f"write of {value} at {address} to id {id}", id, fn, self._port, id, address, int(value))

    def _write(self, id: int, name: str, value: int) -> None:
        reg = register(name)
        self.write_register(id, reg.address, reg.size, int.from_bytes(reg.encode(value), "little"))

    def _get(self, id: int, name: str) -> int:
        reg = register(name)
        return reg.decode(self.read_register(id, reg.address, reg.size).to_bytes(reg.size, "little"))

    def set_position_mode(self, id: int, mode: str) -> None:
        """Operating mode 0 (position); "extended" also sets both angle limits to 0, the STS series'
        multi-turn position control, and "position" on a servo left multi-turn (both limits 0) gives it back
        one turn, 0 .. 4095 (the factory limits). EEPROM writes happen with the torque off and ``Lock`` 0,
        then Lock 1."""
        writes = [] if self._get(id, "mode") == MODE_POSITION else [("mode", MODE_POSITION)]
        multi_turn = (self._get(id, "min_angle_limit"), self._get(id, "max_angle_limit")) == (0, 0)
        if (mode == "extended") != multi_turn:
            writes += [("min_angle_limit", 0), ("max_angle_limit", 0 if mode == "extended" else STEPS_PER_REV - 1)]
        if writes:
            self._write(id, "torque_enable", 0)
            self._write(id, "lock", 0)
            for name, v in writes:
                self._write(id, name, v)
            self._write(id, "lock", 1)

    def read_limits(self, id: int, mode: str):
        lo, hi = self._get(id, "min_angle_limit"), self._get(id, "max_angle_limit")
        return (-MULTI_TURN_TICKS, MULTI_TURN_TICKS) if lo == hi == 0 else (lo, hi)

    def torque(self, id: int, on: bool) -> None:
        self._write(id, "torque_enable", 1 if on else 0)

    # ------------------------------------------------------------------ the tick
    def sync_write_goal(self, ids, ticks) -> None:
        w, goal = self._writer, register("goal_position")
        w.clearParam()
        for i, t in zip(ids, ticks):
            try:
                w.addParam(i, list(goal.encode(t)))
            except CodecError as e:
                raise BusFailure("servo_refused", f"goal position of id {i}: {e}", i) from e
        self._do("sync write of the goal positions", None, w.txPacket)

    def sync_read_state(self, ids) -> dict:
        ids = tuple(ids)
        address, length = _STATE
        reader = self.sync_reader(ids, address, length)
        self.discard_late_answers()
        self._do("sync read of the present state", None, reader.txPacket)
        self._port.expect((6 + length) * len(ids))  # a status packet per servo: FF FF ID LEN ERR data CHK
        regs = [register(n) for n in ("present_position", "present_speed", "present_load")]
        out = {}
        for k, i in enumerate(ids):
            try:
                data, _, error = self._do(f"sync read status of id {i}", i, self._ph.readRx, self._port, i, length)
            except BusFailure as e:  # the packets of this read not taken yet may still come: the next read skips them
                self.read_failed(len(ids) - k - (e.kind == "bus_corrupt"), e)
                raise
            d = bytes(data)
            out[i] = tuple(r.decode(d[r.address - address:]) for r in regs) + (error,)
        return out

    def status_counter(self):
        parser = PacketParser()

        def count(data: bytes) -> int:
            parser.feed(data)
            return parser.packets + parser.checksum_errors

        return count

    # ------------------------------------------------------------------ units and alarms
    def alarms(self, bits: int) -> list:
        found = [v for b, v in ALARMS.items() if bits & b]
        return found or [("servo_error", f"unknown alarm bits 0x{bits:02X}")]

    def velocity_rev_s(self, raw: int) -> float:
        return raw / STEPS_PER_REV

    def load_fraction(self, raw: int) -> float:
        return raw / LOAD_FULL

    def metadata(self) -> dict:
        return {"protocol": "feetech sts/sms", "sdk": "scservo_sdk", "failures": dict(self.failures)}


class FeetechRobot(BusRobot):
    """The arm on a Feetech bus: a :class:`~hardware.bus.robot.BusRobot` whose driver is the FeetechDriver.

    ``FeetechRobot(port="/dev/ttyACM0")`` drives the rig's own arm's description
    (``hardware/bus/arms/rig-feetech.toml``); pass a :class:`~hardware.bus.description.BusDescription`
    of family "feetech" for another arm. Everything else is BusRobot's.
    """

    def __init__(self, description="feetech", *args, **kw):
        family = description if isinstance(description, str) else getattr(description, "family", None)
        if family != "feetech":
            raise ConfigError(f"FeetechRobot(description): expected a feetech bus description, got {family!r}")
        super().__init__(description, *args, **kw)
