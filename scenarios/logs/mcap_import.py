"""ROS 2 ``sensor_msgs/JointState`` from an MCAP file into the rig's log format.

The topic's messages become one row each: the time (``header.stamp``, or the
message's log time where the stamp is zero), the six joints' positions picked
by name (``joint1``..``joint6`` unless mapped), and their velocities where every
message carries them. That table then goes through the same checks and
conversion as a CSV import (:func:`scenarios.logs.importer.import_table`):
time order, duplicate stamps, finite numbers, the joint limits, the gaps. Row
``i`` in an error is the topic's message ``i`` in log-time order. ROS joint
positions are radians (REP 103), so the angles are taken as radians.

Two more topics are read where the file has them (``rig export --mcap``
writes both): the commanded joints (``/joint_commands``, a JointState with the
same names), interpolated onto the measured messages' times and held at the
ends, so ``rig replay`` drives the twin with the commands instead of the
measured joints; and the suction state (``/suction_cmd``, else ``/suction``,
``std_msgs/Bool``), the last value at or before each measured message.
Either can be named or turned off (``None``).
"""
from __future__ import annotations

import re
from pathlib import Path

from planner import DEFAULT_ARM, N_JOINTS

from .importer import ColumnMap, ImportReport, LogImportError, import_table
from .ros2_msgs import seconds

JOINT_STATE_TYPES = ("sensor_msgs/msg/JointState", "sensor_msgs/JointState")
BOOL_TYPES = ("std_msgs/msg/Bool", "std_msgs/Bool")
DEFAULT_TOPIC = "/joint_states"
#: Looked for when no topic is named: the commanded joints, then the suction (commanded first, else fed back).
AUTO = "auto"
COMMAND_TOPICS = ("/joint_commands",)
SUCTION_TOPICS = ("/suction_cmd", "/suction")
DEFAULT_NAMES = [f"joint{j}" for j in range(1, N_JOINTS + 1)]
_NUMBERED_JOINT = re.compile(r"^joint(\d+)$")


def _reader(path: Path):
    try:
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory
    except ImportError as e:
        raise LogImportError(f"{path}: reading MCAP needs mcap and mcap-ros2-support: "
                             "pip install 'arm-twin-rig[mcap]'") from e
    return make_reader, DecoderFactory


def joint_state_topics(path) -> dict:
    """``{topic: schema name}`` of every channel in the MCAP file at ``path``."""
    from mcap.exceptions import McapError

    path = Path(path)
    make_reader, _ = _reader(path)
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except FileNotFoundError as e:
        raise LogImportError(f"{path}: no such file") from e
    except (McapError, ValueError) as e:
        raise LogImportError(f"{path}: not a readable MCAP file ({type(e).__name__})") from e
    if summary is None:
        raise LogImportError(f"{path}: the MCAP file has no summary section (was it closed?)")
    return {ch.topic: (summary.schemas[ch.schema_id].name if ch.schema_id in summary.schemas else "")
            for ch in summary.channels.values()}


def _messages(path: Path, topic: str):
    """``(log_time_ns, message)`` of ``topic`` in log-time order."""
    make_reader, DecoderFactory = _reader(path)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, _channel, message, decoded in reader.iter_decoded_messages(topics=[topic]):
            yield message.log_time, decoded


def _rows(path: Path, topic: str, names: list, where: str, report: ImportReport):
    """The topic as columns: time (s), each joint's position, each joint's velocity (None when missing)."""
    t, pos, vel = [], {n: [] for n in names}, {n: [] for n in names}
    has_vel, ignored = True, set()
    for i, (log_ns, msg) in enumerate(_messages(path, topic)):
        got = list(msg.name)
        if len(msg.position) != len(got):
            raise LogImportError(f"{where}: message {i}: {len(got)} names but {len(msg.position)} positions")
        if names == DEFAULT_NAMES:
            extra = [n for n in got if (m := _NUMBERED_JOINT.match(n)) and int(m.group(1)) > N_JOINTS]
            if extra:
                raise LogImportError(f"{where}: message {i}: joint {extra[0]!r}; this arm has {N_JOINTS} joints "
                                     "(map the names explicitly with --joints if that is wrong)")
        missing = [n for n in names if n not in got]
        if missing:
            raise LogImportError(f"{where}: message {i}: no joint {missing[0]!r} (names in the message: {got}); "
                                 f"map the {N_JOINTS} joints with --joints NAME1,...,NAME{N_JOINTS}")
        ignored |= set(got) - set(names)
        t.append((seconds(msg.header.stamp), log_ns * 1e-9))
        has_vel &= len(msg.velocity) == len(got)
        for n in names:
            k = got.index(n)
            pos[n].append(msg.position[k])
            vel[n].append(msg.velocity[k] if has_vel else float("nan"))
    if not t:
        raise LogImportError(f"{where}: the topic has no messages")
    if ignored:
        report.assumptions.append(f"ignored joints not mapped to the arm: {sorted(ignored)}")
    stamped = any(s != 0 for s, _ in t)
    report.assumptions.append("time from header.stamp" if stamped else "time from the message log time "
                              "(every header stamp is zero)")
    return [s if stamped else lt for s, lt in t], pos, (vel if has_vel else None)


