"""A sweep in the fast mode: the sweep file's ``accuracy``, ``rig sweep --accuracy``, and the summary saying it."""
import json

import pytest

from helpers import DATA
from scenarios.errors import ScenarioError
from scenarios.schema import load_scenario
from scenarios.sweep import SweepError, SweepFileError, load_sweep, run_sweep, summary_text

BASE = DATA / "sweep_sag_base.toml"
GRID = '[grid]\n"profile.joint2.tau_max" = [3.0, 6.0]\n'


def sweep_file(tmp_path, head="", body=GRID, base=BASE, name="s"):
    p = tmp_path / f"{name}.toml"
    p.write_text(f'base = "{base}"\nseed = 3\n{head}\n{body}')
    return p


def fast_base(tmp_path, step="0.002"):
    """The base, asking for the fast mode itself (and, as it may, stating the fast mode's 2 ms step)."""
    p = tmp_path / "fast_base.toml"
    p.write_text(f'extends = "{BASE}"\n[timing]\naccuracy = "fast"\nphysics_step = {step}\n')
    return p


def timings(sweep):
    return [(s.accuracy, s.physics_step) for s in
            (load_scenario(sweep.base_path, overrides=r.overrides) for r in sweep.runs)]


def test_the_sweeps_accuracy_is_every_runs_and_makes_other_runs(tmp_path):
    fast = load_sweep(sweep_file(tmp_path, 'accuracy = "fast"'))
    assert timings(fast) == [("fast", 0.002)] * 2
    assert (fast.mode, fast.on) == ("fast", "twin (fast mode)")
    plain = load_sweep(sweep_file(tmp_path, name="plain"))
    assert timings(plain) == [("full", 0.001)] * 2 and plain.on == "twin"
    # another accuracy is another outcome, so another run id: a folder of full runs is not resumed as fast ones
    assert not {r.run_id for r in fast.runs} & {r.run_id for r in plain.runs}
    # the command line's overrides the file's; asking for what the base has anyway changes nothing, not even the ids
    full = load_sweep(sweep_file(tmp_path, 'accuracy = "fast"', name="over"), accuracy="full")
    assert timings(full) == [("full", 0.001)] * 2 and full.mode == "full"
    assert [r.run_id for r in full.runs] == [r.run_id for r in load_sweep(plain.path, accuracy="full").runs]
    assert [r.run_id for r in full.runs] == [r.run_id for r in plain.runs]


def test_a_fast_base_is_said_and_at_full_accuracy_steps_at_1_ms(tmp_path):
    base = fast_base(tmp_path)
    own = load_sweep(sweep_file(tmp_path, base=base))
    assert timings(own) == [("fast", 0.002)] * 2 and own.on == "twin (fast mode)"
    # the 2 ms the base states is the fast mode's: held at full accuracy it would be the explicit servo at 2 ms
    full = load_sweep(sweep_file(tmp_path, base=base), accuracy="full")
    assert timings(full) == [("full", 0.001)] * 2 and full.on == "twin"


def test_an_axis_on_the_accuracy_is_per_run(tmp_path):
    s = load_sweep(sweep_file(tmp_path, body='[grid]\n"timing.accuracy" = ["full", "fast"]\n'))
    assert timings(s) == [("full", 0.001), ("fast", 0.002)]
    assert s.mode == "per run" and s.on == "twin (accuracy per run: timing.accuracy)"


def test_on_the_kinematic_backend_there_is_no_accuracy(tmp_path):
    s = load_sweep(sweep_file(tmp_path, 'backend = "kinematic"\naccuracy = "fast"'))
    assert s.mode is None and s.on == "kinematic"
    assert all("timing" not in r.overrides for r in s.runs)
    with pytest.raises(SweepError, match=r"--accuracy sets the twin's physics, and this sweep runs on the "
                                         r"kinematic backend \(--backend kinematic\): drop --accuracy, or run "
                                         r"--backend twin"):
        load_sweep(sweep_file(tmp_path), backend="kinematic", accuracy="fast")
    kin = sweep_file(tmp_path, 'backend = "kinematic"', name="kin")
    with pytest.raises(SweepError, match=rf"kinematic backend \(the backend key of {kin}\)"):
        load_sweep(kin, accuracy="full")


BAD = [
    ('accuracy = "quick"', GRID, None, "accuracy", "expected one of ['full', 'fast']"),
    ('accuracy = "fast"', '[grid]\n"timing.accuracy" = ["full", "fast"]\n', None, "grid.timing.accuracy",
     "sweeps the twin's accuracy, which the sweep's accuracy key sets for every run ('fast'): drop one"),
    ("", '[grid]\n"timing.accuracy" = ["full", "fast"]\n', "fast", "grid.timing.accuracy",
     "which --accuracy sets for every run ('fast')"),
    ('accuracy = "fast"', '[grid]\n"timing.physics_step" = [0.001, 0.002]\n', None, "grid.timing.physics_step",
     "every run is in the twin's fast mode (the sweep's accuracy key), which sets the physics step itself (2 ms"),
    ("", '[grid]\n"timing.physics_step" = [0.001, 0.002]\n', "fast", "grid.timing.physics_step",
     "fast mode (--accuracy)"),
    # a file's bad value is named though --accuracy would override it
    ('accuracy = "FAST"', GRID, "full", "accuracy", "got 'FAST'"),
    # a fast base refuses a control period of 5 ms (no whole number of 2 ms steps): that axis's value is named
    ("", '[grid]\n"timing.control_period" = [0.01, 0.005]\n', "fast-base", "grid.timing.control_period",
     "value 0.005 makes an invalid"),
    # a run invalid whatever the accuracy is named at the axis that makes it so, not at the accuracy
    ('accuracy = "fast"', '[grid]\n"timing.control_period" = [0.01, 0.0105]\n', None, "grid.timing.control_period",
     "value 0.0105 makes an invalid"),
]


