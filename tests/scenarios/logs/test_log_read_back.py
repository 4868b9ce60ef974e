"""A recorded run's log is parsed once: the writer reads the CSV back for its Parquet copy, and ``rig run``'s
metrics take that read instead of parsing the file a second time; it is what :func:`read_log` reads."""
import pandas as pd
import pytest

import scenarios.logs.format as fmt
from helpers import ONE_BLOCK
from planner import KinematicRobot, build_plan
from scenarios.logs.record import record

READ = fmt.read_log  # the function itself, bound before a test counts the calls to the module's name


@pytest.fixture
def reads(monkeypatch):
    """Every read_log call (the writer's and the recording's both go through the module's name)."""
    calls = []

    def counted(*a, **kw):
        calls.append(a[0])
        return READ(*a, **kw)

    monkeypatch.setattr(fmt, "read_log", counted)
    return calls


def _record(tmp_path):
    path = tmp_path / "log.csv"
    rec = record(build_plan(ONE_BLOCK).sample(0.01), KinematicRobot(), path, {"scenario": {"name": "one block"}},
                 "one block", progress=False)
    return path, rec


def test_the_parquet_copys_read_is_the_one_the_run_evaluates(tmp_path, reads):
    pytest.importorskip("pyarrow")
    path, rec = _record(tmp_path)
    log = rec.read_log(path)
    assert reads == [path] and (tmp_path / "log.parquet").is_file()
    fresh = READ(path)
    pd.testing.assert_frame_equal(log.df, fresh.df)
    assert log.meta == fresh.meta and log.meta["complete"] is True and log.path == fresh.path


def test_without_the_parquet_copy_the_log_is_read_from_the_file(tmp_path, reads, monkeypatch):
    monkeypatch.setattr(fmt, "parquet_available", lambda: False)
    path, rec = _record(tmp_path)
    assert rec.log is None and reads == []
    assert rec.read_log(path).meta["complete"] is True
    assert reads == [path] and not (tmp_path / "log.parquet").exists()
