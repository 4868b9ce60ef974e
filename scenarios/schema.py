"""Scenario files: TOML read by :class:`scenarios.tomlfile.TomlFile`, ``extends``, validation.

A scenario says what to run and what must hold::

    name = "seed_fixed"
    description = "the seed's final plan, nominal arm"
    extends = "base"              # another scenario: a library name or a path; its tables are merged,
                                  # except profile and [expect], which a child replaces whole

    profile = "nominal"           # a shipped twin profile or a profile file, or a [profile] table
    [scene]                       # the twin's scene (twin.SceneDescription fields)
    [task]                        # planner.Task fields; the layout defaults come from [scene]
    [task.durations]              # seconds per arrow: to_start, grip, to_a, line, to_end, release, to_q0
    [timing]                      # control_period (s), physics_step (s), accuracy = "full" | "fast"
                                  # (fast: a 2 ms step and an implicit servo step, docs/twin.md)
    [backend]                     # kind = "twin" | "kinematic" | "serial" | "dynamixel" | "feetech", port,
                                  # gui (PyBullet's window: kind "twin" only)
    [backend.bus]                 # a servo bus's description (kind "dynamixel"/"feetech"): baud, joint1..6,
                                  # suction (hardware.bus.description; docs/servo-buses.md)
    [expect]                      # metric = "<= 2", "== 0", ">= 10", "in [10, 20]", or true/false

Unknown keys, wrong types, missing fields and impossible values raise
:class:`ScenarioFileError`, which names the file, the key path, the line
where it can be found, and what was expected.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from planner import DEFAULT_ARM, InputError, PlannerError, Task
from planner.task import DURATION_KEYS
from twin.profile import merge_tables

from .errors import ScenarioFileError
from .expectations import OPS, Expectation, parse_expectations  # noqa: F401  (the scenario file's [expect])
from .tomlfile import TomlFile, line_of

TOP_KEYS = {"name", "description", "extends", "profile", "scene", "task", "timing", "backend", "expect", "reproduces"}
BUS_BACKENDS = ("dynamixel", "feetech")
BACKENDS = ("twin", "kinematic", "serial", *BUS_BACKENDS)
REALTIME_BACKENDS = ("serial", *BUS_BACKENDS)  # the ones whose control thread backend.realtime raises
BACKEND_KEYS = {"kind", "port", "gui", "baud", "timeout", "bus", "realtime"}
TIMING_KEYS = {"control_period", "physics_step", "accuracy"}
#: Task fields that may be given in degrees with a ``_deg`` suffix instead.
DEG_FIELDS = {"q0": "q0_deg", "cup_rpy": "cup_rpy_deg", "place_yaw": "place_yaw_deg"}
#: Task fields that default to the scene's numbers when the task does not set them.
FROM_SCENE = ("picks", "pick_z", "place_xy", "place_z", "block_size", "slot_a", "slot_b")
#: Bounds of the timing: the control period (s), the shortest physics step (s), and the most
#: control ticks a plan may have (about 5.5 h at 10 ms), checked before anything is sampled.
CONTROL_PERIOD_RANGE = (0.001, 0.1)
MIN_PHYSICS_STEP = 1e-4
MAX_PLAN_TICKS = 2_000_000


@dataclass
class Scenario:
    """A resolved scenario: the merged table after ``extends``, and the objects built from it."""

    path: Path
    name: str
    description: str
    data: dict
    task: Task
    control_period: float
    physics_step: float
    backend: dict
    expect: list = field(default_factory=list)
    chain: list = field(default_factory=list)  # files merged, base first
    accuracy: str = "full"  # the twin's ([timing] accuracy; twin.accuracy.ACCURACY)

    @property
    def scene_data(self) -> dict:
        return self.data.get("scene", {})

    def profile(self):
        """The twin's :class:`twin.ArmProfile` this scenario asks for."""
        return build_profile(self)

    def scene(self):
        """The twin's :class:`twin.SceneDescription` this scenario asks for."""
        return build_scene(self)


