"""Issue 14's repros: every hostile input gets one ``rig:`` line and exit 1 or 2, never a traceback;
sizes are bounded before anything is allocated (a run folder belonging to one run: test_run_folder.py).

Each test runs ``scenarios.cli.main.main()`` in this process (the command a
user types, without a subprocess) unless it needs two processes or a kill.
"""
import json
from pathlib import Path

import pytest
from xml.etree import ElementTree

from helpers import SEED, assert_one_line, rig_main, scenario

# ----------------------------------------------------------------------------- bugs 1-4: sizes and types
@pytest.mark.parametrize("body, words", [
    ("[task.durations]\nline = 1e-9\n", ["task.durations.line", "0.02", "s.toml:3"]),         # bug 1
    ("[task]\nleg_time = 1e-9\n", ["task.leg_time", "0.02", "s.toml:3"]),                   # bug 1
    ("[task.durations]\nto_q0 = 1e9\n", ["task.durations.to_q0", "600"]),                   # bug 2
    ("[task]\nline_samples = 100000000000\n", ["task.line_samples", "100000"]),             # bug 3
    ("[scene]\nblocks = \"two\"\n", ["scene.blocks", "'two'", "s.toml:3"]),                # bug 4
    ("[timing]\ncontrol_period = 100.0\n", ["timing.control_period", "0.1"]),
    ("[timing]\ncontrol_period = 0.001\nphysics_step = 0.00001\n", ["timing.physics_step", "0.0001"]),
])
def test_hostile_sizes_and_types_are_bad_input_naming_key_and_bound(tmp_path, capsys, body, words):
    code, _, err = rig_main(capsys, "plan", scenario(tmp_path, body))
    assert code == 2
    assert_one_line(err, *words)


def test_a_plan_of_too_many_ticks_is_refused_before_it_is_sampled(tmp_path, capsys):
    body = "[timing]\ncontrol_period = 0.001\nphysics_step = 0.001\n[task.durations]\n" + \
        "".join(f"{k} = 500\n" for k in ("to_start", "grip", "to_a", "line", "to_end", "release", "to_q0"))
    code, _, err = rig_main(capsys, "plan", scenario(tmp_path, body))
    assert code == 2
    assert_one_line(err, "task.durations", "2000000 ticks")


def test_a_segment_shorter_than_a_tick_is_refused_naming_it(tmp_path, capsys):
    # to_a 1.005 s with its 1 s vertical leg leaves 5 ms for the rest of the arrow: less than a 10 ms tick
    code, _, err = rig_main(capsys, "plan", scenario(tmp_path, "[task.durations]\nto_a = 1.005\n"))
    assert code == 2
    assert_one_line(err, "s.toml:3", "task.durations.to_a", "segment", "lift->A", "control period")


def test_plan_messages_carry_no_numpy_reprs(tmp_path, capsys):
    code, _, err = rig_main(capsys, "plan", scenario(tmp_path, "[task]\nq0_deg = [400, 0, 0, 0, 0, 0]\n"))
    assert code == 2
    line = assert_one_line(err, "task.q0_deg", "joint 1", "400.0 deg", "s.toml:3")
    assert "np.float64" not in line
    code, _, err = rig_main(capsys, "plan", scenario(tmp_path, "[task]\nlift_height = 10.0\n"))
    assert code == 2
    line = assert_one_line(err, "s.toml:3", "task.lift_height", "out of reach")
    assert "np.float64" not in line
    # an unreachable pick where the scene puts the block: the scene's line
    code, _, err = rig_main(capsys, "plan", scenario(tmp_path, "[scene]\nblocks = [[2.0, 0.0], [0.4, -0.12]]\n"))
    assert code == 2
    assert_one_line(err, "s.toml:3", "scene.blocks", "waypoint 'start'", "out of reach")


