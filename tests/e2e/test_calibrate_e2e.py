"""Replay and calibration against the twin, from a foreign hardware-style CSV (issue 6)."""
import json

import numpy as np
import pytest

from helpers import acceptance_truth, imported, servo_truth
from scenarios.logs.calibrate import CalibrationError, calibrate, parse_params
from scenarios.logs.replay import replay
from helpers import rig
from twin import load_profile

pytestmark = pytest.mark.slow

#: The issue's encoder noise, and the first 12 s of the one-block log (the fast first move, the approach, the
#: grip and the start of the lift): enough for most fits, at two thirds of a full replay's cost.
NOISE = {"feedback": {"noise_q_deg": 0.02, "seed": 7}}
SHORT_S = 12.0


def test_replay_against_the_matching_profile_is_within_a_millimetre(tmp_path):
    log = imported(tmp_path, "nominal")
    res = replay(log, profile="nominal", out=tmp_path / "replay", progress=False, plots=True)
    assert res.source.source == "q_cmd" and res.fault is None
    assert res.compare.cup_rms_mm < 1.0
    assert {s["segment"] for s in res.compare.segments} >= {"A=>B", "grip", "lift->A"}  # per state
    for f in ("log.csv", "compare.json", "compare.png", "replay.json"):
        assert (tmp_path / "replay" / f).exists()


def test_replay_without_commands_uses_the_measured_joints_and_says_so(tmp_path):
    log = imported(tmp_path, "nominal", commands=False)
    res = replay(log, profile="nominal", out=tmp_path / "replay", progress=False, plots=False)
    assert res.source.source == "q"
    assert any("measured joints" in n for n in res.source.notes)


def test_replay_shows_where_a_mismatched_profile_disagrees(tmp_path):
    log = imported(tmp_path, "weak")
    res = replay(log, profile="nominal", out=tmp_path / "replay", progress=False, plots=False,
                 tolerances={"cup_rms_mm": 1.0})
    assert not res.compare.passed and res.compare.cup_rms_mm > 3.0
    worst = max(res.compare.segments, key=lambda s: s["cup_rms_mm"])
    assert worst["cup_rms_mm"] > res.compare.cup_rms_mm  # the disagreement is located, phase by phase


def test_calibration_recovers_stiffness_and_latency(tmp_path):
    nom = load_profile("nominal")
    kp = list(nom.servo.kp)
    kp[1] *= 0.7  # stiffness off by 30 %, both ways
    kp[2] *= 1.3
    truth = nom.with_overrides({"servo": {"kp": kp}, "feedback": {"latency_ticks": 2}})
    log = imported(tmp_path, truth, seconds=SHORT_S)
    res = calibrate(log, "kp2,kp3,latency", profile="nominal", progress=False, max_replays=40)
    fitted = dict(zip([p.name for p in res.params], res.fitted))
    assert abs(fitted["kp2"] / kp[1] - 1) < 0.10 and abs(fitted["kp3"] / kp[2] - 1) < 0.10, res.table()
    assert abs(res.latency_s - 0.020) <= 0.005
    assert res.cup_rms_before_mm / res.cup_rms_after_mm >= 5.0, res.table()
    assert all(res.identifiable)


def _rows(res):
    """``(name, fitted or None, identifiable)`` per parameter of a :class:`CalibrationResult` or of the JSON report
    ``rig calibrate`` writes (a limit never reached has no value: None)."""
    if isinstance(res, dict):
        return [(p["name"], p["fitted"], p["identifiable"]) for p in res["parameters"]]
    return [(p.name, None if rep is None else v, ok)
            for p, v, ok, rep in zip(res.params, res.fitted, res.identifiable, res.reported)]


def _honest(res, truth: dict) -> None:
    """The honesty rule of a fit: a value outside 10 % (1 mm for the offset, 5 ms for the latency) of the truth
    is never marked identifiable, and a limit with no value is not marked identifiable either."""
    for name, v, ok in _rows(res):
        if name not in truth:
            continue
        if v is None:
            assert not ok, (name, res)
            continue
        want = truth[name]
        err = abs(v - want) if name in ("offset_z", "latency") else abs(v / want - 1)
        assert err < {"offset_z": 1.0, "latency": 0.005}.get(name, 0.10) or not ok, (name, v, want, res)


