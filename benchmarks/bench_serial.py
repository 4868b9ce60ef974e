"""Serial link benchmarks over real pseudo-terminals, the emulator in its own process.

    python benchmarks/bench_serial.py [--seconds 3] [--tick-seconds 10] [--quick]

What one run prints, each figure with its target (issue 16) beside it:

0. Baseline: a bare pty echo between this process and a forked child, as the
   host and the emulator are two processes (34 bytes out, 65 back,
   os.read/os.write, no codec, the client waiting as SerialRobot does): the
   machine's own floor for a round trip.
1. SerialRobot against ``rig emulate --ideal`` (no baud pacing): unpaced
   round trips/s (target >= 2,000) and its ratio to the echo, plus what the
   rig adds per round trip over the echo.
2. The same paced at a 2 ms control period for --tick-seconds (default 10):
   overruns (ticks more than a period late; target 0) and feedback misses,
   next to the overruns of the bare echo paced alike (the machine's floor);
   and, last of all, with ``realtime=50`` (SCHED_FIFO for the control
   thread, ``rig run --realtime``), then with a busy process on every core
   at the normal policy and with ``realtime=50``, where this user may use it.
3. At emulated 115200 baud: FEEDBACK frames/s when the host keeps the
   firmware's transmit side saturated, against the one-way wire limit.
4. Lockstep round trips (SETPOINT, wait for its FEEDBACK, next) at emulated
   115200 and 1,000,000 baud, as a fraction of the lockstep wire limit
   baud / 10 / (SETPOINT + FEEDBACK bytes) (target >= 0.9 at both), next to
   the fraction the bare echo reaches when it waits out the same byte times
   as the emulator and the host do (the machine's floor: its wake-ups alone).

Absolute speeds are the machine's (2 shared cores here): compare the ratios,
and repeat a run before believing one figure. Asserts nothing.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import select
import subprocess
import sys
import threading
import time
import tty

import numpy as np
import serial

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from hardware import protocol as P  # noqa: E402
from hardware.emulator import Emulator  # noqa: E402
from hardware.ptyserver import fine_timer_slack  # noqa: E402
from hardware.realtime import RealtimeError, RealtimeThread  # noqa: E402
from hardware.serial_robot import SerialRobot  # noqa: E402
from planner.robot import Pacer  # noqa: E402

from figures import Figure, add_json_flag  # noqa: E402
from figures import finish as finish_figures  # noqa: E402

TARGET_RATE = 2000      # round trips/s unpaced on a pty
TARGET_OVERRUNS = 0     # at a 2 ms tick
TARGET_LOCKSTEP = 0.9   # of the lockstep wire limit, at 115200 and 1,000,000 baud
LOCKSTEP_BAUDS = (115200, 1_000_000)
REALTIME = 50           # the SCHED_FIFO priority of the loaded 2 ms run (ros2_control's)


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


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


def pty_echo(seconds, out_bytes, back_bytes, baud=None, period=None):
    """Round trips/s of a bare echo over a raw pty between two processes, as the rig's host and emulator are
    (no codec, no emulator; the echo is a forked child, so the two share no interpreter lock).

    The client waits as SerialRobot does: asleep until ``poll_before_s`` before the reply is expected
    (sent + a running mean of the round trips), polling from then until ``poll_after_s`` after. With
    ``baud``, the echoing process waits as the emulator's UART model does: until the request's last byte
    would be in, then for the reply's byte time, sleeping with 1 us timer slack but awake for the last
    ``Emulator.spin_s``, and listening awake for ``Emulator.listen_s`` after it replies (once it has given up
    its core for a moment, as the emulator does); so the ratio of this echo to its wire limit is the machine's
    floor for the lockstep figures. With ``period``, the client paces its round trips with :class:`planner.robot.Pacer`
    (as SerialRobot does) and the overruns are returned too."""
    master, slave = os.openpty()
    tty.setraw(slave)
    request, reply = b"S" * out_bytes, b"F" * back_bytes
    spin, listen = (Emulator.spin_s, Emulator.listen_s) if baud else (0.0, 0.0)
    poll_before, poll_after = SerialRobot.poll_before_s, SerialRobot.poll_after_s

    def server():
        if baud:
            fine_timer_slack()
        listen_until = 0.0
        while True:
            got = 0
            while got < out_bytes:
                while time.monotonic() < listen_until and not select.select([master], [], [], 0)[0]:
                    pass  # listening awake after a reply, as the emulator does with a wire model
                data = os.read(master, 4096)
                if not data or data.endswith(b"Q"):
                    return
                t_in = time.monotonic()
                got += len(data)
            if baud:
                due = t_in + P.wire_seconds(out_bytes, baud) + P.wire_seconds(back_bytes, baud)
                time.sleep(max(0.0, due - spin - time.monotonic()))
                while time.monotonic() < due:
                    pass
            os.write(master, reply)
            if baud:
                os.sched_yield()  # as the emulator does before it listens (PtyServer._listen_after_reply)
                listen_until = time.monotonic() + listen

    echo = multiprocessing.get_context("fork").Process(target=server, daemon=True)
    sys.stdout.flush()  # what is buffered would be written again by the child at its exit
    sys.stderr.flush()
    echo.start()
    pacer = Pacer(period) if period else None
    rtt = P.wire_seconds(out_bytes + back_bytes, baud) if baud else 0.0
    n, t0 = 0, time.perf_counter()
    try:
        while time.perf_counter() - t0 < seconds:
            os.write(slave, request)
            t_sent = time.monotonic()
            got = 0
            while got < back_bytes:  # SerialRobot's wait: asleep, polling around the expected reply
                if select.select([slave], [], [], P.poll_wait(time.monotonic(), t_sent + rtt, poll_before,
                                                              poll_after, 1.0))[0]:
                    got += len(os.read(slave, 4096))
            rtt = P.rtt_mean(rtt, time.monotonic() - t_sent)
            n += 1
            if pacer:
                pacer.wait()
        dt = time.perf_counter() - t0
        os.write(slave, b"Q")
        echo.join(2)
    finally:
        if echo.is_alive():
            echo.kill()
            echo.join()
        os.close(master)
        os.close(slave)
    return (n / dt, pacer.overruns) if pacer else n / dt


def round_trips(port, seconds, period=None, baud=1_000_000, realtime=0):
    pace = period is not None
    with SerialRobot(port, control_period=period or 0.002, baudrate=baud, pace=pace, feedback_timeout=0.05,
                     realtime=realtime) as robot:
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


def _busy() -> None:
    while True:
        pass


def realtime_lanes(seconds) -> list:
    """The 2 ms tick with the host's control thread under SCHED_FIFO (``realtime=REALTIME``), then with a busy
    process on every core at the normal policy and under SCHED_FIFO: the overruns of each. The emulator stands in
    for a firmware on its own MCU, out of this machine's scheduler's hands: its threads run under SCHED_FIFO in
    all three. Skipped where this user may not use SCHED_FIFO."""
    probe = RealtimeThread(REALTIME)
    try:
        probe.enter()
    except RealtimeError as e:
        print(f"[pty, 2 ms tick, realtime={REALTIME}]  skipped: {e}")
        return []
    probe.leave()
    proc, port = spawn("--ideal")
    hogs = [multiprocessing.get_context("spawn").Process(target=_busy, daemon=True) for _ in range(os.cpu_count() or 1)]
    try:
        for tid in os.listdir(f"/proc/{proc.pid}/task"):
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(REALTIME))
        quiet = round_trips(port, seconds, period=0.002, realtime=REALTIME)[1]
        for h in hogs:
            h.start()
        time.sleep(0.5)  # the hogs up and spinning
        loaded = {rt: round_trips(port, seconds, period=0.002, realtime=rt)[1] for rt in (0, REALTIME)}
    finally:
        for h in hogs:
            if h.pid is not None:
                h.kill()
                h.join()
        finish(proc)
    plain, fifo = loaded[0], loaded[REALTIME]
    print(f"[pty, 2 ms tick, {seconds:g} s, realtime={REALTIME} (SCHED_FIFO)]  overruns {quiet['overruns']}   target "
          f"{TARGET_OVERRUNS}: {verdict(quiet['overruns'] <= TARGET_OVERRUNS)};  timeouts {quiet['timeouts']}")
    print(f"[pty, 2 ms tick, {seconds:g} s, a busy process per core]  overruns {plain['overruns']} at the normal "
          f"policy; {fifo['overruns']} with realtime={REALTIME}   target {TARGET_OVERRUNS}: "
          f"{verdict(fifo['overruns'] <= TARGET_OVERRUNS)};  timeouts {plain['timeouts']} and {fifo['timeouts']}")
    what = f"serial at a 2 ms tick for {seconds:g} s"
    how = f"with realtime={REALTIME} (SCHED_FIFO)"
    return [Figure(f"{what}: overruns {how}", quiet["overruns"], "overruns", f"<= {TARGET_OVERRUNS}", ratio=False,
                   note="rig run --realtime, backend.realtime"),
            Figure(f"{what}, a busy process per core: overruns at the normal policy", plain["overruns"], "overruns",
                   ratio=False),
            Figure(f"{what}, a busy process per core: overruns {how}", fifo["overruns"], "overruns",
                   f"<= {TARGET_OVERRUNS}", ratio=False)]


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
    sp_rate = 0.95 * P.wire_rate(P.frame_size(P.SETPOINT), baud)  # just under what the host->firmware line carries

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
    ap.add_argument("--seconds", type=float, default=3.0, metavar="S",
                    help="length of each unpaced, saturated and lockstep measurement (default 3)")
    ap.add_argument("--tick-seconds", type=float, default=10.0, metavar="S",
                    help="length of the 2 ms paced run whose overruns are counted (default 10, as the target says)")
    ap.add_argument("--quick", action="store_true",
                    help="1 s measurements and a 2 s paced run: a smoke test, not the figures of the targets")
    add_json_flag(ap)
    a = ap.parse_args(argv)
    for name in ("seconds", "tick_seconds"):
        if not getattr(a, name) > 0:
            ap.error(f"--{name.replace('_', '-')}: expected seconds > 0, got {getattr(a, name)}")
    if a.quick:
        a.seconds, a.tick_seconds = 1.0, 2.0
    fb, sp = P.frame_size(P.FEEDBACK), P.frame_size(P.SETPOINT)
    print(f"frames: SETPOINT {sp} B, FEEDBACK {fb} B, HEARTBEAT {P.frame_size(P.HEARTBEAT)} B; "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")

    echo = pty_echo(a.seconds, sp, fb)
    figures = [Figure("bare pty echo between two processes (the baseline)", echo, "round trips/s", ratio=False)]
    print(f"[baseline] bare pty echo, two processes: {echo:8.0f} round trips/s ({1e6 / echo:5.0f} us each)")

    proc, port = spawn("--ideal")
    try:
        rate, meta = round_trips(port, a.seconds)
        print(f"[pty, no pacing]  round trips/s: {rate:8.0f}   target >= {TARGET_RATE}: {verdict(rate >= TARGET_RATE)}"
              f";  {rate / echo:5.3f} of the echo, +{1e6 / rate - 1e6 / echo:4.0f} us per round trip over it;  "
              f"timeouts {meta['timeouts']}, crc {meta['crc_errors']}, gaps {meta['gaps']}")
        rate2, meta2 = round_trips(port, a.tick_seconds, period=0.002)
        _, echo_overruns = pty_echo(a.tick_seconds, sp, fb, period=0.002)
        print(f"[pty, 2 ms tick, {a.tick_seconds:g} s]  round trips/s: {rate2:6.1f} of 500;  overruns "
              f"{meta2['overruns']}   target {TARGET_OVERRUNS}: {verdict(meta2['overruns'] <= TARGET_OVERRUNS)};  "
              f"the bare echo paced alike: {echo_overruns} overruns;  "
              f"timeouts {meta2['timeouts']}, max consecutive misses {meta2['max_consecutive_misses']}")
        figures += [Figure("serial round trips, unpaced, host SerialRobot + ideal emulator over a pty", rate,
                           "round trips/s", f">= {TARGET_RATE}", ratio=False),
                    Figure("serial round trips, unpaced, against the bare pty echo", rate / echo, "x"),
                    Figure(f"serial at a 2 ms tick for {a.tick_seconds:g} s: overruns", meta2["overruns"], "overruns",
                           f"<= {TARGET_OVERRUNS}", ratio=False,
                           note=f"the bare echo paced alike: {echo_overruns}")]
    finally:
        finish(proc)

    for baud in LOCKSTEP_BAUDS:
        lock_limit = P.wire_rate(fb + sp, baud)
        floor = pty_echo(a.seconds, sp, fb, baud) / lock_limit
        proc, port = spawn("--kinematic", "--baud", str(baud))
        try:
            if baud == 115200:
                fb_rate, hb_rate, bps, crc = saturated_feedback(port, a.seconds, baud)
                limit = P.wire_rate(fb, baud)
                # heartbeats share the line: the FEEDBACK limit given the heartbeats actually seen
                limit_hb = P.wire_rate(fb, baud) - hb_rate * P.frame_size(P.HEARTBEAT) / fb
                print(f"[{baud} baud, saturated] FEEDBACK frames/s: {fb_rate:7.1f}   wire limit {limit:6.1f} -> "
                      f"ratio {fb_rate / limit:5.3f} (net of {hb_rate:.1f} heartbeats/s: {limit_hb:6.1f} -> "
                      f"{fb_rate / limit_hb:5.3f});  bytes/s {bps:7.0f} of {baud / 10:.0f} -> "
                      f"{bps / (baud / 10):5.3f}; crc errors {crc}")
            lock, meta3 = round_trips(port, a.seconds, baud=baud)
            ratio = lock / lock_limit
            print(f"[{baud} baud, lockstep]  round trips/s: {lock:7.1f}   wire limit {lock_limit:6.1f} -> ratio "
                  f"{ratio:5.3f}   target >= {TARGET_LOCKSTEP}: {verdict(ratio >= TARGET_LOCKSTEP)};  "
                  f"+{1e6 / lock - 1e6 / lock_limit:4.0f} us per round trip over the wire;  the bare echo with "
                  f"the same byte times, waited alike, reaches {floor:5.3f} ({ratio / floor:5.3f} of it);  "
                  f"timeouts {meta3['timeouts']}")
            figures += [Figure(f"serial lockstep at emulated {baud} baud, fraction of the wire limit", ratio, "",
                               f">= {TARGET_LOCKSTEP}", note=f"the bare echo with the same byte times: {floor:.3f}")]
        finally:
            finish(proc)
    figures += realtime_lanes(a.tick_seconds)  # last: its busy processes cannot disturb the other lanes
    return finish_figures(a, figures)


if __name__ == "__main__":
    main()