def test_junit_and_expectation_lines_carry_plain_numbers(tmp_path, capsys):
    """The twin's carried sag is a numpy scalar: the JUnit report said 'actual np.float64(1.93...)' in the failure
    message and in every case's output (found by a hostile test)."""
    p = scenario(tmp_path, '[expect]\nsag_carried_mm_block2 = "< 0.5"\nsag_carried_mm_max = "< 50"\n'
                           'block_strike_ticks_block2 = "== 0"\n')
    junit = tmp_path / "junit.xml"
    code, out, err = rig_main(capsys, "run", p, "--out", tmp_path / "r", "--no-plots", "--quiet", "--junit", junit)
    assert code == 1, err  # the sag bound fails
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    sag = {e["metric"]: e["actual"] for e in summary["expectations"]}
    assert isinstance(sag["sag_carried_mm_block2"], float) and sag["sag_carried_mm_block2"] > 0.5
    text = junit.read_text(encoding="utf-8")
    assert "np." not in text and "float64" not in text, text
    cases = {c.get("name"): c for c in ElementTree.fromstring(text.encode()).iter("testcase")}
    failed, actual = cases["sag_carried_mm_block2 < 0.5"], sag["sag_carried_mm_block2"]
    assert failed.find("failure").get("message") == f"sag_carried_mm_block2 < 0.5: actual {actual!r}"
    assert failed.find("system-out").text == f"actual {actual!r}"
    assert cases["sag_carried_mm_max < 50"].find("system-out").text == f"actual {sag['sag_carried_mm_max']!r}"
    assert cases["block_strike_ticks_block2 == 0"].find("system-out").text == "actual 0.0"
    assert f"actual {actual:.3f}" in out and "np." not in out


def test_log_messages_carry_plain_numbers_and_no_overflow_warnings(tmp_path, capsys, recwarn):
    """A log's bad time or value read "time np.float64(0.01) s", "value np.float64(inf)"; angles near the
    float limit printed numpy's overflow RuntimeWarnings from rig check, compare and plot, and rig import
    showed the angle with 300 digits (found by a hostile test)."""
    head = "t,q_1,q_2,q_3,q_4,q_5,q_6\n"
    cases = {"dup.csv": (head + "0.0,0,0,0,0,0,0\n0.01,0,0,0,0,0,0\n0.01,0,0,0,0,0,0\n",
                         ["row 2 (line 4), column 't': time 0.01 s does not increase (previous row has 0.01 s)"]),
             "inf.csv": (head + "0.0,0,0,0,0,0,0\n0.01,0,0,0,0,inf,0\n",
                         ["row 1 (line 3), column 'q_5': value inf is not a finite number"]),
             "huge.csv": (head + "".join(f"{k * 0.01:.2f},{(-1) ** k * 1e308},0,0,0,0,0\n" for k in range(50)),
                          ["row 0 (line 2), column 'q_1': 1e+308 rad is no joint angle", "a wrong column or unit?"])}
    for name, (text, words) in cases.items():
        (tmp_path / name).write_text(text)
        for argv in (["check", tmp_path / name], ["compare", tmp_path / name, tmp_path / name],
                     ["plot", tmp_path / name, "--out", tmp_path / "p"]):
            code, _, err = rig_main(capsys, *argv)
            assert code == 2, (argv, err)
            assert "np." not in assert_one_line(err, *words)
    hw = tmp_path / "hw.csv"
    hw.write_text("time,j1,j2,j3,j4,j5,j6,pump\n" + "".join(f"{k * 0.01:.2f},{(-1) ** k * 1e308},0,0,0,0,0,"
                                                            f"{2 if k == 5 else 0}\n" for k in range(50)))
    code, _, err = rig_main(capsys, "import", hw, "--out", tmp_path / "i")
    assert code == 2
    assert_one_line(err, "column 'j1': joint1 = 1e+308 deg is beyond its limit [-200, 200] deg")
    hw.write_text(hw.read_text().replace("e+308", "e-3"))
    code, _, err = rig_main(capsys, "import", hw, "--out", tmp_path / "i")
    assert code == 2
    assert "np." not in assert_one_line(err, "column 'pump': suction value 2; expected 0/1")
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)], [str(w.message) for w in recwarn]


# ----------------------------------------------------------------------------- scenario files
def test_extends_of_a_missing_parent_names_the_file_and_line(tmp_path, capsys):
    p = tmp_path / "child.toml"
    p.write_text('name = "c"\nextends = "no_such_parent.toml"\n', encoding="utf-8")
    code, _, err = rig_main(capsys, "plan", p)
    assert code == 2
    assert_one_line(err, "child.toml:2", "extends", "no_such_parent.toml")


def test_an_empty_scenario_file_is_bad_input_not_the_default_task(tmp_path, capsys):
    p = tmp_path / "empty.toml"
    p.write_bytes(b"")
    code, _, err = rig_main(capsys, "run", p, "--backend", "kinematic", "--out", tmp_path / "r")
    assert code == 2
    assert_one_line(err, "empty.toml", "empty")
    assert not (tmp_path / "r").exists()


