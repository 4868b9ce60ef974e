"""The PyBullet digital twin of the six-joint suction-cup arm.

A :class:`TwinRobot` is a :class:`planner.robot.Robot`: the planner and the
state machine drive it exactly as they drive the real arm. It loads a URDF
generated from the planner's DH table, models each joint as a torque-limited
PD servo, grips blocks with a force-limited, offsettable suction constraint,
and measures sag, drag, contacts and placement every control tick.

The profiles, the scene description and the errors are pure data and load
without PyBullet. PyBullet is imported (quietly, by :mod:`twin.bullet`) when
:class:`TwinRobot` or :func:`arm_urdf` is first used: ``from twin import
TwinRobot`` works as before.
"""
from .errors import ConfigError, TwinError, TwinFault
from .profile import ArmProfile, available_profiles, load_profile, profile_from_dict
from .scene import SceneDescription, load_scene, scene_from_dict

_LAZY = {"TwinRobot": "robot", "arm_urdf": "urdf"}

__all__ = ["TwinRobot", "ArmProfile", "SceneDescription", "load_profile", "profile_from_dict",
           "available_profiles", "load_scene", "scene_from_dict", "arm_urdf",
           "TwinError", "ConfigError", "TwinFault"]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'twin' has no attribute {name!r}")
