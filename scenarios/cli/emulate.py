"""``rig emulate``: the firmware emulator (:class:`hardware.emulator.Emulator`) on a pseudo-terminal, or with
``--bus dynamixel|feetech`` a servo bus (:class:`hardware.bus.emulator.BusEmulator`) serving the rig's arm's ids.

The command line and the choice of what stands behind the firmware live
here, not in :mod:`hardware`: ``--twin PROFILE`` puts the PyBullet twin
behind it (any planner ``Robot`` is a :class:`hardware.backends.RobotBackend`),
and :mod:`hardware` never imports the twin. The twin is imported only when
``--twin`` is asked for.

``register(sub)`` adds the subcommand to ``rig``'s subparsers;
``python -m scenarios.cli.emulate [options]`` runs it on its own.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from hardware import protocol as P
from hardware.backends import IdealServo, RobotBackend
from hardware.emulator import DEFAULT_WATCHDOG_MS, Emulator, FaultConfig
from hardware.errors import ConfigError, UnknownServoIdError
from planner.arm import DEFAULT_ARM, ArmModel


def make_backend(kind: str = "ideal", profile: str | None = None, *, arm: ArmModel = DEFAULT_ARM,
                 tau: float = 0.02, control_period: float = 0.01):
    """The backend for ``--ideal`` / ``--kinematic`` / ``--twin PROFILE``.

    The twin is imported only here, when asked for, so the rest of the
    command works without PyBullet.
    """
    if kind == "ideal":
        return IdealServo(arm, tau=tau)
    if kind == "kinematic":
        from planner.robot import KinematicRobot
        return RobotBackend(KinematicRobot(arm, control_period=control_period))
    if kind == "twin":
        try:
            from twin import TwinRobot
        except ImportError as e:
            raise ConfigError(f"--twin {profile}: the twin package is not available ({e})") from e
        try:
            robot = TwinRobot(profile=profile, control_period=control_period)
        except TypeError:
            robot = TwinRobot(profile)
        return RobotBackend(robot)
    raise ConfigError(f"emulator backend: expected 'ideal', 'kinematic' or 'twin', got {kind!r}")


def bit_mask(text: str) -> int:
    """A bit mask as the fault flags take it: a number, decimal or 0x-hex (0x0004)."""
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a bit mask, a number like 4 or 0x0004, got {text!r}") from None


_FAULT_FLAGS = [
    ("--drop-every", "drop_every", int, "N", "lose every Nth FEEDBACK frame (host rides through, counts gaps)"),
    ("--drop-after", "drop_after", int, "N", "lose every FEEDBACK from setpoint N on (host: feedback_timeout)"),
    ("--corrupt-every", "corrupt_every", int, "N", "flip a byte in every Nth frame (host counts CRC errors)"),
    ("--corrupt-after", "corrupt_after", int, "N", "corrupt every frame from setpoint N on (host: link_corrupt)"),
    ("--latency", "latency", float, "S", "delay every outgoing frame by S seconds (host: feedback_late)"),
    ("--latency-after", "latency_after", int, "N", "apply --latency from setpoint N on (default 0)"),
    ("--stall-after", "stall_after", int, "N", "firmware goes silent after N setpoints (host: device_silent)"),
    ("--stall-for", "stall_for", float, "S", "end the stall after S seconds (default: never)"),
    ("--disconnect-after", "disconnect_after", int, "N", "close the port after N setpoints (host: device_gone)"),
    ("--reset-after", "reset_after", int, "N", "reboot the firmware after N setpoints (host: firmware_reset)"),
    ("--watchdog-trip-after", "watchdog_trip_after", int, "N",
     "lose setpoints after N until the watchdog trips (host: watchdog)"),
    ("--fault-bits-after", "fault_bits_after", int, "N", "latch --fault-bits after N setpoints (host: fault_bits)"),
    ("--fault-bits", "fault_bits", bit_mask, "MASK", "fault bits to latch (default 0x0004 servo_error)"),
    ("--sequence-jump-after", "sequence_jump_after", int, "N",
     "FEEDBACK acknowledges a setpoint never sent, after N (host: sequence_jump)"),
    ("--seed", "seed", int, "N", "random seed for byte corruption (default 0)"),
]


_BUS_FAULT_FLAGS = [
    ("--silent-id", "silent_id", int, "ID", "--bus: this servo id stops answering (a joint's or the suction's; host: servo_silent)"),
    ("--silent-after", "silent_after", int, "N", "--bus: ... after N ticks (goal sync writes; default 0: at once)"),
    ("--alarm-id", "alarm_id", int, "ID", "--bus: this joint's servo raises alarm bits (host: servo_overheat, ...)"),
    ("--alarm-after", "alarm_after", int, "N", "--bus: ... after N ticks"),
    ("--alarm-bits", "alarm_bits", bit_mask, "MASK",
     "--bus: the alarm bits (default 0x04: overheating, Dynamixel and Feetech alike)"),
    ("--overload-id", "overload_id", int, "ID", "--bus: this joint's servo reads full load and raises its overload "
                                                 "alarm (host: servo_overload)"),
    ("--overload-after", "overload_after", int, "N", "--bus: ... after N ticks"),
    ("--bus-corrupt-after", "corrupt_after", int, "N", "--bus: every status packet corrupted from tick N on "
                                                        "(host: bus_corrupt)"),
    ("--bus-corrupt-every", "corrupt_every", int, "N", "--bus: every Nth status packet corrupted (host rides through)"),
    ("--bus-disconnect-after", "disconnect_after", int, "N", "--bus: close the port after N ticks (host: device_gone)"),
]


def _configure(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--ideal", action="store_const", dest="backend", const="ideal",
                   help="ideal first-order-lag servo behind the firmware (default)")
    g.add_argument("--twin", metavar="PROFILE", help="the PyBullet twin with this arm profile (hardware in the loop)")
    g.add_argument("--kinematic", action="store_const", dest="backend", const="kinematic",
                   help="planner.KinematicRobot behind the firmware (measured = commanded one tick later)")
    parser.add_argument("--bus", choices=["dynamixel", "feetech"],
                        help="serve a servo bus instead of the rig's protocol: the rig's arm's servo ids "
                             "(hardware/bus/arms/rig-FAMILY.toml) with the backend behind them, for "
                             "rig run --backend FAMILY --port PATH")
    parser.add_argument("--no-fast-read", dest="fast_read", action="store_false",
                        help="with --bus dynamixel: ignore Fast Sync Read, as servo firmware without it does "
                             "(the host then falls back to the plain Sync Read)")
    parser.add_argument("--baud", type=int, metavar="N", help="emulate a UART at N baud (8N1); default: unlimited")
    parser.add_argument("--watchdog-ms", type=int, default=DEFAULT_WATCHDOG_MS, metavar="MS",
                        help=f"firmware watchdog (default {DEFAULT_WATCHDOG_MS} ms)")
    parser.add_argument("--tau", type=float, default=0.02, metavar="S", help="ideal servo time constant (default 0.02 s)")
    parser.add_argument("--control-period", type=float, default=0.01, metavar="S",
                        help="tick of a Robot backend (twin, kinematic), default 0.01 s")
    parser.add_argument("--link", metavar="PATH", help="also make a symlink PATH -> the pty device")
    parser.add_argument("--verbose", "-v", action="store_true", help="print firmware events to stderr")
    fg = parser.add_argument_group("fault injection (counts are received setpoints)")
    for flag, dest, typ, meta, text in _FAULT_FLAGS:
        fg.add_argument(flag, dest=f"fault_{dest}", type=typ, metavar=meta, help=text)
    bg = parser.add_argument_group("servo-bus fault injection (with --bus; counts are arm ticks)")
    for flag, dest, typ, meta, text in _BUS_FAULT_FLAGS:
        bg.add_argument(flag, dest=f"bus_{dest}", type=typ, metavar=meta, help=text)
    parser.set_defaults(backend=None, func=cmd_emulate)
    return parser


_DESCRIPTION = ("Serve the arm's serial protocol (docs/serial-protocol.md) on a pseudo-terminal, as the "
                "arm's firmware would. Prints the device path; point the host at it "
                "(rig run ... --backend serial --port PATH). With --bus dynamixel|feetech, serve a servo bus "
                "instead (docs/servo-buses.md): the rig's arm's servo ids, answering the vendor's SDK "
                "(rig run ... --backend dynamixel --port PATH). Runs until Ctrl-C.")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``emulate`` subcommand to an argparse ``subparsers`` object (for ``rig``)."""
    p = subparsers.add_parser("emulate", help="firmware emulator on a pseudo-terminal", description=_DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    return _configure(p)


def register(sub) -> None:
    """Register ``rig emulate`` with ``rig``'s subparsers ``sub``."""
    add_parser(sub)


def _flags(args, table, prefix) -> dict:
    return {dest: getattr(args, f"{prefix}{dest}") for _, dest, *_ in table if getattr(args, f"{prefix}{dest}") is not None}


def _emulator(args, backend, kind):
    """The rig protocol's Emulator, or with ``--bus`` the bus emulator; each refuses the other's fault flags."""
    rig_faults, bus_faults = _flags(args, _FAULT_FLAGS, "fault_"), _flags(args, _BUS_FAULT_FLAGS, "bus_")
    if args.bus:
        from hardware.bus.emulator import BusEmulator, BusFaults

        if rig_faults:
            flag = next(f for f, d, *_ in _FAULT_FLAGS if d in rig_faults)
            raise ConfigError(f"{flag}: a fault of the rig's serial protocol; with --bus use the servo-bus "
                              "fault flags (--silent-id, --alarm-id, --overload-id, --bus-corrupt-after, ...)")
        if not args.fast_read and args.bus != "dynamixel":
            raise ConfigError(f"--no-fast-read: the {args.bus} bus has no fast read; it needs --bus dynamixel")
        try:
            return BusEmulator(args.bus, backend=backend, baud=args.baud, faults=BusFaults(**bus_faults),
                               fast_read=args.fast_read, verbose=args.verbose)
        except UnknownServoIdError as e:
            flag = next(f for f, d, *_ in _BUS_FAULT_FLAGS if d == e.field)
            raise ConfigError(f"{flag} {e.servo_id}: {e.why}") from e
    if not args.fast_read:
        raise ConfigError("--no-fast-read: a servo-bus option: it needs --bus dynamixel")
    if bus_faults:
        flag = next(f for f, d, *_ in _BUS_FAULT_FLAGS if d in bus_faults)
        raise ConfigError(f"{flag}: a servo-bus fault: it needs --bus dynamixel|feetech")
    return Emulator(backend, baud=args.baud, watchdog_ms=args.watchdog_ms, faults=FaultConfig(**rig_faults),
                    verbose=args.verbose, firmware_id=f"rig-emulator 1 {kind}"[:P.MAX_FIRMWARE_ID])


def cmd_emulate(args) -> int:
    """Serve until SIGINT/SIGTERM or an injected disconnect; 1 if the emulator itself failed."""
    kind = "twin" if args.twin else (args.backend or "ideal")
    backend = make_backend(kind, args.twin, tau=args.tau, control_period=args.control_period)
    emu = _emulator(args, backend, kind)
    faults = emu.faults
    stop = threading.Event()

    def _sig(signum, _frame):
        stop.set()

    old = {s: signal.signal(s, _sig) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        port = emu.start()
        if args.link:
            if os.path.islink(args.link):
                os.unlink(args.link)
            try:
                os.symlink(port, args.link)
            except OSError as e:
                raise ConfigError(f"--link {args.link}: cannot make the link there ({e.strerror}); the folder must "
                                  "exist and be writable, and the name not be a file") from e
        active = faults.active()
        what = f"a {args.bus} bus (ids {emu.bus.ids})" if args.bus else f"protocol v{P.PROTOCOL_VERSION}"
        print(f"emulator: serving {what} on {port}" + (f" (link {args.link})" if args.link else ""), flush=True)
        print(f"emulator: backend {backend.name}, baud {args.baud or 'unlimited'}"
              + ("" if args.bus else f", watchdog {args.watchdog_ms} ms") + f", faults {active or 'none'}",
              flush=True)
        while not stop.is_set() and emu.alive:
            stop.wait(0.2)
        if emu.error is not None:
            print(f"emulator: error: {emu.error}", file=sys.stderr, flush=True)
            return 1
        if emu.closed_by_fault:
            print("emulator: port closed by the injected disconnect", flush=True)
        return 0
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        emu.close()
        if args.link and os.path.islink(args.link):
            os.unlink(args.link)
        for t, text in emu.events[-5:]:
            print(f"emulator: {text}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    """``python -m scenarios.cli.emulate [options]``: the same as ``rig emulate``."""
    parser = _configure(argparse.ArgumentParser(prog="rig emulate", description=_DESCRIPTION))
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as e:
        parser.exit(2, f"rig emulate: error: {e}\n")


if __name__ == "__main__":
    sys.exit(main())