def test_a_byte_order_mark_is_named(tmp_path, capsys):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + SEED.encode())
    code, _, err = rig_main(capsys, "plan", p)
    assert code == 2
    assert_one_line(err, "bom.toml:1", "byte order mark")


def test_a_folder_where_a_file_is_expected_is_named_a_folder(tmp_path, capsys):
    """A folder given as a scenario, sweep, parent, base, profile or column map said "no such file" (or
    "cannot read: Is a directory"; found by a hostile test)."""
    folder = tmp_path / "d.toml"
    folder.mkdir()
    csv = tmp_path / "hw.csv"
    csv.write_text("time,j1,j2,j3,j4,j5,j6\n" + "".join(f"{k * 0.01:.2f},0,0,0,0,0,0\n" for k in range(50)))
    child = scenario(tmp_path, "", name="child.toml")
    child.write_text(f'extends = "{folder}"\n')
    prof = scenario(tmp_path, f'profile = "{folder}"\n', name="prof.toml")
    sweep = tmp_path / "sw.toml"
    sweep.write_text(f'base = "{folder}"\n[grid]\n"scene.block_mass" = [0.1]\n')
    for argv, words in ((["plan", folder], [f"{folder}: is a folder, not a scenario file"]),
                        (["run", folder, "--backend", "kinematic", "--out", tmp_path / "r"],
                         [f"{folder}: is a folder, not a scenario file"]),
                        (["check", folder], [f"{folder}: is a folder, not a scenario file"]),
                        (["sweep", folder, "--dry-run"], [f"{folder}: is a folder, not a sweep file"]),
                        (["sweep", sweep, "--dry-run"], ["sw.toml:1: base", "is a folder, not a scenario file"]),
                        (["plan", child], ["child.toml:1: extends", "is a folder, not a scenario file"]),
                        (["plan", prof], ["prof.toml:2: profile", "is a folder, not a profile file"]),
                        (["import", csv, "--map", folder, "--out", tmp_path / "i"],
                         [f"mapping {folder}: is a folder, not a mapping file"])):
        code, _, err = rig_main(capsys, *argv)
        assert code == 2, (argv, err)
        assert "no such" not in assert_one_line(err, *words), argv
    assert not (tmp_path / "r").exists() and not (tmp_path / "i").exists()


# ----------------------------------------------------------------------------- one meaning of a broken limit
def test_a_broken_limit_exits_1_in_plan_check_and_run(tmp_path, capsys):
    p = scenario(tmp_path, "[task.durations]\nline = 0.3\n")
    assert rig_main(capsys, "plan", p)[0] == 1
    assert rig_main(capsys, "check", p)[0] == 1
    code, _, err = rig_main(capsys, "run", p, "--backend", "kinematic", "--out", tmp_path / "r", "--quiet")
    assert code == 1
    assert_one_line(err, "limit broken")


# ----------------------------------------------------------------------------- import (bugs 5-7)
def test_import_of_a_csv_with_a_header_and_no_rows(tmp_path, capsys):  # bug 5
    f = tmp_path / "h.csv"
    f.write_text("t,q1,q2,q3,q4,q5,q6\n")
    code, _, err = rig_main(capsys, "import", f)
    assert code == 2
    assert_one_line(err, "h.csv", "no data rows")


def test_import_names_the_file_line_past_blank_lines(tmp_path, capsys):  # bug 6
    lines = ["t,q1,q2,q3,q4,q5,q6"] + [f"{i * 0.01:.2f},0,0,0,0,0,0" for i in range(105)]
    lines.insert(10, "")
    lines.insert(20, "")
    lines[102] = lines[102].replace(",0,0,0,0,0,0", ",nan,0,0,0,0,0")  # file line 103
    f = tmp_path / "n.csv"
    f.write_text("\n".join(lines) + "\n")
    code, _, err = rig_main(capsys, "import", f, "--out", tmp_path / "o")
    assert code == 2
    assert_one_line(err, "row 99 (line 103)", "'q1'")


@pytest.mark.parametrize("value", ["5", '";;"', '""'])
def test_import_delimiter_of_the_wrong_type_or_length(tmp_path, capsys, value):  # bug 7
    m = tmp_path / "m.toml"
    m.write_text(f"delimiter = {value}\n")
    f = tmp_path / "x.csv"
    f.write_text("t,q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0,0\n")
    code, _, err = rig_main(capsys, "import", f, "--map", m)
    assert code == 2
    assert_one_line(err, "m.toml", "delimiter", "one character")


