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

The modules: :mod:`.calibrate_params` (the parameter names and their
ranges), :mod:`.calibrate_fit` (the replays, the residual, least squares,
the torque-limit grid), :mod:`.calibrate_stats` (error bars and the
identifiability tests) and :mod:`.calibrate_profile` (the fitted profile,
written as TOML); this one runs a calibration and reports it.
"""
from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner import N_JOINTS, fk

from ..progress import Progress
from .calibrate_fit import _Fit, _fit_values
from .calibrate_params import CalibrationError, Param, parse_params
from .calibrate_profile import profile_with, write_profile
from .calibrate_stats import CONFOUNDED, error_bars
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


def calibrate(log: Log | str | Path, params, *, profile="nominal", scene=None, physics_step: float = 0.001,
              workers: int = 2, max_replays: int = 150, progress: bool = True) -> CalibrationResult:
    """Fit ``params`` (see the module docstring) so the twin's replay matches the log's measured motion."""
    from twin.profile import load_profile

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
    try:
        before, fitted, std, ident, after = _run(F, want_latency, t_hw, q_hw, dt, max_replays, notes)
        bar.finish(F.replays)  # the fit converged inside its budget (or spent it)
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    prof = profile_with(base, fit, fitted, F.latency_ticks)
    prof["name"] = f"{base.name}-fitted"
    prof["description"] = f"fitted to {hw.path} by rig calibrate"
    return _result(F, plist, (fitted, std, ident), dt, before, after, prof, notes, t0)


def _run(F: _Fit, want_latency: bool, t_hw, q_hw, dt: float, max_replays: int, notes: list) -> tuple:
    """The replays of a calibration: ``(q_before, fitted, std_error, identifiable, q_after)``.

    The profile as given and, with torque limits to fit, the same with every
    limit out of reach (how much torque the log's motion asks of each joint),
    in one parallel batch; the latency from the first; then the fit.
    """
    from .compare import estimate_latency

    fit = F.fit
    is_tau = np.array([p.key == "tau_max" for p in fit], dtype=bool)
    taus = np.flatnonzero(is_tau)
    start = np.array([p.start for p in fit])
    free = start.copy()
    free[taus] = [fit[i].upper for i in taus]
    if taus.size:
        (before, _), (_, demand) = F.run([start, free])
    else:
        (before, _), demand = F.run([start])[0], None
    if want_latency:
        v_tw = np.gradient(before, dt, axis=0)
        v_hw = np.gradient(q_hw, t_hw, axis=0)
        shift, _, at_bound = estimate_latency(F.samples.t, v_tw, t_hw, v_hw, dt, 0.3)
        F.latency_ticks = max(0, int(round(shift / dt)))
        if at_bound:
            notes.append("latency estimate hit the search window (0.3 s); check the log's timing")
    if fit:
        fitted, std, ident, after, fit_notes = _fit_values(F, start, demand, is_tau, max_replays)
        notes += fit_notes
    else:
        fitted, std, ident = np.array([]), np.array([]), []
        after = F.run([start])[0][0] if F.latency_ticks else before
    return before, fitted, std, ident, after


def _result(F: _Fit, plist: list, fitted_std_ident: tuple, dt: float, before, after, prof: dict, notes: list,
            t0: float) -> CalibrationResult:
    """Every parameter of ``plist`` (latency included) with its fitted value, and the errors before and after."""
    cup_t, q_target = F.cup_target, F.q_target
    rms = lambda q: float(np.sqrt(np.mean(np.sum((fk(q)[:, :3, 3] - cup_t) ** 2, axis=1)))) * 1000  # noqa: E731
    jrms = lambda q: float(np.degrees(np.sqrt(np.mean((q - q_target) ** 2))))  # noqa: E731
    latency_ticks = F.latency_ticks
    all_start = [p.start for p in plist]
    all_fit, all_std, all_ok, it = [], [], [], iter(zip(*fitted_std_ident))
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
    return CalibrationResult(params=plist, start=np.array(all_start), fitted=np.array(all_fit),
                             identifiable=all_ok, std_error=np.array(all_std), latency_s=latency_ticks * dt,
                             latency_ticks=latency_ticks, cup_rms_before_mm=rms(before), cup_rms_after_mm=rms(after),
                             joint_rms_before_deg=jrms(before), joint_rms_after_deg=jrms(after), replays=F.replays,
                             wall_time=time.monotonic() - t0, profile=prof, notes=notes)


__all__ = ["calibrate", "CalibrationResult", "CalibrationError", "Param", "parse_params", "profile_with",
           "write_profile", "error_bars", "CONFOUNDED"]
