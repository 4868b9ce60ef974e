"""Parameter sweeps: many runs of one scenario over a grid and/or random draws of its keys.

A sweep file (TOML) names a base scenario and the axes to vary::

    name = "joint_torque_sag"
    base = "lift_sag_no_lay"          # a library scenario, or a path (relative to this file)
    seed = 7                          # random draws and per-run seeds derive from it
    backend = "twin"                  # twin (default) | kinematic

    [grid]                            # every combination of these values
    "profile.joint2.tau_max" = {start = 2.0, stop = 6.0, step = 0.5}
    "profile.servo.tau_max[3]" = [1.5, 2.5, 4.0]      # 1-based joint index into a per-joint list
    scene.block_mass = [0.05, 0.08]                     # a dotted TOML key works too

    [random]                          # n draws, crossed with the grid
    n = 20
    "profile.suction.offset_mm[3]" = {dist = "uniform", low = 0.0, high = 12.0}
    "task.lift_height" = {dist = "normal", mean = 0.05, std = 0.01, low = 0.02}
    "scene.block_friction" = {dist = "loguniform", low = 0.2, high = 1.0}
    "profile" = {dist = "choice", values = ["nominal", "weak"]}

    [expect]                          # replaces the base scenario's [expect] for every run
    block_strike_ticks_block2 = "== 0"

    [report]                          # optional: what the summary and the plots look at
    metric = "sag_mm_steady_max"      # colour of the heatmap, y of the line plot
    monotonic = ["profile.joint2.tau_max", "profile.servo.tau_max[3]"]   # "-key": passing gets rarer as it grows
    heatmap = ["profile.joint2.tau_max", "profile.servo.tau_max[3]"]     # x, y
    line = "profile.joint2.tau_max"

Axis keys are scenario key paths: ``scene.<field>``, ``task.<field>`` (and
``task.durations.<arrow>``), ``timing.<field>``, ``profile`` (a whole profile:
a name, a path or a table) and ``profile.<section>.<key>``; ``[k]`` indexes a
list (1-based: joints 1-6 of a per-joint value, x/y/z of ``offset_mm``) and
``profile.jointN.<key>`` is short for ``profile.servo.<key>[N]`` (or
``profile.links.<key>[N]`` for ``mass`` and ``radius``). Every run's
scenario is built and validated before anything runs, so a typo fails at once
with the sweep file, the line and the key. ``sweep.fault`` (values ``none``,
``raise``, ``exit``, ``kill``) is a fault-injection axis for testing the sweep
machinery itself: the run raises, or its worker process exits or is killed.

:func:`run_sweep` runs the sweep in a small pool of long-lived local worker
processes (one run at a time each; a worker that dies loses only its own run,
which is recorded as ``lost``, and is replaced) or on a Dask distributed
cluster (``dask="tcp://host:port"``). Each finished run is stored at once as
``results/<run_id>.json`` in the output folder, so re-running the same sweep
into the same folder skips the runs already done. At the end the folder holds
``results.parquet`` (``results.csv`` without pyarrow), ``summary.json``
(counts, the pass/fail boundary, the monotonic check) and the PNG plots.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import os
import re
import signal
import socket
import sys
import time
import traceback
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..files import atomic_write
from ..errors import ExpectationError, ScenarioError, ScenarioFileError
from ..tomlfile import TomlFile

SWEEP_KEYS = ("name", "description", "base", "seed", "backend", "grid", "random", "expect", "report")
REPORT_KEYS = ("metric", "monotonic", "heatmap", "line")
SWEEP_BACKENDS = ("twin", "kinematic")
AXIS_SECTIONS = ("scene", "task", "timing", "profile")
FAULT_KEY = "sweep.fault"
FAULTS = ("none", "raise", "exit", "kill")
#: distribution -> (required keys, optional keys); every one also takes ``round``
DISTS = {"uniform": (("low", "high"), ()), "loguniform": (("low", "high"), ()),
         "normal": (("mean", "std"), ("low", "high")), "choice": (("values",), ("p",))}
GRID_RANGE_KEYS = {"start", "stop", "step", "num"}
STATUSES = ("passed", "failed", "error", "lost", "timeout")
#: columns of the result table besides the parameters and the metrics
RUN_COLUMNS = ("run", "run_id", "seed", "status", "passed", "failed", "skipped", "fault", "error", "log",
               "wall_time_s")
#: columns that differ between two executions of the same sweep (timing); everything else is reproducible
NONDETERMINISTIC_COLUMNS = ("wall_time_s",)
LOG_POLICIES = ("all", "failed", "none")

_KEY = re.compile(r"^(?P<path>[A-Za-z_][\w-]*(?:\.[A-Za-z_][\w-]*)*)(?:\[(?P<idx>[^\]]*)\])?$")
_JOINT = re.compile(r"^joint(\d+)$")


class SweepError(ScenarioError):
    """A sweep cannot run (an option, the cluster, the output folder)."""


class SweepFileError(ScenarioFileError, SweepError):
    """A sweep file is malformed: names the file, the key (and line) and what was expected."""


class InjectedFault(RuntimeError):
    """Raised on purpose by a run whose ``sweep.fault`` is ``raise``."""


# ============================================================================ the sweep file
@dataclass(frozen=True)
class Axis:
    """One swept key: its values (grid) or its distribution (random)."""

    key: str                 # as written in the sweep file (the column name in the results)
    section: str             # "grid" | "random"
    path: tuple              # canonical key path, e.g. ("profile", "servo", "tau_max")
    index: int | None = None  # 1-based list index, e.g. the joint
    values: tuple = ()       # grid values
    dist: dict | None = None  # random: {"dist": ..., parameters}
    line: int | None = None

    @property
    def target(self) -> str:
        """The canonical key path, e.g. ``profile.servo.tau_max[2]``."""
        s = ".".join(self.path)
        return f"{s}[{self.index}]" if self.index is not None else s

    @property
    def numeric(self) -> bool:
        vals = self.values if self.section == "grid" else \
            (self.dist.get("values", [0.0]) if self.dist["dist"] == "choice" else [0.0])
        return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)


@dataclass
class SweepRun:
    """One run of a sweep: its parameters, seed and the scenario overrides that make it."""

    index: int
    run_id: str
    params: dict
    seed: int
    overrides: dict
    fault: str = "none"

    def payload(self, sweep: "Sweep", out: Path, logs: str = "all") -> dict:
        """What a worker needs (plain data, so it pickles and travels to a cluster unchanged)."""
        run_dir = out / "runs" / self.run_id
        return {"index": self.index, "run_id": self.run_id, "params": self.params, "seed": self.seed,
                "base": str(sweep.base_path), "overrides": self.overrides, "expect": sweep.expect,
                "backend": sweep.backend, "run_dir": str(run_dir), "log_rel": f"runs/{self.run_id}/log.csv",
                "fault": self.fault, "logs": logs}


@dataclass
class Sweep:
    """A validated sweep: the axes and every run, each run's scenario already built once."""

    path: Path
    name: str
    description: str
    base: str
    base_path: Path
    seed: int
    backend: str
    axes: list
    n_random: int
    expect: dict | None
    report: dict
    runs: list = field(default_factory=list)
    text: str = ""

    @property
    def param_keys(self) -> list[str]:
        return [a.key for a in self.axes]

    def axis(self, key: str) -> Axis:
        for a in self.axes:
            if a.key == key or a.target == key:
                return a
        raise KeyError(key)

    def expectations(self) -> list:
        """The expectations every run is judged by (the sweep's [expect], else the base scenario's)."""
        from ..schema import parse_expectations, load_scenario

        if self.expect is not None:
            return parse_expectations(self.expect, lambda k, m: SweepFileError(self.path, k, m))
        return list(load_scenario(self.base_path).expect)


class _File(TomlFile):
    """The sweep file's text, for line numbers in errors (its keys may be quoted or indexed)."""

    def __init__(self, path: Path):
        super().__init__(path, SweepFileError)

    def line(self, section: str | None, key: str) -> int | None:
        lines = self.text.splitlines()
        start = 0
        if section:
            hdr = re.compile(r"^\s*\[\s*" + re.escape(section) + r"(\s*\]|\s*\.)")
            hits = [i for i, ln in enumerate(lines) if hdr.match(ln)]
            if not hits:
                return None
            start = hits[0]
        last = key.split(".")[-1] if "[" not in key else key.rsplit(".", 1)[-1]
        pat = re.compile(r"(^|[\s.\"'])" + re.escape(last) + r"[\"']?\s*=")
        for i in range(start, len(lines)):
            if pat.search(lines[i].split("#", 1)[0]):
                return i + 1
        return start + 1 if section else None

    def error(self, section: str | None, key: str, message: str) -> SweepFileError:
        shown = f"{section}.{key}" if section and key else (section or key)
        return SweepFileError(self.path, shown, message, self.line(section, key))


