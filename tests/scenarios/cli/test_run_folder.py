"""Issue 14's repros of the run folder: a run folder belongs to one run, and holds the latest attempt. A second run
into a held folder fails at once; a killed run, or one refused before its first tick, never leaves an earlier run's
files to be checked; a run's name never leaves ``runs/``. (With them, sharing their subprocess helpers: a
reader that leaves early is no error.)

Each test runs ``scenarios.cli.main.main()`` in this process (the command a
user types, without a subprocess) unless it needs two processes or a kill.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from xml.etree import ElementTree

from helpers import ROOT, SEED, assert_one_line, rig_main
from scenarios.cli.main import main


# ----------------------------------------------------------------------------- the run folder (bugs 9-13)
def test_out_naming_a_file_is_bad_input(tmp_path, capsys):  # bug 11
    f = tmp_path / "afile"
    f.write_text("mine")
    code, _, err = rig_main(capsys, "run", "--backend", "kinematic", "--out", f, "--quiet")
    assert code == 2
    assert_one_line(err, "afile", "not a folder")
    assert f.read_text() == "mine"


def test_what_the_system_refuses_is_one_line_naming_the_path(tmp_path, capsys):  # bug 12 (a path it refuses)
    code, _, err = rig_main(capsys, "run", "--backend", "kinematic", "--out", "/proc/rig-no-such/x", "--quiet")
    assert code == 2
    assert_one_line(err, "/proc/rig-no-such")
    f = tmp_path / "x.csv"
    f.write_text("t,q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0,0\n0.01,0,0,0,0,0,0\n")
    code, _, err = rig_main(capsys, "import", f, "--rad", "--out", "/proc/rig-no-such/log.csv")
    assert code == 2
    assert_one_line(err, "/proc/rig-no-such")


def test_a_full_disk_is_one_line_and_the_metadata_says_incomplete(tmp_path, capsys):  # bug 12 (disk full)
    d = tmp_path / "full"
    d.mkdir()
    (d / "log.csv").symlink_to("/dev/full")  # every write to the log fails with ENOSPC
    code, _, err = rig_main(capsys, "run", "--backend", "kinematic", "--out", d, "--quiet", "--no-plots")
    assert code == 2
    assert_one_line(err, "log.csv", "No space left on device")
    meta = json.loads((d / "log.meta.json").read_text())
    assert meta["complete"] is False and "No space left" in meta["error"]


@pytest.mark.parametrize("name", ["../../escaped/evil", "/tmp/rig-abs-evil"])
def test_a_run_name_never_leaves_runs(tmp_path, capsys, monkeypatch, name):  # bug 13
    monkeypatch.chdir(tmp_path)
    p = tmp_path / "a" / "b" / "evil.toml"
    p.parent.mkdir(parents=True)
    p.write_text(SEED + f'name = "{name}"\n[task]\npicks = [[0.40, 0.12]]\n')
    code, _, _ = rig_main(capsys, "run", p, "--backend", "kinematic", "--quiet", "--no-plots")
    assert code == 0
    runs = tmp_path / "runs"
    made = [q for q in runs.iterdir()]
    assert len(made) == 1 and (made[0] / "log.csv").exists()
    assert not (tmp_path / "escaped").exists() and not Path("/tmp/rig-abs-evil-kinematic").exists()
    assert not list(Path("/tmp").glob("rig-abs-evil*"))


def _rig_cmd(*args):
    return [sys.executable, "-c", "import sys; from scenarios.cli.main import main; sys.exit(main())", *map(str, args)]


def _env():
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}


def _wait_for(run_dir: Path, pid: int, timeout=120):
    """Until process ``pid`` holds ``run_dir`` and its log has grown past its first rows."""
    from scenarios.rundir import LOCK_NAME

    def started():
        try:
            holder = (run_dir / LOCK_NAME).read_text()
            meta = json.loads((run_dir / "log.meta.json").read_text())
            return f"pid {pid} " in holder and meta["complete"] is False and \
                (run_dir / "log.csv").stat().st_size > 20000
        except (OSError, ValueError, KeyError):
            return False

    t0 = time.monotonic()
    while not started():
        assert time.monotonic() - t0 < timeout, f"{run_dir}: the run of pid {pid} never started"
        time.sleep(0.05)


@pytest.mark.slow
@pytest.mark.parametrize("args", [["list"], ["plan", "--json"]])
def test_a_reader_that_leaves_early_is_no_error(args):
    """`rig list | head -1` said 'rig: error: Broken pipe' and exit 2: the OSError handler came before the
    broken pipe's (found by a hostile test)."""
    p = subprocess.Popen(_rig_cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(), cwd=ROOT)
    p.stdout.close()  # the reader is gone before the first write
    err = p.stderr.read().decode()
    p.stderr.close()
    assert p.wait(timeout=120) == 0, err
    assert err == ""


