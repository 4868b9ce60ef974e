"""Expanding a sweep into its runs: the random draws, each run's overrides, seed and id, its scenario built once."""
from __future__ import annotations

import copy
import itertools
import math
import zlib

import numpy as np

from ..errors import ScenarioError, ScenarioFileError
from .spec import (ACCURACY_KEY, FAULT_KEY, Axis, Sweep, SweepError, SweepFileError, SweepRun, _canon, _digest, _File,
                   run_seed)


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


def _set(d: dict, path: tuple, value) -> None:
    for k in path[:-1]:
        nxt = d.get(k)
        if not isinstance(nxt, dict):
            nxt = d[k] = {}
        d = nxt
    d[path[-1]] = copy.deepcopy(value)


def _expand(sweep: Sweep, f: _File, progress=None) -> list[SweepRun]:
    """Every run of the sweep, its scenario built and checked; ``progress(done, total)`` as they are."""
    grid = [a for a in sweep.axes if a.section == "grid"]
    rnd = [a for a in sweep.axes if a.section == "random"]
    draws = {a.key: _draw(a, sweep.seed, sweep.n_random) for a in rnd}
    combos = list(itertools.product(*(a.values for a in grid))) if grid else [()]
    runs = []
    cache: dict = {}
    # the sweep's accuracy is set only where it changes the base: the same scenario keeps its run id (and its
    # finished run)
    accuracy = sweep.accuracy if sweep.accuracy is not None and sweep.accuracy != _base_accuracy(sweep, f) else None
    for combo in combos:
        for d in range(max(sweep.n_random, 1)):
            params = {a.key: v for a, v in zip(grid, combo)}
            for a in rnd:
                params[a.key] = draws[a.key][d]
            params = {a.key: params[a.key] for a in sweep.axes}  # file order
            runs.append(_build_run(sweep, f, len(runs), params, cache, accuracy))
            if progress is not None:
                progress(len(runs), len(combos) * max(sweep.n_random, 1))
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


#: An error's key -> the other keys whose axis may be what made it: a control period that is no whole number of
#: physics steps (the fast mode's, or the stated step's) is refused at the accuracy or at the step.
RELATED = {ACCURACY_KEY: ("timing.control_period",), "timing.physics_step": ("timing.control_period",)}


def _accuracy_error(f: _File, sweep: Sweep, run_params: dict, e: ScenarioError) -> SweepError:
    """The sweep's accuracy made the run with ``run_params`` invalid (the run is valid without it): the error at
    the sweep file's ``accuracy``, or at ``--accuracy``, which is no key of the file."""
    msg = e.message if isinstance(e, ScenarioFileError) else str(e)
    what = f"{sweep.accuracy!r} makes the run with {run_params} an invalid {sweep.base} scenario: {msg}"
    if sweep.accuracy_source == "--accuracy":
        return SweepError(f"{f.path}: --accuracy {what}")
    return f.error(None, "accuracy", what)


def _axis_error(f: _File, sweep: Sweep, run_params: dict, e: ScenarioError) -> SweepFileError:
    """A scenario error from building one run, re-worded at the axis whose key it names.

    A :class:`ScenarioFileError` carries the key and the message apart from
    the base file's ``path:line``, which is dropped (the value is the sweep's);
    an error naming no swept key is reported at ``base`` with the run's values.
    """
    key = (e.key or "") if isinstance(e, ScenarioFileError) else ""
    msg = e.message if isinstance(e, ScenarioFileError) else str(e)
    culprit = None
    for k in (key, *RELATED.get(key, ())):  # the key's own axis first, then one that may have made the error
        for ax in sweep.axes:
            t = ".".join(ax.path)
            if k and (k == t or k.startswith(t + ".") or t.startswith(k + ".") or k == ax.key):
                culprit = ax
                break
        if culprit is not None:
            break
    if culprit is None:
        return f.error(None, "base", f"the run with {run_params} is not a valid scenario: {msg}")
    v = run_params[culprit.key]
    return f.error(culprit.section, culprit.key, f"value {v!r} makes an invalid {sweep.base} scenario: {msg}")


def _build_run(sweep: Sweep, f: _File, index: int, params: dict, cache: dict, accuracy: str | None = None
               ) -> SweepRun:
    """One run: its overrides (``accuracy``, the sweep's where it changes the base's, set in its ``[timing]``), its
    scenario built and checked, its seed and its id."""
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
    set_by_accuracy = []  # the keys the sweep's accuracy sets in this run
    if accuracy is not None:
        set_by_accuracy.append(tuple(ACCURACY_KEY.split(".")))
        _set(overrides, set_by_accuracy[0], accuracy)
        if accuracy == "full" and not any(ax.path == ("timing", "physics_step") for ax in sweep.axes):
            # a fast base may state the fast mode's own step (2 ms): full accuracy is the default's 1 ms
            from twin.accuracy import FULL_PHYSICS_STEP
            set_by_accuracy.append(("timing", "physics_step"))
            _set(overrides, set_by_accuracy[1], FULL_PHYSICS_STEP)

    def load(ov):
        try:
            return load_scenario(sweep.base_path, overrides=ov)
        except ScenarioError as e:
            if set_by_accuracy:  # is it the accuracy that makes this run invalid, or the run itself?
                try:
                    load_scenario(sweep.base_path, overrides=_without(ov, set_by_accuracy))
                except ScenarioError as without:
                    raise _axis_error(f, sweep, params, without) from without
                raise _accuracy_error(f, sweep, params, e) from e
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


def _without(overrides: dict, paths: list) -> dict:
    """``overrides`` less the keys at ``paths`` (a copy)."""
    out = copy.deepcopy(overrides)
    for path in paths:
        cur = out
        for k in path[:-1]:
            cur = cur[k]
        del cur[path[-1]]
    return out


def _base_accuracy(sweep: Sweep, f: _File):
    """The accuracy the base scenario's files ask for (not validated: a base may be valid only with the sweep's
    values; a bad value is the runs' own error)."""
    from ..schema import scenario_data

    try:
        data = scenario_data(sweep.base_path)
    except ScenarioFileError as e:
        raise f.error(None, "base", f"{sweep.base!r}: {e.message}") from e
    timing = data.get("timing", {})
    return timing.get("accuracy", "full") if isinstance(timing, dict) else None


def _profile_dict(scn, cache: dict):
    from ..schema import build_profile

    key = _canon(scn.data.get("profile", "nominal"))
    if key not in cache:
        cache[key] = build_profile(scn).to_dict()
    return cache[key]