def _flatten(tbl: dict, is_leaf, prefix: str = ""):
    for k, v in tbl.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict) and v and not is_leaf(v):
            yield from _flatten(v, is_leaf, key)
        else:
            yield key, v


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


_PROFILE_SECTIONS = None


def _profile_sections() -> dict:
    """``section -> {key: per_joint?}`` of a twin profile (from the twin's own dataclasses)."""
    global _PROFILE_SECTIONS
    if _PROFILE_SECTIONS is None:
        from twin.profile import FeedbackParams, LinkParams, ServoParams, SuctionParams

        out = {}
        for sec, cls in (("servo", ServoParams), ("links", LinkParams), ("suction", SuctionParams),
                         ("feedback", FeedbackParams)):
            out[sec] = {f.name: (sec == "servo" or f.name in ("mass", "radius")) for f in dataclasses.fields(cls)}
        _PROFILE_SECTIONS = out
    return _PROFILE_SECTIONS


def _parse_key(f: _File, section: str, key: str) -> tuple[tuple, int | None]:
    """``key`` -> (canonical path, 1-based index or None); errors name the sweep file and key."""
    m = _KEY.match(key)
    if not m:
        raise f.error(section, key, "not a key path; expected e.g. scene.block_mass, task.lift_height, "
                                    "profile.servo.tau_max[2] or profile.joint2.tau_max")
    path = tuple(m.group("path").split("."))
    idx = m.group("idx")
    index = None
    if idx is not None:
        if not re.fullmatch(r"\d+", idx) or int(idx) < 1:
            raise f.error(section, key, f"index [{idx}]: expected a 1-based whole number, e.g. [2] for joint 2")
        index = int(idx)
    if ".".join(path) == FAULT_KEY:
        if index is not None:
            raise f.error(section, key, "sweep.fault takes no index")
        return path, None
    if path[0] not in AXIS_SECTIONS:
        raise f.error(section, key, f"unknown scenario section {path[0]!r}; an axis key starts with one of "
                                    f"{[s + '.' for s in AXIS_SECTIONS]} (or is 'profile', or {FAULT_KEY!r})")
    if path[0] != "profile":
        if len(path) < 2:
            raise f.error(section, key, f"expected a key inside [{path[0]}], e.g. {path[0]}.<key>")
        return path, index
    # profile keys: profile | profile.<section>.<key> | profile.jointN.<key>
    secs = _profile_sections()
    if len(path) == 1:
        if index is not None:
            raise f.error(section, key, "a whole profile takes no index")
        return path, None
    jm = _JOINT.match(path[1])
    if jm:
        j = int(jm.group(1))
        if len(path) != 3:
            raise f.error(section, key, "expected profile.jointN.<key>, e.g. profile.joint2.tau_max")
        if index is not None:
            raise f.error(section, key, "profile.jointN.<key> already names the joint; drop the [index]")
        if not 1 <= j <= 6:
            raise f.error(section, key, f"joint {j}: the arm has joints 1 to 6")
        k = path[2]
        sec = "servo" if k in secs["servo"] else "links" if secs["links"].get(k) else None
        if sec is None:
            per_joint = sorted(k for s in ("servo", "links") for k, pj in secs[s].items() if pj)
            raise f.error(section, key, f"{k!r} is not a per-joint profile value; expected one of {per_joint}")
        return ("profile", sec, k), j
    if path[1] not in secs:
        raise f.error(section, key, f"unknown profile section {path[1]!r}; expected one of "
                                    f"{sorted(secs)} (or jointN, e.g. profile.joint2.tau_max)")
    if len(path) != 3:
        raise f.error(section, key, f"expected profile.{path[1]}.<key> with a key of {sorted(secs[path[1]])}")
    if path[2] not in secs[path[1]]:
        raise f.error(section, key, f"unknown key {path[2]!r} in the profile's [{path[1]}]; expected one of "
                                    f"{sorted(secs[path[1]])}")
    if index is not None and path[2] == "inertia":
        raise f.error(section, key, "profile.links.inertia cannot be indexed; give the whole 6 x 3 table")
    if index is not None and secs[path[1]][path[2]] and index > 6:
        raise f.error(section, key, f"joint index [{index}]: the arm has joints 1 to 6")
    return path, index


def _grid_values(f: _File, key: str, spec) -> tuple:
    if isinstance(spec, list):
        if not spec:
            raise f.error("grid", key, "an empty list of values; give at least one")
        return tuple(spec)
    if isinstance(spec, dict):
        extra = set(spec) - GRID_RANGE_KEYS
        if extra:
            raise f.error("grid", key, f"unknown key {sorted(extra)[0]!r} in a range; expected "
                                       "{start, stop, step} or {start, stop, num}")
        for k in ("start", "stop"):
            if k not in spec or not _is_num(spec[k]):
                raise f.error("grid", key, f"a range needs a number {k!r}, got {spec.get(k)!r}")
        a, b = float(spec["start"]), float(spec["stop"])
        if ("step" in spec) == ("num" in spec):
            raise f.error("grid", key, "a range needs exactly one of step (spacing) or num (count)")
        if "num" in spec:
            n = spec["num"]
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise f.error("grid", key, f"num: expected a whole number >= 1, got {n!r}")
            vals = np.linspace(a, b, n)
        else:
            s = spec["step"]
            if not _is_num(s) or s <= 0:
                raise f.error("grid", key, f"step: expected a positive number, got {s!r}")
            if b < a:
                raise f.error("grid", key, f"stop {b} is below start {a}; a range counts upwards")
            n = int(math.floor((b - a) / s + 1e-9)) + 1
            if n > 100_000:
                raise f.error("grid", key, f"{n} values; that is too many for one axis")
            vals = a + s * np.arange(n)
        return tuple(float(round(v, 12)) for v in vals)
    raise f.error("grid", key, f"expected a list of values or a range {{start, stop, step}}, got {spec!r}")


def _dist(f: _File, key: str, spec) -> dict:
    if not isinstance(spec, dict) or "dist" not in spec:
        raise f.error("random", key, f"expected a distribution table like {{dist = \"uniform\", low = 1, "
                                     f"high = 2}}; dist is one of {list(DISTS)}, got {spec!r}")
    d = spec["dist"]
    if d not in DISTS:
        raise f.error("random", key, f"dist: expected one of {list(DISTS)}, got {d!r}")
    req, opt = DISTS[d]
    extra = set(spec) - {"dist", "round", *req, *opt}
    if extra:
        raise f.error("random", key, f"unknown key {sorted(extra)[0]!r} for dist {d!r}; expected "
                                     f"{list(req)}" + (f" and optionally {list(opt)}" if opt else "") + " and round")
    for k in req:
        if k not in spec:
            raise f.error("random", key, f"dist {d!r} needs {list(req)}; {k!r} is missing")
    out = dict(spec)
    if "round" in spec and (isinstance(spec["round"], bool) or not isinstance(spec["round"], int)
                            or spec["round"] < 0):
        raise f.error("random", key, f"round: expected a whole number of decimals >= 0, got {spec['round']!r}")
    if d == "choice":
        v = spec["values"]
        if not isinstance(v, list) or not v:
            raise f.error("random", key, f"values: expected a non-empty list, got {v!r}")
        if "p" in spec:
            p = spec["p"]
            if not isinstance(p, list) or len(p) != len(v) or not all(_is_num(x) and x >= 0 for x in p) or \
                    sum(p) <= 0:
                raise f.error("random", key, f"p: expected {len(v)} weights >= 0 (one per value), got {p!r}")
        return out
    for k in (*req, *(o for o in opt if o in spec)):
        if not _is_num(spec[k]):
            raise f.error("random", key, f"{k}: expected a finite number, got {spec[k]!r}")
    if d in ("uniform", "loguniform") and not spec["low"] < spec["high"]:
        raise f.error("random", key, f"low ({spec['low']}) must be below high ({spec['high']})")
    if d == "loguniform" and spec["low"] <= 0:
        raise f.error("random", key, f"low: a log-uniform draw needs low > 0, got {spec['low']}")
    if d == "normal":
        if spec["std"] <= 0:
            raise f.error("random", key, f"std: expected a positive number, got {spec['std']}")
        if "low" in spec and "high" in spec and not spec["low"] < spec["high"]:
            raise f.error("random", key, f"low ({spec['low']}) must be below high ({spec['high']})")
    return out