def test_six_parameters_end_to_end_recovered_or_flagged(tmp_path):
    """The first calibration's acceptance case (see :func:`helpers.acceptance_truth`), through the CLI: stiffness
    30 % off both ways, torque limits 12-14x under nominal's stall torques and reached, a 5 mm cup offset, 20 ms.
    Measured: kp2 805 (805), kp3 508.5 (507), tau_max2 3.31 (3.3), tau_max3 1.42 (1.45), offset 4.99 mm."""
    profile, truth = acceptance_truth()
    log = imported(tmp_path, profile)
    out = tmp_path / "fitted.toml"
    # the default --params are these six; 526 s on a quiet 2-core machine, 1.5x that under a loaded CI
    r = rig("calibrate", log.path, "--out", out, "--quiet", timeout=1500)
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads(out.with_suffix(".json").read_text())
    got = {p["name"]: p for p in report["parameters"]}
    assert set(got) == {"kp2", "kp3", "tau_max2", "tau_max3", "offset_z", "latency"}
    _honest(report, truth)
    assert abs(report["latency_s"] - truth["latency"]) <= 0.005 and got["latency"]["identifiable"]
    if not report["explained"]:
        assert not any(p["identifiable"] for n, p in got.items() if n != "latency"), r.stdout
    # the written profile, replayed on its own: at least 5x closer to the arm than the default
    before = replay(log, profile="nominal", out=tmp_path / "before", progress=False, plots=False)
    after = replay(log, profile=out, out=tmp_path / "after", progress=False, plots=False)
    assert before.compare.cup_rms_mm / after.compare.cup_rms_mm >= 5.0, (before.compare.cup_rms_mm,
                                                                         after.compare.cup_rms_mm)


def test_encoder_noise_does_not_hide_what_the_log_pins_down(tmp_path):
    """0.02 deg of encoder noise (about a 14-bit encoder's step) on the acceptance arm: the stiffnesses, the cup
    offset and the latency are still found within 10 % (5 ms, 1 mm), from a start whose limits are the arm's."""
    profile, truth = acceptance_truth(noise_q_deg=0.02)
    start = load_profile("nominal").with_overrides({"servo": {"tau_max": list(profile.servo.tau_max)}})
    res = calibrate(imported(tmp_path, profile, seconds=SHORT_S), "kp2,kp3,offset_z,latency", profile=start,
                    progress=False, max_replays=40)
    _honest(res, truth)
    assert all(res.identifiable) and res.explained, res.table()
    assert res.cup_rms_before_mm / res.cup_rms_after_mm >= 5.0, res.table()


def test_torque_limits_the_log_never_reaches_are_flagged_and_left_alone(tmp_path):
    log = imported(tmp_path, "nominal", seconds=SHORT_S)
    res = calibrate(log, "tau_max4,tau_max5,tau_max6", profile="nominal", progress=False, max_replays=40)
    assert res.identifiable == [False, False, False]
    assert list(res.fitted) == list(load_profile("nominal").servo.tau_max[3:])  # nothing to move them
    assert res.table().count("NO (not reached: at least") == 3 and res.reported == [None] * 3  # no value
    assert sum("never reached" in n for n in res.notes) == 3


def test_a_log_without_commands_gives_a_fit_that_says_what_is_wrong_with_it(tmp_path):
    nom = load_profile("nominal")
    kp = list(nom.servo.kp)
    kp[1] *= 0.7
    log = imported(tmp_path, nom.with_overrides({"servo": {"kp": kp}}), commands=False, seconds=SHORT_S)
    res = calibrate(log, "kp2", progress=False, max_replays=20)
    # following its own lagging feedback, the twin needs ever stiffer servos: the fit runs off towards its
    # bound (twenty times the start; the truth is 0.7 times), and nothing of it is called identifiable
    assert res.fitted[0] > 10 * nom.servo.kp[1] and res.identifiable == [False], res.table()
    assert any("without commanded angles" in n for n in res.notes)


def test_friction_is_fitted_or_flagged_and_damping_split_two_ways_is_flagged(tmp_path):
    """Coulomb friction on joint 3, damping on joint 2 split between the servo and viscous friction.

    The sum of the two damping terms is what the log shows, and it is found; the split never is. Coulomb
    friction is found or flagged (from the nominal start the fit has been seen to stop in a valley 57 % off,
    7x above the log's noise floor: not explained, so not identifiable)."""
    nom = load_profile("nominal")
    kd, coulomb, viscous = list(nom.servo.kd), list(nom.servo.coulomb), list(nom.servo.viscous)
    kd[1] *= 1.5
    coulomb[2] = 0.2
    viscous[1] = 0.3
    log = imported(tmp_path, nom.with_overrides({"servo": {"kd": kd, "coulomb": coulomb, "viscous": viscous}}),
                   seconds=SHORT_S)
    res = calibrate(log, "kd2,coulomb3,viscous2", progress=False, max_replays=60)
    _honest(res, {"coulomb3": 0.2, "kd2": kd[1], "viscous2": viscous[1]})
    got = dict(zip([p.name for p in res.params], zip(res.fitted, res.identifiable)))
    assert got["kd2"][0] + got["viscous2"][0] == pytest.approx(kd[1] + viscous[1], rel=0.01), res.table()
    assert not got["kd2"][1] and not got["viscous2"][1]
    if res.explained:
        assert any("kd2 and viscous2 act on joint 2 as one damping term" in n for n in res.notes)


