"""Reading a sweep file: its keys, the axes ([grid] values, [random] distributions), [report] and [expect]."""
from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np

from ..errors import ExpectationError, ScenarioFileError
from .expand import _expand
from .spec import (ACCURACY_KEY, AXIS_SECTIONS, DISTS, FAULT_KEY, FAULTS, GRID_RANGE_KEYS, REPORT_KEYS,
                   SWEEP_BACKENDS, SWEEP_KEYS, Axis, Sweep, SweepError, SweepFileError, _File, sweep_library,
                   sweep_library_dir)

#: Sizes a sweep may ask for, checked before anything is expanded: values on one grid axis, runs in
#: all (refused above), and runs that need the user's yes (``rig sweep --yes``).
MAX_AXIS_VALUES = 100_000
MAX_SWEEP_RUNS = 100_000
CONFIRM_RUNS = 10_000
_KEY = re.compile(r"^(?P<path>[A-Za-z_][\w-]*(?:\.[A-Za-z_][\w-]*)*)(?:\[(?P<idx>[^\]]*)\])?$")
_JOINT = re.compile(r"^joint(\d+)$")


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
            if n > MAX_AXIS_VALUES:
                raise f.error("grid", key, f"num: {n} values; at most {MAX_AXIS_VALUES} on one axis")
            vals = np.linspace(a, b, n)
        else:
            s = spec["step"]
            if not _is_num(s) or s <= 0:
                raise f.error("grid", key, f"step: expected a positive number, got {s!r}")
            if b < a:
                raise f.error("grid", key, f"stop {b} is below start {a}; a range counts upwards")
            count = (b - a) / s + 1
            if not count <= MAX_AXIS_VALUES:
                raise f.error("grid", key, f"step: {count:.4g} values; at most {MAX_AXIS_VALUES} on one axis")
            n = int(math.floor((b - a) / s + 1e-9)) + 1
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


def load_sweep(path, *, backend: str | None = None, accuracy: str | None = None, confirmed: bool = True,
               progress=None) -> Sweep:
    """Read and validate a sweep file, expand every run and build each run's scenario once.

    ``backend`` and ``accuracy`` (the twin's, ``full`` or ``fast``: ``rig sweep --accuracy``) override the
    file's; an accuracy, from either, is set in every run's ``[timing]``. Raises :class:`SweepFileError` naming
    the sweep file, the line and the key of anything wrong, before any run.
    The number of runs is bounded before anything is expanded: more than
    :data:`MAX_SWEEP_RUNS` is refused, more than :data:`CONFIRM_RUNS` needs
    ``confirmed``. ``progress(done, total)`` is called as runs are built.
    """
    from ..schema import parse_expectations

    path = _find_file(Path(path))
    f = _File(path)
    data = f.data
    for k in data:
        if k not in SWEEP_KEYS:
            raise f.error(None, k, f"unknown key; expected one of {list(SWEEP_KEYS)}")
    head = _header(f, data, path, backend, accuracy)
    for sec in ("grid", "random", "expect", "report"):
        if sec in data and not isinstance(data[sec], dict):
            raise f.error(None, sec, f"expected a table [{sec}], got {data[sec]!r}")
    axes, n_random = _axes(f, data)
    expect = None
    if "expect" in data:
        expect = dict(data["expect"])
        parse_expectations(expect, lambda k, m: f.error(None, k, m))
    report = _report(f, data.get("report", {}), axes)

    sweep = Sweep(path=path.resolve(), **head, axes=axes, n_random=n_random, expect=expect, report=report,
                  text=f.text)
    _check_accuracy_axis(sweep, f)
    if sweep.accuracy == "fast":  # known before the runs are built; a fast base is known from the first run
        _check_no_step_axis(sweep, f)
    _check_count(f, axes, n_random, confirmed)
    sweep.runs = _expand(sweep, f, progress)
    first = _check_metrics(sweep, f)
    if sweep.backend == "twin":
        varied = any(a.target == ACCURACY_KEY for a in axes)
        sweep.mode = "per run" if varied else sweep.accuracy or (first.accuracy if first is not None else None)
    if sweep.mode == "fast" and sweep.accuracy is None:
        _check_no_step_axis(sweep, f)
    return sweep


def _check_no_step_axis(sweep: Sweep, f: _File) -> None:
    """Refuse an axis on the physics step of a sweep in the fast mode, which sets the step itself: the axis's
    values would make the same run under other names (and other run ids)."""
    from twin.accuracy import FAST_PHYSICS_STEP

    for a in sweep.axes:
        if a.target == "timing.physics_step":
            by = "the base scenario's [timing] accuracy" if sweep.accuracy is None else sweep.accuracy_by
            raise f.error(a.section, a.key, f"every run is in the twin's fast mode ({by}), which sets the physics "
                                            f"step itself ({FAST_PHYSICS_STEP * 1000:g} ms; 1 ms for the ideal "
                                            "control): each value would make the same run; drop the axis, or "
                                            "sweep at full accuracy (--accuracy full)")


def _check_accuracy_axis(sweep: Sweep, f: _File) -> None:
    """Refuse an axis on the accuracy that the sweep sets for every run (which of the two would a run have?)."""
    if sweep.accuracy is None:
        return
    for a in sweep.axes:
        if a.target == ACCURACY_KEY:
            raise f.error(a.section, a.key, f"sweeps the twin's accuracy, which {sweep.accuracy_by} sets for "
                                            f"every run ({sweep.accuracy!r}): drop one of them")


