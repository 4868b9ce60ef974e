"""Arm profiles: servo gains and torque limits, link masses, suction cup, feedback noise.

A profile is a TOML file (``twin/profiles/<name>.toml`` ships ``nominal`` and
``weak``) or a mapping with the same sections; both go through one validator,
so an unknown key, a wrong type or an impossible value is a
:class:`twin.errors.ConfigError` that names the file, the key and what was
expected. A profile may start from another with ``extends = "nominal"`` and
change only some keys; a profile with neither ``extends`` nor both
``[servo]`` and ``[links]`` starts from ``nominal``. Field names carry their unit when it is not SI
(``_deg``, ``_mm``); per-joint values are a list of six numbers, or one
number for all six joints.

Sections and keys (see ``docs/twin.md`` for the meaning of every one)::

    name, description, extends
    [servo]    model ("motor", "pd_clip" or "ideal"), kp (N m/rad), kd (N m s/rad), tau_max (N m),
               tau_ref (N m), supply (fraction of the rated voltage), no_load_speed (rad/s),
               coulomb (N m), viscous (N m s/rad), deadband_deg, armature (kg m^2), backlash_deg
    [links]    mass (kg, links 1-6), radius (m, links 1-6), base_mass,
               base_radius, cup_mass, cup_radius, cup_length, inertia
               (optional 6 x [ixx, iyy, izz] kg m^2, replaces the cylinder estimate)
    [suction]  capture_distance_mm, capture_angle_deg, offset_mm ([x, y, z] in the
               cup frame, +z = block hangs low), tilt_deg, hold_force (N),
               tear_distance_mm, lateral_play_mm, recentre_s (s), grip_delay (s),
               release_delay (s)
    [feedback] noise_q_deg, noise_qd_deg_s, latency_ticks, seed
"""
from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from .configfile import read_toml
from .errors import ConfigError
from .servo import MODELS

N = 6


def _per_joint(src, key, value, *, minimum=None, strict=False) -> tuple:
    if isinstance(value, bool):
        raise ConfigError(f"key {key!r}: expected a number or a list of {N} numbers, got {value!r}",
                          source=src, key=key)
    if isinstance(value, (int, float)):
        value = [value] * N
    if not isinstance(value, (list, tuple)) or len(value) != N or \
            not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ConfigError(f"key {key!r}: expected a number or a list of {N} numbers "
                          f"(joint1..joint6), got {value!r}", source=src, key=key)
    out = tuple(float(v) for v in value)
    for j, v in enumerate(out):
        if not math.isfinite(v):
            raise ConfigError(f"key {key!r}: joint{j + 1} value {v} is not finite", source=src, key=key)
        if minimum is not None and (v < minimum or (strict and v == minimum)):
            rel = ">" if strict else ">="
            raise ConfigError(f"key {key!r}: joint{j + 1} value {v} must be {rel} {minimum}", source=src, key=key)
    return out


def _number(src, key, value, *, minimum=None, strict=False, integer=False):
    ok = isinstance(value, int) if integer else isinstance(value, (int, float))
    if not ok or isinstance(value, bool):
        kind = "an integer" if integer else "a number"
        raise ConfigError(f"key {key!r}: expected {kind}, got {value!r}", source=src, key=key)
    v = int(value) if integer else float(value)
    if not math.isfinite(v):
        raise ConfigError(f"key {key!r}: value {v} is not finite", source=src, key=key)
    if minimum is not None and (v < minimum or (strict and v == minimum)):
        rel = ">" if strict else ">="
        raise ConfigError(f"key {key!r}: value {v} must be {rel} {minimum}", source=src, key=key)
    return v


def _vector(src, key, value, n, *, shown=None):
    """``n`` numbers at ``key``; ``shown`` is how the message names the place (a row: ``key[j]``)."""
    if not isinstance(value, (list, tuple)) or len(value) != n or \
            not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ConfigError(f"key {shown or key!r}: expected a list of {n} numbers, got {value!r}",
                          source=src, key=key)
    return tuple(float(v) for v in value)


