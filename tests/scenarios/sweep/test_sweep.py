"""Parameter sweeps: the file format and its errors, local workers and Dask, lost workers, resume, boundary."""
import importlib.util
import json
import sys
import time

import numpy as np
import pandas as pd
import pytest

from helpers import DATA as HELPER_DATA, ROOT
from scenarios.errors import ScenarioError
from scenarios.schema import build_profile, load_scenario
from scenarios.sweep import (LocalPool, SweepError, SweepFileError, boundary, comparable, load_sweep, monotonic_violations,
                             read_results, run_sweep, write_table)

DATA = HELPER_DATA
BASE = DATA / "sweep_sag_base.toml"  # weak profile, no lay: the lift-sag scenario
LIB_SWEEPS = ROOT / "scenarios" / "library" / "sweeps"


def sweep_file(tmp_path, body, name="s", base=BASE, backend="kinematic"):
    p = tmp_path / f"{name}.toml"
    p.write_text(f'base = "{base}"\nbackend = "{backend}"\nseed = 11\n' + body)
    return p


# ----------------------------------------------------------------------------- the file
def test_grid_ranges_lists_dotted_keys_and_the_joint_alias(tmp_path):
    s = load_sweep(sweep_file(tmp_path, """
[grid]
"profile.joint2.tau_max" = {start = 2.0, stop = 3.0, step = 0.5}
scene.block_mass = [0.05, 0.08]
"task.lay_height" = {start = 0.03, stop = 0.05, num = 3}
"""))
    assert [a.key for a in s.axes] == ["profile.joint2.tau_max", "scene.block_mass", "task.lay_height"]
    assert s.axes[0].target == "profile.servo.tau_max[2]"
    assert s.axes[0].values == (2.0, 2.5, 3.0)  # stop included, no 2.5000000000000004
    assert s.axes[2].values == (0.03, 0.04, 0.05)
    assert len(s.runs) == 3 * 2 * 3
    # the last axis varies fastest
    assert [r.params["task.lay_height"] for r in s.runs[:3]] == [0.03, 0.04, 0.05]
    assert s.runs[0].params == {"profile.joint2.tau_max": 2.0, "scene.block_mass": 0.05, "task.lay_height": 0.03}
    assert len({r.run_id for r in s.runs}) == len(s.runs)


def test_profile_axes_change_one_joint_of_the_base_profile(tmp_path):
    s = load_sweep(sweep_file(tmp_path, """
[grid]
"profile.joint2.tau_max" = [2.5]
"profile.servo.kp[3]" = [50.0]
"profile.suction.offset_mm[3]" = [4.0]
"""))
    r = s.runs[0]
    prof = build_profile(load_scenario(BASE, overrides=r.overrides))
    weak = build_profile(load_scenario(BASE))
    assert weak.name == "weak" and prof.name == "weak"
    assert prof.servo.tau_max == (weak.servo.tau_max[0], 2.5, *weak.servo.tau_max[2:])
    assert prof.servo.kp[2] == 50.0 and prof.servo.kp[:2] == weak.servo.kp[:2]
    assert prof.suction.offset_mm == (0.0, 0.0, 4.0)
    assert prof.links == weak.links


def test_random_draws_are_seeded_bounded_and_crossed_with_the_grid(tmp_path):
    body = """
[grid]
"scene.block_mass" = [0.05, 0.07]
[random]
n = 50
"task.lift_height" = {dist = "uniform", low = 0.03, high = 0.07}
"scene.block_friction" = {dist = "loguniform", low = 0.2, high = 1.0, round = 3}
"task.lay_height" = {dist = "normal", mean = 0.04, std = 0.02, low = 0.02, high = 0.06}
"profile" = {dist = "choice", values = ["nominal", "weak"], p = [1, 3]}
"""
    s = load_sweep(sweep_file(tmp_path, body))
    assert len(s.runs) == 2 * 50
    lift = np.array([r.params["task.lift_height"] for r in s.runs[:50]])
    fr = np.array([r.params["scene.block_friction"] for r in s.runs[:50]])
    lay = np.array([r.params["task.lay_height"] for r in s.runs[:50]])
    prof = [r.params["profile"] for r in s.runs[:50]]
    assert lift.min() >= 0.03 and lift.max() <= 0.07 and np.ptp(lift) > 0.02
    assert fr.min() >= 0.2 and fr.max() <= 1.0 and np.allclose(fr, np.round(fr, 3))
    assert lay.min() >= 0.02 and lay.max() <= 0.06
    assert set(prof) == {"nominal", "weak"} and prof.count("weak") > prof.count("nominal")
    # each grid point sees the same draws (common random numbers)
    assert [r.params["task.lift_height"] for r in s.runs[50:]] == lift.tolist()
    # same seed, same runs; another seed, other draws
    again = load_sweep(sweep_file(tmp_path, body))
    assert [r.run_id for r in again.runs] == [r.run_id for r in s.runs]
    assert [r.seed for r in again.runs] == [r.seed for r in s.runs]
    p = sweep_file(tmp_path, body, name="o")
    p.write_text(p.read_text().replace("seed = 11", "seed = 12"))
    other = load_sweep(p)
    assert [r.params["task.lift_height"] for r in other.runs[:50]] != lift.tolist()


