"""``rig clear-faults``: clear a fault the firmware latched (a watchdog trip), after the user checked the arm."""
from __future__ import annotations

import argparse
import sys

from .common import EXIT_FAIL, EXIT_OK, ParagraphFormatter


def cmd_clear_faults(args) -> int:
    from hardware.serial_robot import SerialRobot

    robot = SerialRobot(args.port, baudrate=args.baud)
    try:
        names = robot.latched_faults()
        if not names:
            print(f"{args.port}: no latched fault; nothing to clear")
            return EXIT_OK
        print(f"{args.port}: the firmware has latched {', '.join(names)}; it holds position with the suction "
              "as it was and refuses a new run until the fault is cleared")
        if not args.yes:
            if not sys.stdin.isatty():
                print("rig clear-faults: not cleared: confirm with --yes (no terminal to ask on)", file=sys.stderr)
                return EXIT_FAIL
            answer = input("Checked the arm (nothing in the way, the block safe)? Clear the fault [y/N] ")
            if answer.strip().lower() not in ("y", "yes"):
                print("not cleared")
                return EXIT_FAIL
        robot.clear_fault()
        left = robot.latched_faults()
    finally:
        robot.close()
    if left:
        print(f"{args.port}: still latched after CLEAR_FAULT: {', '.join(left)} (the cause is still there)")
        return EXIT_FAIL
    print(f"{args.port}: cleared; the next rig run can enable the arm")
    return EXIT_OK


def positive_baud(text: str) -> int:
    """The line rate: a whole number of baud > 0."""
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a line rate in baud (a whole number > 0), got {text!r}")
    return v


def register(sub) -> None:
    """Add clear-faults to the ``rig`` subparsers."""
    p = sub.add_parser("clear-faults", help="clear a fault the arm's firmware latched (after checking the arm)",
                       formatter_class=ParagraphFormatter,
                       description="Ask the firmware on PORT which faults it has latched (a watchdog trip of an "
                                   "earlier run, a servo error) and clear them with CLEAR_FAULT, after a "
                                   "confirmation: the firmware then accepts a new run. Torque is not switched on "
                                   "and nothing moves.\n\nExit 0 when no fault is left latched; 1 when one is "
                                   "(not confirmed, or its cause is still there) or the firmware does not answer "
                                   "(a robot fault, as in rig run); 2 for bad arguments and for a port that cannot "
                                   "be opened or that another process holds.")
    p.add_argument("--port", required=True, help="pyserial URL of the arm: /dev/ttyUSB0, a pty path, socket://h:p")
    p.add_argument("--baud", type=positive_baud, default=1_000_000, help="line rate (default %(default)s)")
    p.add_argument("--yes", action="store_true", help="clear without asking (the arm was checked)")
    p.set_defaults(func=cmd_clear_faults)
