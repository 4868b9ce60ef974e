"""Sweep sizes are bounded before anything is expanded (issue 14): a grid's ``num`` like its ``step``,
random draws, the runs in all; a big sweep asks for ``--yes``; checking its runs shows progress."""
import pytest

from scenarios.cli.main import main
from scenarios.sweep.parse import CONFIRM_RUNS, MAX_AXIS_VALUES


def sweep_file(tmp_path, body):
    p = tmp_path / "sw.toml"
    p.write_text('base = "seed_fixed"\nbackend = "kinematic"\n' + body)
    return p


def one_line(err):
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("rig:")]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("axis, words", [
    ("{start = 0.01, stop = 0.1, num = 100000000000}", ["num", str(MAX_AXIS_VALUES), "sw.toml:4"]),  # bug 14
    ("{start = 0.0, stop = 1e300, step = 1e-300}", ["step", str(MAX_AXIS_VALUES)]),
])
def test_an_axis_of_too_many_values_is_refused_naming_key_and_bound(tmp_path, capsys, axis, words):
    p = sweep_file(tmp_path, f'[grid]\n"task.lift_height" = {axis}\n')
    assert main(["sweep", str(p), "--dry-run"]) == 2
    line = one_line(capsys.readouterr().err)
    for w in words + ["grid.task.lift_height"]:
        assert w in line, line


def test_a_million_runs_are_refused_and_random_draws_are_bounded(tmp_path, capsys):
    p = sweep_file(tmp_path, '[grid]\n"task.lift_height" = {start = 0.01, stop = 0.1, num = 1000}\n'
                             '"task.lay_height" = {start = 0.01, stop = 0.1, num = 1000}\n')
    assert main(["sweep", str(p), "--dry-run"]) == 2
    assert "1000000 runs; at most 100000" in one_line(capsys.readouterr().err)
    p = sweep_file(tmp_path, '[random]\nn = 100000000000\n"scene.block_mass" = {dist = "uniform", low = 0.04, '
                             'high = 0.1}\n')
    assert main(["sweep", str(p), "--dry-run"]) == 2
    assert "random.n" in one_line(capsys.readouterr().err)


def test_a_sweep_over_the_confirmation_size_asks_for_yes(tmp_path, capsys):
    p = sweep_file(tmp_path, '[grid]\n"task.lift_height" = {start = 0.01, stop = 0.1, num = 101}\n'
                             f'"task.lay_height" = {{start = 0.01, stop = 0.1, num = {CONFIRM_RUNS // 100}}}\n')
    assert main(["sweep", str(p), "--workers", "1", "--out", str(tmp_path / "out")]) == 2
    line = one_line(capsys.readouterr().err)
    assert f"{101 * (CONFIRM_RUNS // 100)} runs, more than {CONFIRM_RUNS}: pass --yes" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_checking_the_runs_of_a_big_sweep_shows_progress(tmp_path, capsys):
    p = sweep_file(tmp_path, '[grid]\n"task.lift_height" = {start = 0.01, stop = 0.1, num = 500}\n')
    assert main(["sweep", str(p), "--dry-run"]) == 0
    out, err = capsys.readouterr()
    assert "500 runs" in out
    assert "checking runs" in err and "500/500 runs" in err
