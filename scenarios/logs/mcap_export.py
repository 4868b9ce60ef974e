"""A run log as MCAP with ROS 2 messages, for Foxglove, PlotJuggler, ``ros2 bag`` and friends.

Written with ``mcap`` and ``mcap-ros2-support`` (the Foxglove-maintained
reference libraries; ``pip install 'arm-twin-rig[mcap]'``). Every message is a
standard ROS 2 type (CDR encoded, ``ros2msg`` schemas), so a viewer needs no
plugin and the import side reads the same library back:

==================  ========================  =============================================
topic               type                      what, when
==================  ========================  =============================================
/joint_states       sensor_msgs/JointState    measured q (rad) and qd (rad/s), every tick
/joint_commands     sensor_msgs/JointState    commanded q and qd, every tick (when logged)
/tf                 tf2_msgs/TFMessage        base->link1..link6->cup and world->blockK,
                                              every tick
/tf_static          tf2_msgs/TFMessage        world->base, once
/suction            std_msgs/Bool             suction state fed back, every tick
/suction_cmd        std_msgs/Bool             suction commanded, every tick (when logged)
/segment            std_msgs/String           "block K: segment" at each change of label
/events             std_msgs/String           suction edges and segment changes, when they
                                              happen ("kind: label")
/robot_description  std_msgs/String           the URDF, once (Foxglove's 3D panel reads it)
/blocks             visualization_msgs/       a cube per block, once: in the block's own tf
                    MarkerArray               frame and frame-locked, so it moves with it
==================  ========================  =============================================

The URDF is also attached (``desk_arm.urdf``) and the log's metadata is an
MCAP metadata record ``rig`` (key ``meta``, JSON). Times are the log's ``t``
in nanoseconds from 0, in both the message log time and ``header.stamp``.
Blocks are logged as positions only, so their transforms carry the identity
rotation. The cubes' edge is the scene's ``block_size`` from the log's
metadata (a twin run records its scene), else the lab scene's.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import LogError
from .format import JOINTS, Log
from .frames import LINK_EDGES, WORLD, block_numbers, block_positions, link_transforms, quaternion_xyzw
from .ros2_msgs import DEFINITIONS, MARKER_ADD, MARKER_CUBE, stamp

JOINT_NAMES = [f"joint{j}" for j in JOINTS]
TOPICS = {"joints": "/joint_states", "commands": "/joint_commands", "tf": "/tf", "tf_static": "/tf_static",
          "suction": "/suction", "suction_cmd": "/suction_cmd", "segment": "/segment", "events": "/events",
          "urdf": "/robot_description", "blocks": "/blocks"}
#: the blocks' colours (r, g, b), in turn
BLOCK_COLOURS = ((0.85, 0.55, 0.20), (0.25, 0.55, 0.85), (0.40, 0.70, 0.35), (0.75, 0.40, 0.70))
URDF_ATTACHMENT = "desk_arm.urdf"


def _writer_module():
    try:
        from mcap_ros2.writer import Writer
    except ImportError as e:
        raise LogError("MCAP export needs mcap and mcap-ros2-support: pip install 'arm-twin-rig[mcap]'") from e
    return Writer


def _transform(t, parent, child, T, q=(0.0, 0.0, 0.0, 1.0)):
    """A ``geometry_msgs/TransformStamped`` of ``T`` (its rotation given as the quaternion ``q``, x y z w)."""
    return {"header": {"stamp": t, "frame_id": parent}, "child_frame_id": child,
            "transform": {"translation": dict(zip("xyz", map(float, T[:3, 3]))),
                          "rotation": dict(zip("xyzw", map(float, q)))}}


def _joint_state(t, q, qd):
    return {"header": {"stamp": t, "frame_id": ""}, "name": JOINT_NAMES, "position": [float(x) for x in q],
            "velocity": [] if qd is None else [float(x) for x in qd], "effort": []}


def segment_labels(log: Log) -> list:
    """``(row, label)`` at the first row and at every change of ``block``/``segment``: "block K: segment"."""
    if "segment" not in log.df.columns:
        return []
    seg = ["" if not isinstance(s, str) else s for s in log.df["segment"].astype(object)]
    blk = log.df["block"].to_numpy(float) if "block" in log.df.columns else np.zeros(len(seg))
    labels = [f"block {int(b) if np.isfinite(b) else 0}: {s}" for b, s in zip(blk, seg)]
    return [(i, lab) for i, lab in enumerate(labels) if i == 0 or lab != labels[i - 1]]


def export_mcap(log: Log, out, *, urdf: str | None = None) -> Path:
    """Write ``log`` to ``out`` (an ``.mcap`` file); returns its path. ``urdf``: the URDF text to
    attach (default: the shipped ``twin/desk_arm.urdf``)."""
    from twin.urdf import shipped_urdf

    from ..files import atomic_write

    Writer = _writer_module()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    urdf = shipped_urdf() if urdf is None else urdf

    def write(tmp):
        with open(tmp, "wb") as f, Writer(f) as w:
            _write_messages(w, log, urdf)

    return atomic_write(out, None, write=write)


def block_size(log: Log) -> float:
    """The blocks' edge (m): the scene the log's metadata records, else the lab scene's."""
    from twin.scene import SceneDescription

    backend = log.meta.get("backend")
    scene = backend.get("scene") if isinstance(backend, dict) else None
    size = scene.get("block_size") if isinstance(scene, dict) else None
    return float(size) if isinstance(size, (int, float)) and size > 0 else SceneDescription.block_size