def _draw(axis: Axis, seed: int, n: int) -> list:
    """``n`` draws of one random axis; the stream depends only on the sweep seed and the axis key."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(axis.key.encode())])
    s = axis.dist
    d = s["dist"]
    if d == "choice":
        p = np.asarray(s["p"], float) / sum(s["p"]) if "p" in s else None
        picks = rng.choice(len(s["values"]), size=n, p=p)
        return [copy.deepcopy(s["values"][int(i)]) for i in picks]
    if d == "uniform":
        v = rng.uniform(s["low"], s["high"], n)
    elif d == "loguniform":
        v = np.exp(rng.uniform(math.log(s["low"]), math.log(s["high"]), n))
    else:
        v = rng.normal(s["mean"], s["std"], n)
        v = np.clip(v, s.get("low", -np.inf), s.get("high", np.inf))
    if "round" in s:
        v = np.round(v, s["round"])
    return [float(x) for x in v]


def _canon(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def _digest(obj, n: int = 12) -> str:
    return hashlib.sha256(_canon(obj).encode()).hexdigest()[:n]


def run_seed(sweep_seed: int, params: dict) -> int:
    """The seed of one run: from the sweep seed and the run's parameters (not its position)."""
    return int(hashlib.sha256(f"{sweep_seed}|{_canon(params)}".encode()).hexdigest()[:8], 16) & 0x7FFFFFFF


def _set(d: dict, path: tuple, value) -> None:
    for k in path[:-1]:
        nxt = d.get(k)
        if not isinstance(nxt, dict):
            nxt = d[k] = {}
        d = nxt
    d[path[-1]] = copy.deepcopy(value)


def load_sweep(path, *, backend: str | None = None) -> Sweep:
    """Read and validate a sweep file, expand every run and build each run's scenario once.

    ``backend`` overrides the file's. Raises :class:`SweepFileError` naming
    the sweep file, the line and the key of anything wrong, before any run.
    """
    from ..schema import parse_expectations, find_scenario

    path = Path(path)
    if not path.is_file():
        lib = sweep_library_dir() / (path.name if path.suffix == ".toml" else f"{path.name}.toml")
        if "/" not in str(path) and lib.is_file():
            path = lib
        else:
            names = ", ".join(sweep_library()) or "none"
            raise SweepFileError(path, "", f"no such sweep file, and no shipped sweep of that name (shipped: {names})")
    f = _File(path)
    data = f.data
    for k in data:
        if k not in SWEEP_KEYS:
            raise f.error(None, k, f"unknown key; expected one of {list(SWEEP_KEYS)}")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name or not re.fullmatch(r"[\w.-]+", name):
        raise f.error(None, "name", f"expected a non-empty name of letters, digits, '_', '-', '.', got {name!r}")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise f.error(None, "description", f"expected a string, got {desc!r}")
    if "base" not in data:
        raise f.error(None, "base", "missing: the scenario to sweep (a library name or a path), "
                                    "e.g. base = \"lift_sag_no_lay\"")
    base = data["base"]
    if not isinstance(base, str) or not base:
        raise f.error(None, "base", f"expected a scenario name or path (a string), got {base!r}")
    try:
        base_path = find_scenario(base, base_dir=path.parent).resolve()
    except ScenarioError as e:
        raise f.error(None, "base", str(e).split(": ", 1)[-1]) from e
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise f.error(None, "seed", f"expected a whole number >= 0, got {seed!r}")
    be = backend or data.get("backend", "twin")
    if be not in SWEEP_BACKENDS:
        raise f.error(None, "backend", f"expected one of {list(SWEEP_BACKENDS)}, got {be!r}")
    for sec in ("grid", "random", "expect", "report"):
        if sec in data and not isinstance(data[sec], dict):
            raise f.error(None, sec, f"expected a table [{sec}], got {data[sec]!r}")

    axes: list[Axis] = []
    seen: dict[str, str] = {}

    def add(section, key, **kw):
        p, idx = _parse_key(f, section, key)
        ax = Axis(key=key, section=section, path=p, index=idx, line=f.line(section, key), **kw)
        if ax.target in seen or key in seen:
            raise f.error(section, key, f"swept twice: the same key as {seen.get(ax.target) or seen[key]!r}")
        seen[ax.target] = seen[key] = f"{section}.{key}"
        axes.append(ax)

    grid = data.get("grid", {})
    for key, spec in _flatten(grid, lambda d: bool(set(d) & GRID_RANGE_KEYS)):
        add("grid", key, values=_grid_values(f, key, spec))
    rnd = dict(data.get("random", {}))
    n_random = 0
    if rnd:
        n = rnd.pop("n", None)
        if n is None:
            raise f.error("random", "n", "missing: how many random draws (n = 20)")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise f.error("random", "n", f"expected a whole number of draws >= 1, got {n!r}")
        if not rnd:
            raise f.error("random", "n", "draws of nothing: add a random axis, e.g. "
                                         "\"scene.block_mass\" = {dist = \"uniform\", low = 0.04, high = 0.1}")
        n_random = n
        for key, spec in _flatten(rnd, lambda d: "dist" in d):
            add("random", key, dist=_dist(f, key, spec))
    if not axes:
        raise f.error(None, "grid", "nothing to sweep: give a [grid] or a [random] table with at least one axis")
    for ax in axes:
        if ax.target == FAULT_KEY:
            vals = ax.values if ax.section == "grid" else ax.dist.get("values", [None])
            bad = [v for v in vals if v not in FAULTS]
            if ax.section == "random" and ax.dist["dist"] != "choice" or bad:
                raise f.error(ax.section, ax.key, f"expected values from {list(FAULTS)}, got {bad or ax.dist}")

    expect = None
    if "expect" in data:
        expect = dict(data["expect"])
        parse_expectations(expect, lambda k, m: f.error(None, k, m))
    report = _report(f, data.get("report", {}), axes)

    sweep = Sweep(path=path.resolve(), name=name, description=desc, base=base, base_path=base_path, seed=seed,
                  backend=be, axes=axes, n_random=n_random, expect=expect, report=report, text=f.text)
    sweep.runs = _expand(sweep, f)
    _check_metrics(sweep, f)
    return sweep


def _check_metrics(sweep: Sweep, f: _File) -> None:
    """Refuse an [expect] metric that no backend measures (a typo would otherwise be skipped in every run)."""
    from ..metrics import check_expectations as check
    from ..schema import parse_expectations, load_scenario

    if not sweep.runs:
        return
    scn = load_scenario(sweep.base_path, overrides=sweep.runs[0].overrides)
    if sweep.expect is not None:
        scn.expect = parse_expectations(sweep.expect, lambda k, m: f.error(None, k, m))
    try:
        check(scn)
    except ExpectationError as e:
        if sweep.expect is not None:
            raise f.error(None, f"expect.{e.metric}", f"{e.reason}; known metrics: {', '.join(e.known)}") from e
        raise f.error(None, "base", f"the base scenario's [expect]: {e}") from e


def _report(f: _File, rep: dict, axes: list[Axis]) -> dict:
    for k in rep:
        if k not in REPORT_KEYS:
            raise f.error("report", k, f"unknown key; expected one of {list(REPORT_KEYS)}")
    keys = {a.key: a for a in axes} | {a.target: a for a in axes}

    def axis_key(k, where):
        if not isinstance(k, str) or k.lstrip("-") not in keys:
            raise f.error("report", where, f"{k!r} is not one of this sweep's axes {[a.key for a in axes]}")
        return keys[k.lstrip("-")]

    out = {}
    if "metric" in rep:
        m = rep["metric"]
        m = [m] if isinstance(m, str) else m
        if not isinstance(m, list) or not m or not all(isinstance(x, str) and x for x in m):
            raise f.error("report", "metric", f"expected a metric name or a list of them, got {rep['metric']!r}")
        out["metric"] = m
    if "monotonic" in rep:
        m = rep["monotonic"]
        if isinstance(m, str):
            m = [m]
        if not isinstance(m, list) or not m:
            raise f.error("report", "monotonic", "expected a list of axes along which passing only gets easier "
                                                 "(prefix '-' where it gets harder as the value grows)")
        out["monotonic"] = []
        for k in m:
            ax = axis_key(k, "monotonic")
            if not ax.numeric:
                raise f.error("report", "monotonic", f"{k!r} is not a numeric axis")
            out["monotonic"].append((ax.key, -1 if k.startswith("-") else 1))
    if "heatmap" in rep:
        h = rep["heatmap"]
        if not isinstance(h, list) or len(h) != 2:
            raise f.error("report", "heatmap", f"expected two axes [x, y], got {h!r}")
        out["heatmap"] = [axis_key(k, "heatmap").key for k in h]
    if "line" in rep:
        out["line"] = axis_key(rep["line"], "line").key
    return out