# ----------------------------------------------------------------------------- a bug is a bug: exit 3
def test_an_unexpected_exception_prints_its_traceback_and_exits_3(capsys, monkeypatch):
    import argparse
    import importlib

    cli_main = importlib.import_module("scenarios.cli.main")  # the module (the package exports its main())

    def broken(args):
        raise ZeroDivisionError("a bug")

    real = cli_main.build_parser

    def parser_with_a_bug():  # `rig list` made to raise what no code of the rig raises on purpose
        ap = real()
        sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
        sub.choices["list"].set_defaults(func=broken)
        return ap

    monkeypatch.setattr(cli_main, "build_parser", parser_with_a_bug)
    code, _, err = rig_main(capsys, "list")
    assert code == 3
    assert "Traceback" in err and "ZeroDivisionError: a bug" in err and "bug of the rig" in err


def test_debug_adds_the_traceback_to_an_error(tmp_path, capsys):
    p = scenario(tmp_path, "[task]\nline_samples = 100000000000\n")
    code, _, err = rig_main(capsys, "--debug", "plan", p)
    assert code == 2 and "Traceback" in err and err.strip().splitlines()[-1].startswith("rig: error:")


# ----------------------------------------------------------------------------- --gui without a display
@pytest.mark.parametrize("display, words", [("", "DISPLAY is not set"), (":77", "/tmp/.X11-unix/X77")])
def test_gui_without_a_display_is_one_line_not_a_process_exit(tmp_path, capsys, monkeypatch, display, words):
    if Path("/tmp/.X11-unix/X77").exists():
        pytest.skip("this machine has an X server on :77")
    monkeypatch.setenv("DISPLAY", display)
    code, _, err = rig_main(capsys, "run", "--gui", "--out", tmp_path / "g", "--quiet")
    assert code == 2  # this process is still here to say so
    assert_one_line(err, "needs a display", words, "--gui")
    assert not (tmp_path / "g").exists()


def test_gui_with_a_backend_that_has_none_is_refused_naming_both(tmp_path, capsys):
    """--gui with --backend kinematic ran headless without a word (found by a hostile test)."""
    code, _, err = rig_main(capsys, "run", "--backend", "kinematic", "--gui", "--out", tmp_path / "g", "--quiet")
    assert code == 2
    assert_one_line(err, "--gui opens the twin's PyBullet window", "--backend kinematic has none", "drop --gui")
    p = scenario(tmp_path, '[backend]\nkind = "kinematic"\n')
    code, _, err = rig_main(capsys, "run", p, "--gui", "--out", tmp_path / "g", "--quiet")
    assert code == 2
    assert_one_line(err, "--gui", f"the scenario's backend 'kinematic' ({p}: backend.kind)")
    assert not (tmp_path / "g").exists()


def test_a_scenario_gui_on_a_backend_that_has_none_is_refused_naming_the_file_and_key(tmp_path, capsys):
    """[backend] gui = true with kind kinematic, or with --backend kinematic / --sdk, ran headless without a
    word: only the --gui flag was refused (found by a hostile test)."""
    from scenarios.errors import ScenarioFileError
    from scenarios.schema import load_scenario

    p = scenario(tmp_path, '[backend]\nkind = "kinematic"\ngui = true\n')
    for cmd in (["run", p, "--out", tmp_path / "g", "--quiet"], ["plan", p]):  # the file contradicts itself
        code, _, err = rig_main(capsys, *cmd)
        assert code == 2, cmd
        assert_one_line(err, f"{p}:4: backend.gui: gui = true opens the twin's PyBullet window",
                        "kind 'kinematic' has none", 'set kind = "twin", or drop gui')
    parent = scenario(tmp_path, '[backend]\nkind = "kinematic"\n', name="parent.toml")
    child = tmp_path / "child.toml"
    child.write_text('extends = "parent.toml"\n[backend]\ngui = true\n', encoding="utf-8")
    with pytest.raises(ScenarioFileError) as ei:
        load_scenario(child)
    assert (ei.value.path, ei.value.key, ei.value.line) == (child, "backend.gui", 3)
    assert f"kind 'kinematic' ({parent}: backend.kind) has none" in str(ei.value)
    # a sweep's backend override is the sweep's, not the file's: the base still loads
    assert load_scenario(scenario(tmp_path, "[backend]\ngui = true\n", name="t.toml"),
                         overrides={"backend": {"kind": "kinematic"}}).backend["kind"] == "kinematic"

    twin_gui = scenario(tmp_path, "[backend]\ngui = true\n", name="twin_gui.toml")
    for flags, given in ((["--backend", "kinematic"], "--backend kinematic"),
                         (["--sdk", "lab_sdk:connect"], "--sdk lab_sdk:connect (the vendor backend)")):
        code, _, err = rig_main(capsys, "run", twin_gui, *flags, "--out", tmp_path / "g", "--quiet")
        assert code == 2, flags
        assert_one_line(err, f"{twin_gui}:3: backend.gui: gui = true opens the twin's PyBullet window",
                        f"and {given} has none", "set gui = false")
    assert not (tmp_path / "g").exists()