def library_dir():
    return resources.files("scenarios") / "library"


def library() -> list[tuple[str, str]]:
    """``(name, description)`` of every scenario shipped in the package, sorted by name."""
    out = []
    for entry in sorted(library_dir().iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            data = TomlFile(entry).data
            out.append((entry.name[:-5], data.get("description", "")))
    return out


def find_scenario(name_or_path, base_dir: Path | None = None) -> Path:
    """A scenario path from a path, a path relative to ``base_dir``, or a library name."""
    raw = str(name_or_path)
    candidates = [Path(raw)]
    if base_dir is not None:
        candidates.insert(0, base_dir / raw)
    for c in candidates:
        if c.is_file():
            return c
    stem = raw[:-5] if raw.endswith(".toml") else raw
    lib = library_dir() / f"{stem}.toml"
    if "/" not in stem and lib.is_file():
        return Path(str(lib))
    names = ", ".join(n for n, _ in library())
    folder = next((c for c in candidates if c.is_dir()), None)
    if folder is not None:
        raise ScenarioFileError(folder, "", "is a folder, not a scenario file: give a scenario's .toml file or a "
                                f"library name (library: {names}; `rig list` shows them)")
    raise ScenarioFileError(raw, "", f"no such scenario file, and no library scenario of that name "
                            f"(library: {names}; `rig list` shows them)")


def _resolve(path: Path, chain: tuple = ()) -> tuple[dict, list, dict]:
    """Merge ``path`` over whatever it extends. Returns (data, files base-first, key -> reader)."""
    path = path.resolve()
    if path in chain:
        loop = " -> ".join(str(p) for p in (*chain, path))
        raise ScenarioFileError(path, "extends", f"extends loops back on itself: {loop}")
    rd = TomlFile(path)
    unknown = set(rd.data) - TOP_KEYS
    if unknown:
        k = sorted(unknown)[0]
        raise rd.error(k, f"unknown key; expected one of {sorted(TOP_KEYS)}")
    owners = {}
    data = rd.data
    files = [path]
    if "extends" in data:
        ext = data["extends"]
        if not isinstance(ext, str):
            raise rd.error("extends", f"expected a scenario name or path (a string), got {ext!r}")
        try:
            parent_path = find_scenario(ext, base_dir=path.parent)
        except ScenarioFileError as e:  # say which file and line hold the extends
            raise rd.error("extends", f"{ext!r}: {e.message}") from e
        parent, pfiles, powners = _resolve(parent_path, (*chain, path))
        owners.update(powners)
        files = pfiles + files
        data = merge_tables(parent, {k: v for k, v in data.items() if k != "extends"})
        # a profile given as a string replaces a parent's table and vice versa: no half merge;
        # and [expect] says what must hold for this scenario, so a child's replaces the parent's whole
        # (a fixed scenario must not inherit its failure's bounds)
        for whole in ("profile", "expect"):
            if whole in rd.data:
                data[whole] = copy.deepcopy(rd.data[whole])
        if "reproduces" not in rd.data:  # a fix of a failure does not reproduce it
            data.pop("reproduces", None)
    for keypath in _keypaths(rd.data):
        owners[keypath] = rd
    return data, files, owners


def _keypaths(d: dict, prefix: str = ""):
    for k, v in d.items():
        kp = f"{prefix}{k}"
        yield kp
        if isinstance(v, dict):
            yield from _keypaths(v, kp + ".")


def scenario_data(name_or_path) -> dict:
    """A scenario's keys as its files give them (``extends`` merged), not validated: what a file asks for, for a
    caller that reads one key before the whole is checked (:func:`load_scenario` checks it)."""
    return _resolve(find_scenario(name_or_path))[0]


def load_scenario(name_or_path, *, overrides: dict | None = None) -> Scenario:
    """Read, merge (``extends``) and validate a scenario file or library name.

    ``overrides`` is merged last (e.g. ``{"backend": {"kind": "kinematic"}}``
    from the command line).
    """
    path = find_scenario(name_or_path)
    data, files, owners = _resolve(path)
    file_backend = data.get("backend")  # as the files have it: a sweep's backend override is the sweep's own
    if overrides:
        data = merge_tables(data, overrides)
    last = TomlFile(path)

    def err(key: str, message: str) -> ScenarioFileError:
        rd = owners.get(key)
        if rd is None:  # fall back to the closest parent key, then the file asked for
            parts = key.split(".")
            while parts and rd is None:
                parts.pop()
                rd = owners.get(".".join(parts))
        return (rd or last).error(key, message)

    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise err("name", f"expected a non-empty string, got {name!r}")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise err("description", f"expected a string, got {desc!r}")
    if "reproduces" in data and not (isinstance(data["reproduces"], str) and data["reproduces"]):
        raise err("reproduces", f"expected the failure reproduced, as a non-empty string, got {data['reproduces']!r}")
    for sec in ("scene", "task", "timing", "backend", "expect"):
        if sec in data and not isinstance(data[sec], dict):
            raise err(sec, f"expected a table [{sec}], got {data[sec]!r}")
    prof = data.get("profile", "nominal")
    if not isinstance(prof, (str, dict)):
        raise err("profile", f"expected a profile name, a profile file path, or a [profile] table, got {prof!r}")

    control_period, physics_step, accuracy = _timing(data.get("timing", {}), err)
    backend = _backend(data.get("backend", {}), err)
    backend["bus"] = _bus(data.get("backend", {}), backend, owners, last, err)
    _gui_needs_twin(file_backend, owners, err)
    scn = Scenario(path=path, name=name, description=desc, data=data, task=None,
                   control_period=control_period, physics_step=physics_step, backend=backend,
                   expect=[], chain=files, accuracy=accuracy)
    # the twin's own validators check the profile and scene now, so a typo fails before anything runs
    # (the scene first: the task's layout is read from it)
    if backend["kind"] == "twin" or "scene" in data:
        build_scene(scn)
    scn.task = _task(data.get("task", {}), data.get("scene", {}), err)
    _check_size(scn.task, control_period, err)
    scn.expect = parse_expectations(data.get("expect", {}), err)
    if backend["kind"] == "twin" or "profile" in data:
        build_profile(scn)
    if accuracy == "fast" and backend["kind"] == "twin":
        scn.physics_step = fast_timing(scn, err)
    return scn


def fast_timing(scn: Scenario, err, key: str = "timing.accuracy", asked: str = "accuracy 'fast'") -> float:
    """The twin's physics step in the fast mode, for ``scn``'s profile (the ``ideal`` control keeps 1 ms);
    ``err(key, ...)`` when the control period is no whole number of those steps (``asked``: what asked for
    the fast mode, as the message names it)."""
    from twin.accuracy import fast_physics_step

    step = fast_physics_step(scn.profile().servo.model)
    n = scn.control_period / step
    if abs(n - round(n)) > 1e-6:
        raise err(key, f"{asked} steps the physics at {step * 1000:g} ms: the control period "
                       f"{scn.control_period:g} s must be a whole number of such steps")
    return step


def _check_size(task: Task, control_period: float, err) -> None:
    """Refuse a plan of more than :data:`MAX_PLAN_TICKS` control ticks before it is sampled."""
    seconds = sum(task.durations.values()) * len(task.picks)
    ticks = seconds / control_period
    if ticks > MAX_PLAN_TICKS:
        raise err("task.durations", f"the plan would last {seconds:g} s ({len(task.picks)} blocks), "
                                    f"{ticks:.3g} ticks of {control_period:g} s; at most {MAX_PLAN_TICKS} "
                                    "ticks: shorten the durations or lengthen the control period")


def _positive(value, key, err, unit="s"):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise err(key, f"expected a positive number of {unit}, got {value!r}")
    return float(value)


def _timing(t: dict, err) -> tuple[float, float, str]:
    from twin.accuracy import ACCURACY, FAST_PHYSICS_STEP, STATED_WITH_FAST

    for k in t:
        if k not in TIMING_KEYS:
            raise err(f"timing.{k}", f"unknown key; expected one of {sorted(TIMING_KEYS)}")
    cp = _positive(t.get("control_period", 0.01), "timing.control_period", err)
    lo, hi = CONTROL_PERIOD_RANGE
    if not lo <= cp <= hi:
        raise err("timing.control_period", f"expected between {lo:g} and {hi:g} s, got {cp:g} s")
    accuracy = t.get("accuracy", ACCURACY[0])
    if accuracy not in ACCURACY:
        raise err("timing.accuracy", f"expected one of {list(ACCURACY)}, got {accuracy!r}")
    if accuracy == "fast":  # the twin sets the step (fast_timing, once the profile is known)
        ps = _positive(t.get("physics_step", 0.001), "timing.physics_step", err)
        if ps not in STATED_WITH_FAST:
            raise err("timing.physics_step", f"accuracy 'fast' sets the physics step ({FAST_PHYSICS_STEP * 1000:g} ms);"
                                             f" physics_step = {ps:g} s asks for another: drop it, or (to override "
                                             "a file this one extends) set physics_step = 0.001 beside the accuracy")
        return cp, 0.001, accuracy
    ps = _positive(t.get("physics_step", 0.001), "timing.physics_step", err)
    if ps < MIN_PHYSICS_STEP:
        raise err("timing.physics_step", f"expected at least {MIN_PHYSICS_STEP:g} s, got {ps:g} s")
    if ps > cp:
        raise err("timing.physics_step", f"{ps} s is longer than the control period {cp} s")
    ratio = cp / ps
    if abs(ratio - round(ratio)) > 1e-6:
        raise err("timing.physics_step", f"the control period {cp} s must be a whole number of physics "
                                         f"steps; {cp} / {ps} = {ratio:.4f}")
    return cp, ps, accuracy


def _backend(b: dict, err) -> dict:
    for k in b:
        if k not in BACKEND_KEYS:
            raise err(f"backend.{k}", f"unknown key; expected one of {sorted(BACKEND_KEYS)}")
    kind = b.get("kind", "twin")
    if kind not in BACKENDS:
        raise err("backend.kind", f"expected one of {list(BACKENDS)}, got {kind!r}")
    out = {"kind": kind, "port": b.get("port"), "gui": b.get("gui", False), "baud": b.get("baud", 1_000_000),
           "timeout": b.get("timeout"), "realtime": b.get("realtime", 0)}
    if out["port"] is not None and not isinstance(out["port"], str):
        raise err("backend.port", f"expected a pyserial URL or device path (a string), got {out['port']!r}")
    if not isinstance(out["gui"], bool):
        raise err("backend.gui", f"expected true or false, got {out['gui']!r}")
    if isinstance(out["baud"], bool) or not isinstance(out["baud"], int) or out["baud"] <= 0:
        raise err("backend.baud", f"expected a positive whole number of baud, got {out['baud']!r}")
    if out["timeout"] is not None:
        _positive(out["timeout"], "backend.timeout", err)
    from hardware.realtime import priority_problem

    problem = priority_problem(out["realtime"])
    if problem is not None:
        raise err("backend.realtime", problem)
    return out


def _gui_needs_twin(b, owners: dict, err) -> None:
    """``gui = true`` with a ``kind`` other than the twin: the GUI is PyBullet's, no other backend has one to
    open, and the run would go headless without a word. ``b`` is the files' ``[backend]`` (before any
    override), so the file that says both is the one refused."""
    if not isinstance(b, dict) or b.get("gui") is not True:
        return
    kind = b.get("kind", "twin")
    if kind == "twin":
        return
    gui_file, kind_file = owners.get("backend.gui"), owners.get("backend.kind")
    where = f" ({kind_file.path}: backend.kind)" if kind_file is not None and kind_file is not gui_file else ""
    raise err("backend.gui", f"gui = true opens the twin's PyBullet window, and kind {kind!r}{where} has none: "
                             'set kind = "twin", or drop gui')


def _bus(b: dict, backend: dict, owners: dict, last, err):
    """The ``[backend.bus]`` description (:func:`hardware.bus.description.parse_bus`), checked now so that a
    duplicate id, a missing joint or a bad number fails before anything moves; None without the table."""
    from hardware.bus.description import parse_bus
    from hardware.errors import BusConfigError

    if "bus" not in b:
        return None
    if backend["kind"] not in BUS_BACKENDS:
        raise err("backend.bus", f"a bus description needs kind = one of {list(BUS_BACKENDS)}, "
                                 f"not {backend['kind']!r}")

    def owner(key):
        parts = key.split(".")
        while parts and ".".join(parts) not in owners:
            parts.pop()
        return owners.get(".".join(parts), last)

    def line_of_key(key):
        """The line of ``key``, or of its own table header (``[backend.bus.joint5]``)."""
        text = owner(key).text
        header = re.compile(r"^\s*\[\s*" + r"\s*\.\s*".join(map(re.escape, key.split("."))) + r"\s*\]")
        hit = next((i for i, ln in enumerate(text.splitlines(), start=1) if header.match(ln)), None)
        return hit or line_of(text, key)

    first = owner("backend.bus")
    try:
        return parse_bus(b["bus"], str(first.path), family=backend["kind"], port=backend["port"],
                         prefix="backend.bus.", line_of=line_of_key)
    except BusConfigError as e:
        raise ScenarioFileError(owner(e.key).path, e.key, e.detail, e.line) from e


def bus_description(scn: "Scenario", kind: str, port: str | None = None):
    """The bus a scenario runs on with backend ``kind``: its ``[backend.bus]`` when it has one for that family,
    else the rig's own arm's description (:func:`hardware.bus.description.default_bus`), on ``port``."""
    from hardware.bus.description import default_bus

    bus = scn.backend.get("bus")
    if bus is None or bus.family != kind:
        bus = default_bus(kind)
    return bus.with_port(port or bus.port or scn.backend.get("port"))


def _task(t: dict, scene: dict, err) -> Task:
    fields = {f.name: f for f in dataclasses.fields(Task)}
    allowed = set(fields) | set(DEG_FIELDS.values())
    for k in t:
        if k not in allowed:
            raise err(f"task.{k}", f"unknown key; expected one of {sorted(allowed)}")
    kw = {}
    for name, deg in DEG_FIELDS.items():
        if name in t and deg in t:
            raise err(f"task.{deg}", f"give either {name} (rad) or {deg}, not both")
        if deg in t:
            v = t[deg]
            if isinstance(v, list):
                kw[name] = tuple(float(x) for x in np.radians(_numbers(v, f"task.{deg}", err)))
            else:
                kw[name] = math.radians(_number(v, f"task.{deg}", err))
    # the layout comes from the scene unless the task says otherwise (the scene is where blocks are;
    # the task is where the cup expects them: the seed's 3.3 is a difference between the two)
    sd = _scene_layout(scene)
    for name in FROM_SCENE:
        if name not in t and name in sd:
            kw[name] = sd[name]
    for k, v in t.items():
        if k in DEG_FIELDS.values():
            continue
        key = f"task.{k}"
        default = fields[k].default if fields[k].default is not dataclasses.MISSING else None
        if k == "durations":
            if not isinstance(v, dict):
                raise err(key, f"expected a table of seconds per arrow ({', '.join(DURATION_KEYS)})")
            for dk in v:
                if dk not in DURATION_KEYS:
                    raise err(f"{key}.{dk}", f"unknown arrow; expected one of {list(DURATION_KEYS)}")
                _positive(v[dk], f"{key}.{dk}", err)
            kw[k] = dict(v)
        elif k == "picks":
            if not isinstance(v, list) or not v or not all(isinstance(r, list) and len(r) == 2 for r in v):
                raise err(key, f"expected a list of [x, y] block centres in metres, got {v!r}")
            kw[k] = tuple(tuple(_numbers(r, key, err)) for r in v)
        elif k in ("lift", "lay"):
            if not (isinstance(v, bool) or (isinstance(v, list) and all(isinstance(x, bool) for x in v))):
                raise err(key, f"expected true or false, or one true/false per block, got {v!r}")
            kw[k] = tuple(v) if isinstance(v, list) else v
        elif isinstance(default, bool):
            if not isinstance(v, bool):
                raise err(key, f"expected true or false, got {v!r}")
            kw[k] = v
        elif isinstance(default, str):
            if not isinstance(v, str):
                raise err(key, f"expected a string, got {v!r}")
            kw[k] = v
        elif isinstance(default, tuple):
            nums = _numbers(v, key, err)
            if len(nums) != len(default):
                raise err(key, f"expected a list of {len(default)} numbers, got {v!r}")
            kw[k] = tuple(nums)
        elif k == "line_samples":
            if isinstance(v, bool) or not isinstance(v, int):
                raise err(key, f"expected a whole number of samples, got {v!r}")
            kw[k] = v
        else:
            kw[k] = _number(v, key, err)
    if "q0" in kw:
        _check_q0(kw["q0"], "task.q0_deg" if "q0_deg" in t else "task.q0", err)
    try:
        return Task(**kw)
    except InputError as e:
        if e.key is not None:  # the Task field at fault: point at its line in [task]
            raise err(f"task.{e.key}", e.detail) from e
        raise err("task", str(e)) from e
    except PlannerError as e:
        raise err("task", str(e)) from e


def _check_q0(q0, key, err) -> None:
    """The home pose: six angles inside the arm's limits; the message names the joint and its limits."""
    if len(q0) != len(DEFAULT_ARM.q_min):
        raise err(key, f"expected {len(DEFAULT_ARM.q_min)} joint angles, got {len(q0)}")
    for j, (q, lo, hi) in enumerate(zip(q0, DEFAULT_ARM.q_min, DEFAULT_ARM.q_max), start=1):
        if not lo <= q <= hi:
            raise err(key, f"joint {j} at {math.degrees(q):.1f} deg is outside its limits "
                           f"[{math.degrees(lo):.1f}, {math.degrees(hi):.1f}] deg")


def _scene_layout(scene: dict) -> dict:
    """Task layout numbers implied by a [scene] table (with the scene defaults from twin)."""
    from twin.scene import SceneDescription

    s = SceneDescription()
    get = lambda k: scene.get(k, getattr(s, k))  # noqa: E731
    size = float(get("block_size"))
    out = {"block_size": size,
           "picks": tuple(tuple(map(float, b)) for b in get("blocks")),
           "pick_z": float(get("platform_top")) + size,
           "place_xy": tuple(map(float, get("pad_center"))),
           "place_z": float(get("pad_top")) + size,
           "slot_a": tuple(map(float, get("slot_a"))),
           "slot_b": tuple(map(float, get("slot_b")))}
    return out


def _number(v, key, err):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise err(key, f"expected a finite number, got {v!r}")
    return float(v)


def _numbers(v, key, err):
    if not isinstance(v, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise err(key, f"expected a list of numbers, got {v!r}")
    return [float(x) for x in v]


def build_profile(scn: Scenario):
    """The twin profile for a scenario: a shipped name, a file (relative to the scenario) or a table."""
    from twin.errors import ConfigError
    from twin.profile import load_profile, profile_from_dict

    prof = scn.data.get("profile", "nominal")
    try:
        if isinstance(prof, str):
            p = Path(prof)
            if not p.is_absolute() and p.suffix:
                # relative to the scenario that named it
                for f in reversed(scn.chain):
                    if (f.parent / p).is_file():
                        p = f.parent / p
                        break
            return load_profile(str(p) if p.suffix else prof)
        return profile_from_dict(prof, source=f"{scn.path} [profile]")
    except ConfigError as e:
        raise _from_twin(scn, "profile", e, f"{scn.path} [profile]") from e


def build_scene(scn: Scenario):
    from twin.errors import ConfigError
    from twin.scene import scene_from_dict

    try:
        return scene_from_dict(scn.data.get("scene", {}), source=f"{scn.path} [scene]")
    except ConfigError as e:
        raise _from_twin(scn, "scene", e, f"{scn.path} [scene]") from e


def _from_twin(scn: Scenario, section: str, e, source: str) -> ScenarioFileError:
    """Re-word a twin ConfigError ``e`` as a scenario error at ``section.key`` with its line.

    The error's fields say where it is: ``e.source`` (when it is this
    scenario's table, the message drops it: the scenario error names the
    file) and ``e.key`` (a key path inside a table the scenario wrote).
    """
    msg = e.detail if e.source == source else str(e)
    key = f"{section}.{e.key}" if e.key and isinstance(scn.data.get(section), dict) else section
    for f in reversed(scn.chain):
        line = line_of(f.read_text(encoding="utf-8"), key)
        if line:
            return ScenarioFileError(f, key, msg, line)
    return ScenarioFileError(scn.path, key, msg, line_of(scn.path.read_text(encoding="utf-8"), section))


#: the keys that place each waypoint, for an error about the waypoint: the task's, then the scene's
#: (the task's layout defaults to the scene's)
WAYPOINT_KEYS = {"q0": ("task.q0", "task.q0_deg"), "start": ("task.picks", "scene.blocks"),
                 "lift": ("task.lift_height",), "A": ("task.slot_a", "scene.slot_a"),
                 "B": ("task.slot_b", "scene.slot_b"), "lay": ("task.lay_height",),
                 "end": ("task.place_xy", "scene.pad_center")}


def scenario_plan(scn: Scenario, *, check: bool = True):
    """The plan of a scenario's task, its errors pointing at the scenario's file, key and line.

    A waypoint the arm cannot reach is reported at the task key that puts it
    there (``task.lift_height`` for the lift point); a segment shorter than
    one control period (an arrow barely longer than its vertical leg) is
    refused naming the segment. A plan that breaks a limit raises
    :class:`planner.LimitError` as :func:`planner.build_plan` does.
    """
    from planner import PlanError, build_plan
    from planner.limits import raise_if_violated

    def err(keys, message):
        """The error at the first of ``keys`` a file of the chain sets (the child's first)."""
        for key in keys:
            for f in reversed(scn.chain):
                line = line_of(f.read_text(encoding="utf-8"), key)
                if line and _sets(f, key):
                    return ScenarioFileError(f, key, message, line)
        return ScenarioFileError(scn.path, keys[0], message)

    try:
        plan = build_plan(scn.task, DEFAULT_ARM, control_period=scn.control_period, check=False)
    except PlanError as e:
        raise err(WAYPOINT_KEYS.get(getattr(e, "waypoint", None), ("task",)), str(e)) from e
    cp = scn.control_period
    for seg in plan.segments:
        if seg.duration < cp:
            raise err((*(f"task.durations.{k}" for k in DURATION_KEYS), "task.leg_time", "task.durations"),
                      f"block {seg.block}: segment {seg.name!r} lasts {seg.duration:.4g} s, "
                                        f"less than one control period ({cp:g} s): lengthen its arrow or "
                                        "shorten leg_time")
    if check:
        raise_if_violated(plan.check(cp), f"the plan of {scn.path}")
    return plan


def _sets(path: Path, keypath: str) -> bool:
    """Whether the TOML file at ``path`` sets ``keypath`` (``a.b``) itself."""
    node = TomlFile(path).data
    for k in keypath.split("."):
        if not isinstance(node, dict) or k not in node:
            return False
        node = node[k]
    return True
