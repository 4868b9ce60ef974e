import textwrap

import numpy as np
import pytest

from scenarios import ScenarioFileError
from scenarios.schema import find_scenario, library, load_scenario


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_library_scenarios_all_load():
    names = [n for n, _ in library()]
    assert "seed_fixed" in names
    for n in names:
        scn = load_scenario(n)
        assert scn.name == n and scn.description


def test_seed_fixed_matches_arm_md_layout():
    scn = load_scenario("seed_fixed")
    t = scn.task
    assert t.picks == ((0.40, 0.12), (0.40, -0.12))
    assert t.pick_z == pytest.approx(0.15) and t.place_z == pytest.approx(0.20)
    assert t.slot_a == (0.15, 0.35, 0.20) and t.slot_b == (-0.15, 0.35, 0.20)
    assert t.place_xy == (-0.35, 0.0) and t.lift and t.lay and t.line_ends == "velocity"
    assert scn.control_period == 0.01 and scn.physics_step == 0.001


def test_extends_changes_one_knob_and_resolves_relative(tmp_path):
    write(tmp_path, "base.toml", """
        name = "base"
        [task]
        lift_height = 0.06
        [expect]
        smooth = true
    """)
    p = write(tmp_path, "child.toml", """
        extends = "base.toml"
        name = "child"
        [task]
        lay = false
        [task.durations]
        line = 4.0
    """)
    scn = load_scenario(p)
    assert scn.task.lift_height == 0.06 and not scn.task.lay and scn.task.durations["line"] == 4.0
    assert [e.metric for e in scn.expect] == ["smooth"]  # inherited: the child has no [expect]
    q = write(tmp_path, "grandchild.toml", 'extends = "child.toml"\n[expect]\ndrag_mm = "== 0"\n')
    assert [e.metric for e in load_scenario(q).expect] == ["drag_mm"]  # replaced whole, not merged
    assert [c.name for c in scn.chain] == ["base.toml", "child.toml"]


def test_extends_a_library_scenario(tmp_path):
    p = write(tmp_path, "mine.toml", 'extends = "seed_fixed"\nname = "mine"\n[task]\nlift = false\n')
    scn = load_scenario(p)
    assert not scn.task.lift and scn.task.lay


def test_scene_layout_feeds_the_task_unless_the_task_overrides(tmp_path):
    p = write(tmp_path, "s.toml", """
        [scene]
        blocks = [[0.41, 0.12], [0.40, -0.12]]
        pad_top = 0.12
        [task]
        picks = [[0.40, 0.12], [0.40, -0.12]]
    """)
    scn = load_scenario(p)
    assert scn.task.picks[0] == (0.40, 0.12)      # the cup expects the nominal spot
    assert scn.scene().blocks[0] == (0.41, 0.12)  # the block really is 10 mm off
    assert scn.task.place_z == pytest.approx(0.17)


def test_per_block_waypoints(tmp_path):
    p = write(tmp_path, "w.toml", "[task]\nlay = [true, false]\n")
    assert load_scenario(p).task.lay == (True, False)
    bad = write(tmp_path, "b.toml", "[task]\nlay = [true]\n")
    with pytest.raises(ScenarioFileError, match="one flag per block") as e:
        load_scenario(bad)
    assert e.value.key == "task.lay"


def test_degrees_variants(tmp_path):
    p = write(tmp_path, "d.toml", "[task]\nplace_yaw_deg = 90\ncup_rpy_deg = [180, 0, -90]\n")
    scn = load_scenario(p)
    assert scn.task.place_yaw == pytest.approx(np.pi / 2)
    assert scn.task.cup_rpy == pytest.approx((np.pi, 0, -np.pi / 2))


