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

The fit, on the twin's suction point against the log's (from the measured
joints), every tick, with the joint angles themselves at a small weight
(``JOINT_LEVER``):

1. the smooth parameters (stiffness, damping, friction, offsets) by
   :func:`scipy.optimize.least_squares` (trust-region reflective, bounds),
   torque limits as the profile gives them. scipy is a dependency for this:
   a well-kept bounded nonlinear least-squares solver is not something to
   write by hand;
2. torque limits on a grid. A limit above every torque the log needed leaves
   the residual flat, with no gradient to follow, so each limit is tried at
   fractions (``TAU_FRACTIONS``) of the largest torque its joint asks for when
   the twin follows the log with no limit at all (its *demand*, measured in a
   replay), a joint grid for up to two limits and one scan per limit beyond.
3. least squares over everything from the best grid point, each limit kept
   within ``TAU_LOWEST..TAU_HIGHEST`` of its demand. A limit the fitted twin
   never runs into was not reached: it is left as the profile had it.

Each evaluation is one replay of the whole log on the twin; a point and its
Jacobian neighbours are replayed in one batch, in parallel worker processes.

Identifiability: a parameter is flagged (the log does not pin it down) when

- its Jacobian column is tiny, or its standard error (from ``(J^T J)^-1``
  and the residual variance) exceeds half its value;
- the fit stopped at a bound of its search range;
- its estimate correlates beyond ``CONFOUNDED`` with another's, or it is a
  joint's servo damping fitted together with its viscous friction (both act
  on the speed: the log shows their sum);
- its cost, when it is moved well away (22 %, 1 mm for an offset), rises by
  less than ``PROBE_SIGNIFICANCE`` times the residual variance: the response
  goes flat past the difference step (a limit barely reached, an offset the
  hold force caps). A smooth parameter must show on one side at least; a
  torque limit must show when it is raised, since lowering any limit below
  the demand makes things worse.

The tests are against the residual variance, so what the log pins down is
judged against its own noise: encoder noise in the log raises the bar.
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

from ..errors import ScenarioError
from .format import Log, read_log
from ..progress import Progress
from .replay import log_to_samples, tick_period