def count_runs(axes: list[Axis], n_random: int) -> int:
    """How many runs the axes make: the grid's product times the random draws."""
    return math.prod(len(a.values) for a in axes if a.section == "grid") * max(n_random, 1)


def _check_count(f: _File, axes: list[Axis], n_random: int, confirmed: bool) -> None:
    n = count_runs(axes, n_random)
    key = ("grid", axes[0].key) if axes[0].section == "grid" else ("random", "n")
    if n > MAX_SWEEP_RUNS:
        raise f.error(*key, f"the sweep makes {n} runs; at most {MAX_SWEEP_RUNS}: split it or use fewer values")
    if n > CONFIRM_RUNS and not confirmed:
        raise f.error(*key, f"the sweep makes {n} runs, more than {CONFIRM_RUNS}: pass --yes to go ahead "
                            "(--dry-run shows the axes)")


def _find_file(path: Path) -> Path:
    """``path``, or the shipped sweep of that name."""
    if path.is_file():
        return path
    lib = sweep_library_dir() / (path.name if path.suffix == ".toml" else f"{path.name}.toml")
    if "/" not in str(path) and lib.is_file():
        return lib
    names = ", ".join(sweep_library()) or "none"
    if path.is_dir():
        raise SweepFileError(path, "", f"is a folder, not a sweep file: give a sweep's .toml file or the name of a "
                                       f"shipped sweep (shipped: {names})")
    raise SweepFileError(path, "", f"no such sweep file, and no shipped sweep of that name (shipped: {names})")


def _header(f: _File, data: dict, path: Path, backend: str | None, accuracy: str | None = None) -> dict:
    """The sweep's name, description, base scenario, seed, backend and accuracy (``backend`` and ``accuracy``
    override the file's)."""
    from twin.accuracy import ACCURACY

    from ..schema import find_scenario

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
    except ScenarioFileError as e:
        raise f.error(None, "base", f"{base!r}: {e.message}") from e
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise f.error(None, "seed", f"expected a whole number >= 0, got {seed!r}")
    be = backend or data.get("backend", "twin")
    if be not in SWEEP_BACKENDS:
        raise f.error(None, "backend", f"expected one of {list(SWEEP_BACKENDS)}, got {be!r}")
    acc = data.get("accuracy")
    if acc is not None and acc not in ACCURACY:  # checked whether or not --accuracy overrides it
        raise f.error(None, "accuracy", f"expected one of {list(ACCURACY)} (the twin's accuracy for every "
                                        f"run; docs/twin.md, Fast mode), got {acc!r}")
    source = "accuracy"
    if accuracy is not None:
        if accuracy not in ACCURACY:
            raise SweepError(f"--accuracy: expected one of {list(ACCURACY)}, got {accuracy!r}")
        if be != "twin":  # as rig run --accuracy: the flag asks for the twin's physics
            by = f"--backend {be}" if backend else f"the backend key of {path}"
            raise SweepError(f"--accuracy sets the twin's physics, and this sweep runs on the {be} backend ({by}): "
                             "drop --accuracy, or run --backend twin")
        acc, source = accuracy, "--accuracy"
    elif be != "twin":  # a scenario's [timing] accuracy is the twin's alike: another backend has no physics step
        acc = None
    return {"name": name, "description": desc, "base": base, "base_path": base_path, "seed": seed, "backend": be,
            "accuracy": acc, "accuracy_source": source}


def _axes(f: _File, data: dict) -> tuple[list[Axis], int]:
    """The [grid] and [random] axes, in file order, and the number of random draws."""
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
        if n > MAX_SWEEP_RUNS:
            raise f.error("random", "n", f"{n} draws; at most {MAX_SWEEP_RUNS}")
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
    return axes, n_random


def _check_metrics(sweep: Sweep, f: _File):
    """Refuse an [expect] metric that no backend measures (a typo would otherwise be skipped in every run); the
    first run's scenario (None: no runs)."""
    from ..metrics import check_expectations as check
    from ..schema import parse_expectations, load_scenario

    if not sweep.runs:
        return None
    scn = load_scenario(sweep.base_path, overrides=sweep.runs[0].overrides)
    if scn.backend["gui"]:  # every worker would open a window (and, with no display, every run fail)
        raise f.error(None, "base", f"{sweep.base!r} sets backend.gui = true: a sweep's runs are headless, in "
                                    "worker processes; sweep a scenario that sets gui = false (the default)")
    if sweep.expect is not None:
        scn.expect = parse_expectations(sweep.expect, lambda k, m: f.error(None, k, m))
    try:
        check(scn)
    except ExpectationError as e:
        if sweep.expect is not None:
            raise f.error(None, f"expect.{e.metric}", f"{e.reason}; known metrics: {', '.join(e.known)}") from e
        raise f.error(None, "base", f"the base scenario's [expect]: {e}") from e
    import difflib

    from ..metrics import known_metrics

    known = known_metrics(len(scn.task.picks)) | {"wall_time_s", "cpu_time_s", "failed", "skipped"}
    for m in sweep.report.get("metric", []):  # a typo here drew no plot and said nothing
        if m not in known:
            close = difflib.get_close_matches(m, known, n=3)
            raise f.error("report", "metric", f"{m!r} is not a metric of this sweep's runs"
                          + (f"; did you mean {', '.join(close)}?" if close else f"; known: {', '.join(sorted(known))}"))
    return scn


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
