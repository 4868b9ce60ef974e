"""The arm model: DH table and joint limits, as given in ``docs/arm.md``.

Everything else (FK/IK, the limit checker, the twin's URDF, the tests) derives
its numbers from :data:`DEFAULT_ARM`; nothing copies them.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

N_JOINTS = 6


def _vec(name: str, value, n: int = N_JOINTS) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise InputError(f"ArmModel.{name}: expected {n} values, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"ArmModel.{name}: all values must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ArmModel:
    """Standard DH parameters and per-joint limits of a 6-joint arm.

    ``T_i = Rz(q_i + offset_i) . Tz(d_i) . Tx(a_i) . Rx(alpha_i)``; frame 6 is
    the suction point. All arrays have shape ``(6,)``; angles in radians,
    lengths in metres, velocity limits in rad/s, acceleration in rad/s^2.
    """

    a: np.ndarray
    alpha: np.ndarray
    d: np.ndarray
    offset: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    name: str = "arm"
    joint_names: tuple = field(default=tuple(f"joint{i}" for i in range(1, N_JOINTS + 1)))

    def __post_init__(self):
        for key in ("a", "alpha", "d", "offset", "q_min", "q_max", "v_max", "a_max"):
            object.__setattr__(self, key, _vec(key, getattr(self, key)))
        if np.any(self.q_min >= self.q_max):
            j = int(np.argmax(self.q_min >= self.q_max))
            raise InputError(
                f"ArmModel: joint{j + 1} has q_min {np.degrees(self.q_min[j]):.1f} deg "
                f">= q_max {np.degrees(self.q_max[j]):.1f} deg"
            )
        if np.any(self.v_max <= 0) or np.any(self.a_max <= 0):
            raise InputError("ArmModel: v_max and a_max must be positive for every joint")
        if len(self.joint_names) != N_JOINTS:
            raise InputError(f"ArmModel.joint_names: expected {N_JOINTS} names")

    @functools.cached_property
    def limits_with_tolerance(self) -> tuple:
        """``(q_min - 1e-9, q_max + 1e-9)``: the bounds :meth:`within_limits` holds angles to by default
        (read-only, as ``q_min`` and ``q_max`` are)."""
        lo, hi = self.q_min - 1e-9, self.q_max + 1e-9
        lo.flags.writeable = hi.flags.writeable = False
        return lo, hi

    @functools.cached_property
    def limit_lists(self) -> tuple:
        """``(lows, highs)``, each a tuple of Python floats, one a joint: :attr:`limits_with_tolerance` for a
        check of one setpoint (``map(operator.le, lows, q)``), where numpy's per-call cost on six numbers is
        larger than the comparisons."""
        lo, hi = self.limits_with_tolerance
        return tuple(lo.tolist()), tuple(hi.tolist())

    def within_limits(self, q, tol: float = 1e-9) -> np.ndarray:
        """Boolean mask over the leading axes of ``q`` (``(..., 6)``): inside position limits."""
        q = np.asarray(q, dtype=float)
        lo, hi = self.limits_with_tolerance if tol == 1e-9 else (self.q_min - tol, self.q_max + tol)
        return np.all((q >= lo) & (q <= hi), axis=-1)


def _deg(*values) -> np.ndarray:
    return np.radians(np.array(values, dtype=float))


#: The desktop arm of the seed report (``docs/arm.md``).
DEFAULT_ARM = ArmModel(
    a=[0.0, 0.185, 0.170, 0.0, 0.0, 0.0],
    alpha=[-np.pi / 2, 0.0, 0.0, np.pi / 2, np.pi / 2, 0.0],
    d=[0.230, 0.0, 0.0, 0.023, 0.077, 0.0855],
    offset=[0.0, -np.pi / 2, 0.0, np.pi / 2, np.pi / 2, 0.0],
    q_min=_deg(-200, -90, -120, -150, -150, -180),
    q_max=_deg(200, 90, 120, 150, 150, 180),
    v_max=_deg(*[100.0] * 6),
    a_max=_deg(*[500.0] * 6),
    name="desktop-6dof-suction",
)
