"""The run log: one row per control tick, CSV always, Parquet when pyarrow is there.

The column set and units are documented in ``docs/log-format.md``. The writer
is incremental: rows go to the CSV as they come and the file is flushed at
least once a second, so a run killed mid-way leaves a readable log up to that
point. Metadata (scenario, backend, profile, versions, units) is written to
``<log>.meta.json`` before the first row and rewritten when the run ends.
"""
from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner import N_JOINTS, fk, matrix_to_pose
from planner.statemachine import Tick

from ..errors import EmptyRunLogError, LogError
from ..files import atomic_write_json

JOINTS = range(1, N_JOINTS + 1)
Q_CMD = [f"q_cmd_{j}" for j in JOINTS]
QD_CMD = [f"qd_cmd_{j}" for j in JOINTS]
Q = [f"q_{j}" for j in JOINTS]
QD = [f"qd_{j}" for j in JOINTS]
CUP = ["cup_x", "cup_y", "cup_z", "cup_rx", "cup_ry", "cup_rz"]
CUP_CMD = ["cup_cmd_x", "cup_cmd_y", "cup_cmd_z"]
BASE_COLUMNS = (["t", "tick", "block", "segment", "fb_time"] + Q_CMD + QD_CMD + Q + QD
                + ["suction_cmd", "suction", "gripping"] + CUP + CUP_CMD + ["faults"])
REQUIRED = ["t"] + Q
TEXT_COLUMNS = {"segment", "faults"}
#: columns that may be empty (unknown) in a valid log
NULLABLE = {"gripping", "faults", "fb_time", "segment", "block", "tick"}

UNITS = {"t": "s", "fb_time": "s", "q": "rad", "qd": "rad/s", "q_cmd": "rad", "qd_cmd": "rad/s",
         "cup_x/y/z": "m", "cup_rx/ry/rz": "rad (X-Y'-Z' intrinsic Euler)", "suction": "0/1",
         "twin extras": "m, rad, mm where the name ends in _mm, 0/1 flags"}
LOG_FORMAT_VERSION = 1
#: The largest joint angle (rad) or speed (rad/s) a log may hold: no arm turns 160,000 times, and values near
#: the float limit overflow every difference the checks take (a wrong column or unit).
MAX_JOINT_VALUE = 1e6
#: The longest a log may last (s), about 116 days: a longer time column is a wrong column or unit, and times
#: near the float limit lose every digit a tick needs.
MAX_LOG_SECONDS = 1e7


def _fmt_floats(values) -> list:
    """Python floats as :func:`_fmt` writes each (a batch's joint and pose columns, a block at a time)."""
    return ["%r" % v if v == v else "" for v in values]


def _fmt(x) -> str:
    if type(x) is float:  # the most of a log's values ("%r" % x is repr(x), without the call's cost)
        return "%r" % x if x == x else ""
    if isinstance(x, str):
        return x
    if x is None:
        return ""
    if isinstance(x, (bool, np.bool_)):
        return "1" if x else "0"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    xf = float(x)
    return "" if math.isnan(xf) else repr(xf)


