"""``rig plan``, ``rig list`` and ``rig run``: the plan of a scenario, the shipped scenarios, and a run."""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from ..errors import ScenarioError
from .common import EXIT_FAIL, EXIT_OK, ParagraphFormatter, load_scenario, output_file


# ----------------------------------------------------------------------------- plan
def cmd_plan(args) -> int:
    from planner import build_plan, default_task

    if args.scenario in (None, "default"):
        task, label, dt = default_task(), "the default task (the seed's fixed plan)", 0.01
        plan = build_plan(task, control_period=dt, check=False)
    else:
        from ..schema import scenario_plan

        scn = load_scenario(args.scenario)
        task, label, dt = scn.task, f"scenario {scn.name} ({scn.path})", scn.control_period
        plan = scenario_plan(scn, check=False)
    violations = plan.check(dt)
    rows = plan.summary(dt)
    out = sys.stdout
    if args.json:
        json.dump({"segments": rows, "duration_s": plan.duration,
                   "waypoints_deg": [{k: np.degrees(v).round(3).tolist() for k, v in wp.items()}
                                     for wp in plan.waypoints],
                   "violations": [str(v) for v in violations]}, out, indent=2)
        out.write("\n")
        return EXIT_FAIL if violations else EXIT_OK
    out.write(f"Plan for {label}: {len(plan.segments)} segments, {plan.duration:.2f} s, "
              f"control period {dt * 1000:g} ms\n\n")
    out.write("States (deg):\n")
    for b, wp in enumerate(plan.waypoints, start=1):
        for name, q in wp.items():
            if name == "q0" and b > 1:
                continue
            out.write(f"  block {b} {name:<6} " + " ".join(f"{x:8.2f}" for x in np.degrees(q)) + "\n")
    out.write("\n")
    hdr = f"{'block':>5}  {'segment':<16} {'path':<8} {'start s':>8} {'dur s':>6} {'suction':>7} " \
          f"{'peak deg/s':>10} {'joint':>5} {'peak deg/s^2':>12} {'joint':>5}\n"
    out.write(hdr)
    out.write("-" * (len(hdr) - 1) + "\n")
    for r in rows:
        out.write(f"{r['block']:>5}  {r['segment']:<16} {r['kind']:<8} {r['t0']:8.2f} {r['duration']:6.2f} "
                  f"{'on' if r['suction'] else 'off':>7} {r['peak_speed_deg_s']:10.1f} {r['peak_speed_joint']:>5} "
                  f"{r['peak_acc_deg_s2']:12.1f} {r['peak_acc_joint']:>5}\n")
    for line in plan.lines[:1]:
        out.write(f"\nLine A=>B: {line.n_samples} IK samples, {line.length * 1000:.0f} mm, largest joint step "
                  f"between samples {np.degrees(line.max_step):.3f} deg, time law {line.time_law!r}\n")
    lim = task.durations
    if violations:
        out.write(f"\nLIMITS BROKEN ({len(violations)}): the plan would be refused before anything moves\n")
        for v in violations:
            out.write(f"  {v}\n")
        return EXIT_FAIL
    out.write(f"\nLimits: all within 100 deg/s and 500 deg/s^2 (checked by differences, as the lab did); "
              f"durations {dict(lim)}\n")
    return EXIT_OK


# ----------------------------------------------------------------------------- list
def cmd_list(args) -> int:
    from ..schema import library

    print("Scenarios shipped with the rig (rig run NAME):")
    items = library()
    width = max(len(n) for n, _ in items)
    for name, desc in items:
        print(f"  {name:<{width}}  {desc}")
    from twin.profile import available_profiles

    from ..sweep import sweep_library, sweep_library_dir
    from ..tomlfile import TomlFile

    print("\nTwin arm profiles (profile = \"NAME\" in a scenario): " + ", ".join(available_profiles()))
    sweeps = sweep_library()
    if sweeps:
        print("\nSweeps (rig sweep NAME):")
        for name in sweeps:
            data = TomlFile(sweep_library_dir() / f"{name}.toml").data
            print(f"  {name:<{width}}  {data.get('description', '')}")
    return EXIT_OK


