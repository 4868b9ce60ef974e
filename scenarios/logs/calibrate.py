"""Fit twin profile parameters so that replaying a log reproduces the measured motion.

The parameters (``--params``):

- ``kpJ``, ``kdJ``, ``tau_maxJ``, ``coulombJ``, ``viscousJ``,
  ``deadband_degJ``: one joint's servo fields of the profile (stiffness
  N m/rad, damping, torque limit N m, friction, deadband); without ``J``
  (``kp``) every joint at once, each its own parameter;
- ``massL``: link L's mass (kg); ``payload``: the carried block's mass (kg,
  the scene's ``block_mass``);
- ``offset_x``, ``offset_y``, ``offset_z``: the suction-cup grip offset (mm,
  cup frame, +z = the block hangs low);
- ``latency``: feedback latency (s), estimated by cross-correlating the
  replayed and the measured joint velocities, then rounded to whole ticks
  (the twin delays feedback by whole control ticks).

The fit, on the twin's suction point against the log's (from the measured
joints), every tick, with the joint angles themselves at a small weight
(``JOINT_LEVER``):

0. the grid stage (:mod:`.calibrate_search`): each joint's motor strength
   (its ``kp``, ``kd`` and ``tau_max`` in the fit scaled together), then
   each positive smooth parameter, scanned on a log-spaced grid, a tenth to
   ten times its start, so the local fit starts in the truth's basin;
1. the smooth parameters (stiffness, damping, friction, offsets) by
   :func:`scipy.optimize.least_squares` (trust-region reflective, bounds),
   torque limits as the profile gives them. scipy is a dependency for this:
   a well-kept bounded nonlinear least-squares solver is not something to
   write by hand;
2. torque limits on a grid. A limit above every torque the log needed leaves
   the residual flat, with no gradient to follow, so each limit is tried at
   fractions (``TAU_FRACTIONS``) of the largest torque its joint asks for when
   the twin follows the log with no limit at all (its *demand*, measured in a
   replay with only the clip lifted: :func:`.calibrate_fit.lift_limits`), and
   at the profile's value, a joint grid for up to two limits and one scan per
   limit beyond.
3. least squares over everything from the best grid point, each limit kept
   within ``TAU_LOWEST..TAU_HIGHEST`` of its demand. A limit the fitted twin
   never runs into was not reached: it is left as the profile had it.

The search stops where the log leaves nothing to find: once a point fits the
suction point to within ``SETTLED_WITHIN`` (1.1) times the log's noise floor,
the grid stage's remaining scans are skipped, and so are steps 2 and 3 when
step 1 ends there with no torque limit binding (one replay says). What is
left of the residual then is the log's noise; the local fit and the
identifiability tests still run. Each skip is a note in the report.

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
  the demand makes things worse;
- the fit ended above ``SETTLED_WITHIN`` times the noise floor and one of
  those probes (both sides, limits too) fits the log better than the fit by
  as much: a local minimum, and nothing is identifiable (a note names the
  better value).

The tests are against the residual variance, so what the log pins down is
judged against its own noise: encoder noise in the log raises the bar.
They run only when the fitted twin explains the log
(:mod:`.calibrate_verdict`: its suction-point RMS within a few times the
log's noise floor); otherwise no parameter is identifiable, no error bar is
given, and the fields most likely missing are named.

``max_replays`` and ``time_limit`` cap the whole job: every stage keeps
what it found when the budget cannot pay for its next batch, and the
replays kept back for the identifiability probes are kept back in time too
(at the pace of the last batches), so a time limit cuts the fit short
rather than the verdict on it.

The modules: :mod:`.calibrate_params` (the parameter names and their
ranges), :mod:`.calibrate_fit` (the replays, the residual, least squares,
the torque-limit grid), :mod:`.calibrate_stats` (error bars and the
identifiability tests) and :mod:`.calibrate_profile` (the fitted profile,
written as TOML); this one runs a calibration and reports it.
"""
from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner import N_JOINTS, fk

