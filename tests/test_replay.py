"""Replay and calibration against the twin, from a foreign hardware-style CSV (issue 6)."""
import numpy as np
import pandas as pd
import pytest

from planner import build_plan, default_task, run_plan
from scenarios.calibrate import CalibrationError, calibrate, parse_params
from scenarios.importer import ColumnMap, import_log
from scenarios.log import write_log_frame
from scenarios.replay import replay
from test_cli import rig
from twin import TwinRobot, load_profile

pytestmark = pytest.mark.slow

ONE_BLOCK = default_task().replace(picks=(default_task().picks[0],))  # 18.5 s: enough to see every phase
MAP = ColumnMap(time="stamp_ms", time_unit="ms", units="deg", joints=[f"enc{j}" for j in range(1, 7)],
                commanded=[f"goal{j}" for j in range(1, 7)], suction="vac", state="phase")


def foreign_csv(path, profile, task=ONE_BLOCK, seed=3, commands=True):
    """Record on the twin with ``profile`` and write what a real arm's logger might: degrees, own names, jitter."""
    rows, labels = [], []
    with TwinRobot(profile) as tw:
        run_plan(build_plan(task), tw, lambda tk: (rows.append((tk.t, *tk.q_cmd, *tk.feedback.q, tk.suction_cmd)),
                                                   labels.append(tk.segment)))
    a = np.array(rows)
    rng = np.random.default_rng(seed)
    df = pd.DataFrame({"stamp_ms": (a[:, 0] + rng.uniform(-0.0008, 0.0008, len(a))) * 1000.0})
    for j in range(6):
        df[f"enc{j + 1}"] = np.degrees(a[:, 7 + j])
    if commands:
        for j in range(6):
            df[f"goal{j + 1}"] = np.degrees(a[:, 1 + j])
    df["vac"] = a[:, 13].astype(int)
    df["phase"] = labels
    df.to_csv(path, index=False)
    return path


def imported(tmp_path, profile, **kw):
    mapping = MAP if kw.get("commands", True) else ColumnMap(**{**MAP.__dict__, "commanded": None})
    df, _ = import_log(foreign_csv(tmp_path / "arm.csv", profile, **kw), mapping)
    return write_log_frame(df, tmp_path / "imported" / "log.csv", parquet=False)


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
    log = imported(tmp_path, truth)
    res = calibrate(log, "kp2,kp3,latency", profile="nominal", progress=False, max_replays=60)
    fitted = dict(zip([p.name for p in res.params], res.fitted))
    assert abs(fitted["kp2"] / kp[1] - 1) < 0.10 and abs(fitted["kp3"] / kp[2] - 1) < 0.10, res.table()
    assert abs(res.latency_s - 0.020) <= 0.005
    assert res.cup_rms_before_mm / res.cup_rms_after_mm >= 5.0, res.table()
    assert all(res.identifiable)


def test_a_torque_limit_the_log_never_reaches_is_flagged(tmp_path):
    log = imported(tmp_path, "nominal")
    res = calibrate(log, "tau_max4", profile="nominal", progress=False, max_replays=20)
    assert res.identifiable == [False]
    assert "does not pin it down" in res.table()


def test_parameter_names_are_checked():
    with pytest.raises(CalibrationError, match="unknown parameter 'kp7'"):
        parse_params("kp7", load_profile("nominal"))
    with pytest.raises(CalibrationError, match="named twice"):
        parse_params("kp2,kp2", load_profile("nominal"))
    assert [p.name for p in parse_params("kp", load_profile("nominal"))] == [f"kp{j}" for j in range(1, 7)]


def test_cli_calibrate_writes_a_profile_a_scenario_can_use(tmp_path):
    nom = load_profile("nominal")
    kp = list(nom.servo.kp)
    kp[1] *= 0.7
    log = imported(tmp_path, nom.with_overrides({"servo": {"kp": kp}}))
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
