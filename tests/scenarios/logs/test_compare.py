"""compare_logs: latency estimate, resampling, metrics, per-segment and event breakdown, tolerances."""
import json

import numpy as np
import pytest

from planner import KinematicRobot, build_plan, fk, run_plan
from scenarios.logs.compare import (TOLERANCE_KEYS, CompareError, LogsMismatch, assert_logs_match, compare_logs)
from scenarios.errors import ScenarioError
from scenarios.logs.format import Log, LogWriter, read_log

Q = [f"q_{j}" for j in range(1, 7)]
CUP = ["cup_x", "cup_y", "cup_z"]


@pytest.fixture(scope="module")
def base_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("cmp") / "a.csv"
    with KinematicRobot() as robot, LogWriter(path, parquet=False) as w:
        run_plan(build_plan(), robot, w)
    return read_log(path)


def write_variant(base: Log, path, edit) -> Log:
    """Copy of ``base`` changed by ``edit(df)``, written as CSV and read back through the validating reader."""
    df = base.df.copy()
    edit(df)
    df.to_csv(path, index=False)
    return read_log(path)


def refresh_cup(df):
    df[CUP] = fk(df[Q].to_numpy(float))[:, :3, 3]


def test_known_time_shift_is_found_within_a_tick_and_leaves_no_error(base_log, tmp_path):
    b = write_variant(base_log, tmp_path / "b.csv", lambda df: df.__setitem__("t", df["t"] + 0.05))
    res = compare_logs(base_log, b)
    assert abs(res.latency_s - 0.05) < 0.01
    assert max(res.joint_rms_deg) < 0.01
    assert res.cup_rms_mm < 0.01
    # events: 50 ms apart in raw time, aligned after the shift
    seg = [e for e in res.events if e["kind"] == "segment"]
    assert len(seg) == len(build_plan().segments) - 1  # every segment change, matched
    assert all(abs(e["dt_ms"] - 50.0) < 1e-6 for e in seg)
    assert all(abs(e["dt_aligned_ms"]) < 10.0 for e in res.events)
    assert res.metrics()["missing_events"] == 0


def test_sub_tick_latency_by_interpolating_the_correlation_peak(base_log, tmp_path):
    b = write_variant(base_log, tmp_path / "b.csv", lambda df: df.__setitem__("t", df["t"] + 0.034))
    res = compare_logs(base_log, b)
    assert abs(res.latency_s - 0.034) < 0.002  # a fifth of a tick
    assert res.correlation > 0.99


def test_measured_lag_on_the_same_clock(base_log, tmp_path):
    """q lags by 5 ticks (like a slow servo) while t and labels stay: latency +50 ms."""
    def lag(df):
        df[Q] = np.vstack([np.repeat(df[Q].to_numpy()[:1], 5, axis=0), df[Q].to_numpy()[:-5]])
        refresh_cup(df)

    b = write_variant(base_log, tmp_path / "lag.csv", lag)
    res = compare_logs(base_log, b)
    assert abs(res.latency_s - 0.05) < 0.01
    assert max(res.joint_rms_deg) < 0.05
    # without the alignment the same logs differ clearly
    raw = compare_logs(base_log, b, estimate=False)
    assert raw.latency_s == 0.0
    assert max(raw.joint_rms_deg) > 5 * max(res.joint_rms_deg)
    # segment labels did not move in raw time
    seg = [e for e in res.events if e["kind"] == "segment"]
    assert all(e["dt_ms"] == pytest.approx(0.0, abs=1e-6) for e in seg)