from ..progress import Progress
from .calibrate_fit import BudgetSpent, _Fit, _fit_values
from .calibrate_holdout import holdout_lines, holdout_report, parse_holdout
from .calibrate_params import CalibrationError, Param, parse_params
from .calibrate_profile import profile_with, write_profile
from .calibrate_search import SETTLED_WITHIN, basin_search
from .calibrate_stats import CONFOUNDED, _judge, error_bars
from .calibrate_verdict import EXPLAINED_WITHIN, RESOLUTION_MM, explained, missing_candidates, noise_floor, rms_mm
from .format import Log, read_log
from .replay import log_to_samples, tick_period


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
    #: why each parameter is identifiable or not (one line each)
    reasons: list = field(default_factory=list)
    #: the log's noise floor at the suction point (mm, :func:`.calibrate_verdict.noise_floor`)
    noise_floor_mm: float = 0.0
    #: whether the fitted twin explains the log (:func:`.calibrate_verdict.explained`)
    explained: bool = True
    #: ``[(name, share), ...]``: what is most likely missing when it does not
    missing: list = field(default_factory=list)
    #: the parameters' values as the log left them: a torque limit never reached is None (it is at least ...)
    reported: list = field(default_factory=list)
    #: the twins' joints over the log: nominal (the start) and fitted, (K, 6), and the log's, for the overlay
    traces: dict = field(default_factory=dict, repr=False)
    #: the cross-validation (``--holdout``): :func:`.calibrate_holdout.holdout_report`'s dict, or None
    holdout: dict | None = None

    @property
    def time_per_replay(self) -> float:
        return self.wall_time / max(self.replays, 1)

    def table(self) -> str:
        lines = [f"{'parameter':<12}{'start':>12}{'fitted':>12}{'error bar':>11}  identifiable (why)"]
        for p, a, b, s, ok, why, rep in zip(self.params, self.start, self.fitted, self.std_error,
                                            self.identifiable, self.reasons, self.reported):
            if p.section == "feedback":
                lines.append(f"{p.name:<12}{'0 ms':>12}{self.latency_s * 1000:>9.1f} ms{'':>11}  "
                             f"yes ({self.latency_ticks} ticks, from the velocities' cross-correlation)")
                continue
            shown = f"{b:>12.4g}" if rep is not None else f"{'-':>12}"
            err = f"{s:>11.2g}" if np.isfinite(s) else f"{'-':>11}"
            lines.append(f"{p.name:<12}{a:>12.4g}{shown}{err}  {'yes' if ok else 'NO'} ({why})")
        verdict = ("explained" if self.explained else "NOT explained: the model does not explain this log")
        whole = " (whole log, the held-out part included)" if self.holdout is not None else ""
        lines += ["",
                  f"suction-point RMS error{whole}: {self.cup_rms_before_mm:.3g} mm before, {self.cup_rms_after_mm:.3g} mm "
                  f"after ({self.cup_rms_before_mm / max(self.cup_rms_after_mm, 1e-12):.3g}x better)",
                  f"the log's noise floor: {self.noise_floor_mm:.3g} mm at the suction point; {verdict}",
                  f"joint RMS error: {self.joint_rms_before_deg:.3g} deg before, {self.joint_rms_after_deg:.3g} deg "
                  "after",
                  f"{self.replays} replays in {self.wall_time:.1f} s ({self.time_per_replay:.2f} s per replay)"]
        if self.missing:
            lines.append("most likely missing from the fit: " + ", ".join(
                f"{n} ({100 * share:.0f} % of what is left)" for n, share in self.missing))
        if self.holdout is not None:
            lines += [""] + holdout_lines(self.holdout)
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"parameters": [{"name": p.name, "start": float(a), "fitted": None if rep is None else float(b),
                                "std_error": float(s) if np.isfinite(s) else None, "identifiable": bool(ok),
                                "why": why}
                               for p, a, b, s, ok, why, rep in zip(self.params, self.start, self.fitted,
                                                                   self.std_error, self.identifiable, self.reasons,
                                                                   self.reported)],
                "latency_s": self.latency_s, "latency_ticks": self.latency_ticks,
                "cup_rms_before_mm": self.cup_rms_before_mm, "cup_rms_after_mm": self.cup_rms_after_mm,
                "noise_floor_mm": float(self.noise_floor_mm), "explained": bool(self.explained),
                "missing": [{"name": n, "share": float(s)} for n, s in self.missing],
                "joint_rms_before_deg": self.joint_rms_before_deg, "joint_rms_after_deg": self.joint_rms_after_deg,
                "replays": self.replays, "wall_time_s": self.wall_time, "notes": self.notes,
                "holdout": self.holdout}