BAD = [
    ('[grid]\n"scene.block_mas" = [0.05]\n', "grid.scene.block_mas", "unknown key 'block_mas'"),
    ('[grid]\n"scene.block_mass" = [0.06, -0.05]\n', "grid.scene.block_mass", "value -0.05"),
    ('[grid]\n"profile.joint9.tau_max" = [1.0]\n', "grid.profile.joint9.tau_max", "joints 1 to 6"),
    ('[grid]\n"profile.joint2.tau_mx" = [1.0]\n', "grid.profile.joint2.tau_mx", "not a per-joint profile value"),
    ('[grid]\n"profile.servo.tau_max[2]" = [-1.0]\n', "grid.profile.servo.tau_max[2]", "must be > 0"),
    ('[grid]\n"profile.servo.tau_max[0]" = [1.0]\n', "grid.profile.servo.tau_max[0]", "1-based"),
    ('[grid]\n"profile.servo.tau_max[7]" = [1.0]\n', "grid.profile.servo.tau_max[7]", "joints 1 to 6"),
    ('[grid]\n"profile.motor.tau_max" = [1.0]\n', "grid.profile.motor.tau_max", "unknown profile section"),
    ('[grid]\n"scene.slot_a[4]" = [0.2]\n', "grid.scene.slot_a[4]", "a list of 3"),
    ('[grid]\n"task.lif_height" = [0.1]\n', "grid.task.lif_height", "unknown key"),
    ('[grid]\n"task.lift_height" = []\n', "grid.task.lift_height", "empty list"),
    ('[grid]\n"task.lift_height" = {start = 0.1, stop = 0.0, step = 0.1}\n', "grid.task.lift_height", "below start"),
    ('[grid]\n"task.lift_height" = {start = 0.1, stop = 0.2}\n', "grid.task.lift_height", "exactly one of step"),
    ('[grid]\n"task.lift_height" = 0.1\n', "grid.task.lift_height", "expected a list of values"),
    ('[grid]\n"foo.bar" = [1]\n', "grid.foo.bar", "unknown scenario section 'foo'"),
    ('[grid]\n"profile.joint2.tau_max" = [1.0]\n"profile.servo.tau_max[2]" = [2.0]\n',
     "grid.profile.servo.tau_max[2]", "swept twice"),
    ('[grid]\n"scene.block_mass" = [0.05, 0.05]\n', "grid", "same run"),
    ('[random]\nn = 3\n"task.lift_height" = {dist = "gauss", mean = 1}\n', "random.task.lift_height", "dist"),
    ('[random]\nn = 3\n"task.lift_height" = {dist = "uniform", low = 2, high = 1}\n', "random.task.lift_height",
     "below high"),
    ('[random]\nn = 3\n"task.lift_height" = {dist = "normal", mean = 1}\n', "random.task.lift_height", "'std'"),
    ('[random]\n"task.lift_height" = {dist = "normal", mean = 1, std = 0.1}\n', "random.n", "missing"),
    ('[random]\nn = 0\n"task.lift_height" = {dist = "normal", mean = 1, std = 0.1}\n', "random.n", ">= 1"),
    ('[grid]\n"sweep.fault" = ["boom"]\n', "grid.sweep.fault", "expected values from"),
    ('[grid]\n"scene.block_mass" = [0.06]\n[expect]\nsag = "<< 3"\n', "expect.sag", "bound like"),
    ('[grid]\n"scene.block_mass" = [0.06]\n[report]\nheatmap = ["scene.block_mass", "x.y"]\n', "report.heatmap",
     "not one of this sweep's axes"),
    ('[grid]\n"scene.block_mass" = [0.06]\n[report]\nmetric = ["sag_mm_maxx"]\n', "report.metric",
     "did you mean sag_mm_max"),
    ('[grid]\n"scene.block_mass" = [0.06]\n[report]\nmetric = ["nope"]\n', "report.metric", "not a metric"),
    ('colour = 3\n[grid]\n"scene.block_mass" = [0.06]\n', "colour", "unknown key"),
    ("", "grid", "nothing to sweep"),
]


