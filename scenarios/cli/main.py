"""``rig``: the command line of the digital-twin test rig.

Exit codes: 0 when everything asked for holds, 1 when an expectation, a
gate check or a tolerance fails, a plan breaks a limit, or a run stops on a
robot fault, 2 for bad input (a malformed scenario or log, an impossible plan,
a bad argument) and for what the operating system refuses (a permission, a
full disk, a missing display, a port that cannot be opened or is held by
another process: :data:`PORT_REFUSED`), 3 for a bug of the rig (an unexpected
exception: its traceback is printed). Every error but a bug is one ``rig:``
line; ``--debug`` adds the traceback.
"""
from __future__ import annotations

import argparse
import sys

from . import export, faults, gate, logs, run, sweep, view
from .common import EXIT_BAD_INPUT, EXIT_BUG, EXIT_FAIL, EXIT_OK

DESCRIPTION = """\
PyBullet digital twin and test rig for the six-joint suction-cup desk arm.

The same planner and state machine drive the twin, an ideal kinematic robot
and the real arm over a serial link. Scenarios (TOML) say what to run and what
must hold; `rig list` shows the shipped ones.

exit codes: 0 all expectations hold, 1 something failed (an expectation, a
limit, a robot fault), 2 bad input or an error of the system (permissions, disk
full, no display, a port that will not open or is in use), 3 a bug of the rig
(the traceback is printed).
"""

EPILOG = """\
examples:
  rig run                                 seed_fixed on the twin, headless
  rig run lift_sag_no_lay --out runs/sag  a seed failure, reproduced
  rig plan seed_fixed                     the plan: segments, durations, peaks
  rig check rest_to_rest_line --junit gate.xml
  rig compare runs/a runs/b --tolerance cup_rms_mm=2
  rig sweep joint_torque_sag --workers 2  where weak motors start to fail
  rig emulate --ideal                     a firmware emulator on a pty
  rig clear-faults --port /dev/ttyUSB0    clear a latched watchdog trip, after checking the arm

environment:
  ARM_TWIN_SERVO=auto|native|python       where the twin's servo runs: in the engine, built on first
                                          use with $CXX (default c++; auto: where it can), or in
                                          Python; the run is the same (docs/twin.md)
  ARM_TWIN_CACHE=DIR                      where the built servo is kept (default ~/.cache/arm-twin-rig)
"""


#: The robot-fault kinds that are the system refusing a port before anything moved (a missing device, a bad
#: URL, another process holding the lock): exit 2 with the setup errors, not 1 with the runs that failed.
PORT_REFUSED = frozenset({"port_unavailable", "port_busy"})


def _bad_input_types():
    """(bad-input root exceptions of every package, the robot fault type). A RobotFault is also a
    PlannerError (and a TwinFault a TwinError), so callers must catch the fault first."""
    from hardware.errors import HardwareError
    from planner import PlannerError, RobotFault
    from twin.errors import TwinError

    from ..errors import ScenarioError

    return (ScenarioError, PlannerError, TwinError, HardwareError), RobotFault


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="rig", description=DESCRIPTION, epilog=EPILOG,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"rig {_version()}")
    ap.add_argument("--debug", action="store_true",
                    help="print the traceback of an error too (a bug's traceback is always printed)")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    for module in (run, gate, logs, export, view, sweep, _emulate(), faults):  # the order of `rig --help`
        if module is not None:
            module.register(sub)
    p = sub.add_parser("completion", help="print a shell completion script (bash, zsh, tcsh)",
                       description="Print the completion script generated from this parser (shtab). bash: "
                                   "rig completion bash > ~/.local/share/bash-completion/completions/rig; "
                                   "zsh: rig completion zsh > ~/.zfunc/_rig (with ~/.zfunc on fpath).")
    p.add_argument("shell", choices=["bash", "zsh", "tcsh"])
    p.set_defaults(func=lambda args: _completion(ap, args.shell))
    return ap


def _version() -> str:
    """The rig's version: the installed distribution's, else the source tree's (``planner.__version__``)."""
    from importlib import metadata

    try:
        return metadata.version("arm-twin-rig")
    except metadata.PackageNotFoundError:
        from planner import __version__

        return __version__


def _completion(parser, shell: str) -> int:
    try:
        import shtab
    except ImportError:
        print("rig: error: shell completion needs shtab: pip install 'arm-twin-rig[cli]'", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(shtab.complete(parser, shell=shell, root_prefix="rig"))
    return EXIT_OK


def _emulate():
    """The emulate command's module; None where :mod:`hardware.emulator` cannot be imported (it needs
    POSIX ptys), and ``rig`` then works without the command."""
    try:
        from . import emulate
    except ImportError:
        return None
    return emulate


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if not getattr(args, "func", None):
        ap.print_help()
        return EXIT_BAD_INPUT
    bad, fault = _bad_input_types()
    from planner import LimitError

    debug = bool(getattr(args, "debug", False))
    try:
        return int(args.func(args) or 0)
    except fault as e:
        if getattr(e, "kind", None) in PORT_REFUSED:
            return _report(f"error: {e}", EXIT_BAD_INPUT, debug)
        return _report(f"robot fault: {e}", EXIT_FAIL, debug)
    except LimitError as e:  # a plan that breaks a limit fails, as in `rig plan` and `rig check`
        return _report(f"limit broken: {e}", EXIT_FAIL, debug)
    except bad as e:
        return _report(f"error: {e}", EXIT_BAD_INPUT, debug)
    except BrokenPipeError:  # `rig compare a b | head`: the reader left; not an error of ours (before OSError,
        import os  # which it is)

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as e:  # what the system refuses: a permission, a full disk, a folder in the way
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        return _report(f"error: {where}{e.strerror or e}", EXIT_BAD_INPUT, debug)
    except KeyboardInterrupt:
        print("rig: interrupted", file=sys.stderr)
        return 130
    except Exception:  # noqa: BLE001 - anything else is a bug of the rig: say so, with the traceback
        import traceback

        traceback.print_exc()
        print("rig: internal error (a bug of the rig, please report it with the traceback above)",
              file=sys.stderr)
        return EXIT_BUG


def _report(line: str, code: int, debug: bool) -> int:
    """Print one ``rig:`` line for an error of the user or the system (its traceback with ``--debug``)."""
    if debug:
        import traceback

        traceback.print_exc()
    print(f"rig: {line}", file=sys.stderr)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
