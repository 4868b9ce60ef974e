"""What BusRobot and BusDriver do the same way on every bus family, through each family's vendor SDK."""
from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np
import pytest

from hardware.bus.robot import BusRobot
from hardware.errors import HardwareFault
from planner import KinematicRobot

TICK = 2 * np.pi / 4096  # one tick of a 4096-tick servo (both arms' servos), 1.53e-3 rad


class StallingArm(KinematicRobot):
    """The arm behind the bus, whose 20th step takes 0.12 s (a machine that stalls): the host's read of
    that tick times out and its answers come late, during the next ticks."""

    def __init__(self):
        super().__init__()
        self.steps = 0

    def wait_tick(self):
        self.steps += 1
        if self.steps == 20:
            time.sleep(0.12)
        super().wait_tick()


@pytest.mark.parametrize("family", ["dynamixel", "feetech"])
def test_after_a_late_read_every_read_answers_its_own_tick(bus_emulators, family):
    """Without skipping the late answers, the read after the stall takes the stalled read's answers (the
    arm one tick back, 0.01 rad = 6.5 ticks off) and passes them for its own (both SDKs: dynamixel_sdk
    drops the input before each packet, which only hides answers that came in time)."""
    emu = bus_emulators(family, backend=StallingArm())
    bus = dataclasses.replace(emu.bus, port=emu.port, timeout_ms=50.0, miss_budget=20)
    rows = []
    with BusRobot(bus, pace=False) as robot:
        for k in range(40):
            q = np.zeros(6)
            q[1] = 0.01 * k
            robot.send_setpoint(q, False)
            robot.wait_tick()
            fb = robot.read_feedback()
            rows.append((fb.time, fb.q[1], q[1]))
        misses = robot.metadata()["read_misses"]
    assert misses >= 1
    t, got, cmd = map(np.array, zip(*rows))
    fresh = np.r_[True, np.diff(t) > 0]
    assert (~fresh).sum() == misses
    np.testing.assert_allclose(got[fresh], cmd[fresh], atol=TICK)  # the kinematic arm is where it was sent


def test_an_sdk_error_on_a_port_never_opened_says_the_port_is_not_open():
    """The message said "the port is still open" whether or not it was (found by a review)."""
    from hardware.bus.dynamixel import DynamixelDriver
    from hardware.errors import SdkFault

    driver = DynamixelDriver("/dev/rig-no-such-port", 1_000_000)

    def read():
        raise AttributeError("'NoneType' object has no attribute 'ser'")

    with pytest.raises(SdkFault, match=r"raised AttributeError in .*read\(\).*the port is not open") as e:
        driver.sdk_call(read)
    assert e.value.port_open is False and e.value.kind == "sdk_error"


class SlackRecordingArm(KinematicRobot):
    """The arm behind the bus, noting the timer slack of the thread that steps it (the emulator's)."""

    slack = None

    def wait_tick(self):
        import ctypes

        self.slack = ctypes.CDLL(None).prctl(30, 0, 0, 0, 0)  # PR_GET_TIMERSLACK, in ns
        super().wait_tick()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="timer slack is a Linux setting")
@pytest.mark.parametrize("family", ["dynamixel", "feetech"])
def test_a_bus_emulator_that_models_the_wire_wakes_on_time(bus_emulators, family):
    """With a baud rate the bus emulator sleeps in select until each status packet is due: at Linux's default
    timer slack (50 us) every such wake-up could come that late, 3 % of a tick at 1 Mbaud, so its thread asks
    for 1 us, as the rig's own emulator does; without a wire model it keeps the default."""
    import ctypes

    default = ctypes.CDLL(None).prctl(30, 0, 0, 0, 0)
    for baud, want in ((1_000_000, 1000), (None, default)):
        arm = SlackRecordingArm()
        emu = bus_emulators(family, backend=arm, baud=baud)
        with BusRobot(dataclasses.replace(emu.bus, port=emu.port), pace=False) as robot:
            robot.send_setpoint(np.zeros(6), False)
            robot.wait_tick()
        assert arm.slack == want, f"baud {baud}"


@pytest.mark.parametrize("family", ["dynamixel", "feetech"])
def test_a_second_controller_on_the_same_bus_is_refused_before_it_sends_a_byte(bus_emulators, family):
    """The vendor SDKs open the port without a lock: two runs on one bus would interleave their packets on
    one arm. The driver locks it (as SerialRobot does); the second connect is port_busy, and the first
    run goes on as if nothing had happened. Once the first closes, the port is free again."""
    emu = bus_emulators(family)
    first = BusRobot(family, port=emu.port, pace=False)
    with first:
        statuses = emu.statuses
        with pytest.raises(HardwareFault) as e:
            BusRobot(family, port=emu.port, pace=False).connect()
        assert e.value.kind == "port_busy" and emu.port in str(e.value) and "the port is in use" in str(e.value)
        assert emu.statuses == statuses  # the second driver sent nothing the servos answered
        first.send_setpoint(np.zeros(6), False)
        first.wait_tick()
        assert first.read_feedback().q.shape == (6,)
    with BusRobot(family, port=emu.port, pace=False) as again:
        again.wait_tick()


@pytest.mark.parametrize("family", ["dynamixel", "feetech"])
def test_a_refused_second_connect_leaves_the_first_runs_line_and_unread_bytes_alone(family):
    """A tty's settings and input queue belong to every descriptor on it: a lock taken after the SDK's own
    open (it sets the baud and flushes the input) refused the second controller too late, with the first
    run's line already at the second's baud and its status bytes in flight dropped. The lock comes first."""
    import os
    import termios

    from hardware.bus.robot import DRIVERS, load_class

    master, slave = os.openpty()
    cls = load_class(DRIVERS[family])
    first = cls(os.ttyname(slave), 1_000_000)
    first.open()
    try:
        fd = first._port.ser.fileno()
        in_flight = b"\xff\xff status bytes in flight for the first run"
        os.write(master, in_flight)
        deadline = time.monotonic() + 2
        while first._port.ser.in_waiting < len(in_flight) and time.monotonic() < deadline:
            time.sleep(0.005)
        line, waiting = termios.tcgetattr(fd), first._port.ser.in_waiting
        with pytest.raises(HardwareFault) as e:
            cls(os.ttyname(slave), 57_600).open()
        assert e.value.kind == "port_busy" and "exclusive lock held" in str(e.value)
        assert termios.tcgetattr(fd) == line and first._port.ser.in_waiting == waiting == len(in_flight)
    finally:
        first.close()
        os.close(master)
        os.close(slave)
