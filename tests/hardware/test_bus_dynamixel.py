"""Dynamixel Protocol 2.0: the emulator's codec answering dynamixel_sdk over real ptys, and BusRobot on it.

The SDK is the client everywhere (PortHandler on the pty path, PacketHandler(2.0), its Group classes);
the emulator stands for the servos and speaks the bytes they would.
"""
import os
import time

import dynamixel_sdk as sdk
import numpy as np
import pytest

from hardware.bus import dynamixel as D
from hardware.bus.description import default_bus, parse_bus
from hardware.bus.emulator import BusFaults
from hardware.bus.robot import BusRobot
from hardware.errors import HardwareFault
from planner import RobotFault, build_plan, run_plan
from planner.conformance import check_robot


@pytest.fixture
def client():
    """An SDK PortHandler + PacketHandler(2.0) factory on an emulator's pty; ports closed afterwards.

    The PortHandler is the driver's (:func:`hardware.bus.dynamixel.port_class`): the SDK's, with readPort
    waiting in select() instead of spinning, which in one process would hold the GIL against the emulator's
    thread for the SDK's whole 34 ms timeout on a loaded machine."""
    ports = []

    def make(emu):
        port = D.port_class(sdk)(emu.port)
        assert port.setBaudRate(1_000_000)
        ports.append(port)
        return port, sdk.PacketHandler(2.0)

    yield make
    for p in ports:
        p.closePort()


