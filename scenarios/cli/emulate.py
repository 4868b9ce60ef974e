"""``rig emulate``: the firmware emulator (:class:`hardware.emulator.Emulator`) on a pseudo-terminal.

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
from hardware.errors import ConfigError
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
    ("--fault-bits", "fault_bits", lambda s: int(s, 0), "MASK", "fault bits to latch (default 0x0004 servo_error)"),
    ("--sequence-jump-after", "sequence_jump_after", int, "N",
     "FEEDBACK acknowledges a setpoint never sent, after N (host: sequence_jump)"),
    ("--seed", "seed", int, "N", "random seed for byte corruption (default 0)"),
]


def _configure(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--ideal", action="store_const", dest="backend", const="ideal",
                   help="ideal first-order-lag servo behind the firmware (default)")
    g.add_argument("--twin", metavar="PROFILE", help="the PyBullet twin with this arm profile (hardware in the loop)")
    g.add_argument("--kinematic", action="store_const", dest="backend", const="kinematic",
                   help="planner.KinematicRobot behind the firmware (measured = commanded one tick later)")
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
    parser.set_defaults(backend=None, func=cmd_emulate)
    return parser


_DESCRIPTION = ("Serve the arm's serial protocol (docs/serial-protocol.md) on a pseudo-terminal, as the "
                "arm's firmware would. Prints the device path; point the host at it "
                "(rig run ... --backend serial --port PATH). Runs until Ctrl-C.")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``emulate`` subcommand to an argparse ``subparsers`` object (for ``rig``)."""
    p = subparsers.add_parser("emulate", help="firmware emulator on a pseudo-terminal", description=_DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    return _configure(p)


def register(sub) -> None:
    """Register ``rig emulate`` with ``rig``'s subparsers ``sub``."""
    add_parser(sub)


def cmd_emulate(args) -> int:
    """Serve until SIGINT/SIGTERM or an injected disconnect; 1 if the emulator itself failed."""
    faults = FaultConfig(**{dest: getattr(args, f"fault_{dest}") for _, dest, *_ in _FAULT_FLAGS
                            if getattr(args, f"fault_{dest}") is not None})
    kind = "twin" if args.twin else (args.backend or "ideal")
    backend = make_backend(kind, args.twin, tau=args.tau, control_period=args.control_period)
    emu = Emulator(backend, baud=args.baud, watchdog_ms=args.watchdog_ms, faults=faults, verbose=args.verbose,
                   firmware_id=f"rig-emulator 1 {kind}"[:P.MAX_FIRMWARE_ID])
    stop = threading.Event()

    def _sig(signum, _frame):
        stop.set()

    old = {s: signal.signal(s, _sig) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        port = emu.start()
        if args.link:
            if os.path.islink(args.link):
                os.unlink(args.link)
            os.symlink(port, args.link)
        active = faults.active()
        print(f"emulator: serving protocol v{P.PROTOCOL_VERSION} on {port}"
              + (f" (link {args.link})" if args.link else ""), flush=True)
        print(f"emulator: backend {backend.name}, baud {args.baud or 'unlimited'}, watchdog {args.watchdog_ms} ms, "
              f"faults {active or 'none'}", flush=True)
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
