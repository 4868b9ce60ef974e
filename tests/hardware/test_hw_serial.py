"""SerialRobot against the firmware emulator over real pseudo-terminals (no pyserial mocks)."""
import os
import select
import subprocess
import sys
import textwrap
import threading
import time
import tty

import numpy as np
import pytest

from hardware import protocol as P
from hardware.backends import IdealServo
from hardware.emulator import Emulator, FaultConfig
from hardware.errors import ConfigError, HardwareFault
from hardware.serial_robot import SerialRobot
from planner import InputError, KinematicRobot, RobotFault, build_plan, check_robots_match, run_plan

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(autouse=True)
def no_leaked_threads():
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        left = [t for t in set(threading.enumerate()) - before
                if t.is_alive() and t.name.startswith(("emulator", "serial reader"))]
        if not left:
            return
        time.sleep(0.02)
    pytest.fail(f"threads left running: {[t.name for t in left]}")


@pytest.fixture(scope="module")
def samples():
    return build_plan().sample(0.01)


def _ramp(robot, n, suction=True, amp=0.4):
    for k in range(n):
        robot.read_feedback()
        q = np.zeros(6)
        q[0] = amp * np.sin(np.pi * k / n)
        q[1] = 0.5 * q[0]
        robot.send_setpoint(q, suction)
        robot.wait_tick()


def test_stream_tracks_and_counts(emulators):
    emu = emulators(IdealServo(tau=0.01))
    with SerialRobot(emu.port, control_period=0.005) as robot:
        _ramp(robot, 150)
        fb = robot.read_feedback()
        meta = robot.metadata()
    assert fb.suction and fb.faults == ()
    assert meta["frames_sent"] >= 150 and meta["frames_received"] >= 150
    assert meta["crc_errors"] == 0 and meta["gaps"] == 0
    assert meta["firmware_id"] == "rig-emulator 1" and meta["watchdog_ms"] == 200
    snap = emu.snapshot()
    assert snap["suction"] and snap["setpoints"] == 150 and not snap["streaming"]  # STOP on close


def test_same_state_machine_and_plan_through_the_link(emulators, samples):
    """run_plan is the same code on both backends; over the link it gives the same log (1 urad codec steps).

    A FEEDBACK over its budget is read again a tick late (the firmware time repeats): the joints are
    compared on the ticks with fresh feedback, which must be nearly all of them.
    """
    emu = emulators(KinematicRobot())
    # the widest feedback budget the 200 ms watchdog allows: this test is about equal logs, not timing
    linked = SerialRobot(emu.port, pace=False, feedback_timeout=0.08)
    report = check_robots_match(KinematicRobot(), linked, samples, joint_tol=1e-6, min_fresh=0.99)
    assert report.ticks == len(samples)
    assert linked.metadata()["crc_errors"] == 0


def test_default_plan_through_the_ideal_emulator(emulators, samples):
    emu = emulators(IdealServo(tau=0.02))
    with SerialRobot(emu.port, pace=False) as robot:
        res = run_plan(samples, robot)
        meta = robot.metadata()
    assert res.ticks == len(samples) and not res.last_feedback.suction
    assert meta["frames_sent"] >= len(samples) and meta["crc_errors"] == 0 and meta["gaps"] == 0
    assert emu.snapshot()["setpoints"] == len(samples) and emu.snapshot()["fault_bits"] == 0


def test_sporadic_drops_and_corruption_are_ridden_through_and_counted(emulators):
    emu = emulators(KinematicRobot(), faults={"drop_every": 7, "corrupt_every": 11})
    with SerialRobot(emu.port, pace=False) as robot:
        _ramp(robot, 120)
        meta = robot.metadata()
    assert meta["crc_errors"] > 0 and meta["gaps"] > 0 and meta["timeouts"] > 0
    assert meta["max_consecutive_misses"] <= robot.miss_budget


