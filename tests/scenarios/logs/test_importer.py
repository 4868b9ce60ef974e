import numpy as np
import pandas as pd
import pytest

from planner import KinematicRobot, build_plan, run_plan
from scenarios.logs.importer import ColumnMap, LogImportError, UnitsError, import_log
from scenarios.logs.format import LogWriter, read_log, write_log_frame


@pytest.fixture(scope="module")
def rig_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("rig") / "log.csv"
    with KinematicRobot() as r, LogWriter(path, {}, parquet=False) as w:
        run_plan(build_plan(), r, w)
    return read_log(path).df.iloc[:600].reset_index(drop=True)  # the first 6 s are plenty


def foreign(df, rng, *, deg=True, time="timestamp_ms", scale=1000.0, jitter=0.0003):
    t = df.t.to_numpy() + rng.uniform(-jitter, jitter, len(df))
    out = pd.DataFrame({time: t * scale})
    f = np.degrees if deg else (lambda x: x)
    for j in range(1, 7):
        out[f"Joint{j}"] = f(df[f"q_{j}"].to_numpy())
    for j in range(1, 7):
        out[f"target{j}"] = f(df[f"q_cmd_{j}"].to_numpy())
    out["pump"] = df.suction_cmd.to_numpy()
    out["phase"] = df.segment.to_numpy()
    return out


def test_common_layout_is_recognised_and_converted(tmp_path, rig_log, rng):
    p = tmp_path / "arm.csv"
    foreign(rig_log, rng).to_csv(p, index=False)
    df, rep = import_log(p)
    np.testing.assert_allclose(df[[f"q_{j}" for j in range(1, 7)]], rig_log[[f"q_{j}" for j in range(1, 7)]],
                               atol=1e-12)
    np.testing.assert_allclose(df.t, rig_log.t - rig_log.t[0], atol=1e-3)
    assert "q_cmd_1" in df and df.suction.sum() == rig_log.suction_cmd.sum()
    text = rep.text()
    for said in ("time column 'timestamp_ms'", "time unit 'ms'", "angles in deg", "suction column 'pump'",
                 "commanded joint columns"):
        assert said in text
    # written in the rig's format and read back by the rig's own reader
    log = write_log_frame(df, tmp_path / "imported" / "log.csv", {"import": rep.to_dict()}, parquet=False)
    assert log.meta["import"]["rows"] == len(df) and log.has("q_cmd_6", "cup_x")


def test_explicit_mapping_file(tmp_path, rig_log, rng):
    f = foreign(rig_log, rng, deg=False, time="clock", scale=1.0)
    f = f.rename(columns={f"Joint{j}": f"m{j}" for j in range(1, 7)})
    p = tmp_path / "arm.csv"
    f.to_csv(p, index=False)
    mp = tmp_path / "map.toml"
    mp.write_text('time = "clock"\ntime_unit = "s"\nunits = "rad"\njoints = ["m1","m2","m3","m4","m5","m6"]\n')
    df, rep = import_log(p, ColumnMap.from_file(mp))
    np.testing.assert_allclose(df.q_3, rig_log.q_3, atol=1e-12)
    assert not any("time unit" in a for a in rep.assumptions)


def test_datetime_timestamps(tmp_path, rig_log, rng):
    f = foreign(rig_log, rng)
    f["timestamp_ms"] = (pd.Timestamp("2026-12-01T10:00:00Z") + pd.to_timedelta(rig_log.t, unit="s")).astype(str)
    f = f.rename(columns={"timestamp_ms": "wall_time"})
    p = tmp_path / "arm.csv"
    f.to_csv(p, index=False)
    df, rep = import_log(p)
    np.testing.assert_allclose(df.t, rig_log.t, atol=1e-6)
    assert "time unit 'datetime'" in rep.text()


def write(tmp_path, df, text_edit=None):
    p = tmp_path / "bad.csv"
    df.to_csv(p, index=False)
    if text_edit:
        p.write_text(text_edit(p.read_text()))
    return p


