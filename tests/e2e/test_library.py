"""CI runs the whole scenario library on the twin: every failure reproduced, every fix holds, and the README's
table of them is what these runs measure.

Also: a run folder's ``events.csv`` (written, read back, each kind where a
scenario makes it happen), byte-identical logs for a repeated run, and the
physics step (1 ms against 0.5 ms) moving no library metric by 0.5 mm or more.

Each library scenario runs once per test session (:func:`library_run`), shared by the pytest-xdist workers
through a file lock, and both the expectation test and the README test read that run.
"""
import fcntl
import json
import math

import matplotlib.image as mpimg
import numpy as np
import pytest

from planner import KinematicRobot
from helpers import ROOT
from scenarios import library_table
from scenarios.logs.format import EVENTS_FILE, read_events, read_log
from scenarios.logs.plots import plot_run
from scenarios.runner import run_scenario
from scenarios.schema import library, load_scenario

NAMES = [n for n, _ in library()]
LIBRARY = load_scenario("seed_fixed").path.parent

#: Events a library scenario must produce (beyond a grip and a release per block, which all do).
EVENTS = {"lift_sag_no_lay": {"strike", "knock"}}


def test_every_failure_has_its_controls_and_each_is_a_small_diff_of_it():
    """The controls table's runs are library scenarios; each control extends the failure it controls and
    changes the arm (profile) only, so the plan is the failure's plan."""
    for _, runs in library_table.CONTROLS:
        failure = next(name for arm, name, _ in runs if "(the failure)" in arm or "(the plan as shipped)" in arm)
        assert sum("(the fix" in arm for arm, _, _ in runs) == 1
        for arm, name, _ in runs:
            assert name in NAMES, name
            scn = load_scenario(name)
            if "(the" in arm:
                continue
            assert scn.chain[-2].stem == failure, f"{name} should extend {failure}"
            assert scn.task == load_scenario(failure).task and scn.scene() == load_scenario(failure).scene(), name
            assert scn.expect, f"{name} has no [expect]: its claim could not fail"


def test_every_seed_failure_has_its_fixed_counterpart():
    failures = {"lift_sag_no_lay": "lift_sag_fixed", "drag_no_lift": "drag_fixed",
                "rest_to_rest_line": "rest_to_rest_line_fixed", "loose_pick": "loose_pick_fixed"}
    for bad, good in failures.items():
        assert bad in NAMES and good in NAMES
        assert load_scenario(good).chain[-2].stem == bad, f"{good} should be a small diff of {bad}"
    assert "seed_fixed" in NAMES


