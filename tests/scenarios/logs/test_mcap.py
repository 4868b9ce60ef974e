"""MCAP both ways: a run exported reads back value for value with the mcap reader; a JointState topic written
by mcap-ros2-support's own writer imports with the CSV import's checks, and replays on the twin."""
import json

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("mcap_ros2")

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from mcap_ros2.writer import Writer as Ros2Writer  # noqa: E402

from helpers import short_kinematic_log, transform_matrix  # noqa: E402
from planner import DEFAULT_ARM, fk  # noqa: E402
from scenarios.logs.compare import log_events  # noqa: E402
from scenarios.logs.format import read_log, write_log_frame  # noqa: E402
from scenarios.logs.importer import LogImportError  # noqa: E402
from scenarios.logs.mcap_export import export_mcap, segment_labels  # noqa: E402
from scenarios.logs.mcap_import import import_mcap  # noqa: E402
from twin.urdf import shipped_urdf  # noqa: E402


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    return short_kinematic_log(tmp_path_factory.mktemp("run"))


class _Msg:
    def __init__(self, channel, message, decoded):
        self.topic, self.log_time_ns, self.ros_msg = channel.topic, message.log_time, decoded


def _by_topic(path):
    """Every message of the file, decoded by mcap-ros2-support, by topic in log-time order."""
    out = {}
    with open(path, "rb") as f:
        for _, channel, message, decoded in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append(_Msg(channel, message, decoded))
    return out


def _matrix(tr):
    """A geometry_msgs/Transform as a 4x4 matrix."""
    return transform_matrix((tr.translation.x, tr.translation.y, tr.translation.z),
                            (tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w))