def calibrate(log: Log | str | Path, params, *, profile="nominal", scene=None, physics_step: float = 0.001,
              workers: int = 2, max_replays: int = 150, time_limit: float | None = None, progress: bool = True,
              explained_within: float = EXPLAINED_WITHIN, resolution_mm: float = RESOLUTION_MM,
              progress_stream=None, holdout: str | None = None) -> CalibrationResult:
    """Fit ``params`` (see the module docstring) so the twin's replay matches the log's measured motion.

    ``max_replays`` and ``time_limit`` (s of wall time) cap the whole job:
    a batch of replays either would pass is not started, and the result is
    the best found so far. ``holdout`` (:mod:`.calibrate_holdout`'s SPEC)
    leaves part of the log out of the fit and reports how well the fitted
    twin predicts it; one replay, and one per parameter when it over-fits,
    are kept back from ``max_replays`` for that.
    """
    from twin.profile import load_profile

    for name, v in (("max_replays", max_replays), ("workers", workers)):
        if not (isinstance(v, int) and v >= 1):
            raise CalibrationError(f"calibrate: {name} must be a whole number >= 1, got {v!r}")
    if time_limit is not None and not time_limit > 0:
        raise CalibrationError(f"calibrate: time_limit must be > 0 s, got {time_limit!r}")
    if workers > 4 * (os.cpu_count() or 1):
        raise CalibrationError(f"calibrate: workers {workers}: this machine has {os.cpu_count()} cores; each worker "
                               "is a process replaying the log, give at most a few per core")
    if not (isinstance(explained_within, (int, float)) and math.isfinite(explained_within) and explained_within > 0):
        raise CalibrationError(f"calibrate: explained_within must be a multiple of the noise floor > 0, got "
                               f"{explained_within!r}")
    if not (isinstance(resolution_mm, (int, float)) and math.isfinite(resolution_mm) and resolution_mm >= 0):
        raise CalibrationError(f"calibrate: resolution_mm must be millimetres >= 0, got {resolution_mm!r}")
    hw = log if isinstance(log, Log) else read_log(log)
    base = load_profile(profile)
    plist = parse_params(params, base, scene)
    fit = [p for p in plist if p.section != "feedback"]
    want_latency = any(p.section == "feedback" for p in plist)
    dt = tick_period(hw, physics_step)
    src = log_to_samples(hw, dt)
    notes = list(src.notes)
    if src.source == "q":
        notes.append("without commanded angles the twin follows the arm's measured joints, which already lag: "
                     "stiffness fitted to such a log comes out too high (the twin adds its own lag)")
    s = src.samples
    held = parse_holdout(holdout, s) if holdout is not None else None
    t_hw = src.t_log  # the rows on the replay's clock, jitter removed
    q_hw = hw.joints("q")
    q_target = np.stack([np.interp(s.t, t_hw, q_hw[:, j]) for j in range(N_JOINTS)], axis=1)
    t0 = time.monotonic()
    bar = Progress(max_replays, "calibrate", unit="replays", enabled=progress, stream=progress_stream)
    pool = ProcessPoolExecutor(max_workers=workers) if workers > 1 else None
    F = _Fit(fit, base, scene, s, physics_step, q_target, pool, bar, max_replays=max_replays,
             deadline=None if time_limit is None else t0 + time_limit, workers=workers)
    F.latency_ticks = 0 if want_latency else int(base.feedback.latency_ticks)
    kept = 0
    if held is not None:
        F.fit_only(~held.held)
        kept = min(1 + len(fit), max(0, max_replays - 2))  # the whole-log replay, then the held-out Jacobian
        F.max_replays -= kept
    try:
        with bar.heartbeat():
            res = _run(F, want_latency, t_hw, q_hw, dt, notes, explained_within, resolution_mm)
            F.max_replays += kept
            report = _cross_validate(F, held, res, explained_within, resolution_mm, notes) if held else None
        bar.finish(F.replays)  # the job ended inside its budget (or spent it): show it complete there
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    prof = profile_with(base, fit, res.values, F.latency_ticks)
    prof["name"] = f"{base.name}-fitted"
    prof["description"] = f"fitted to {hw.path} by rig calibrate"
    out = _result(F, plist, res, dt, prof, notes, t0)
    out.holdout = report
    if held is not None:
        out.traces["held"] = held.held
    return out


def _cross_validate(F: _Fit, held, res, ratio: float, resolution_mm: float, notes: list) -> dict | None:
    """The fitted twin over the whole log (one replay: the fit saw only its part), and the held-out report."""
    if F.fit:
        try:
            res.after = F.run([res.values])[0][0]
        except BudgetSpent as spent:
            notes.append(f"no cross-validation: the {spent.reason} budget was spent before the fitted twin "
                         "could be replayed over the held-out part")
            if len(res.after) != len(F.q_target):  # the fit's own joints cover its part only
                full = np.full(F.q_target.shape, np.nan)
                full[F.mask] = res.after
                res.after = full
            return None
    return holdout_report(F, held, res.values, res.before, res.after, res.floor, ratio, resolution_mm,
                          fitted_explained=res.explained)