FAULTS = [
    ({"drop_after": 0}, "feedback_timeout", "FEEDBACK frames are lost", {}),
    ({"corrupt_after": 0}, "link_corrupt", "failed their CRC", {}),
    ({"latency": 0.15}, "feedback_late", "answering older setpoints", {}),
    ({"stall_after": 0}, "device_silent", "not a single frame", {}),
    ({"disconnect_after": 0}, "device_gone", "went away", {}),
    ({"reset_after": 0}, "firmware_reset", "rebooted", {}),
    ({"watchdog_trip_after": 0}, "watchdog", "watchdog fault", {"watchdog_ms": 80, "miss_budget": 40}),
    ({"fault_bits_after": 0}, "fault_bits", r"0x0004 \(servo_error\)", {}),
    ({"sequence_jump_after": 0}, "sequence_jump", "sequence jumped", {}),
]


@pytest.mark.parametrize("fault,kind,text,host", FAULTS, ids=[f[1] for f in FAULTS])
def test_each_injected_fault_has_its_own_error(emulators, samples, fault, kind, text, host):
    # inject while block 1 is carried through the slot (suction on)
    k = int(np.flatnonzero(samples.labels == "A=>B")[20])
    fault = {key: (k if key.endswith("_after") else v) for key, v in fault.items()}
    if "latency" in fault:
        fault["latency_after"] = k
    emu = emulators(KinematicRobot(), faults=fault)
    ticks = []
    robot = SerialRobot(emu.port, pace=False, **host)
    with robot:
        with pytest.raises(RobotFault) as e:
            run_plan(samples, robot, ticks.append)
        meta = robot.metadata()
    err = e.value
    assert isinstance(err, HardwareFault)
    assert err.kind == kind, str(err)
    assert emu.port in str(err) and err.segment == "A=>B"
    assert __import__("re").search(text, str(err)), str(err)
    assert len(ticks) >= k  # the log is complete up to the fault
    assert ticks[k - 1].suction_cmd and ticks[k - 1].feedback.suction
    snap = emu.snapshot()
    if kind == "firmware_reset":
        assert not snap["suction"]  # a reboot drops the pump GPIO; the host never commanded it off
    else:
        assert snap["suction"], f"{kind}: the emulator's suction must still be on after a host-side fault"
    assert meta["frames_sent"] >= k


_HOST = textwrap.dedent("""
    import sys, numpy as np
    from hardware.serial_robot import SerialRobot
    r = SerialRobot(sys.argv[1], control_period=0.01)
    r.connect()
    k = 0
    while True:
        q = np.zeros(6); q[0] = 0.002 * k
        r.read_feedback(); r.send_setpoint(q, True); r.wait_tick()
        k += 1
        if k == 20:
            print("streaming", flush=True)
""")


