"""Import hardware logs from elsewhere into the rig's log format.

A hardware log is usually a CSV of time plus six joint angles, sometimes
with commanded angles, velocities, a suction column and a state label, in
degrees or radians, with arbitrary column names and a time column in
seconds, milliseconds or wall-clock timestamps. :func:`import_log` reads
one through an explicit :class:`ColumnMap` (or guesses a common layout and
says what it assumed), checks it, and returns a validated DataFrame in the
rig's columns (``docs/log-format.md``) plus a report.

Problems fail the import with row (0-based data row and file line) and
column: NaN values, rows out of order, duplicate timestamps, a truncated
last row, a wrong joint count, values beyond the joint limits. Three can be
repaired on request (``drop_truncated``, ``sort``, ``drop_duplicates``); the
report lists every change. Gaps in time are kept and reported, never
interpolated.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner import DEFAULT_ARM, N_JOINTS, fk, matrix_to_pose

from ..tomlfile import TomlFile
from .import_map import (MAP_KEYS, TIME_UNITS, ColumnReusedError, LogImportError, TimeUnitError,  # noqa: F401
                         UnitsError, guess_mapping)



#: Units from the data: a measured joint faster than this many times the lab's speed limit (99th percentile
#: of its row-to-row speed) is impossible in that unit.
IMPOSSIBLE_SPEED = 3.0
#: ... and a log whose joints all move less than this (deg, largest excursion of any joint) shows too little
#: motion to tell its unit by the motion.
STILL_DEG = 2.0


@dataclass
class ColumnMap:
    """Which columns of the foreign file mean what.

    ``time``: column name; ``time_unit``: ``s``, ``ms``, ``us``, ``ns`` or
    ``datetime`` (ISO timestamps); ``units``: ``deg`` or ``rad`` for angles
    (velocities in the same unit per second); ``joints``: six measured-angle
    columns; ``commanded``, ``velocities``: six columns each, optional;
    ``suction``: 0/1 (or true/false, on/off) column, optional; ``state``:
    a label column, optional.
    """

    time: str | None = None
    time_unit: str | None = None
    units: str | None = None
    joints: list | None = None
    commanded: list | None = None
    velocities: list | None = None
    suction: str | None = None
    state: str | None = None
    delimiter: str | None = None

    @classmethod
    def from_file(cls, path) -> "ColumnMap":
        path = Path(path)
        if not path.exists():
            raise LogImportError(f"mapping {path}: no such file")
        if path.is_dir():
            raise LogImportError(f"mapping {path}: is a folder, not a mapping file (TOML)")

        def error(file, _key, message, line=None):  # what TomlFile raises when it cannot read or parse the file
            return LogImportError(f"mapping {file}" + (f":{line}" if line else "") + f": {message}")

        data = TomlFile(path, error_cls=error).data
        unknown = set(data) - MAP_KEYS
        if unknown:
            raise LogImportError(f"mapping {path}: unknown key(s) {sorted(unknown)}; expected {sorted(MAP_KEYS)}")
        m = cls(**data)
        m.validate(str(path))
        return m

    def validate(self, where: str = "mapping") -> None:
        if self.time_unit is not None and self.time_unit not in (*TIME_UNITS, "datetime"):
            raise LogImportError(f"{where}: time_unit {self.time_unit!r}; expected one of "
                               f"{[*TIME_UNITS, 'datetime']}")
        if self.units is not None and self.units not in ("deg", "rad"):
            raise LogImportError(f"{where}: units {self.units!r}; expected 'deg' or 'rad'")
        for key in ("time", "suction", "state"):
            v = getattr(self, key)
            if v is not None and not isinstance(v, str):
                raise LogImportError(f"{where}: {key}: expected a column name (a string), got {v!r}")
        d = self.delimiter
        if d is not None and (not isinstance(d, str) or len(d) != 1 or d in "\"\r\n"):
            raise LogImportError(f"{where}: delimiter: expected one character such as \",\" \";\" or "
                                 f"\"\\t\", got {d!r}")
        for key in ("joints", "commanded", "velocities"):
            cols = getattr(self, key)
            if cols is not None and (not isinstance(cols, list) or not all(isinstance(c, str) for c in cols)):
                raise LogImportError(f"{where}: {key}: expected a list of column names, got {cols!r}")


@dataclass
class ImportReport:
    """What the import assumed, repaired and found."""

    source: Path
    mapping: dict
    assumptions: list = field(default_factory=list)
    repairs: list = field(default_factory=list)
    gaps: list = field(default_factory=list)  # (row, t_before, t_after, dt)
    warnings: list = field(default_factory=list)
    rows: int = 0
    median_dt: float = float("nan")

    def text(self) -> str:
        lines = [f"imported {self.rows} rows from {self.source} (median period {self.median_dt * 1000:.2f} ms)"]
        lines += [f"  assumed: {a}" for a in self.assumptions]
        lines += [f"  repaired: {r}" for r in self.repairs]
        lines += [f"  warning: {w}" for w in self.warnings]
        for row, t0, t1, dt in self.gaps[:10]:
            lines.append(f"  gap: {dt * 1000:.1f} ms between t={t0:.4f} and t={t1:.4f} s (before data row {row}); "
                         "kept, not interpolated")
        if len(self.gaps) > 10:
            lines.append(f"  ... and {len(self.gaps) - 10} more gaps")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"source": str(self.source), "mapping": self.mapping, "assumptions": self.assumptions,
                "repairs": self.repairs, "warnings": self.warnings, "gaps": [list(g) for g in self.gaps],
                "rows": self.rows,
                "median_dt_s": self.median_dt}




def _truncated_last_row(text: str, delimiter: str) -> bool:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if len(lines) < 2:
        return False
    header, last = csv.reader(io.StringIO(lines[0] + "\n" + lines[-1] + "\n"), delimiter=delimiter)
    cut_after_delimiter = not text.endswith("\n") and last and last[-1] == ""
    return len(last) < len(header) or bool(cut_after_delimiter)


def import_log(path, mapping: ColumnMap | None = None, *, drop_truncated: bool = False, sort: bool = False,
               drop_duplicates: bool = False, arm=DEFAULT_ARM, gap_factor: float = 3.0):
    """Read a foreign CSV; return ``(df, report)`` with ``df`` in the rig's log columns.

    Raises :class:`LogImportError` on the first problem that was not repaired.
    The steps, in order: read the table, map its columns, convert time and
    angles to seconds and radians, put the rows in time order, check the
    joint limits, build the log frame, and find the gaps.
    """
    path = Path(path)
    mapping = mapping or ColumnMap()
    mapping.validate()
    where = _Where(path)
    report = ImportReport(source=path, mapping={})
    raw = _read_table(path, mapping.delimiter, drop_truncated, report, where)
    return import_table(raw, mapping, report, where, sort=sort, drop_duplicates=drop_duplicates, arm=arm,
                        gap_factor=gap_factor)


def import_table(raw, mapping: ColumnMap, report: ImportReport, where, *, sort: bool = False,
                 drop_duplicates: bool = False, arm=DEFAULT_ARM, gap_factor: float = 3.0):
    """The checks and conversion of :func:`import_log` on a table already read (``raw``, a DataFrame of
    the foreign columns); other readers (``rig import FILE.mcap``) share them. ``where`` names the source
    in errors (a :class:`_Where` also knows each row's file line). Returns ``(df, report)``."""
    if not isinstance(where, _Where):
        where = _Where(where)
    m = guess_mapping(list(raw.columns), mapping, report, where)
    report.mapping = {k: getattr(m, k) for k in sorted(MAP_KEYS) if getattr(m, k) is not None}
    t = _time_seconds(raw, m, report, where)
    values = _numeric_columns(raw, m, where)
    idx, t = _time_order(t, m, sort, drop_duplicates, report, where)
    scale = _angle_scale(values, m, report)
    _check_units(values, idx, t, m, "deg" if scale != 1.0 else "rad", arm, report, where)
    q = np.stack([values[c][idx] * scale for c in m.joints], axis=1)
    _check_joint_limits(q, idx, m, arm, where)
    df = _log_frame(raw, m, t, q, idx, values, scale, arm, report, where)
    report.rows = len(df)
    _find_gaps(t, gap_factor, report)
    return df, report


class _Where(str):
    """The file's name as errors print it, which also knows the file line of each data row
    (blank lines and quoted line breaks included): ``where.row(i)``."""

    lines: list | None = None  # None: not a text file (an MCAP topic), rows have no lines

    def row(self, i: int) -> str:
        """Data row ``i`` (0-based) and its line in the file (the header is line 1 without blank lines)."""
        if self.lines is None:
            return f"row {i}"
        line = self.lines[i] if 0 <= i < len(self.lines) else i + 2
        return f"row {i} (line {line})"


def _data_lines(text: str, delimiter: str) -> list:
    """The file line (1-based) where each data row ends, skipping blank lines as pandas does."""
    out, header = [], False
    reader = csv.reader(io.StringIO(text), delimiter=delimiter)
    try:
        for fields in reader:
            if not fields or all(not f.strip() for f in fields) and len(fields) <= 1:
                continue
            if header:
                out.append(reader.line_num)
            header = True
    except csv.Error:  # pandas reports the same file as unreadable, with its own words
        pass
    return out


def _read_table(path: Path, delimiter: str | None, drop_truncated: bool, report: ImportReport, where: _Where):
    """The file as a DataFrame of its raw columns (names stripped), a truncated last row dropped on request;
    ``where.lines`` is set to the file line of each data row."""
    import pandas as pd

    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError as e:
        raise LogImportError(f"{where}: no such file") from e
    except IsADirectoryError as e:
        raise LogImportError(f"{where}: is a folder, not a CSV file") from e
    except UnicodeDecodeError as e:
        raise LogImportError(f"{where}: not UTF-8 text: {e}") from e
    if not text.strip():
        raise LogImportError(f"{where}: the file is empty (no header row)")
    delim = delimiter
    if delim is None:
        try:
            delim = csv.Sniffer().sniff(text.splitlines()[0] if text else ",", delimiters=",;\t ").delimiter
        except csv.Error:
            delim = ","
        if delim != ",":
            report.assumptions.append(f"delimiter {delim!r}")
    truncated = _truncated_last_row(text, delim)
    header = [c.strip() for c in next(csv.reader(io.StringIO(text.splitlines()[0]), delimiter=delim), [])]
    twice = sorted({c for c in header if header.count(c) > 1})
    if twice:  # pandas would rename the second one (j1.1) and a joint could be read from the wrong column
        raise LogImportError(f"{where}: line 1: the header names column(s) {twice} more than once; every column "
                             "needs its own name")
    try:
        raw = pd.read_csv(io.StringIO(text), sep=delim, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, csv.Error, ValueError) as e:
        raise LogImportError(f"{where}: not a readable CSV (delimiter {delim!r}): {e}") from e
    raw.columns = [str(c).strip() for c in raw.columns]
    where.lines = _data_lines(text, delim)
    n_file_rows = len(raw)
    if n_file_rows == 0:
        raise LogImportError(f"{where}: the file has a header but no data rows")
    if truncated:
        if not drop_truncated:
            raise LogImportError(f"{where}: {where.row(n_file_rows - 1)} is truncated (fewer "
                               "fields than the header); pass --drop-truncated to drop it")
        raw = raw.iloc[:-1].reset_index(drop=True)
        report.repairs.append(f"dropped the truncated last row ({where.row(n_file_rows - 1)})")
        if len(raw) == 0:
            raise LogImportError(f"{where}: no data rows left after dropping the truncated one")
    return raw


def _time_seconds(raw, m: ColumnMap, report: ImportReport, where: str) -> np.ndarray:
    """The time column in seconds from its first row, in file order; the unit guessed when not given."""
    import pandas as pd

    tcol = raw[m.time]
    unit = m.time_unit
    if unit is None:
        unit = _guess_time_unit(m.time, tcol)
        report.assumptions.append(f"time unit {unit!r}")
    if unit == "datetime":
        if m.time_unit == "datetime" and pd.to_numeric(tcol, errors="coerce").notna().all():
            raise TimeUnitError(where, m.time, unit, _guess_time_unit(m.time, tcol), _plain(tcol.iloc[0]))
        ts = pd.to_datetime(tcol, errors="coerce", utc=True)
        bad = ts.isna().to_numpy()
        if bad.any():
            i = int(np.argmax(bad))
            raise LogImportError(f"{where}: {where.row(i)}, column {m.time!r}: {tcol.iloc[i]!r} is not a timestamp")
        return _within_span((ts - ts.iloc[0]).dt.total_seconds().to_numpy(float), tcol, m.time, where)
    tn = pd.to_numeric(tcol, errors="coerce").to_numpy(float)
    _finite_or_fail(tn, m.time, where, where.row)
    with np.errstate(over="ignore", invalid="ignore"):  # times near the float limit: inf, refused below
        return _within_span((tn - tn[0]) * TIME_UNITS[unit], tcol, m.time, where)


def _within_span(t: np.ndarray, tcol, col: str, where) -> np.ndarray:
    """``t`` (s from the first row), unless a row lies further from the first than a log can last
    (:data:`.format.MAX_LOG_SECONDS`): then that row and column are named."""
    from .format import MAX_LOG_SECONDS

    far = ~(np.abs(t) <= MAX_LOG_SECONDS)
    if far.any():
        i = int(np.argmax(far))
        cell = [_plain(tcol.iloc[k]) for k in (i, 0)]
        at, first = (f"{x:g}" if isinstance(x, float) else x for x in cell)
        raise LogImportError(f"{where}: {where.row(i)}, column {col!r}: time {at} is "
                             f"{abs(t[i]):.3g} s from the first row's {first}; a log lasts at most "
                             f"{MAX_LOG_SECONDS:g} s (about {MAX_LOG_SECONDS / 86400:.0f} days): is it the time "
                             "column, and is --time-unit right?")
    return t


def _numeric_columns(raw, m: ColumnMap, where: str) -> dict:
    """Every angle and velocity column as finite floats in the file's units, by column name."""
    import pandas as pd

    values = {}
    for c in list(m.joints) + list(m.commanded or []) + list(m.velocities or []):
        v = pd.to_numeric(raw[c], errors="coerce").to_numpy(float)
        _finite_or_fail(v, c, where, where.row, raw[c])
        values[c] = v
    return values


def _angle_scale(values: dict, m: ColumnMap, report: ImportReport) -> float:
    """Radians per unit of the file's angles; degrees or radians guessed from the values when not given."""
    units = m.units
    if units is None:
        biggest = max(np.abs(values[c]).max() for c in m.joints)
        units = "deg" if biggest > 2 * math.pi + 0.1 or any("deg" in c.lower() for c in m.joints) else "rad"
        report.assumptions.append(f"angles in {units} (largest |angle| {biggest:.3f})")
    return math.pi / 180 if units == "deg" else 1.0


def _reading(values: dict, m: ColumnMap, idx, t, scale: float, arm) -> dict:
    """The measured joints read with ``scale`` (rad per unit): whether a joint goes beyond its limits, its
    99th-percentile speed over the lab's limit (the largest of the joints, and which), its excursion (deg)."""
    q = np.stack([values[c][idx] * scale for c in m.joints], axis=1)
    beyond = bool(np.any((q < arm.q_min - 1e-9) | (q > arm.q_max + 1e-9)))
    dt = np.diff(t)
    ok = dt > 0
    with np.errstate(over="ignore", invalid="ignore"):  # angles near the float limit: inf, impossible either way
        if ok.sum() >= 2:
            speed = np.percentile(np.abs(np.diff(q, axis=0)[ok] / dt[ok, None]), 99, axis=0) / arm.v_max
        else:
            speed = np.zeros(N_JOINTS)
        moved = np.degrees(q.max(axis=0) - q.min(axis=0))
    return {"beyond": beyond, "speed": float(speed.max()), "fast": int(np.argmax(speed)),
            "moved": float(moved.max()), "most": int(np.argmax(moved))}


def _check_units(values: dict, idx, t, m: ColumnMap, given: str, arm, report: ImportReport, where: str) -> None:
    """Degrees given as radians or the reverse (:class:`UnitsError`), from what the joints do in each reading;
    a log with too little motion to tell gets a warning in ``report``."""
    other = "rad" if given == "deg" else "deg"
    scales = {"deg": math.pi / 180, "rad": 1.0}
    r = {u: _reading(values, m, idx, t, scales[u], arm) for u in ("deg", "rad")}
    impossible = {u: r[u]["beyond"] or r[u]["speed"] > IMPOSSIBLE_SPEED for u in r}
    still = {u: r[u]["moved"] < STILL_DEG for u in r}
    g, o = r[given], r[other]
    if impossible[given] and not impossible[other]:
        why = (f"read as {given}, joint{g['fast'] + 1} moves at {g['speed']:.3g}x the lab's speed limit"
               if g["speed"] > IMPOSSIBLE_SPEED and not g["beyond"] else f"read as {given}, a joint goes beyond its "
               f"limits; read as {other}, every joint stays inside them at up to {o['speed']:.2g}x the speed limit")
        raise UnitsError(where, given, other, why, m.joints[g["fast"]])
    if still[given] and not still[other] and not impossible[other]:
        raise UnitsError(where, given, other, f"read as {given}, no joint moves more than {g['moved']:.3g} deg in "
                         f"{t[-1] - t[0]:.3g} s; read as {other}, joint{o['most'] + 1} moves {o['moved']:.3g} deg, "
                         "as an arm at work does", m.joints[o["most"]])
    if not impossible[given] and not impossible[other] and still[given] == still[other]:
        report.warnings.append(f"too little motion to tell degrees from radians: the angles were taken as {given} "
                               f"(no joint moves more than {g['moved']:.3g} deg that way, {o['moved']:.3g} deg the "
                               "other); check them")


def _time_order(t, m: ColumnMap, sort: bool, drop_duplicates: bool, report: ImportReport, where: str) -> tuple:
    """``(idx, t)``: the file rows to keep, in time order, and their times.

    Rows out of order and duplicate timestamps fail unless ``sort`` /
    ``drop_duplicates`` repair them (the first row of a timestamp is kept).
    """
    order_bad = np.flatnonzero(np.diff(t) < 0)
    if order_bad.size:
        i = int(order_bad[0]) + 1
        if not sort:
            raise LogImportError(f"{where}: {where.row(i)}, column {m.time!r}: time {t[i]:.6f} s is before the previous "
                               f"row's {t[i - 1]:.6f} s (rows out of order); pass --sort to sort by time")
        report.repairs.append(f"sorted {order_bad.size} out-of-order row(s) by time (first at {where.row(i)})")
    perm = np.argsort(t, kind="stable")
    t = t[perm]
    dup = np.flatnonzero(np.diff(t) == 0) + 1
    keep = np.ones(len(t), bool)
    if dup.size:
        i = int(perm[dup[0]])
        if not drop_duplicates:
            raise LogImportError(f"{where}: {where.row(i)}, column {m.time!r}: duplicate timestamp {t[dup[0]]:.6f} s; "
                               "pass --drop-duplicates to keep the first row of each timestamp")
        keep[dup] = False
        report.repairs.append(f"dropped {dup.size} row(s) with a duplicate timestamp (first at {where.row(i)})")
    return perm[keep], t[keep]


def _check_joint_limits(q, idx, m: ColumnMap, arm, where: str) -> None:
    """Fail on the first measured angle beyond its joint's limits (``q`` rad, row ``r`` is file row ``idx[r]``)."""
    over = (q < arm.q_min - 1e-9) | (q > arm.q_max + 1e-9)
    if over.any():
        r, j = np.argwhere(over)[0]
        i = int(idx[r])
        deg = float(np.degrees(q[r, j]))
        shown = f"{deg:.2f}" if abs(deg) < 1e6 else f"{deg:.3g}"
        raise LogImportError(f"{where}: {where.row(i)}, column {m.joints[j]!r}: joint{j + 1} = "
                           f"{shown} deg is beyond its limit [{np.degrees(arm.q_min[j]):.0f}, "
                           f"{np.degrees(arm.q_max[j]):.0f}] deg (wrong units? use --deg or --rad)")


def _log_frame(raw, m: ColumnMap, t, q, idx, values: dict, scale: float, arm, report: ImportReport, where: str):
    """The rig's log columns (``docs/log-format.md``): time, joints, commands, velocities, suction, state, cup."""
    import pandas as pd

    out = {"t": t}
    for j in range(N_JOINTS):
        out[f"q_{j + 1}"] = q[:, j]
    if m.commanded:
        qc = np.stack([_bounded(values[c][idx] * scale, c, idx, where, "commanded angle", "rad")
                       for c in m.commanded], axis=1)
        for j in range(N_JOINTS):
            out[f"q_cmd_{j + 1}"] = qc[:, j]
    if m.velocities:
        for j, c in enumerate(m.velocities):
            out[f"qd_{j + 1}"] = _bounded(values[c][idx] * scale, c, idx, where, "speed", "rad/s")
    else:
        qd = np.gradient(q, t, axis=0) if len(t) > 2 else np.zeros_like(q)
        for j in range(N_JOINTS):
            out[f"qd_{j + 1}"] = qd[:, j]
        report.assumptions.append("joint velocities by central differences of the measured angles")
    if m.suction:
        out["suction"] = _suction_values(raw[m.suction], where, m.suction, where.row)[idx]
    if m.state:
        out["segment"] = raw[m.state].astype(str).to_numpy()[idx]
    cup = matrix_to_pose(fk(q, arm))
    for k, name in enumerate(["cup_x", "cup_y", "cup_z", "cup_rx", "cup_ry", "cup_rz"]):
        out[name] = cup[:, k]
    if m.commanded:
        cc = fk(np.stack([out[f"q_cmd_{j + 1}"] for j in range(N_JOINTS)], axis=1), arm)[:, :3, 3]
        for k, name in enumerate(["cup_cmd_x", "cup_cmd_y", "cup_cmd_z"]):
            out[name] = cc[:, k]
    return pd.DataFrame(out)


def _bounded(v, col: str, idx, where, what: str, unit: str):
    """``v`` (rad or rad/s, row ``r`` is file row ``idx[r]``), unless a value is beyond what a log holds
    (:data:`.format.MAX_JOINT_VALUE`): then the input's row and column are named, not the log written."""
    from .format import MAX_JOINT_VALUE

    big = np.abs(v) > MAX_JOINT_VALUE
    if big.any():
        r = int(np.argmax(big))
        raise LogImportError(f"{where}: {where.row(int(idx[r]))}, column {col!r}: {float(v[r]):.3g} {unit} is no "
                             f"joint's {what} (a log holds at most {MAX_JOINT_VALUE:g} {unit}; wrong column or "
                             "units?)")
    return v


def _find_gaps(t, gap_factor: float, report: ImportReport) -> None:
    """The median period, and every step over ``gap_factor`` times it, into the report (gaps are kept)."""
    dts = np.diff(t)
    if dts.size:
        report.median_dt = float(np.median(dts))
        for k in np.flatnonzero(dts > gap_factor * report.median_dt):
            report.gaps.append((int(k) + 1, float(t[k]), float(t[k + 1]), float(dts[k])))


def _guess_time_unit(name: str, col) -> str:
    import pandas as pd

    low = name.lower()
    for unit in ("ms", "us", "ns"):
        if low.endswith(unit) or f"_{unit}" in low or low in ("millis",) and unit == "ms":
            return unit
    num = pd.to_numeric(col, errors="coerce")
    if num.isna().all():
        return "datetime"
    v = num.dropna().to_numpy(float)
    if v.size > 1:
        dt = np.median(np.diff(v))
        if v.min() > 1e9:  # epoch seconds (or finer): the step tells the unit
            return "s" if dt < 1 else "ms"
        if dt >= 1.0:
            return "ms"
    return "s"


def _plain(x):
    """A value of a table cell as a person writes it (1.5, not np.float64(1.5))."""
    return x.item() if hasattr(x, "item") else x


def _finite_or_fail(v, col, where, line, raw=None):
    bad = ~np.isfinite(v)
    if bad.any():
        i = int(np.argmax(bad))
        x = raw.iloc[i] if raw is not None else None
        shown = "" if raw is None else f" ({x.item() if hasattr(x, 'item') else x!r})"
        raise LogImportError(f"{where}: {line(i)}, column {col!r}: not a finite number{shown}")


def _suction_values(col, where, name, line):
    mapping = {"1": 1, "0": 0, "true": 1, "false": 0, "on": 1, "off": 0, "yes": 1, "no": 0,
               "1.0": 1, "0.0": 0}
    out = np.empty(len(col))
    for i, v in enumerate(col.astype(str).str.strip().str.lower()):
        if v not in mapping:
            raise LogImportError(f"{where}: {line(i)}, column {name!r}: suction value {_plain(col.iloc[i])!r}; expected 0/1, "
                               "true/false or on/off")
        out[i] = mapping[v]
    return out