#: A torque limit's grid, as fractions of the torque its joint needs to follow the log without one
#: (in the default task, holding the arm up takes about 60 % of the peak on joints 2 and 3).
TAU_FRACTIONS = (0.9, 0.8, 0.7, 0.6, 0.5)
#: Once a limit is found reached, the least-squares fit keeps it between these fractions of that torque.
TAU_LOWEST, TAU_HIGHEST = 0.25, 1.05
#: Forward-difference step of the Jacobian, in fit units (3 % for positive parameters, 0.15 mm for offsets).
FD_STEP = 0.03
#: The fit's residual is the suction point's position (m) every tick plus every joint angle times this
#: lever (m/rad): joint 6 turns the cup without moving it, and still needs a say; but contacts jostle the
#: wrist by milliradians, and at full weight that noise would drown the shoulder's signal.
JOINT_LEVER = 0.02
#: Identifiability probe: each fitted parameter is moved by this much (x exp(0.2) = 22 % for positive
#: ones, 1 mm for offsets); the cost must rise by PROBE_SIGNIFICANCE times the residual variance
#: (a 10-sigma change if the residuals were independent; they are not, neighbouring ticks share errors).
PROBE_STEP = 0.2
PROBE_SIGNIFICANCE = 100.0
#: Two parameters whose estimates correlate beyond this are flagged: the log pins only their combination.
CONFOUNDED = 0.98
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
    """One replay in a worker: the twin's measured joints at every tick, ``(K, 6)``, and the largest servo
    output each joint asked for, ``(6,)`` (N m). Top level so it pickles."""
    profile_dict, scene, samples, physics_step = args
    from twin import TwinRobot
    from twin.profile import profile_from_dict

    robot = TwinRobot(profile=profile_from_dict(profile_dict, source="<calibration>"), scene=scene,
                      physics_step=physics_step, control_period=samples.control_period, q0=samples.q[0],
                      check_rates=False)
    qs, taus = [], []
    keys = [f"tau{j}" for j in range(1, N_JOINTS + 1)]  # the servo outputs, clipped to tau_max

    def on_tick(tick):
        qs.append(tick.feedback.q)
        taus.append([tick.feedback.extra[k] for k in keys])

    with robot:
        run_plan(samples, robot, on_tick, check_limits=False)
    return np.asarray(qs), np.abs(np.asarray(taus)).max(axis=0)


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
            verdict = "yes" if ok else "NO: the log does not pin it down"
            lines.append(f"{p.name:<12}{a:>12.4g}{b:>12.4g}{s:>11.2g}  {verdict}")
        lines += ["",
                  f"suction-point RMS error: {self.cup_rms_before_mm:.3g} mm before, {self.cup_rms_after_mm:.3g} mm "
                  f"after ({self.cup_rms_before_mm / max(self.cup_rms_after_mm, 1e-12):.3g}x better)",
                  f"joint RMS error: {self.joint_rms_before_deg:.3g} deg before, {self.joint_rms_after_deg:.3g} deg "
                  "after",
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


def _identifiable(p: Param, std: float, value: float) -> bool:
    """Whether ``p``'s standard error is small enough (infinite for a column the log never moves).

    Positive (log-scaled) parameters need a standard error under half their
    value; offsets (mm) under half their value or 0.5 mm, whichever is larger.
    """
    allowed = 0.5 * abs(value) if p.log_scale else max(0.5 * abs(value), 0.5)
    return bool(std < allowed)


class _Fit:
    """One calibration's replays: the fitted parameters, their scaling and bounds, and the residual to the log.

    Each parameter is fitted as ``x``: ``log(value / start)`` for positive ones
    (stiffness, limits, ...), ``(value - start) / 5 mm`` for offsets, so a unit
    step means about the same to the fit for all of them.
    """

    def __init__(self, fit, base, scene, samples, physics_step, q_target, pool, bar):
        self.fit, self.base, self.scene, self.samples = fit, base, scene, samples
        self.physics_step, self.q_target, self.pool, self.bar = physics_step, q_target, pool, bar
        self.cup_target = fk(q_target)[:, :3, 3]
        self.latency_ticks = 0
        self.replays = 0
        self.lo = self.pack([p.lower for p in fit])
        self.hi = self.pack([p.upper for p in fit])

    def unpack(self, x) -> np.ndarray:
        return np.array([p.start * math.exp(v) if p.log_scale else p.start + v * 5.0 for p, v in zip(self.fit, x)])

    def pack(self, values) -> np.ndarray:
        return np.array([math.log(v / p.start) if p.log_scale else (v - p.start) / 5.0
                         for p, v in zip(self.fit, values)])

    def run(self, value_sets) -> list:
        """Replay the log once per value set (in parallel): ``[(q, servo_max), ...]``."""
        jobs = [(profile_with(self.base, self.fit, v, self.latency_ticks), self.scene, self.samples,
                 self.physics_step) for v in value_sets]
        if self.pool is not None and len(jobs) > 1:
            res = list(self.pool.map(_replay_q, jobs))
        else:
            res = [_replay_q(j) for j in jobs]
        self.replays += len(jobs)
        self.bar.update(self.replays)
        return res

    def resid(self, q) -> np.ndarray:
        """Twin minus log: the suction point (m) at every tick, then the joints times ``JOINT_LEVER``."""
        return np.concatenate([(fk(q)[:, :3, 3] - self.cup_target).ravel(),
                               JOINT_LEVER * (q - self.q_target).ravel()])

    def joints_of(self, r) -> np.ndarray:
        """The twin's joints ``(K, 6)`` back from a residual of :meth:`resid`."""
        return self.q_target + r[self.cup_target.size:].reshape(self.q_target.shape) / JOINT_LEVER

    def costs(self, value_sets) -> list:
        return [float(np.sum(self.resid(q) ** 2)) for q, _ in self.run(value_sets)]

    def lsq(self, values, active, budget, lo=None, hi=None):
        """:func:`scipy.optimize.least_squares` over the ``active`` parameters, the others held at ``values``.

        Every evaluation replays the point and its forward-difference
        neighbours in one parallel batch: the Jacobian is asked for at every
        accepted point, so computing it with the residual saves a round of
        replays per step, at the cost of the neighbours of rejected steps.
        Returns ``(values, sol)``; ``sol.jac`` is the Jacobian at the result.
        """
        from scipy.optimize import least_squares

        lo = self.lo if lo is None else lo
        hi = self.hi if hi is None else hi
        x_all = self.pack(values)
        idx = np.flatnonzero(active)
        memo = {}

        def full(x):
            xa = x_all.copy()
            xa[idx] = x
            return xa

        def evaluate(x):
            key = x.tobytes()
            if key not in memo:
                steps = np.where(x + FD_STEP <= hi[idx], FD_STEP, -FD_STEP)  # stay inside the bounds
                pts = [full(x)]
                for i, h in enumerate(steps):
                    xp = x.copy()
                    xp[i] += h
                    pts.append(full(xp))
                r = [self.resid(q) for q, _ in self.run([self.unpack(pt) for pt in pts])]
                memo.clear()
                memo[key] = (r[0], np.stack([(ri - r[0]) / h for ri, h in zip(r[1:], steps)], axis=1))
            return memo[key]

        x0 = np.clip(x_all[idx], lo[idx] + 1e-9, hi[idx] - 1e-9)
        sol = least_squares(lambda x: evaluate(x)[0], x0, jac=lambda x: evaluate(x)[1],
                            bounds=(lo[idx], hi[idx]), method="trf", x_scale="jac",
                            max_nfev=max(2, budget // (idx.size + 1)), xtol=1e-3, ftol=1e-4)
        return self.unpack(full(sol.x)), sol


def error_bars(J, cost: float, dof: int):
    """``(std, corr, live)`` of least-squares estimates from the Jacobian ``J`` (residuals x parameters).

    The covariance is ``(J^T J)^-1 * cost / dof``. A column the log never
    moves (``live`` False: under 1e-3 of the largest) has no information at
    all: it is left out instead of making ``J^T J`` singular, and gets an
    infinite error bar and no correlation (0).
    """
    n = J.shape[1]
    col = np.linalg.norm(J, axis=0)
    live = col > 1e-3 * col.max() if n and col.max() > 0 else np.zeros(n, dtype=bool)
    std = np.full(n, np.inf)
    corr = np.zeros((n, n))
    if live.any():
        Jl = J[:, live]
        cov = np.linalg.pinv(Jl.T @ Jl) * (cost / dof)
        d = np.sqrt(np.clip(np.diag(cov), 0, None))
        std[live] = d
        dd = np.maximum(d, 1e-300)
        corr[np.ix_(live, live)] = cov / np.outer(dd, dd)
    return std, corr, live


def _tau_grid(F: _Fit, values, taus, top) -> list:
    """The best grid level (a fraction of ``top``, the demand) of each torque limit ``taus``, the rest at ``values``.

    Up to two limits: every combination of levels. More: one limit at a time,
    the others at their demand (where a limit is as good as none).
    """
    levels = (1.0, *TAU_FRACTIONS)
    if taus.size <= 2:
        combos = list(itertools.product(range(len(levels)), repeat=taus.size))
    else:
        combos = [(0,) * taus.size] + [tuple(k if a == b else 0 for b in range(taus.size))
                                       for a in range(taus.size) for k in range(1, len(levels))]
    trials = []
    for combo in combos:
        tr = values.copy()
        tr[taus] = [top[i] * levels[k] for i, k in zip(taus, combo)]
        trials.append(tr)
    costs = np.array(F.costs(trials))
    if taus.size <= 2:
        return [levels[k] for k in combos[int(np.argmin(costs))]]
    pick = []
    for a in range(taus.size):
        r = min((r for r, c in enumerate(combos) if c[a]), key=lambda r: costs[r])
        pick.append(levels[combos[r][a]] if costs[r] < costs[0] else 1.0)
    return pick


def _judge(F: _Fit, values, J, f0, candidates, is_tau, lo, hi, notes) -> tuple:
    """``(std_error, identifiable)`` at the fit's result (see the module docstring for the tests).

    ``J`` and ``f0``: the Jacobian and residual there; ``candidates``: the
    parameters that can be identifiable at all (not a limit never reached,
    not stopped by a bound); notes on confounded pairs go to ``notes``.
    """
    fit = F.fit
    n = len(fit)
    x = F.pack(values)
    c0 = float(f0 @ f0)
    dof = max(1, f0.size - n)
    std_x, corr, live = error_bars(J, c0, dof)
    confounded = np.zeros(n, dtype=bool)
    # servo damping and viscous friction of one joint enter the twin as one term, -(kd + viscous) qd,
    # except while the servo saturates: a log pins down their sum, never how it splits
    for (i, p), (k, q) in itertools.combinations(enumerate(fit), 2):
        if {p.key, q.key} == {"kd", "viscous"} and p.index == q.index:
            confounded[[i, k]] = True
            notes.append(f"{p.name} and {q.name} act on joint {p.index + 1} as one damping term (their sum, "
                         f"{values[i] + values[k]:.4g} N m s/rad, is what the log shows): fit one of them")
    # any two the log moves the same way are pinned down only as a combination, however small their
    # error bars look
    for i, k in itertools.combinations(range(n), 2):
        if abs(corr[i, k]) > CONFOUNDED and not (confounded[i] and confounded[k]):
            confounded[[i, k]] = True
            notes.append(f"{fit[i].name} and {fit[k].name} are confounded in this log (correlation "
                         f"{corr[i, k]:+.3f}): it pins down a combination of the two; fit one of them")
    std = np.array([abs(v) * sx if p.log_scale else 5.0 * sx for p, v, sx in zip(fit, values, std_x)])
    # a linearised error bar can look small on a response that goes flat past the difference step (a
    # limit barely reached): probe each parameter well away from the fit and call it pinned down only if
    # the cost rises well above the noise. A smooth parameter may show on one side only (an offset the
    # hold force caps); a torque limit must show from above, since below the demand any limit makes
    # things worse and above what the log needed nothing changes
    probes, owner = [], []
    for i in np.flatnonzero(candidates & live):
        for sgn in ((1,) if is_tau[i] else (-1, 1)):
            xp = x.copy()
            xp[i] = x[i] + sgn * PROBE_STEP if is_tau[i] else np.clip(x[i] + sgn * PROBE_STEP, lo[i], hi[i])
            if xp[i] != x[i]:
                probes.append(F.unpack(xp))
                owner.append(i)
    sigma2 = max(c0 / dof, 1e-300)
    shows = np.full(n, -np.inf)  # the probe's rise in units of the residual variance, the better side
    for i, c in zip(owner, F.costs(probes) if probes else []):
        shows[i] = max(shows[i], (c - c0) / sigma2)
    ident = [bool(candidates[i]) and not confounded[i] and shows[i] >= PROBE_SIGNIFICANCE
             and _identifiable(p, std[i], values[i]) for i, p in enumerate(fit)]
    return std, ident


def _fit_values(F: _Fit, start, demand, is_tau, max_replays):
    """The fit proper: ``(fitted, std_error, identifiable, q_after, notes)`` for ``F.fit``.

    1. the smooth parameters (least squares), torque limits as given;
    2. each torque limit on a grid of fractions of the torque the log's motion
       asks of its joint (``demand``, where a limit is as good as none): a
       joint grid for up to two limits, a scan per limit beyond;
    3. least squares over everything from the best grid point, each limit
       within ``TAU_LOWEST..TAU_HIGHEST`` of its demand; a limit the fitted
       twin never runs into was not reached and is put back as it was;
    4. error bars and the identifiability tests at the result (:func:`_judge`).
    """
    fit = F.fit
    n = len(fit)
    notes = []
    smooth = ~is_tau
    taus = np.flatnonzero(is_tau)
    values = start.copy()
    reserve = 2 * n + 1  # the identifiability probes
    if smooth.any():
        share = 4 if taus.size else 1  # with limits to fit, most of the budget is for the joint fit after the grid
        budget = max(2 * (int(smooth.sum()) + 1), (max_replays - F.replays - reserve) // share)
        values, sol = F.lsq(values, smooth, budget)
    lo, hi = F.lo.copy(), F.hi.copy()
    top = np.zeros(n)
    if taus.size:
        top[taus] = [max(demand[fit[i].index], 1e-3 * fit[i].start) for i in taus]
        pick = _tau_grid(F, values, taus, top)
        # every limit goes into the joint fit from its grid point, even one the grid found at its demand:
        # at the demand the fit's difference is taken from below, where a limit the log does reach shows
        for i, level in zip(taus, pick):
            values[i] = top[i] * level
            lo[i] = math.log(TAU_LOWEST * top[i] / fit[i].start)
            hi[i] = math.log(TAU_HIGHEST * top[i] / fit[i].start)
        values, sol = F.lsq(values, np.ones(n, dtype=bool),
                            max(2 * (n + 1), max_replays - F.replays - reserve), lo, hi)
    # a limit the fitted twin never runs into was not reached: the log says nothing against the profile.
    # (The servo output is clipped to the limit, so a joint that saturated shows exactly its limit.)
    active = np.ones(n, dtype=bool)
    f_end = None
    if taus.size:
        (q_end, servo_max), = F.run([values])
        f_end = F.resid(q_end)
        for i in taus:
            asked = float(servo_max[fit[i].index])
            if asked < values[i] * (1 - 1e-6):
                active[i] = False
                values[i] = max(fit[i].start, top[i], asked)  # still out of reach: the motion is the same
                notes.append(f"{fit[i].name}: never reached in the log (the fitted twin asks its joint for at most "
                             f"{asked:.3g} N m); left at {values[i]:.3g}")
            else:
                notes.append(f"{fit[i].name}: reached (without a limit its joint would ask for up to "
                             f"{top[i]:.3g} N m)")
    x = F.pack(values)
    # a value stopped by a bound is not an estimate: the log wants something outside the range searched
    pinned = np.zeros(n, dtype=bool)
    for i in np.flatnonzero(active):
        side = "lower" if x[i] <= lo[i] + 1e-6 else "upper" if x[i] >= hi[i] - 1e-6 else None
        if side:
            pinned[i] = True
            notes.append(f"{fit[i].name}: stopped at the {side} bound of its search range ({values[i]:.4g}); the "
                         "log asks for a value beyond it, or for something the twin does not model")
    J = sol.jac.copy()  # the last fit covered every parameter
    J[:, ~active] = 0.0  # and a limit never reached carries no information
    f0 = sol.fun if f_end is None else f_end
    std, ident = _judge(F, values, J, f0, active & ~pinned, is_tau, lo, hi, notes)
    return values, std, ident, F.joints_of(f0), notes


def calibrate(log: Log | str | Path, params, *, profile="nominal", scene=None, physics_step: float = 0.001,
              workers: int = 2, max_replays: int = 150, progress: bool = True) -> CalibrationResult:
    """Fit ``params`` (see the module docstring) so the twin's replay matches the log's measured motion."""
    from twin.profile import load_profile

    from .compare import estimate_latency

    for name, v in (("max_replays", max_replays), ("workers", workers)):
        if not (isinstance(v, int) and v >= 1):
            raise CalibrationError(f"calibrate: {name} must be a whole number >= 1, got {v!r}")
    hw = log if isinstance(log, Log) else read_log(log)
    base = load_profile(profile)
    plist = parse_params(params, base)
    fit = [p for p in plist if p.section != "feedback"]
    want_latency = any(p.section == "feedback" for p in plist)
    dt = tick_period(hw, physics_step)
    src = log_to_samples(hw, dt)
    notes = list(src.notes)
    if src.source == "q":
        notes.append("without commanded angles the twin follows the arm's measured joints, which already lag: "
                     "stiffness fitted to such a log comes out too high (the twin adds its own lag)")
    s = src.samples
    t_hw = src.t_log  # the rows on the replay's clock, jitter removed
    q_hw = hw.joints("q")
    q_target = np.stack([np.interp(s.t, t_hw, q_hw[:, j]) for j in range(N_JOINTS)], axis=1)
    t0 = time.monotonic()
    bar = Progress(max_replays, "calibrate", unit="replays", enabled=progress)
    pool = ProcessPoolExecutor(max_workers=workers) if workers > 1 else None
    F = _Fit(fit, base, scene, s, physics_step, q_target, pool, bar)
    F.latency_ticks = 0 if want_latency else int(base.feedback.latency_ticks)
    is_tau = np.array([p.key == "tau_max" for p in fit], dtype=bool)
    taus = np.flatnonzero(is_tau)
    try:
        start = np.array([p.start for p in fit])
        # the profile as given, and the same with every fitted torque limit out of reach: how much
        # torque the log's motion asks of each joint (one batch, in parallel)
        free = start.copy()
        free[taus] = [fit[i].upper for i in taus]
        if taus.size:
            (before, _), (_, demand) = F.run([start, free])
        else:
            (before, _), demand = F.run([start])[0], None
        if want_latency:
            v_tw = np.gradient(before, dt, axis=0)
            v_hw = np.gradient(q_hw, t_hw, axis=0)
            shift, _, at_bound = estimate_latency(s.t, v_tw, t_hw, v_hw, dt, 0.3)
            F.latency_ticks = max(0, int(round(shift / dt)))
            if at_bound:
                notes.append("latency estimate hit the search window (0.3 s); check the log's timing")
        if fit:
            fitted, std, ident, after, fit_notes = _fit_values(F, start, demand, is_tau, max_replays)
            notes += fit_notes
        else:
            fitted, std, ident = np.array([]), np.array([]), []
            after = F.run([start])[0][0] if F.latency_ticks else before
        bar.finish(F.replays)  # the fit converged inside its budget (or spent it)
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    cup_t = F.cup_target
    rms = lambda q: float(np.sqrt(np.mean(np.sum((fk(q)[:, :3, 3] - cup_t) ** 2, axis=1)))) * 1000  # noqa: E731
    jrms = lambda q: float(np.degrees(np.sqrt(np.mean((q - q_target) ** 2))))  # noqa: E731
    latency_ticks = F.latency_ticks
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
                             joint_rms_before_deg=jrms(before), joint_rms_after_deg=jrms(after), replays=F.replays,
                             wall_time=time.monotonic() - t0, profile=prof, notes=notes)
