"""The ROS 2 message definitions the rig writes to MCAP, as ROS 2 bags carry them.

Each text is the ``.msg`` of the type followed by its dependencies, each after a
line of 80 ``=`` and ``MSG: package/Type``: the ``ros2msg`` schema encoding of the
MCAP ROS 2 profile, which Foxglove, PlotJuggler, ``ros2 bag`` and
``mcap-ros2-support`` read without any plugin.
"""
from __future__ import annotations

_SEP = "=" * 80

_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_DEPS = {
    "builtin_interfaces/Time": _TIME,
    "std_msgs/Header": _HEADER,
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
    "geometry_msgs/Transform": "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
    "geometry_msgs/TransformStamped": "std_msgs/Header header\nstring child_frame_id\n"
                                      "geometry_msgs/Transform transform\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
    "builtin_interfaces/Duration": _TIME,
    # ROS 2 Humble's Marker (the fields every later release reads too; the type constants are left out)
    "visualization_msgs/Marker": "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n"
                                 "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n"
                                 "builtin_interfaces/Duration lifetime\nbool frame_locked\n"
                                 "geometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring text\n"
                                 "string mesh_resource\nbool mesh_use_embedded_materials\n",
}

#: visualization_msgs/Marker's type and action values the rig uses
MARKER_CUBE, MARKER_ADD = 1, 0


def _with(text: str, *deps: str) -> str:
    return text + "".join(f"{_SEP}\nMSG: {d}\n{_DEPS[d]}" for d in deps)


#: name -> message definition text (ros2msg)
DEFINITIONS = {
    "sensor_msgs/msg/JointState": _with(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        "std_msgs/Header", "builtin_interfaces/Time"),
    "tf2_msgs/msg/TFMessage": _with(
        "geometry_msgs/TransformStamped[] transforms\n", "geometry_msgs/TransformStamped", "std_msgs/Header",
        "builtin_interfaces/Time", "geometry_msgs/Transform", "geometry_msgs/Vector3", "geometry_msgs/Quaternion"),
    "visualization_msgs/msg/MarkerArray": _with(
        "visualization_msgs/Marker[] markers\n", "visualization_msgs/Marker", "std_msgs/Header",
        "builtin_interfaces/Time", "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion",
        "geometry_msgs/Vector3", "std_msgs/ColorRGBA", "builtin_interfaces/Duration"),
    "std_msgs/msg/Bool": "bool data\n",
    "std_msgs/msg/String": "string data\n",
}


def stamp(t: float) -> dict:
    """A ``builtin_interfaces/Time`` of ``t`` seconds (whole nanoseconds)."""
    ns = int(round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def seconds(stamp_msg) -> float:
    """Seconds of a decoded ``builtin_interfaces/Time``."""
    return stamp_msg.sec + stamp_msg.nanosec * 1e-9