def test_a_second_run_into_a_held_folder_fails_at_once_naming_the_holder(tmp_path, capsys):  # bug 9
    d = tmp_path / "D"
    first = subprocess.Popen(_rig_cmd("run", "--backend", "kinematic", "--out", d, "--quiet", "--no-plots"),
                             env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(d, first.pid)
        code, _, err = rig_main(capsys, "run", "--backend", "kinematic", "--out", d, "--quiet", "--no-plots")
        assert code == 2
        assert_one_line(err, str(d), "another run", f"pid {first.pid}")
    finally:
        assert first.wait(timeout=300) == 0, first.stderr.read()
    meta = json.loads((d / "log.meta.json").read_text())
    assert meta["complete"] is True and meta["rows"] == 3701  # one run's rows, not two runs' interleaved


@pytest.mark.slow
def test_a_killed_run_never_leaves_an_earlier_runs_files_to_be_checked(tmp_path, capsys):  # bug 10
    d = tmp_path / "D"
    assert rig_main(capsys, "run", "--backend", "kinematic", "--out", d, "--quiet")[0] == 0
    assert (d / "log.parquet").exists() and (d / "joints.png").exists()
    second = subprocess.Popen(_rig_cmd("run", "--backend", "kinematic", "--out", d, "--quiet", "--no-plots"),
                              env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(d, second.pid)
    second.send_signal(signal.SIGKILL)
    second.wait()
    assert not (d / "log.parquet").exists() and not (d / "joints.png").exists()
    meta = json.loads((d / "log.meta.json").read_text())
    assert meta["complete"] is False  # present from the first row on
    code, out, _ = rig_main(capsys, "check", d)
    assert code == 1
    assert "incomplete log" in out
    code, out, _ = rig_main(capsys, "check", d, "--accept-incomplete")
    assert "accepted" in out
    code, out, _ = rig_main(capsys, "compare", d, d, "--out", tmp_path / "cmp")
    assert code == 1 and "incomplete log" in out


def test_a_run_refused_before_its_first_tick_is_an_incomplete_log_for_check_and_compare(tmp_path, capsys):
    from planner import KinematicRobot, RobotFault
    from scenarios.runner import run_scenario
    from scenarios.schema import load_scenario

    class Refuses(KinematicRobot):
        def connect(self):
            raise RobotFault("kinematic robot: the firmware has latched fault(s) watchdog", kind="fault_latched")

    with pytest.raises(RobotFault):
        run_scenario(load_scenario("seed_fixed"), backend="kinematic", robot=Refuses(), out=tmp_path / "r",
                     progress=False, plots=False)
    assert (tmp_path / "r" / "log.csv").read_bytes() == b""
    for argv in (["check", str(tmp_path / "r")], ["check", str(tmp_path / "r"), "--accept-incomplete"],
                 ["compare", str(tmp_path / "r"), str(tmp_path / "r")]):
        assert main(argv) == 1, argv
        out = capsys.readouterr().out
        assert "incomplete log with no rows" in out and "latched fault(s) watchdog" in out, out
    # CI asked for a JUnit report: it gets one, with the reason as an error, not a missing file
    assert main(["check", str(tmp_path / "r"), "--junit", str(tmp_path / "gate.xml")]) == 1
    capsys.readouterr()
    err = ElementTree.parse(tmp_path / "gate.xml").getroot().find("testsuite/testcase/error")
    assert err is not None and "latched fault(s) watchdog" in err.get("message")
    # an empty CSV that no run wrote is still a malformed file
    (tmp_path / "empty.csv").write_text("")
    assert main(["check", str(tmp_path / "empty.csv")]) == 2
    assert "the file is empty (no header row)" in capsys.readouterr().err