def _until(cond, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "the emulator did not get there"
        time.sleep(0.005)


def test_the_crc_is_the_sdks():
    rng = np.random.default_rng(1)
    ph = sdk.PacketHandler(2.0)
    for n in (1, 7, 64, 300):
        data = bytes(rng.integers(0, 256, n, dtype=np.uint8))
        assert D.crc16(data) == ph.updateCRC(0, list(data), n)


def test_stuffing_round_trips_and_only_after_ff_ff_fd():
    body = bytes([0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0xFD])
    assert D.stuff(body) == bytes([0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0xFD, 0x00, 0xFF, 0xFD])
    assert D.unstuff(D.stuff(body)) == body


def test_ping_read_write_with_stuffing_through_the_sdk(bus_emulators, client):
    emu = bus_emulators()
    port, ph = client(emu)
    model, result, error = ph.ping(port, 4)
    assert (model, result, error) == (1060, sdk.COMM_SUCCESS, 0)  # XL430-W250, as the description says
    # a value whose bytes hold FF FF FD: the SDK stuffs it, the servo must unstuff it
    result, error = ph.write4ByteTxRx(port, 2, D.ADDR_GOAL, 0x00FDFFFF)
    assert (result, error) == (sdk.COMM_SUCCESS, 0)
    assert emu.snapshot()["goal"][2] == 0x00FDFFFF
    value, result, _ = ph.read4ByteTxRx(port, 2, D.ADDR_GOAL)
    assert (value, result) == (0x00FDFFFF, sdk.COMM_SUCCESS)  # and the status packet comes back stuffed
    assert ph.ping(port, 9)[1] == sdk.COMM_RX_TIMEOUT  # no servo 9 on the bus
    # the operating mode is EEPROM: refused with the access error while the torque is on
    assert ph.write1ByteTxRx(port, 2, D.ADDR_TORQUE, 1) == (sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 2, D.ADDR_MODE, 4) == (sdk.COMM_SUCCESS, D.ERR_ACCESS)
    assert emu.codec.crc_errors == 0


def test_sync_write_steps_the_arm_and_sync_and_bulk_read_report_it(bus_emulators, client):
    emu = bus_emulators()
    port, ph = client(emu)
    bus = emu.bus
    for i in bus.ids:
        assert ph.write1ByteTxRx(port, i, D.ADDR_TORQUE, 1) == (sdk.COMM_SUCCESS, 0)
    q = np.radians([10, -20, 30, -40, 50, -60])
    w = sdk.GroupSyncWrite(port, ph, D.ADDR_GOAL, 4)
    for jm, v in zip(bus.joints, q):
        assert w.addParam(jm.id, list((jm.to_ticks(v) & 0xFFFFFFFF).to_bytes(4, "little")))
    for _ in range(60):  # 60 ticks of 10 ms for the ideal servo (tau 20 ms): there
        assert w.txPacket() == sdk.COMM_SUCCESS
        time.sleep(0.01)
    _until(lambda: emu.ticks == 60)  # a sync write has no status packet: wait until the servos took them all
    r = sdk.GroupSyncRead(port, ph, D.ADDR_POSITION, 4)
    for i in bus.ids:
        r.addParam(i)
    assert r.txRxPacket() == sdk.COMM_SUCCESS
    got = [jm.to_rad(D._signed(r.getData(jm.id, D.ADDR_POSITION, 4), 32)) for jm in bus.joints]
    assert np.allclose(got, q, atol=2 * bus.joints[0].rad_per_tick)
    b = sdk.GroupBulkRead(port, ph)
    assert b.addParam(1, D.ADDR_MODEL, 2) and b.addParam(3, D.ADDR_POSITION, 4)
    assert b.txRxPacket() == sdk.COMM_SUCCESS
    assert b.getData(1, D.ADDR_MODEL, 2) == 1020
    assert D._signed(b.getData(3, D.ADDR_POSITION, 4), 32) == bus.joints[2].to_ticks(q[2])


def test_connect_sets_the_modes_checks_models_holds_and_enables(bus_emulators):
    emu = bus_emulators()
    with BusRobot("dynamixel", port=emu.port, pace=False) as robot:
        snap = emu.snapshot()
        assert robot.models["joint1"] == 1020 and robot.models["joint6"] == 1060
        assert snap["mode"][1] == snap["mode"][6] == 4 and snap["mode"][2] == 3  # extended where the arm needs it
        assert all(snap["torque"][i] == 1 for i in emu.bus.ids)
        assert emu.ticks == 0  # nothing moved: goal := present was written before the torque came on
        assert all(snap["goal"][jm.id] == jm.to_ticks(0.0) for jm in emu.bus.joints)
        meta = robot.metadata()
        assert meta["backend"] == "dynamixel" and meta["reads"] == 1 and meta["suction"] == "register"


@pytest.mark.parametrize("kw,kind,words", [
    ({"models": {4: 1200}}, "servo_model", "joint4 (id 4) reports model number 1200"),
    ({"limits": {2: (1500, 2600)}}, "servo_limits", "joint2 (id 2)"),
    ({"faults": BusFaults(silent_id=5)}, "servo_silent", "joint5 (id 5"),
    ({"faults": BusFaults(alarm_id=3, alarm_after=0)}, None, None),
])
def test_a_servo_that_is_not_as_described_refuses_the_connect(bus_emulators, kw, kind, words):
    emu = bus_emulators(**kw)
    robot = BusRobot("dynamixel", port=emu.port, pace=False)
    if kind is None:  # an alarm injected "at tick 0" comes with the first tick, not before: connect is fine
        robot.connect()
        robot.close()
        return
    with pytest.raises(HardwareFault) as e:
        robot.connect()
    assert e.value.kind == kind and words in str(e.value)
    assert not robot.connected and emu.ticks == 0
    assert all(t == 0 for t in emu.snapshot()["torque"].values())  # no torque: nothing can move


def _carry(robot, ticks):
    """Hold the rest pose with the suction on for ``ticks`` ticks (a block on the cup)."""
    q = np.zeros(6)
    for _ in range(ticks):
        robot.send_setpoint(q, True)
        robot.wait_tick()


@pytest.mark.parametrize("faults,kind,words", [
    (BusFaults(silent_id=3, silent_after=5), "servo_silent", "joint3 (id 3"),
    (BusFaults(alarm_id=2, alarm_after=5), "servo_overheat", "overheating"),
    (BusFaults(overload_id=4, overload_after=5), "servo_overload", "present load +100 %"),
    (BusFaults(corrupt_after=5), "bus_corrupt", "Incorrect status packet"),
    (BusFaults(disconnect_after=5), "device_gone", "went away"),
])
def test_each_fault_mid_run_has_its_kind_and_leaves_the_suction_on(bus_emulators, faults, kind, words):
    emu = bus_emulators(faults=faults)
    robot = BusRobot("dynamixel", port=emu.port, pace=False)
    robot.connect()
    with pytest.raises(HardwareFault) as e:
        _carry(robot, 20)
    assert e.value.kind == kind and words in str(e.value), str(e.value)
    robot.stop()  # goal := present, best effort on a failing bus: raises nothing
    assert emu.suction is True  # the pump is still on: the block is not dropped
    robot.close()
    assert emu.suction is True


def test_sporadic_corruption_is_ridden_through_and_counted(bus_emulators):
    """Plain Sync Read (firmware without the fast one): a corrupted status is a missed tick, counted."""
    emu = bus_emulators(faults=BusFaults(corrupt_every=23), fast_read=False)
    with BusRobot("dynamixel", port=emu.port, pace=False) as robot:
        _carry(robot, 40)
        m, meta = robot.metrics(), robot.metadata()
    assert not meta["fast_sync_read"]
    assert m["bus_read_misses"] >= 1 and m["max_consecutive_misses"] <= 2 and emu.corrupted >= 1


def test_a_corrupted_fast_read_is_read_again_the_plain_way_in_the_same_tick(bus_emulators):
    """Fast Sync Read: one status packet for all six, so a corrupted one is re-read by a plain Sync Read at
    once; the tick is not missed, the re-read is counted."""
    emu = bus_emulators(faults=BusFaults(corrupt_every=9))  # never two fast packets in a row
    with BusRobot("dynamixel", port=emu.port, pace=False) as robot:
        _carry(robot, 40)
        m, meta = robot.metrics(), robot.metadata()
    assert meta["fast_sync_read"] and emu.corrupted >= 3
    assert meta["fast_read_failures"] >= 3 and m["bus_read_misses"] <= meta["fast_read_failures"] // 2


def test_firmware_without_fast_sync_read_falls_back_to_sync_read_once(bus_emulators):
    emu = bus_emulators(fast_read=False)
    with BusRobot("dynamixel", port=emu.port, pace=False) as robot:
        _carry(robot, 10)
        meta = robot.metadata()
    # two tries (FAST_TRIES), each read again the plain way at once: no tick missed
    assert meta["fast_sync_read"] is False and meta["fast_read_failures"] == 2 and meta["read_misses"] == 0
    fast = bus_emulators()
    with BusRobot("dynamixel", port=fast.port, pace=False) as robot:
        _carry(robot, 10)
        meta = robot.metadata()
    assert meta["fast_sync_read"] is True and meta["fast_read_failures"] == 0 and meta["read_misses"] == 0
    # one unanswered fast read (a stall of the host looks the same) is not taken for old firmware
    late = bus_emulators(fast_read=False)
    with BusRobot("dynamixel", port=late.port, pace=False) as robot:  # the connect's read: unanswered
        late.fast_read = True
        _carry(robot, 10)
        meta = robot.metadata()
    assert meta["fast_sync_read"] is True and meta["read_misses"] == 0


def test_bus_robot_keeps_the_robot_contract(bus_emulators):
    emu = bus_emulators()

    def fault(robot):
        emu.faults.silent_id, emu.faults.silent_after = 2, 0

    rules = check_robot(lambda: BusRobot("dynamixel", port=emu.port), fault=fault)
    assert "fault_is_robot_fault" in rules and "stop_keeps_suction" in rules


def test_a_plan_through_the_bus_tracks_it(bus_emulators):
    """The default plan's first seconds on the ideal servo behind the bus: the joints follow the commands."""
    emu = bus_emulators()
    samples = build_plan().sample(0.01)
    ticks = []

    class Enough(Exception):
        pass

    def recorder(tick):
        ticks.append(tick)
        if len(ticks) == 300:
            raise Enough

    with BusRobot("dynamixel", port=emu.port) as robot:
        with pytest.raises(Enough):
            run_plan(samples, robot, recorder)
    q_cmd = np.array([t.q_cmd for t in ticks])
    q = np.array([t.feedback.q for t in ticks])
    assert emu.ticks >= 299 and np.max(np.abs(q[5:] - q_cmd[4:-1])) < 0.05  # a 20 ms lag, no more


def test_a_relay_suction_writes_its_bytes(bus_emulators):
    """The suction on a separate relay (a pty stands for its USB port): the on/off bytes, only on a change."""
    master, slave = os.openpty()
    try:
        table = {f"joint{jm_i + 1}": {"id": jm.id, "ticks_per_rev": jm.ticks_per_rev, "zero": jm.zero,
                                      "direction": jm.direction, "mode": jm.mode}
                 for jm_i, jm in enumerate(default_bus("dynamixel").joints)}
        table["suction"] = {"kind": "relay", "port": os.ttyname(slave), "on": "A0 01 01 A2", "off": [160, 1, 0, 161]}
        emu = bus_emulators()
        with BusRobot(parse_bus(table, family="dynamixel"), port=emu.port, pace=False) as robot:
            _carry(robot, 3)
            robot.send_setpoint(np.zeros(6), False)
            robot.wait_tick()
        got = os.read(master, 64)
        assert got == bytes.fromhex("A00101A2") + bytes([160, 1, 0, 161])
    finally:
        os.close(master)
        os.close(slave)


def test_a_missing_port_is_a_fault_not_a_traceback():
    with pytest.raises(RobotFault) as e:
        BusRobot("dynamixel", port="/dev/does-not-exist").connect()
    assert e.value.kind == "port_unavailable"


def test_a_fast_read_that_carries_a_servo_s_refusal_is_read_again_and_names_the_servo(bus_emulators):
    """An error field other than the alert bit in the fast packet: the plain read that follows says which
    servo refused, and what (the fast packet's own error fields are the servos', not the SDK's)."""
    emu = bus_emulators()
    robot = BusRobot("dynamixel", port=emu.port, pace=False)
    robot.connect()
    emu.codec.error_byte = lambda alarm: 0x04  # every servo now answers "data range error"
    with pytest.raises(HardwareFault) as e:
        for _ in range(10):
            robot.send_setpoint(np.zeros(6), False)
            robot.wait_tick()
    assert e.value.kind == "servo_refused" and "joint1 (id 1" in str(e.value) and "data range error" in str(e.value)
    assert robot.driver.fast_failures >= 1
    robot.close()


def test_one_servo_without_the_fast_read_makes_the_driver_read_the_plain_way_for_good(bus_emulators):
    """A replacement servo of older firmware among newer ones: its part of the fast packet never comes. Two
    fast reads fail in a row while the plain reads work: from then on every read is plain, none is missed."""
    emu = bus_emulators()
    fast_status = emu.codec.fast_status
    emu.codec.fast_status = lambda blocks, count, length: fast_status([b for b in blocks if b[0] != 6], count, length)
    with BusRobot("dynamixel", port=emu.port, pace=False) as robot:
        _carry(robot, 20)
        meta = robot.metadata()
    assert meta["fast_sync_read"] is False and meta["fast_read_failures"] == 2 and meta["read_misses"] == 0


def test_fast_data_that_could_be_stuffed_is_read_again_the_plain_way(bus_emulators):
    """Velocity -1 (FF FF FF FF) before a position whose low byte is FD: the fast packet's data holds FF FF FD,
    which a stuffing firmware would have stuffed and the SDK's fast path would not remove. The driver takes
    the plain read's values (the SDK removes the stuffing there), and keeps the fast read for the next tick."""
    emu = bus_emulators()
    with BusRobot("dynamixel", port=emu.port, pace=False) as robot:
        _carry(robot, 3)
        lay = emu.codec.layout
        with emu._lock:
            D.put(emu.mem[6], *lay["velocity"], 0xFFFFFFFF)
            D.put(emu.mem[6], *lay["position"], 0x08FD)
        before = robot.driver.fast_failures
        state = robot.driver.sync_read_state(robot.bus.ids)
        assert state[6][:2] == (0x08FD, -1) and robot.driver.fast_failures == before + 1
        assert robot.driver.fast_read is True and not robot.driver._plain_next


def test_a_read_polls_only_around_when_the_announced_status_can_have_crossed_the_wire(monkeypatch):
    """The driver's PortHandler keeps the wire's time: written bytes cross it at 10 bits a byte, and a
    status packet the driver announces cannot all be in before it has crossed too. Around then a read
    polls (select with no timeout); before, it sleeps until poll_before_s ahead of it; long after, it
    sleeps a millisecond at a time again. Checked on a real pty with the SDK's own PortHandler setup."""
    master, slave = os.openpty()
    waits = []
    real_select = D.select.select

    def recording(r, w, x, timeout):
        waits.append(timeout)
        return real_select(r, w, x, 0)  # nothing is sent here: return at once, whatever was asked

    port = D.port_class(sdk)(os.ttyname(slave))
    try:
        assert port.setBaudRate(57_600)  # 10/57600 s a byte: 174 us
        byte_s = 10 / 57_600
        t0 = time.monotonic()
        port.writePort(bytes(44))
        assert t0 + 44 * byte_s <= port._wire_free <= time.monotonic() + 44 * byte_s
        port.expect(92)
        assert port._due == pytest.approx(port._wire_free + 92 * byte_s, abs=1e-12)
        monkeypatch.setattr(D.select, "select", recording)
        assert port.readPort(10) == b""  # 23 ms before the packet can be in: sleeps, at most 1 ms
        assert 0 < waits[-1] <= 1e-3
        port._due = time.monotonic() + port.poll_before_s / 2  # within poll_before_s of it: polls
        port.readPort(10)
        assert waits[-1] == 0.0
        port._due = time.monotonic() - port.poll_after_s - 1e-3  # long overdue (a silent servo): sleeps again
        port.readPort(10)
        assert waits[-1] == 1e-3
    finally:
        monkeypatch.undo()
        port.closePort()
        os.close(master)
        os.close(slave)