@pytest.fixture(scope="session")
def library_run(tmp_path_factory, worker_id):
    """``library_run(name)``: the outcome (as ``RunOutcome.to_dict()``) and run folder of the library scenario
    ``name`` on the twin, run once per session whichever xdist worker asks first."""
    base = tmp_path_factory.getbasetemp()
    root = (base if worker_id == "master" else base.parent) / "library-runs"  # the workers share base.parent
    root.mkdir(exist_ok=True)

    def run(name):
        folder = root / name
        with open(root / f"{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            done = folder / "outcome.json"
            if not done.exists():
                out = run_scenario(load_scenario(name), out=folder, progress=False, plots=False)
                done.write_text(json.dumps(out.to_dict(), default=float))
        return json.loads(done.read_text()), folder

    return run


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_library_scenario_meets_its_expectations_on_the_twin(name, library_run):
    scn = load_scenario(name)
    assert scn.expect, f"{name} has no [expect]: it could not fail"
    out, folder = library_run(name)
    failed = [f"{e['expect']} (actual {e['actual']})" for e in out["expectations"] if e["passed"] is False]
    assert out["fault"] is None, out["fault"]
    assert not [e for e in out["expectations"] if e["passed"] is None], "the twin measures every library metric"
    assert out["passed"], f"{name}: {failed}"
    # the run folder's events agree with the metrics
    events = read_events(folder)
    kinds = [e["kind"] for e in events]
    m = out["metrics"]
    assert kinds.count("grip") == m["grips"] == len(scn.task.picks)
    assert kinds.count("release") == m["grips"] - m["grip_lost"]
    assert kinds.count("grip_lost") == m["grip_lost"] and kinds.count("stall") == m["stall_events"]
    assert ("strike" in kinds) == (m["block_strike_ticks"] > 0)
    assert EVENTS.get(name, set()) <= set(kinds), f"{name}: events {kinds}"
    for e in events:
        if e["kind"] in ("grip", "release"):
            assert e["segment"] == e["kind"], e  # the suction acts in the grip and release dwells


@pytest.mark.slow
def test_the_readme_tables_are_what_the_library_measures(library_run):
    """Every figure of the README's failures-and-fixes and controls tables, rendered from these runs: a change
    that moves one fails here until `python -m scenarios.library_table` writes the tables again."""
    metrics = {name: library_run(name)[0]["metrics"] for name in library_table.scenario_names()}
    text = (ROOT / "README.md").read_text()
    new = library_table.replace_tables(text, metrics)
    assert new == text, ("README.md's tables are not what the library measures; run "
                         f"`python -m scenarios.library_table`:\n{library_table.render_controls(metrics)}")


def test_the_table_writer_needs_its_markers_and_every_run(tmp_path):
    with pytest.raises(ValueError, match=r"no <!-- library-table --> \.\.\. <!-- /library-table --> section"):
        library_table.replace_table("# a README without the table\n", "| t |")
    with pytest.raises(KeyError, match="no metrics for"):
        library_table.render({"seed_fixed": {}})
    text = f"intro\n{library_table.START}\nold\n{library_table.END}\noutro\n"
    assert library_table.replace_table(text, "| new |") == f"intro\n{library_table.START}\n| new |\n" \
                                                            f"{library_table.END}\noutro\n"
    bad = tmp_path / "README.md"
    bad.write_text("no markers\n")
    assert library_table.main(["--readme", str(bad), "--check"]) == 2  # refused before anything runs


class EventfulRobot(KinematicRobot):
    """The ideal robot, with a backend's event list: one event of each kind at set ticks."""

    KINDS = ("grip", "release", "grip_lost", "stall", "strike", "knock")

    def connect(self):
        super().connect()
        self.events, self._ticks = [], 0

    def wait_tick(self):
        super().wait_tick()
        self._ticks += 1
        if self._ticks % 100 == 0 and self._ticks // 100 <= len(self.KINDS):
            kind = self.KINDS[self._ticks // 100 - 1]
            self.events.append({"time": self._ticks * self.control_period, "kind": kind,
                                "block": None if kind == "stall" else 1, "message": f"{kind}, with a comma"})


def test_events_are_written_to_the_run_folder_with_their_segment_and_read_back(tmp_path):
    scn = load_scenario("seed_fixed")
    robot = EventfulRobot(control_period=scn.control_period, q0=scn.task.q0)
    out = run_scenario(scn, robot=robot, out=tmp_path, progress=False, plots=True)
    assert out.files["events"] == tmp_path / EVENTS_FILE
    events = read_events(tmp_path)
    assert [e["kind"] for e in events] == list(EventfulRobot.KINDS)
    assert [e["time"] for e in events] == pytest.approx([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert events[3]["block"] is None and events[0]["block"] == 1
    assert events[0]["message"] == "grip, with a comma"
    # the event at 3.0 s comes from the tick whose command is the plan's sample at 2.99 s: lift->start
    assert [e["segment"] for e in events][:4] == ["q0->lift", "q0->lift", "lift->start", "start->lift"]
    # the joint plot draws them on its time axis: the same plot without events differs
    plain = mpimg.imread(plot_run(read_log(tmp_path), tmp_path / "plain.png"))
    marked = mpimg.imread(plot_run(read_log(tmp_path), tmp_path / "marked.png", events=events))
    assert plain.shape == marked.shape and np.abs(plain - marked).sum() > 100


def test_a_backend_without_events_writes_the_header_alone(tmp_path):
    scn = load_scenario("seed_fixed")
    run_scenario(scn, backend="kinematic", out=tmp_path, progress=False, plots=False)
    assert (tmp_path / EVENTS_FILE).read_text() == "time,kind,block,segment,message\n"
    assert read_events(tmp_path) == []


def _one_block(tmp_path, physics_step):
    """drag_fixed with one block (the cup grips 5 mm low, with the lift point): 18.5 s of plan."""
    path = tmp_path / f"one_block_{physics_step * 1e4:.0f}.toml"
    path.write_text(f'extends = "{(LIBRARY / "drag_fixed.toml").as_posix()}"\nname = "one_block"\n'
                    f"[timing]\nphysics_step = {physics_step}\n[scene]\nblocks = [[0.40, 0.12]]\n")
    return load_scenario(path)


#: Metrics in seconds or physics steps, which a finer step changes by design.
TIME_METRICS = {"physics_steps", "sim_time_s", "duration_s"}


@pytest.mark.slow
def test_repeated_runs_write_identical_logs_and_a_finer_physics_step_moves_no_metric(tmp_path):
    runs = [run_scenario(_one_block(tmp_path, dt), out=tmp_path / f"run{k}", progress=False, plots=False)
            for k, dt in enumerate((0.001, 0.001, 0.0005))]
    for name in ("log.csv", EVENTS_FILE):
        assert (tmp_path / "run0" / name).read_bytes() == (tmp_path / "run1" / name).read_bytes(), name
    a, b = runs[0].metrics, runs[2].metrics
    moved = {}
    for key, va in a.items():
        vb = b[key]
        if isinstance(va, bool) or key in TIME_METRICS or key.startswith("saturated_s_joint"):
            continue  # seconds and step counts, not lengths
        if isinstance(va, float) and math.isnan(va):
            assert math.isnan(vb), key
            continue
        tol = 1.5 if key.endswith("ticks") or "_ticks_" in key else 0.5  # mm, deg, or up to one tick
        if abs(vb - va) >= tol:
            moved[key] = (va, vb)
    print(f"\n1 ms vs 0.5 ms: carried sag {a['sag_carried_mm_max']:.3f} / {b['sag_carried_mm_max']:.3f} mm, "
          f"drag {a['drag_mm']:.3f} / {b['drag_mm']:.3f} mm")
    assert not moved, moved


#: The metrics of the servos and the cup's pose, which the fast mode must keep within 0.5 mm (deg, a ratio
#: point) of the default; those of contacts (drag, placing, knocks, contact ticks) move with the contact
#: solver's step as much in the default itself (1 ms against 0.5 ms: drag by up to 1.3 mm, a knocked block's
#: place by 1.7 mm, contact ticks by 35: docs/twin.md "Fast mode"), and are printed.
SERVO_METRICS = ("sag_mm_max", "sag_mm_steady_max", "sag_carried_mm", "cup_err_mm", "tracking_", "line_speed_ratio",
                 "stall_events", "grip_offset_mm")
FAST_NAMES = [n for n in NAMES if not load_scenario(n).profile().servo.model == "ideal"]


@pytest.mark.slow
@pytest.mark.parametrize("name", FAST_NAMES)
def test_the_fast_mode_keeps_every_verdict_and_the_servo_metrics(name, library_run, tmp_path):
    full, _ = library_run(name)
    path = tmp_path / f"{name}_fast.toml"
    path.write_text(f'extends = "{(LIBRARY / f"{name}.toml").as_posix()}"\n[timing]\naccuracy = "fast"\n')
    fast = run_scenario(load_scenario(path), out=tmp_path / "run", progress=False, plots=False).to_dict()
    assert [(e["metric"], e["passed"]) for e in fast["expectations"]] == \
        [(e["metric"], e["passed"]) for e in full["expectations"]]
    moved, contact, servo = {}, {}, (0.0, None)
    for key, va in full["metrics"].items():
        vb = fast["metrics"][key]
        if isinstance(va, bool) or key in TIME_METRICS or key.startswith("saturated_s_joint"):
            continue
        if isinstance(va, float) and math.isnan(va):
            assert math.isnan(vb), key
            continue
        tol = 1.5 if key.endswith("ticks") or "_ticks_" in key else 0.5
        if key.startswith(SERVO_METRICS) and abs(vb - va) > servo[0]:
            servo = (abs(vb - va), key)
        if abs(vb - va) >= tol:
            (moved if key.startswith(SERVO_METRICS) else contact)[key] = (round(va, 3), round(vb, 3))
    print(f"\n{name}: fast / full wall time {fast['wall_time_s'] / full['wall_time_s']:.2f}; the servo metric "
          f"furthest from the default's: {servo[1]} by {servo[0]:.3f}; contact metrics past 0.5 mm or a tick: {contact}")
    assert not moved, moved
