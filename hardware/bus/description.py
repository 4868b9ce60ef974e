"""A servo-bus description: which servo id drives which joint, in which units, and how the suction switches.

Family-agnostic (Dynamixel and Feetech alike). As a scenario's ``[backend]``::

    [backend]
    kind = "dynamixel"            # or "feetech": the bus family
    port = "/dev/ttyUSB0"         # rig run --port overrides it

    [backend.bus]
    baud = 1000000
    timeout_ms = 100              # how long a status packet may take (optional; default: the SDK's own)
    miss_budget = 2               # ticks in a row whose read may fail before the run stops (optional)
    [backend.bus.joint1]          # one table per joint, joint1 .. joint6 (all six)
    id = 1                        # the servo's bus id
    ticks_per_rev = 4096          # encoder ticks per motor revolution
    zero = 2048                   # ticks at joint angle 0
    direction = 1                 # +1: ticks grow with the joint angle, -1: the other way
    gear = 1.0                    # motor revolutions per joint revolution (optional)
    mode = "extended"             # "position" (one turn, limits in the servo) or "extended" (multi-turn)
    model = 1020                  # optional: the model number the ping must report
    [backend.bus.suction]         # how the cup's pump/valve switches (optional: none)
    kind = "register"             # a register on a bus id (an I/O board, a spare servo's output)
    id = 7
    address = 65
    size = 1
    on = 1
    off = 0
    # kind = "relay": a separate pyserial relay: port = "/dev/ttyUSB1", baud = 9600,
    #                 on = "A0 01 01 A2", off = "A0 01 00 A1" (hex bytes)

:func:`parse_bus` checks every key and raises :class:`hardware.errors.BusConfigError`
(``key`` = the key path inside the bus table, ``line`` when known) for a
duplicate id, a missing joint, ``ticks_per_rev <= 0``, a direction other than
+-1, an unknown key or a wrong type. The scenario reader re-raises it naming
the file, ``backend.bus.<key>`` and its line.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from typing import Callable, Optional

import numpy as np

from planner.arm import N_JOINTS

from ..errors import BusConfigError

TAU = 2.0 * math.pi
FAMILIES = ("dynamixel", "feetech")
MODES = ("position", "extended")
SUCTION_KINDS = ("register", "relay", "none")
BUS_KEYS = {"baud", "port", "suction", "miss_budget", "timeout_ms", *(f"joint{j}" for j in range(1, N_JOINTS + 1))}
JOINT_KEYS = {"id", "ticks_per_rev", "zero", "direction", "gear", "mode", "model"}
SUCTION_KEYS = {"register": {"kind", "id", "address", "size", "on", "off", "model"},
                "relay": {"kind", "port", "baud", "on", "off"}, "none": {"kind"}}
MAX_ID = 252


@dataclass(frozen=True)
class JointMap:
    """One joint on the bus: servo ``id``; ``ticks_per_rev`` encoder ticks per motor turn, ``zero`` the
    ticks at joint angle 0, ``direction`` +-1, ``gear`` motor turns per joint turn; ``mode`` "position"
    or "extended" (multi-turn); ``model`` the model number a ping must report (None: any)."""

    id: int
    ticks_per_rev: int
    zero: int
    direction: int
    gear: float = 1.0
    mode: str = "position"
    model: Optional[int] = None

    @property
    def rad_per_tick(self) -> float:
        return TAU / (self.ticks_per_rev * self.gear)

    def to_ticks(self, q_rad: float) -> int:
        """The goal position in ticks for joint angle ``q_rad`` (rounded to the nearest tick, half to even)."""
        return _ticks(float(q_rad), self.zero, self.direction, self.rad_per_tick)

    def to_rad(self, ticks: int) -> float:
        """The joint angle (rad) of a position in ticks."""
        return _rad(int(ticks), self.zero, self.direction, self.rad_per_tick)

    def motor_rev_s_to_rad_s(self, rev_s: float) -> float:
        """A motor speed (revolutions per second) as the joint's angular speed (rad/s)."""
        return _rad_s(float(rev_s), self.direction, self.gear)