def test_parameter_names_are_checked():
    with pytest.raises(CalibrationError, match="unknown parameter 'kp7'"):
        parse_params("kp7", load_profile("nominal"))
    with pytest.raises(CalibrationError, match="named twice"):
        parse_params("kp2,kp2", load_profile("nominal"))
    assert [p.name for p in parse_params("kp", load_profile("nominal"))] == [f"kp{j}" for j in range(1, 7)]
    with pytest.raises(CalibrationError, match="max_replays must be a whole number >= 1, got 0"):
        calibrate("no/such/log.csv", "kp2", max_replays=0)


def test_cli_calibrate_writes_a_profile_a_scenario_can_use(tmp_path):
    nom = load_profile("nominal")
    kp = list(nom.servo.kp)
    kp[1] *= 0.7
    log = imported(tmp_path, nom.with_overrides({"servo": {"kp": kp}}), seconds=SHORT_S)
    out = tmp_path / "fitted.toml"
    r = rig("calibrate", log.path, "--params", "kp2", "--max-replays", "24", "--out", out, "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    fitted = load_profile(out)
    assert abs(fitted.servo.kp[1] / kp[1] - 1) < 0.10
    scn = tmp_path / "fitted_run.toml"
    scn.write_text(f'extends = "seed_fixed"\nprofile = "{out}"\n[expect]\nsmooth = true\n')
    r = rig("run", scn, "--out", tmp_path / "run", "--quiet", "--no-plots")
    assert r.returncode == 0, r.stdout + r.stderr
    r = rig("replay", log.path, "--profile", out, "--out", tmp_path / "rp", "--quiet", "--tolerance", "cup_rms_mm=1")
    assert r.returncode == 0, r.stdout
    r = rig("calibrate", log.path, "--params", "stiffness")
    assert r.returncode == 2 and "unknown parameter 'stiffness'" in r.stderr


@pytest.fixture(scope="module")
def measured_only_noisy(tmp_path_factory):
    """A hardware-style log of encoder angles only, 0.05 deg of noise (the issue's measured-only log)."""
    folder = tmp_path_factory.mktemp("measured_only")
    noisy = load_profile("nominal").with_overrides({"feedback": {"noise_q_deg": 0.05, "seed": 3}})
    return imported(folder, noisy, commands=False)


def test_replay_of_a_measured_only_noisy_log_compares_and_refuses_only_when_asked(measured_only_noisy, tmp_path):
    log = measured_only_noisy
    r = rig("replay", log.path, "--out", tmp_path / "rp", "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "measured joints were smoothed" in r.stdout
    summary = json.loads((tmp_path / "rp" / "replay.json").read_text())
    breaches = summary["limit_breaches"]
    assert breaches and f"breaks {len(breaches)} of the lab's joint limit(s)" in r.stdout  # a report, listed
    assert summary["compare"]["cup_rms_mm"] < 2.0  # and the twin did follow the arm
    r = rig("replay", log.path, "--out", tmp_path / "refused", "--quiet", "--check-limits")
    assert r.returncode == 1 and "refused before anything moves" in r.stderr  # as `rig run` refuses a plan, r.stdout + r.stderr
    assert not (tmp_path / "refused" / "log.csv").exists()


# ----------------------------------------------------------------------------- issue 13's acceptance
# Each truth is a twin log made with a profile (the twin's own servo model, whatever the profile describes),
# through a foreign CSV with 0.02 deg of encoder noise, and recovered by the same twin from the nominal start.


def _check_against_truth(res, truth):
    """:func:`_honest`, the latency within 5 ms, and where the fit explains the log, its suction-point RMS
    within 2x of the noise floor."""
    _honest(res, truth)
    if "latency" in truth:
        assert abs(res.latency_s - truth["latency"]) <= 0.005, res.table()
    if res.explained:
        assert res.cup_rms_after_mm <= 2.0 * max(res.noise_floor_mm, 0.02), res.table()


@pytest.fixture(scope="module")
def weak_log(tmp_path_factory):
    """(a) the shipped weak profile, stiffness ten times under nominal on joint 2."""
    return imported(tmp_path_factory.mktemp("weak"), load_profile("weak").with_overrides(NOISE), seconds=SHORT_S)


def test_a_the_weak_profile_is_found_from_the_nominal_start(weak_log):
    """Stiffness, damping and limits a tenth of nominal's on joints 2 and 3: the grid stage's motor-strength
    scan finds it (measured: kp2 115.0, kp3 39.01, kd2 2.301, kd3 0.78; limits 4 and 2 from the scan)."""
    # weak's damping is a tenth of nominal's too (it follows the motor): without kd the truth is not in the model
    res = calibrate(weak_log, "kp2,kp3,kd2,kd3,tau_max2,tau_max3", progress=False, max_replays=60)
    truth = servo_truth(load_profile("weak"))  # in nominal's terms: kp2 115 (nominal 1150), kd2 2.3, tau_max2 4
    _check_against_truth(res, truth)
    assert res.explained, res.table()
    found = [name for name, v, ok in _rows(res) if ok]
    assert {"kp2", "kp3", "kd2", "kd3"} <= set(found), res.table()  # found, not merely flagged
    # the motor-strength scans land on the noise floor: the other scans and the torque-limit grid would
    # find nothing better (measured before they stopped there: all 60 replays spent, for the same values)
    assert any(n.startswith("the grid stage stopped before kp2: its best point fits")
               for n in res.notes), res.table()
    assert any(n.startswith("the torque-limit grid and the joint fit were skipped") for n in res.notes), res.table()
    assert res.replays <= 35, res.table()


def test_a_model_that_cannot_represent_the_log_says_so(tmp_path):
    """A deadband of 1.5 deg on joints 2 and 3 (a backlash the fit does not include): not explained."""
    nom = load_profile("nominal")
    truth = nom.with_overrides({"servo": {"deadband_deg": [0.0, 1.5, 1.5, 0.0, 0.0, 0.0]}, **NOISE})
    res = calibrate(imported(tmp_path, truth, seconds=SHORT_S), "kp2,kp3", progress=False, max_replays=40)
    assert not res.explained and not any(res.identifiable), res.table()
    assert "the model does not explain this log" in res.table()
    assert not any("stopped before" in n for n in res.notes), res.table()  # never at the floor: every scan ran
    assert res.missing and all(np.isnan(res.std_error)), res.table()


def test_b_a_torque_limit_reached_in_the_log_is_found(tmp_path):
    weak = load_profile("weak")
    tau = list(weak.servo.tau_max)
    tau[1] = 3.3  # just above what holding the arm up takes: reached on the fast first move
    log = imported(tmp_path, weak.with_overrides({"servo": {"tau_max": tau}, **NOISE}), seconds=SHORT_S)
    res = calibrate(log, "kp2,tau_max2", progress=False, max_replays=60)
    truth = servo_truth(weak.with_overrides({"servo": {"tau_max": tau}}))  # kp2 94.9: stiffness follows the motor
    _check_against_truth(res, {"kp2": truth["kp2"], "tau_max2": 3.3})
    assert res.reported[1] is not None and any("tau_max2: reached" in n for n in res.notes), res.table()


def test_c_a_heavier_payload_is_fitted(tmp_path):
    from twin.scene import SceneDescription

    scene = SceneDescription().replace(block_mass=0.10)  # the scene's 0.06 kg is the start
    log = imported(tmp_path, load_profile("weak").with_overrides(NOISE), scene=scene)  # the carry is needed
    res = calibrate(log, "payload", profile="weak", progress=False, max_replays=30)
    assert res.start[0] == pytest.approx(0.06)
    _check_against_truth(res, {"payload": 0.10})
    assert res.explained, res.table()


def test_d_measured_joints_only(tmp_path):
    log = imported(tmp_path, load_profile("weak").with_overrides(NOISE), seconds=SHORT_S, commands=False)
    truth = servo_truth(load_profile("weak"))
    res = calibrate(log, "kp2,kp3", progress=False, max_replays=30)
    _check_against_truth(res, {"kp2": truth["kp2"], "kp3": truth["kp3"]})


def test_budgets_are_hard_caps_for_the_whole_job(weak_log, tmp_path):
    out = tmp_path / "fitted.toml"
    r = rig("calibrate", weak_log.path, "--params", "kp2,kp3,tau_max2", "--max-replays", "10", "--out", out)
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["replays"] <= 10 and "budget was spent" in r.stdout
    assert "/10 replays" in r.stderr and "11/10" not in r.stderr and " 110%" not in r.stderr
    assert out.with_suffix(".png").exists()
    res = calibrate(weak_log, "kp2,kp3", progress=False, max_replays=500, time_limit=1.0)
    assert res.replays <= 3 and any("time budget was spent" in n for n in res.notes), res.table()
