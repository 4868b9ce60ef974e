"""Servo-bus control-loop rate over an emulated bus, against the wire limit from the frame sizes.

    python benchmarks/bench_bus.py [--bus dynamixel] [--baud 1000000] [--seconds 3]

``rig emulate --bus FAMILY --ideal --baud BAUD`` runs in its own process and
models the half-duplex wire (10 bits a byte, an instruction handled when its
last byte has arrived, each status packet sent when the wire is free, as the
servos do with a return delay of 0). BusRobot runs unpaced: each tick is one
Sync Write of the six goals and one Sync Read of present load, velocity and
position (six status packets), through the vendor's SDK. The wire limit is
``baud / 10 / bytes per tick``; the ratio is the measured rate over it. The
same loop without a baud limit is printed as the baseline of this run (what
the host and the emulator cost with a wire of no duration). Rates are taken
in half-second windows: the median, and the best window (the one least
disturbed by the rest of a shared machine), with the load average.

A family's module provides ``tick_frame_sizes(n)`` (bytes of each frame in a
tick); add it to a new family's module and ``--bus NAME`` measures it.
Prints; asserts nothing (shared machines).
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from bench_serial import finish, spawn  # noqa: E402  (rig emulate in its own process)
from hardware import protocol as P  # noqa: E402
from hardware.bus.robot import BusRobot  # noqa: E402

from figures import Figure, add_json_flag  # noqa: E402
from figures import finish as finish_figures  # noqa: E402


def loop_rates(family: str, baud: int | None, seconds: float, window: float = 0.5, fast: bool = True
               ) -> tuple[list, dict]:
    """Ticks per second of an unpaced BusRobot against the emulated bus (at ``baud``, None: no wire time),
    in windows of ``window`` seconds (the machine is shared: the best window is the least disturbed).
    ``fast`` False: the driver reads with the plain Sync Read even where the servos have a fast one."""
    proc, port = spawn("--bus", family, "--ideal", *(["--baud", str(baud)] if baud else []))
    rates = []
    try:
        robot = BusRobot(family, port=port, pace=False)
        if not fast:
            robot.driver.fast_read = False
        with robot:
            q = np.zeros(6)
            for _ in range(20):  # warm up
                robot.send_setpoint(q, False)
                robot.wait_tick()
            n, end = 0, time.monotonic() + seconds
            host0, emu0 = time.process_time(), cpu_seconds(proc.pid)
            while time.monotonic() < end:
                k, t0 = 0, time.monotonic()
                while time.monotonic() - t0 < window:
                    q[0] = 0.2 * np.sin(n * 0.01)
                    robot.send_setpoint(q, False)
                    robot.wait_tick()
                    robot.read_feedback()
                    n, k = n + 1, k + 1
                rates.append(k / (time.monotonic() - t0))
            meta = robot.metadata()
            meta["host_cpu_per_tick"] = (time.process_time() - host0) / n
            meta["emulator_cpu_per_tick"] = (cpu_seconds(proc.pid) - emu0) / n
    finally:
        finish(proc)
    return rates, meta


def sdk_floor(family: str, baud: int, ticks: int = 1500, fast: bool = True) -> float:
    """CPU seconds a tick costs the host's driver and the vendor SDK alone, the answers already there.

    The driver writes on a pty of its own; before each tick this process puts the six status packets
    answering the tick's Sync Read on the other end (the family's emulator codec builds them), so no
    emulator runs and nothing is waited for: what is left is the SDK's packet work (build, CRC, parse)
    and the driver's, less its flush of stale input before a read (a syscall; it would drop the answers
    put there in advance). Untimed around each tick: writing the answers and draining what the host wrote.
    """
    import pty
    import tty

    from hardware.bus.emulator import CODECS
    from hardware.bus.robot import DRIVERS, load_class

    codec = load_class(CODECS[family])()
    master, slave = pty.openpty()
    tty.setraw(master)
    os.set_blocking(master, False)
    name = os.ttyname(slave)

    def drain() -> bytes:
        out = b""
        while True:
            try:
                chunk = os.read(master, 4096)
            except BlockingIOError:
                return out
            if not chunk:
                return out
            out += chunk

    try:
        ids, goals = list(range(1, 7)), [2048] * 6
        probe = load_class(DRIVERS[family])(name, baud)
        probe.fast_read = fast and None  # None: tries the fast read (answered by nothing here: then plain)
        probe.timeout_ms = 1.0  # one read with no answer, to see what the tick's Sync Read asks for
        probe.open()
        try:
            probe.sync_write_goal(ids, goals)
            try:
                probe.sync_read_state(ids)
            except Exception:  # noqa: BLE001 - no servo answers here: expected
                pass
        finally:
            probe.close()
        kind = "fast_sync_read" if fast and hasattr(codec, "fast_status") else "sync_read"
        reads = [r for r in codec.feed(drain()) if r.kind == kind]
        if not reads:
            raise SystemExit(f"sdk_floor: the {family} driver sent no {kind}")
        r = reads[0]
        answer = codec.fast_status([(i, 0, bytes(r.length)) for i in r.items], len(r.items), r.length) \
            if kind == "fast_sync_read" else b"".join(codec.status(i, 0, bytes(r.length)) for i in r.items)
        driver = load_class(DRIVERS[family])(name, baud)
        driver.fast_read = True if kind == "fast_sync_read" else False
        driver.open()
        driver.discard_late_answers = lambda: None  # it would flush the answers put there before the tick
        spent = 0.0
        try:
            for k in range(ticks):
                os.write(master, answer)
                t0 = time.process_time()
                driver.sync_write_goal(ids, goals)
                driver.sync_read_state(ids)
                spent += time.process_time() - t0
                drain()
        finally:
            driver.close()
        return spent / ticks
    finally:
        os.close(master)
        os.close(slave)


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system, s) process ``pid`` has used so far; NaN where /proc does not say."""
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")


