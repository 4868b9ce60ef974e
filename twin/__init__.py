"""The PyBullet digital twin of the six-joint suction-cup arm.

A :class:`TwinRobot` is a :class:`planner.robot.Robot`: the planner and the
state machine drive it exactly as they drive the real arm. It loads a URDF
generated from the planner's DH table, models each joint as a torque-limited
PD servo, grips blocks with a force-limited, offsettable suction constraint,
and measures sag, drag, contacts and placement every control tick.
"""
def _import_pybullet_quietly() -> None:
    """Import pybullet without its build-time banner (it would corrupt ``rig plan --json``).

    The banner is printed by C code at import, so redirecting Python's
    streams is not enough: file descriptors 1 and 2 point at /dev/null while
    pybullet loads, and C's stdio buffers are flushed there before they are
    restored. Where there are no real descriptors (an embedding host, a
    captured stream) pybullet is simply imported.
    """
    import ctypes
    import os
    import sys

    if "pybullet" in sys.modules:
        return
    try:
        fds = [sys.stdout.fileno(), sys.stderr.fileno()]
    except (AttributeError, OSError, ValueError):
        import pybullet  # noqa: F401
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "w") as null:
            for fd in fds:
                os.dup2(null.fileno(), fd)
            import pybullet  # noqa: F401
            ctypes.CDLL(None).fflush(None)
    finally:
        for fd, keep in zip(fds, saved):
            os.dup2(keep, fd)
            os.close(keep)


_import_pybullet_quietly()

from .errors import ConfigError, TwinError, TwinFault  # noqa: E402
from .profile import ArmProfile, available_profiles, load_profile, profile_from_dict
from .robot import TwinRobot
from .scene import SceneDescription, load_scene, scene_from_dict
from .urdf import arm_urdf

__all__ = ["TwinRobot", "ArmProfile", "SceneDescription", "load_profile", "profile_from_dict",
           "available_profiles", "load_scene", "scene_from_dict", "arm_urdf",
           "TwinError", "ConfigError", "TwinFault"]