def test_watchdog_holds_after_host_dies_and_refuses_a_new_run(emulators):
    emu = emulators(IdealServo(tau=0.05), watchdog_ms=200)
    host = subprocess.Popen([sys.executable, "-c", _HOST, emu.port], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert host.stdout.readline().strip() == "streaming", host.stderr.read()
        # a second process on the same port is refused while the first holds it
        with pytest.raises(HardwareFault, match="in use by another process") as busy:
            SerialRobot(emu.port).connect()
        assert busy.value.kind == "port_busy"
        t_kill = time.monotonic()
        host.kill()  # the host dies mid-motion: no STOP is ever sent
        host.wait(10)
    finally:
        if host.poll() is None:
            host.kill()
            host.wait(10)
        host.stdout.close()
        host.stderr.close()
    deadline = time.monotonic() + 5.0
    while not emu.snapshot()["fault_bits"] and time.monotonic() < deadline:
        time.sleep(0.01)
    snap = emu.snapshot()
    assert snap["faults"] == ("watchdog",) and not snap["streaming"]
    trip = [t for t, text in emu.events if "watchdog" in text][0]
    assert trip - t_kill < 0.2 + 1.0  # generous: configured 200 ms plus scheduling on a shared machine
    time.sleep(0.15)
    q1 = emu.snapshot()["q"]
    time.sleep(0.15)
    later = emu.snapshot()
    np.testing.assert_allclose(later["q"], q1, atol=1e-9)  # holding
    np.testing.assert_allclose(later["q"], snap["hold_q"], atol=1e-9)
    assert later["suction"]  # kept as it was
    with pytest.raises(HardwareFault, match="latched fault.*watchdog.*clear_faults=True") as refused:
        SerialRobot(emu.port).connect()
    assert refused.value.kind == "fault_latched"
    with SerialRobot(emu.port, clear_faults=True) as robot:  # after checking the arm
        assert robot.read_feedback().faults == ()
        _ramp(robot, 10, amp=0.05)
    assert emu.snapshot()["fault_bits"] == 0


def _heartbeat_now(emu):
    with emu._lock:  # the firmware sends a HEARTBEAT now, on its own
        emu._send(emu._heartbeat(time.monotonic()), time.monotonic())
    time.sleep(0.05)


def test_read_feedback_right_after_an_unpaced_tick_gives_its_feedback_and_leaves_what_came_later_to_the_next_wait(
        emulators):
    """After an unpaced wait_tick has read this tick's FEEDBACK, read_feedback gives it without a read of its own (at
    1 Mbaud that read is part of the round trip); a frame that came meanwhile is read by the next wait, or by a
    read_feedback with no tick between."""
    emu = emulators(IdealServo(), heartbeat_ms=0)
    with SerialRobot(emu.port, control_period=0.005, pace=False) as robot:
        _ramp(robot, 3)
        took = robot._fb
        _heartbeat_now(emu)
        bytes_in = robot.bytes_in
        fb = robot.read_feedback()
        assert robot.bytes_in == bytes_in and fb.extra["ack_seq"] == took.ack_seq
        robot.read_feedback()  # no tick since: it reads the port
        assert robot.bytes_in == bytes_in + P.frame_size(P.HEARTBEAT)
        _ramp(robot, 2)  # and ticks go on
        assert robot.timeouts == 0


def test_read_feedback_after_a_paced_tick_reads_what_came_while_the_tick_slept(emulators):
    """Paced, wait_tick sleeps to the control period after its FEEDBACK: what the firmware sent meanwhile (here
    a fault it latched) is read by the next read_feedback, before another SETPOINT goes out."""
    emu = emulators(IdealServo(), heartbeat_ms=0)
    with SerialRobot(emu.port, control_period=0.005) as robot:
        _ramp(robot, 3)
        _heartbeat_now(emu)
        bytes_in = robot.bytes_in
        robot.read_feedback()
        assert robot.bytes_in == bytes_in + P.frame_size(P.HEARTBEAT)
        robot.send_setpoint(np.zeros(6), True)
        robot.wait_tick()
        with emu._lock:
            emu._latch(P.FAULT_OVERHEAT, time.monotonic(), "injected by the test")
        time.sleep(0.05)
        sent = robot.frames_sent
        with pytest.raises(HardwareFault, match="overheat") as e:
            robot.read_feedback()
        assert e.value.kind == "fault_bits" and robot.frames_sent == sent


def test_a_handshake_answered_with_other_frames_names_what_came():
    """The handshake's error lists the messages that did come (here FEEDBACKs, a named tuple each) by name."""
    master, slave = os.openpty()
    tty.setraw(slave)
    frame = P.encode_message(P.FeedbackMsg(0, 0, (0.0,) * 6, (0.0,) * 6, 0, 0), 0)
    stop = threading.Event()

    def firmware():  # answers every write with a FEEDBACK
        while not stop.is_set():
            if select.select([master], [], [], 0.02)[0]:
                os.read(master, 4096)
                os.write(master, frame)

    th = threading.Thread(target=firmware, daemon=True)
    th.start()
    try:
        with pytest.raises(HardwareFault, match=r"frames received: \['FeedbackMsg'\]") as e:
            SerialRobot(os.ttyname(slave), handshake_timeout=0.2).connect()
        assert e.value.kind == "handshake"
    finally:
        stop.set()
        th.join()
        os.close(master)
        os.close(slave)


def test_loopback_url_gives_a_clear_handshake_error():
    with pytest.raises(HardwareFault, match="loopback") as e:
        SerialRobot("loop://", handshake_timeout=0.2).connect()
    assert e.value.kind == "handshake" and "loop://" in str(e.value)


def test_missing_device_and_bad_url():
    with pytest.raises(HardwareFault, match="/dev/does-not-exist.*cannot open") as e:
        SerialRobot("/dev/does-not-exist").connect()
    assert e.value.kind == "port_unavailable"
    assert isinstance(e.value.__cause__, Exception)
    with pytest.raises(HardwareFault) as e:
        SerialRobot("nonsense://x").connect()
    assert e.value.kind == "port_unavailable"


def test_socket_url_reaches_a_firmware(emulators):
    """socket:// works too: a TCP bridge to the emulator's pty stands where ser2net would."""
    import serial
    import socket

    emu = emulators()
    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]
    stop = threading.Event()

    def bridge():
        conn, _ = srv.accept()
        conn.settimeout(0.02)
        pty = serial.serial_for_url(emu.port, timeout=0.02)
        try:
            while not stop.is_set():
                try:
                    data = conn.recv(4096)
                    if not data:
                        break
                    pty.write(data)
                except socket.timeout:
                    pass
                out = pty.read(pty.in_waiting or 0)
                if out:
                    conn.sendall(out)
        finally:
            pty.close()
            conn.close()

    th = threading.Thread(target=bridge, daemon=True)
    th.start()
    try:
        with SerialRobot(f"socket://127.0.0.1:{port}", control_period=0.01, feedback_timeout=0.08) as robot:
            _ramp(robot, 10, amp=0.05)
            assert robot.metadata()["frames_received"] >= 10
    finally:
        stop.set()
        th.join(5)
        srv.close()