@pytest.fixture
def base(rig_log, rng):
    # 50 rows over the first 6 s: joint 2 swings 73 deg, so degrees are plain to see
    return foreign(rig_log.iloc[::12].iloc[:50].reset_index(drop=True), rng, jitter=0.0)


def test_nan_value_names_row_and_column(tmp_path, base):
    base.loc[7, "Joint3"] = np.nan
    with pytest.raises(LogImportError, match=r"row 7 \(line 9\), column 'Joint3': not a finite number"):
        import_log(write(tmp_path, base))


def test_rows_out_of_order_fail_and_sort_repairs(tmp_path, base):
    swapped = base.iloc[[*range(10), 11, 10, *range(12, 50)]].reset_index(drop=True)
    p = write(tmp_path, swapped)
    with pytest.raises(LogImportError, match=r"row 11 \(line 13\), column 'timestamp_ms'.*out of order.*--sort"):
        import_log(p)
    df, rep = import_log(p, sort=True)
    assert np.all(np.diff(df.t) > 0) and any("sorted 1 out-of-order" in r for r in rep.repairs)


def test_duplicate_timestamps_fail_and_drop_repairs(tmp_path, base):
    dup = pd.concat([base.iloc[:20], base.iloc[19:20], base.iloc[20:]]).reset_index(drop=True)
    p = write(tmp_path, dup)
    with pytest.raises(LogImportError, match=r"row 20 \(line 22\).*duplicate timestamp.*--drop-duplicates"):
        import_log(p)
    df, rep = import_log(p, drop_duplicates=True)
    assert len(df) == 50 and any("duplicate" in r for r in rep.repairs)


def test_truncated_last_row_fails_and_drop_repairs(tmp_path, base):
    p = write(tmp_path, base, lambda text: text.rstrip("\n")[:-40])
    with pytest.raises(LogImportError, match=r"row 49 \(line 51\) is truncated.*--drop-truncated"):
        import_log(p)
    df, rep = import_log(p, drop_truncated=True)
    assert len(df) == 49 and "dropped the truncated last row" in rep.repairs[0]


def test_wrong_joint_count(tmp_path, base):
    with pytest.raises(LogImportError, match="joint 6"):
        import_log(write(tmp_path, base.drop(columns=["Joint6", "target6"])))
    seven = base.copy()
    seven["Joint7"] = 0.0
    with pytest.raises(LogImportError, match="seventh joint"):
        import_log(write(tmp_path, seven))
    with pytest.raises(LogImportError, match="5 joint columns"):
        import_log(write(tmp_path, base), ColumnMap(joints=["Joint1", "Joint2", "Joint3", "Joint4", "Joint5"]))


def test_values_beyond_limits_hint_at_units(tmp_path, base):
    base.loc[12, "Joint2"] = 95.0
    with pytest.raises(LogImportError, match=r"row 12 \(line 14\), column 'Joint2': joint2 = 95.00 deg is beyond"):
        import_log(write(tmp_path, base))
    # degrees read as radians: far beyond, and the message suggests the units
    with pytest.raises(LogImportError, match="wrong units"):
        import_log(write(tmp_path, base), ColumnMap(units="rad"))


def test_gaps_are_kept_and_reported(tmp_path, base):
    gapped = base.drop(index=range(20, 30)).reset_index(drop=True)
    df, rep = import_log(write(tmp_path, gapped))
    assert len(df) == 40
    assert len(rep.gaps) == 1 and rep.gaps[0][3] == pytest.approx(11 * 0.12, abs=1e-6)
    assert "kept, not interpolated" in rep.text()


def test_missing_file_and_unknown_mapping_key(tmp_path):
    with pytest.raises(LogImportError, match="no such file"):
        import_log(tmp_path / "none.csv")
    mp = tmp_path / "m.toml"
    mp.write_text('tyme = "t"\n')
    with pytest.raises(LogImportError, match="unknown key"):
        ColumnMap.from_file(mp)