def _expand(sweep: Sweep, f: _File) -> list[SweepRun]:
    grid = [a for a in sweep.axes if a.section == "grid"]
    rnd = [a for a in sweep.axes if a.section == "random"]
    draws = {a.key: _draw(a, sweep.seed, sweep.n_random) for a in rnd}
    combos = list(itertools.product(*(a.values for a in grid))) if grid else [()]
    runs = []
    cache: dict = {}
    for combo in combos:
        for d in range(max(sweep.n_random, 1)):
            params = {a.key: v for a, v in zip(grid, combo)}
            for a in rnd:
                params[a.key] = draws[a.key][d]
            params = {a.key: params[a.key] for a in sweep.axes}  # file order
            runs.append(_build_run(sweep, f, len(runs), params, cache))
    ids = {}
    for r in runs:
        if r.run_id in ids:
            raise f.error(None, "grid", f"runs {ids[r.run_id]} and {r.index} are the same run (parameters "
                                        f"{r.params}); remove the repeated value")
        ids[r.run_id] = r.index
    return runs


def _current(scn, ax: Axis):
    """The value an indexed scene/task key has in a built scenario (a list), to index into."""
    from ..schema import DEG_FIELDS, build_scene

    sec, key = ax.path[0], ax.path[-1]
    if sec == "task" and len(ax.path) == 2:
        rad = {v: k for k, v in DEG_FIELDS.items()}
        if key in rad:
            cur = getattr(scn.task, rad[key])
            return [math.degrees(x) for x in cur] if isinstance(cur, tuple) else None
        cur = getattr(scn.task, key, None)
    elif sec == "scene" and len(ax.path) == 2:
        cur = getattr(build_scene(scn), key, None)
    else:
        cur = scn.data
        for k in ax.path:
            cur = cur.get(k) if isinstance(cur, dict) else None
    if isinstance(cur, tuple):
        cur = [list(x) if isinstance(x, tuple) else x for x in cur]
    return copy.deepcopy(cur)


def _axis_error(f: _File, sweep: Sweep, run_params: dict, e: Exception) -> SweepFileError:
    """A scenario error from building one run, re-worded at the axis that caused it."""
    key = getattr(e, "key", "") or ""
    msg = str(e)
    if isinstance(e, ScenarioFileError):  # drop the base file's "path:line: key: " (the value is ours)
        head = f"{e.path}" + (f":{e.line}" if e.line else "") + ": " + (f"{key}: " if key else "")
        if msg.startswith(head):
            msg = msg[len(head):]
    culprit = None
    for ax in sweep.axes:
        t = ".".join(ax.path)
        if key and (key == t or key.startswith(t + ".") or t.startswith(key + ".") or key == ax.key):
            culprit = ax
            break
    if culprit is None:
        for ax in sweep.axes:
            if ".".join(ax.path) in msg or ax.path[-1] in msg:
                culprit = ax
                break
    if culprit is None:
        return f.error(None, "base", f"the run with {run_params} is not a valid scenario: {msg}")
    v = run_params[culprit.key]
    return f.error(culprit.section, culprit.key, f"value {v!r} makes an invalid {sweep.base} scenario: {msg}")


def _build_run(sweep: Sweep, f: _File, index: int, params: dict, cache: dict) -> SweepRun:
    from ..schema import build_profile, load_scenario

    seed = run_seed(sweep.seed, params)
    fault = "none"
    overrides: dict = {"backend": {"kind": sweep.backend}}
    indexed, prof_edits = [], []
    for ax in sweep.axes:
        v = params[ax.key]
        if ax.target == FAULT_KEY:
            fault = v
        elif ax.path == ("profile",):
            if not isinstance(v, (str, dict)):
                raise f.error(ax.section, ax.key, f"value {v!r}: expected a profile name, a profile file or a "
                                                  "table")
            overrides["profile"] = copy.deepcopy(v)
        elif ax.path[0] == "profile":
            prof_edits.append((ax, v))
        elif ax.index is not None:
            indexed.append((ax, v))
        else:
            _set(overrides, ax.path, v)

    def load(ov):
        try:
            return load_scenario(sweep.base_path, overrides=ov)
        except ScenarioError as e:
            raise _axis_error(f, sweep, params, e) from e

    scn = load(overrides)
    if indexed or prof_edits:
        for ax, v in indexed:
            cur = _current(scn, ax)
            if not isinstance(cur, list) or not 1 <= ax.index <= len(cur):
                size = f"a list of {len(cur)}" if isinstance(cur, list) else f"{cur!r}, not a list"
                raise f.error(ax.section, ax.key, f"index [{ax.index}] into {'.'.join(ax.path)}, which is {size}")
            cur[ax.index - 1] = v
            _set(overrides, ax.path, cur)
        if prof_edits:
            try:
                prof = build_profile(scn).to_dict()
            except ScenarioError as e:
                raise _axis_error(f, sweep, params, e) from e
            for ax, v in prof_edits:
                sec, key = ax.path[1], ax.path[2]
                if ax.index is not None:
                    cur = prof[sec][key]
                    if not isinstance(cur, list) or ax.index > len(cur):
                        raise f.error(ax.section, ax.key, f"index [{ax.index}] into profile.{sec}.{key}, which has "
                                                          f"{len(cur) if isinstance(cur, list) else 'no'} entries")
                    cur[ax.index - 1] = v
                else:
                    prof[sec][key] = copy.deepcopy(v)
            overrides["profile"] = prof
        scn = load(overrides)
    # noise in the profile: each run gets its own feedback seed, derived from the sweep seed and its parameters
    if not any(ax.path[:3] == ("profile", "feedback", "seed") for ax in sweep.axes):
        try:
            prof = build_profile(scn)
        except ScenarioError as e:
            raise _axis_error(f, sweep, params, e) from e
        if prof.feedback.noise_q_deg > 0 or prof.feedback.noise_qd_deg_s > 0:
            d = prof.to_dict()
            d["feedback"]["seed"] = seed
            overrides["profile"] = d
            scn = load(overrides)
    ident = {"data": scn.data, "profile": _profile_dict(scn, cache), "expect": sweep.expect,
             "backend": sweep.backend, "fault": fault, "params": params}
    return SweepRun(index=index, run_id=_digest(ident), params=params, seed=seed, overrides=overrides, fault=fault)


def _profile_dict(scn, cache: dict):
    from ..schema import build_profile

    key = _canon(scn.data.get("profile", "nominal"))
    if key not in cache:
        cache[key] = build_profile(scn).to_dict()
    return cache[key]


def sweep_library_dir():
    from importlib import resources

    return resources.files("scenarios") / "library" / "sweeps"


def sweep_library() -> list[str]:
    d = sweep_library_dir()
    try:
        return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))
    except (FileNotFoundError, NotADirectoryError):
        return []


# ============================================================================ one run (on a worker)
def _plain(v):
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating, float)):
        return float(v)
    return v


def execute_run(payload: dict) -> dict:
    """Run one sweep run: load the scenario with its overrides, run it, return a plain-data record.

    This is what every worker calls, local or on a cluster; an exception in
    the run is caught and recorded (status ``error``), never raised.
    """
    t0 = time.monotonic()
    rec = {"index": payload["index"], "run_id": payload["run_id"], "params": payload["params"],
           "seed": payload["seed"], "status": "error", "passed": False, "failed": "", "fault": None, "error": None,
           "error_kind": None, "log": "", "metrics": {}, "expectations": [], "host": socket.gethostname(),
           "pid": os.getpid()}
    run_dir = Path(payload["run_dir"])
    try:
        from ..runner import run_scenario
        from ..schema import parse_expectations, load_scenario

        scn = load_scenario(payload["base"], overrides=payload["overrides"])
        if payload.get("expect") is not None:
            scn.expect = parse_expectations(payload["expect"], lambda k, m: ScenarioError(f"sweep [expect] {k}: {m}"))
            scn.data["expect"] = copy.deepcopy(payload["expect"])
        fault = payload.get("fault", "none")
        if fault == "raise":
            raise InjectedFault("sweep.fault = 'raise': this run raises on purpose")
        if fault == "exit":
            os._exit(17)
        if fault == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        try:
            outcome = run_scenario(scn, backend=payload["backend"], out=run_dir, progress=False, plots=False)
        except ScenarioError as e:
            if "[expect]" in str(e) and ("no such metric" in str(e) or "no backend measures" in str(e)):
                rec["error_kind"] = "expect"
            raise
        rec["status"] = "passed" if outcome.passed else "failed"
        rec["passed"] = bool(outcome.passed)
        rec["fault"] = outcome.fault
        rec["metrics"] = {k: _plain(v) for k, v in outcome.metrics.items()}
        rec["expectations"] = [{k: _plain(v) for k, v in e.to_dict().items()} for e in outcome.expectations]
        rec["failed"] = "; ".join(f"{e.expectation} (actual {_fmt(e.actual)})"
                                  for e in outcome.expectations if e.passed is False)
        rec["skipped"] = "; ".join(str(e.expectation) for e in outcome.expectations if e.passed is None)
        policy = payload.get("logs", "all")
        if policy == "none" or (policy == "failed" and outcome.passed):
            for name in ("log.csv", "log.parquet"):
                (run_dir / name).unlink(missing_ok=True)
        elif (run_dir / "log.csv").exists():
            rec["log"] = payload["log_rel"]
    except Exception as e:  # noqa: BLE001 - a run's failure is data, not a crash of the sweep
        rec["status"] = "error"
        rec["error"] = f"{type(e).__name__}: {e}"
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
            (run_dir / "error.txt").write_text(traceback.format_exc(), encoding="utf-8")
        except OSError:
            pass
    rec["wall_time_s"] = time.monotonic() - t0
    return rec


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _lost_record(payload: dict, status: str, message: str) -> dict:
    return {"index": payload["index"], "run_id": payload["run_id"], "params": payload["params"],
            "seed": payload["seed"], "status": status, "passed": False, "failed": "", "fault": None,
            "error": message, "error_kind": None, "log": "", "metrics": {}, "expectations": [],
            "host": None, "pid": None, "wall_time_s": float("nan")}