@pytest.mark.parametrize("kw,match", [
    ({"protocol_version": 2}, "protocol version 2, this host speaks 1"),
    ({"advertise_joints": 5}, "drives 5 joints, the arm model 'desktop-6dof-suction' has 6"),
])
def test_handshake_mismatch_is_refused(emulators, kw, match):
    emu = emulators(**kw)
    with pytest.raises(HardwareFault, match=match) as e:
        SerialRobot(emu.port, handshake_timeout=0.3).connect()
    assert e.value.kind == "handshake"


def test_joint_limit_mismatch_is_refused(emulators):
    from planner.arm import DEFAULT_ARM
    import dataclasses

    narrow = dataclasses.replace(DEFAULT_ARM, q_max=DEFAULT_ARM.q_max.copy() * np.array([1, 1, 0.5, 1, 1, 1]))
    emu = emulators(IdealServo(narrow), arm=narrow)
    with pytest.raises(HardwareFault, match=r"joint3 .* allows \[-120.00, 120.00\] deg but the firmware enforces "
                                            r"\[-120.00, 60.00\] deg"):
        SerialRobot(emu.port).connect()


def test_host_refuses_bad_setpoints_and_config(emulators):
    emu = emulators()
    with SerialRobot(emu.port) as robot:
        with pytest.raises(InputError, match="joint2 = 100.00 deg is outside"):
            robot.send_setpoint(np.radians([0, 100, 0, 0, 0, 0]), False)
    with pytest.raises(ConfigError, match="control_period"):
        SerialRobot(emu.port, control_period=0)
    with pytest.raises(HardwareFault, match="not connected") as e:
        SerialRobot(emu.port).read_feedback()
    assert e.value.kind == "not_connected"


def test_fault_config_from_a_scenario_table():
    assert FaultConfig.from_dict({"drop_every": 3}).drop_every == 3
    with pytest.raises(ConfigError, match=r"scenario \[faults\]: unknown key\(s\) drop_evry"):
        FaultConfig.from_dict({"drop_evry": 3}, source="scenario [faults]")
    with pytest.raises(ConfigError, match="faults.latency: expected seconds >= 0, got -1"):
        FaultConfig(latency=-1)