def test_export_reads_back_value_for_value(short_log, tmp_path):
    out = export_mcap(short_log, tmp_path / "run.mcap")
    msgs = _by_topic(out)
    df, t, n = short_log.df, short_log.t, len(short_log.df)
    for topic, kind in (("/joint_states", ""), ("/joint_commands", "_cmd")):
        got = msgs[topic]
        assert len(got) == n
        q = np.array([m.ros_msg.position for m in got])
        qd = np.array([m.ros_msg.velocity for m in got])
        assert np.array_equal(q, short_log.joints(f"q{kind}")), topic
        assert np.array_equal(qd, short_log.joints(f"qd{kind}")), topic
        assert all(list(m.ros_msg.name) == [f"joint{j}" for j in range(1, 7)] for m in got)
        stamps = np.array([m.ros_msg.header.stamp.sec + m.ros_msg.header.stamp.nanosec * 1e-9 for m in got])
        assert np.allclose(stamps, t, atol=1e-9, rtol=0)
        assert np.allclose([m.log_time_ns * 1e-9 for m in got], t, atol=1e-9, rtol=0)
    tf = msgs["/tf"]
    assert len(tf) == n
    cup = fk(short_log.joints("q"))
    for i, m in enumerate(tf):
        frames = {(x.header.frame_id, x.child_frame_id): _matrix(x.transform) for x in m.ros_msg.transforms}
        T = np.eye(4)
        for edge in (("base", "link1"), ("link1", "link2"), ("link2", "link3"), ("link3", "link4"),
                     ("link4", "link5"), ("link5", "link6"), ("link6", "cup")):
            T = T @ frames[edge]
        assert np.allclose(T, cup[i], atol=1e-9), f"tick {i}: base->cup is not the planner's FK"
        b = frames[("world", "block1")]
        assert np.array_equal(b[:3, 3], df[["block1_x", "block1_y", "block1_z"]].to_numpy(float)[i])
    static = msgs["/tf_static"][0].ros_msg.transforms[0]
    assert (static.header.frame_id, static.child_frame_id) == ("world", "base")
    for topic, col in (("/suction", "suction"), ("/suction_cmd", "suction_cmd")):
        assert [m.ros_msg.data for m in msgs[topic]] == list(df[col].to_numpy(float) > 0.5)
    labels = segment_labels(short_log)
    assert [(round(m.log_time_ns * 1e-9, 9), m.ros_msg.data) for m in msgs["/segment"]] == \
        [(round(t[i], 9), lab) for i, lab in labels]
    assert len(labels) > 5 and labels[0][1].startswith("block 1: ")
    events = sorted((round(te, 9), f"{k}: {lab}") for k, lab, te in log_events(short_log))
    assert sorted((round(m.log_time_ns * 1e-9, 9), m.ros_msg.data) for m in msgs["/events"]) == events
    assert any(e.startswith("suction_on") for _, e in events) and any(e.startswith("suction_off") for _, e in events)
    assert msgs["/robot_description"][0].ros_msg.data == shipped_urdf()
    # the blocks as cubes, once, each in its own frame and frame-locked so the viewer moves it with /tf
    (blocks,) = msgs["/blocks"]
    cubes = blocks.ros_msg.markers
    assert [(c.header.frame_id, c.type, c.frame_locked) for c in cubes] == [("block1", 1, True)]
    assert (cubes[0].scale.x, cubes[0].scale.y, cubes[0].scale.z) == (0.05, 0.05, 0.05)  # the lab scene's block
    assert cubes[0].color.a == 1.0 and cubes[0].lifetime.sec == 0 and cubes[0].pose.orientation.w == 1.0
    with open(out, "rb") as f:
        reader = make_reader(f)
        att = {a.name: a for a in reader.iter_attachments()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert att["desk_arm.urdf"].data.decode() == shipped_urdf()
    assert json.loads(meta["rig"]["meta"]) == json.loads(json.dumps(short_log.meta, default=str))


JOINT_STATE = """std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
NAMES = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"]


def _ros2_bag(path, t, q, *, names=NAMES, order=(3, 0, 5, 1, 4, 2), extra="gripper_joint", qd=None):
    """A JointState topic as a ROS 2 driver records it: its own names, its own order, one joint the arm lacks."""
    with open(path, "wb") as f, Ros2Writer(f) as w:
        schema = w.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE)
        for i, (ti, qi) in enumerate(zip(t, q)):
            sec, ns = int(ti), int(round((ti - int(ti)) * 1e9))
            msg = {"header": {"stamp": {"sec": 1_700_000_000 + sec, "nanosec": ns}, "frame_id": ""},
                   "name": [names[k] for k in order] + [extra], "position": [float(qi[k]) for k in order] + [0.01],
                   "velocity": [] if qd is None else [float(qd[i][k]) for k in order] + [0.0], "effort": []}
            # received in message order, 1 ms after the earliest stamp could have been taken
            received = int((1_700_000_000 + t[: i + 1].max() + 0.001) * 1e9)
            w.write_message("/arm/joint_states", schema, msg, log_time=received, sequence=i)
    return path


def test_a_ros2_joint_state_bag_imports_and_replays(short_log, tmp_path):
    from scenarios.logs.replay import replay

    # the first 3 s of the run at its own 10 ms ticks
    full = read_log(short_log.path.parent / "full.csv")
    part = full.df[full.df["t"] < 3.0]
    t, q, qd = part["t"].to_numpy(float), full.joints("q")[: len(part)], full.joints("qd")[: len(part)]
    bag = _ros2_bag(tmp_path / "arm.mcap", t, q, qd=qd)
    df, report = import_mcap(bag, topic="/arm/joint_states", joint_names=NAMES)
    assert np.array_equal(df[[f"q_{j}" for j in range(1, 7)]].to_numpy(float), q)
    assert np.array_equal(df[[f"qd_{j}" for j in range(1, 7)]].to_numpy(float), qd)
    assert np.allclose(df["t"].to_numpy(float), t - t[0], atol=2e-9)
    assert any("gripper_joint" in a for a in report.assumptions)
    assert np.allclose(df[["cup_x", "cup_y", "cup_z"]].to_numpy(float), fk(q)[:, :3, 3], atol=1e-12)
    log = write_log_frame(df, tmp_path / "imported" / "log.csv", parquet=False)
    res = replay(log, out=tmp_path / "replay", progress=False, plots=False)
    assert res.fault is None
    assert len(res.twin_log.df) >= len(df) - 1
    assert res.compare.metrics()["cup_rms_mm"] < 5.0  # the twin follows the measured joints it is driven with


def test_mcap_import_makes_the_csv_import_checks(short_log, tmp_path):
    full = read_log(short_log.path.parent / "full.csv")
    t, q = full.t[:50], full.joints("q")[:50].copy()
    with pytest.raises(LogImportError, match=r"no topic '/joint_states'.*\['/arm/joint_states'\]"):
        import_mcap(_ros2_bag(tmp_path / "a.mcap", t, q), joint_names=NAMES)
    with pytest.raises(LogImportError, match=r"message 0: no joint 'joint1'"):
        import_mcap(_ros2_bag(tmp_path / "b.mcap", t, q), topic="/arm/joint_states")
    bad = q.copy()
    bad[20, 1] = DEFAULT_ARM.q_max[1] + 0.2
    # a joint past its limit in radians but inside it read as degrees: the CSV import's units check speaks first
    with pytest.raises(LogImportError, match=r"c\.mcap topic /arm/joint_states: the angles look like degrees, not radians"):
        import_mcap(_ros2_bag(tmp_path / "c.mcap", t, bad), topic="/arm/joint_states", joint_names=NAMES)
    shuffled = t.copy()
    shuffled[[10, 11]] = shuffled[[11, 10]]
    bag = _ros2_bag(tmp_path / "d.mcap", shuffled, q)
    with pytest.raises(LogImportError, match=r"out of order.*--sort"):
        import_mcap(bag, topic="/arm/joint_states", joint_names=NAMES)
    df, report = import_mcap(bag, topic="/arm/joint_states", joint_names=NAMES, sort=True)
    assert len(df) == 50 and any("sorted" in r for r in report.repairs)
    names7 = [f"joint{j}" for j in range(1, 7)]
    with pytest.raises(LogImportError, match=r"'joint7'; this arm has 6 joints"):
        import_mcap(_ros2_bag(tmp_path / "e.mcap", t, q, names=names7, extra="joint7"), topic="/arm/joint_states")


def test_rig_export_and_import_on_the_command_line(short_log, tmp_path):
    from helpers import rig

    r = rig("export", short_log.path, "--mcap", tmp_path / "run.mcap")
    assert r.returncode == 0, r.stderr
    r = rig("import", tmp_path / "run.mcap", "--out", tmp_path / "back")
    assert r.returncode == 0, r.stderr
    back = read_log(tmp_path / "back")
    assert np.array_equal(back.joints("q"), short_log.joints("q"))
    assert np.allclose(back.joints("q_cmd"), short_log.joints("q_cmd"), atol=1e-12)  # /joint_commands too
    r = rig("import", tmp_path / "run.mcap", "--commanded-topic", "none", "--out", tmp_path / "measured")
    assert r.returncode == 0 and not read_log(tmp_path / "measured").has("q_cmd_1"), r.stderr
    r = rig("import", tmp_path / "run.mcap", "--topic", "/tf", "--out", tmp_path / "x")
    assert r.returncode == 2 and "topic '/tf' is 'tf2_msgs/msg/TFMessage'" in r.stderr
    assert "Traceback" not in r.stderr
    assert pd.read_csv(tmp_path / "back" / "log.csv")["t"].iloc[0] == 0.0


def test_the_cubes_take_the_block_size_the_run_recorded(short_log, tmp_path):
    from scenarios.logs.mcap_export import block_size

    log = read_log(short_log.path)
    assert block_size(log) == 0.05
    log.meta["backend"] = {"scene": {"block_size": 0.03}}
    (blocks,) = _by_topic(export_mcap(log, tmp_path / "small.mcap"))["/blocks"]
    assert blocks.ros_msg.markers[0].scale.z == 0.03


def test_an_exported_run_imports_back_with_its_commands_and_suction(short_log, tmp_path):
    """rig export --mcap writes /joint_commands and /suction_cmd; the import reads them back onto the measured
    ticks, so the imported log replays from its commands, as the run's own log does."""
    path = export_mcap(short_log, tmp_path / "run.mcap")
    df, report = import_mcap(path)
    assert report.mapping["commanded"] == "/joint_commands" and report.mapping["suction"] == "/suction_cmd"
    cols = [f"q_cmd_{j}" for j in range(1, 7)]
    assert np.allclose(df[cols].to_numpy(float), short_log.df[cols].to_numpy(float), atol=1e-12)
    want = short_log.df["suction_cmd"].to_numpy(float)
    assert want.any() and np.array_equal(df["suction"].to_numpy(float), want)  # the import's one suction column
    # turned off, or named wrong
    df2, report2 = import_mcap(path, commanded_topic=None, suction_topic=None)
    assert "q_cmd_1" not in df2.columns and report2.mapping["commanded"] is None
    with pytest.raises(LogImportError, match=r"no commanded topic '/cmd'"):
        import_mcap(path, commanded_topic="/cmd")
    with pytest.raises(LogImportError, match=r"suction topic '/joint_states' is 'sensor_msgs/msg/JointState', "
                                             r"expected std_msgs/msg/Bool"):
        import_mcap(path, suction_topic="/joint_states")