class LogWriter:
    """Write ticks to ``path`` (a ``.csv``) as they happen.

    Use as the state machine's recorder: ``writer(tick)``. ``metadata`` is a
    JSON-able dict; ``flush_interval`` the longest time (s, wall clock) rows
    may sit in a buffer (rows are also written every 500 ticks). Call :meth:`close` (or use ``with``) to finish; with
    ``parquet=True`` and pyarrow installed a ``.parquet`` copy is written then.
    """

    def __init__(self, path, metadata: dict | None = None, *, flush_interval: float = 1.0,
                 parquet: bool = True, live=None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.meta_path = meta_path_for(self.path)
        # ``complete`` is always there: false until close() says otherwise, so a run killed at any
        # point leaves metadata that says its log is incomplete
        self.metadata = {"log_format": LOG_FORMAT_VERSION, "units": UNITS, **(metadata or {}), "complete": False}
        self.flush_interval = float(flush_interval)
        self.parquet = parquet
        self._file = open(self.path, "w", newline="")
        self._buf = io.StringIO()
        self._csv = csv.writer(self._buf)
        self._columns: list | None = None
        self._extra_keys: list = []
        self._last_flush = time.monotonic()
        self._pending: list = []
        self.batch = 500
        #: set when the run stopped early (a robot fault): the log is then not complete
        self.incomplete = False
        self.rows = 0
        #: the log as :func:`read_log` reads the finished file, once :meth:`close` has read it back for the Parquet
        #: copy (None otherwise): a caller that reads the log next takes this instead of parsing the CSV again
        self.read_back: Log | None = None
        #: ``live()`` -> dict of metadata that changes during the run (a link's counters): merged in at
        #: every flush and at the end, so a run killed at any point leaves counters at most a second old
        self.live = live
        self.write_metadata()

    def write_metadata(self, **updates) -> None:
        """Merge ``updates`` into the metadata and (re)write the sidecar atomically."""
        self.metadata.update(updates)
        atomic_write_json(self.meta_path, self.metadata, default=_json_default)

    def __call__(self, tick: Tick) -> None:
        fb = tick.feedback
        if self._columns is None:
            self._extra_keys = sorted(fb.extra)
            clash = set(self._extra_keys) & set(BASE_COLUMNS)
            if clash:
                raise LogError(f"{self.path}: backend extras {sorted(clash)} clash with log columns")
            self._columns = BASE_COLUMNS + self._extra_keys
            self._csv.writerow(self._columns)
            self.write_metadata(columns=self._columns)
            self.flush()
        self._pending.append(tick)
        if len(self._pending) >= self.batch or time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def _drain(self) -> None:
        """Write the buffered ticks, with FK of the whole batch at once."""
        ticks, self._pending = self._pending, []
        if not ticks:
            return
        fbs = [t.feedback for t in ticks]
        q, q_cmd = np.stack([fb.q for fb in fbs]), np.stack([t.q_cmd for t in ticks])
        # the batch's joint and pose columns as Python floats in two blocks (floats whatever the backend gave:
        # an int 0 is written 0.0)
        joints = np.hstack([q_cmd, np.stack([t.qd_cmd for t in ticks]), q, np.stack([fb.qd for fb in fbs])])
        poses = np.hstack([matrix_to_pose(fk(q)), fk(q_cmd)[:, :3, 3]])
        fmt, keys, write, put = _fmt, self._extra_keys, self._csv.writerow, self._buf.write
        commas = len(self._columns) - 1
        nans = itertools.repeat(float("nan"))  # a probe missing from a tick: NaN, written empty
        for tick, fb, js, ps in zip(ticks, fbs, joints.astype(float).tolist(), poses.astype(float).tolist()):
            row = [fmt(tick.t), fmt(tick.index), fmt(tick.block), fmt(tick.segment), fmt(fb.time)]
            row += _fmt_floats(js)  # q_cmd, qd_cmd, q, qd
            row += [fmt(tick.suction_cmd), fmt(fb.suction), fmt(fb.gripping)]
            row += _fmt_floats(ps)  # cup pose, commanded cup position
            row.append(";".join(fb.faults))
            # the probes are floats but for a few: _fmt's first case inline
            row += [("%r" % v if v == v else "") if type(v) is float else fmt(v) for v in map(fb.extra.get, keys, nans)]
            line = ",".join(row)
            if line.count(",") == commas and '"' not in line and "\n" not in line and "\r" not in line:
                put(line + "\r\n")  # no field the csv module would quote: the same bytes it writes
            else:
                write(row)
        self.rows += len(ticks)

    def flush(self) -> None:
        """Write what is buffered, whole rows in one write, and push it to disk."""
        self._drain()
        text = self._buf.getvalue()
        try:
            if text:
                self._file.write(text)
                self._buf.seek(0)
                self._buf.truncate()
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as e:  # a full disk, a lost mount: say which file
            raise OSError(e.errno, e.strerror, str(self.path)) from e
        self._last_flush = time.monotonic()
        if self.live is not None and self.rows:
            self.write_metadata(rows=self.rows, **self.live())

    def close(self, **final_metadata) -> None:
        """Flush, close, write the Parquet copy (if asked and possible) and the final metadata, last.

        The metadata is written last and atomically, so ``complete: true`` is
        never seen beside a log that is not whole. Where the flush fails (a
        full disk) the metadata still says ``complete: false`` with the
        error, and the error is raised.
        """
        if self._file.closed:
            return
        complete = final_metadata.pop("complete", True)
        try:
            self.flush()
        except OSError as e:
            try:
                self._file.close()
            except OSError:
                pass  # the same error again, from the file's own buffer
            self.write_metadata(rows=self.rows, complete=False, error=f"{type(e).__name__}: {e}")
            raise
        self._file.close()
        final = {"rows": self.rows, **(self.live() if self.live is not None else {}), **final_metadata,
                 "complete": bool(complete)}
        log = None
        if self.parquet and self.rows and parquet_available():
            log = read_log(self.path)
            log.meta.update(final)  # the copy carries the final metadata
            write_parquet(log, self.path.with_suffix(".parquet"))
        self.write_metadata(**final)
        if log is not None:  # the metadata as the sidecar now holds it, JSON's types: what read_log would give
            log.meta = _meta_object(self.meta_path.read_bytes(), str(self.meta_path))
            self.read_back = log

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close(complete=exc_type is None and not self.incomplete,
                   **({"error": f"{exc_type.__name__}: {exc}"} if exc_type is not None else {}))
        return False


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def meta_path_for(path) -> Path:
    path = Path(path)
    return path.with_name(path.stem + ".meta.json")


def parquet_available() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass
class Log:
    """A validated log: ``df`` (pandas DataFrame, one row per tick) and ``meta`` (dict)."""

    df: object
    meta: dict
    path: Path

    @property
    def t(self) -> np.ndarray:
        return self.df["t"].to_numpy(float)

    def joints(self, kind: str = "q") -> np.ndarray:
        """``(K, 6)`` array of ``q``, ``qd``, ``q_cmd`` or ``qd_cmd``."""
        cols = [f"{kind}_{j}" for j in JOINTS]
        missing = [c for c in cols if c not in self.df.columns]
        if missing:
            raise LogError(f"{self.path}: no columns {missing} in this log")
        return self.df[cols].to_numpy(float)

    def has(self, *cols) -> bool:
        return all(c in self.df.columns for c in cols)


def write_log_frame(df, path, metadata: dict | None = None, *, parquet: bool = True) -> Log:
    """Write a whole DataFrame in log format (CSV + metadata sidecar, Parquet if possible), read it back."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"log_format": LOG_FORMAT_VERSION, "units": UNITS, **(metadata or {}),
            "columns": list(df.columns), "rows": int(len(df)), "complete": True}
    df.to_csv(path, index=False, float_format="%.17g")
    atomic_write_json(meta_path_for(path), meta, default=_json_default)
    log = read_log(path)
    if parquet and parquet_available():
        write_parquet(log, path.with_suffix(".parquet"))
    return log


def write_parquet(log: Log, path) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(log.df, preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           b"rig.meta": json.dumps(log.meta, default=_json_default).encode()})
    pq.write_table(table, path)
    return Path(path)


def resolve_log_path(path) -> Path:
    """A log file, or a run folder holding ``log.parquet`` / ``log.csv``."""
    p = Path(path)
    if p.is_dir():
        csv_, pq = p / "log.csv", p / "log.parquet"
        if pq.exists() and csv_.exists() and csv_.stat().st_mtime > pq.stat().st_mtime:
            return csv_  # the Parquet copy is of an earlier run: the CSV is the log
        for found in (pq, csv_):
            if found.exists():
                return found
        raise LogError(f"{p}: folder holds no log.csv or log.parquet")
    if not p.exists():
        raise LogError(f"{p}: no such log file")
    return p


def read_log(path, *, validate: bool = True) -> Log:
    """Read a log (CSV or Parquet, or a run folder) and its metadata, and validate it.

    Validation: the required columns (``t``, ``q_1..q_6``), no extra joint
    columns (``q_7``), strictly increasing time, finite numbers. Errors name
    the file, the row (0-based data row, and the CSV line) and the column.
    """
    import pandas as pd

    p = resolve_log_path(path)
    meta = {}
    if p.suffix == ".parquet":
        try:
            import pyarrow.parquet as pq
        except ImportError as e:
            raise LogError(f"{p}: reading Parquet needs pyarrow (pip install 'arm-twin-rig[parquet]')") from e
        try:
            table = pq.read_table(p)
        except (OSError, ValueError) as e:  # pyarrow's ArrowInvalid is a ValueError
            raise LogError(f"{p}: not a readable Parquet file: {e}") from e
        raw = (table.schema.metadata or {}).get(b"rig.meta")
        meta = _meta_object(raw, f"{p}: its rig.meta") if raw else {}
        df = table.to_pandas()
    else:
        raw = p.read_bytes()
        cut = raw.rfind(b"\n") + 1
        partial = raw[cut:].strip()
        if partial:
            # a run killed mid-write leaves at most one incomplete row: read up to the last whole one
            meta["partial_last_row_dropped"] = True
        try:
            df = pd.read_csv(io.BytesIO(raw[:cut]), dtype={c: str for c in TEXT_COLUMNS}, keep_default_na=True)
        except pd.errors.EmptyDataError as e:
            why = _empty_run_reason(p)
            if why:
                raise EmptyRunLogError(p, why) from e
            raise LogError(f"{p}: the file is empty (no header row)") from e
        except (pd.errors.ParserError, UnicodeDecodeError) as e:
            raise LogError(f"{p}: not a readable CSV: {e}") from e
        mp = meta_path_for(p)
        if mp.exists():
            meta = {**_meta_object(mp.read_bytes(), str(mp)), **meta}
    log = Log(df=df, meta=meta, path=p)
    if validate:
        validate_log(log)
    return log


def _meta_object(raw: bytes, where: str) -> dict:
    """A log's metadata from its JSON bytes: LogError naming ``where`` unless it is a UTF-8 JSON object."""
    try:
        meta = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise LogError(f"{where}: metadata is not UTF-8 text (byte {raw[e.start]:#04x} at offset {e.start})") from e
    except json.JSONDecodeError as e:
        raise LogError(f"{where}: metadata is not valid JSON: {e}") from e
    if not isinstance(meta, dict):
        raise LogError(f"{where}: metadata must be a JSON object ({{...}}), got {type(meta).__name__}")
    if meta.get("scenario", {}) is None:  # no scenario: as if the key were not there
        del meta["scenario"]
    elif isinstance(meta.get("scenario"), dict) and meta["scenario"].get("resolved", {}) is None:
        del meta["scenario"]["resolved"]
    scenario = meta.get("scenario")
    if scenario is not None and not (isinstance(scenario, dict)
                                     and isinstance(scenario.get("resolved", {}), dict)):
        raise LogError(f"{where}: metadata key 'scenario' must be an object (with 'resolved' an object), "
                       f"got {json.dumps(scenario)[:60]}")
    return meta


def _empty_run_reason(p: Path) -> str | None:
    """Why the empty log ``p`` is a run that wrote no row, from its metadata (None if nothing says so)."""
    mp = meta_path_for(p)
    try:
        meta = _meta_object(mp.read_bytes(), str(mp)) if mp.exists() else {}
    except (OSError, LogError):
        return None
    import pandas as pd

    return incomplete_reason(Log(df=pd.DataFrame(), meta=meta, path=p))


def incomplete_reason(log: Log) -> str | None:
    """Why ``log`` is not the whole run (None when it is, or when nothing says: a log without metadata).

    A rig log's metadata says ``complete`` from its first row on and true
    only once the run ended normally; a run stopped by a fault, killed, or
    short of disk leaves it false (or, from an older rig, missing).
    """
    meta = log.meta
    if meta.get("partial_last_row_dropped"):
        return "its last row was cut off mid-write (the run was killed)"
    if not meta or "log_format" not in meta:
        return None
    if "complete" not in meta:
        return "its metadata has no 'complete' key (the run was killed before it ended)"
    if meta["complete"] is not True:
        fault = (meta.get("fault") or {}).get("message") if isinstance(meta.get("fault"), dict) else None
        why = f"the run stopped on a fault: {fault}" if fault else meta.get("error") or "the run did not end"
        return f"its metadata says complete: false ({why}; {meta.get('rows', '?')} rows)"
    return None


def validate_log(log: Log) -> None:
    df, p = log.df, log.path
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise LogError(f"{p}: missing column(s) {missing}; a log needs t and q_1..q_{N_JOINTS}")
    if f"q_{N_JOINTS + 1}" in df.columns:
        raise LogError(f"{p}: column q_{N_JOINTS + 1} found: this arm has {N_JOINTS} joints")
    for kind in ("qd", "q_cmd", "qd_cmd"):  # each joint group is all six columns or none
        have = [j for j in range(1, N_JOINTS + 1) if f"{kind}_{j}" in df.columns]
        if have and len(have) < N_JOINTS:
            lost = [f"{kind}_{j}" for j in range(1, N_JOINTS + 1) if j not in have]
            raise LogError(f"{p}: missing column(s) {lost} ({kind}_{{{','.join(map(str, have))}}} are there): "
                           f"{kind} is all {N_JOINTS} joints or none")
    if len(df) == 0:
        raise LogError(f"{p}: the log has a header but no rows")
    for col in df.columns:
        if col in TEXT_COLUMNS:
            continue
        values = pd_numeric(df[col])
        if values is None:
            raise LogError(f"{p}: column {col!r} holds text where numbers are expected "
                           f"(row {first_bad_text(df[col])})")
        bad = ~np.isfinite(values)
        if col in NULLABLE:
            bad &= ~np.isnan(values)
        if bad.any():
            i = int(np.argmax(bad))
            raise LogError(f"{p}: row {i} (line {i + 2}), column {col!r}: value {_plain(df[col].iloc[i])!r} "
                           "is not a finite number")
    for col in Q + QD + Q_CMD + QD_CMD:
        if col in df.columns:
            v = df[col].to_numpy(float)
            big = np.abs(v) > MAX_JOINT_VALUE
            if big.any():
                i = int(np.argmax(big))
                unit = UNITS[col.rsplit("_", 1)[0]]
                raise LogError(f"{p}: row {i} (line {i + 2}), column {col!r}: {float(v[i]):.6g} {unit} is no joint "
                               f"{'speed' if col.startswith('qd') else 'angle'} (at most {MAX_JOINT_VALUE:g} {unit} "
                               "in size): a wrong column or unit?")
    t = df["t"].to_numpy(float)
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0)) + 1
        raise LogError(f"{p}: row {i} (line {i + 2}), column 't': time {float(t[i])!r} s does not increase "
                       f"(previous row has {float(t[i - 1])!r} s)")