def test_emulated_baud_rate_paces_the_link(emulators):
    emu = emulators(KinematicRobot(), baud=115200)
    with SerialRobot(emu.port, pace=False, feedback_timeout=0.05) as robot:
        t0 = time.monotonic()
        _ramp(robot, 30)
        dt = time.monotonic() - t0
    wire = 30 * (P.frame_size(P.SETPOINT) + P.frame_size(P.FEEDBACK)) * 10 / 115200
    assert dt >= 0.9 * wire  # a lower bound only: the emulated UART cannot be faster than the wire


def test_feedback_timeout_must_stay_below_half_the_watchdog(emulators):
    emu = emulators()
    with pytest.raises(ConfigError, match=r"feedback_timeout 200 ms is not below half the firmware watchdog "
                                          r"\(200 ms\)"):
        SerialRobot(emu.port, feedback_timeout=0.2).connect()
    with SerialRobot(emu.port, feedback_timeout=0.2, watchdog_ms=1000) as robot:  # asked for a longer watchdog
        assert robot.metadata()["watchdog_ms"] == 1000


def test_emulated_uart_reply_starts_when_the_answered_frame_is_in():
    """At an emulated baud rate the firmware answers the moment a frame's last byte is in: the reply's byte
    time starts then, however late the Python loop handles it; a frame of the firmware's own (a heartbeat)
    starts when it is sent."""
    baud = 115200
    emu = Emulator(KinematicRobot(), baud=baud)
    t_in = time.monotonic()
    emu._boot(t_in, announce=False)
    emu.enabled = True
    frame = P.decode_frame(P.encode_message(P.Setpoint((0.1,) + (0.0,) * 5, False), 7))
    emu._answer_from = t_in  # what the loop sets for a frame taken from its receive queue
    emu._handle(frame, t_in + 0.004)  # handled 4 ms after its last byte came in
    emu._answer_from = None
    (due, data), = emu._tx_queue
    assert P.decode_frame(data).type == P.FEEDBACK
    assert due - t_in == pytest.approx(P.frame_size(P.FEEDBACK) * 10 / baud, abs=1e-9)
    emu._send(P.Heartbeat(0, 0, 0), t_in + 0.02)
    assert emu._tx_queue[-1][0] - t_in == pytest.approx(0.02 + P.frame_size(P.HEARTBEAT) * 10 / baud, abs=1e-9)
    emu.backend.close()


