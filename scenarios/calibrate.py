"""Fit twin profile parameters so that replaying a log reproduces the measured motion.

The parameters (``--params``):

- ``kpJ``, ``kdJ``, ``tau_maxJ``, ``coulombJ``, ``viscousJ``: one joint's
  servo stiffness (N m/rad), damping, torque limit (N m) and friction;
  without ``J`` (``kp``) every joint at once, each its own parameter;
- ``offset_x``, ``offset_y``, ``offset_z``: the suction-cup grip offset (mm,
  cup frame, +z = the block hangs low);
- ``latency``: feedback latency (s), estimated by cross-correlating the
  replayed and the measured joint velocities, then rounded to whole ticks
  (the twin delays feedback by whole control ticks).

The smooth parameters (stiffness, damping, friction, offsets) are fitted
with :func:`scipy.optimize.least_squares` (trust-region reflective, bounds)
on the measured joint angles of the twin against the log's, every tick.
scipy is a dependency for this: a well-kept bounded nonlinear least-squares
solver with a trust region is not something to write by hand. Torque limits
are searched instead (a joint grid of fractions of their start, then finer
grids alternating with the least-squares fit), because around a limit the
residual is flat (never reached) or not smooth (saturation, contacts). Each
evaluation is one replay of the whole log on the twin; replays run in
parallel worker processes.

Identifiability: a parameter whose Jacobian column is tiny, whose standard
error (from ``(J^T J)^-1`` and the residual variance) exceeds half its value,
or whose cost stays flat when it is moved 22 % (1 mm for an offset) either
way, is flagged: the log does not pin it down (a torque limit above what the
log needed, an offset whose effect is below the noise).
"""
from __future__ import annotations

import itertools
import json
import math
import re
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner import N_JOINTS, fk, run_plan

from .errors import ScenarioError
from .log import Log, read_log
from .progress import Progress
from .replay import log_to_samples, tick_period

SERVO_KEYS = ("kp", "kd", "tau_max", "coulomb", "viscous")
#: Fractions of a torque limit's start value tried before the fit (see :func:`calibrate`).
SCAN_FRACTIONS = (0.5, 0.35, 0.25, 0.18, 0.12, 0.08, 0.05)
#: Identifiability probe: each fitted parameter is moved by this much (x exp(0.2) = 22 % for positive
#: ones, 1 mm for offsets) both ways; one of the two must raise the cost by FLAT_RISE (relative).
PROBE_STEP = 0.2
FLAT_RISE = 0.05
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
                # torque limits are searched far below their start (SCAN_FRACTIONS); the rest within 5x
                low = v * min(SCAN_FRACTIONS) / 2 if key == "tau_max" else v / 5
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


def profile_with(profile, params, values, latency_ticks: int | None = None) -> dict:
    """The profile as a dict with the fitted values written in."""
    d = profile.to_dict()
    for p, v in zip(params, values):
        if p.section == "feedback":
            continue
        vec = list(d[p.section][p.key])
        vec[p.index] = float(v)
        d[p.section][p.key] = vec
    if latency_ticks is not None:
        d["feedback"]["latency_ticks"] = int(latency_ticks)
    return d


def _replay_q(args):
    """One replay in a worker: the twin's measured joints at every tick. Top level so it pickles."""
    profile_dict, scene, samples, physics_step = args
    from twin import TwinRobot
    from twin.profile import profile_from_dict

    robot = TwinRobot(profile=profile_from_dict(profile_dict, source="<calibration>"), scene=scene,
                      physics_step=physics_step, control_period=samples.control_period, q0=samples.q[0],
                      check_rates=False)
    qs = []
    with robot:
        run_plan(samples, robot, lambda tick: qs.append(tick.feedback.q), check_limits=False)
    return np.asarray(qs)