# ----------------------------------------------------------------------------- run
def verdict(o, reproduces: str | None = None) -> str:
    """PASSED / FAILED; for a scenario that ``reproduces`` a failure, REPRODUCED when its [expect] (what the
    failure looks like) holds, NOT REPRODUCED when it does not: a failure is never reported as passed."""
    if reproduces:
        return f"REPRODUCED ({reproduces})" if o.passed else f"NOT REPRODUCED ({reproduces})"
    return "PASSED" if o.passed else "FAILED"


def plain(v):
    """A metric's value as a plain Python number (``np.float64(17.3)`` is ``17.3``): a backend's metrics may be
    numpy scalars (the twin's carried sag is), whose repr would reach a report."""
    return v.item() if isinstance(v, np.generic) else v


def print_outcome(o, out=None, reproduces: str | None = None) -> None:
    out = out or sys.stdout
    on = f"{o.backend} (fast mode)" if o.accuracy == "fast" else o.backend  # a verdict of the fast mode says so
    out.write(f"\n{o.scenario} on {on}: {verdict(o, reproduces)}  "
              f"(wall {o.wall_time:.1f} s, run folder {o.run_dir})\n")
    if o.fault:
        out.write(f"  run stopped on a robot fault: {o.fault}\n")
    if o.expectations:
        w = max(len(str(e.expectation)) for e in o.expectations)
        for e in o.expectations:
            if o.fault:
                out.write(f"  [n/e]  {str(e.expectation):<{w}}   not evaluated: the run stopped on the fault\n")
                continue
            if e.skipped:
                out.write(f"  [skip] {str(e.expectation):<{w}}   not measured by the {o.backend} backend\n")
                continue
            a = plain(e.actual)
            shown = f"{a:.3f}" if isinstance(a, float) else str(a)
            out.write(f"  [{'pass' if e.passed else 'FAIL'}] {str(e.expectation):<{w}}   actual {shown}\n")
    else:
        out.write("  (no [expect] section: nothing to pass or fail)\n")
    keys = ["duration_s", "tracking_rms_deg", "sag_carried_mm_max", "drag_mm_max", "place_err_mm_max",
            "wall_contact_ticks", "grip_lost", "smooth"]
    shown = [(k, plain(o.metrics[k])) for k in keys if k in o.metrics]
    if shown:
        out.write("  metrics: " + ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                                            for k, v in shown) + "\n")
    link = link_summary(o.metrics)
    if link:
        out.write(f"  {link}\n")
    out.write(f"  files: {', '.join(str(p.name) for p in o.files.values())}\n")


def link_summary(metrics: dict) -> str | None:
    """One line on the serial link's health (misses, gaps, CRC errors, late frames); None for other backends."""
    if "feedback_misses" not in metrics:
        return None
    n = {k: int(metrics.get(k) or 0) for k in ("feedback_misses", "max_consecutive_misses", "link_gaps",
                                                "crc_errors", "late_frames")}
    text = (f"link: {n['feedback_misses']} feedback misses (at most {n['max_consecutive_misses']} in a row), "
            f"{n['link_gaps']} sequence gaps, {n['crc_errors']} CRC/length errors, {n['late_frames']} late frames")
    if n["feedback_misses"] or n["link_gaps"]:
        text += ("; frames were lost: is another program reading the port? "
                 "([expect] feedback_misses <= N bounds them)")
    return text


def realtime_priority(text: str) -> int:
    """--realtime: 0 (off) or a SCHED_FIFO priority."""
    from hardware.realtime import priority_problem

    try:
        value = int(text)
    except ValueError:
        value = text
    problem = priority_problem(value)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return value


