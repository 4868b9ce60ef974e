"""Real-time scheduling of a robot's control thread (SCHED_FIFO): raised while connected, put back on close,
children at the normal policy, a clear refusal (before any port opens) where the system or the user may not."""
import os
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from hardware import BusRobot, SerialRobot
from hardware.backends import IdealServo
from hardware.errors import ConfigError
from hardware.realtime import RealtimeError, RealtimeThread, check_priority
from helpers import ROOT

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SCHED_FIFO is Linux's")

FIFO = getattr(os, "SCHED_FIFO", None)
RESET = getattr(os, "SCHED_RESET_ON_FORK", 0)


def _may_raise() -> bool:
    """Whether this process may use SCHED_FIFO at 50 (root, CAP_SYS_NICE or an rtprio limit): tried on a thread."""
    ok = []

    def probe():
        try:
            os.sched_setscheduler(0, FIFO, os.sched_param(50))
            ok.append(True)
        except PermissionError:
            ok.append(False)

    th = threading.Thread(target=probe)
    th.start()
    th.join()
    return ok[0]


needs_rt = pytest.mark.skipif(FIFO is None or not _may_raise(), reason="this user may not use SCHED_FIFO here")


def policy() -> int:
    return os.sched_getscheduler(threading.get_native_id()) & ~RESET


def _on_a_thread(fn):
    """Run ``fn`` on a thread of its own (the policy it changes dies with it) and return what it returns."""
    out = []
    th = threading.Thread(target=lambda: out.append(fn()))
    th.start()
    th.join()
    return out[0]


@needs_rt
def test_a_serial_robot_raises_its_thread_while_connected_and_puts_it_back_on_close(emulators):
    emu = emulators(IdealServo())

    def run():
        robot = SerialRobot(emu.port, control_period=0.005, realtime=50)
        before = policy()
        with robot:
            during = (policy(), os.sched_getparam(0).sched_priority)
            robot.read_feedback()
            robot.send_setpoint(np.zeros(6), False)
            robot.wait_tick()
            child = subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                                   capture_output=True, text=True, check=True).stdout.strip()
            meta = robot.metadata()
        return before, during, int(child), policy(), meta

    before, during, child, after, meta = _on_a_thread(run)
    assert before == os.SCHED_OTHER and during == (FIFO, 50) and after == os.SCHED_OTHER
    assert child == os.SCHED_OTHER  # a process it starts runs at the normal policy
    assert meta["realtime"] == 50


@needs_rt
def test_a_bus_robot_raises_its_thread_while_connected_and_puts_it_back_on_close(bus_emulators):
    emu = bus_emulators("dynamixel")

    def run():
        with BusRobot("dynamixel", port=emu.port, control_period=0.005, realtime=30) as robot:
            during = (policy(), os.sched_getparam(0).sched_priority)
            meta = robot.metadata()
        return during, policy(), meta

    during, after, meta = _on_a_thread(run)
    assert during == (FIFO, 30) and after == os.SCHED_OTHER and meta["realtime"] == 30


def test_off_by_default_and_at_zero():
    assert SerialRobot("loop://").realtime == 0 and SerialRobot("loop://", realtime=0).realtime == 0
    rt = RealtimeThread(0)
    rt.enter()
    assert not rt.active and policy() == os.SCHED_OTHER


@pytest.mark.parametrize("bad", [-1, 100, 2.5, "50", True])
def test_a_priority_out_of_range_is_refused_naming_the_argument(bad):
    with pytest.raises(ConfigError, match=r"SerialRobot\(realtime\): expected 0 \(off\) or a SCHED_FIFO priority 1\.\.99"):
        SerialRobot("loop://", realtime=bad)
    with pytest.raises(ConfigError, match=r"BusRobot\(realtime\)"):
        check_priority(bad, "BusRobot(realtime)")


def test_a_user_who_may_not_is_refused_before_the_port_opens_with_what_to_do():
    """In a process that may not (an unprivileged user, rtprio limit 0): RealtimeError with the priority, the
    reason and the fix, and no port left open; a robot at priority 0 connects there as before."""
    code = textwrap.dedent(f"""
        import os, resource, sys
        sys.path.insert(0, {str(ROOT)!r})
        from hardware.serial_robot import SerialRobot  # (imported first: a plain user may not read them all)
        from hardware.realtime import RealtimeError
        robot = SerialRobot("loop://", realtime=50)
        if os.geteuid() == 0:  # give up root (and CAP_SYS_NICE) as a plain user has neither
            os.setgroups([]); os.setgid(65534); os.setuid(65534)
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
        try:
            robot.connect()
        except RealtimeError as e:
            print("refused", e.priority, robot._ser is None, robot._rt.active)
            print(e)
        print("policy", os.sched_getscheduler(0))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "refused 50 True False", r.stdout
    assert lines[1].startswith("realtime = 50 (rig run --realtime, the scenario's backend.realtime or the robot's "
                               "realtime=): this user may not (its rtprio limit is 0, and no CAP_SYS_NICE)")
    assert "/etc/security/limits.conf" in lines[1] and "--cap-add SYS_NICE" in lines[1]
    assert lines[1].endswith("or leave realtime at 0")
    assert lines[2] == f"policy {os.SCHED_OTHER}"


def test_leave_is_safe_twice_and_from_another_thread():
    if FIFO is None or not _may_raise():
        pytest.skip("this user may not use SCHED_FIFO here")
    rt = RealtimeThread(20)
    got = {}
    entered, done = threading.Event(), threading.Event()

    def raised():
        rt.enter()
        got["during"] = policy()
        entered.set()
        done.wait(10)
        got["after"] = policy()

    th = threading.Thread(target=raised)
    th.start()
    entered.wait(10)
    rt.leave()  # from this thread
    rt.leave()
    done.set()
    th.join()
    assert got == {"during": FIFO, "after": os.SCHED_OTHER} and not rt.active
