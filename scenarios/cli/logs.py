"""rig subcommands that work on logs: compare, plot, import, replay, validate, calibrate."""
from __future__ import annotations

import json
from pathlib import Path

from .common import (EXIT_FAIL, EXIT_OK, ParagraphFormatter, incomplete_note, log_files, read_run_log,
                     output_file, refuse_overwrite, tolerances)

_FMT = ParagraphFormatter


# ----------------------------------------------------------------------------- compare
def cmd_compare(args) -> int:
    from ..logs.compare import compare_logs
    from ..logs.plots import plot_compare

    (a, empty_a), (b, empty_b) = read_run_log(args.a), read_run_log(args.b)
    if empty_a or empty_b:
        print(f"rig compare: FAILED: {'; '.join(w for w in (empty_a, empty_b) if w)}")
        return EXIT_FAIL
    incomplete = [w for w in (incomplete_note("rig compare", x, args.accept_incomplete) for x in (a, b)) if w]
    res = compare_logs(a, b, max_latency=args.max_latency, tolerances=tolerances(args.tolerance),
                       kind=args.kind)
    out = Path(args.out) if args.out else b.path.parent
    out.mkdir(parents=True, exist_ok=True)
    res.to_json(out / "compare.json")
    plot = plot_compare(a, b, res, out / "compare.png")
    print(res.table())
    print(f"\nwritten: {out / 'compare.json'}, {plot}")
    if incomplete:
        print(f"rig compare: FAILED: {'; '.join(incomplete)}")
        return EXIT_FAIL
    return EXIT_OK if res.passed else EXIT_FAIL


# ----------------------------------------------------------------------------- plot
def cmd_plot(args) -> int:
    from ..logs.format import read_log
    from ..logs.plots import plot_cup_path, plot_run

    log = read_log(args.log)
    out = Path(args.out) if args.out else log.path.parent
    out.mkdir(parents=True, exist_ok=True)
    scene = None
    resolved = log.meta.get("scenario", {}).get("resolved", {})
    if isinstance(resolved.get("scene"), dict):
        scene = resolved["scene"]
    made = [plot_run(log, out / "joints.png"), plot_cup_path(log, out / "cup_path.png", scene=scene)]
    print("written: " + ", ".join(str(p) for p in made))
    return EXIT_OK


# ----------------------------------------------------------------------------- import
def cmd_import(args) -> int:
    from ..logs.importer import ColumnMap, import_log
    from ..logs.format import write_log_frame

    mapping = ColumnMap.from_file(args.map) if args.map else ColumnMap()
    for key, value in (("time", args.time_col), ("time_unit", args.time_unit),
                       ("units", "deg" if args.deg else "rad" if args.rad else None),
                       ("joints", _cols(args.joints)), ("commanded", _cols(args.commanded)),
                       ("velocities", _cols(args.velocities)), ("suction", args.suction_col),
                       ("state", args.state_col)):
        if value is not None:
            setattr(mapping, key, value)
    if Path(args.file).suffix == ".mcap":
        from ..logs.mcap_import import import_mcap

        def topic(v):
            return None if v.lower() == "none" else v

        df, report = import_mcap(args.file, topic=args.topic, joint_names=_cols(args.joints), sort=args.sort,
                                 drop_duplicates=args.drop_duplicates,
                                 commanded_topic=topic(args.commanded_topic), suction_topic=topic(args.suction_topic))
    else:
        df, report = import_log(args.file, mapping, drop_truncated=args.drop_truncated, sort=args.sort,
                                drop_duplicates=args.drop_duplicates)
    out = Path(args.out) if args.out else Path(args.file).with_suffix("").with_name(
        Path(args.file).stem + "_rig") / "log.csv"
    if out.suffix != ".csv":
        out = out / "log.csv"
    refuse_overwrite(log_files(out), [args.file] + ([args.map] if args.map else []))
    log = write_log_frame(df, out, {"import": report.to_dict(), "backend": {"kind": "hardware (imported)"}})
    print(report.text())
    print(f"written: {log.path}" + (f" (and {out.with_suffix('.parquet')})" if out.with_suffix(".parquet").exists()
                                    else ""))
    if not log.has("q_cmd_1"):
        print("note: no commanded angles in this log; a replay will drive the twin with the measured ones")
    return EXIT_OK