# ============================================================================ local worker pool
def _worker_main(conn, fn) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        conn.send(fn(msg))


class LocalPool:
    """``n`` long-lived worker processes, each fed one run at a time over its own pipe.

    A worker that dies (killed, ``os._exit``, a segfault in native code) loses
    only the run it was doing, which is reported as ``lost``; a new worker
    takes its place. ``timeout`` (s) stops a run that takes longer and
    reports it as ``timeout``. Unlike :class:`concurrent.futures.ProcessPoolExecutor`,
    one dead worker never breaks the pool.
    """

    def __init__(self, n: int, fn=None, *, start_method: str | None = None, timeout: float | None = None):
        import multiprocessing as mp

        self.n = max(int(n), 1)
        self.fn = fn or execute_run
        if start_method is None:
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        self.ctx = mp.get_context(start_method)
        if start_method == "forkserver":
            self.ctx.set_forkserver_preload(["scenarios.sweep", "scenarios.runner", "twin"])
        self.timeout = timeout
        self.started = 0

    def _start(self):
        parent, child = self.ctx.Pipe(duplex=True)
        proc = self.ctx.Process(target=_worker_main, args=(child, self.fn), daemon=True,
                                name=f"rig-sweep-worker-{self.started}")
        proc.start()
        child.close()
        self.started += 1
        return {"proc": proc, "conn": parent, "job": None, "t0": 0.0}

    def run(self, payloads, on_result) -> None:
        from multiprocessing.connection import wait

        todo = list(payloads)[::-1]
        workers = [self._start() for _ in range(min(self.n, len(todo)))]

        def feed(w):
            if todo:
                w["job"] = todo.pop()
                w["t0"] = time.monotonic()
                w["conn"].send(w["job"])
            else:
                w["job"] = None

        def replace(w):
            try:
                w["conn"].close()
            except OSError:
                pass
            if w["proc"].is_alive():
                w["proc"].kill()
            w["proc"].join(5)
            workers.remove(w)
            if todo:
                nw = self._start()
                workers.append(nw)
                feed(nw)

        try:
            for w in workers:
                feed(w)
            while any(w["job"] is not None for w in workers):
                busy = [w for w in workers if w["job"] is not None]
                waits = [w["conn"] for w in busy] + [w["proc"].sentinel for w in busy]
                tmo = None
                if self.timeout:
                    tmo = max(0.05, min(w["t0"] + self.timeout for w in busy) - time.monotonic())
                ready = set(wait(waits, timeout=tmo))
                for w in busy:
                    job = w["job"]
                    if w["conn"] in ready or (w["proc"].sentinel in ready and w["conn"].poll()):
                        try:
                            rec = w["conn"].recv()
                        except (EOFError, OSError):
                            w["proc"].join(2)
                            code = w["proc"].exitcode
                            on_result(_lost_record(job, "lost", f"worker process lost mid-run ({_exit_text(code)})"))
                            replace(w)
                            continue
                        on_result(rec)
                        feed(w)
                    elif w["proc"].sentinel in ready:
                        w["proc"].join(1)
                        code = w["proc"].exitcode
                        on_result(_lost_record(job, "lost", f"worker process lost mid-run ({_exit_text(code)})"))
                        replace(w)
                    elif self.timeout and time.monotonic() - w["t0"] > self.timeout:
                        on_result(_lost_record(job, "timeout", f"run took longer than {self.timeout:g} s; "
                                                              "its worker was stopped"))
                        replace(w)
        finally:
            for w in workers:
                try:
                    w["conn"].send(None)
                except (OSError, ValueError):
                    pass
            for w in workers:
                w["proc"].join(2)
                if w["proc"].is_alive():
                    w["proc"].kill()
                    w["proc"].join(2)
                try:
                    w["conn"].close()
                except OSError:
                    pass


def _exit_text(code) -> str:
    if code is None:
        return "no exit code"
    if code < 0:
        try:
            return f"killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


# ============================================================================ Dask
def _distributed():
    try:
        import distributed
    except ImportError as e:
        raise SweepError("--dask needs the Dask distributed package, an optional extra: "
                         "pip install 'arm-twin-rig[sweep]' (or: pip install distributed)") from e
    return distributed


def dask_client(address):
    """A :class:`distributed.Client` for ``address`` (``tcp://host:port``), a cluster object or a client."""
    distributed = _distributed()
    if hasattr(address, "scheduler_address") and not isinstance(address, distributed.Client):
        address = address.scheduler_address  # a LocalCluster or any deployed cluster object
    if isinstance(address, distributed.Client):
        return address, False
    try:
        return distributed.Client(address, timeout="10s"), True
    except (OSError, TimeoutError) as e:
        raise SweepError(f"--dask {address}: cannot reach a Dask scheduler there ({e}); start one with "
                         "`dask scheduler` and workers with `dask worker ADDRESS --nthreads 1`") from e


def run_dask(address, payloads, on_result) -> None:
    """Send every run to a Dask cluster and report each record as it comes back.

    Runs are submitted as worker threads free up (never more in flight than
    the cluster has threads), so a worker that dies holds only the run it was
    running. The scheduler retries that run on another worker up to its
    ``allowed-failures`` (default 3); after that it is reported as ``lost``
    with Dask's ``KilledWorker`` message. Nothing else is lost.
    """
    import uuid

    client, own = dask_client(address)
    from distributed import as_completed

    tag = uuid.uuid4().hex[:6]
    todo = list(payloads)[::-1]
    inflight: dict = {}
    ac = as_completed()
    checked = [0.0, 1]

    def slots() -> int:
        now = time.monotonic()
        if now - checked[0] > 2.0:  # the cluster may grow or shrink while we run
            checked[0] = now
            checked[1] = max(1, sum(client.nthreads().values()))
        return checked[1]

    def top_up():
        n = slots()
        while todo and len(inflight) < n:
            p = todo.pop()
            fut = client.submit(execute_run, p, key=f"rig-sweep-{p['run_id']}-{tag}", pure=False, retries=0)
            inflight[fut] = p
            ac.add(fut)

    try:
        top_up()
        for fut in ac:
            p = inflight.pop(fut)
            try:
                rec = fut.result()
            except Exception as e:  # noqa: BLE001 - KilledWorker, CancelledError, a worker-side failure
                kind = type(e).__name__
                status = "lost" if kind == "KilledWorker" else "error"
                text = str(e).split(". ")[0].rstrip(".")
                rec = _lost_record(p, status, f"{kind}: {text}" + (" (a worker process died each time)"
                                                                     if kind == "KilledWorker" else ""))
            fut.release()
            top_up()
            on_result(rec)
    except BaseException:
        client.cancel(list(inflight))
        raise
    finally:
        if own:
            client.close()


# ============================================================================ the sweep
@dataclass
class SweepResult:
    """What :func:`run_sweep` did: the table, the summary, the files, and the counts."""

    sweep: Sweep
    out: Path
    table: object  # pandas.DataFrame
    summary: dict
    table_path: Path
    plots: list
    ran: int
    skipped: int

    @property
    def counts(self) -> dict:
        return self.summary["counts"]


def default_out(sweep: Sweep) -> Path:
    return Path("sweeps") / sweep.name


def _write_json(path: Path, obj) -> None:
    atomic_write(path, json.dumps(obj, indent=1, default=str, allow_nan=True))