# The unit conversions, written once, on one joint's numbers (Python scalars: a tick's six joints are six
# calls, cheaper than numpy's per-call cost on arrays this small).
def _ticks(q: float, zero: int, direction: int, rad_per_tick: float) -> int:
    return zero + round(direction * q / rad_per_tick)  # round(): half to even


def _rad(ticks: int, zero: int, direction: int, rad_per_tick: float) -> float:
    return direction * (ticks - zero) * rad_per_tick


def _rad_s(rev_s: float, direction: int, gear: float) -> float:
    return direction * rev_s * TAU / gear


def _rev_s(qd: float, direction: int, gear: float) -> float:
    return direction * qd * gear / TAU


def _floats(x) -> list:
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]


@dataclass(frozen=True)
class SuctionMap:
    """How the suction switches. ``kind`` "register": write ``on``/``off`` (``size`` bytes) at ``address``
    of bus ``id`` (``model``: what the id's ping must report, None: any); "relay": write the bytes
    ``on``/``off`` to a separate pyserial ``port`` at ``baud``; "none": no suction (a plan that turns it
    on is refused by the robot)."""

    kind: str = "none"
    id: Optional[int] = None
    address: Optional[int] = None
    size: int = 1
    on: object = 1
    off: object = 0
    port: Optional[str] = None
    baud: int = 9600
    model: Optional[int] = None


@dataclass(frozen=True)
class BusDescription:
    """A whole bus: ``family`` ("dynamixel", "feetech"), ``port`` (pyserial device or pty, None: given
    at run time), ``baud``, ``joints`` (six :class:`JointMap`, joint order 1..6), ``suction``,
    ``miss_budget`` (consecutive ticks whose read may fail before the run stops), ``timeout_ms`` (how
    long a status packet may take; None: the SDK's own, about 34 ms), and ``source``
    (where it was read) with ``line_of`` (key path -> line) for messages."""

    family: str
    port: Optional[str]
    baud: int
    joints: tuple
    suction: SuctionMap = SuctionMap()
    miss_budget: int = 2
    timeout_ms: Optional[float] = None
    source: str = "bus"
    prefix: str = ""
    line_of: Optional[Callable[[str], Optional[int]]] = field(default=None, compare=False, repr=False)

    @property
    def ids(self) -> list[int]:
        return [j.id for j in self.joints]

    @cached_property
    def _per_joint(self) -> tuple:
        """``(zero, direction, rad_per_tick, gear)`` of each joint, joints 1..6."""
        return tuple((j.zero, j.direction, j.rad_per_tick, j.gear) for j in self.joints)

    def to_ticks(self, q) -> list[int]:
        """Every joint's goal position in ticks for the joint angles ``q`` (as :meth:`JointMap.to_ticks`)."""
        return [_ticks(v, z, d, r) for v, (z, d, r, _) in zip(_floats(q), self._per_joint, strict=True)]

    def to_rad(self, ticks) -> np.ndarray:
        """Every joint's angle (rad) of the positions ``ticks`` (as :meth:`JointMap.to_rad`)."""
        return np.array([_rad(int(t), z, d, r) for t, (z, d, r, _) in zip(ticks, self._per_joint, strict=True)])

    def motor_rev_s_to_rad_s(self, rev_s) -> np.ndarray:
        """Every joint's angular speed (rad/s) of the motor speeds ``rev_s`` (revolutions per second)."""
        return np.array([_rad_s(v, d, g) for v, (_, d, _, g) in zip(_floats(rev_s), self._per_joint, strict=True)])

    def rad_s_to_motor_rev_s(self, qd) -> np.ndarray:
        """The motor speeds (revolutions per second) of every joint's angular speed ``qd`` (rad/s)."""
        return np.array([_rev_s(v, d, g) for v, (_, d, _, g) in zip(_floats(qd), self._per_joint, strict=True)])

    def where(self, key: str) -> str:
        """``source:line: prefix.key``: where a key of this description is written, for a message."""
        line = self.line_of(self.prefix + key) if self.line_of else None
        return f"{self.source}" + (f":{line}" if line else "") + f": {self.prefix}{key}"

    def with_port(self, port: Optional[str]) -> "BusDescription":
        """The same bus on another port (``rig run --port``); unchanged when ``port`` is None."""
        if port is None:
            return self
        import dataclasses

        return dataclasses.replace(self, port=port)