# ----------------------------------------------------------------------------- replay, calibrate
def _scene_of(arg):
    """A twin scene from a scenario (name or file) or a scene TOML file, or the lab layout."""
    if arg is None:
        return None
    from twin.scene import load_scene

    from ..schema import load_scenario

    p = Path(arg)
    if p.is_file():
        from ..tomlfile import TomlFile

        data = TomlFile(p).data
        if "scene" not in data and not any(k in data for k in ("task", "expect", "extends", "profile")):
            return load_scene(p)  # a bare scene file
    return load_scenario(arg).scene()


def cmd_replay(args) -> int:
    from ..logs.format import read_log
    from ..logs.replay import replay

    log = read_log(args.log)
    out = Path(args.out) if args.out else log.path.parent / "replay"
    refuse_overwrite(log_files(out / "log.csv") + [out / "replay.json"], log_files(log.path))
    res = replay(log, profile=args.profile, scene=_scene_of(args.scene), out=out, progress=not args.quiet,
                 tolerances=tolerances(args.tolerance), check_limits=args.check_limits)
    for note in res.source.notes:
        print(f"note: {note}")
    if res.breaches:
        print(f"the replayed trajectory breaks {len(res.breaches)} of the lab's joint limit(s) (replayed anyway; "
              "--check-limits refuses such a log):")
        for v in res.breaches[:10]:
            print(f"  {v}")
        if len(res.breaches) > 10:
            print(f"  ... and {len(res.breaches) - 10} more (replay.json lists them all)")
    if res.fault:
        print(f"the twin stopped on a fault: {res.fault}")
    print(res.compare.table())
    print("\nwritten: " + ", ".join(str(p) for p in res.files.values()))
    return EXIT_OK if res.compare.passed and not res.fault else EXIT_FAIL


def cmd_calibrate(args) -> int:
    from ..logs.calibrate import calibrate, write_profile
    from ..logs.calibrate_plot import plot_calibration
    from ..logs.format import read_log, resolve_log_path

    log = read_log(args.log)
    for other in args.validate or ():  # named now, not after the fit
        resolve_log_path(other)
    out = Path(args.out) if args.out else log.path.parent / "fitted.toml"
    refuse_overwrite([out, out.with_suffix(".json"), out.with_suffix(".png")], log_files(log.path))
    scene = _scene_of(args.scene)
    res = calibrate(log, args.params, profile=args.profile, scene=scene, workers=args.workers,
                    max_replays=args.max_replays, time_limit=args.time_limit, progress=not args.quiet,
                    explained_within=args.explained_within, resolution_mm=args.resolution_mm,
                    holdout=args.holdout)
    print(res.table())
    write_profile(res.profile, out, header=f"fitted by rig calibrate to {log.path}\n"
                                           f"{res.replays} replays; suction-point RMS {res.cup_rms_before_mm:.2f} -> "
                                           f"{res.cup_rms_after_mm:.2f} mm"
                                           + ("" if res.explained else "\nNOT explained by the model: check the "
                                              "report before using these values"))
    for p, v in zip(res.params, res.fitted):
        if p.section == "scene":
            print(f"\nnote: {p.name} {v:.4g} kg is the scene's block_mass, not a profile field: put it in a "
                  f"scenario's [scene] (block_mass = {v:.4g})")
            from twin.scene import SceneDescription

            scene = (scene or SceneDescription()).replace(block_mass=float(v))  # what --validate predicts with
    (out.with_suffix(".json")).write_text(json.dumps(res.to_dict(), indent=2))
    plot = plot_calibration(res, out.with_suffix(".png"))
    print(f"\nwritten: {out} (use it in a scenario: profile = \"{out}\"), {out.with_suffix('.json')}, {plot}")
    if args.validate:
        from ..logs.validate import validate

        print(f"\nvalidation of {out} on logs it was not fitted on:")
        folder = out.with_name(out.stem + "_validate")
        results = validate(out, args.validate, scene=scene, out=folder,
                           within=args.explained_within, resolution_mm=args.resolution_mm)
        code = _report_predictions(results, folder)
        if code != EXIT_OK:
            return code
    if args.holdout and res.holdout is None:
        print(f"\nrig calibrate: FAILED: no cross-validation verdict for --holdout {args.holdout}: the budget was "
              "spent before the fitted twin could predict the held-out part (raise --max-replays or --time-limit)")
        return EXIT_FAIL
    if res.holdout is not None and res.holdout["overfit"]:
        print(f"\nrig calibrate: FAILED: the fitted twin does not predict the held-out part ({res.holdout['what']})")
        return EXIT_FAIL
    return EXIT_OK