@dataclass
class CalibrationResult:
    params: list
    start: np.ndarray
    fitted: np.ndarray
    identifiable: list
    std_error: np.ndarray
    latency_s: float
    latency_ticks: int
    cup_rms_before_mm: float
    cup_rms_after_mm: float
    joint_rms_before_deg: float
    joint_rms_after_deg: float
    replays: int
    wall_time: float
    profile: dict
    notes: list = field(default_factory=list)

    @property
    def time_per_replay(self) -> float:
        return self.wall_time / max(self.replays, 1)

    def table(self) -> str:
        lines = [f"{'parameter':<12}{'start':>12}{'fitted':>12}{'std err':>11}  identifiable"]
        for p, a, b, s, ok in zip(self.params, self.start, self.fitted, self.std_error, self.identifiable):
            if p.section == "feedback":
                lines.append(f"{p.name:<12}{'0 ms':>12}{self.latency_s * 1000:>9.1f} ms{'':>11}  "
                             f"yes ({self.latency_ticks} ticks)")
                continue
            lines.append(f"{p.name:<12}{a:>12.4g}{b:>12.4g}{s:>11.2g}  {'yes' if ok else 'NO: the log does not pin it down'}")
        lines += ["",
                  f"suction-point RMS error: {self.cup_rms_before_mm:.2f} mm before, {self.cup_rms_after_mm:.2f} mm "
                  f"after ({self.cup_rms_before_mm / max(self.cup_rms_after_mm, 1e-12):.1f}x better)",
                  f"joint RMS error: {self.joint_rms_before_deg:.3f} deg before, {self.joint_rms_after_deg:.3f} deg after",
                  f"{self.replays} replays in {self.wall_time:.1f} s ({self.time_per_replay:.2f} s per replay)"]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"parameters": [{"name": p.name, "start": float(a), "fitted": float(b), "std_error": float(s),
                                "identifiable": bool(ok)}
                               for p, a, b, s, ok in zip(self.params, self.start, self.fitted, self.std_error,
                                                         self.identifiable)],
                "latency_s": self.latency_s, "latency_ticks": self.latency_ticks,
                "cup_rms_before_mm": self.cup_rms_before_mm, "cup_rms_after_mm": self.cup_rms_after_mm,
                "joint_rms_before_deg": self.joint_rms_before_deg, "joint_rms_after_deg": self.joint_rms_after_deg,
                "replays": self.replays, "wall_time_s": self.wall_time, "notes": self.notes}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def write_profile(profile: dict, path, header: str = "") -> Path:
    """Write a profile dict as TOML that :func:`twin.profile.load_profile` reads back."""
    path = Path(path)
    lines = [f"# {ln}" for ln in header.splitlines()]
    for k in ("name", "description"):
        if k in profile:
            lines.append(f"{k} = {_toml_value(profile[k])}")
    for sec, vals in profile.items():
        if isinstance(vals, dict):
            lines += ["", f"[{sec}]"] + [f"{k} = {_toml_value(v)}" for k, v in vals.items()]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def _identifiable(p: Param, column_norm: float, largest_norm: float, std: float, value: float) -> bool:
    """Whether the log pins ``p`` down: it moves the residual, and its standard error is small.

    Positive (log-scaled) parameters need a standard error under half their
    value; offsets (mm) under half their value or 0.5 mm, whichever is larger.
    """
    if column_norm <= 1e-3 * largest_norm:
        return False
    allowed = 0.5 * abs(value) if p.log_scale else max(0.5 * abs(value), 0.5)
    return bool(std < allowed)