def _int(table: dict, key: str, path: str, err, *, lo=None, hi=None, default=None, what="a whole number"):
    v = table.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int):
        raise err(path, f"expected {what}, got {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        rng = f"{lo}..{hi}" if hi is not None else f">= {lo}"
        raise err(path, f"expected {what} in {rng}, got {v}")
    return v


def _unknown(table: dict, allowed: set, prefix: str, err) -> None:
    for k in table:
        if k not in allowed:
            raise err(f"{prefix}{k}", f"unknown key; expected one of {sorted(allowed)}")


def _joint(t, name: str, err) -> JointMap:
    if not isinstance(t, dict):
        raise err(name, f"expected a table [{name}] (id, ticks_per_rev, zero, direction), got {t!r}")
    _unknown(t, JOINT_KEYS, f"{name}.", err)
    for k in ("id", "ticks_per_rev", "zero", "direction"):
        if k not in t:
            raise err(f"{name}.{k}", f"missing; [{name}] needs id, ticks_per_rev, zero and direction")
    sid = _int(t, "id", f"{name}.id", err, lo=0, hi=MAX_ID, what="a servo id")
    tpr = t["ticks_per_rev"]
    if isinstance(tpr, bool) or not isinstance(tpr, int) or tpr <= 0:
        raise err(f"{name}.ticks_per_rev", f"expected encoder ticks per revolution, a whole number > 0, got {tpr!r}")
    zero = _int(t, "zero", f"{name}.zero", err, what="the ticks at joint angle 0 (a whole number)")
    direction = t["direction"]
    if isinstance(direction, bool) or direction not in (1, -1):
        raise err(f"{name}.direction", f"expected 1 or -1, got {direction!r}")
    gear = t.get("gear", 1.0)
    if isinstance(gear, bool) or not isinstance(gear, (int, float)) or not math.isfinite(gear) or gear <= 0:
        raise err(f"{name}.gear", f"expected motor turns per joint turn, a number > 0, got {gear!r}")
    mode = t.get("mode", "position")
    if mode not in MODES:
        raise err(f"{name}.mode", f"expected one of {list(MODES)}, got {mode!r}")
    model = t.get("model")
    if model is not None:
        model = _int(t, "model", f"{name}.model", err, lo=0, hi=0xFFFF, what="a model number")
    return JointMap(sid, tpr, zero, int(direction), float(gear), mode, model)


def _hex_bytes(v, path: str, err) -> bytes:
    if isinstance(v, list) and all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= 255 for x in v):
        return bytes(v)
    if isinstance(v, str):
        try:
            return bytes.fromhex(v)
        except ValueError:
            pass
    raise err(path, f"expected the relay's bytes as hex (\"A0 01 01 A2\") or a list of 0..255, got {v!r}")


def _suction(t, err) -> SuctionMap:
    if not isinstance(t, dict):
        raise err("suction", f"expected a table [suction] with kind = {' | '.join(SUCTION_KINDS)}, got {t!r}")
    kind = t.get("kind")
    if kind not in SUCTION_KINDS:
        raise err("suction.kind", f"expected one of {list(SUCTION_KINDS)}, got {kind!r}")
    _unknown(t, SUCTION_KEYS[kind], "suction.", err)
    if kind == "none":
        return SuctionMap()
    if kind == "relay":
        port = t.get("port")
        if not isinstance(port, str) or not port:
            raise err("suction.port", f"expected the relay's pyserial URL or device path, got {port!r}")
        for k in ("on", "off"):
            if k not in t:
                raise err(f"suction.{k}", "missing; a relay needs the bytes that switch it on and off")
        return SuctionMap("relay", port=port, baud=_int(t, "baud", "suction.baud", err, lo=1, default=9600),
                          on=_hex_bytes(t["on"], "suction.on", err), off=_hex_bytes(t["off"], "suction.off", err))
    for k in ("id", "address"):
        if k not in t:
            raise err(f"suction.{k}", "missing; a register suction needs id and address (size, on, off optional)")
    size = _int(t, "size", "suction.size", err, default=1, what="a register size in bytes (1, 2 or 4)")
    if size not in (1, 2, 4):
        raise err("suction.size", f"expected 1, 2 or 4 bytes, got {size}")
    top = (1 << (8 * size)) - 1
    on = _int(t, "on", "suction.on", err, lo=0, hi=top, default=1, what="the value that switches it on")
    off = _int(t, "off", "suction.off", err, lo=0, hi=top, default=0, what="the value that switches it off")
    if on == off:
        raise err("suction.on", f"on and off are both {on}: the suction could never switch")
    model = t.get("model")
    if model is not None:
        model = _int(t, "model", "suction.model", err, lo=0, hi=0xFFFF, what="a model number")
    return SuctionMap("register", id=_int(t, "id", "suction.id", err, lo=0, hi=MAX_ID, what="a servo id"),
                      address=_int(t, "address", "suction.address", err, lo=0, hi=0xFFFF, what="a register address"),
                      size=size, on=on, off=off, model=model)


