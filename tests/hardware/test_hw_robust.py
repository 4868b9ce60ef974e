"""Issue 14 on the serial link: a frame hidden in a payload, the link's counters at the end of a run and
in its metadata, ``[expect] feedback_misses``, expectations after a fault, and ``rig clear-faults``.
Real pseudo-terminals against the emulator, no pyserial mocks."""
import io
import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from hardware import protocol as P
from hardware.backends import IdealServo
from hardware.errors import HardwareFault
from hardware.serial_robot import SerialRobot
from planner import RobotFault
from scenarios.cli.main import main
from scenarios.cli.run import print_outcome, write_junit
from scenarios.runner import run_scenario
from scenarios.schema import load_scenario

ONE_SHORT_BLOCK = """extends = "seed_fixed"
name = "serial_short"
[task]
picks = [[0.40, 0.12]]
[backend]
kind = "serial"
"""


# ----------------------------------------------------------------------------- the parser
def test_a_frame_inside_a_payload_arriving_in_chunks_is_not_taken_for_the_real_one():
    inner = P.encode_frame(P.HEARTBEAT, 9, b"\x00" * 7)
    real = P.encode_frame(P.HELLO_REPLY, 3, b"id:" + inner + b"-tail")
    parser = P.FrameParser()
    cut = real.index(inner) + len(inner) + 2  # the inner frame whole, the real one not yet
    first = parser.feed(real[:cut])
    rest = parser.feed(real[cut:])
    got = first + rest
    assert [(f.type, f.seq) for f in got] == [(P.HELLO_REPLY, 3)]
    assert got[0].payload == b"id:" + inner + b"-tail"


def test_noise_with_an_unknown_type_still_gives_way_to_a_frame_after_it():
    good = P.encode_frame(P.HEARTBEAT, 1, b"\x00" * 7)
    noise = b"\xAA\x55\x01\x7e\x00\xf0\x00"  # type 0x7e is no message: a bogus 240-byte length
    parser = P.FrameParser()
    assert [(f.type, f.seq) for f in parser.feed(noise + good)] == [(P.HEARTBEAT, 1)]


# ----------------------------------------------------------------------------- counters, summary, expect
def _scenario(tmp_path, extra=""):
    p = tmp_path / "serial_short.toml"
    p.write_text(ONE_SHORT_BLOCK + extra)
    return load_scenario(p)


@pytest.mark.slow
def test_misses_are_summarised_and_bounded_by_an_expectation(tmp_path, emulators):
    emu = emulators(IdealServo(tau=0.01), faults={"drop_every": 25})
    scn = _scenario(tmp_path, "[expect]\nfeedback_misses = \"<= 0\"\nlink_gaps = \"<= 1000\"\n")
    robot = SerialRobot(emu.port, pace=False, watchdog_ms=5000)
    o = run_scenario(scn, backend="serial", robot=robot, out=tmp_path / "r", plots=False, progress=False)
    assert o.fault is None
    res = {e.name: e for e in o.expectations}
    assert res["feedback_misses"].passed is False and res["feedback_misses"].actual > 0
    assert res["link_gaps"].passed is True
    out = io.StringIO()
    print_outcome(o, out)
    text = out.getvalue()
    assert f"link: {int(o.metrics['feedback_misses'])} feedback misses" in text and "frames were lost" in text
    meta = json.loads((tmp_path / "r" / "log.meta.json").read_text())
    assert meta["complete"] is True
    assert meta["backend"]["frames_sent"] >= meta["rows"]  # the counters at the end, not at connect time


def test_a_clean_link_passes_the_bound_and_says_so(tmp_path, emulators):
    emu = emulators(IdealServo(tau=0.01))
    scn = _scenario(tmp_path, "[expect]\nfeedback_misses = \"<= 0\"\n")
    # a generous feedback timeout: on a loaded machine a late feedback would count as a miss of the host's, not the link's
    robot = SerialRobot(emu.port, pace=False, watchdog_ms=5000, feedback_timeout=1.0)
    o = run_scenario(scn, backend="serial", robot=robot, out=tmp_path / "r", plots=False, progress=False)
    assert o.passed, o.expectations
    out = io.StringIO()
    print_outcome(o, out)
    assert "link: 0 feedback misses" in out.getvalue() and "frames were lost" not in out.getvalue()


class _Interrupted(SerialRobot):
    """A SerialRobot whose user presses Ctrl-C at tick 200 (the real link; only the key press is made up)."""

    ticks = 0

    def wait_tick(self):
        super().wait_tick()
        self.ticks += 1
        if self.ticks == 200:
            raise KeyboardInterrupt