def _cols(text):
    return [c.strip() for c in text.split(",")] if text else None


# ----------------------------------------------------------------------------- registration
def add_compare(sub) -> None:
    p = sub.add_parser("compare", help="compare two logs: latency, joint and cup errors, per state, events",
                       formatter_class=_FMT, description=(
                           "Align two logs in time (a constant latency estimated by cross-correlating joint "
                           "velocities), resample onto one time base, and report per-joint RMS/max error, "
                           "suction-point RMS/max in mm, the same per state, and event timing differences. "
                           "Writes compare.json and compare.png (into --out, or B's folder). Exit 1 when a "
                           "tolerance is exceeded.\n\ntolerance keys: joint_rms_deg, joint_max_deg, cup_rms_mm, "
                           "cup_max_mm, segment_joint_rms_deg, segment_cup_rms_mm, latency_s, event_ms, "
                           "missing_events"))
    p.add_argument("a", metavar="A", help="reference log (file or run folder)")
    p.add_argument("b", metavar="B", help="log to compare against A")
    p.add_argument("--tolerance", action="append", metavar="KEY=VALUE", help="a bound; repeat for several")
    p.add_argument("--max-latency", type=float, default=0.5, metavar="S", help="latency search window (s)")
    p.add_argument("--kind", choices=["q", "q_cmd"], default="q", help="compare measured (q) or commanded joints")
    p.add_argument("--out", type=Path, help="folder for compare.json and compare.png")
    p.add_argument("--accept-incomplete", action="store_true",
                   help="compare logs that are not whole runs (a fault, a killed run) without failing for it")
    p.set_defaults(func=cmd_compare)


def add_plot(sub) -> None:
    p = sub.add_parser("plot", help="redraw the plots of any log", formatter_class=_FMT,
                       description="Joint angles and velocities (A=>B shaded) and the suction-point path from "
                                   "above and from the side, as PNG files.")
    p.add_argument("log", help="log file or run folder")
    p.add_argument("--out", type=Path, help="folder for the PNGs (default: the log's folder)")
    p.set_defaults(func=cmd_plot)


