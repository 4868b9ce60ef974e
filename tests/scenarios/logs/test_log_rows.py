"""The log writer's rows: each value written as _fmt writes it alone, in column order (the writer formats a
batch's joint and pose columns in blocks; this holds it to the one-value-at-a-time rule). Those columns are
floats whatever a backend hands over: an int 0 there is written 0.0."""
import csv
import dataclasses
import io
import math

import numpy as np

from planner import fk
from planner.robot import Feedback
from planner.statemachine import Tick
from scenarios.logs.format import BASE_COLUMNS, LogWriter, _fmt, matrix_to_pose


def _ticks(n=40, seed=3):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        q = rng.uniform(-1, 1, 6)
        qd = rng.uniform(-1, 1, 6).astype(np.float32) if i % 3 == 0 else rng.uniform(-1, 1, 6)
        if i == 5:
            qd[2] = np.nan  # a joint speed a backend could not measure
        extra = {"a_mm": float(rng.normal()), "b_flag": bool(i % 2), "c_np": np.float64(rng.normal()),
                 "d_int": i, "e_nan": float("nan")}
        if i == 7:
            del extra["a_mm"]  # a probe missing this tick: NaN, written empty
        fb = Feedback(time=0.01 * i if i != 4 else None, q=q, qd=qd, suction=bool(i > 10),
                      gripping=None if i < 3 else bool(i % 4), faults=("overheat",) if i == 9 else (),
                      extra=extra)
        q_cmd = [0, 1, 0, -1, 0, 0] if i == 11 else q + 1e-3  # a backend's plain list of ints: floats all the same
        out.append(Tick(index=i, t=0.01 * i, segment="q0->start" if i < 20 else "", block=1 + i // 20,
                        q_cmd=q_cmd, qd_cmd=rng.uniform(-1, 1, 6), suction_cmd=bool(i > 9), feedback=fb))
    return out


def _expected_row(tick, keys) -> list:
    """The row of ``tick``, each value as _fmt writes it alone."""
    fb = tick.feedback
    cup = matrix_to_pose(fk(np.asarray(fb.q)[None]))[0]
    cmd = fk(np.asarray(tick.q_cmd)[None])[0, :3, 3]
    floats = [float(x) for x in (*tick.q_cmd, *tick.qd_cmd, *fb.q, *fb.qd)]
    raw = [tick.t, tick.index, tick.block, tick.segment, fb.time, *floats,
           tick.suction_cmd, fb.suction, fb.gripping, *cup, *cmd, ";".join(fb.faults)]
    return [_fmt(x) for x in raw + [fb.extra.get(k, math.nan) for k in keys]]


def test_every_value_is_written_as_fmt_writes_it_alone(tmp_path):
    ticks = _ticks()
    path = tmp_path / "log.csv"
    with LogWriter(path, parquet=False) as w:
        for k, t in enumerate(ticks):
            w(t)
            if k == 17:
                w.flush()  # two batches
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    keys = sorted(ticks[0].feedback.extra)
    assert rows[0] == BASE_COLUMNS + keys
    for tick, got in zip(ticks, rows[1:], strict=True):
        assert got == _expected_row(tick, keys), tick.index
    assert rows[6][BASE_COLUMNS.index("qd_3")] == "" and rows[5][BASE_COLUMNS.index("fb_time")] == ""
    assert rows[8][len(BASE_COLUMNS)] == ""  # the missing probe
    assert rows[12][BASE_COLUMNS.index("q_cmd_2")] == "1.0"
    assert {r[len(BASE_COLUMNS) + 1] for r in rows[1:]} == {"0", "1"}  # a bool extra: 0/1, not 0.0/1.0


def test_fmt_writes_each_type_as_the_format_says():
    assert [_fmt(x) for x in (0.1, np.float64(0.1), np.float32(0.5), float("nan"), np.nan, float("inf"))] == \
        ["0.1", "0.1", "0.5", "", "", "inf"]
    assert [_fmt(x) for x in (True, np.bool_(False), 3, np.int64(-2), None, "x")] == ["1", "0", "3", "-2", "", "x"]


def test_the_file_is_the_csv_modules_bytes_and_a_field_it_would_quote_is_quoted(tmp_path):
    """Rows without a field to quote are joined by the writer itself: the file must still be, byte for byte, what
    csv.writer writes for the same rows, and a comma, a quote or a line break in a fault, a segment or a text
    probe must come back whole."""
    odd = {2: dict(faults=('limit "hit", joint2',)), 3: dict(segment="a,b"), 4: dict(text="two\nlines"),
           5: dict(text='say "x"'), 6: dict(text="cr\rhere")}
    ticks = []
    for i, t in enumerate(_ticks(10)):
        o = odd.get(i, {})
        fb = dataclasses.replace(t.feedback, faults=o.get("faults", t.feedback.faults),
                                 extra={**t.feedback.extra, "text": o.get("text", "plain")})
        ticks.append(dataclasses.replace(t, segment=o.get("segment", t.segment), feedback=fb))
    path = tmp_path / "log.csv"
    with LogWriter(path, parquet=False) as w:
        for t in ticks:
            w(t)
    keys = sorted(ticks[0].feedback.extra)
    want = io.StringIO()
    writer = csv.writer(want)
    writer.writerow(BASE_COLUMNS + keys)
    for t in ticks:
        writer.writerow(_expected_row(t, keys))
    assert path.read_bytes() == want.getvalue().encode()
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[3][BASE_COLUMNS.index("faults")] == 'limit "hit", joint2'
    assert rows[4][BASE_COLUMNS.index("segment")] == "a,b"
    assert [r[len(BASE_COLUMNS) + keys.index("text")] for r in rows[5:8]] == ["two\nlines", 'say "x"', "cr\rhere"]