def test_one_degree_offset_on_joint_2(base_log, tmp_path):
    def offset(df):
        df["q_2"] = df["q_2"] + np.radians(1.0)
        refresh_cup(df)

    b = write_variant(base_log, tmp_path / "off.csv", offset)
    res = compare_logs(base_log, b, tolerances={"joint_max_deg": 0.5, "cup_rms_mm": 100.0})
    assert res.joints == [1, 2, 3, 4, 5, 6]
    assert res.joint_rms_deg[1] == pytest.approx(1.0, abs=1e-3)
    assert res.joint_max_deg[1] == pytest.approx(1.0, abs=1e-3)
    for j in (0, 2, 3, 4, 5):
        assert res.joint_rms_deg[j] < 1e-3
    assert abs(res.latency_s) < 0.002
    # every segment sees the same offset
    assert all(s["joint_rms_deg"][1] == pytest.approx(1.0, abs=1e-3) for s in res.segments)
    # 1 deg at the shoulder moves the cup by centimetres at this reach, never by nothing
    assert 2.0 < res.cup_rms_mm < 12.0
    assert not res.passed
    assert len(res.failures) == 1 and "joint_max_deg" in res.failures[0] and "joint2" in res.failures[0]


def test_cup_from_fk_when_the_columns_are_missing(base_log, tmp_path):
    def offset(df):
        df["q_3"] = df["q_3"] + np.radians(0.5)

    b = write_variant(base_log, tmp_path / "nocup.csv", lambda df: (offset(df), [df.pop(c) for c in CUP]))
    res = compare_logs(base_log, b)
    assert res.cup_source == {"a": "columns", "b": "fk"}
    ref = compare_logs(base_log, b, cup_source="fk")
    assert res.cup_rms_mm == pytest.approx(ref.cup_rms_mm, rel=1e-6)
    assert res.cup_rms_mm > 1.0


def test_error_in_one_segment_only_shows_in_that_segment(base_log, tmp_path):
    def bump(df):
        m = (df["segment"] == "A=>B") & (df["block"] == 2)
        df.loc[m, "q_1"] += np.radians(2.0)
        refresh_cup(df)

    b = write_variant(base_log, tmp_path / "seg.csv", bump)
    res = compare_logs(base_log, b, estimate=False, tolerances={"segment_cup_rms_mm": 1.0})
    by = {s["segment"]: s for s in res.segments}
    assert by["A=>B"]["cup_rms_mm"] > 5.0
    assert by["A=>B"]["joint_max_deg"][0] == pytest.approx(2.0, abs=1e-6)
    for name, s in by.items():
        if name != "A=>B":
            assert s["cup_max_mm"] < 1e-6, name
    assert "A=>B" in res.failures[0]


def test_noise_rms_is_measured(base_log, tmp_path, rng):
    def noisy(df):
        df[Q] = df[Q].to_numpy() + np.radians(0.1) * rng.standard_normal((len(df), 6))

    b = write_variant(base_log, tmp_path / "noise.csv", noisy)
    res = compare_logs(base_log, b)
    assert abs(res.latency_s) < 0.01
    for r in res.joint_rms_deg:
        assert r == pytest.approx(0.1, rel=0.15)


def test_missing_suction_event_and_event_tolerance(base_log, tmp_path):
    b = write_variant(base_log, tmp_path / "nosuck.csv", lambda df: df.__setitem__("suction", 0))
    res = compare_logs(base_log, b, tolerances={"missing_events": 0})
    missing = [e for e in res.events if e["dt_ms"] is None]
    assert {e["kind"] for e in missing} == {"suction_on", "suction_off"}
    assert len(missing) == 4
    assert not res.passed and "missing_events" in res.failures[0]

    late = write_variant(base_log, tmp_path / "late.csv",
                         lambda df: df.__setitem__("suction", np.roll(df["suction"].to_numpy(), 5)))
    res = compare_logs(base_log, late, tolerances={"event_ms": 60.0})
    assert res.passed, res.failures
    on = [e for e in res.events if e["kind"] == "suction_on"]
    assert len(on) == 2 and all(e["dt_ms"] == pytest.approx(50.0, abs=1e-6) for e in on)
    res = compare_logs(base_log, late, tolerances={"event_ms": 40.0})
    assert not res.passed and "suction" in res.failures[0]


