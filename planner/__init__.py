"""Pure-numpy planning for the six-joint suction-cup arm.

Arm model, FK/IK, trajectories, the task plan, the limit check, the Robot
contract, the state machine and the contract's checks (conformance). This package imports numpy and the standard
library only; the twin and the hardware adapter depend on it, never the
other way round.
"""
from .arm import DEFAULT_ARM, N_JOINTS, ArmModel
from .conformance import ConformanceError, check_robot, check_robots_match
from .errors import IKError, InputError, LimitError, PlanError, PlannerError, RobotFault
from .ik import ik_all, ik_branches, solve, solve_chain, solve_near, solve_path
from .kinematics import fk, fk_frames, jacobian, matrix_to_pose, pose_to_matrix
from .limits import Violation, check_limits
from .robot import Feedback, KinematicRobot, Robot
from .statemachine import RunResult, Tick, run_plan
from .task import Plan, Samples, Task, build_plan, default_task
from .trajectory import CartesianLine, Dwell, Quintic, SeedThreePoint, ViaQuintic

__all__ = [
    "DEFAULT_ARM", "N_JOINTS", "ArmModel",
    "PlannerError", "InputError", "IKError", "PlanError", "LimitError", "RobotFault",
    "fk", "fk_frames", "jacobian", "pose_to_matrix", "matrix_to_pose",
    "ik_all", "ik_branches", "solve", "solve_chain", "solve_near", "solve_path",
    "Feedback", "Robot", "KinematicRobot",
    "Quintic", "SeedThreePoint", "ViaQuintic", "Dwell", "CartesianLine",
    "Task", "default_task", "build_plan", "Plan", "Samples",
    "Violation", "check_limits",
    "Tick", "RunResult", "run_plan",
    "ConformanceError", "check_robot", "check_robots_match",
]
__version__ = "0.1.0"