def test_degrees_given_as_radians_are_caught_and_the_error_says_so(tmp_path, rig_log, rng):
    # small angles (all within the joint limits read as radians too): only the speed gives it away
    small = rig_log.copy()
    for j in range(1, 7):
        for c in (f"q_{j}", f"q_cmd_{j}"):
            small[c] = 0.03 * small[c]  # under 2.6 deg, a radian's worth of joint limit
    p = write(tmp_path, foreign(small, rng, deg=True, jitter=0.0))
    with pytest.raises(UnitsError, match="look like degrees, not radians.*speed limit.*use --deg") as e:
        import_log(p, ColumnMap(units="rad"))
    assert (e.value.given, e.value.likely) == ("rad", "deg")
    df, rep = import_log(p, ColumnMap(units="deg"))  # said right, it imports
    assert len(df) == len(small)


def test_radians_given_as_degrees_are_caught_and_the_error_says_so(tmp_path, rig_log, rng):
    p = write(tmp_path, foreign(rig_log, rng, deg=False, jitter=0.0))
    with pytest.raises(UnitsError, match="look like radians, not degrees.*no joint moves more than.*use --rad") as e:
        import_log(p, ColumnMap(units="deg"))
    assert (e.value.given, e.value.likely, e.value.column) == ("deg", "rad", "Joint2")
    df, rep = import_log(p, ColumnMap(units="rad"))
    assert not rep.warnings and np.allclose(df["q_2"], rig_log["q_2"])


def test_too_little_motion_to_tell_imports_with_a_warning(tmp_path, rig_log, rng):
    still = rig_log.iloc[:5].copy()  # the arm at rest near q0 for 50 ms
    for j in range(1, 7):
        for c in (f"q_{j}", f"q_cmd_{j}"):
            still[c] = 0.01 * still[c]
    p = write(tmp_path, foreign(still, rng, deg=False, jitter=0.0))
    df, rep = import_log(p, ColumnMap(units="rad"))
    assert len(df) == 5 and rep.warnings and "too little motion to tell" in rep.text()


# ----------------------------------------------------------------------------- hostile files (issue 14)
def test_an_empty_file_a_bom_and_a_folder_are_named(tmp_path):
    import pytest as _pytest

    from scenarios.logs.importer import LogImportError, import_log

    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with _pytest.raises(LogImportError, match="empty.csv: the file is empty"):
        import_log(empty)
    with _pytest.raises(LogImportError, match="is a folder"):
        import_log(tmp_path)
    bom = tmp_path / "bom.csv"
    bom.write_text("\ufefft,q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0,0\n0.01,0,0,0,0,0,0\n", encoding="utf-8")
    df, report = import_log(bom)  # a BOM is not part of the first column's name
    assert report.mapping["time"] == "t" and len(df) == 2


def test_a_truncated_last_row_is_named_by_its_file_line(tmp_path):
    import pytest as _pytest

    from scenarios.logs.importer import LogImportError, import_log

    f = tmp_path / "cut.csv"
    f.write_text("t,q1,q2,q3,q4,q5,q6\n\n0,0,0,0,0,0,0\n\n0.01,0,0")
    with _pytest.raises(LogImportError, match=r"row 1 \(line 5\) is truncated"):
        import_log(f)


def test_a_header_that_names_a_column_twice_is_refused(tmp_path):
    """pandas renames the second ``j1`` to ``j1.1``, which the layout guess then took for joint 2 (found by a
    hostile test)."""
    path = tmp_path / "dup.csv"
    path.write_text("time,j1,j1,j3,j4,j5,j6\n" + "".join(f"{k * 0.01:.2f},0,1,0,0,0,0\n" for k in range(50)))
    with pytest.raises(LogImportError, match=r"line 1: the header names column\(s\) \['j1'\] more than once"):
        import_log(path)
    path.write_text("time,j1,j2,j3,j4,j5,j6\n" + "".join(f"{k * 0.01:.2f},0,1,0,0,0,0\n" for k in range(50)))
    df, _ = import_log(path)
    assert (df["q_2"] == 1).all()