def cmd_run(args) -> int:
    from ..runner import run_scenario
    from ..schema import REALTIME_BACKENDS

    output_file(args.junit, "--junit")
    scn = load_scenario(args.scenario or "seed_fixed")
    robot, backend = None, args.backend
    kind = "vendor" if args.backend == "vendor" or args.sdk else args.backend or scn.backend["kind"]
    given = _backend_given(args, kind, f"the scenario's backend {kind!r} ({scn.path}: backend.kind)")
    if args.gui and kind != "twin":  # the GUI is PyBullet's: no other backend has one to open
        raise ScenarioError(f"--gui opens the twin's PyBullet window, and {given} has none: drop --gui, or run "
                            "--backend twin")
    if scn.backend["gui"] and kind != "twin":  # the file asks for the twin's GUI (its loader saw kind twin)
        raise scenario_key_error(scn, "backend.gui", f"gui = true opens the twin's PyBullet window, and "
                                                     f"{_backend_given(args, kind, f'backend.kind {kind!r}')} has "
                                                     "none: run it on the twin, or set gui = false")
    if args.accuracy is not None:
        scn = with_accuracy(scn, args.accuracy, kind, given)
    if args.realtime and kind not in REALTIME_BACKENDS:
        clock = "simulated" if kind in ("twin", "kinematic") else "its own"
        raise ScenarioError(f"--realtime {args.realtime} raises the control thread of a serial or bus run, and "
                            f"{given} has none (it keeps {clock} time): drop --realtime, or run --backend serial, "
                            "dynamixel or feetech")
    if args.realtime is not None:
        scn = dataclasses.replace(scn, backend={**scn.backend, "realtime": args.realtime})
    if kind == "vendor":
        robot, backend = vendor_robot(args, scn), "vendor"
    outcome = run_scenario(scn, backend=backend, port=args.port, out=args.out, gui=args.gui,
                           progress=not args.quiet, plots=not args.no_plots, robot=robot)
    print_outcome(outcome, reproduces=scn.data.get("reproduces"))
    if args.junit:
        print(f"JUnit report: {write_junit(outcome, args.junit)}")
    return EXIT_OK if outcome.passed else EXIT_FAIL


def _backend_given(args, kind: str, from_file: str) -> str:
    """How backend ``kind`` was chosen, for an error: its flag (--backend, --sdk), else ``from_file``."""
    if args.backend:
        return f"--backend {kind}"
    return f"--sdk {args.sdk} (the vendor backend)" if args.sdk else from_file


def with_accuracy(scn, accuracy: str, kind: str, given: str):
    """``scn`` run at the twin's ``accuracy`` (``--accuracy``); refused on a backend other than the twin, and
    where the file asks for a physics step of its own."""
    from twin.accuracy import FAST_PHYSICS_STEP, STATED_WITH_FAST

    from ..schema import fast_timing

    if kind != "twin":
        raise ScenarioError(f"--accuracy sets the twin's physics, and {given} is not the twin: drop --accuracy, "
                            "or run --backend twin")
    if accuracy == "full":
        return dataclasses.replace(scn, accuracy="full", physics_step=0.001 if scn.accuracy == "fast"
                                   else scn.physics_step)
    if scn.accuracy != "fast" and scn.physics_step not in STATED_WITH_FAST:
        raise scenario_key_error(scn, "timing.physics_step", f"--accuracy fast sets the physics step "
                                 f"({FAST_PHYSICS_STEP * 1000:g} ms), and the scenario asks for "
                                 f"{scn.physics_step:g} s: drop one of them")
    out = dataclasses.replace(scn, accuracy="fast")
    out.physics_step = fast_timing(out, lambda key, message: scenario_key_error(scn, key, message),
                                   key="timing.control_period", asked="--accuracy fast")
    return out


def scenario_key_error(scn, key: str, message: str):
    """A :class:`ScenarioFileError` on ``key`` (``a.b``), naming the file of ``scn``'s chain that sets it last
    (the one whose value won the merge) and its line."""
    from ..tomlfile import TomlFile

    for path in reversed(scn.chain):
        rd = TomlFile(path)
        d = rd.data
        for part in key.split("."):
            d = d.get(part) if isinstance(d, dict) else None
        if d is not None:
            return rd.error(key, message)
    return TomlFile(scn.path).error(key, message)


class SdkError(ScenarioError):
    """``--sdk MODULE:FACTORY`` cannot build the vendor SDK object: ``spec`` as given and ``reason``."""

    def __init__(self, spec: str, reason: str):
        self.spec, self.reason = spec, reason
        super().__init__(f"--sdk {spec!r}: {reason}")