def test_the_gui_on_a_backend_that_has_none_is_refused_by_the_api_and_in_a_sweep(tmp_path, capsys):
    """run_scenario dropped gui on a non-twin backend without a word (rig run refuses it with its flags),
    and a sweep of a scenario with gui = true opened a window in every worker, or with no display failed
    every run (found by a hostile test)."""
    from scenarios.errors import ScenarioError
    from scenarios.runner import run_scenario
    from scenarios.schema import load_scenario
    from scenarios.sweep import SweepFileError, load_sweep

    twin_gui = scenario(tmp_path, "[backend]\ngui = true\n", name="twin_gui.toml")
    with pytest.raises(ScenarioError, match=rf"{twin_gui}: backend.gui = true opens the twin's PyBullet window, "
                                            r"and backend 'kinematic' has none"):
        run_scenario(load_scenario(twin_gui), backend="kinematic", out=tmp_path / "a", progress=False)
    with pytest.raises(ScenarioError, match=r"gui=True opens the twin's PyBullet window, and backend "
                                            r"'kinematic' has none"):
        run_scenario(load_scenario(scenario(tmp_path, "")), backend="kinematic", gui=True, out=tmp_path / "b",
                     progress=False)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    sweep = tmp_path / "sw.toml"
    sweep.write_text(f'base = "{twin_gui}"\nbackend = "kinematic"\n[grid]\n"task.lift_height" = [0.05, 0.06]\n')
    with pytest.raises(SweepFileError, match=r"base: .*sets backend.gui = true: a sweep's runs are headless"):
        load_sweep(sweep)
    code, _, err = rig_main(capsys, "sweep", sweep, "--dry-run")
    assert code == 2
    assert_one_line(err, "sets backend.gui = true: a sweep's runs are headless")


def test_no_command_overwrites_the_log_it_reads(tmp_path):
    """`--out` pointing at the input: exit 2 naming it, and the input's bytes untouched (seen: replay into the
    log's own folder, calibrate and import writing over their input file)."""
    from helpers import rig, short_kinematic_log

    log = short_kinematic_log(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    csv = tmp_path / "hw.csv"
    csv.write_text("time,j1,j2,j3,j4,j5,j6\n" + "".join(f"{k * 0.01:.2f},0,0,0,0,0,0\n" for k in range(300)))
    for args in (("replay", log.path, "--out", tmp_path), ("calibrate", log.path, "--out", log.path),
                 ("import", csv, "--out", csv)):
        r = rig(*args, "--quiet" if args[0] != "import" else "--sort")
        assert r.returncode == 2, (args, r.stdout + r.stderr)
        assert "would overwrite" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file() and p.name in before} == before
    assert csv.read_text().startswith("time,j1")


def test_an_output_file_that_is_a_folder_or_nothing_is_named_before_any_work(tmp_path):
    from helpers import rig, short_kinematic_log

    log = short_kinematic_log(tmp_path / "log")
    for args, flag in ((("export", log.path, "--mcap", tmp_path), "--mcap"),
                       (("export", log.path, "--mcap", ""), "--mcap"),
                       (("view", log.path, "--save", tmp_path), "--save"),
                       (("run", "seed_fixed", "--backend", "kinematic", "--junit", tmp_path, "--out", tmp_path / "r",
                         "--quiet", "--no-plots"), "--junit")):
        r = rig(*args)
        assert r.returncode == 2 and r.stderr.startswith(f"rig: error: {flag}"), (args, r.stdout + r.stderr)
        assert "Traceback" not in r.stderr and ("is a folder" in r.stderr or "empty" in r.stderr), r.stderr
    assert not (tmp_path / "r").exists()  # refused before the run