def _plain_log(path, header="time,j1,j2,j3,j4,j5,j6"):
    path.write_text(header + "\n" + "".join(f"{k * 0.01:.2f},{0.01 * k:.2f},0,0,0,0,0\n" for k in range(50)))
    return path


def test_a_column_given_two_meanings_is_refused_naming_it_and_both(tmp_path):
    """--commanded naming the joints' own columns said "found no column for joint 1"; --joints naming one
    column six times, or the time column as a joint, was imported (found by a hostile test)."""
    from scenarios.logs.importer import ColumnReusedError

    path = _plain_log(tmp_path / "arm.csv")
    six = ["j1", "j2", "j3", "j4", "j5", "j6"]
    with pytest.raises(ColumnReusedError, match=r"column 'j1' is used twice: as measured joint 1 \(guessed from "
                                                r"the column names\) and as commanded joint 1 \(--commanded"):
        import_log(path, ColumnMap(commanded=six))
    with pytest.raises(ColumnReusedError, match=r"column 'j1' is used twice: as measured joint 1 \(--joints, or "
                                                r"joints in --map\) and as commanded joint 1 \(--commanded"):
        import_log(path, ColumnMap(joints=six, commanded=six))
    with pytest.raises(ColumnReusedError, match=r"column 'j1' is used 6 times: as measured joints 1, 2, 3, 4, 5 "
                                                r"and 6 \(--joints") as e:
        import_log(path, ColumnMap(joints=["j1"] * 6))
    assert (e.value.column, e.value.times) == ("j1", 6)
    with pytest.raises(ColumnReusedError, match=r"column 'time' is used twice: as the time \(guessed"):
        import_log(path, ColumnMap(joints=["time", *six[1:]]))
    df, _ = import_log(path, ColumnMap(joints=six))  # each column once: imported
    assert len(df) == 50


def test_a_column_the_user_gave_a_meaning_is_not_guessed_into_another(tmp_path):
    """A 0/1 'state' column given as the suction was also guessed as the state label, and a 'gripper'
    column given as the state label also guessed as the suction: both refused as used twice, with no flag
    to turn the guess off (found by a review)."""
    rows = "".join(f"{0.01 * k:.2f},0,0,0,0,0,0,{int(k > 20)}\n" for k in range(50))
    for name, given, key in (("state", ColumnMap(suction="state"), "suction"),
                             ("gripper", ColumnMap(state="gripper"), "state")):
        path = tmp_path / f"{name}.csv"
        path.write_text(f"time,j1,j2,j3,j4,j5,j6,{name}\n" + rows)
        _, report = import_log(path, given)
        assert report.mapping[key] == name
        other = "state" if key == "suction" else "suction"
        assert report.mapping.get(other) is None


def test_joint_columns_with_a_unit_suffix_are_not_taken_for_velocities(tmp_path):
    """'q1_deg' matched the velocity pattern ('q1' + 'd' + 'eg'), so the measured joints read as used twice
    (found by a review)."""
    path = tmp_path / "deg.csv"
    path.write_text("time,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n"
                    + "".join(f"{0.01 * k:.2f},1,2,3,4,5,6\n" for k in range(50)))
    df, report = import_log(path, ColumnMap(units="deg"))
    assert report.mapping["joints"] == [f"q{j}_deg" for j in range(1, 7)]
    assert report.mapping.get("velocities") is None
    assert np.allclose(df["q_1"], np.radians(1))