def vendor_robot(args, scn):
    """``--backend vendor --sdk MODULE:FACTORY``: ``FACTORY()`` from ``MODULE`` (imported from the current
    folder too) is the lab's SDK object (``syncFeedback()``, ``move()``), wrapped in
    :class:`hardware.vendor.VendorRobot`."""
    import importlib
    import os

    from hardware.vendor import VendorRobot

    spec = args.sdk
    if not spec:
        raise SdkError("", "--backend vendor needs --sdk MODULE:FACTORY (a callable returning the SDK object)")
    module_name, sep, factory_name = spec.partition(":")
    if not sep or not module_name or not factory_name:
        raise SdkError(spec, "expected MODULE:FACTORY, e.g. lab_sdk:connect")
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise SdkError(spec, f"cannot import module {module_name!r} ({type(e).__name__}: {e})") from e
    factory = getattr(module, factory_name, None)
    if not callable(factory):
        raise SdkError(spec, f"module {module_name!r} has no callable {factory_name!r}")
    try:
        sdk = factory()
    except Exception as e:  # the lab's code: any failure is the user's setup, reported without a traceback
        raise SdkError(spec, f"{factory_name}() raised {type(e).__name__}: {e}") from e
    return VendorRobot(sdk, control_period=scn.control_period, units=args.sdk_units, move_style=args.sdk_move,
                       pace=not args.sdk_no_pace)


def write_junit(o, path) -> Path:
    """JUnit XML of a run: one test case per expectation (a failure, or skipped where the backend does not
    measure the metric, or not evaluated because the run stopped on a fault), and a ``robot fault`` case that
    errors when the run stopped on a fault. Where the
    scenario expects ``smooth`` to hold, the gate's findings on the run's log follow as their own suites (one
    case per check and segment, as ``rig check --junit`` writes them), so CI shows which check failed where.
    A failure scenario that expects the gate to fail (``smooth = false``) gets no such suites: its failed
    checks are what it reproduces, and its ``smooth is false`` case already says whether they happened. A run
    that stopped on a fault gets no gate suites either: its log is a part of the run."""
    import xml.etree.ElementTree as ET

    from ..files import atomic_write

    suite = ET.Element("testsuite", name=f"rig run {o.scenario} on {o.backend}", time=f"{o.wall_time:.3f}")
    counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
    for e in o.expectations:
        case = ET.SubElement(suite, "testcase", classname=f"rig.{o.scenario}.{o.backend}", name=str(e.expectation),
                             time="0")
        counts["tests"] += 1
        if o.fault and e.passed is None:
            ET.SubElement(case, "skipped", message="not evaluated: the run stopped on the fault")
            counts["skipped"] += 1
            continue
        if e.skipped:
            ET.SubElement(case, "skipped", message=f"{e.name} is not measured by the {o.backend} backend")
            counts["skipped"] += 1
        elif not e.passed:
            ET.SubElement(case, "failure", type="expectation",
                          message=f"{e.expectation}: actual {plain(e.actual)!r}" + (f" ({o.fault})" if o.fault else ""))
            counts["failures"] += 1
        ET.SubElement(case, "system-out").text = f"actual {plain(e.actual)!r}"
    case = ET.SubElement(suite, "testcase", classname=f"rig.{o.scenario}.{o.backend}", name="robot fault", time="0")
    counts["tests"] += 1
    if o.fault:
        ET.SubElement(case, "error", type="robot fault", message=str(o.fault))
        counts["errors"] += 1
    suite.attrib.update({k: str(v) for k, v in counts.items()})
    suites = [suite]
    if not o.fault and any(e.name == "smooth" and e.expectation.holds(True) for e in o.expectations) \
            and Path(o.log_path).exists():
        from ..gate import check_log
        from ..logs.format import read_log

        suites += check_log(read_log(o.log_path)).junit_suites(prefix=f"rig.{o.scenario}.{o.backend}.gate")
        for s in suites[1:]:
            for k in counts:
                counts[k] += int(s.get(k))
    root = ET.Element("testsuites", name="rig run", **{k: str(v) for k, v in counts.items()})
    root.extend(suites)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n")