def _plain(x):
    """A cell as a person writes it: 1.5, inf, 'abc' (not np.float64(1.5))."""
    return x.item() if hasattr(x, "item") else x


def pd_numeric(series):
    import pandas as pd

    try:
        return pd.to_numeric(series, errors="raise").to_numpy(float)
    except (ValueError, TypeError):
        return None


def first_bad_text(series) -> int:
    import pandas as pd

    coerced = pd.to_numeric(series, errors="coerce")
    bad = coerced.isna() & series.notna()
    return int(np.argmax(bad.to_numpy()))


# ----------------------------------------------------------------------------- events
#: ``events.csv`` in a run folder: one row per backend event, in time order (see docs/log-format.md).
EVENTS_FILE = "events.csv"
EVENT_COLUMNS = ("time", "kind", "block", "segment", "message")


def write_events(path, events) -> Path:
    """Write ``events`` (dicts with ``time``, ``kind``, ``block`` (1-based or None), ``segment``,
    ``message``) to ``path`` as CSV, atomically; an empty list writes the header alone."""
    from ..files import atomic_write

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(EVENT_COLUMNS)
    for e in events:
        w.writerow([_fmt(e.get(c)) for c in EVENT_COLUMNS])
    return atomic_write(path, buf.getvalue())


def read_events(path) -> list[dict]:
    """The events of ``events.csv`` (a file or a run folder): ``time`` float, ``block`` int or None."""
    p = Path(path)
    if p.is_dir():
        p = p / EVENTS_FILE
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError as e:
        raise LogError(f"{p}: no such events file") from e
    rows = list(csv.DictReader(io.StringIO(text)))
    if text and (not rows and text.split("\n", 1)[0].split(",") != list(EVENT_COLUMNS)):
        raise LogError(f"{p}: header must be {','.join(EVENT_COLUMNS)}")
    out = []
    for i, r in enumerate(rows):
        if set(r) != set(EVENT_COLUMNS):
            raise LogError(f"{p}: line {i + 2}: expected the columns {list(EVENT_COLUMNS)}, got {list(r)}")
        try:
            t = float(r["time"])
            block = int(r["block"]) if r["block"] else None
        except ValueError as e:
            raise LogError(f"{p}: line {i + 2}: time {r['time']!r} and block {r['block']!r} must be numbers") from e
        out.append({"time": t, "kind": r["kind"], "block": block, "segment": r["segment"], "message": r["message"]})
    return out
