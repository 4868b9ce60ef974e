"""What the columns of a foreign log mean, for :mod:`.importer`: the column map's keys and time units, the
import's errors, and the guesses that fill what a map leaves open from common layouts (each column one
meaning, never two)."""
from __future__ import annotations

import dataclasses
import re

from planner import N_JOINTS

from ..errors import ScenarioError

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
MAP_KEYS = {"time", "time_unit", "units", "joints", "commanded", "velocities", "suction", "state", "delimiter"}


class LogImportError(ScenarioError):
    """A foreign log cannot be imported: names the file, row and column."""


class UnitsError(LogImportError):
    """The angles' unit (given, or the only one the import could assume) is impossible for the data and the
    other is plausible: ``path``, ``given`` ("deg"/"rad"), ``likely`` (the other), ``evidence`` (what gave it
    away, in words), ``column`` (the joint column that shows it)."""

    def __init__(self, path, given: str, likely: str, evidence: str, column: str):
        self.path, self.given, self.likely, self.evidence, self.column = path, given, likely, evidence, column
        names = {"deg": "degrees", "rad": "radians"}
        super().__init__(f"{path}: the angles look like {names[likely]}, not {names[given]}: {evidence} "
                         f"(column {column!r}); use --{likely} (or units = \"{likely}\" in the mapping)")


class ColumnReusedError(LogImportError):
    """The column map gives one column more than one meaning (the same column for two joints, or as a
    measured and a commanded angle): ``path``, ``column`` and ``uses`` (each meaning, in words, with the
    flag or mapping key that gave it), ``times`` (how many uses in all)."""

    def __init__(self, path, column: str, uses: list, times: int):
        self.path, self.column, self.uses, self.times = path, column, list(uses), times
        what = "twice" if times == 2 else f"{times} times"
        super().__init__(f"{path}: column {column!r} is used {what}: as {' and as '.join(uses)}; a column can "
                         "mean one thing only: give each its own column")


class TimeUnitError(LogImportError):
    """The time unit given does not fit the time column: ``path``, ``column``, ``given`` (the unit),
    ``suggested`` (the unit the column's values suggest) and ``sample`` (its first value, as written)."""

    def __init__(self, path, column: str, given: str, suggested: str, sample):
        self.path, self.column, self.given, self.suggested, self.sample = path, column, given, suggested, sample
        super().__init__(f"{path}: column {column!r} holds numbers (the first is {sample}), not dates: time unit "
                         f"{given!r} (--time-unit, or time_unit in --map) is for timestamps such as "
                         f"2026-12-01T10:00:00Z; use --time-unit {suggested} (what its values suggest; the units: "
                         f"{', '.join(TIME_UNITS)})")


#: Each role of a column map: the words for its column (its columns, numbered), and the flag that sets it.
_ROLES = (("time", "the time", "--time-col"), ("joints", "measured joint", "--joints"),
          ("commanded", "commanded joint", "--commanded"), ("velocities", "velocity of joint", "--velocities"),
          ("suction", "the suction", "--suction-col"), ("state", "the state label", "--state-col"))


def _each_column_once(m, where, guessed=()) -> None:
    """:class:`ColumnReusedError` for the first column ``m`` uses for more than one thing (``guessed``: the
    roles the import guessed rather than was given)."""
    uses: dict = {}  # column -> {role: [joint numbers]}
    for key, _, _ in _ROLES:
        v = getattr(m, key)
        for i, c in enumerate([v] if isinstance(v, str) else v or []):
            uses.setdefault(c, {}).setdefault(key, []).append(i + 1)
    for c, roles in uses.items():
        if sum(len(n) for n in roles.values()) < 2:
            continue
        said = []
        for key, words, flag in _ROLES:
            if key in roles:
                n = roles[key]
                how = "guessed from the column names" if key in guessed else f"{flag}, or {key} in --map"
                nums = "" if isinstance(getattr(m, key), str) else \
                    f" {n[0]}" if len(n) == 1 else f"s {', '.join(map(str, n[:-1]))} and {n[-1]}"
                said.append(f"{words}{nums} ({how})")
        raise ColumnReusedError(where, c, said, sum(len(n) for n in roles.values()))


_TIME_NAMES = re.compile(r"^(t|time|timestamp|stamp|sec|secs|seconds|ms|millis|datetime|date_?time|wall_?time|"
                         r"elapsed)([_ ]?\(?(s|sec|ms|us|ns)\)?)?$", re.I)
_JOINT_PATTERNS = [r"^(?:q|j|joint|theta|angle|a|pos|position)[_ ]?{i}(?:[_ ]?(?:deg|rad|meas|measured|act|actual))?$"]
_CMD_PATTERNS = [r"^(?:q_?cmd|cmd|command|commanded|target|setpoint|ref|desired|goal)[_ ]?(?:q|j|joint)?[_ ]?{i}"
                 r"(?:[_ ]?(?:deg|rad))?$",
                 r"^(?:q|j|joint)[_ ]?{i}[_ ]?(?:cmd|command|target|setpoint|ref|des|desired)(?:[_ ]?(?:deg|rad))?$"]