@dataclass(frozen=True)
class ServoParams:
    """Per-joint servo, one of :data:`twin.servo.MODELS` (formulas in :mod:`twin.servo`).

    ``model = "motor"`` (the default): the duty ``clip((kp e - kd qd) / tau_ref, +-1)`` drives a
    motor of stall torque ``tau_max`` (at full supply) with a linear torque-speed curve to
    ``no_load_speed``, at ``supply`` times its rated voltage; its stiffness is
    ``kp supply tau_max / tau_ref``. ``tau_ref`` (default ``tau_max``) is the stall torque the gains
    ``kp`` and ``kd`` are stated for. ``model = "pd_clip"``: ``clip(kp e - kd qd, +-tau_max)``;
    it does not read ``tau_ref``, ``supply`` or ``no_load_speed``. ``model = "ideal"``: PyBullet's
    position motors put the joints on the command, with at most ``tau_max`` (a control, not a servo).
    """

    kp: tuple
    kd: tuple
    tau_max: tuple
    model: str = "motor"
    tau_ref: tuple | None = None
    supply: tuple = (1.0,) * N
    no_load_speed: tuple | None = None
    coulomb: tuple = (0.0,) * N
    viscous: tuple = (0.0,) * N
    deadband_deg: tuple = (0.0,) * N
    armature: tuple = (0.0,) * N
    backlash_deg: tuple = (0.0,) * N

    @property
    def stiffness(self) -> tuple:
        """The static stiffness per joint (N m/rad): ``kp supply tau_max / tau_ref`` (motor), ``kp`` (pd_clip)."""
        if self.model == "pd_clip":
            return self.kp
        ref = self.tau_max if self.tau_ref is None else self.tau_ref
        return tuple(k * s * t / r for k, s, t, r in zip(self.kp, self.supply, self.tau_max, ref))

    _rules = {"kp": dict(minimum=0.0, strict=True), "kd": dict(minimum=0.0),
              "tau_max": dict(minimum=0.0, strict=True), "tau_ref": dict(minimum=0.0, strict=True),
              "supply": dict(minimum=0.0, strict=True), "no_load_speed": dict(minimum=0.0, strict=True),
              "coulomb": dict(minimum=0.0),
              "viscous": dict(minimum=0.0), "deadband_deg": dict(minimum=0.0), "armature": dict(minimum=0.0),
              "backlash_deg": dict(minimum=0.0)}


@dataclass(frozen=True)
class LinkParams:
    """Masses and collision radii of links 1-6 (and the fixed base and the cup)."""

    mass: tuple
    radius: tuple
    base_mass: float = 2.0
    base_radius: float = 0.06
    cup_mass: float = 0.02
    cup_radius: float = 0.012
    cup_length: float = 0.015
    inertia: tuple | None = None


@dataclass(frozen=True)
class SuctionParams:
    """Suction cup: capture window, grip offset, hold force and pump/valve delays."""

    capture_distance_mm: float = 3.0
    capture_angle_deg: float = 10.0
    offset_mm: tuple = (0.0, 0.0, 0.0)
    tilt_deg: float = 0.0
    hold_force: float = 10.0
    tear_distance_mm: float = 6.0
    #: the bellows' sideways travel (mm): while the gripped block touches a surface the seal follows it this far
    lateral_play_mm: float = 0.0
    #: how fast the bellows centre again once the block hangs free (s, time constant)
    recentre_s: float = 0.05
    grip_delay: float = 0.0
    release_delay: float = 0.0


@dataclass(frozen=True)
class FeedbackParams:
    """What the twin reports: gaussian noise on q and qd, latency in control ticks."""

    noise_q_deg: float = 0.0
    noise_qd_deg_s: float = 0.0
    latency_ticks: int = 0
    seed: int = 0


