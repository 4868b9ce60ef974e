"""The bounds of the smoothness gate (:class:`GateBounds`) and which segments may stop."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from planner import DEFAULT_ARM, ArmModel

from .errors import GateError

#: Segments where the arm stands still on purpose (a join into or out of them may stop).
DWELL_SEGMENTS = ("grip", "release")
#: ``(from, to, point)``: further joins that must not stop. The joins into and out of every
#: segment of ``NO_STOP_SEGMENTS`` are checked whatever their neighbours are called.
NO_STOP_JOINS = ()
#: Segments that must not stop inside nor at either end: the line, whose ends are the seed's
#: A and B (failure 3.1), whichever path leads into it and out of it.
NO_STOP_SEGMENTS = ("A=>B",)


@dataclass(frozen=True)
class GateBounds:
    """Bounds of the smoothness gate. ``None`` fields take their default from ``arm``.

    - ``arm``: position, velocity (100 deg/s) and acceleration (500 deg/s^2)
      limits, used by :func:`planner.limits.check_limits`;
    - ``jerk_peak_deg_s3``: peak jerk per segment, default ``a_max / 0.1 s``
      (5000 deg/s^3: the full acceleration built up in 0.1 s);
    - ``jerk_rms_deg_s3``: RMS jerk per segment, default ``a_max / 0.5 s``
      (1000 deg/s^3);
    - ``join_velocity_jump_deg_s``: velocity jump across a join (2 deg/s,
      a fiftieth of the velocity limit);
    - ``stall_cup_speed_mm_s``: slowest suction-point speed allowed at a join
      that must not stop (10 mm/s, a tenth of the slot line's 100 mm/s);
      ``stall_window_s``: half-width of the window around the join (0.1 s);
    - ``oscillation_turns_max``: how often a joint may turn back within
      ``oscillation_window_s`` (0.3 s) of a join that must not stop (1: a
      planned turn; turning back and forth is shaking), a turn being a swing of its velocity
      across ``+-oscillation_speed_deg_s`` (2 deg/s, a fiftieth of the
      velocity limit); ``oscillation_smoothing_s``: Gaussian sigma for the
      measured positions it reads (0.02 s: keeps a shake of a few Hz);
    - ``sparc_min``: lowest SPARC of a movement (-3.0; smooth point-to-point
      moves score about -1.4, the default plan's via-point moves -2.7);
      ``sparc_fc_hz`` (10 Hz) and ``sparc_amp_th`` (0.05): the SPARC
      parameters of Balasubramanian et al. 2015;
    - ``ldlj_min``: lowest LDLJ of a movement, ``None`` = report only;
    - ``measured_smoothing_s``: Gaussian sigma for measured positions (0.05 s);
    - ``dwell_segments``, ``no_stop_joins``, ``no_stop_segments``: which
      segment labels may or may not stop (the joins into and out of a
      no-stop segment are no-stop joins too).
    """

    arm: ArmModel = DEFAULT_ARM
    jerk_peak_deg_s3: float | None = None
    jerk_rms_deg_s3: float | None = None
    join_velocity_jump_deg_s: float = 2.0
    stall_cup_speed_mm_s: float = 10.0
    stall_window_s: float = 0.1
    oscillation_turns_max: int = 1
    oscillation_window_s: float = 0.3
    oscillation_speed_deg_s: float = 2.0
    oscillation_smoothing_s: float = 0.02
    sparc_min: float = -3.0
    sparc_fc_hz: float = 10.0
    sparc_amp_th: float = 0.05
    ldlj_min: float | None = None
    measured_smoothing_s: float = 0.05
    dwell_segments: tuple = DWELL_SEGMENTS
    no_stop_joins: tuple = NO_STOP_JOINS
    no_stop_segments: tuple = NO_STOP_SEGMENTS

    def __post_init__(self):
        a_max = float(np.degrees(np.min(self.arm.a_max)))
        if self.jerk_peak_deg_s3 is None:
            object.__setattr__(self, "jerk_peak_deg_s3", a_max / 0.1)
        if self.jerk_rms_deg_s3 is None:
            object.__setattr__(self, "jerk_rms_deg_s3", a_max / 0.5)
        for name in ("jerk_peak_deg_s3", "jerk_rms_deg_s3", "join_velocity_jump_deg_s", "stall_cup_speed_mm_s",
                     "stall_window_s", "sparc_fc_hz", "sparc_amp_th", "measured_smoothing_s",
                     "oscillation_turns_max", "oscillation_window_s", "oscillation_speed_deg_s",
                     "oscillation_smoothing_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise GateError(f"GateBounds.{name}: expected a number >= 0, got {v!r}")
        for name in ("sparc_min", "ldlj_min"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
                raise GateError(f"GateBounds.{name}: expected a finite number or None, got {v!r}")

    @classmethod
    def from_arm(cls, arm: ArmModel, **overrides) -> "GateBounds":
        """Defaults derived from ``arm``, with some bounds overridden."""
        return cls(arm=arm, **overrides)

    def replace(self, **changes) -> "GateBounds":
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """The numeric bounds (for reports); the arm by name."""
        return {"arm": self.arm.name,
                "velocity_limit_deg_s": np.degrees(self.arm.v_max).tolist(),
                "acceleration_limit_deg_s2": np.degrees(self.arm.a_max).tolist(),
                **{k: getattr(self, k) for k in (
                    "jerk_peak_deg_s3", "jerk_rms_deg_s3", "join_velocity_jump_deg_s", "stall_cup_speed_mm_s",
                    "stall_window_s", "oscillation_turns_max", "oscillation_window_s", "oscillation_speed_deg_s",
                    "oscillation_smoothing_s", "sparc_min", "sparc_fc_hz", "sparc_amp_th", "ldlj_min",
                    "measured_smoothing_s")},
                "dwell_segments": list(self.dwell_segments),
                "no_stop_joins": [list(x) for x in self.no_stop_joins],
                "no_stop_segments": list(self.no_stop_segments)}