def block_markers(t0: dict, numbers, size: float) -> dict:
    """A ``visualization_msgs/MarkerArray``: a cube of edge ``size`` at the origin of each block's tf frame,
    frame-locked and without a lifetime, so one message shows every block for the whole run."""
    zero = {"sec": 0, "nanosec": 0}
    markers = []
    for n, k in enumerate(numbers):
        r, g, b = BLOCK_COLOURS[n % len(BLOCK_COLOURS)]
        markers.append({"header": {"stamp": t0, "frame_id": f"block{k}"}, "ns": "blocks", "id": int(k),
                        "type": MARKER_CUBE, "action": MARKER_ADD,
                        "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                                 "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                        "scale": {"x": size, "y": size, "z": size}, "color": {"r": r, "g": g, "b": b, "a": 1.0},
                        "lifetime": zero, "frame_locked": True, "points": [], "colors": [], "text": "",
                        "mesh_resource": "", "mesh_use_embedded_materials": False})
    return {"markers": markers}


def _write_messages(w, log: Log, urdf: str) -> None:
    """Every record of :func:`export_mcap` through the ROS 2 writer ``w`` (one pass over the log's ticks)."""
    from .compare import log_events

    df, t = log.df, log.t
    ns = [int(round(x * 1e9)) for x in t]
    q = log.joints("q")
    qd = log.joints("qd") if log.has(*[f"qd_{j}" for j in JOINTS]) else None
    cmd = log.joints("q_cmd") if log.has(*[f"q_cmd_{j}" for j in JOINTS]) else None
    qd_cmd = log.joints("qd_cmd") if cmd is not None and log.has(*[f"qd_cmd_{j}" for j in JOINTS]) else None
    links = link_transforms(q)
    link_quats = quaternion_xyzw(links[..., :3, :3])
    blocks = {k: block_positions(df, k) for k in block_numbers(df.columns)}
    bools = {name: df[name].to_numpy(float) for name in ("suction", "suction_cmd") if name in df.columns}
    schema = {name: w.register_msgdef(name, text) for name, text in DEFINITIONS.items()}
    js, tf, bl, st = (schema["sensor_msgs/msg/JointState"], schema["tf2_msgs/msg/TFMessage"],
                      schema["std_msgs/msg/Bool"], schema["std_msgs/msg/String"])
    w.add_metadata("rig", {"meta": json.dumps(log.meta, default=str), "source": str(log.path)})
    w.add_attachment(create_time=0, log_time=ns[0], name=URDF_ATTACHMENT, media_type="application/xml",
                     data=urdf.encode("utf-8"))
    w.write_message(TOPICS["urdf"], st, {"data": urdf}, log_time=ns[0])
    w.write_message(TOPICS["tf_static"], tf, {"transforms": [_transform(stamp(t[0]), WORLD, "base", np.eye(4))]},
                    log_time=ns[0])
    if blocks:
        w.write_message(TOPICS["blocks"], schema["visualization_msgs/msg/MarkerArray"],
                        block_markers(stamp(t[0]), sorted(blocks), block_size(log)), log_time=ns[0])
    for i in range(len(t)):
        s = stamp(t[i])
        w.write_message(TOPICS["joints"], js, _joint_state(s, q[i], None if qd is None else qd[i]),
                        log_time=ns[i], sequence=i)
        if cmd is not None:
            w.write_message(TOPICS["commands"], js, _joint_state(s, cmd[i], None if qd_cmd is None else qd_cmd[i]),
                            log_time=ns[i], sequence=i)
        tfs = [_transform(s, a, b, links[i, e], link_quats[i, e]) for e, (a, b) in enumerate(LINK_EDGES)]
        for k, pos in blocks.items():
            T = np.eye(4)
            T[:3, 3] = pos[i]
            tfs.append(_transform(s, WORLD, f"block{k}", T))
        w.write_message(TOPICS["tf"], tf, {"transforms": tfs}, log_time=ns[i], sequence=i)
        for name, v in bools.items():
            if np.isfinite(v[i]):
                w.write_message(TOPICS[name], bl, {"data": bool(v[i] > 0.5)}, log_time=ns[i], sequence=i)
    for i, label in segment_labels(log):
        w.write_message(TOPICS["segment"], st, {"data": label}, log_time=ns[i])
    for kind, label, te in log_events(log):
        w.write_message(TOPICS["events"], st, {"data": f"{kind}: {label}"}, log_time=int(round(te * 1e9)))