def parse_bus(table: dict, where: str = "bus", *, family: str, port: Optional[str] = None,
              prefix: str = "", line_of: Optional[Callable[[str], Optional[int]]] = None) -> BusDescription:
    """A :class:`BusDescription` from a bus table (the module docstring's keys); ``where`` names the file.

    ``family``: the bus family (the scenario's ``backend.kind``); ``port``: the port when the table has
    none; ``prefix`` (``"backend.bus."``) and ``line_of`` (key path -> line) say where keys are written.
    Raises :class:`BusConfigError` naming the key (and its line when ``line_of`` knows it).
    """
    def err(key: str, detail: str) -> BusConfigError:
        return BusConfigError(prefix + key, detail, where=where, line=line_of(prefix + key) if line_of else None)

    if family not in FAMILIES:
        raise err("family", f"expected one of {list(FAMILIES)}, got {family!r}")
    if not isinstance(table, dict):
        raise err("", f"expected a table of bus settings, got {table!r}")
    _unknown(table, BUS_KEYS, "", err)
    baud = _int(table, "baud", "baud", err, lo=1, default=1_000_000, what="a baud rate")
    port = table.get("port", port)
    if port is not None and (not isinstance(port, str) or not port):
        raise err("port", f"expected a pyserial URL or device path, got {port!r}")
    joints, seen = [], {}
    for j in range(1, N_JOINTS + 1):
        name = f"joint{j}"
        if name not in table:
            raise err(name, f"missing; the arm has {N_JOINTS} joints and each needs a table [{prefix}{name}]")
        jm = _joint(table[name], name, err)
        if jm.id in seen:
            raise err(f"{name}.id", f"id {jm.id} is already the id of {seen[jm.id]}: every joint needs its own servo")
        seen[jm.id] = name
        joints.append(jm)
    suction = _suction(table["suction"], err) if "suction" in table else SuctionMap()
    miss = _int(table, "miss_budget", "miss_budget", err, lo=0, hi=100, default=2)
    timeout = table.get("timeout_ms")
    if timeout is not None and (isinstance(timeout, bool) or not isinstance(timeout, (int, float))
                                or not 0 < timeout <= 10_000):
        raise err("timeout_ms", f"expected milliseconds in (0, 10000], got {timeout!r}")
    return BusDescription(family, port, baud, tuple(joints), suction, miss,
                          None if timeout is None else float(timeout), where, prefix, line_of)


def default_bus_path(family: str):
    """The package's bus description of the rig's own arm for ``family`` (``arms/rig-<family>.toml``)."""
    return resources.files("hardware.bus") / "arms" / f"rig-{family}.toml"


def default_bus(family: str, port: Optional[str] = None) -> BusDescription:
    """The bus description of the rig's own arm for ``family``, on ``port``."""
    if family not in FAMILIES:
        raise BusConfigError("family", f"expected one of {list(FAMILIES)}, got {family!r}", where="bus")
    path = default_bus_path(family)
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    return parse_bus(data, str(path), family=family, port=port)