def test_to_dict_is_json_and_table_is_readable(base_log, tmp_path):
    b = write_variant(base_log, tmp_path / "b.csv", lambda df: df.__setitem__("t", df["t"] + 0.02))
    res = compare_logs(base_log, b, tolerances={"cup_rms_mm": 2.0, "joint_max_deg": 1.0, "latency_s": 0.05})
    d = json.loads(json.dumps(res.to_dict()))
    assert d["passed"] is True and d["failures"] == []
    assert d["latency_s"] == pytest.approx(0.02, abs=0.005)
    assert set(d["metrics"]) == set(TOLERANCE_KEYS)
    assert "t" not in d and "qa" not in d
    res.to_json(tmp_path / "cmp.json")
    assert json.loads((tmp_path / "cmp.json").read_text())["samples"] == res.samples
    text = res.table()
    for word in ("latency", "joint2", "cup", "A=>B", "suction_on", "PASSED"):
        assert word in text
    res = compare_logs(base_log, b, tolerances={"latency_s": 0.01})
    assert not res.passed and "FAILED" in res.table() and "latency_s" in res.table()


def test_unknown_tolerance_key_lists_the_valid_ones(base_log):
    with pytest.raises(CompareError) as e:
        compare_logs(base_log, base_log, tolerances={"cup_rms": 2.0})
    msg = str(e.value)
    assert "cup_rms" in msg and "cup_rms_mm" in msg and "joint_max_deg" in msg
    with pytest.raises(CompareError, match="joint_max_deg.*>= 0"):
        compare_logs(base_log, base_log, tolerances={"joint_max_deg": -1})
    assert issubclass(CompareError, ScenarioError)


def test_logs_that_do_not_overlap(base_log, tmp_path):
    b = write_variant(base_log, tmp_path / "later.csv", lambda df: df.__setitem__("t", df["t"] + 100.0))
    with pytest.raises(CompareError, match="do not overlap"):
        compare_logs(base_log, b)


def test_logs_without_common_joints(base_log):
    df = base_log.df.drop(columns=Q[:3])
    a = Log(df=df, meta={}, path="first.csv")
    df2 = base_log.df.drop(columns=Q[3:])
    b = Log(df=df2, meta={}, path="second.csv")
    with pytest.raises(CompareError, match="no common joints") as e:
        compare_logs(a, b)
    assert "first.csv" in str(e.value) and "second.csv" in str(e.value)


def test_partial_joints_compare_the_common_ones(base_log):
    b = Log(df=base_log.df.drop(columns=["q_6"]), meta={}, path="five.csv")
    res = compare_logs(base_log, b, cup_source="columns")
    assert res.joints == [1, 2, 3, 4, 5]
    assert len(res.joint_rms_deg) == 5


def test_assert_logs_match_raises_with_the_numbers(base_log, tmp_path):
    b = write_variant(base_log, tmp_path / "off.csv", lambda df: df.__setitem__("q_4", df["q_4"] + 0.1))
    with pytest.raises(LogsMismatch) as e:
        assert_logs_match(base_log, b, {"joint_rms_deg": 1.0})
    assert "joint_rms_deg" in str(e.value) and "joint4" in str(e.value)
    assert e.value.result.joint_rms_deg[3] == pytest.approx(np.degrees(0.1), rel=1e-3)
    assert assert_logs_match(base_log, base_log, {"joint_rms_deg": 1e-9}).passed


def test_numbers_in_reports_never_read_minus_zero():
    from scenarios.logs.compare import fmt_number

    assert fmt_number(-1e-5, "+.1f") == "+0.0"
    assert fmt_number(-0.04, ">9.1f") == "      0.0"
    assert fmt_number(-0.06, "+.1f") == "-0.1"
    assert fmt_number(1.23456, ">9.3f") == "    1.235"