def load_done(out: Path) -> dict:
    """``run_id -> record`` of the runs already stored in a sweep folder."""
    done = {}
    d = Path(out) / "results"
    if d.is_dir():
        for p in d.glob("*.json"):
            try:
                rec = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue  # a half-written file from a crash: that run is simply done again
            if isinstance(rec, dict) and rec.get("run_id") == p.stem:
                done[p.stem] = rec
    return done


def run_sweep(sweep: Sweep | str | Path, *, out=None, workers: int | None = None, dask=None,
              progress: bool = True, plots: bool = True, retry_failed: bool = False, timeout: float | None = None,
              logs: str = "all", start_method: str | None = None, stream=None) -> SweepResult:
    """Run every run of ``sweep`` not already in ``out`` and write the table, summary and plots.

    ``workers``: local worker processes (default: the number of cores);
    ``dask``: a scheduler address (``tcp://host:port``), a ``distributed``
    cluster or client, instead of local workers. ``retry_failed`` runs again
    the runs that errored, were lost or timed out (not those that failed an
    expectation). ``logs``: keep ``all`` run logs, only those of ``failed``
    runs, or ``none`` (the metrics are in the table either way).
    """
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    if logs not in LOG_POLICIES:
        raise SweepError(f"logs: expected one of {list(LOG_POLICIES)}, got {logs!r}")
    if workers is not None and dask is not None:
        raise SweepError("give either local workers or a Dask cluster, not both")
    if dask is not None:
        _distributed()  # a missing optional extra fails before anything is written
    out = Path(out) if out is not None else default_out(sweep)
    out = out.resolve()
    (out / "results").mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    (out / "sweep.toml").write_text(sweep.text, encoding="utf-8")
    _write_json(out / "plan.json", {"sweep": sweep.name, "file": str(sweep.path), "base": str(sweep.base_path),
                                    "backend": sweep.backend, "seed": sweep.seed,
                                    "runs": [{"run": r.index, "run_id": r.run_id, "seed": r.seed,
                                              "params": r.params} for r in sweep.runs]})
    done = load_done(out)
    wanted = {r.run_id for r in sweep.runs}
    redo = ("error", "lost", "timeout") if retry_failed else ()
    todo = [r for r in sweep.runs if r.run_id not in done or done[r.run_id].get("status") in redo]
    skipped = len(sweep.runs) - len(todo)
    records = {k: v for k, v in done.items() if k in wanted}
    stream = stream if stream is not None else sys.stderr
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    where = f"Dask cluster {getattr(dask, 'scheduler_address', None) or dask}" if dask is not None \
        else f"{min(n_workers, max(len(todo), 1))} local worker process(es)"
    if progress:
        stream.write(f"sweep {sweep.name}: {len(sweep.runs)} runs on {sweep.backend}, {skipped} already done in "
                     f"{out}, {len(todo)} to run on {where}\n")
    bar = None
    if progress and todo:
        from ..progress import Progress

        bar = Progress(len(todo), f"sweep {sweep.name}", unit="runs", stream=stream)
    finished = [0]
    abort: list = []

    def on_result(rec):
        rec = dict(rec)
        records[rec["run_id"]] = rec
        _write_json(out / "results" / f"{rec['run_id']}.json", rec)
        finished[0] += 1
        if bar is not None:
            bar.update(finished[0])
        if rec.get("error_kind") == "expect" and not abort:
            abort.append(rec)
            raise _AbortSweep()

    payloads = [r.payload(sweep, out, logs) for r in todo]
    t0 = time.monotonic()
    try:
        if payloads:
            if dask is not None:
                run_dask(dask, payloads, on_result)
            else:
                LocalPool(n_workers, start_method=start_method, timeout=timeout).run(payloads, on_result)
    except _AbortSweep:
        rec = abort[0]
        metric = re.search(r"\[expect\] (\S+):", rec["error"] or "")
        raise SweepFileError(sweep.path, f"expect.{metric.group(1) if metric else ''}",
                             f"runs on {sweep.backend}: {rec['error'].split(': ', 2)[-1]}") from None
    finally:
        if bar is not None:
            bar.close()
        table = results_table(sweep, records)
        table_path = write_table(table, out)
    elapsed = time.monotonic() - t0
    summary = summarise(sweep, table, out=out, ran=len(todo), skipped=skipped, elapsed=elapsed,
                        executor=where)
    made = []
    if plots and len(table):
        try:
            made = make_plots(sweep, table, out)
        except Exception as e:  # noqa: BLE001 - a plot must never cost the table and the summary
            summary["plot_error"] = f"{type(e).__name__}: {e}"
            stream.write(f"sweep {sweep.name}: the plots failed ({summary['plot_error']}); the table is complete\n")
    summary["plots"] = [str(p.relative_to(out)) for p in made]
    summary["table"] = table_path.name
    _write_json(out / "summary.json", summary)
    return SweepResult(sweep=sweep, out=out, table=table, summary=summary, table_path=table_path, plots=made,
                       ran=len(todo), skipped=skipped)


class _AbortSweep(Exception):
    pass


# ============================================================================ results
def _cell(v):
    if isinstance(v, (list, dict, tuple)):
        return _canon(v)
    return v


def results_table(sweep: Sweep, records: dict):
    """One row per run done (in the sweep's order): run, parameters, status, every metric."""
    import pandas as pd

    rows = []
    metric_names: list[str] = []
    seen = set()
    reserved = set(RUN_COLUMNS) | set(sweep.param_keys)
    for r in sweep.runs:
        rec = records.get(r.run_id)
        if rec is None:
            continue
        row = {"run": r.index, "run_id": r.run_id}
        for k in sweep.param_keys:
            row[k] = _cell(r.params[k])
        row.update({"seed": r.seed, "status": rec.get("status"), "passed": bool(rec.get("passed")),
                    "failed": rec.get("failed") or "", "skipped": rec.get("skipped") or "",
                    "fault": rec.get("fault") or "",
                    "error": rec.get("error") or "", "log": rec.get("log") or "",
                    "wall_time_s": rec.get("wall_time_s")})
        for k, v in (rec.get("metrics") or {}).items():
            col = f"metric.{k}" if k in reserved else k
            row[col] = v
            if col not in seen:
                seen.add(col)
                metric_names.append(col)
        rows.append(row)
    cols = ["run", "run_id", *sweep.param_keys, "seed", "status", "passed", "failed", "skipped", "fault", "error",
            "log", "wall_time_s", *sorted(metric_names)]
    df = pd.DataFrame(rows, columns=cols)
    for c in sorted(metric_names):
        vals = [v for v in df[c] if v is not None and not (isinstance(v, float) and math.isnan(v))]
        if vals and all(isinstance(v, bool) for v in vals):
            df[c] = df[c].astype("boolean")
        elif vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    df["wall_time_s"] = pd.to_numeric(df["wall_time_s"], errors="coerce").astype(float)
    return df.reset_index(drop=True)


def write_table(df, out: Path) -> Path:
    """``results.parquet`` when pyarrow is installed, else ``results.csv``; returns the path written."""
    out = Path(out)
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        path = out / "results.csv"
        df.to_csv(path, index=False)
        (out / "results.parquet").unlink(missing_ok=True)
        return path
    path = out / "results.parquet"
    atomic_write(path, None, write=lambda tmp: df.to_parquet(tmp, index=False))
    (out / "results.csv").unlink(missing_ok=True)
    return path


def read_results(out) -> "object":
    """The result table of a sweep folder (Parquet or CSV), as a pandas DataFrame."""
    import pandas as pd

    out = Path(out)
    if (out / "results.parquet").exists():
        return pd.read_parquet(out / "results.parquet")
    if (out / "results.csv").exists():
        return pd.read_csv(out / "results.csv", keep_default_na=False, na_values=[""])
    raise SweepError(f"{out}: no results.parquet or results.csv; is this a sweep folder?")


def comparable(df):
    """The table without the columns that depend on timing (for comparing two executions)."""
    return df.drop(columns=[c for c in NONDETERMINISTIC_COLUMNS if c in df.columns]).reset_index(drop=True)


# ============================================================================ boundary and summary
def _known(df):
    return df[df["status"].isin(["passed", "failed"])]


def _numeric_axes(sweep: Sweep) -> list[str]:
    return [a.key for a in sweep.axes if a.numeric and a.target != FAULT_KEY]