def _run(F: _Fit, want_latency: bool, t_hw, q_hw, dt: float, notes: list, ratio: float, resolution_mm: float):
    """The replays of a calibration, as a namespace (``before``, ``after``, ``values``, ``std``, ``ident``,
    ``reasons``, ``floor``, ``explained``, ``missing``).

    The profile as given and, with torque limits to fit, the same with every
    limit out of reach (how much torque the log's motion asks of each joint),
    in one parallel batch; the latency from the first; the noise floor from
    the log; the grid stage; the local fit; the verdict; then either the
    identifiability tests or what is missing.
    """
    from types import SimpleNamespace

    from .compare import estimate_latency

    fit = F.fit
    n = len(fit)
    is_tau = np.array([p.key == "tau_max" for p in fit], dtype=bool)
    taus = np.flatnonzero(is_tau)
    start = np.array([p.start for p in fit])
    free = start.copy()
    free[taus] = [fit[i].upper for i in taus]
    first = [start, free] if taus.size else [start]
    if F.replays + len(first) > F.max_replays:
        what = "the profile as given" + (", and without torque limits" if taus.size else "")
        raise CalibrationError(f"calibrate: max_replays {F.max_replays} cannot pay for the first replays "
                               f"({len(first)}: {what})")
    runs = F.run(first, unclipped=[1] if taus.size else ())
    before, demand = runs[0][0], (runs[1][1][0] if taus.size else None)
    if want_latency:
        v_tw = np.gradient(before, dt, axis=0)
        v_hw = np.gradient(q_hw, t_hw, axis=0)
        if isinstance(F.mask, np.ndarray):  # a cross-validation: the held-out ticks say nothing of the latency
            v_tw[~F.mask] = 0.0
            v_hw[np.interp(t_hw, F.samples.t, (~F.mask).astype(float)) > 0.5] = 0.0
        shift, _, at_bound = estimate_latency(F.samples.t, v_tw, t_hw, v_hw, dt, 0.3)
        F.latency_ticks = max(0, int(round(shift / dt)))
        if at_bound:
            notes.append("latency estimate hit the search window (0.3 s); check the log's timing")
    floor, _ = noise_floor(F.q_target, dt)
    out = SimpleNamespace(before=before, after=before, values=start, std=np.full(n, np.nan), ident=[False] * n,
                          reasons=[""] * n, floor=floor, explained=True, missing=[])
    if not fit:
        if F.latency_ticks:
            try:
                out.after = F.run([start])[0][0]
            except BudgetSpent as spent:
                notes.append(f"the errors after are for no latency: the {spent.reason} budget was spent before "
                             f"the profile could be replayed with the estimated {F.latency_ticks} ticks")
        return out
    # kept back for the probes (two per parameter) or the missing-parameter search (up to nine), when the
    # budget is large enough to leave the fit some
    F.reserve = min(max(2 * n, 9), max(0, F.max_replays - F.replays - 2 * (n + 1)))
    try:
        f_start = F.resid(F.run([start])[0][0] if want_latency and F.latency_ticks else before)
    except BudgetSpent as spent:  # the latency's replay: without it, the start as replayed at no latency
        f_start, F.latency_ticks = F.resid(before), 0
        notes.append(f"the latency was left at 0: the {spent.reason} budget was spent")
    settled = _settled(F, floor, resolution_mm)
    grid_start, f_grid, grid_notes = basin_search(F, start, f_start, settled)
    notes += grid_notes
    local = _fit_values(F, grid_start, f_grid, demand, is_tau, settled)
    F.reserve = 0
    notes += local.notes
    out.values, out.reasons = local.values, local.reasons
    out.after = F.joints_of(local.f0)
    cup_after = rms_mm(local.f0[:F.cup_fit.size].reshape(-1, 3))
    out.explained = explained(cup_after, floor, ratio, resolution_mm)
    if out.explained:
        at_floor = settled(local.f0) is not None  # at the noise floor: no point can fit the log better
        out.std, out.ident = _judge(F, local.values, local.J, local.f0, local.active & ~local.pinned, is_tau,
                                    local.lo, local.hi, notes, out.reasons, at_floor=at_floor)
        out.ident = [bool(ok) and bool(a) for ok, a in zip(out.ident, local.active & ~local.pinned)]
        _leave_unpinned_limits(F, out, start, is_tau, notes)
        return out
    out.missing = missing_candidates(F, local.values, local.f0)
    notes.append(f"the model does not explain this log: the fitted suction-point RMS ({cup_after:.3g} mm) is "
                 f"over {ratio:g}x the log's noise floor ({max(floor, resolution_mm):.3g} mm); no parameter is "
                 "marked identifiable and no error bar is given")
    out.reasons = [r or "the model does not explain this log" for r in out.reasons]
    return out


