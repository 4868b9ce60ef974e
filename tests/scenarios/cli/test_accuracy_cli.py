"""``rig run --accuracy``: the twin's fast mode from the command line, and where it cannot apply."""
import json

from helpers import assert_one_line, rig_main, scenario

ONE_BLOCK = "[scene]\nblocks = [[0.40, 0.12]]\n"  # seed_fixed with one block: 18.5 s of plan


def _physics(folder):
    twin = json.loads((folder / "log.meta.json").read_text())["backend"]
    return twin["accuracy"], twin["physics_step"]


def test_accuracy_fast_runs_the_twin_at_its_step_and_full_overrides_the_file(tmp_path, capsys):
    plain = scenario(tmp_path, ONE_BLOCK, name="plain.toml")
    fast = scenario(tmp_path, ONE_BLOCK + '[timing]\naccuracy = "fast"\n', name="fast.toml")
    for path, flag, out, line in ((plain, "fast", "a", "on twin (fast mode): PASS"),
                                  (fast, "full", "b", "on twin: PASS")):
        code, text, err = rig_main(capsys, "run", path, "--accuracy", flag, "--out", tmp_path / out, "--quiet",
                                   "--no-plots")
        assert code == 0 and line in text, (text, err)  # the result line says which mode gave the verdict
    assert _physics(tmp_path / "a") == ("fast", 0.002) and _physics(tmp_path / "b") == ("full", 0.001)


def test_accuracy_is_refused_where_it_cannot_apply_naming_why(tmp_path, capsys):
    code, _, err = rig_main(capsys, "run", "--backend", "kinematic", "--accuracy", "fast", "--out", tmp_path / "k",
                            "--quiet")
    assert code == 2
    assert_one_line(err, "--accuracy sets the twin's physics", "--backend kinematic is not the twin")
    code, _, err = rig_main(capsys, "run", "--sdk", "no_such_module:make", "--accuracy", "fast", "--out",
                            tmp_path / "k", "--quiet")
    assert code == 2
    assert_one_line(err, "--sdk no_such_module:make (the vendor backend) is not the twin")
    p = scenario(tmp_path, ONE_BLOCK + "[timing]\nphysics_step = 0.0005\n", name="step.toml")
    code, _, err = rig_main(capsys, "run", p, "--accuracy", "fast", "--out", tmp_path / "s", "--quiet")
    assert code == 2
    assert_one_line(err, f"{p}:", "timing.physics_step", "--accuracy fast sets the physics step (2 ms)",
                    "asks for 0.0005 s")
    p = scenario(tmp_path, ONE_BLOCK + "[timing]\ncontrol_period = 0.005\n", name="period.toml")
    code, _, err = rig_main(capsys, "run", p, "--accuracy", "fast", "--out", tmp_path / "c", "--quiet")
    assert code == 2
    assert_one_line(err, f"{p}:", "timing.control_period", "the control period 0.005 s must be a whole number")
    assert not any((tmp_path / d).exists() for d in ("k", "s", "c"))