@pytest.mark.parametrize("text,key,line,words", [
    ('[task]\nlfit = true\n', "task.lfit", 2, "unknown key"),
    ('colour = "red"\n', "colour", 1, "unknown key"),
    ('[task]\nlift = "yes"\n', "task.lift", 2, "expected true or false"),
    ('[task]\nlift_height = -0.05\n', "task.lift_height", 2, "positive"),
    ('[task.durations]\nline = 0\n', "task.durations.line", 2, "positive number of s"),
    ('[task.durations]\nwarp = 1.0\n', "task.durations.warp", 2, "unknown arrow"),
    ('[timing]\ncontrol_period = 0.01\nphysics_step = 0.003\n', "timing.physics_step", 3, "whole number"),
    ('[timing]\naccuracy = "quick"\n', "timing.accuracy", 2, "expected one of ['full', 'fast'], got 'quick'"),
    ('[timing]\naccuracy = "fast"\nphysics_step = 0.0005\n', "timing.physics_step", 3,
     "accuracy 'fast' sets the physics step (2 ms); physics_step = 0.0005 s asks for another: drop it, or (to "
     "override a file this one extends) set physics_step = 0.001 beside the accuracy"),
    ('[timing]\naccuracy = "fast"\nphysics_step = true\n', "timing.physics_step", 3, "positive number of s"),
    ('[timing]\ncontrol_period = 0.005\naccuracy = "fast"\n', "timing.accuracy", 3, "steps the physics at 2 ms"),
    ('[backend]\nkind = "mujoco"\n', "backend.kind", 2, "expected one of"),
    ('[expect]\nmax_sag_mm = "about 2"\n', "expect.max_sag_mm", 2, "expected a bound"),
    ('[task]\npicks = [[0.4]]\n', "task.picks", 2, "list of [x, y]"),
    ('[task]\nline_ends = "stop"\n', "task.line_ends", 2, "expected one of"),
    ('[scene]\nblock_mass = -1\n', "scene.block_mass", 2, "positive"),
    ('profile = "feeble"\n', "profile", 1, "feeble"),
    ('[profile]\nextends = "nominal"\n[profile.servo]\nkp = -5\n', "profile.servo.kp", 4, "must be > 0"),
    # found by the planner's Task and the twin's description, whose errors say which field
    ('[task]\nlift_height = 0.05\nline_samples = 1\n', "task.line_samples", 3, "expected between 2 and 100000, got 1"),
    ('[scene]\npad_top = 0.2\ngoals = [[0, 0, 0.2]]\n', "scene.goals", 3, "1 goals for 2 blocks"),
    ('[profile.links]\ninertia = [[1, 1]]\n', "profile.links.inertia", 2, "expected 6 rows"),
])
def test_each_mistake_names_file_key_and_line(tmp_path, text, key, line, words):
    p = write(tmp_path, "bad.toml", text)
    with pytest.raises(ScenarioFileError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert str(p) in msg and key in msg and words in msg
    assert e.value.line == line


def test_the_fast_mode_is_a_timing_key_the_twin_runs_at_its_step(tmp_path):
    from scenarios.runner import make_robot

    scn = load_scenario(write(tmp_path, "f.toml", 'extends = "seed_fixed"\n[timing]\naccuracy = "fast"\n'))
    assert (scn.accuracy, scn.physics_step) == ("fast", 0.002)
    robot = make_robot(scn, "twin")
    assert (robot.accuracy, robot.physics_step) == ("fast", 0.002)
    assert load_scenario("seed_fixed").accuracy == "full" and make_robot(load_scenario("seed_fixed"), "twin").physics_step == 0.001
    # the fast step itself may be stated; the ideal control keeps 1 ms, so its tick need not be 2 ms steps;
    # on another backend the twin's accuracy does not constrain the tick
    stated = write(tmp_path, "s.toml", 'extends = "seed_fixed"\n[timing]\nphysics_step = 0.002\naccuracy = "fast"\n')
    assert load_scenario(stated).physics_step == 0.002
    ideal = load_scenario(write(tmp_path, "i.toml", 'extends = "seed_fixed_ideal"\n[timing]\naccuracy = "fast"\n'
                                                     "control_period = 0.003\n"))
    assert ideal.physics_step == 0.001 and make_robot(ideal, "twin").physics_step == 0.001
    kin = load_scenario(write(tmp_path, "k.toml", 'extends = "seed_fixed"\n[backend]\nkind = "kinematic"\n'
                                                   '[timing]\naccuracy = "fast"\ncontrol_period = 0.005\n'))
    assert kin.control_period == 0.005
    # a parent's physics step is named in the parent, with the override that lets the child ask for fast
    write(tmp_path, "parent.toml", 'extends = "seed_fixed"\n[timing]\nphysics_step = 0.0005\n')
    with pytest.raises(ScenarioFileError, match=r"parent.toml:3: timing.physics_step: .*set physics_step = 0.001 "
                                                r"beside the accuracy"):
        load_scenario(write(tmp_path, "child.toml", 'extends = "parent.toml"\n[timing]\naccuracy = "fast"\n'))
    assert load_scenario(write(tmp_path, "child.toml", 'extends = "parent.toml"\n[timing]\naccuracy = "fast"\n'
                                                        "physics_step = 0.001\n")).physics_step == 0.002


def test_error_in_a_parent_file_names_the_parent(tmp_path):
    parent = write(tmp_path, "parent.toml", "[task]\nvia_path = \"spline\"\n")
    child = write(tmp_path, "child.toml", 'extends = "parent.toml"\n')
    with pytest.raises(ScenarioFileError) as e:
        load_scenario(child)
    assert e.value.path == parent.resolve() and e.value.line == 2


def test_extends_loop_and_missing_parent(tmp_path):
    write(tmp_path, "a.toml", 'extends = "b.toml"\n')
    b = write(tmp_path, "b.toml", 'extends = "a.toml"\n')
    with pytest.raises(ScenarioFileError, match="loops back"):
        load_scenario(b)
    c = write(tmp_path, "c.toml", 'extends = "nowhere.toml"\n')
    with pytest.raises(ScenarioFileError, match="no such scenario"):
        load_scenario(c)


def test_invalid_toml_and_missing_file(tmp_path):
    p = write(tmp_path, "broken.toml", "[task\nlift = true\n")
    with pytest.raises(ScenarioFileError, match="not valid TOML"):
        load_scenario(p)
    with pytest.raises(ScenarioFileError, match="rig list"):
        find_scenario("no_such_scenario")


def test_expect_parsing(tmp_path):
    p = write(tmp_path, "e.toml", '[expect]\ndrag_mm = "== 0"\nsag = "<= 2.5"\nbig = ">= 1e1"\nsmooth = true\n'
                                  'band = "in [10, 20]"\n')
    ex = {e.metric: e for e in load_scenario(p).expect}
    assert ex["drag_mm"].holds(0.0) and not ex["drag_mm"].holds(0.1)
    assert ex["sag"].holds(2.5) and not ex["sag"].holds(2.51)
    assert ex["big"].holds(10) and not ex["big"].holds(9.9)
    assert ex["smooth"].holds(True) and not ex["smooth"].holds(False)
    assert not ex["sag"].holds(float("nan"))
    assert ex["band"].holds(10) and ex["band"].holds(20) and not ex["band"].holds(20.1) and not ex["band"].holds(9)
    assert str(ex["band"]) == "band in [10, 20]"
    bad = write(tmp_path, "r.toml", '[expect]\nband = "in [20, 10]"\n')
    with pytest.raises(ScenarioFileError, match="empty"):
        load_scenario(bad)