# ----------------------------------------------------------------------------- registration
def register(sub) -> None:
    """Add plan, list and run to the ``rig`` subparsers."""
    fmt = ParagraphFormatter

    p = sub.add_parser("plan", help="print the plan of a scenario or of the default task", formatter_class=fmt,
                       description="Build the plan (states, segments, durations) and print the peak joint "
                                   "speed and acceleration per segment, as the lab's limit checker sees them. "
                                   "Exit 1 if the plan breaks a limit (it would be refused).")
    p.add_argument("scenario", nargs="?", default=None, metavar="SCENARIO_OR_DEFAULT",
                   help="a scenario file or library name; 'default' (or nothing) for the default task")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("list", help="list the shipped scenarios and twin profiles")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("run", help="run a scenario on a backend and record a log", formatter_class=fmt,
                       description="Build the plan and check its limits, run the state machine on the backend "
                                   "while recording the log, evaluate the [expect] section, and write the run "
                                   "folder (log.csv, log.meta.json, events.csv, summary.json, plots, snapshot).\n\n"
                                   "A run folder holds one run: a second run into a folder in use fails at "
                                   "once, naming the holder, and what an earlier run left there is removed "
                                   "first.\n\n"
                                   "Exit 0 when every expectation holds, 1 when one fails, the plan breaks a "
                                   "limit or the run stops on a robot fault (its expectations are then not "
                                   "evaluated), 2 for bad input or what the system refuses.")
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario file or library name (default: seed_fixed)")
    p.add_argument("--backend", choices=["twin", "kinematic", "serial", "dynamixel", "feetech", "vendor"],
                   help="override the scenario's backend (twin: PyBullet; kinematic: ideal robot; "
                        "serial: the arm or an emulator over --port; dynamixel, feetech: a servo bus over "
                        "--port through the vendor's SDK, described by the scenario's [backend.bus] or the "
                        "rig's own arm's; vendor: the lab's SDK object, --sdk)")
    p.add_argument("--sdk", metavar="MODULE:FACTORY",
                   help="--backend vendor: FACTORY() in MODULE returns the SDK object (syncFeedback(), move())")
    p.add_argument("--sdk-units", choices=["deg", "rad"], default="deg",
                   help="angles the SDK speaks (default: %(default)s, as the lab's)")
    p.add_argument("--sdk-move", choices=["segment", "segment_timed", "target"], default="segment",
                   help="move(q_from, q_to) | move(q_from, q_to, duration_s) | move(q_to) (default: %(default)s)")
    p.add_argument("--sdk-no-pace", action="store_true",
                   help="do not pace ticks to the control period (the SDK paces itself, or is a simulation)")
    p.add_argument("--port", help="pyserial URL for --backend serial: /dev/ttyUSB0, a pty path, socket://h:p; "
                                  "the bus's device for --backend dynamixel/feetech (/dev/ttyUSB0, a pty path)")
    p.add_argument("--realtime", type=realtime_priority, metavar="PRIORITY",
                   help="run the control thread of a serial or bus run under SCHED_FIFO at PRIORITY (1-99; 50 is "
                        "ros2_control's; 0: off), ahead of the machine's other work, so that work does not make its "
                        "ticks late; needs CAP_SYS_NICE or an rtprio limit (default: the scenario's backend.realtime, "
                        "else 0; docs/serial-protocol.md)")
    p.add_argument("--out", type=Path, help="run folder (default: runs/<scenario>-<backend>-<UTC time>)")
    p.add_argument("--gui", action="store_true",
                   help="open the PyBullet GUI (the twin backend only; needs a display)")
    p.add_argument("--accuracy", choices=["full", "fast"],
                   help="the twin's accuracy (default: the scenario's [timing] accuracy, else full). fast: a 2 ms "
                        "physics step with the servo's damping taken implicitly, resting blocks asleep; every "
                        "library verdict as full (docs/twin.md, Fast mode)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots and snapshot")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--junit", type=Path, metavar="FILE",
                   help="also write the expectations as JUnit XML test cases, for a CI test report; where the "
                        "scenario expects smooth = true, the gate's checks on the run's log too, one case "
                        "per check and segment")
    p.set_defaults(func=cmd_run)
