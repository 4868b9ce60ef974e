"""Serial link benchmarks over a real pseudo-terminal, emulator in its own process.

    python benchmarks/bench_serial.py [--seconds 3]

1. Sustained setpoint/feedback round trips per second, SerialRobot against
   the ideal emulator (no baud pacing): as fast as possible, and paced at a
   2 ms control period (500 Hz target), with misses counted.
2. At emulated 115200 baud: FEEDBACK frames per second when the host keeps
   the firmware's transmit side saturated, against the wire limit computed
   from the frame size (10 bits a byte), and lockstep round trips against
   their own wire limit.

Prints ratios measured in this run; asserts nothing (shared machines).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time

import numpy as np
import serial

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from hardware import protocol as P  # noqa: E402
from hardware.serial_robot import SerialRobot  # noqa: E402


def spawn(*args):
    proc = subprocess.Popen([sys.executable, "-m", "scenarios.cli.emulate", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = proc.stdout.readline()
    if " on " not in line:
        proc.kill()
        raise SystemExit(f"emulator did not start: {line!r}")
    return proc, line.split(" on ")[1].split()[0]


def finish(proc):
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    proc.stdout.close()


def round_trips(port, seconds, period=None):
    pace = period is not None
    with SerialRobot(port, control_period=period or 0.002, pace=pace, feedback_timeout=0.05) as robot:
        n, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < seconds:
            robot.read_feedback()
            q = np.zeros(6)
            q[0] = 0.2 * np.sin(n * 0.01)
            robot.send_setpoint(q, False)
            robot.wait_tick()
            n += 1
        dt = time.monotonic() - t0
        meta = robot.metadata()
    return n / dt, meta


def saturated_feedback(port, seconds, baud):
    """Host streams SETPOINTs faster than FEEDBACK fits on the wire; count what comes back."""
    ser = serial.serial_for_url(port, timeout=0.05, exclusive=True)
    parser = P.FrameParser()
    seq = 0

    def send(msg):
        nonlocal seq
        ser.write(P.encode_message(msg, seq))
        seq = (seq + 1) & 0xFF

    def wait_for(cond, timeout=2.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for f in parser.feed(ser.read(ser.in_waiting or 1)):
                if cond(f):
                    return f
        raise SystemExit("no reply from the emulator")

    send(P.Hello(6, 0))
    wait_for(lambda f: f.type == P.HELLO_REPLY)
    send(P.Empty(P.ENABLE))
    wait_for(lambda f: f.type == P.ACK)
    stop = threading.Event()
    sp_rate = 0.95 * baud / 10 / P.frame_size(P.SETPOINT)  # just under what the host->firmware line carries

    def writer():
        k, t0 = 0, time.monotonic()
        while not stop.is_set():
            q = (0.1 * np.sin(k * 0.01),) + (0.0,) * 5
            send(P.Setpoint(q, False))
            k += 1
            delay = t0 + k / sp_rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    th = threading.Thread(target=writer, daemon=True)
    th.start()
    t_warm = time.monotonic()
    while time.monotonic() - t_warm < 0.5:  # let the firmware's transmit queue fill; keep the pty drained
        parser.feed(ser.read(ser.in_waiting or 1))
    counts = {P.FEEDBACK: 0, P.HEARTBEAT: 0}
    nbytes, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < seconds:
        data = ser.read(ser.in_waiting or 1)
        nbytes += len(data)
        for f in parser.feed(data):
            counts[f.type] = counts.get(f.type, 0) + 1
    dt = time.monotonic() - t0
    stop.set()
    th.join(2)
    send(P.Empty(P.STOP))
    ser.close()
    return counts[P.FEEDBACK] / dt, counts[P.HEARTBEAT] / dt, nbytes / dt, parser.crc_errors


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=3.0)
    a = ap.parse_args(argv)
    fb, sp = P.frame_size(P.FEEDBACK), P.frame_size(P.SETPOINT)
    print(f"frames: SETPOINT {sp} B, FEEDBACK {fb} B, HEARTBEAT {P.frame_size(P.HEARTBEAT)} B")

    proc, port = spawn("--ideal")
    try:
        rate, meta = round_trips(port, a.seconds)
        print(f"[pty, no pacing]  round trips/s: {rate:8.1f}   target 500 -> ratio {rate / 500:5.2f}   "
              f"timeouts {meta['timeouts']}, crc {meta['crc_errors']}, gaps {meta['gaps']}")
        rate2, meta2 = round_trips(port, a.seconds, period=0.002)
        print(f"[pty, 2 ms tick]  round trips/s: {rate2:8.1f}   target 500 -> ratio {rate2 / 500:5.2f}   "
              f"timeouts {meta2['timeouts']}, overruns {meta2['overruns']}, max consecutive misses "
              f"{meta2['max_consecutive_misses']}")
    finally:
        finish(proc)

    baud = 115200
    proc, port = spawn("--kinematic", "--baud", str(baud))
    try:
        fb_rate, hb_rate, bps, crc = saturated_feedback(port, a.seconds, baud)
        limit = P.wire_rate(fb, baud)
        # heartbeats share the line: the FEEDBACK limit given the heartbeats actually seen
        limit_hb = (baud / 10 - hb_rate * P.frame_size(P.HEARTBEAT)) / fb
        print(f"[{baud} baud, saturated] FEEDBACK frames/s: {fb_rate:7.1f}   wire limit {limit:6.1f} -> ratio "
              f"{fb_rate / limit:5.3f} (limit net of {hb_rate:.1f} heartbeats/s: {limit_hb:6.1f} -> "
              f"{fb_rate / limit_hb:5.3f});  bytes/s {bps:7.0f} of {baud / 10:.0f} -> {bps / (baud / 10):5.3f}; "
              f"crc errors {crc}")
        lock, meta3 = round_trips(port, a.seconds)
        lock_limit = baud / 10 / (fb + sp)
        print(f"[{baud} baud, lockstep]  round trips/s: {lock:7.1f}   wire limit {lock_limit:6.1f} -> ratio "
              f"{lock / lock_limit:5.3f}   timeouts {meta3['timeouts']}")
    finally:
        finish(proc)


if __name__ == "__main__":
    main()