def test_a_wait_for_feedback_polls_only_around_when_it_is_expected(emulators, monkeypatch):
    """The host sleeps in select until ``poll_before_s`` before the FEEDBACK answering its SETPOINT is expected
    (sent + the round trip seen so far), polls from then until ``poll_after_s`` after, and sleeps again
    after that (a lost FEEDBACK does not keep a core busy). Checked on a real pty, this thread's select calls
    recorded. The round trip seen counts only a SETPOINT's own, and one slow tick at most 4x the mean."""
    import hardware.serial_robot as SR

    emu = emulators(KinematicRobot(), baud=115200, heartbeat_ms=0)  # nothing comes unasked
    with SerialRobot(emu.port, baudrate=115200, pace=False, feedback_timeout=0.05) as robot:
        wire = P.wire_seconds(P.frame_size(P.SETPOINT) + P.frame_size(P.FEEDBACK), 115200)
        assert robot._rtt == pytest.approx(wire)  # before any round trip: the wire time of the two frames
        robot.wait_tick()  # no SETPOINT outstanding: no round trip to count
        assert robot._rtt == pytest.approx(wire)
        _ramp(robot, 20)
        assert wire < robot._rtt < wire + 0.02  # the round trips seen: the wire's time and the machine's
        t0 = time.monotonic()
        robot.send_setpoint(np.zeros(6), False)
        assert t0 + robot._rtt <= robot._due <= time.monotonic() + robot._rtt
        rtt = robot._rtt
        robot._t_sent -= 1.0  # as if this round trip had taken a second
        robot.wait_tick()
        assert robot._rtt == pytest.approx(1.75 * rtt)  # counted as 4x the mean: the mean moves by 3/4 of it
        waits = []
        real_select = SR.select.select
        me = threading.current_thread()

        def recording(r, w, x, timeout):  # select is one module: the emulator's thread calls it too
            if threading.current_thread() is not me:
                return real_select(r, w, x, timeout)
            waits.append(timeout)
            return real_select(r, w, x, 0)  # answer at once, whatever was asked

        def first_wait(due_in):
            waits.clear()
            robot._due = time.monotonic() + due_in
            assert robot._readable(robot._raw, 0.05) is False  # nothing comes: the whole 50 ms waited out
            return waits[0]

        monkeypatch.setattr(SR.select, "select", recording)
        # 10 ms ahead: sleeps until poll_before_s ahead of it, no longer
        assert 0.01 - robot.poll_before_s - 5e-3 < first_wait(0.01) <= 0.01 - robot.poll_before_s
        assert first_wait(robot.poll_before_s / 2) == 0.0  # within poll_before_s of it: polls
        assert 0.045 < first_wait(-robot.poll_after_s - 1e-3) <= 0.05  # long overdue: sleeps the whole timeout
        monkeypatch.undo()


@pytest.mark.parametrize("baud", [1_000_000, None])
def test_an_emulator_that_models_the_wire_listens_awake_only_then(emulators, monkeypatch, baud):
    """With a baud rate the emulator listens without sleeping (select with timeout 0) after it sends a frame,
    for ``listen_s``, and then sleeps again; without a wire model it sleeps in select throughout. The
    emulator's own selects recorded. It wakes ``spin_s`` before a frame is due (and waits the rest awake)
    with a wire model, at the frame's time without; during an injected stall it sleeps until the stall ends."""
    import hardware.emulator as EM

    waits = []
    real_select = EM.select.select

    def recording(r, w, x, timeout):
        if threading.current_thread().name.startswith("emulator"):
            waits.append((time.monotonic(), timeout))
        return real_select(r, w, x, timeout)

    monkeypatch.setattr(EM.select, "select", recording)
    emu = emulators(KinematicRobot(), baud=baud, heartbeat_ms=0)  # no frame of its own: idle once the host is
    with SerialRobot(emu.port, baudrate=baud or 1_000_000, pace=False, feedback_timeout=0.05) as robot:
        _ramp(robot, 30)
    t_end = time.monotonic()  # the host has closed: its STOP answered, nothing more to send
    time.sleep(0.06)
    monkeypatch.undo()
    polls = [t for t, w in waits if w == 0.0]
    assert (len(polls) > 30) if baud else not polls  # listening after each of the 30 FEEDBACKs, or never
    assert not [t for t in polls if t > t_end + 0.02]  # idle: asleep again (listen_s is 1 ms)

    idle = Emulator(KinematicRobot(), baud=baud, heartbeat_ms=0)  # not started: its loop's arithmetic alone
    try:
        now = time.monotonic()
        idle._boot(now, announce=False)
        idle._tx_queue.append((now + 0.001, b""))  # a frame due 1 ms from now
        assert idle._sleep_for(now, 0.0) == pytest.approx(0.001 - (idle.spin_s if baud else 0.0), abs=1e-9)
        idle._tx_queue.clear()
        assert idle._sleep_for(now, now + 0.0005) == (0.0 if baud else 0.005)  # listening, or asleep up to 5 ms
        idle.stalled_until = now + 0.003
        idle._tx_queue.append((now - 0.001, b""))  # overdue, but nothing is sent during a stall
        assert idle._sleep_for(now, now + 0.0005) == pytest.approx(0.003)
    finally:
        idle.close()