def boundary(df, axis: str, others: list[str], direction: int = 1) -> list[dict]:
    """For each combination of ``others``, where passing starts along ``axis``.

    ``direction`` +1: larger values should pass (a torque limit); -1: smaller
    values should pass (a block mass). Each group gives ``passes_from`` (the
    weakest value from which every stronger value passes), ``fails_at`` (the
    strongest failing value), ``monotonic`` (every failure is weaker than every
    pass) and the counts. Runs that errored or were lost are left out.
    """
    known = _known(df)
    out = []
    groups = known.groupby(others, sort=True, dropna=False) if others else [((), known)]
    for key, g in groups:
        key = key if isinstance(key, tuple) else (key,)
        s = g[axis].astype(float) * direction
        order = np.argsort(s.to_numpy(), kind="stable")
        vals = s.to_numpy()[order]
        ok = g["passed"].to_numpy(bool)[order]
        passes_from = None
        for i in range(len(vals) - 1, -1, -1):  # walk down from the strongest while everything passes
            if not ok[i]:
                break
            passes_from = vals[i]
        fails = vals[~ok]
        passes = vals[ok]
        mono = not (len(fails) and len(passes)) or fails.max() < passes.min()
        out.append({"where": {k: _plain(v) for k, v in zip(others, key)},
                    "passes_from": None if passes_from is None else float(passes_from * direction),
                    "fails_at": None if not len(fails) else float(fails.max() * direction),
                    "monotonic": bool(mono), "runs": int(len(vals)), "passed": int(ok.sum())})
    return out


def monotonic_violations(df, axes: list[tuple[str, int]], others: list[str] = ()) -> list[dict]:
    """Pairs of runs where the weaker one passes and the stronger one fails.

    ``axes``: ``(column, direction)``; run i is weaker than run j when it is no
    stronger in every one of them (``direction`` -1: a larger value is weaker)
    and equal in every column of ``others``.
    """
    known = _known(df).reset_index(drop=True)
    if not len(known):
        return []
    names = [a for a, _ in axes]
    rest = [c for c in others if c not in names]
    X = np.column_stack([known[a].astype(float).to_numpy() * d for a, d in axes])
    ok = known["passed"].to_numpy(bool)
    same = np.ones((len(known), len(known)), bool)
    for c in rest:
        v = known[c].astype(str).to_numpy()
        same &= v[:, None] == v[None, :]
    weaker = np.all(X[:, None, :] <= X[None, :, :], axis=2) & same  # weaker[i, j]: i no stronger than j
    bad = np.argwhere(weaker & ok[:, None] & ~ok[None, :])
    return [{"weaker_passes": int(known.loc[i, "run"]), "stronger_fails": int(known.loc[j, "run"]),
             "weaker": {a: _plain(known.loc[i, a]) for a in names},
             "stronger": {a: _plain(known.loc[j, a]) for a in names}} for i, j in bad[:50]]


def summarise(sweep: Sweep, df, *, out: Path | None = None, ran: int = 0, skipped: int = 0,
              elapsed: float = 0.0, executor: str = "") -> dict:
    counts = {s: int((df["status"] == s).sum()) for s in STATUSES} if len(df) else {s: 0 for s in STATUSES}
    counts["runs"] = len(sweep.runs)
    counts["done"] = int(len(df))
    exps = [str(e) for e in sweep.expectations()]
    summ = {"sweep": sweep.name, "file": str(sweep.path), "base": sweep.base, "backend": sweep.backend,
            "seed": sweep.seed, "axes": {a.key: {"section": a.section, "target": a.target,
                                                  **({"values": list(a.values)} if a.section == "grid"
                                                     else {"dist": a.dist})} for a in sweep.axes},
            "n_random": sweep.n_random, "expect": exps, "counts": counts, "ran_now": ran,
            "skipped_done": skipped, "elapsed_s": elapsed, "executor": executor,
            "not_measured": sorted({x for v in (df["skipped"] if len(df) else []) for x in str(v).split("; ") if x})}
    mono = sweep.report.get("monotonic")
    if mono and len(df):
        rest = [k for k in sweep.param_keys if sweep.axis(k).target != FAULT_KEY]
        along = []
        for axis, direction in mono:
            others = [k for k in rest if k != axis]
            along.append({"axis": axis, "direction": "increasing" if direction > 0 else "decreasing",
                          "groups": boundary(df, axis, others, direction)})
        viol = monotonic_violations(df, mono, [k for k in rest if k not in {a for a, _ in mono}])
        summ["boundary"] = {**along[0], "passes_when": exps, "monotonic_axes": [a for a, _ in mono],
                            "monotonic": not viol and all(g["monotonic"] for b in along for g in b["groups"]),
                            "violations": viol, "along": along}
    return summ


def summary_text(result: SweepResult) -> str:
    s = result.summary
    c = s["counts"]
    lines = [f"sweep {s['sweep']}: {c['runs']} runs on {s['backend']} ({result.ran} run now, {result.skipped} "
             f"already done): {c['passed']} passed, {c['failed']} failed, {c['error']} errors, {c['lost']} lost"
             + (f", {c['timeout']} timed out" if c["timeout"] else "")
             + (f"  [{s['elapsed_s']:.1f} s on {s['executor']}]" if result.ran else "")]
    if s["expect"]:
        lines.append(f"a run passes when: {', '.join(s['expect'])}")
    if s.get("not_measured"):
        lines.append(f"not measured on {s['backend']} (skipped): {', '.join(s['not_measured'])}")
    b = s.get("boundary")
    if b:
        for a in b.get("along", [b]):
            rel = ">=" if a["direction"] == "increasing" else "<="
            lines.append(f"pass/fail boundary along {a['axis']}:")
            for g in a["groups"]:
                where = ", ".join(f"{k} = {_fmt(v)}" for k, v in g["where"].items()) or "all runs"
                if g["passes_from"] is None:
                    what = "fails everywhere in the range"
                elif g["fails_at"] is None:
                    what = "passes everywhere in the range"
                else:
                    what = f"passes at {rel} {_fmt(g['passes_from'])}, fails at {_fmt(g['fails_at'])}"
                    what += "" if g["monotonic"] else "  (NOT monotonic)"
                lines.append(f"  {where}: {what}  ({g['passed']}/{g['runs']} pass)")
        if b["monotonic"]:
            lines.append(f"monotonic: yes, in {', '.join(b['monotonic_axes'])} (a weaker setting never passes "
                         "where a stronger one fails)")
        else:
            v = b["violations"][:3]
            lines.append(f"monotonic: NO ({len(b['violations'])} violation(s)), e.g. " +
                         "; ".join(f"run {x['weaker_passes']} {x['weaker']} passes but run {x['stronger_fails']} "
                                   f"{x['stronger']} fails" for x in v))
    errs = result.table[result.table["status"].isin(["error", "lost", "timeout"])] if len(result.table) else []
    for _, r in list(errs.iterrows())[:5] if len(errs) else []:
        lines.append(f"  run {r['run']} ({r['status']}): {r['error']}")
    lines.append(f"table: {result.table_path}")
    lines.append(f"summary: {result.out / 'summary.json'}")
    if result.plots:
        lines.append("plots: " + ", ".join(str(p) for p in result.plots))
    return "\n".join(lines)


# ============================================================================ plots
def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _threshold(sweep: Sweep, metric: str):
    for e in sweep.expectations():
        if e.metric == metric and not isinstance(e.value, bool):
            return e
    return None


def _plot_metrics(sweep: Sweep, df) -> list[str]:
    """The metrics to draw: the [report] ones this table has, else the first numeric [expect] metric."""
    ms = [m for m in sweep.report.get("metric", []) if m in df.columns]
    if ms:
        return ms
    for e in sweep.expectations():
        if e.metric in df.columns and not isinstance(e.value, bool):
            return [e.metric]
    return []


def _label(key: str) -> str:
    m = re.match(r"profile\.joint(\d)\.tau_max$|profile\.servo\.tau_max\[(\d)\]$", key)
    if m:
        return f"joint {m.group(1) or m.group(2)} torque limit tau_max (N m)  [{key}]"
    return key


def make_plots(sweep: Sweep, df, out: Path) -> list[Path]:
    """The heatmap over two axes and the metric-vs-axis plot the sweep's [report] asks for (or defaults)."""
    made = []
    metrics = _plot_metrics(sweep, df)
    numeric = _numeric_axes(sweep)
    multi = [a for a in numeric if sweep.axis(a).section == "random" or len(sweep.axis(a).values) > 1]
    hm = sweep.report.get("heatmap") or (multi[:2] if len(multi) >= 2 else None)
    line = sweep.report.get("line") or (multi[0] if multi else None)
    if hm and metrics:
        made.append(plot_heatmap(sweep, df, hm[0], hm[1], metrics[0], out / "heatmap.png"))
    if line:
        for m in metrics:
            made.append(plot_metric_vs_axis(sweep, df, line, m, out / f"{m}_vs_{_slug(line)}.png"))
    return made


def _slug(key: str) -> str:
    return re.sub(r"[^\w.-]+", "_", key).strip("_")


