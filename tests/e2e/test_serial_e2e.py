"""The real rig command on the twin and over a real serial link (pseudo-terminal), end to end."""
import json
import signal
import subprocess
import time

import numpy as np
import pytest

from planner.conformance import compare_traces
from scenarios.logs.format import read_log
from helpers import emulated, log_trace, rig

pytestmark = pytest.mark.slow


def test_rig_run_on_the_twin_headless(tmp_path):
    r = rig("run", "seed_fixed", "--out", tmp_path, "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "seed_fixed on twin: PASSED" in r.stdout and "[pass] drag_mm_max <= 0.5" in r.stdout
    png = (tmp_path / "snapshot.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and png[12:16] == b"IHDR" and len(png) > 5_000
    assert int.from_bytes(png[16:20], "big") == 640 and int.from_bytes(png[20:24], "big") == 480
    log = read_log(tmp_path)
    assert log.has("block2_z", "sag_mm", "block1_drag_mm")  # the twin's probes travel with the log
    meta = json.loads((tmp_path / "log.meta.json").read_text())
    assert meta["backend"]["profile"] == "nominal" and meta["complete"] is True


def test_a_killed_run_leaves_a_readable_log(tmp_path):
    exe = rig.__globals__["shutil"].which("rig")
    proc = subprocess.Popen([exe, "run", "seed_fixed", "--out", str(tmp_path), "--quiet", "--no-plots"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log_path = tmp_path / "log.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if log_path.exists() and log_path.read_bytes().count(b"\n") > 1500:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    log = read_log(log_path)
    assert 1500 <= len(log.df) < 3701, "killed mid-run, not before nor after"
    assert np.all(np.diff(log.t) > 0)
    assert log.meta.get("complete") is not True  # the metadata says the run did not finish
    assert log.meta["scenario"]["name"] == "seed_fixed"


@pytest.fixture
def emulator():
    with emulated("--twin", "nominal") as port:
        yield port


def test_seed_fixed_over_the_serial_link_matches_the_twin(emulator, tmp_path):
    """rig run --backend serial against `rig emulate --twin`, compared with rig run on the twin.

    Tolerance 1e-3 rad per joint (0.057 deg, under 0.7 mm at the cup) on every tick whose feedback was
    fresh: setpoints cross the wire rounded to 1 urad and the twin's servos and contacts carry that on;
    latency is zero because the emulator steps the twin once per received setpoint. On a loaded machine a
    FEEDBACK frame can miss its tick; the host then logs an older one (the firmware time repeats, or moved
    on but answers the setpoint before: ``ack_seq`` tells), so those rows are left out of the per-tick bound
    and only the RMS covers them.
    """
    r = rig("run", "seed_fixed", "--backend", "serial", "--port", emulator, "--out", tmp_path / "serial",
            "--quiet", "--no-plots")
    assert r.returncode == 0, r.stdout + r.stderr
    r = rig("run", "seed_fixed", "--out", tmp_path / "twin", "--quiet", "--no-plots")
    assert r.returncode == 0, r.stdout + r.stderr
    serial, twin = read_log(tmp_path / "serial"), read_log(tmp_path / "twin")
    assert "ack_seq" in serial.df  # which setpoint each feedback answers: the freshness of a serial row
    # the same planner, state machine and scenario code: the very same commands, tick by tick; the joints
    # within 1e-3 rad and the same suction on the ticks with fresh feedback (at least 95 % of them)
    report = compare_traces(log_trace(twin), log_trace(serial), joint_tol=1e-3, min_fresh=0.95, names=("twin", "serial"))
    assert report.ticks == len(twin.df) >= 3701
    meta = serial.meta["backend"]
    # (feedback timeouts within the miss budget are ridden through on this shared machine: not asserted)
    assert meta["frames_sent"] >= 3701 and meta["crc_errors"] == 0
    r = rig("compare", tmp_path / "twin", tmp_path / "serial", "--tolerance", "joint_rms_deg=0.02",
            "--tolerance", "latency_s=0.005")
    assert r.returncode == 0, r.stdout


@pytest.mark.parametrize("flag,kind,words", [
    ("--disconnect-after", "device_gone", "device"),
    ("--stall-after", "device_silent", "stalled"),
])
def test_a_link_fault_mid_run_exits_1_keeps_the_log_and_the_suction(tmp_path, flag, kind, words):
    """rig run over the serial link while the emulator injects a fault while block 1 is carried."""
    after = 700  # setpoints: block 1 is on the cup (grip ends at 5.5 s)
    with emulated("--kinematic", flag, str(after)) as port:
        r = rig("run", "seed_fixed", "--backend", "serial", "--port", port, "--out", tmp_path, "--quiet",
                "--no-plots")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "run stopped on a robot fault" in r.stdout and words in r.stdout.lower()
    log = read_log(tmp_path)
    assert after - 20 <= len(log.df) <= after + 12  # up to the fault (a stall is seen after 10 missed ticks)
    assert log.meta["complete"] is False
    assert log.df["suction_cmd"].iloc[-1] == 1  # the host never switched the suction off
    assert log.meta["fault"]["kind"] == kind
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["passed"] is False and summary["fault"]


@pytest.mark.parametrize("backend", ["serial", "dynamixel"])
def test_a_port_that_will_not_open_or_is_held_exits_2_in_one_line_before_anything_moves(tmp_path, backend):
    """A missing device and a port another process holds are setup errors (exit 2, `rig: error:`), not a run
    that failed (exit 1, `robot fault`), so a CI job tells a rig that was never reached from a bad
    trajectory; the lock holder's run is left alone."""
    from hardware import SerialRobot

    missing = tmp_path / "ttyUSB9"
    r = rig("run", "seed_fixed", "--backend", backend, "--port", missing, "--out", tmp_path / "a", "--quiet")
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("rig: error: ") and str(missing) in r.stderr
    assert "Traceback" not in r.stderr
    with emulated("--kinematic") as port:
        with SerialRobot(port, pace=False) as holder:  # holds the exclusive lock, as a running `rig run` does
            r = rig("run", "seed_fixed", "--backend", backend, "--port", port, "--out", tmp_path / "b", "--quiet")
            assert r.returncode == 2, r.stdout + r.stderr
            assert r.stderr.startswith("rig: error: ") and "the port is in use" in r.stderr
            assert holder.connected  # the other run's link is untouched
