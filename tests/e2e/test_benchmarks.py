"""benchmarks/run_all.py: the figures in the docs come from a run, and a hand edit is caught."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from helpers import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))

import run_all  # noqa: E402
from figures import Figure  # noqa: E402


def test_the_docs_and_the_readme_table_are_what_the_measured_data_renders_to():
    assert run_all.check() == [], "run python benchmarks/run_all.py (or --only NAME) after changing a benchmark"
    data = json.loads(run_all.DATA.read_text(encoding="utf-8"))
    assert set(data["benchmarks"]) == set(run_all.BENCHMARKS), "every benchmark has figures in the docs"
    table = run_all.render_readme_table(data)
    for entry in data["benchmarks"].values():
        for f in map(lambda d: Figure(**d), entry["figures"]):
            assert (f"| {f.what} | {f.text()} |" in table) == f.ratio, f"{f.what}: only ratios go to the README"


@pytest.mark.parametrize("value,target,met", [(1.3, "<= 1.2", False), (1.2, "<= 1.2", True), (89.0, ">= 90", False),
                                              (95.0, ">= 90", True), (30.0, "< 30", False), (5.0, "", None)])
def test_a_figure_that_misses_its_target_is_reported_as_not_met(value, target, met):
    assert Figure("x", value, "x", target).met is met


def test_a_run_writes_the_figures_the_benchmark_measured_and_a_hand_edit_is_caught(tmp_path):
    (tmp_path / "docs").mkdir()
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    r = subprocess.run([sys.executable, ROOT / "benchmarks" / "run_all.py", "--only", "planner", "--quick",
                        "--out", tmp_path], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    data = json.loads((tmp_path / "docs" / "performance.json").read_text(encoding="utf-8"))
    entry = data["benchmarks"]["planner"]
    assert entry["quick"] and entry["machine"]["cores"] >= 1
    figures = {f["what"]: Figure(**f) for f in entry["figures"]}
    loop = figures["batch IK against a per-pose loop of the same solver"]
    assert loop.ratio and loop.value > 1  # measured: the batch solver is faster than its own loop
    assert not figures["batch IK, all 8 branches"].ratio and figures["batch IK, all 8 branches"].value > 0
    doc = (tmp_path / "docs" / "performance.md").read_text(encoding="utf-8")
    assert "## planner" in doc and "quick run" in doc and loop.text() in doc
    readme = (tmp_path / "README.md").read_text(encoding="utf-8")
    assert f"| {loop.what} | {loop.text()} |" in readme and "poses/s" not in readme.split("## Dependencies")[0]
    check = [sys.executable, ROOT / "benchmarks" / "run_all.py", "--check", "--out", tmp_path]
    assert subprocess.run(check, capture_output=True).returncode == 0
    (tmp_path / "docs" / "performance.md").write_text(doc.replace(loop.text(), "999.00x"), encoding="utf-8")
    r = subprocess.run(check, capture_output=True, text=True)
    assert r.returncode == 1 and "performance.md is not what" in r.stdout


def test_a_benchmark_that_fails_stops_the_run_with_its_output_and_writes_nothing(tmp_path, monkeypatch, capsys):
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    monkeypatch.setitem(run_all.BENCHMARKS, "planner", ("bench_planner.py", ["--repeat", "many"], [], "planner"))
    assert run_all.main(["--only", "planner", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "benchmark planner (bench_planner.py) failed with exit code 2" in err and "--repeat" in err
    assert not (tmp_path / "docs" / "performance.json").exists()
    assert (tmp_path / "README.md").read_text() == (ROOT / "README.md").read_text()


def test_the_twin_benchmarks_raw_baseline_is_every_physics_step_of_the_twins_own_run():
    """bench_twin's raw stepping is the Python servo's twin's own stepSimulation calls, timed: all of them (none
    bypass the timer, or raw would be part of the physics and twin / raw too high), one a physics step, with the
    reads and sets of every step; the timing changes nothing the twin does, and the default twin (the servo in
    the engine) does the same."""
    import bench_twin
    from planner.task import build_plan, default_task
    from twin import TwinRobot

    samples = build_plan(default_task()).sample(0.01)
    ticks = 500  # past the first grip (tick 300 of the plan)
    calls: dict = {}
    lanes = {"timed": bench_twin.twin_lane("nominal", samples, spent=calls, servo_engine="python"),
             "plain": bench_twin.twin_lane("nominal", samples), "still": bench_twin.still_lane("nominal", ticks)}
    spent = bench_twin.interleaved(lanes, ticks)  # a lane with fewer ticks would stop it (StopIteration)
    assert set(spent) == set(lanes)
    assert [calls[n][1] for n in bench_twin.PER_STEP] == [ticks * 10] * 3
    assert 0 < calls["stepSimulation"][0] < spent["timed"]
    assert bench_twin.twin_engine.p is bench_twin.p  # the timed view is gone once the lane has run
    with TwinRobot("nominal", servo_engine="python") as plain, TwinRobot("nominal", servo_engine="python") as timed, \
            TwinRobot("nominal") as default:
        view = bench_twin._timed_pybullet({})
        try:
            for k in range(ticks):
                for tw in (plain, timed, default):
                    bench_twin.twin_engine.p = view if tw is timed else bench_twin.p
                    tw.send_setpoint(samples.q[k], bool(samples.suction[k]))
                    tw.wait_tick()
        finally:
            bench_twin.twin_engine.p = bench_twin.p
        assert timed.cup.gripped == plain.cup.gripped == default.cup.gripped == 0
        assert timed.read_feedback().q.tolist() == plain.read_feedback().q.tolist() == default.read_feedback().q.tolist()
        assert repr(timed.metrics()) == repr(plain.metrics()) == repr(default.metrics())  # NaN: no block let go yet
        assert default.metadata()["servo_engine"] == ("native" if shutil.which(os.environ.get("CXX") or "c++")
                                                      else "python")


def test_the_serial_benchmarks_echo_cannot_beat_the_wire_and_leaves_no_process_behind():
    """bench_serial's floor: a bare echo in a forked child that waits out the byte times of an emulated UART.
    It may be slower than the wire (the machine's wake-ups), never faster; paced, it also counts overruns;
    its child is gone when it returns."""
    import multiprocessing

    import bench_serial

    from hardware import protocol as P

    sp, fb = P.frame_size(P.SETPOINT), P.frame_size(P.FEEDBACK)
    rate = bench_serial.pty_echo(0.3, sp, fb, 115200)
    assert 0 < rate <= P.wire_rate(sp + fb, 115200) * 1.001
    rate, overruns = bench_serial.pty_echo(0.2, sp, fb, period=0.01)
    assert 0 < rate * 0.2 <= 0.2 / 0.01 + 2 and overruns >= 0  # paced at 10 ms: a tick a period (and the first)
    assert multiprocessing.active_children() == []


def test_the_sweep_benchmarks_fast_lane_runs_the_fast_mode(tmp_path, monkeypatch):
    """bench_sweep's fast-against-full figure times the same sweep with --accuracy fast: its runs were made at the
    fast mode's step, the full lane's at the default's (one run each)."""
    import bench_sweep

    monkeypatch.setattr(bench_sweep, "REPEAT", [1])
    sweep = bench_sweep.make_sweep(tmp_path, 1, "twin")
    steps = {}
    for accuracy in ("fast", None):
        out = tmp_path / f"out_{accuracy}"
        wall, inside, cpu = bench_sweep.timed(sweep, out, accuracy=accuracy, workers=1)
        assert 0 < inside < wall
        assert 0.2 < cpu <= 1.0 + 1e-3, "a twin run is its thread's own CPU, but for its waits"
        (meta,) = out.glob("runs/*/log.meta.json")
        steps[accuracy] = json.loads(meta.read_text())["backend"]["physics_step"]
    assert steps == {"fast": 0.002, None: 0.001}