@pytest.mark.parametrize("body,key,text", BAD, ids=[b[1] + ":" + b[2][:12] for b in BAD])
def test_bad_sweep_files_name_the_file_the_key_and_what_was_expected(tmp_path, body, key, text):
    p = sweep_file(tmp_path, body)
    with pytest.raises(SweepFileError) as ei:
        load_sweep(p)
    msg = str(ei.value)
    assert isinstance(ei.value, ScenarioError)
    assert msg.startswith(str(p.resolve())) or msg.startswith(str(p)), msg
    assert f": {key}: " in msg, msg
    assert text in msg, msg


def test_bad_base_and_bad_sweep_path(tmp_path):
    p = sweep_file(tmp_path, '[grid]\n"scene.block_mass" = [0.06]\n', base="no_such_scenario")
    with pytest.raises(SweepFileError, match=r"base: .*no such scenario"):
        load_sweep(p)
    with pytest.raises(SweepFileError, match="no such sweep file"):
        load_sweep(tmp_path / "missing.toml")


def test_cli_bad_input_exits_2_and_dry_run_lists_axes(tmp_path, capsys):
    from scenarios.cli.main import main

    bad = sweep_file(tmp_path, '[grid]\n"scene.block_mas" = [0.05]\n', name="bad")
    assert main(["sweep", str(bad), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml:" in err and "grid.scene.block_mas" in err
    good = sweep_file(tmp_path, '[grid]\n"profile.joint2.tau_max" = [2.0, 3.0]\n', name="good")
    assert main(["sweep", str(good), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "2 runs" in out and "profile.servo.tau_max[2]" in out
    assert main(["sweep", str(good), "--dry-run", "--json"]) == 0
    dry = json.loads(capsys.readouterr().out)  # JSON only: the whole of stdout parses
    assert len(dry["runs"]) == 2 and dry["axes"][0]["target"] == "profile.servo.tau_max[2]"
    assert [r["params"]["profile.joint2.tau_max"] for r in dry["runs"]] == [2.0, 3.0]
    with pytest.raises(SystemExit) as ei:
        main(["sweep", str(good), "--workers", "0"])
    assert ei.value.code == 2


def test_json_without_dry_run_and_an_out_that_is_a_file_are_refused_naming_the_flags(tmp_path, capsys):
    """--json without --dry-run ran the whole sweep and printed no JSON; --dry-run --out FILE said the output
    would go to the file, where the sweep then failed with 'Not a directory' (found by a hostile test)."""
    from scenarios.cli.main import main

    good = sweep_file(tmp_path, '[grid]\n"profile.joint2.tau_max" = [2.0, 3.0]\n', name="good")
    assert main(["sweep", str(good), "--json", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "rig: error: --json prints what --dry-run checks" in err and "add --dry-run, or drop --json" in err
    assert not (tmp_path / "o").exists()  # nothing ran
    file = tmp_path / "f.txt"
    file.write_text("mine\n")
    for argv, flags in ((["--dry-run"], "--dry-run --out"), (["--dry-run", "--json"], "--dry-run --out"),
                        ([], "--out")):
        assert main(["sweep", str(good), *argv, "--out", str(file), "--quiet"]) == 2, argv
        out, err = capsys.readouterr()
        assert err.startswith(f"rig: error: {flags} {file}: that is a file") and "give a folder" in err, err
        assert out == ""
    assert file.read_text() == "mine\n"


def test_an_out_folder_inside_a_file_is_refused_before_anything_runs(tmp_path, capsys, monkeypatch):
    """--out FILE/sub, or the default sweeps/<name> where sweeps is a file, passed the dry run; the sweep then
    failed on 'Not a directory' (found by a review)."""
    from scenarios.cli.main import main

    good = sweep_file(tmp_path, '[grid]\n"profile.joint2.tau_max" = [2.0, 3.0]\n', name="good")
    file = tmp_path / "f.txt"
    file.write_text("mine\n")
    for argv in (["--dry-run"], []):
        assert main(["sweep", str(good), *argv, "--out", str(file / "sub"), "--quiet"]) == 2, argv
        err = capsys.readouterr().err
        assert f"rig: error: out {file / 'sub'}: {file} is a file, and a sweep writes a folder" in err, err
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sweeps").write_text("not a folder\n")
    assert main(["sweep", str(good), "--dry-run", "--quiet"]) == 2
    assert "rig: error: out sweeps/good: sweeps is a file" in capsys.readouterr().err
    assert file.read_text() == "mine\n" and (tmp_path / "sweeps").read_text() == "not a folder\n"


def test_dry_run_shows_what_the_run_options_would_do_and_writes_nothing(tmp_path, capsys):
    """--dry-run ignored --workers, --dask, --timeout, --retry-failed, --logs and --no-plots without a word: it
    printed the same plan whatever they said, and not what was done already in --out (found by a hostile test)."""
    from scenarios.cli.main import main

    body = '[grid]\n"sweep.fault" = ["none", "raise"]\n'
    p = sweep_file(tmp_path, body, name="dry")
    out = tmp_path / "out"
    first = run_sweep(load_sweep(p), out=out, workers=1, progress=False, plots=False)  # one passes, one errors
    assert sorted(first.table["status"]) == ["error", "passed"]
    p.write_text(p.read_text().replace('["none", "raise"]', '["none", "raise", "exit"]'))
    before = sorted((f.relative_to(out), f.stat().st_mtime_ns) for f in out.rglob("*"))

    def dry(*flags):
        assert main(["sweep", str(p), "--dry-run", "--out", str(out), *flags]) == 0, flags
        cap = capsys.readouterr()
        assert cap.err == ""
        return cap.out

    text = dry()
    assert "would run 1 of 3 runs on 1 local worker process(es); 2 already done there, of which 1 errored, was " \
           "lost or timed out (--retry-failed would run it again)\n" in text
    assert "  each run: no time limit; every run's log kept\n  then: the results table, summary.json and the " \
           "plots\n" in text
    text = dry("--workers", "2", "--retry-failed", "--timeout", "2.5", "--logs", "failed", "--no-plots")
    assert "would run 2 of 3 runs on 2 local worker process(es) (--workers 2); 2 already done there, of which 1 " \
           "that errored, was lost or timed out run again (--retry-failed)\n" in text
    assert "  each run: stopped after 2.5 s (--timeout); only failing runs' logs kept (--logs failed)\n" \
           "  then: the results table and summary.json; no plots (--no-plots)\n" in text
    assert "1 local worker process(es) (--workers 4, at most one per run to do)" in dry("--workers", "4")
    assert "no run logs kept (--logs none" in dry("--logs", "none")
    plan = json.loads(dry("--json", "--workers", "2", "--timeout", "3", "--logs", "none", "--no-plots"))
    assert {k: plan[k] for k in ("to_run", "already_done", "errored_lost_or_timed_out_done", "retry_failed",
                                 "workers", "dask", "timeout_s", "logs", "plots")} == \
        {"to_run": 1, "already_done": 2, "errored_lost_or_timed_out_done": 1, "retry_failed": False, "workers": 2,
         "dask": None, "timeout_s": 3.0, "logs": "none", "plots": False}
    if importlib.util.find_spec("distributed") is None:  # the dry run checks the extra, as the sweep would
        assert main(["sweep", str(p), "--dry-run", "--out", str(out), "--dask", "tcp://10.0.0.5:8786"]) == 2
        assert "pip install" in capsys.readouterr().err
    else:
        text = dry("--dask", "tcp://10.0.0.5:8786", "--retry-failed")
        assert "would run 2 of 3 runs on the Dask cluster tcp://10.0.0.5:8786 (--dask; not contacted by a dry " \
               "run); 2 already done there" in text
        assert json.loads(dry("--json", "--dask", "tcp://10.0.0.5:8786"))["dask"] == "tcp://10.0.0.5:8786"
        # the dry run checks the options as the sweep would: a bad address, and --timeout that Dask would ignore
        for argv in ([], ["--dry-run"]):
            assert main(["sweep", str(p), *argv, "--out", str(out), "--dask", "nohost"]) == 2
            assert "--dask 'nohost': expected a scheduler address" in capsys.readouterr().err
            assert main(["sweep", str(p), *argv, "--out", str(out), "--dask", "tcp://10.0.0.5:8786",
                         "--timeout", "5"]) == 2
            cap = capsys.readouterr()
            assert cap.err.startswith("rig: error: --timeout 5 stops a run on a local worker process, and a Dask "
                                      "cluster (--dask tcp://10.0.0.5:8786) has no such limit here: drop --timeout")
            assert cap.out == ""
    assert sorted((f.relative_to(out), f.stat().st_mtime_ns) for f in out.rglob("*")) == before  # nothing written


# ----------------------------------------------------------------------------- running
KIN_BODY = """
[grid]
"profile.joint2.tau_max" = [2.0, 4.0]
"task.lift_height" = [0.04, 0.06]
[expect]
tracking_max_deg = "< 100"
"""


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("local")
    p = sweep_file(tmp, KIN_BODY, name="kin")
    return run_sweep(load_sweep(p), out=tmp / "out", workers=2, progress=False)


def test_local_run_writes_the_table_summary_and_plots(local_run):
    res = local_run
    df = read_results(res.out)
    assert res.table_path.name in ("results.parquet", "results.csv")
    assert len(df) == 4 and df["run"].tolist() == [0, 1, 2, 3]
    assert (df["status"] == "passed").all() and df["passed"].all()
    for col in ("profile.joint2.tau_max", "task.lift_height", "seed", "log", "error", "tracking_max_deg", "smooth"):
        assert col in df.columns
    for log in df["log"]:
        assert (res.out / log).is_file()
    # a run's own CPU time, read back from the file: some, and no more than the run's wall time
    assert (df["cpu_time_s"] > 0).all() and (df["cpu_time_s"] <= df["wall_time_s"] + 1e-3).all()
    assert "cpu_time_s" not in comparable(df).columns
    summ = json.loads((res.out / "summary.json").read_text())
    assert summ["counts"]["passed"] == 4 and summ["expect"] == ["tracking_max_deg < 100"]
    for p in res.plots:
        assert p.is_file() and p.stat().st_size > 10_000
    assert len(list((res.out / "results").glob("*.json"))) == 4


def test_local_workers_and_a_dask_localcluster_give_identical_tables(local_run, tmp_path):
    distributed = pytest.importorskip("distributed")
    res = local_run
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1, dashboard_address=None) as c:
        d = run_sweep(res.sweep, out=tmp_path / "dask", dask=c.scheduler_address, progress=False, plots=False)
    a, b = comparable(read_results(res.out)), comparable(read_results(d.out))
    pd.testing.assert_frame_equal(a, b)


FAULT_BODY = """
[grid]
"task.lift_height" = [0.04, 0.06]
"sweep.fault" = ["none", "raise", "kill", "exit"]
[expect]
smooth = true
"""


def _check_faults(df):
    by = {(r["task.lift_height"], r["sweep.fault"]): r for _, r in df.iterrows()}
    assert len(df) == 8
    for h in (0.04, 0.06):
        assert by[h, "none"]["status"] == "passed" and by[h, "none"]["log"]
        assert by[h, "raise"]["status"] == "error" and "InjectedFault" in by[h, "raise"]["error"]
        for f in ("kill", "exit"):
            assert by[h, f]["status"] == "lost" and not by[h, f]["passed"], by[h, f]["error"]
    return by


def test_a_run_that_raises_and_a_killed_worker_leave_the_other_results(tmp_path):
    p = sweep_file(tmp_path, FAULT_BODY, name="faults")
    res = run_sweep(load_sweep(p), out=tmp_path / "out", workers=2, progress=False, plots=False)
    by = _check_faults(read_results(res.out))
    assert "SIGKILL" in by[0.04, "kill"]["error"] and "exit code 17" in by[0.04, "exit"]["error"]
    assert res.counts == {**res.counts, "passed": 2, "error": 2, "lost": 4}
    # the error's traceback is kept next to the run
    assert (res.out / "runs" / by[0.04, "raise"]["run_id"] / "error.txt").is_file()


def _sleeping_run(payload):
    """A worker function for the pool's own test: sleeps as long as the payload says, then passes."""
    time.sleep(payload["sleep"])
    return {"run_id": payload["run_id"], "status": "passed"}


def test_a_run_past_the_timeout_is_stopped_and_its_worker_replaced():
    jobs = [{"index": i, "run_id": f"r{i}", "params": {}, "seed": 0, "sleep": t} for i, t in enumerate([600, 0, 0])]
    got = []
    pool = LocalPool(1, _sleeping_run, timeout=5.0)
    pool.run(jobs, got.append)
    by = {r["run_id"]: r for r in got}
    assert by["r0"]["status"] == "timeout" and "longer than 5 s" in by["r0"]["error"]
    assert by["r1"]["status"] == by["r2"]["status"] == "passed"
    assert pool.started == 2  # the stopped worker's replacement did the other two


@pytest.mark.skip(reason="hangs at times: a Dask LocalCluster does not always bring back the runs of a worker killed "
                         "mid-run (seen under load and once on a quiet machine); a hang would stop CI, so it waits "
                         "for a hang guard of its own")
def test_a_killed_dask_worker_leaves_the_other_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    p = sweep_file(tmp_path, FAULT_BODY.replace('"raise", "kill", "exit"', '"raise", "kill"'), name="dfaults")
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1, dashboard_address=None) as c:
        res = run_sweep(load_sweep(p), out=tmp_path / "out", dask=c.scheduler_address, progress=False, plots=False)
    df = read_results(res.out)
    st = dict(zip(zip(df["task.lift_height"], df["sweep.fault"]), df["status"]))
    assert st == {(0.04, "none"): "passed", (0.04, "raise"): "error", (0.04, "kill"): "lost",
                  (0.06, "none"): "passed", (0.06, "raise"): "error", (0.06, "kill"): "lost"}
    killed = df.loc[df["sweep.fault"] == "kill", "error"]
    assert killed.str.contains("KilledWorker").all() and killed.str.contains("workers died while running it").all()


def test_resume_skips_done_runs_and_retry_failed_reruns_only_errors(tmp_path):
    p = sweep_file(tmp_path, """
[grid]
"task.lift_height" = [0.04, 0.06]
"sweep.fault" = ["none", "raise"]
[expect]
smooth = true
""", name="resume")
    out = tmp_path / "out"
    first = run_sweep(load_sweep(p), out=out, workers=2, progress=False, plots=False)
    assert (first.ran, first.skipped) == (4, 0)
    stamps = {f.name: f.stat().st_mtime_ns for f in (out / "results").glob("*.json")}
    again = run_sweep(load_sweep(p), out=out, workers=2, progress=False, plots=False)
    assert (again.ran, again.skipped) == (0, 4)
    assert {f.name: f.stat().st_mtime_ns for f in (out / "results").glob("*.json")} == stamps
    pd.testing.assert_frame_equal(comparable(first.table), comparable(again.table))
    # a lost result file (a crash while writing it) is simply run again
    victim = first.table.loc[first.table["sweep.fault"] == "none", "run_id"].iloc[0]
    (out / "results" / f"{victim}.json").unlink()
    third = run_sweep(load_sweep(p), out=out, workers=1, progress=False, plots=False)
    assert (third.ran, third.skipped) == (1, 3)
    # a longer grid runs only the new points
    p.write_text(p.read_text().replace("[0.04, 0.06]", "[0.04, 0.05, 0.06]"))
    fourth = run_sweep(load_sweep(p), out=out, workers=2, progress=False, plots=False)
    assert (fourth.ran, fourth.skipped) == (2, 4) and len(fourth.table) == 6
    # errors are done too, unless asked to retry them
    fifth = run_sweep(load_sweep(p), out=out, workers=2, progress=False, plots=False, retry_failed=True)
    assert (fifth.ran, fifth.skipped) == (3, 3)


def test_runs_are_deterministic_for_a_seed(local_run, tmp_path):
    res = run_sweep(local_run.sweep, out=tmp_path / "again", workers=1, progress=False, plots=False)
    pd.testing.assert_frame_equal(comparable(res.table), comparable(local_run.table))


def test_csv_table_without_pyarrow(local_run, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    path = write_table(local_run.table, tmp_path)
    assert path.name == "results.csv"
    monkeypatch.undo()  # pandas itself may want pyarrow to read strings back
    back = read_results(tmp_path)
    assert back["run_id"].tolist() == local_run.table["run_id"].tolist()
    assert np.allclose(back["tracking_max_deg"], local_run.table["tracking_max_deg"])


def test_dask_without_distributed_is_a_clear_error(local_run, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(SweepError, match=r"pip install .*distributed"):
        run_sweep(local_run.sweep, out=tmp_path / "x", dask="tcp://127.0.0.1:1", progress=False)


def test_an_expect_metric_no_backend_measures_is_refused_before_anything_runs(tmp_path):
    p = sweep_file(tmp_path, '[grid]\n"task.lift_height" = [0.04, 0.06]\n[expect]\nsag_mm_stedy_max = "< 3"\n')
    with pytest.raises(SweepFileError, match=r"s\.toml:\d+: expect\.sag_mm_stedy_max: .*sag_mm_steady_max"):
        load_sweep(p)


def test_an_expect_metric_a_worker_cannot_measure_stops_the_sweep_at_that_key(tmp_path):
    s = load_sweep(sweep_file(tmp_path, '[grid]\n"task.lift_height" = [0.04, 0.06]\n'))
    s.expect = {"sag_mm_stedy_max": "< 3"}  # past load_sweep's own check: only the worker finds out
    with pytest.raises(SweepFileError) as ei:
        run_sweep(s, out=tmp_path / "out", workers=1, progress=False, plots=False)
    assert ei.value.key == "expect.sag_mm_stedy_max"
    assert "runs on kinematic: [expect] sag_mm_stedy_max: no backend measures such a metric" in str(ei.value)
    assert "did you mean sag_mm_steady_max" in str(ei.value) and "; known metrics: " in str(ei.value)
    rec = json.loads(next((tmp_path / "out" / "results").glob("*.json")).read_text())
    assert rec["error_kind"] == "expect" and rec["expect_error"]["metric"] == "sag_mm_stedy_max"
    assert "sag_mm_steady_max" in rec["expect_error"]["known"]


def test_twin_metrics_on_the_kinematic_backend_are_listed_as_not_measured(tmp_path):
    p = sweep_file(tmp_path, '[grid]\n"task.lift_height" = [0.05]\n[expect]\nsmooth = true\n'
                             'sag_mm_steady_max = "<= 2"\n')
    res = run_sweep(load_sweep(p), out=tmp_path / "out", workers=1, progress=False, plots=False)
    assert res.table["passed"].all() and res.table["skipped"].iloc[0] == "sag_mm_steady_max <= 2"
    assert res.summary["not_measured"] == ["sag_mm_steady_max <= 2"]


# ----------------------------------------------------------------------------- boundary
def _table(pass_fn, t2=(2.0, 3.0, 4.0, 5.0), t3=(1.5, 2.5)):
    rows = [{"run": i, "a": a, "b": b, "status": "passed" if pass_fn(a, b) else "failed",
             "passed": bool(pass_fn(a, b))} for i, (a, b) in enumerate((a, b) for a in t2 for b in t3)]
    return pd.DataFrame(rows)


def test_boundary_and_monotonic_check_on_a_synthetic_table():
    df = _table(lambda a, b: a + b >= 5.5)
    groups = boundary(df, "a", ["b"])
    assert groups == [{"where": {"b": 1.5}, "passes_from": 4.0, "fails_at": 3.0, "monotonic": True, "runs": 4,
                       "passed": 2},
                      {"where": {"b": 2.5}, "passes_from": 3.0, "fails_at": 2.0, "monotonic": True, "runs": 4,
                       "passed": 3}]
    assert monotonic_violations(df, [("a", 1), ("b", 1)]) == []
    bad = df.copy()
    bad.loc[(bad["a"] == 2.0) & (bad["b"] == 1.5), ["status", "passed"]] = ["passed", True]
    assert not boundary(bad, "a", ["b"])[0]["monotonic"]
    v = monotonic_violations(bad, [("a", 1), ("b", 1)])
    assert v and v[0]["weaker"] == {"a": 2.0, "b": 1.5}
    # decreasing: a heavier block should only make things worse
    heavy = _table(lambda a, b: a <= 3.0)
    assert boundary(heavy, "a", ["b"], direction=-1)[0]["passes_from"] == 3.0


@pytest.mark.parametrize("name", ["joint_torque_sag", "block_mass_sag", "cup_offset_lift"])
def test_shipped_sweeps_load_with_every_run_valid(name):
    s = load_sweep(name)
    # loaded from the installed package data, which must be the repository's file
    assert s.path.name == f"{name}.toml"
    assert s.path.read_text() == (LIB_SWEEPS / f"{name}.toml").read_text()
    assert len(s.runs) >= 20 and s.expect


def test_example_sweep_asks_the_issues_question():
    s = load_sweep("joint_torque_sag")
    assert s.base in ("lift_sag_fixed", "lift_sag_no_lay") and s.backend == "twin"
    assert {a.target for a in s.axes} == {"profile.servo.tau_max[2]", "profile.servo.tau_max[3]"}
    assert [a for a, _ in s.report["monotonic"]] == ["profile.joint2.tau_max", "profile.joint3.tau_max"]
    assert "block_strike_ticks_block2" in s.expect


@pytest.mark.slow
def test_example_sweep_finds_a_monotonic_strike_boundary_on_the_twin(tmp_path):
    """The shipped example on a 2 x 3 grid of twin runs: block 2 strikes block 1 below a joint 3 limit."""
    s = load_sweep("joint_torque_sag")
    small = tmp_path / "small.toml"
    expect = "\n".join(f"{k} = {json.dumps(v)}" for k, v in s.expect.items())
    small.write_text(f"""base = "{s.base}"
seed = {s.seed}
[grid]
"profile.joint2.tau_max" = [2.0, 4.0]
"profile.joint3.tau_max" = [1.0, 1.5, 2.5]
[expect]
{expect}
[report]
monotonic = ["profile.joint2.tau_max", "profile.joint3.tau_max"]
metric = ["sag_mm_steady_max"]
""")
    res = run_sweep(load_sweep(small), out=tmp_path / "out", workers=2, progress=False, plots=True)
    assert res.counts["error"] == 0 and res.counts["lost"] == 0
    b = res.summary["boundary"]
    assert b["monotonic"], b["violations"]
    df = res.table.set_index(["profile.joint2.tau_max", "profile.joint3.tau_max"])
    # joint 2 at 2 N m cannot bring block 2 onto the stack, whatever joint 3 does
    assert not df.loc[2.0, "passed"].any()
    # with joint 2 at 4 N m the boundary is in joint 3: at 1 N m the arm sags and block 2 strikes block 1
    assert df.loc[(4.0, 2.5), "passed"] and df.loc[(4.0, 1.5), "passed"]
    assert not df.loc[(4.0, 1.0), "passed"] and df.loc[(4.0, 1.0), "block_strike_ticks_block2"] > 0
    along3 = next(a for a in b["along"] if a["axis"] == "profile.joint3.tau_max")
    g = next(g for g in along3["groups"] if g["where"] == {"profile.joint2.tau_max": 4.0})
    assert (g["fails_at"], g["passes_from"]) == (1.0, 1.5)
    assert (res.out / "heatmap.png").is_file()


@pytest.mark.parametrize("address", ["notanaddress", "tcp://", "tcp://host:abc"])
def test_a_dask_address_that_is_not_one_is_named_before_anything_runs(tmp_path, address):
    pytest.importorskip("distributed")
    from scenarios.sweep.cluster import check_address
    from scenarios.sweep.spec import SweepError

    with pytest.raises(SweepError, match="expected a scheduler address"):
        check_address(address)
    check_address("tcp://127.0.0.1:8786")


@pytest.fixture
def not_a_scheduler():
    """The address of a TCP server that answers whatever comes with a web server's reply."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)

    def serve():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            with conn:
                conn.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\n\r\nhello" * 10)
                conn.recv(1024)

    threading.Thread(target=serve, daemon=True).start()
    try:
        yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    finally:
        srv.close()


def test_a_dask_address_where_something_else_answers_is_named(not_a_scheduler):
    """A server there that is not a Dask scheduler made Dask read a length of 3 EiB from its answer: a
    MemoryError traceback, exit 3 (found by a hostile test)."""
    pytest.importorskip("distributed")
    from scenarios.sweep.cluster import dask_client
    from scenarios.sweep.spec import SweepError

    address = not_a_scheduler
    with pytest.raises(SweepError, match=rf"--dask {address}: something answers there, but not as a Dask "
                                         r"scheduler \(reading its answer as Dask's protocol: "):
        dask_client(address)


def test_a_dask_cluster_that_cannot_be_reached_leaves_no_sweep_folder(tmp_path, not_a_scheduler):
    """The cluster is reached before the output folder, its sweep.toml and plan.json are written (they were
    written first, and a sweep that never ran left them behind)."""
    pytest.importorskip("distributed")
    from scenarios.sweep.spec import SweepError

    out = tmp_path / "out"
    with pytest.raises(SweepError, match="not as a Dask scheduler"):
        run_sweep(load_sweep(sweep_file(tmp_path, KIN_BODY)), out=out, dask=not_a_scheduler, progress=False)
    assert not out.exists()