def _settled(F: _Fit, floor: float, resolution_mm: float):
    """The search's stop: for a residual whose suction-point RMS is within ``SETTLED_WITHIN`` of the log's
    noise floor (no lower than ``resolution_mm``), what it fits, as a note; None for any other."""
    def settled(r) -> str | None:
        cup = rms_mm(r[:F.cup_fit.size].reshape(-1, 3))
        if explained(cup, floor, SETTLED_WITHIN, resolution_mm):
            return (f"fits the suction point to {cup:.3g} mm RMS, within {SETTLED_WITHIN:g}x the log's noise floor "
                    f"({max(floor, resolution_mm):.3g} mm): what is left is the log's noise")
        return None

    return settled


def _leave_unpinned_limits(F: _Fit, out, start, is_tau, notes: list) -> None:
    """A torque limit the fit lowered but the probes cannot pin down is not a value.

    The grid and the least squares may settle a limit just under its demand,
    where the fitted twin touches it; when raising it then changes nothing,
    the log says only that the limit is at least that. It is reported as not
    reached, and goes back to the profile's value where that is higher (a
    replay then gives the fitted twin's motion as written).
    """
    back = []
    for i in np.flatnonzero(is_tau):
        why = out.reasons[i]
        if out.ident[i] or not why.startswith(("the cost barely changes", "not moved by the log")):
            continue
        p, v = F.fit[i], float(out.values[i])
        kept = max(v, float(start[i]))
        out.reasons[i] = f"not reached: at least {v:.3g} N m (raising it changes nothing the log shows)"
        out.std[i] = np.nan  # no value, no error bar
        notes[:] = [n for n in notes if not n.startswith(f"{p.name}: reached")]
        notes.append(f"{p.name}: never reached as far as the log shows (raising it changes nothing: {why}); it "
                     f"is at least {v:.3g} N m and is left at {kept:.4g} N m, no value is reported")
        if kept > v:
            out.values[i] = kept
            back.append(i)
    if back:
        try:
            out.after = F.run([out.values])[0][0]
        except BudgetSpent as spent:
            notes.append(f"the errors after the fit are for the torque limits as fitted: the {spent.reason} "
                         "budget was spent before the profile's limits could be replayed")


def _result(F: _Fit, plist: list, res, dt: float, prof: dict, notes: list, t0: float) -> CalibrationResult:
    """Every parameter of ``plist`` (latency included) with its fitted value, and the errors before and after."""
    cup_t, q_target = F.cup_target, F.q_target
    # nan-aware: a cross-validation that could not replay the held-out part has the fitted part's joints only
    valid = lambda q: ~np.isnan(q).any(axis=1)  # noqa: E731
    rms = lambda q: rms_mm(fk(q[valid(q)])[:, :3, 3] - cup_t[valid(q)])  # noqa: E731
    jrms = lambda q: float(np.degrees(np.sqrt(np.mean((q[valid(q)] - q_target[valid(q)]) ** 2))))  # noqa: E731
    latency_ticks = F.latency_ticks
    cols = {"fit": [], "std": [], "ok": [], "why": [], "rep": []}
    it = iter(zip(res.values, res.std, res.ident, res.reasons))
    for p in plist:
        if p.section == "feedback":
            row = (latency_ticks * dt, 0.0, True, "from the velocities' cross-correlation", latency_ticks * dt)
        else:
            f, sd, ok, why = next(it)
            row = (f, sd, bool(ok), why, None if why.startswith(("not reached", "not checked")) else f)
        for k, v in zip(cols, row):
            cols[k].append(v)
    return CalibrationResult(params=plist, start=np.array([p.start for p in plist]), fitted=np.array(cols["fit"]),
                             identifiable=cols["ok"], std_error=np.array(cols["std"], dtype=float),
                             latency_s=latency_ticks * dt, latency_ticks=latency_ticks,
                             cup_rms_before_mm=rms(res.before), cup_rms_after_mm=rms(res.after),
                             joint_rms_before_deg=jrms(res.before), joint_rms_after_deg=jrms(res.after),
                             replays=F.replays, wall_time=time.monotonic() - t0, profile=prof, notes=notes,
                             reasons=cols["why"], noise_floor_mm=res.floor, explained=res.explained,
                             missing=res.missing, reported=cols["rep"],
                             traces={"t": F.samples.t, "log": q_target, "start": res.before, "fitted": res.after})


__all__ = ["calibrate", "CalibrationResult", "CalibrationError", "Param", "parse_params", "profile_with",
           "write_profile", "error_bars", "CONFOUNDED"]