@pytest.mark.parametrize("head,body,flag,key,text", BAD, ids=[f"{b[3]}:{b[4][:16]}" for b in BAD])
def test_a_bad_accuracy_names_the_file_the_key_and_what_was_expected(tmp_path, head, body, flag, key, text):
    base = fast_base(tmp_path) if flag == "fast-base" else BASE
    p = sweep_file(tmp_path, head, body, base=base)
    with pytest.raises(SweepFileError) as ei:
        load_sweep(p, accuracy=None if flag == "fast-base" else flag)
    msg = str(ei.value)
    assert isinstance(ei.value, ScenarioError)
    assert msg.startswith(str(p.resolve())) and f": {key}: " in msg and text in msg, msg


def test_a_base_that_cannot_run_fast_is_named_at_the_accuracy(tmp_path):
    """A base with a 0.5 ms step of its own: the accuracy is what makes the run invalid, and the error says so, at
    the file's key or at the flag (which is no key of the file)."""
    base = tmp_path / "fine.toml"
    base.write_text(f'extends = "{BASE}"\n[timing]\nphysics_step = 0.0005\n')
    p = sweep_file(tmp_path, 'description = "the accuracy = fast case"', base=base)
    with pytest.raises(SweepError) as ei:
        load_sweep(p, accuracy="fast")
    msg = str(ei.value)
    assert not isinstance(ei.value, SweepFileError), msg
    assert msg.startswith(f"{p}: --accuracy 'fast' makes the run with {{'profile.joint2.tau_max': 3.0}} an "
                          "invalid") and "physics_step = 0.0005" in msg, msg
    q = sweep_file(tmp_path, 'accuracy = "fast"', base=base, name="key")
    with pytest.raises(SweepFileError, match=r"key.toml:3: accuracy: 'fast' makes the run with .*physics_step = "
                                             r"0.0005"):
        load_sweep(q)


def test_a_run_the_accuracy_makes_invalid_names_the_flag_and_the_run(tmp_path):
    """A 5 ms control period is fine at full accuracy and no whole number of the fast mode's 2 ms steps."""
    p = sweep_file(tmp_path, body='[grid]\n"timing.control_period" = [0.01, 0.005]\n')
    with pytest.raises(SweepError, match=r"--accuracy 'fast' makes the run with \{'timing.control_period': 0.005\} "
                                         r"an invalid .* the control period 0.005 s must be a whole number"):
        load_sweep(p, accuracy="fast")


def test_the_base_need_not_be_valid_without_the_sweeps_values(tmp_path):
    """A base whose 3 ms step only the sweep's axis makes valid: the accuracy reads what the base asks for, it does
    not validate the base on its own."""
    base = tmp_path / "three.toml"
    base.write_text(f'extends = "{BASE}"\n[timing]\nphysics_step = 0.003\n')
    s = load_sweep(sweep_file(tmp_path, body='[grid]\n"timing.physics_step" = [0.001, 0.002]\n', base=base),
                   accuracy="full")
    assert timings(s) == [("full", 0.001), ("full", 0.002)] and s.mode == "full"


def test_cli_accuracy(tmp_path, capsys):
    from scenarios.cli.main import main

    p = sweep_file(tmp_path)
    assert main(["sweep", str(p), "--dry-run", "--accuracy", "fast"]) == 0
    assert "on twin (fast mode)" in capsys.readouterr().out
    assert main(["sweep", str(p), "--dry-run", "--json", "--accuracy", "fast"]) == 0
    assert json.loads(capsys.readouterr().out)["accuracy"] == "fast"
    assert main(["sweep", str(p), "--dry-run", "--backend", "kinematic", "--accuracy", "fast"]) == 2
    assert "--accuracy sets the twin's physics" in capsys.readouterr().err
    with pytest.raises(SystemExit) as ei:
        main(["sweep", str(p), "--accuracy", "quick"])
    assert ei.value.code == 2


def test_a_fast_sweep_runs_fast_and_says_so(tmp_path):
    """One twin run: its log was made at the fast mode's step, and the summary, its text and the plan say fast."""
    s = load_sweep(sweep_file(tmp_path, 'accuracy = "fast"', '[grid]\n"profile.joint2.tau_max" = [6.0]\n'))
    res = run_sweep(s, out=tmp_path / "out", workers=1, progress=False, plots=False)
    assert res.counts["error"] == 0 and res.counts["lost"] == 0
    summary = json.loads((res.out / "summary.json").read_text())
    assert summary["accuracy"] == "fast" and json.loads((res.out / "plan.json").read_text())["accuracy"] == "fast"
    assert "1 runs on twin (fast mode)" in summary_text(res)
    meta = json.loads((res.out / "runs" / s.runs[0].run_id / "log.meta.json").read_text())
    assert (meta["backend"]["accuracy"], meta["backend"]["physics_step"]) == ("fast", 0.002)
