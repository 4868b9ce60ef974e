"""The calibration's parameters: the names ``--params`` takes (``kp2``, ``offset_z``, ``mass3``, ``payload``,
``latency``, ...), where each lives in a twin profile (or, the payload, in the scene), its start value and its
search range. A name is a profile field's name plus the joint or link: whatever servo model the profile
describes, ``kpJ`` is its ``servo.kp[J-1]``."""
from __future__ import annotations

import re
from dataclasses import dataclass

from planner import N_JOINTS

from ..errors import ScenarioError

_PARAM = re.compile(r"^(?:(?P<servo>kp|kd|tau_max|coulomb|viscous|deadband_deg)(?P<joint>[1-6])?|"
                    r"(?P<links>mass)(?P<link>[1-6])?|offset_(?P<axis>[xyz])|(?P<payload>payload)|"
                    r"(?P<latency>latency))$")
#: What ``--params`` takes, for the messages.
VOCABULARY = ("kpJ, kdJ, tau_maxJ, coulombJ, viscousJ, deadband_degJ (J = 1..6, or none for all joints), massL "
              "(link L's mass, L = 1..6, or none for all), payload (the carried block's mass, kg), offset_x, "
              "offset_y, offset_z, latency")


#: How far above its start a positive servo field is searched (below: a twentieth): a torque limit is
#: searched within what the log asks of its joint instead (calibrate_fit.TAU_LOWEST..TAU_HIGHEST).
RANGE = {"tau_max": 5.0}


class CalibrationError(ScenarioError):
    """A calibration cannot be set up (unknown parameter, unusable log, ...)."""


@dataclass
class Param:
    """One fitted number: ``name`` as the user wrote it, where it lives in the profile, and its bounds."""

    name: str
    section: str      # "servo", "links", "suction", "scene" (the payload) or "feedback"
    key: str
    index: int | None
    start: float
    lower: float
    upper: float
    log_scale: bool


def parse_params(spec, profile, scene=None) -> list[Param]:
    """``"kp2,tau_max2,offset_z,latency"`` -> parameters, with start values from ``profile`` (and the payload's
    from ``scene``, a :class:`twin.scene.SceneDescription`; the lab layout's when None)."""
    names = [s.strip() for s in (spec.split(",") if isinstance(spec, str) else spec) if s.strip()]
    if not names:
        raise CalibrationError("calibrate --params: name at least one parameter, e.g. kp2,kp3,tau_max2,latency")
    prof = profile.to_dict()
    out = []
    for name in names:
        m = _PARAM.match(name)
        if not m:
            raise CalibrationError(f"calibrate --params: unknown parameter {name!r}; expected {VOCABULARY}")
        if m.group("servo"):
            key = m.group("servo")
            joints = [int(m.group("joint")) - 1] if m.group("joint") else range(N_JOINTS)
            for j in joints:
                v = float(prof["servo"][key][j])
                pos = v > 0
                # torque limits get their own bounds from what the log asks of the joint (_fit_values);
                # the others may be twenty times off either way (a real arm's stiffness can be ten)
                span = RANGE.get(key, 20.0)
                out.append(Param(f"{key}{j + 1}", "servo", key, j, v, v / 20 if pos else 0.0,
                                 v * span if pos else 1.0, pos))
        elif m.group("links"):
            links = [int(m.group("link")) - 1] if m.group("link") else range(N_JOINTS)
            for j in links:
                v = float(prof["links"]["mass"][j])
                out.append(Param(f"mass{j + 1}", "links", "mass", j, v, v / 5, v * 5, True))
        elif m.group("payload"):
            from twin.scene import SceneDescription

            v = float((scene or SceneDescription()).block_mass)
            out.append(Param("payload", "scene", "block_mass", None, v, v / 5, v * 5, True))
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
