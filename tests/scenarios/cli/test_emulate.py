"""The emulator as a separate process: `rig emulate` (scenarios/cli/emulate.py, registered with rig)."""
import argparse
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from hardware.serial_robot import SerialRobot
from scenarios.cli.emulate import add_parser, main, register

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
#: `rig ARGS` with this interpreter and this tree's code (what the installed entry point runs)
RIG = [sys.executable, "-c", "import sys; from scenarios.cli.main import main; sys.exit(main(sys.argv[1:]))"]


def _spawn(*args):
    proc = subprocess.Popen([*RIG, "emulate", *args], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith("emulator: serving protocol v1 on /dev/"), line + proc.stderr.read()
    return proc, line.split(" on ")[1].split()[0]


def _finish(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        rc = proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        proc.stdout.close()
        proc.stderr.close()
    return rc


def _stream(robot, n):
    for k in range(n):
        robot.read_feedback()
        q = np.zeros(6)
        q[0] = 0.3 * k / n
        robot.send_setpoint(q, True)
        robot.wait_tick()


def test_cli_serves_a_pty_until_interrupted():
    proc, port = _spawn("--ideal", "--baud", "1000000")
    try:
        with SerialRobot(port) as robot:
            _stream(robot, 30)
            assert robot.metadata()["firmware_id"] == "rig-emulator 1 ideal"
    finally:
        rc = _finish(proc)
    assert rc == 0


def test_cli_disconnect_fault_reaches_the_host():
    proc, port = _spawn("--kinematic", "--disconnect-after", "10")
    try:
        with SerialRobot(port, pace=False) as robot:
            with pytest.raises(Exception) as e:
                _stream(robot, 100)
        assert getattr(e.value, "kind", None) == "device_gone", e.value
        assert port in str(e.value)
    finally:
        _finish(proc)


def test_help_and_add_parser(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for flag in ("--twin PROFILE", "--ideal", "--baud N", "--watchdog-ms", "--drop-after", "--corrupt-after",
                 "--latency", "--stall-after", "--disconnect-after", "--reset-after", "--watchdog-trip-after"):
        assert flag in out
    parser = argparse.ArgumentParser(prog="rig")
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["emulate", "--twin", "weak", "--baud", "115200", "--drop-every", "5"])
    assert args.command == "emulate" and args.twin == "weak" and args.baud == 115200 and args.fault_drop_every == 5
    assert callable(args.func)
    with pytest.raises(SystemExit):
        parser.parse_args(["emulate", "--twin", "weak", "--ideal"])


def test_register_adds_rig_emulate_and_python_m_runs_it():
    parser = argparse.ArgumentParser(prog="rig")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["emulate", "--kinematic", "--control-period", "0.02", "--fault-bits", "0x10"])
    assert args.backend == "kinematic" and args.control_period == 0.02 and args.fault_fault_bits == 0x10
    # the module runs on its own too (benchmarks/bench_serial.py spawns it so)
    out = subprocess.run([sys.executable, "-m", "scenarios.cli.emulate", "--help"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--disconnect-after" in out.stdout, out.stderr


def test_a_bad_flag_value_is_a_bad_input_exit(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--ideal", "--tau", "-1"])
    assert e.value.code == 2
    assert "rig emulate: error: IdealServo(tau): must be > 0 s" in capsys.readouterr().err