def test_a_bit_mask_or_a_baud_that_is_not_one_says_what_is_expected():
    from helpers import rig

    r = rig("emulate", "--fault-bits", "zz")
    assert r.returncode == 2 and "expected a bit mask, a number like 4 or 0x0004, got 'zz'" in r.stderr, r.stderr
    for baud in ("-9600", "0", "fast"):
        r = rig("clear-faults", "--port", "/dev/null", "--baud", baud)
        assert r.returncode == 2 and "expected a line rate in baud" in r.stderr, (baud, r.stdout + r.stderr)


def test_calibrate_names_bad_numbers_and_a_missing_log_to_validate_before_the_fit(tmp_path):
    from helpers import rig, short_kinematic_log
    from scenarios.logs.calibrate import CalibrationError, calibrate

    log = short_kinematic_log(tmp_path / "log")
    for kw, words in (({"explained_within": 0.0}, "explained_within must be"), ({"resolution_mm": -1.0},
                      "resolution_mm must be"), ({"resolution_mm": float("nan")}, "resolution_mm must be"),
                      ({"workers": 1000}, "workers 1000: this machine has")):
        with pytest.raises(CalibrationError, match=words):
            calibrate(log, "kp2", progress=False, max_replays=3, **kw)
    r = rig("calibrate", log.path, "--params", "kp2", "--max-replays", "3", "--quiet", "--validate",
            tmp_path / "nope", "--out", tmp_path / "f.toml")
    assert r.returncode == 2 and "nope: no such log file" in r.stderr and "replays" not in r.stdout, r.stdout


def test_an_emulator_link_that_cannot_be_made_names_the_link_not_the_pty():
    from helpers import rig

    r = rig("emulate", "--ideal", "--link", "/nonexistent/dir/x", timeout=30)
    assert r.returncode == 2 and "--link /nonexistent/dir/x: cannot make the link" in r.stderr, r.stderr


@pytest.mark.parametrize("bus, flag", [("dynamixel", "--alarm-id"), ("feetech", "--silent-id"),
                                       ("dynamixel", "--overload-id")])
def test_a_bus_fault_on_an_id_the_bus_has_not_is_refused_naming_the_ids(capsys, bus, flag):
    """--alarm-id 99 served a bus where the fault could never happen (found by a hostile test)."""
    from hardware.bus.emulator import BusEmulator, BusFaults
    from hardware.errors import UnknownServoIdError

    with pytest.raises(UnknownServoIdError) as e:  # first: without the check the command below serves on
        BusEmulator(bus, faults=BusFaults(alarm_id=0))
    assert (e.value.field, e.value.servo_id, e.value.ids) == ("alarm_id", 0, [1, 2, 3, 4, 5, 6])
    code, out, err = rig_main(capsys, "emulate", "--bus", bus, flag, "99")
    assert code == 2 and "serving" not in out
    if flag == "--silent-id":  # a silent suction servo: the host's suction write times out
        assert_one_line(err, f"{flag} 99: the {bus} bus has no servo of that id; its ids are 1, 2, 3, 4, 5, 6 "
                             "(the joints) and 7 (the suction)")
    else:
        assert_one_line(err, f"{flag} 99: the {bus} bus has no joint of that id; it takes a joint's id: 1, 2, 3, "
                             "4, 5, 6 (the joints)")


@pytest.mark.parametrize("bus", ["dynamixel", "feetech"])
@pytest.mark.parametrize("flag", ["--alarm-id", "--overload-id"])
def test_an_alarm_or_overload_on_the_suction_servo_is_refused_as_it_never_reaches_the_host(capsys, bus, flag):
    """--alarm-id 7 (the suction's servo) served a bus whose run never saw the alarm: the host reads alarms
    and load from the joints' servos only. A silent suction servo is a fault the host does see."""
    from hardware.bus.emulator import BusEmulator, BusFaults

    code, out, err = rig_main(capsys, "emulate", "--bus", bus, flag, "7")
    assert code == 2 and "serving" not in out
    assert_one_line(err, f"{flag} 7: id 7 is the suction's servo, whose alarms and load the host never reads (it "
                         "reads them from the joints' servos, in the tick's sync read); give one of 1, 2, 3, 4, 5, 6 "
                         "(the joints)")
    emu = BusEmulator(bus, faults=BusFaults(silent_id=7))  # accepted
    emu.close()


