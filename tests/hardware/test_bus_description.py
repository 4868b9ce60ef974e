"""The servo-bus description: units, and every bad key named (hardware.bus.description)."""
import copy
import math

import numpy as np
import pytest

from hardware.bus.description import JointMap, default_bus, default_bus_path, parse_bus
from hardware.errors import BusConfigError, ConfigError
from planner import DEFAULT_ARM


def _table():
    t = {"baud": 1_000_000}
    for j in range(1, 7):
        t[f"joint{j}"] = {"id": j, "ticks_per_rev": 4096, "zero": 2048, "direction": 1}
    t["suction"] = {"kind": "register", "id": 7, "address": 65}
    return t


def test_ticks_and_radians_round_trip_with_direction_and_gear():
    jm = JointMap(3, 4096, 2048, -1, gear=2.0)
    assert jm.to_ticks(0.0) == 2048
    assert jm.to_ticks(math.pi / 2) == 2048 - 2048  # a quarter joint turn is half a motor turn, backwards
    for q in np.linspace(-3, 3, 41):
        assert abs(jm.to_rad(jm.to_ticks(q)) - q) <= jm.rad_per_tick / 2 + 1e-12
    assert jm.motor_rev_s_to_rad_s(1.0) == pytest.approx(-math.pi)  # one motor turn a second, geared 2:1


def test_a_whole_bus_converts_as_each_of_its_joints_does():
    t = _table()
    t["joint2"].update(direction=-1, gear=2.0)
    t["joint5"].update(ticks_per_rev=1024, zero=100, gear=3.5)
    bus = parse_bus(t, "arm.toml", family="dynamixel")
    rng = np.random.default_rng(7)
    for _ in range(50):
        q, ticks, rev_s = rng.uniform(-3, 3, 6), rng.integers(-5000, 9000, 6), rng.uniform(-2, 2, 6)
        assert bus.to_ticks(q) == [jm.to_ticks(v) for jm, v in zip(bus.joints, q)]
        assert bus.to_rad(ticks).tolist() == [jm.to_rad(v) for jm, v in zip(bus.joints, ticks)]
        assert bus.motor_rev_s_to_rad_s(rev_s).tolist() == [jm.motor_rev_s_to_rad_s(v) for jm, v in zip(bus.joints, rev_s)]
        np.testing.assert_allclose(bus.rad_s_to_motor_rev_s(bus.motor_rev_s_to_rad_s(rev_s)), rev_s, rtol=1e-12)
    half = bus.joints[0].rad_per_tick / 2  # exactly half a tick: both round half to even
    assert bus.to_ticks([half, 3 * half, 0, 0, 0, 0])[0] == bus.joints[0].to_ticks(half) == 2048
    assert bus.joints[0].to_ticks(3 * half) == 2050


def test_a_good_table_parses_in_joint_order():
    bus = parse_bus(_table(), "arm.toml", family="dynamixel", port="/dev/ttyUSB0")
    assert bus.ids == [1, 2, 3, 4, 5, 6] and bus.port == "/dev/ttyUSB0" and bus.suction.kind == "register"
    assert bus.with_port("/dev/pts/9").port == "/dev/pts/9" and bus.with_port(None) is bus


@pytest.mark.parametrize("edit,key,words", [
    (lambda t: t["joint4"].update(id=2), "joint4.id", "already the id of joint2"),
    (lambda t: t.pop("joint5"), "joint5", "missing"),
    (lambda t: t["joint2"].update(ticks_per_rev=0), "joint2.ticks_per_rev", "> 0"),
    (lambda t: t["joint1"].update(direction=2), "joint1.direction", "1 or -1"),
    (lambda t: t["joint6"].update(zer0=5), "joint6.zer0", "unknown key"),
    (lambda t: t["joint3"].update(id="3"), "joint3.id", "a servo id"),
    (lambda t: t["joint3"].update(mode="velocity"), "joint3.mode", "position"),
    (lambda t: t.update(baud=True), "baud", "baud rate"),
    (lambda t: t["suction"].update(on=0), "suction.on", "could never switch"),
    (lambda t: t.update(suction={"kind": "relay", "on": "A0 01 01 A2", "off": "A0 01 00 A1"}), "suction.port",
     "pyserial URL"),
    (lambda t: t.update(suction={"kind": "relay", "port": "loop://", "on": "zz", "off": "00"}), "suction.on", "hex"),
])
def test_each_bad_key_is_named(edit, key, words):
    t = copy.deepcopy(_table())
    edit(t)
    lines = {f"backend.bus.{key}": 17}
    with pytest.raises(BusConfigError) as e:
        parse_bus(t, "arm.toml", family="dynamixel", prefix="backend.bus.", line_of=lines.get)
    assert e.value.key == f"backend.bus.{key}" and words in e.value.detail
    assert isinstance(e.value, ConfigError) and e.value.line == 17 and str(e.value).startswith("arm.toml:17: ")


def test_the_rig_arms_description_covers_the_arm_model():
    """The shipped description: six ids, and the joints beyond one turn (+-200, +-180 deg) in extended mode."""
    bus = default_bus("dynamixel")
    assert bus.ids == [1, 2, 3, 4, 5, 6] and bus.suction.id == 7 and default_bus_path("dynamixel").is_file()
    for j, jm in enumerate(bus.joints):
        turn = math.pi / jm.gear
        needs_turns = max(-DEFAULT_ARM.q_min[j], DEFAULT_ARM.q_max[j]) >= turn - jm.rad_per_tick
        assert (jm.mode == "extended") == needs_turns, f"joint{j + 1}"
    with pytest.raises(BusConfigError, match="family"):
        default_bus("herkulex")