def test_datetime_on_a_numeric_time_column_says_it_holds_numbers_and_which_unit(tmp_path):
    """It said "duplicate timestamp": pandas read 0.01 as 10 ns after 1970 (found by a hostile test)."""
    from scenarios.logs.importer import TimeUnitError

    with pytest.raises(TimeUnitError, match=r"column 'time' holds numbers \(the first is 0.0\), not dates: time "
                                            r"unit 'datetime' \(--time-unit.*use --time-unit s "):
        import_log(_plain_log(tmp_path / "s.csv"), ColumnMap(time_unit="datetime"))
    ms = tmp_path / "ms.csv"
    ms.write_text("t_ms,j1,j2,j3,j4,j5,j6\n" + "".join(f"{10 * k},0,0,0,0,0,0\n" for k in range(50)))
    with pytest.raises(TimeUnitError, match=r"the first is 0\).*use --time-unit ms ") as e:
        import_log(ms, ColumnMap(time_unit="datetime"))
    assert (e.value.column, e.value.suggested) == ("t_ms", "ms")


def test_a_commanded_angle_or_speed_no_joint_has_names_the_input_row_and_column(tmp_path):
    """A velocities column of 1e300 was imported and failed only as the log was written, naming the output
    log.csv; a commanded angle of 1e300 went through FK (found by a hostile test)."""
    head = "time,j1,j2,j3,j4,j5,j6,v1,v2,v3,v4,v5,v6,c1,c2,c3,c4,c5,c6\n"
    for bad, col, what in ((7, "v2", "speed"), (13, "c2", "commanded angle")):  # (0-based after the time)
        rows = []
        for k in range(50):
            vals = ["0"] * 18
            if k == 30:
                vals[bad] = "1e300"
            rows.append(f"{0.01 * k:.2f}," + ",".join(vals) + "\n")
        path = tmp_path / f"{col}.csv"
        path.write_text(head + "".join(rows))
        six = [f"j{j}" for j in range(1, 7)]
        with pytest.raises(LogImportError, match=rf"{path}: row 30 \(line 32\), column '{col}': 1e\+300 rad.* is no "
                                                 rf"joint's {what}"):
            import_log(path, ColumnMap(joints=six, velocities=[f"v{j}" for j in range(1, 7)],
                                       commanded=[f"c{j}" for j in range(1, 7)], units="rad"))


@pytest.mark.parametrize("last, unit, cell, shown", [("1e300", "s", "1e\\+300", "1e\\+300"), ("2e7", "s", "2e\\+07", "2e\\+07"),
                                                     ("2e10", "ms", "2e\\+10", "2e\\+07"),
                                                     ("2026-01-01T00:00:00", "datetime", "2026-01-01T00:00:00", "3.15e\\+07")])
def test_a_time_further_from_the_first_row_than_a_log_lasts_names_its_row_and_column(tmp_path, last, unit, cell,
                                                                                       shown):
    """A last time of 1e300 s was imported (found by a hostile test); 1e7 s (116 days) is the bound, in every
    unit, and a 1e7 s log is still imported."""
    first = "2025-01-01T00:00:00" if unit == "datetime" else "0"
    step = [f"2025-01-01T00:00:{k:02d}" for k in range(1, 40)] if unit == "datetime" else \
        [f"{k * (10 if unit == 'ms' else 0.01):g}" for k in range(1, 40)]
    path = tmp_path / "far.csv"
    path.write_text("time,j1,j2,j3,j4,j5,j6\n" + "".join(f"{t},0,0,0,0,0,0\n" for t in [first, *step, last]))
    with pytest.raises(LogImportError, match=rf"{path}: row 40 \(line 42\), column 'time': time {cell} is {shown} s "
                                             r"from the first row's .*a log lasts at most 1e\+07 s"):
        import_log(path, ColumnMap(time_unit=unit, units="rad"))
    path.write_text(path.read_text().replace(f"{last},", "1e7," if unit == "s" else
                                             ("1e10," if unit == "ms" else "2025-04-26T00:00:00,")))
    df, _ = import_log(path, ColumnMap(time_unit=unit, units="rad"))
    assert 9.9e6 < df["t"].iloc[-1] <= 1e7