@pytest.mark.parametrize("family, sdk_name, cls, method, exc, call", [
    ("dynamixel", "dynamixel_sdk", "GroupSyncWrite", "txPacket", TypeError, "GroupSyncWrite.txPacket"),
    ("feetech", "scservo_sdk", "GroupSyncWrite", "txPacket", AttributeError, "GroupSyncWrite.txPacket"),
])
def test_a_vendor_sdk_raising_on_the_first_tick_is_the_fault_it_is(tmp_path, capsys, monkeypatch, family,
                                                                      sdk_name, cls, method, exc, call):
    """The SDK raising on the first tick was reported as an empty log (exit 2), a TypeError as "the device went
    away" and an AttributeError as a bug of the rig (found by a hostile test)."""
    import importlib

    from hardware.bus.emulator import BusEmulator

    klass = getattr(importlib.import_module(sdk_name), cls)
    real, calls = getattr(klass, method), []

    def txPacket(self):  # goal := present on connect works; the first tick's goals raise
        calls.append(1)
        if len(calls) > 1:
            raise exc("unsupported operand type(s) for &: 'float' and 'int'")
        return real(self)

    emu = BusEmulator(family)
    port = emu.start()
    try:
        monkeypatch.setattr(klass, method, txPacket)
        code, _, err = rig_main(capsys, "run", "seed_fixed", "--backend", family, "--port", port,
                                "--out", tmp_path / "r", "--quiet", "--no-plots")
    finally:
        emu.close()
    assert code == 1, err
    assert_one_line(err, "robot fault", f"{sdk_name} raised {exc.__name__} in {call}(): unsupported operand",
                    "the port is still open", "during segment")
    assert "the device went away" not in err and "no rows" not in err


def test_realtime_is_a_priority_in_the_scenario_and_on_the_command_line(tmp_path, capsys):
    """backend.realtime and --realtime take 0 (off) or a SCHED_FIFO priority 1..99, and reach the robot."""
    import json

    from scenarios.runner import make_robot
    from scenarios.schema import load_scenario

    for k, (bad, shown) in enumerate((("100", "100"), ("true", "True"), ('"50"', "'50'"), ("-3", "-3"),
                                      ("2.5", "2.5"))):
        p = scenario(tmp_path, f"[backend]\nrealtime = {bad}\n", name=f"bad{k}.toml")
        code, _, err = rig_main(capsys, "plan", p)
        assert code == 2, bad
        assert_one_line(err, f"{p}:3: backend.realtime: expected 0 (off) or a SCHED_FIFO priority 1..99",
                        f"got {shown}")
    with pytest.raises(SystemExit) as exit_:
        rig_main(capsys, "run", "seed_fixed", "--realtime", "120")
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "--realtime: expected 0 (off) or a SCHED_FIFO priority 1..99" in err and "got 120" in err
    for flags, given in ((["--backend", "twin"], "--backend twin has none (it keeps simulated time)"),
                         (["--backend", "kinematic"], "--backend kinematic has none"),
                         (["--sdk", "lab_sdk:connect"], "--sdk lab_sdk:connect (the vendor backend) has none (it "
                                                        "keeps its own time)")):
        code, _, err = rig_main(capsys, "run", "seed_fixed", "--realtime", "50", *flags, "--out", tmp_path / "t")
        assert code == 2, flags
        assert_one_line(err, "--realtime 50 raises the control thread of a serial or bus run, and", given,
                        "drop --realtime")
    assert not (tmp_path / "t").exists()
    serial = scenario(tmp_path, '[backend]\nkind = "serial"\nport = "loop://"\nrealtime = 40\n', name="rt.toml")
    assert make_robot(load_scenario(serial), "serial").realtime == 40
    assert make_robot(load_scenario(serial), "dynamixel", port="/dev/null").realtime == 40
    # the flag over the file's, as the run's log records it (a loopback: the handshake fails, the log stays)
    code, _, err = rig_main(capsys, "run", serial, "--realtime", "50", "--out", tmp_path / "run", "--quiet",
                            "--no-plots")
    assert code in (1, 2) and "Traceback" not in err
    assert json.loads((tmp_path / "run" / "log.meta.json").read_text())["backend"]["realtime"] == 50