def add_import(sub) -> None:
    p = sub.add_parser("import", help="turn a hardware log (CSV, any columns) into the rig's log format",
                       formatter_class=_FMT, description=(
                           "Read a CSV of time plus six joint angles (and optionally commanded angles, "
                           "velocities, suction, state) through a column mapping or a recognised layout, "
                           "check it, and write it in the rig's log format. What was assumed is printed. "
                           "NaN values, rows out of order, duplicate timestamps, a truncated last row, a wrong "
                           "joint count or values beyond the joint limits fail the import with row and column; "
                           "--sort, --drop-duplicates and --drop-truncated repair three of them. Gaps are kept "
                           "and reported.\n\nmapping file (TOML): time, time_unit (s|ms|us|ns|datetime), units "
                           "(deg|rad), joints = [six names], commanded, velocities, suction, state, delimiter"))
    p.add_argument("file", help="the hardware log (CSV), or an MCAP file with a sensor_msgs/JointState topic")
    p.add_argument("--topic", default="/joint_states",
                   help="MCAP: the sensor_msgs/JointState topic (default: %(default)s); --joints then names the "
                        "six joints in the messages (default joint1..joint6)")
    p.add_argument("--commanded-topic", default="auto", metavar="TOPIC",
                   help="MCAP: a sensor_msgs/JointState topic of the commanded joints, same names (default: "
                        "/joint_commands where the file has it; 'none' to skip): rig replay then drives the "
                        "twin with the commands")
    p.add_argument("--suction-topic", default="auto", metavar="TOPIC",
                   help="MCAP: a std_msgs/Bool topic of the suction state (default: /suction_cmd, else "
                        "/suction, where the file has one; 'none' to skip)")
    p.add_argument("--map", type=Path, help="mapping file (TOML)")
    p.add_argument("--time-col", help="time column")
    p.add_argument("--time-unit", choices=["s", "ms", "us", "ns", "datetime"])
    p.add_argument("--joints", help="six measured-angle columns, comma-separated")
    p.add_argument("--commanded", help="six commanded-angle columns, comma-separated")
    p.add_argument("--velocities", help="six joint-velocity columns, comma-separated")
    p.add_argument("--suction-col", help="suction column (0/1, true/false, on/off)")
    p.add_argument("--state-col", help="state label column")
    units = p.add_mutually_exclusive_group()
    units.add_argument("--deg", action="store_true", help="angles are in degrees")
    units.add_argument("--rad", action="store_true", help="angles are in radians")
    p.add_argument("--sort", action="store_true", help="repair: sort rows by time")
    p.add_argument("--drop-duplicates", action="store_true", help="repair: keep the first row of each timestamp")
    p.add_argument("--drop-truncated", action="store_true", help="repair: drop a truncated last row")
    p.add_argument("--out", type=Path, help="output log path or folder (default: <file>_rig/log.csv)")
    p.set_defaults(func=cmd_import)


def add_replay(sub) -> None:
    p = sub.add_parser("replay", help="drive the twin with a log's commands and compare what each did",
                       formatter_class=_FMT, description=(
                           "Drive the twin with the log's commanded trajectory at the log's own timing (its "
                           "median period, whole physics steps); without commands, with the measured joints, "
                           "and it says so. Suction follows the log. Then compare the twin's measured motion "
                           "with the log's, per joint, at the suction point and per state, and write the twin's "
                           "log, compare.json, compare.png and replay.json. Exit 1 when a --tolerance is "
                           "exceeded (see rig compare --help for the keys).\n\n"
                           "Measured joints are smoothed first (a centred cubic Savitzky-Golay filter over "
                           "0.15 s: no lag). The lab's joint limits are checked on the replayed trajectory and "
                           "what it breaks is listed, not refused: what the hardware did is a fact. "
                           "--check-limits refuses such a log (exit 1) as rig run refuses a plan that breaks a limit."))
    p.add_argument("log", help="log file or run folder (rig import turns a foreign CSV into one)")
    p.add_argument("--profile", default="nominal", help="twin profile: a shipped name or a profile file")
    p.add_argument("--scene", help="scene: a scenario (name or file) whose [scene] to use, or a scene file")
    p.add_argument("--tolerance", action="append", metavar="KEY=VALUE",
                   help="fail (exit 1) past this, e.g. cup_rms_mm=1; repeatable (keys: rig compare --help)")
    p.add_argument("--out", type=Path, help="folder for the replay (default: <log folder>/replay)")
    p.add_argument("--check-limits", action="store_true",
                   help="refuse (exit 1) a log whose trajectory breaks the lab's joint limits, before anything moves")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_replay)