@dataclass(frozen=True)
class ArmProfile:
    """Everything about the simulated arm that is not the DH table: see the module docstring."""

    name: str
    servo: ServoParams
    links: LinkParams
    suction: SuctionParams = field(default_factory=SuctionParams)
    feedback: FeedbackParams = field(default_factory=FeedbackParams)
    description: str = ""
    source: str = "<dict>"

    def to_dict(self) -> dict:
        """The profile as a TOML-shaped mapping (what :func:`profile_from_dict` reads)."""
        out = {"name": self.name, "description": self.description}
        for sec in ("servo", "links", "suction", "feedback"):
            d = {}
            for f in dataclasses.fields(getattr(self, sec)):
                v = getattr(getattr(self, sec), f.name)
                if v is None:
                    continue
                d[f.name] = [list(x) for x in v] if f.name == "inertia" else (list(v) if isinstance(v, tuple) else v)
            out[sec] = d
        return out

    def with_overrides(self, overrides: dict, source: str = "<overrides>") -> "ArmProfile":
        """A new profile with some keys changed, validated like a file, e.g.
        ``p.with_overrides({"suction": {"offset_mm": [0, 0, 12]}})``."""
        data = merge_tables(self.to_dict(), overrides)
        return profile_from_dict(data, source=f"{self.source} + {source}")

    # -- SI views used by the twin ------------------------------------------------------
    def servo_arrays(self) -> dict:
        s = self.servo
        return {"kp": np.array(s.kp), "kd": np.array(s.kd), "tau_max": np.array(s.tau_max),
                "coulomb": np.array(s.coulomb), "viscous": np.array(s.viscous),
                "deadband": np.radians(np.array(s.deadband_deg)), "armature": np.array(s.armature)}

    def servo_model(self) -> dict:
        """The keyword arguments of :func:`twin.servo.compile_servo` (and ``servo_reference``), SI units,
        but for ``physics_step``, which is the twin's."""
        s = self.servo
        out = {k: list(getattr(s, k)) for k in ("kp", "kd", "tau_max", "coulomb", "viscous")}
        out["deadband"] = np.radians(np.array(s.deadband_deg)).tolist()
        out["backlash"] = np.radians(np.array(s.backlash_deg)).tolist()
        out["armature"] = list(s.armature)
        out["model"] = s.model
        for k in ("tau_ref", "supply", "no_load_speed"):
            v = getattr(s, k)
            out[k] = None if v is None else list(v)
        return out


_SECTIONS = {"servo": ServoParams, "links": LinkParams, "suction": SuctionParams, "feedback": FeedbackParams}
_TOP = {"name", "description", "extends", *_SECTIONS}


