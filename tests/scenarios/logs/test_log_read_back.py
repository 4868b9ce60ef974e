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


class _Refuses(KinematicRobot):
    """A backend whose port does not open."""

    def connect(self):
        raise OSError("could not open port /dev/ttyUSB0")


class _StopFails(KinematicRobot):
    """A backend whose last stop, on close, is not acknowledged."""

    def close(self):
        super().close()
        raise TimeoutError("no STOP ack")


def test_a_backend_that_does_not_connect_writes_no_log(tmp_path):
    called = []
    with pytest.raises(OSError, match="could not open port"):
        record(build_plan(ONE_BLOCK).sample(0.01), _Refuses(), tmp_path / "log.csv", {}, "x", progress=False,
               on_connected=lambda: called.append(1))
    assert called == [] and list(tmp_path.iterdir()) == []


def test_the_log_opens_after_on_connected_and_a_failure_there_closes_the_robot(tmp_path):
    robot, seen = KinematicRobot(), []
    rec = record(build_plan(ONE_BLOCK).sample(0.01), robot, tmp_path / "log.csv", {}, "x", progress=False,
                 on_connected=lambda: seen.append((robot.connected, (tmp_path / "log.csv").exists())))
    assert seen == [(True, False)] and rec.read_log(tmp_path / "log.csv").meta["complete"] is True

    def refuse():
        raise PermissionError("run folder not writable")

    robot = KinematicRobot()
    with pytest.raises(PermissionError):
        record(build_plan(ONE_BLOCK).sample(0.01), robot, tmp_path / "b.csv", {}, "x", progress=False,
               on_connected=refuse)
    assert not robot.connected and not (tmp_path / "b.csv").exists()


def test_a_stop_that_fails_on_close_leaves_the_log_marked_incomplete(tmp_path):
    """The robot disconnects before the log closes, so what goes wrong there reaches the log's metadata."""
    with pytest.raises(TimeoutError, match="no STOP ack"):
        record(build_plan(ONE_BLOCK).sample(0.01), _StopFails(), tmp_path / "log.csv", {}, "x", progress=False)
    assert READ(tmp_path / "log.csv").meta["complete"] is False