def measure(family: str, baud: int, seconds: float, fast: bool) -> dict:
    """One read mode: the frame sizes, the loop with no wire time and at ``baud``, and the SDK's floor."""
    mod = importlib.import_module(f"hardware.bus.{family}")
    base, bmeta = loop_rates(family, None, seconds, fast=fast)
    fast = bool(bmeta.get("fast_sync_read"))  # what the driver ended up using
    sizes = mod.tick_frame_sizes(6, fast=True) if fast else mod.tick_frame_sizes(6)
    total = sum(sizes.values())
    wire_s = P.wire_seconds(total, baud)
    read = "Fast Sync Read" if fast else "Sync Read"
    print(f"\n{family} bus, six servos, one Sync Write + one {read} per tick")
    for name, n in sizes.items():
        print(f"  {name:<32} {n:4d} bytes")
    print(f"  {'one tick':<32} {total:4d} bytes = {wire_s * 1e3:.3f} ms at {baud} baud "
          f"-> wire limit {1 / wire_s:.0f} ticks/s")
    host_us, emu_us = bmeta["host_cpu_per_tick"] * 1e6, bmeta["emulator_cpu_per_tick"] * 1e6
    print(f"baseline (no wire time): median {np.median(base):.0f} ticks/s, best window {max(base):.0f} "
          f"({1e3 / max(base):.3f} ms a tick of host and emulator); CPU per tick: host (the SDK and BusRobot) "
          f"{host_us:.0f} us, emulator {emu_us:.0f} us; the wire's own time at {baud} baud: {wire_s * 1e6:.0f} us")
    floor = sdk_floor(family, baud, fast=fast)
    best_possible = wire_s / (wire_s + floor)
    print(f"the driver and the vendor SDK alone, the answers already there: {floor * 1e6:.0f} us a tick of CPU "
          f"({floor / bmeta['host_cpu_per_tick']:.0%} of the host's); with nothing else on the host and an "
          f"emulator of no cost, the loop could reach at most {best_possible:.1%} of the wire limit")
    rates, meta = loop_rates(family, baud, seconds, fast=fast)
    med, best = float(np.median(rates)), max(rates)
    print(f"at {baud} baud: median {med:.0f} ticks/s = {med * wire_s:.1%} of the wire limit, best window "
          f"{best:.0f} ticks/s = {best * wire_s:.1%} (read misses {meta['read_misses']}; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    return {"read": read, "total": total, "wire_s": wire_s, "median": med, "best": best, "base": base,
            "host_us": host_us, "emu_us": emu_us, "floor": floor, "best_possible": best_possible}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bus", default="dynamixel", choices=["dynamixel", "feetech"])
    ap.add_argument("--baud", type=int, default=1_000_000)
    ap.add_argument("--seconds", type=float, default=3.0)
    add_json_flag(ap)
    args = ap.parse_args(argv)
    runs = [measure(args.bus, args.baud, args.seconds, fast=True)]
    if runs[0]["read"] != "Sync Read":  # the family has a fast read: the plain one too, for comparison
        runs.append(measure(args.bus, args.baud, args.seconds, fast=False))
        f, p = runs
        print(f"\nFast Sync Read against Sync Read: {f['median'] / p['median']:.2f}x the ticks/s "
              f"({f['total']} against {p['total']} bytes a tick)")
    figures = []
    for k, r in enumerate(runs):
        what = (f"{args.bus} control loop at {args.baud} baud, six servos (Sync Write + {r['read']}, "
                f"{r['total']} bytes a tick)")
        figures.append(Figure(f"{what}, fraction of the wire limit", r["median"] * r["wire_s"] * 100, "%",
                              ">= 80" if k == 0 else "",
                              note=f"median of half-second windows; the best window {r['best'] * r['wire_s']:.0%}"
                                   + ("" if k == 0 else "; for comparison, where the servos lack the fast read")))
        tag = f"{args.bus} ({r['read']})"
        figures += [
            Figure(f"{tag} control loop with no wire time (host and emulator only)", float(np.median(r["base"])),
                   "ticks/s", ratio=False),
            Figure(f"{tag} host CPU per tick (the vendor SDK and BusRobot)", r["host_us"], "us", ratio=False),
            Figure(f"{tag} emulator CPU per tick", r["emu_us"], "us", ratio=False),
            Figure(f"{tag} the driver and the vendor SDK alone per tick (no emulator, the answers already there)",
                   r["floor"] * 1e6, "us", ratio=False),
            Figure(f"{tag} the most of the wire limit the vendor SDK leaves reachable at {args.baud} baud",
                   r["best_possible"] * 100, "%", note="wire time / (wire time + the SDK and driver's own CPU)"),
            Figure(f"{tag} host CPU per tick against the wire's own time at {args.baud} baud",
                   r["host_us"] / (r["wire_s"] * 1e6), "x")]
    if len(runs) == 2:
        figures.append(Figure(f"{args.bus} Fast Sync Read against Sync Read, ticks/s at {args.baud} baud",
                              runs[0]["median"] / runs[1]["median"], "x"))
    return finish_figures(args, figures)


if __name__ == "__main__":
    main()