def merge_tables(base: dict, over: dict) -> dict:
    """A deep copy of TOML-shaped ``base`` with ``over`` merged in: tables recursively, values replaced."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge_tables(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _section(src: str, sec: str, data) -> object:
    cls = _SECTIONS[sec]
    if not isinstance(data, dict):
        raise ConfigError(f"[{sec}] must be a table, got {data!r}", source=src, key=sec)
    names = [f.name for f in dataclasses.fields(cls)]
    for k in data:
        if k not in names:
            raise ConfigError(f"unknown key '{sec}.{k}'; expected one of {names}", source=src, key=f"{sec}.{k}")
    required = [f.name for f in dataclasses.fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    for k in required:
        if k not in data:
            raise ConfigError(f"missing key '{sec}.{k}'", source=src, key=f"{sec}.{k}")
    vals = {}
    key = lambda k: f"{sec}.{k}"  # noqa: E731
    if sec == "servo":
        for k, v in data.items():
            if k == "model":
                if v not in MODELS:
                    raise ConfigError(f"key {key(k)!r}: expected one of {list(MODELS)}, got {v!r}",
                                      source=src, key=key(k))
                vals[k] = v
            else:
                vals[k] = _per_joint(src, key(k), v, **ServoParams._rules[k])
    elif sec == "links":
        for k, v in data.items():
            if k in ("mass", "radius"):
                vals[k] = _per_joint(src, key(k), v, minimum=0.0, strict=True)
            elif k == "inertia":
                if not isinstance(v, (list, tuple)) or len(v) != N:
                    raise ConfigError(f"key {key(k)!r}: expected {N} rows [ixx, iyy, izz], got {v!r}",
                                      source=src, key=key(k))
                rows = tuple(_vector(src, key(k), r, 3, shown=f"{key(k)}[{j}]") for j, r in enumerate(v))
                for j, r in enumerate(rows):
                    if min(r) <= 0:
                        raise ConfigError(f"key {key(k)!r}: link{j + 1} inertia {r} must be > 0",
                                          source=src, key=key(k))
                vals[k] = rows
            else:
                vals[k] = _number(src, key(k), v, minimum=0.0, strict=True)
    elif sec == "suction":
        for k, v in data.items():
            if k == "offset_mm":
                vals[k] = _vector(src, key(k), v, 3)
            elif k == "tilt_deg":
                vals[k] = _number(src, key(k), v)
                if abs(vals[k]) > 45:
                    raise ConfigError(f"key {key(k)!r}: {vals[k]} deg; expected a tilt within +-45 deg",
                                      source=src, key=key(k))
            elif k in ("hold_force", "tear_distance_mm", "capture_angle_deg", "recentre_s"):
                vals[k] = _number(src, key(k), v, minimum=0.0, strict=True)
            else:
                vals[k] = _number(src, key(k), v, minimum=0.0)
    else:  # feedback
        for k, v in data.items():
            integer = k in ("latency_ticks", "seed")
            vals[k] = _number(src, key(k), v, minimum=0.0, integer=integer)
    out = cls(**vals)
    if sec == "servo":
        for j, (b, J) in enumerate(zip(out.backlash_deg, out.armature)):
            if b > 0 and not J > 0:
                raise ConfigError(f"key 'servo.backlash_deg': joint{j + 1} has {b} deg of backlash but no motor "
                                  f"inertia to cross it with; expected servo.armature > 0 for joint{j + 1}",
                                  source=src, key="servo.backlash_deg")
    return out


def profile_from_dict(data: dict, source: str = "<dict>", *, _chain=()) -> ArmProfile:
    """Validate a TOML-shaped mapping and build an :class:`ArmProfile`.

    ``extends = "<name or path>"`` starts from that profile. Raises
    :class:`ConfigError` naming ``source`` and the key on anything wrong.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"a profile must be a table, got {type(data).__name__}", source=source)
    for k in data:
        if k not in _TOP:
            raise ConfigError(f"unknown key {k!r}; expected one of {sorted(_TOP)}", source=source, key=k)
    if "extends" in data:
        base = data["extends"]
        if not isinstance(base, str):
            raise ConfigError(f"key 'extends': expected a profile name or path, got {base!r}",
                              source=source, key="extends")
        parent = load_profile(base, _chain=_chain + (source,))
        data = merge_tables(parent.to_dict(), {k: v for k, v in data.items() if k != "extends"})
    if "servo" not in data or "links" not in data:
        # a partial table (say only [suction]) starts from the nominal profile
        base = load_profile("nominal", _chain=_chain + (source,))
        data = merge_tables(base.to_dict(), data)
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise ConfigError(f"key 'name': expected a non-empty string, got {name!r}", source=source, key="name")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise ConfigError(f"key 'description': expected a string, got {desc!r}", source=source, key="description")
    secs = {sec: _section(source, sec, data.get(sec, {})) for sec in _SECTIONS}
    return ArmProfile(name=name, description=desc, source=source, **secs)


def available_profiles() -> list[str]:
    """Names of the profiles shipped in ``twin/profiles``."""
    root = resources.files("twin.profiles")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_profile(name_or_path, *, _chain=()) -> ArmProfile:
    """Load a shipped profile by name (``"nominal"``, ``"weak"``) or a TOML file by path."""
    if isinstance(name_or_path, ArmProfile):
        return name_or_path
    text_name = str(name_or_path)
    if text_name in available_profiles() and not Path(text_name).suffix:
        res = resources.files("twin.profiles") / f"{text_name}.toml"
        source = f"twin/profiles/{text_name}.toml"
    else:
        path = Path(text_name)
        if path.is_dir():
            raise ConfigError(f"profile {text_name!r}: is a folder, not a profile file (TOML); the shipped "
                              f"profiles: {available_profiles()}")
        if not path.is_file():
            raise ConfigError(f"profile {text_name!r}: no such shipped profile {available_profiles()} "
                              f"and no such file")
        source, res = str(path), path
    if source in _chain:
        raise ConfigError(f"'extends' loops back on itself ({' -> '.join(_chain)})", source=source, key="extends")
    return profile_from_dict(read_toml(res, source), source=source, _chain=_chain)