def plot_heatmap(sweep: Sweep, df, x: str, y: str, metric: str, path: Path) -> Path:
    """``metric`` over axes ``x`` and ``y``, each cell marked PASS/FAIL, the pass/fail boundary drawn.

    Grid axes give a cell per combination (the mean metric and the share of
    passing runs over any other axes); random axes give a scatter plot.
    """
    plt = _plt()
    from matplotlib.patches import Patch

    ax_x, ax_y = sweep.axis(x), sweep.axis(y)
    fig, ax = plt.subplots(figsize=(8.6, 6.2))
    exp = _threshold(sweep, metric)
    cond = ", ".join(str(e) for e in sweep.expectations()) or "no [expect]"
    if ax_x.section == "grid" and ax_y.section == "grid":
        xs, ys = sorted(set(ax_x.values)), sorted(set(ax_y.values))
        M = np.full((len(ys), len(xs)), np.nan)
        P = np.full((len(ys), len(xs)), np.nan)
        N = np.zeros((len(ys), len(xs)), int)
        E = np.zeros((len(ys), len(xs)), int)
        for (vx, vy), g in df.groupby([x, y]):
            i, j = ys.index(vy), xs.index(vx)
            k = g[g["status"].isin(["passed", "failed"])]
            N[i, j] = len(k)
            E[i, j] = len(g) - len(k)
            if len(k):
                vals = pd_numeric(k[metric])
                M[i, j] = np.nanmean(vals) if np.isfinite(vals).any() else np.nan
                P[i, j] = k["passed"].astype(bool).mean()
        im = ax.imshow(M, origin="lower", cmap="viridis", aspect="auto")
        cb = fig.colorbar(im, ax=ax)
        cb.set_label(metric + (" (mean)" if N.max() > 1 else ""))
        finite = M[np.isfinite(M)]
        mid = (finite.min() + finite.max()) / 2 if finite.size else 0
        for i in range(len(ys)):
            for j in range(len(xs)):
                if N[i, j] == 0:
                    txt, col = ("ERR" if E[i, j] else "—"), "#888888"
                    ax.add_patch(plt.Rectangle((j - .5, i - .5), 1, 1, color="#dddddd", zorder=1))
                else:
                    ok = P[i, j]
                    mark = "PASS" if ok == 1 else "FAIL" if ok == 0 else f"{ok * 100:.0f}% pass"
                    txt = f"{mark}\n{_fmt(M[i, j]) if np.isfinite(M[i, j]) else ''}"
                    col = "black" if np.isfinite(M[i, j]) and M[i, j] > mid else "white"
                ax.text(j, i, txt, ha="center", va="center", fontsize=8, color=col, zorder=3,
                        fontweight="bold" if txt.startswith("FAIL") else "normal")
        # the boundary: a thick line between a passing cell and a failing neighbour
        passed = P >= 0.5
        has = N > 0
        for i in range(len(ys)):
            for j in range(len(xs)):
                if j + 1 < len(xs) and has[i, j] and has[i, j + 1] and passed[i, j] != passed[i, j + 1]:
                    ax.plot([j + .5, j + .5], [i - .5, i + .5], color="#ff3030", lw=3, zorder=4)
                if i + 1 < len(ys) and has[i, j] and has[i + 1, j] and passed[i, j] != passed[i + 1, j]:
                    ax.plot([j - .5, j + .5], [i + .5, i + .5], color="#ff3030", lw=3, zorder=4)
        ax.set_xticks(range(len(xs)), [_fmt(v) for v in xs])
        ax.set_yticks(range(len(ys)), [_fmt(v) for v in ys])
        ax.legend(handles=[Patch(color="#ff3030", label="pass/fail boundary")], loc="upper left",
                  bbox_to_anchor=(0, -0.13), fontsize=8, frameon=False)
    else:
        k = df[df["status"].isin(["passed", "failed"])]
        ok = k["passed"].astype(bool).to_numpy()
        vals = pd_numeric(k[metric])
        sc = ax.scatter(k[x][ok], k[y][ok], c=vals[ok], cmap="viridis", marker="o", s=45, label="pass",
                        vmin=np.nanmin(vals) if len(vals) else None, vmax=np.nanmax(vals) if len(vals) else None)
        ax.scatter(k[x][~ok], k[y][~ok], c=vals[~ok], cmap="viridis", marker="X", s=70, edgecolors="#ff3030",
                   linewidths=1.2, label="fail", vmin=sc.get_clim()[0], vmax=sc.get_clim()[1])
        fig.colorbar(sc, ax=ax).set_label(metric)
        ax.legend(loc="best", fontsize=8)
    ax.set_xlabel(_label(x))
    ax.set_ylabel(_label(y))
    title = f"{sweep.name}: {metric} over {len(df)} runs on {sweep.backend}"
    ax.set_title(f"{title}\npass = {cond}" + (f"; threshold {exp}" if exp and exp.metric != metric else ""),
                 fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def pd_numeric(s) -> np.ndarray:
    import pandas as pd

    return pd.to_numeric(s.astype(object).where(s.notna(), np.nan), errors="coerce").to_numpy(float)


def plot_metric_vs_axis(sweep: Sweep, df, x: str, metric: str, path: Path) -> Path:
    """``metric`` against one axis, one line per combination of the other axes, the threshold drawn."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8.6, 5.4))
    k = df[df["status"].isin(["passed", "failed"])].copy()
    others = [a for a in sweep.param_keys if a != x and sweep.axis(a).target != FAULT_KEY]
    grid_others = [a for a in others if sweep.axis(a).section == "grid"]
    random_present = any(sweep.axis(a).section == "random" for a in others)
    groups = list(k.groupby(grid_others, sort=True)) if grid_others else [((), k)]
    cmap = plt.get_cmap("viridis" if len(groups) > 10 else "tab10")
    for gi, (key, g) in enumerate(groups):
        key = key if isinstance(key, tuple) else (key,)
        color = cmap(gi / max(len(groups) - 1, 1)) if len(groups) > 10 else cmap(gi % 10)
        g = g.sort_values(x)
        xs = g[x].astype(float).to_numpy()
        ys = pd_numeric(g[metric])
        ok = g["passed"].astype(bool).to_numpy()
        label = ", ".join(f"{_short(a)} = {_fmt(v)}" for a, v in zip(grid_others, key)) or metric
        if random_present:
            ax.scatter(xs, ys, color=color, s=14, alpha=0.6, label=label if len(groups) <= 10 else None)
        else:
            ax.plot(xs, ys, "-", color=color, lw=1.4, label=label if len(groups) <= 10 else None)
        ax.scatter(xs[ok], ys[ok], color=color, marker="o", s=36, zorder=3)
        ax.scatter(xs[~ok], ys[~ok], color="#d1001f", marker="x", s=46, zorder=4)
    exp = _threshold(sweep, metric)
    if exp is not None:
        for i, v in enumerate(exp.value if isinstance(exp.value, tuple) else (exp.value,)):
            ax.axhline(float(v), color="#d1001f", ls="--", lw=1.5, label=None if i else f"threshold: pass if {exp}")
    ally = pd_numeric(k[metric]) if len(k) else np.array([])
    ally = ally[np.isfinite(ally)]
    if ally.size and ally.min() >= 0:
        ref = max([abs(float(v)) for v in (exp.value if exp is not None and isinstance(exp.value, tuple)
                                            else (exp.value,) if exp is not None else ())] + [1.0])
        if ally.max() > 30 * ref:  # a few huge values would flatten the threshold region
            ax.set_yscale("symlog", linthresh=ref)
    ax.scatter([], [], color="gray", marker="o", label="run passed")
    ax.scatter([], [], color="#d1001f", marker="x", label="run failed")
    ax.set_xlabel(_label(x))
    ax.set_ylabel(metric)
    cond = ", ".join(str(e) for e in sweep.expectations()) or "no [expect]"
    ax.set_title(f"{sweep.name}: {metric} against {_short(x)}\npass = {cond}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _short(key: str) -> str:
    m = re.match(r"profile\.joint(\d)\.(\w+)$|profile\.servo\.(\w+)\[(\d)\]$", key)
    if m:
        return f"joint{m.group(1)} {m.group(2)}" if m.group(1) else f"joint{m.group(4)} {m.group(3)}"
    return key


__all__ = ["Axis", "Sweep", "SweepRun", "SweepResult", "SweepError", "SweepFileError", "InjectedFault",
           "LocalPool", "load_sweep", "run_sweep", "execute_run", "run_dask", "dask_client", "results_table",
           "read_results", "write_table", "comparable", "boundary", "monotonic_violations", "summarise",
           "summary_text", "make_plots", "plot_heatmap", "plot_metric_vs_axis", "load_done", "run_seed",
           "sweep_library", "sweep_library_dir", "FAULTS", "RUN_COLUMNS"]