def add_calibrate(sub) -> None:
    from ..logs.calibrate_verdict import EXPLAINED_WITHIN, RESOLUTION_MM

    p = sub.add_parser("calibrate", help="fit twin profile parameters so that a replay matches the log",
                       formatter_class=_FMT, description=(
                           "Fit twin parameters by replaying the log (scipy.optimize.least_squares on the "
                           "suction point, from the measured joints, every tick). Reports the fitted values with "
                           "their standard errors, the suction-point RMS before and after, flags parameters the "
                           "log cannot pin down, "
                           "and writes a profile file a scenario can use (profile = \"fitted.toml\").\n\n"
                           "parameters: kpJ kdJ tau_maxJ coulombJ viscousJ (J = 1..6; without J every joint), "
                           "offset_x offset_y offset_z (mm), latency (s, whole ticks).\n\n"
                           "parameters also: deadband_degJ, massL (link L's mass, kg), payload (the carried "
                           "block's mass, kg: the scene's block_mass).\n\n"
                           "First a grid stage (each joint's motor strength: its kp, kd and tau_max in the fit "
                           "scaled together; then stiffness, damping, masses one at a time; a tenth to ten times "
                           "their start), then the local fit. Torque limits are tried on a grid of fractions of "
                           "the torque the log asks of their joint, then fitted with the rest if the log reaches "
                           "them; a limit the log never reaches is reported as 'not reached: at least ...', "
                           "never as a value. The search stops where a point fits the suction point to within "
                           "1.1x the log's noise floor (a note says so): what is left is the log's noise.\n\n"
                           "The log's noise floor is estimated from the high-frequency part of its measured "
                           "joints. If the fitted suction-point RMS is over --explained-within times it, the "
                           "report says the model does not explain the log, marks no parameter identifiable and "
                           "names the fields most likely missing.\n\n"
                           "--holdout SPEC cross-validates: the ticks SPEC names are left out of the fit and "
                           "predicted by the fitted twin; the report gives the suction-point RMS on both parts, "
                           "calls a held-out error over 2x the fitted part's (and over the verdict's bar) "
                           "over-fitting, names the parameters the held-out part would move most, and exits 1. "
                           "SPEC: last:F or first:F (a fraction of the duration), time:A-B (s from the log's "
                           "start), block:N, segment:LABEL (the log's segment column, e.g. A=>B); the picture "
                           "shades the held-out ticks.\n\n"
                           "--max-replays and --time-limit cap the whole job (grid, fit, probes); the result is "
                           "the best point found. benchmarks/bench_calibrate.py measures the time a 60 s log "
                           "takes. See docs/calibration.md for what a log must show to pin each parameter "
                           "down."))
    p.add_argument("log", help="log file or run folder with measured (and ideally commanded) joints")
    p.add_argument("--params", default="kp2,kp3,tau_max2,tau_max3,offset_z,latency",
                   help="comma-separated parameters to fit (default: %(default)s)")
    p.add_argument("--profile", default="nominal", help="profile to start from (default: %(default)s)")
    p.add_argument("--scene", help="scene: a scenario (name or file) whose [scene] to use, or a scene file")
    p.add_argument("--workers", type=int, default=2,
                   help="replays run in parallel (grid, Jacobian, probes; default: %(default)s)")
    p.add_argument("--max-replays", type=int, default=150,
                   help="replay budget for the whole job (grid, fit, probes): never exceeded; what it cannot pay for "
                        "is skipped and said so (default: %(default)s)")
    p.add_argument("--time-limit", type=float, metavar="S",
                   help="wall-time budget for the whole job (s): a batch of replays that would pass it is not "
                        "started (default: none)")
    p.add_argument("--explained-within", type=float, default=EXPLAINED_WITHIN, metavar="X",
                   help="the fit explains the log if its suction-point RMS is within X times the log's noise "
                        "floor (default: %(default)s)")
    p.add_argument("--resolution-mm", type=float, default=RESOLUTION_MM, metavar="MM",
                   help="the smallest noise floor the verdict uses: a noise-free log is held to this "
                        "(default: %(default)s mm)")
    p.add_argument("--out", type=Path, help="profile file to write (default: <log folder>/fitted.toml)")
    p.add_argument("--holdout", metavar="SPEC",
                   help="cross-validate: leave these ticks out of the fit and report how well the fitted twin "
                        "predicts them (last:0.3, first:0.3, time:5-12, block:2, segment:A=>B); exit 1 when it "
                        "over-fits")
    p.add_argument("--validate", action="append", metavar="OTHER_LOG",
                   help="then predict this log (not fitted on) with the written profile, as rig validate does "
                        "(within --explained-within of its noise floor); repeatable. Exit 1 if one is not "
                        "predicted")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_calibrate)