def calibrate(log: Log | str | Path, params, *, profile="nominal", scene=None, physics_step: float = 0.001,
              workers: int = 2, max_replays: int = 80, progress: bool = True) -> CalibrationResult:
    """Fit ``params`` (see the module docstring) so the twin's replay matches the log's measured joints."""
    from scipy.optimize import least_squares

    from twin.profile import load_profile

    from .compare import estimate_latency

    hw = log if isinstance(log, Log) else read_log(log)
    base = load_profile(profile)
    plist = parse_params(params, base)
    fit = [p for p in plist if p.section != "feedback"]
    want_latency = any(p.section == "feedback" for p in plist)
    dt = tick_period(hw, physics_step)
    src = log_to_samples(hw, dt)
    notes = list(src.notes)
    s = src.samples
    t_hw = hw.t - hw.t[0]
    q_hw_all = hw.joints("q")
    t0 = time.monotonic()
    replays = 0
    bar = Progress(max_replays, "calibrate", unit="replays", enabled=progress)
    latency_ticks = 0 if want_latency else int(base.feedback.latency_ticks)

    def target(shift: float) -> np.ndarray:
        # the log's measured joints on the replay's ticks; shift > 0: the log is that much late
        return np.stack([np.interp(s.t + shift, t_hw, q_hw_all[:, j]) for j in range(N_JOINTS)], axis=1)

    def unpack(x):
        return np.array([p.start * math.exp(v) if p.log_scale else p.start + v * 5.0 for p, v in zip(fit, x)])

    def pack(values):
        return np.array([math.log(v / p.start) if p.log_scale else (v - p.start) / 5.0 for p, v in zip(fit, values)])

    pool = ProcessPoolExecutor(max_workers=max(1, workers)) if workers > 1 else None

    def replay_many(value_sets, lat_ticks):
        nonlocal replays
        jobs = [(profile_with(base, fit, v, lat_ticks), scene, s, physics_step) for v in value_sets]
        res = list(pool.map(_replay_q, jobs)) if pool is not None and len(jobs) > 1 else [_replay_q(j) for j in jobs]
        replays += len(jobs)
        bar.update(replays)
        return res

    try:
        start = np.array([p.start for p in fit])
        q_start = replay_many([start], 0)[0]
        before = q_start  # the profile as given, no latency: what a plain replay shows
        shift = 0.0
        if want_latency:
            v_tw = np.gradient(q_start, dt, axis=0)
            v_hw = np.gradient(q_hw_all, t_hw, axis=0)
            shift, corr, at_bound = estimate_latency(s.t, v_tw, t_hw, v_hw, dt, 0.3)
            latency_ticks = max(0, int(round(shift / dt)))
            if at_bound:
                notes.append("latency estimate hit the search window (0.3 s); check the log's timing")
            if latency_ticks:
                q_start = replay_many([start], latency_ticks)[0]
        q_target = target(0.0)

        def resid(q_tw):
            return (q_tw - q_target).ravel()

        lo_all = np.array([math.log(p.lower / p.start) if p.log_scale else (p.lower - p.start) / 5 for p in fit])
        hi_all = np.array([math.log(p.upper / p.start) if p.log_scale else (p.upper - p.start) / 5 for p in fit])
        cache = {}

        def lsq(values, active, budget):
            """least_squares over the ``active`` parameters, the others held at ``values``."""
            x_all = pack(values)
            idx = np.flatnonzero(active)

            def full(x):
                xa = x_all.copy()
                xa[idx] = x
                return xa

            def fun(x):
                r = resid(replay_many([unpack(full(x))], latency_ticks)[0])
                cache["f"] = (x.copy(), r)
                return r

            def jac(x):
                f0 = cache["f"][1] if "f" in cache and np.array_equal(cache["f"][0], x) else fun(x)
                h = 0.03
                pts = []
                for i in range(len(x)):
                    xp = x.copy()
                    xp[i] += h
                    pts.append(unpack(full(xp)))
                return np.stack([(resid(q) - f0) / h for q in replay_many(pts, latency_ticks)], axis=1)

            x0 = np.clip(x_all[idx], lo_all[idx] + 1e-9, hi_all[idx] - 1e-9)
            sol = least_squares(fun, x0, jac=jac, bounds=(lo_all[idx], hi_all[idx]), method="trf",
                                x_scale="jac", max_nfev=max(2, budget), xtol=1e-3, ftol=1e-4)
            cache.clear()
            return unpack(full(sol.x)), sol

        def cost(q):
            return float(np.sum(resid(q) ** 2))

        if fit:
            per_round = len(fit) + 1
            is_tau = np.array([p.key == "tau_max" for p in fit])
            values = start.copy()
            # 1. the smooth parameters first (stiffness, damping, friction, offsets), torque limits held
            if (~is_tau).any():
                values, _ = lsq(values, ~is_tau, max_replays // (3 * per_round))
            # 2. a torque limit above every torque the log needed leaves the residual flat (no gradient
            #    to follow), and around a limit that is reached the residual is not smooth (saturation
            #    and contacts): so the limits are searched, not differentiated. First a joint grid of
            #    fractions of their start values...
            taus = np.flatnonzero(is_tau)
            best_q = replay_many([values], latency_ticks)[0]
            best_cost = cost(best_q)
            if taus.size:
                grid = list(itertools.product((1.0, *SCAN_FRACTIONS), repeat=taus.size))
                trials = []
                for combo in grid:
                    tr = values.copy()
                    for i, f in zip(taus, combo):
                        tr[i] = fit[i].start * f
                    trials.append(tr)
                costs = [cost(q) for q in replay_many(trials, latency_ticks)]
                k = int(np.argmin(costs))
                if costs[k] < best_cost:
                    values, best_cost = trials[k], costs[k]
                # ...then, alternately, the smooth parameters at those limits and a finer joint grid of
                # the limits around where they are (the two groups pull on each other)
                for spread in (1.6, 1.3, 1.15, 1.05):
                    if (~is_tau).any():
                        values, _ = lsq(values, ~is_tau, max_replays // (8 * per_round))
                        best_cost = cost(replay_many([values], latency_ticks)[0])
                    around = (1 / spread, 1.0, spread)
                    trials = []
                    for combo in itertools.product(around, repeat=taus.size):
                        tr = values.copy()
                        for i, f in zip(taus, combo):
                            tr[i] = float(np.clip(values[i] * f, fit[i].lower, fit[i].upper))
                        trials.append(tr)
                    costs = [cost(q) for q in replay_many(trials, latency_ticks)]
                    k = int(np.argmin(costs))
                    if costs[k] < best_cost:
                        values, best_cost = trials[k], costs[k]
                for i in taus:
                    notes.append(f"{fit[i].name}: grid and pattern search gave {values[i]:.3g}")
            # 3. the smooth parameters once more, the limits held, for the final values and error bars
            left = max(2, (max_replays - replays) // per_round)
            if (~is_tau).any():
                values, _ = lsq(values, ~is_tau, left)
            fitted = values
            # error bars and identifiability from the Jacobian of every parameter at the result
            x = pack(fitted)
            f0 = resid(replay_many([fitted], latency_ticks)[0])
            h = 0.03
            pts = []
            for i in range(len(x)):
                xp = x.copy()
                xp[i] += h
                pts.append(unpack(xp))
            J = np.stack([(resid(q) - f0) / h for q in replay_many(pts, latency_ticks)], axis=1)
            dof = max(1, f0.size - len(fit))
            sigma2 = float(f0 @ f0) / dof
            # a column the log never moves (a torque limit never reached) has no information at all:
            # leave it out of the covariance instead of letting it make J^T J singular
            col = np.linalg.norm(J, axis=0)
            live = col > 1e-3 * col.max()
            std_x = np.full(len(fit), np.inf)
            if live.any():
                Jl = J[:, live]
                std_x[live] = np.sqrt(np.clip(np.diag(np.linalg.pinv(Jl.T @ Jl)) * sigma2, 0, None))
            # back to parameter units
            std = np.array([abs(v) * sx if p.log_scale else 5.0 * sx for p, v, sx in zip(fit, fitted, std_x)])
            # a linearised error bar can look small on a flat, saturated response (a torque limit above
            # what the log needed, an offset the hold force caps): probe each parameter well away from the
            # fit, both ways, and call it pinned down only if the cost rises by FLAT_RISE on at least one
            # side (a torque limit shows only from below: above what the log needed it changes nothing)
            probes = []
            for i in range(len(x)):
                for sgn in (-1, 1):
                    xp = x.copy()
                    xp[i] = np.clip(xp[i] + sgn * PROBE_STEP, lo_all[i], hi_all[i])
                    probes.append(unpack(xp))
            c0 = float(f0 @ f0)
            pc = np.array([cost(q) for q in replay_many(probes, latency_ticks)]).reshape(len(x), 2)
            rise = (pc.max(axis=1) - c0) / max(c0, 1e-30)
            ident = [_identifiable(p, c, col.max(), sd, v) and r > FLAT_RISE
                     for p, c, sd, v, r in zip(fit, col, std, fitted, rise)]
            after = replay_many([fitted], latency_ticks)[0]
        else:
            fitted, std, ident, after = np.array([]), np.array([]), [], q_start
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    cup_t = fk(q_target)[:, :3, 3]
    rms = lambda q: float(np.sqrt(np.mean(np.sum((fk(q)[:, :3, 3] - cup_t) ** 2, axis=1)))) * 1000  # noqa: E731
    jrms = lambda q: float(np.degrees(np.sqrt(np.mean((q - q_target) ** 2))))  # noqa: E731
    all_start = [p.start for p in plist]
    all_fit, all_std, all_ok, it = [], [], [], iter(zip(fitted, std, ident))
    for p in plist:
        if p.section == "feedback":
            all_fit.append(latency_ticks * dt)
            all_std.append(0.0)
            all_ok.append(True)
        else:
            f, sd, ok = next(it)
            all_fit.append(f)
            all_std.append(sd)
            all_ok.append(bool(ok))
    prof = profile_with(base, fit, fitted, latency_ticks)
    prof["name"] = f"{base.name}-fitted"
    prof["description"] = f"fitted to {hw.path} by rig calibrate"
    return CalibrationResult(params=plist, start=np.array(all_start), fitted=np.array(all_fit),
                             identifiable=all_ok, std_error=np.array(all_std), latency_s=latency_ticks * dt,
                             latency_ticks=latency_ticks, cup_rms_before_mm=rms(before), cup_rms_after_mm=rms(after),
                             joint_rms_before_deg=jrms(before), joint_rms_after_deg=jrms(after), replays=replays,
                             wall_time=time.monotonic() - t0, profile=prof, notes=notes)