def test_an_interrupted_run_leaves_the_counters_of_its_end(tmp_path, emulators):
    emu = emulators(IdealServo(tau=0.01))
    scn = _scenario(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        run_scenario(scn, backend="serial", robot=_Interrupted(emu.port, pace=False, watchdog_ms=5000), out=tmp_path / "r",
                     plots=False, progress=False)
    meta = json.loads((tmp_path / "r" / "log.meta.json").read_text())
    assert meta["complete"] is False and "KeyboardInterrupt" in meta["error"]
    assert meta["backend"]["frames_sent"] >= 200  # not the 3 or so of the handshake


def test_after_a_fault_expectations_are_not_evaluated(tmp_path, emulators):
    emu = emulators(IdealServo(tau=0.01), faults={"fault_bits_after": 500})  # carrying the block
    scn = _scenario(tmp_path, "[expect]\nsmooth = true\nfeedback_misses = \"<= 0\"\n")
    # a generous feedback timeout: on a loaded machine a late feedback would count as a miss of the host's, not the link's
    robot = SerialRobot(emu.port, pace=False, watchdog_ms=5000, feedback_timeout=1.0)
    o = run_scenario(scn, backend="serial", robot=robot, out=tmp_path / "r", plots=False, progress=False)
    assert o.fault and "servo_error" in o.fault and not o.passed
    assert all(e.passed is None and e.actual is None for e in o.expectations)
    out = io.StringIO()
    print_outcome(o, out)
    text = out.getvalue()
    assert "[FAIL]" not in text and text.count("not evaluated") == 2 and "run stopped on a robot fault" in text
    assert emu.snapshot()["suction"]  # the host never switched it off
    # the JUnit report says the same: skipped as not evaluated, no "actual None", no gate suites of a part-run
    root = ET.parse(write_junit(o, tmp_path / "junit.xml")).getroot()
    cases = {c.get("name"): c for c in root.iter("testcase")}
    assert len(root.findall("testsuite")) == 1 and set(cases) == {"smooth is true", "feedback_misses <= 0",
                                                                   "robot fault"}, set(cases)
    for name in ("smooth is true", "feedback_misses <= 0"):
        assert cases[name].find("skipped").get("message") == "not evaluated: the run stopped on the fault"
        assert cases[name].find("system-out") is None
    assert "servo_error" in cases["robot fault"].find("error").get("message")


# ----------------------------------------------------------------------------- rig clear-faults
def _trip_watchdog(emu):
    robot = SerialRobot(emu.port, watchdog_ms=80, miss_budget=40, pace=False)
    with robot, pytest.raises(RobotFault):
        for k in range(400):
            robot.read_feedback()
            robot.send_setpoint(np.full(6, 0.001 * k), True)
            robot.wait_tick()
    assert emu.snapshot()["faults"] == ("watchdog",)


def test_clear_faults_asks_then_clears_and_the_next_run_connects(emulators, capsys):
    emu = emulators(IdealServo(tau=0.01), faults={"watchdog_trip_after": 20})
    _trip_watchdog(emu)
    with pytest.raises(HardwareFault, match="rig clear-faults --port") as refused:
        SerialRobot(emu.port).connect()
    assert refused.value.kind == "fault_latched"
    assert main(["clear-faults", "--port", emu.port]) == 1  # no terminal to confirm on, no --yes
    out, err = capsys.readouterr()
    assert "watchdog" in out and "--yes" in err
    before = emu.snapshot()
    assert before["faults"] == ("watchdog",)
    assert main(["clear-faults", "--port", emu.port, "--yes"]) == 0
    assert "cleared" in capsys.readouterr().out
    snap = emu.snapshot()
    assert snap["faults"] == () and snap["suction"]  # cleared; nothing switched on or off, nothing moves
    assert snap["enabled"] == before["enabled"] and not snap["streaming"]
    np.testing.assert_allclose(snap["q"], before["q"], atol=1e-9)
    assert main(["clear-faults", "--port", emu.port]) == 0
    assert "no latched fault" in capsys.readouterr().out
    with SerialRobot(emu.port) as robot:
        assert robot.read_feedback().faults == ()


def test_clear_faults_on_a_port_that_is_not_there(capsys):
    """The system refuses the port: a setup error (exit 2), not a fault of the arm (exit 1)."""
    assert main(["clear-faults", "--port", "/dev/rig-no-such-port"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.startswith("rig: error:") and "/dev/rig-no-such-port" in err
