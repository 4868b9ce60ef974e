"""The calibration's parameters: the names ``--params`` takes (``kp2``, ``offset_z``, ``latency``, ...),
where each lives in a twin profile, its start value and its search range."""
from __future__ import annotations

import re
from dataclasses import dataclass

from planner import N_JOINTS

from ..errors import ScenarioError

_PARAM = re.compile(r"^(?:(?P<servo>kp|kd|tau_max|coulomb|viscous)(?P<joint>[1-6])?|offset_(?P<axis>[xyz])|"
                    r"(?P<latency>latency))$")


class CalibrationError(ScenarioError):
    """A calibration cannot be set up (unknown parameter, unusable log, ...)."""


@dataclass
class Param:
    """One fitted number: ``name`` as the user wrote it, where it lives in the profile, and its bounds."""

    name: str
    section: str      # "servo", "suction" or "feedback"
    key: str
    index: int | None
    start: float
    lower: float
    upper: float
    log_scale: bool


def parse_params(spec, profile) -> list[Param]:
    """``"kp2,tau_max2,offset_z,latency"`` -> parameters, with start values from ``profile``."""
    names = [s.strip() for s in (spec.split(",") if isinstance(spec, str) else spec) if s.strip()]
    if not names:
        raise CalibrationError("calibrate --params: name at least one parameter, e.g. kp2,kp3,tau_max2,latency")
    prof = profile.to_dict()
    out = []
    for name in names:
        m = _PARAM.match(name)
        if not m:
            raise CalibrationError(f"calibrate --params: unknown parameter {name!r}; expected kpJ, kdJ, tau_maxJ, "
                                   "coulombJ, viscousJ (J = 1..6, or none for all joints), offset_x, offset_y, "
                                   "offset_z, latency")
        if m.group("servo"):
            key = m.group("servo")
            joints = [int(m.group("joint")) - 1] if m.group("joint") else range(N_JOINTS)
            for j in joints:
                v = float(prof["servo"][key][j])
                pos = v > 0
                # torque limits get their own bounds from what the log asks of the joint (_fit_values)
                low = v / 20 if key == "tau_max" else v / 5
                out.append(Param(f"{key}{j + 1}", "servo", key, j, v, low if pos else 0.0,
                                 v * 5 if pos else 1.0, pos))
        elif m.group("axis"):
            axis = "xyz".index(m.group("axis"))
            v = float(prof["suction"]["offset_mm"][axis])
            out.append(Param(name, "suction", "offset_mm", axis, v, -20.0, 20.0, False))
        else:
            out.append(Param("latency", "feedback", "latency_ticks", None, 0.0, 0.0, 0.5, False))
    seen = set()
    for p in out:
        if p.name in seen:
            raise CalibrationError(f"calibrate --params: {p.name} is named twice")
        seen.add(p.name)
    return out