def _pick(topics: dict, asked, candidates, types, path, what: str):
    """The topic to read for ``what``: ``asked`` (checked), the first of ``candidates`` present for
    :data:`AUTO`, or None."""
    if asked is None or asked == "":
        return None
    if asked == AUTO:
        return next((c for c in candidates if topics.get(c) in types), None)
    if asked not in topics:
        raise LogImportError(f"{path}: no {what} topic {asked!r}; topics in the file: {sorted(topics)}")
    if topics[asked] not in types:
        raise LogImportError(f"{path}: {what} topic {asked!r} is {topics[asked]!r}, expected {types[0]}")
    return asked


def _commanded(path: Path, topic: str, names: list, t_meas, report: ImportReport) -> dict:
    """The commanded joints of ``topic`` on the measured times: ``{column: values}``."""
    import numpy as np

    where = f"{path} topic {topic}"
    t, pos, _ = _rows(path, topic, names, where, ImportReport(source=path, mapping={}))
    t = np.asarray(t, float)
    if np.any(np.diff(t) <= 0):
        order = np.argsort(t, kind="stable")
        t = t[order]
        pos = {n: list(np.asarray(v)[order]) for n, v in pos.items()}
    report.assumptions.append(f"commanded joints from {topic} ({len(t)} messages), interpolated onto the "
                              "measured times and held at the ends")
    return {f"cmd/{n}": np.interp(t_meas, t, np.asarray(pos[n], float)) for n in names}


def _suction(path: Path, topic: str, t_meas, report: ImportReport):
    """The suction state of ``topic`` (``std_msgs/Bool``) at the measured times: the last value at or before."""
    import numpy as np

    rows = [(log_ns * 1e-9, bool(msg.data)) for log_ns, msg in _messages(path, topic)]
    if not rows:
        raise LogImportError(f"{path} topic {topic}: the suction topic has no messages")
    t = np.array([r[0] for r in rows])
    v = np.array([r[1] for r in rows], float)
    k = np.searchsorted(t, np.asarray(t_meas, float), side="right") - 1
    report.assumptions.append(f"suction from {topic} by its log time, the last value at or before each message"
                              " (off before its first)")
    return np.where(k >= 0, v[np.clip(k, 0, None)], 0.0)


def import_mcap(path, *, topic: str = DEFAULT_TOPIC, joint_names: list | None = None, sort: bool = False,
                drop_duplicates: bool = False, arm=DEFAULT_ARM, gap_factor: float = 3.0,
                commanded_topic: str | None = AUTO, suction_topic: str | None = AUTO):
    """Read ``topic`` (``sensor_msgs/JointState``) of an MCAP file; return ``(df, report)`` in the rig's
    log columns, as :func:`scenarios.logs.importer.import_log` does for a CSV.

    ``commanded_topic`` (a JointState with the same joint names) and
    ``suction_topic`` (``std_msgs/Bool``): :data:`AUTO` reads the ones the
    file has of :data:`COMMAND_TOPICS` and :data:`SUCTION_TOPICS`; None skips.
    """
    import numpy as np
    import pandas as pd

    path = Path(path)
    names = list(joint_names) if joint_names else list(DEFAULT_NAMES)
    if len(names) != N_JOINTS or len(set(names)) != N_JOINTS:
        raise LogImportError(f"--joints {names}: expected {N_JOINTS} different joint names")
    topics = joint_state_topics(path)
    if topic not in topics:
        js = sorted(k for k, v in topics.items() if v in JOINT_STATE_TYPES)
        raise LogImportError(f"{path}: no topic {topic!r}; sensor_msgs/JointState topics in the file: {js}")
    if topics[topic] not in JOINT_STATE_TYPES:
        raise LogImportError(f"{path}: topic {topic!r} is {topics[topic]!r}, expected sensor_msgs/msg/JointState")
    cmd_topic = _pick(topics, commanded_topic, COMMAND_TOPICS, JOINT_STATE_TYPES, path, "commanded")
    suc_topic = _pick(topics, suction_topic, SUCTION_TOPICS, BOOL_TYPES, path, "suction")
    where = f"{path} topic {topic}"
    report = ImportReport(source=path, mapping={})
    t, pos, vel = _rows(path, topic, names, where, report)
    raw = pd.DataFrame({"stamp": t, **pos, **({f"{n}/velocity": v for n, v in vel.items()} if vel else {})})
    if cmd_topic:
        raw = raw.assign(**_commanded(path, cmd_topic, names, np.asarray(t, float), report))
    if suc_topic:  # the suction topic is stamped by log time: the measured messages' log times are the clock
        log_t = np.array([lt * 1e-9 for lt, _ in _messages(path, topic)])
        raw["suction"] = _suction(path, suc_topic, log_t, report)
    mapping = ColumnMap(time="stamp", time_unit="s", units="rad", joints=names,
                        velocities=[f"{n}/velocity" for n in names] if vel else None,
                        commanded=[f"cmd/{n}" for n in names] if cmd_topic else None,
                        suction="suction" if suc_topic else None)
    df, report = import_table(raw, mapping, report, where, sort=sort, drop_duplicates=drop_duplicates, arm=arm,
                              gap_factor=gap_factor)
    report.mapping = {"topic": topic, "joints": names, "velocities": bool(vel), "commanded": cmd_topic,
                      "suction": suc_topic}
    return df, report