# a unit or other suffix after the joint's number or the velocity word comes after a separator: "q1_d" and
# "q1_vel_rad_s" are velocities, "q1_deg" is not
_VEL_PATTERNS = [r"^(?:qd|dq|v|vel|velocity|omega|w|speed)[_ ]?(?:q|j|joint)?[_ ]?{i}(?:[_ ]\w+)?$",
                 r"^(?:q|j|joint)[_ ]?{i}[_ ]?(?:vel|velocity|speed|dot|d)(?:[_ ]\w+)?$"]
_SUCTION_NAMES = re.compile(r"^(suction|pump|vacuum|cup|suck|gripper|grip)(_?(on|state|cmd))?$", re.I)
_STATE_NAMES = re.compile(r"^(state|segment|phase|label|stage|step_name)$", re.I)


def _match_six(columns, patterns, taken=()):
    """The six columns matching a numbered pattern, or [] when not exactly one per joint."""
    out = []
    for i in range(1, N_JOINTS + 1):
        hits = [c for c in columns if c not in taken and any(re.match(p.format(i=i), c.strip(), re.I)
                                                              for p in patterns)]
        if len(hits) != 1:
            return [], i, hits
        out.append(hits[0])
    # a seventh joint column means this is not a six-joint arm's log
    seventh = [c for c in columns if c not in taken and any(re.match(p.format(i=N_JOINTS + 1), c.strip(), re.I)
                                                             for p in patterns)]
    if seventh:
        raise LogImportError(f"column {seventh[0]!r} looks like a seventh joint; this arm has {N_JOINTS} joints "
                           "(map the columns explicitly with --joints if that is wrong)")
    return out, None, None


def guess_mapping(columns: list, given, report, where: str):
    """Fill what ``given`` (a :class:`.importer.ColumnMap`) leaves open from common layouts, in a copy;
    record each guess in ``report`` (an :class:`.importer.ImportReport`)."""
    m = dataclasses.replace(given)
    guessed = {k for k in MAP_KEYS if getattr(given, k) is None}
    if m.time is None:
        hits = [c for c in columns if _TIME_NAMES.match(c.strip())]
        if not hits:
            raise LogImportError(f"{where}: no time column found among {columns}; name it with --time-col")
        m.time = hits[0]
        report.assumptions.append(f"time column {m.time!r}")
    if m.joints is None:
        taken = {m.time}
        cmd, _, _ = _match_six(columns, _CMD_PATTERNS, taken)
        if cmd and m.commanded is None:
            m.commanded = cmd
            report.assumptions.append(f"commanded joint columns {cmd}")
        taken |= set(m.commanded or [])
        vel, _, _ = _match_six(columns, _VEL_PATTERNS, taken)
        if vel and m.velocities is None:
            m.velocities = vel
            report.assumptions.append(f"joint velocity columns {vel}")
        taken |= set(m.velocities or [])
        joints, missing, hits = _match_six(columns, _JOINT_PATTERNS, taken)
        if not joints:
            rest = [c for c in columns if c not in taken]
            numeric_like = [c for c in rest if not _SUCTION_NAMES.match(c) and not _STATE_NAMES.match(c)]
            named, _, _ = _match_six(columns, _JOINT_PATTERNS, {m.time})
            if len(numeric_like) == N_JOINTS:
                joints = numeric_like
            elif named and set(named) & taken:  # the joints' columns given another meaning: say which
                joints = named
            else:
                what = "no column" if not hits else f"several columns {hits}"
                raise LogImportError(f"{where}: found {what} for joint {missing} among {columns}; "
                                   f"a log needs {N_JOINTS} joint columns (name them with --joints)")
        m.joints = joints
        report.assumptions.append(f"measured joint columns {joints}")
    if len(m.joints) != N_JOINTS:
        raise LogImportError(f"{where}: {len(m.joints)} joint columns {m.joints}; this arm has {N_JOINTS} joints")
    for key in ("commanded", "velocities"):
        cols = getattr(m, key)
        if cols is not None and len(cols) != N_JOINTS:
            raise LogImportError(f"{where}: {key}: {len(cols)} columns {cols}; expected {N_JOINTS}")
    # the suction and state guesses take no column that already has a meaning (given or guessed)
    assigned = {m.time, m.suction, m.state, *m.joints, *(m.commanded or []), *(m.velocities or [])}
    if m.suction is None:
        hits = [c for c in columns if _SUCTION_NAMES.match(c.strip()) and c not in assigned]
        if hits:
            m.suction = hits[0]
            assigned.add(m.suction)
            report.assumptions.append(f"suction column {m.suction!r}")
    if m.state is None:
        hits = [c for c in columns if _STATE_NAMES.match(c.strip()) and c not in assigned]
        if hits:
            m.state = hits[0]
            report.assumptions.append(f"state label column {m.state!r}")
    _each_column_once(m, where, guessed)
    for key in ("joints", "commanded", "velocities"):
        for c in getattr(m, key) or []:
            if c not in columns:
                raise LogImportError(f"{where}: {key} column {c!r} is not in the file; columns: {columns}")
    for key in ("time", "suction", "state"):
        c = getattr(m, key)
        if c is not None and c not in columns:
            raise LogImportError(f"{where}: {key} column {c!r} is not in the file; columns: {columns}")
    return m
