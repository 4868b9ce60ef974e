"""The CI smoothness gate: the default plan passes, the rest-to-rest line fails on the stall at A and B."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from helpers import kinematic_log

from planner import DEFAULT_ARM, ArmModel, KinematicRobot, build_plan, default_task, run_plan
from planner.trajectory import Quintic
from scenarios.errors import ScenarioError
from scenarios.logs.format import LogWriter, read_log
from scenarios.gate import (CHECKS, GateBounds, GateError, check_log, check_plan, check_samples, ldlj, smooth,
                            sparc)

Q = [f"q_{j}" for j in range(1, 7)]


@pytest.fixture(scope="module")
def default_plan():
    return build_plan()


@pytest.fixture(scope="module")
def rest_plan():
    return build_plan(default_task().replace(line_ends="rest"))


@pytest.fixture(scope="module")
def kin_log(tmp_path_factory, default_plan):
    return kinematic_log(tmp_path_factory.mktemp("gate") / "log.csv", default_plan)


def test_default_plan_passes(default_plan):
    rep = check_plan(default_plan)
    assert rep.passed, rep.text()
    assert rep.failures == []
    checks = {f.check for f in rep.findings}
    assert checks == set(CHECKS)
    # the joins at A and B keep the line's speed (0.30 m in 3 s = 100 mm/s)
    joins = rep.select(check="stall")
    at = {(f.block, f.segment) for f in joins}
    assert (1, "lift->A | A=>B") in at and (2, "A=>B | B->lay") in at
    for f in joins:
        assert f.value == pytest.approx(100.0, abs=5.0)
    assert "PASSED" in rep.text()


def test_rest_to_rest_line_fails_on_the_stall_at_A_and_B(rest_plan):
    rep = check_plan(rest_plan)
    assert not rep.passed
    assert {f.check for f in rep.failures} == {"stall"}
    joins = {(f.block, f.segment): f for f in rep.failures if "|" in f.segment}
    assert set(joins) == {(b, s) for b in (1, 2) for s in ("lift->A | A=>B", "A=>B | B->lay")}
    for (b, seg), f in joins.items():
        assert f.value < 1.0  # mm/s: the arm stops
        assert f.bound == 10.0
        line = next(s for s in rest_plan.segments if s.name == "A=>B" and s.block == b)
        t_join = line.t1 if seg.startswith("A=>B") else line.t0
        assert abs(f.time - t_join) <= 0.02
    text = rep.text()
    assert "FAILED" in text and "must not stop at A" in text and "must not stop at B" in text
    assert "t=6.500 s" in text and "t=9.500 s" in text


def test_stall_check_uses_the_task_labels_without_lift_and_lay():
    rep = check_plan(build_plan(default_task().replace(line_ends="rest", lift=False, lay=False)))
    segs = {f.segment for f in rep.failures if "|" in f.segment}
    assert segs == {"start->A | A=>B", "A=>B | B->end"}


def test_hand_made_jerk_spike(default_plan):
    s = default_plan.sample(0.01)
    q = s.q.copy()
    k = int(np.searchsorted(s.t, 8.0))
    q[k, 2] += np.radians(0.02)  # a 0.02 deg blip on joint 3 in the middle of block 1's line
    rep = check_samples(s.t, q, s.labels, 0.01, block=s.block)
    assert not rep.passed
    fails = [f for f in rep.failures if f.check == "jerk_peak"]
    assert len(fails) == 1
    f = fails[0]
    assert (f.segment, f.block, f.joint) == ("A=>B", 1, 3)
    assert abs(f.time - 8.0) <= 0.03
    assert f.value > 10 * f.bound
    # a blip this small stays inside the velocity and acceleration limits
    assert not [x for x in rep.failures if x.check.endswith("_limit")]
    assert "jerk_peak" in rep.text() and "joint3" in rep.text()


def _two_segments(jump_deg_s):
    """Joint 1 moves 20 deg then 20 deg more; the second segment starts ``jump`` deg/s faster."""
    q0, q1, q2, v, jump = np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6)
    q1[0], q2[0], v[0], jump[0] = np.radians(20.0), np.radians(40.0), np.radians(10.0), np.radians(jump_deg_s)
    a = Quintic(q0, q1, 3.0, v1=v)
    b = Quintic(q1, q2, 3.0, v0=v + jump)
    dt = 0.01
    ta, tb = np.arange(0, 300) * dt, np.arange(0, 301) * dt
    q = np.vstack([a.evaluate(ta)[0], b.evaluate(tb)[0]])
    t = np.arange(q.shape[0]) * dt
    labels = np.array(["first"] * 300 + ["second"] * 301, dtype=object)
    return t, q, labels


def test_velocity_discontinuity_at_a_join():
    t, q, labels = _two_segments(3.0)
    rep = check_samples(t, q, labels, 0.01)
    f = [x for x in rep.failures if x.check == "velocity_continuity"]
    assert len(f) == 1
    assert f[0].segment == "first | second" and f[0].joint == 1
    assert f[0].value == pytest.approx(3.0, abs=0.1)
    assert f[0].time == pytest.approx(3.0)
    # 3 deg/s in one tick is 300 deg/s^2: inside the acceleration limit, so only the join check sees it
    assert not rep.select(check="acceleration_limit", passed=False)
    ok = check_samples(*_two_segments(1.0), 0.01)
    assert ok.select(check="velocity_continuity")[0].passed
    assert ok.select(check="velocity_continuity")[0].value == pytest.approx(1.0, abs=0.1)


def test_limit_violations_come_from_the_lab_checker(default_plan):
    s = default_plan.sample(0.01)
    q = s.q.copy()
    m = s.labels == "lay->q0"
    q[m, 0] *= 1.3  # a faster return: joint 1 over 100 deg/s
    rep = check_samples(s.t, q, s.labels, 0.01, block=s.block)
    v = rep.select(check="velocity_limit", passed=False)
    assert v and all(f.segment == "lay->q0" and f.joint == 1 for f in v)
    assert all(f.value > 100.0 and f.bound == 100.0 for f in v)


def test_junit_round_trip(rest_plan, tmp_path):
    rep = check_plan(rest_plan)
    path = rep.to_junit(tmp_path / "junit" / "gate.xml")
    root = ET.parse(path).getroot()
    assert root.tag == "testsuites"
    cases = root.findall(".//testcase")
    keys = {(f.source, f.check, f.block, f.segment) for f in rep.findings}
    assert len(cases) == len(keys) == int(root.get("tests"))
    failed = [c for c in cases if c.find("failure") is not None]
    assert len(failed) == int(root.get("failures")) == 6
    assert {c.get("classname") for c in failed} == {"smoothness.plan.stall"}
    names = {c.get("name") for c in failed}
    assert "block 1: lift->A | A=>B" in names and "block 2: A=>B | B->lay" in names
    msg = failed[0].find("failure").get("message")
    assert "stall" in msg and "mm/s" in msg
    ok = check_plan(build_plan()).to_junit(tmp_path / "ok.xml")
    assert int(ET.parse(ok).getroot().get("failures")) == 0


def test_log_checks_commanded_and_measured(kin_log, tmp_path, rng):
    rep = check_log(kin_log)
    assert rep.passed, rep.text()
    assert {f.source for f in rep.findings} == {"commanded", "measured"}
    assert all(f.passed for f in rep.findings)
    # a realistically noisy encoder (0.05 deg) does not fail the gate...
    df = kin_log.df.copy()
    df[Q] = df[Q].to_numpy() + np.radians(0.05) * rng.standard_normal((len(df), 6))
    df.to_csv(tmp_path / "noisy.csv", index=False)
    noisy = read_log(tmp_path / "noisy.csv")
    rep = check_log(noisy)
    assert rep.passed, rep.text()
    for check in ("velocity_limit", "acceleration_limit", "stall", "sparc"):
        assert all(f.passed for f in rep.select(check=check, source="measured")), check
    # ...while a badly noisy one shows up in the measured findings, and gates when asked to
    df[Q] = kin_log.df[Q].to_numpy() + np.radians(0.5) * rng.standard_normal((len(df), 6))
    df.to_csv(tmp_path / "bad.csv", index=False)
    bad = read_log(tmp_path / "bad.csv")
    # (0.5 deg of noise swings the differenced velocity by ~7 deg/s: the oscillation check, which gates by
    # default, cannot tell it from a shake, and says so; with measured="report" nothing measured gates)
    motion = check_log(bad)
    assert {(f.check, f.source) for f in motion.failures} == {("oscillation", "measured")}
    rep = check_log(bad, measured="report")
    assert rep.passed and rep.warnings
    assert "not gating" in rep.text()
    gated = check_log(bad, measured="gate")
    assert not gated.passed and all(f.source == "measured" for f in gated.failures)
    junit = ET.parse(rep.to_junit(tmp_path / "bad.xml")).getroot()
    assert int(junit.get("failures")) == 0 and int(junit.get("skipped")) > 0


def test_rest_to_rest_log_fails_on_commanded(tmp_path, rest_plan):
    path = tmp_path / "rest.csv"
    with KinematicRobot() as robot, LogWriter(path, parquet=False) as w:
        run_plan(rest_plan, robot, w)
    rep = check_log(read_log(path))
    assert not rep.passed
    # an ideal-tracking arm stops where it is told to (the measured stall gates by default) but does not shake
    assert {(f.check, f.source) for f in rep.failures} == {("stall", "commanded"), ("stall", "measured")}
    assert len(rep.select(check="stall", source="measured", passed=False)) == 6
    assert all(f.gating for f in rep.select(check="stall", source="measured"))
    assert not check_log(read_log(path), measured="report").select(source="measured", passed=False)[0].gating


def test_log_without_commands_gates_on_measured(kin_log):
    from scenarios.logs.format import Log

    df = kin_log.df.drop(columns=[f"q_cmd_{j}" for j in range(1, 7)])
    rep = check_log(Log(df=df, meta={}, path="hw.csv"))
    assert {f.source for f in rep.findings} == {"measured"}
    assert all(f.gating for f in rep.findings)
    assert any("measured q gates" in n for n in rep.notes)


def test_bounds_default_from_the_arm_and_are_validated():
    b = GateBounds()
    assert b.jerk_peak_deg_s3 == pytest.approx(5000.0)
    assert b.jerk_rms_deg_s3 == pytest.approx(1000.0)
    slow = ArmModel(**{**{k: getattr(DEFAULT_ARM, k) for k in ("a", "alpha", "d", "offset", "q_min", "q_max",
                                                               "v_max")}, "a_max": np.radians([250.0] * 6)})
    assert GateBounds.from_arm(slow).jerk_peak_deg_s3 == pytest.approx(2500.0)
    assert GateBounds(jerk_peak_deg_s3=100.0).jerk_peak_deg_s3 == 100.0
    with pytest.raises(GateError, match="stall_cup_speed_mm_s"):
        GateBounds(stall_cup_speed_mm_s=-1)
    assert issubclass(GateError, ScenarioError)
    # a tighter bound turns the default plan's jerk into a failure
    rep = check_plan(build_plan(), GateBounds(jerk_peak_deg_s3=500.0))
    assert {f.check for f in rep.failures} == {"jerk_peak"}


def test_bad_input_names_the_argument():
    t = np.arange(10) * 0.01
    with pytest.raises(GateError, match="q"):
        check_samples(t, np.zeros((10, 5)), ["a"] * 10, 0.01)
    with pytest.raises(GateError, match="segment_labels"):
        check_samples(t, np.zeros((10, 6)), ["a"] * 9, 0.01)
    q = np.zeros((10, 6))
    q[4, 1] = np.nan
    with pytest.raises(GateError, match="sample 4"):
        check_samples(t, q, ["a"] * 10, 0.01)
    with pytest.raises(GateError, match="measured"):
        check_log(None, measured="sometimes")


def test_sparc_and_ldlj_reference_behaviour():
    dt = 0.01
    tau = np.linspace(0, 1, 201)
    minjerk = 30 * tau ** 2 - 60 * tau ** 3 + 30 * tau ** 4  # min-jerk speed profile
    s1 = sparc(minjerk, 1 / dt)
    assert -1.6 < s1 < -1.35  # Balasubramanian et al. 2015: about -1.4 for a min-jerk move
    two = np.concatenate([minjerk, minjerk])  # two moves with a stop between
    assert sparc(two, 1 / dt) < s1 - 0.5
    # both are dimensionless: the same shape scaled in amplitude and time scores the same
    pos = 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5
    a = ldlj(np.column_stack([pos, 0 * pos, 0 * pos]), dt)
    b = ldlj(np.column_stack([3 * pos, 0 * pos, 0 * pos]), dt)
    assert a == pytest.approx(b, abs=1e-9)
    assert sparc(5 * minjerk, 1 / dt) == pytest.approx(s1)
    long = 30 * np.linspace(0, 1, 401) ** 2 - 60 * np.linspace(0, 1, 401) ** 3 + 30 * np.linspace(0, 1, 401) ** 4
    assert sparc(long, 1 / dt) == pytest.approx(s1, abs=0.05)


def test_smoothing_keeps_the_signal_and_removes_noise(rng):
    t = np.arange(0, 2, 0.01)
    x = np.sin(t)[:, None]
    err = np.abs(smooth(x, 0.01, 0.05) - x)
    assert err[20:-20].max() < 2e-3  # the Gaussian's bias, sigma^2/2 * x''
    assert err.max() < 1e-2  # the ends, padded by a fitted line, keep the trend
    noisy = x + 0.01 * rng.standard_normal(x.shape)
    assert np.std(smooth(noisy, 0.01, 0.05) - x) < 0.4 * np.std(noisy - x)