def cmd_validate(args) -> int:
    from ..logs.validate import validate

    output_file(args.junit, "--junit")
    out = Path(args.out) if args.out else Path(args.logs[0]).parent / "validate"
    results = validate(args.profile, args.logs, scene=_scene_of(args.scene), out=out,
                       tolerances=tolerances(args.tolerance), within=args.within, progress=not args.quiet)
    return _report_predictions(results, out, args.junit)


def _report_predictions(results, out: Path, junit=None) -> int:
    for r in results:
        print(r.table())
        print()
    if junit:
        print(f"JUnit report: {write_validation_junit(results, junit)}")
    print(f"written: {out / 'validate.json'}, {out / 'validate.png'}")
    return EXIT_OK if all(r.passed for r in results) else EXIT_FAIL


def write_validation_junit(results, path) -> Path:
    """JUnit XML of a validation: one test case per log (a failure where it is not predicted)."""
    import xml.etree.ElementTree as ET

    from ..files import atomic_write

    bad = sum(not r.passed for r in results)
    suite = ET.Element("testsuite", name="rig validate", tests=str(len(results)), failures=str(bad), errors="0",
                       skipped="0")
    for r in results:
        case = ET.SubElement(suite, "testcase", classname=f"rig.validate.{r.profile}", name=r.log, time="0")
        if not r.passed:
            ET.SubElement(case, "failure", type="prediction",
                          message="; ".join(r.failures + ([f"fault: {r.fault}"] if r.fault else [])))
        ET.SubElement(case, "system-out").text = r.table()
    root = ET.Element("testsuites", name="rig validate", tests=str(len(results)), failures=str(bad))
    root.append(suite)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n")


def add_validate(sub) -> None:
    from ..logs.calibrate_verdict import EXPLAINED_WITHIN
    from ..logs.validate import TOLERANCES

    p = sub.add_parser("validate", help="does a profile predict logs it was not fitted on?", formatter_class=_FMT,
                       description=(
                           "Replay each log on the twin with the profile and measure the prediction against the "
                           "log's measured motion (no time alignment: a wrong latency is a prediction error): "
                           "the suction point's RMS error, per joint and per segment, against the log's own "
                           "noise floor (the estimate rig calibrate uses), and the joint predicted worst. A "
                           "twin that predicts the arm leaves about 1x its floor.\n\n"
                           "Exit 1 if a log is not predicted: over --within times its noise floor, or past a "
                           "--tolerance (keys: " + ", ".join(TOLERANCES) + "). Writes validate.json, "
                           "validate.png (the error over time, segments shaded) and each replay."))
    p.add_argument("profile", help="twin profile: a shipped name or a profile file (rig calibrate writes one)")
    p.add_argument("logs", nargs="+", metavar="LOG", help="log files or run folders (rig import makes them)")
    p.add_argument("--within", type=float, default=EXPLAINED_WITHIN, metavar="X",
                   help="fail a log whose suction-point error is over X times its noise floor (never below "
                        "--resolution-mm of rig calibrate, 0.02 mm); default %(default)g, the bar rig calibrate "
                        "holds a fit to")
    p.add_argument("--tolerance", action="append", metavar="KEY=VALUE",
                   help="fail past this, e.g. cup_rms_mm=1; repeatable")
    p.add_argument("--scene", help="scene: a scenario (name or file) whose [scene] to use, or a scene file")
    p.add_argument("--out", type=Path, help="folder for the replays and the report (default: <first log's "
                                            "folder>/validate)")
    p.add_argument("--junit", type=Path, metavar="FILE", help="also write one JUnit test case per log")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_validate)


def register(sub) -> None:
    """Add compare, plot, import, replay, calibrate and validate to the ``rig`` subparsers."""
    for add in (add_compare, add_plot, add_import, add_replay, add_calibrate, add_validate):
        add(sub)
