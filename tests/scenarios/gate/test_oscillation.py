"""The gate's oscillation check and the measured motion it gates: a synthetic shake at A fails it, the same
plan without the shake passes, and on the twin the rest-to-rest line stops and shakes where its fix does not."""
import dataclasses

import numpy as np
import pytest

from helpers import rig
from planner import build_plan
from scenarios.gate import GateBounds, check_samples
from scenarios.gate.measures import turn_backs
from scenarios.runner import run_scenario
from scenarios.schema import load_scenario


@pytest.fixture(scope="module")
def samples():
    return build_plan().sample(0.01)


def ringing(t, t0, amplitude_deg=1.0, freq_hz=5.0, decay_s=0.3):
    """A decaying 5 Hz shake of joint 1 starting at ``t0`` (rad), what a servo rings with after a stop: 1 deg
    (6 mm at the cup) swings the joint's speed by 30 deg/s, more than it moves at A, so it turns back."""
    dt = np.clip(t - t0, 0.0, None)
    return np.where(t >= t0, np.radians(amplitude_deg) * np.exp(-dt / decay_s) * np.sin(2 * np.pi * freq_hz * dt), 0.0)


def test_turn_backs_count_swings_across_the_hysteresis_only():
    t = np.arange(0, 1, 0.01)
    v = np.column_stack([10 * np.sin(2 * np.pi * 3 * t),        # three periods: five turns
                         1.5 * np.sin(2 * np.pi * 3 * t),       # under the 2 deg/s hysteresis: none
                         np.linspace(5, -5, t.size)])           # one planned reversal
    assert turn_backs(v, 2.0).tolist() == [5, 0, 1]


def test_a_shake_at_A_fails_the_oscillation_check_and_the_same_plan_without_it_passes(samples):
    s = samples
    labels = s.labels
    k_a = int(np.flatnonzero((labels == "A=>B") & (s.block == 1))[0])
    clean = check_samples(s.t, s.q, labels, s.control_period, block=s.block, source="measured")
    assert all(f.passed for f in clean.select(check="oscillation")), clean.text()
    q = s.q.copy()
    q[:, 0] += ringing(s.t, s.t[k_a] - 0.05)
    shaken = check_samples(s.t, q, labels, s.control_period, block=s.block, source="measured")
    bad = shaken.select(check="oscillation", passed=False)
    assert [(f.segment, f.block, f.joint) for f in bad] == [("lift->A | A=>B", 1, 1)], shaken.text()
    assert bad[0].value > GateBounds().oscillation_turns_max and "turns back" in bad[0].message()
    # the arm does not stop: it is the shake, not a stall, that fails
    assert all(f.passed for f in shaken.select(check="stall"))


def test_a_shake_within_the_bound_passes(samples):
    s = samples
    k_a = int(np.flatnonzero((s.labels == "A=>B") & (s.block == 1))[0])
    q = s.q.copy()
    q[:, 0] += ringing(s.t, s.t[k_a] - 0.05, amplitude_deg=0.03)  # swings under 2 deg/s
    rep = check_samples(s.t, q, s.labels, s.control_period, block=s.block, source="measured")
    assert all(f.passed for f in rep.select(check="oscillation"))


def test_oscillation_bounds_are_validated():
    from scenarios.gate import GateError

    for name in ("oscillation_turns_max", "oscillation_window_s", "oscillation_speed_deg_s",
                 "oscillation_smoothing_s"):
        with pytest.raises(GateError, match=f"GateBounds.{name}"):
            GateBounds(**{name: -1.0})


def _one_block(name):
    scn = load_scenario(name)
    return dataclasses.replace(scn, task=scn.task.replace(picks=scn.task.picks[:1]))


@pytest.mark.slow
@pytest.mark.parametrize("name, shakes", [("rest_to_rest_line", True), ("rest_to_rest_line_fixed", False)])
def test_rig_check_judges_the_twins_measured_stop_and_shake(name, shakes, tmp_path):
    """One block of each scenario on the twin; ``rig check LOG`` on its run folder."""
    out = run_scenario(_one_block(name), out=tmp_path / name, progress=False, plots=False)
    assert out.fault is None
    r = rig("check", str(tmp_path / name))
    if shakes:
        assert r.returncode == 1, r.stdout
        for point in ("lift->A | A=>B", "A=>B | B->lay"):  # at A and at B
            assert f"FAIL stall [measured] block 1 {point}" in r.stdout, r.stdout
            assert f"FAIL oscillation [measured] block 1 {point} joint1" in r.stdout, r.stdout
    else:
        assert r.returncode == 0, r.stdout
        assert "FAIL" not in r.stdout
