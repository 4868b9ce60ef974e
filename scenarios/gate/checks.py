"""The CI smoothness gate: limits, jerk, velocity continuity, stalls, SPARC.

``rig check`` calls :func:`check_plan` (a plan or its samples, no
simulation) or :func:`check_log` (a run log: the commanded ``q_cmd`` and the
measured ``q``). Each returns a :class:`GateReport` holding one
:class:`Finding` per check and segment (or join, or movement), a readable
:meth:`GateReport.text`, and :meth:`GateReport.to_junit` for CI systems.

Checks (bounds in :class:`GateBounds`; details and references in
``docs/smoothness.md``):

``position_limit``, ``velocity_limit``, ``acceleration_limit``
    The lab's differenced limit check, :func:`planner.limits.check_limits`
    (not re-implemented here), reported per segment.
``jerk_peak``, ``jerk_rms``
    Jerk by one more difference of the lab's differenced acceleration,
    ``j_k = (a_k - a_{k-1}) / dt`` (the third difference of positions; none
    for the first three samples), peak and RMS per segment (worst joint).
``velocity_continuity``
    At every segment join: the joint velocity extrapolated to the join
    time from the two differenced velocities on each side; the jump between
    the two sides (worst joint, deg/s). Ordinary acceleration does not count
    as a jump, a step in the velocity does.
``stall``
    Suction-point speed (FK of the checked joints) must stay above a bound
    within a window around every join that must not stop: the seed's A
    (whatever segment leads into ``A=>B``) and B (whatever leaves it), and
    inside ``A=>B``. Joins into and out of the dwells ``grip``/``release``,
    the lift and lay points and the ends of the plan may stop.
``oscillation``
    In a window around every join that must not stop, and inside ``A=>B``:
    how often a joint turns back (its velocity swings from above
    ``+oscillation_speed_deg_s`` to below ``-oscillation_speed_deg_s`` or back),
    worst joint. One turn is allowed (a planned one); back and forth is the
    arm shaking (the seed's "stop and shake", failure 3.1).
``sparc`` (gating) and ``ldlj`` (reported)
    Smoothness of each movement (a run of non-dwell segments between stops):
    SPARC, the spectral arc length of the speed profile (Balasubramanian,
    Melendez-Calderon, Roby-Brami, Burdet, 2015, "On the analysis of movement
    smoothness", J NeuroEng Rehabil 12:112), and the log dimensionless jerk
    (Hogan and Sternad, 2009, "Sensitivity of smoothness measures to movement
    duration, amplitude, and arrests", J Motor Behavior 41(6):529-534).

Measured data: positions are smoothed with a Gaussian kernel of
``GateBounds.measured_smoothing_s`` (50 ms by default) before differencing,
because three differences of a noisy encoder reading are noise. The
commanded data gate; of the measured findings the stall and the oscillation
gate too (``check_log(..., measured="motion")``, the default: what the arm did
at A and B), the others are reported (``measured="gate"``: all gate). The
oscillation check reads the measured positions smoothed with the lighter
``GateBounds.oscillation_smoothing_s`` (20 ms), which keeps a shake of a few Hz.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from planner import DEFAULT_ARM, N_JOINTS, ArmModel, fk
from planner.limits import check_limits, differenced

from .bounds import DWELL_SEGMENTS, NO_STOP_JOINS, NO_STOP_SEGMENTS, GateBounds  # noqa: F401
from .errors import GateError
from .measures import differenced_jerk, ldlj, smooth, sparc, turn_backs
from .report import Finding, GateReport

_LINE_ENDS = {"A=>B": ("A", "B")}

CHECKS = ("position_limit", "velocity_limit", "acceleration_limit", "jerk_peak", "jerk_rms",
          "velocity_continuity", "stall", "oscillation", "sparc", "ldlj")
MEASURED_MODES = ("motion", "report", "gate", "skip")
#: The measured checks that gate in ``measured="motion"``: whether the arm stopped or shook where it must not.
MOTION_CHECKS = ("stall", "oscillation")


def _runs(labels, block):
    """Contiguous runs of (block, label): list of ``(label, block, i0, i1)`` (inclusive)."""
    k = len(labels)
    change = np.ones(k, bool)
    change[1:] = (labels[1:] != labels[:-1]) | (block[1:] != block[:-1])
    starts = np.flatnonzero(change)
    ends = np.append(starts[1:] - 1, k - 1)
    return [(str(labels[i]), int(block[i]), int(i), int(e)) for i, e in zip(starts, ends)]


@dataclass(frozen=True)
class _Series:
    """The validated input of :func:`check_samples` and what several checks share.

    ``runs``: contiguous runs of (block, label), see :func:`_runs`;
    ``cup_speed``: suction-point speed (mm/s) per sample; ``motion_q``: the
    positions the oscillation check reads; ``source`` and ``gating`` label
    every finding.
    """

    t: np.ndarray
    q: np.ndarray
    labels: np.ndarray
    block: np.ndarray
    dt: float
    cup: np.ndarray
    bounds: GateBounds
    source: str
    gating: bool
    runs: list
    cup_speed: np.ndarray
    motion_q: np.ndarray

    def finding(self, **kw) -> Finding:
        return Finding(source=self.source, gating=self.gating, **kw)


def _series(t, q, segment_labels, dt, bounds: GateBounds, block, source: str, gating: bool, cup,
            motion_q=None) -> _Series:
    """Check the shapes and values of :func:`check_samples`' arguments; raise :class:`GateError` naming the bad one."""
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if t.ndim != 1 or t.size < 4:
        raise GateError(f"check_samples(t): expected (K,) times with K >= 4, got shape {t.shape}")
    if q.shape != (t.size, N_JOINTS):
        raise GateError(f"check_samples(q): expected shape ({t.size}, {N_JOINTS}), got {q.shape}")
    if not np.all(np.isfinite(q)) or not np.all(np.isfinite(t)):
        i = int(np.argmax(~np.isfinite(q).all(1) | ~np.isfinite(t)))
        raise GateError(f"check_samples: non-finite value at sample {i} (t={t[i]})")
    labels = np.asarray(segment_labels, dtype=object)
    if labels.shape != t.shape:
        raise GateError(f"check_samples(segment_labels): expected {t.size} labels, got shape {labels.shape}")
    labels = np.array(["" if x is None or (isinstance(x, float) and math.isnan(x)) else str(x)
                       for x in labels], dtype=object)
    blk = np.ones(t.size, int) if block is None else np.asarray(block).astype(int)
    if blk.shape != t.shape:
        raise GateError(f"check_samples(block): expected {t.size} values, got shape {blk.shape}")
    dt = float(np.median(np.diff(t))) if dt is None else float(dt)
    if not dt > 0:
        raise GateError(f"check_samples(dt): control period must be > 0 s, got {dt}")
    cup = fk(q, bounds.arm)[:, :3, 3] if cup is None else np.asarray(cup, dtype=float)
    cup_speed = np.linalg.norm(np.gradient(cup, dt, axis=0), axis=1) * 1000.0
    motion_q = q if motion_q is None else np.asarray(motion_q, dtype=float)
    if motion_q.shape != q.shape:
        raise GateError(f"check_samples(motion_q): expected shape {q.shape}, got {motion_q.shape}")
    return _Series(t=t, q=q, labels=labels, block=blk, dt=dt, cup=cup, bounds=bounds, source=source,
                   gating=gating, runs=_runs(labels, blk), cup_speed=cup_speed, motion_q=motion_q)


def check_samples(t, q, segment_labels, dt: float | None = None, arm: ArmModel = DEFAULT_ARM, *,
                  bounds: GateBounds | None = None, block=None, source: str = "plan",
                  gating: bool = True, cup=None, motion_q=None) -> GateReport:
    """Run every check on joint positions ``q`` ``(K, 6)`` (rad) at times ``t`` ``(K,)`` (s).

    ``segment_labels``: ``(K,)`` segment name per sample; ``block``: ``(K,)``
    block numbers (1-based; default all 1); ``dt``: the control period (s;
    default the median step of ``t``); ``arm``: used when ``bounds`` is not
    given; ``cup``: ``(K, 3)`` suction-point positions (m; default FK of
    ``q``); ``motion_q``: ``(K, 6)`` positions for the oscillation check
    (default ``q``; :func:`check_log` gives the lightly smoothed measured
    joints); ``source`` and ``gating`` label the findings.

    Findings come per segment (limits, then jerk), then per join (velocity
    continuity), then the stalls, the oscillations, then per movement (SPARC,
    then LDLJ).
    """
    bounds = bounds if bounds is not None else GateBounds(arm=arm)
    s = _series(t, q, segment_labels, dt, bounds, block, source, gating, cup, motion_q)
    F = []
    violations = _limit_violations_by_run(s)
    v, a = differenced(s.q, s.dt)
    vd, ad = np.degrees(np.abs(v)), np.degrees(np.abs(a))
    jerk = np.degrees(np.abs(differenced_jerk(s.q, s.dt)))
    for r, run in enumerate(s.runs):
        F += _limit_findings(s, run, violations, r, vd, ad)
        F += _jerk_findings(s, run, jerk)
    F += _continuity_findings(s)
    F += _stall_findings(s)
    F += _oscillation_findings(s)
    for mv in _movements(s):
        F += _sparc_findings(s, mv)
        F += _ldlj_findings(s, mv)
    return GateReport(findings=F, bounds=bounds)


_LIMIT_CHECK_OF = {"position": "position_limit", "velocity": "velocity_limit", "acceleration": "acceleration_limit"}


def _limit_violations_by_run(s: _Series) -> dict:
    """The lab's limit check (:func:`planner.limits.check_limits`) on the series: its violations by
    ``(run index, check)``."""
    names = sorted(set(s.labels.tolist()))
    index = np.array([names.index(x) for x in s.labels])
    by_run: dict = {}
    for vi in check_limits(s.t, s.q, s.dt, s.bounds.arm, names, index, s.block):
        k = int(np.argmin(np.abs(s.t - vi.time)))
        r = next(i for i, (_, _, i0, i1) in enumerate(s.runs) if i0 <= k <= i1)
        by_run.setdefault((r, _LIMIT_CHECK_OF[vi.kind]), []).append(vi)
    return by_run


def _limit_findings(s: _Series, run, violations: dict, r: int, vd, ad) -> list:
    """Position, velocity and acceleration limits on one run: every violation the lab's check found
    there, or the closest approach to the limit when none (``vd``, ``ad``: ``|v|``, ``|a|`` in deg)."""
    lab, b, i0, i1 = run
    sl = slice(i0, i1 + 1)
    arm = s.bounds.arm
    qmin, qmax = np.degrees(arm.q_min), np.degrees(arm.q_max)
    vmax, amax = np.degrees(arm.v_max), np.degrees(arm.a_max)
    qd_deg = np.degrees(s.q)
    out = []
    for check in ("position_limit", "velocity_limit", "acceleration_limit"):
        found = violations.get((r, check))
        if found:
            for vi in found:
                out.append(s.finding(check=check, segment=lab, block=b, joint=vi.joint + 1, time=vi.time,
                                     value=float(np.degrees(abs(vi.value))), bound=float(np.degrees(abs(vi.limit))),
                                     passed=False,
                                     detail=f"{vi.samples} samples over limit, {vi.start:.3f}-{vi.end:.3f} s"))
            continue
        if check == "position_limit":
            margin = np.minimum(qmax - qd_deg[sl], qd_deg[sl] - qmin)
            k, j = np.unravel_index(np.argmin(margin), margin.shape)
            val = qd_deg[i0 + k, j]
            out.append(s.finding(check=check, segment=lab, block=b, joint=int(j) + 1, time=float(s.t[i0 + k]),
                                 value=float(abs(val)), bound=float(abs(qmax[j] if val > 0 else qmin[j])),
                                 passed=True))
        else:
            arr, lim = (vd, vmax) if check == "velocity_limit" else (ad, amax)
            ratio = arr[sl] / lim
            k, j = np.unravel_index(np.argmax(ratio), ratio.shape)
            out.append(s.finding(check=check, segment=lab, block=b, joint=int(j) + 1, time=float(s.t[i0 + k]),
                                 value=float(arr[i0 + k, j]), bound=float(lim[j]), passed=True))
    return out


def _jerk_findings(s: _Series, run, jerk_deg) -> list:
    """Peak and RMS jerk on one run (worst joint); ``jerk_deg``: ``|jerk|`` in deg/s^3."""
    lab, b, i0, i1 = run
    js = jerk_deg[i0:i1 + 1]
    k, j = np.unravel_index(np.argmax(js), js.shape)
    peak = float(js[k, j])
    rms = np.sqrt(np.mean(js ** 2, axis=0))
    jr = int(np.argmax(rms))
    return [s.finding(check="jerk_peak", segment=lab, block=b, joint=int(j) + 1, time=float(s.t[i0 + k]),
                      value=peak, bound=s.bounds.jerk_peak_deg_s3, passed=peak <= s.bounds.jerk_peak_deg_s3),
            s.finding(check="jerk_rms", segment=lab, block=b, joint=jr + 1, time=None, value=float(rms[jr]),
                      bound=s.bounds.jerk_rms_deg_s3, passed=float(rms[jr]) <= s.bounds.jerk_rms_deg_s3)]


def _continuity_findings(s: _Series) -> list:
    """Velocity continuity at every join: each side's differenced velocity extrapolated to the join."""
    u = np.degrees(np.diff(s.q, axis=0) / s.dt)  # u[m-1] is the velocity over samples (m-1, m)
    K = s.t.size
    bound = s.bounds.join_velocity_jump_deg_s
    out = []
    for (la, ba, _, _), (lb, bb, k, _) in zip(s.runs[:-1], s.runs[1:]):
        if k < 2 or k + 2 > K - 1:
            continue
        left = 1.5 * u[k - 1] - 0.5 * u[k - 2]
        right = 1.5 * u[k] - 0.5 * u[k + 1]
        jump = np.abs(right - left)
        j = int(np.argmax(jump))
        out.append(s.finding(check="velocity_continuity", segment=f"{la} | {lb}", block=bb, joint=j + 1,
                             time=float(s.t[k]), value=float(jump[j]), bound=bound, passed=float(jump[j]) <= bound,
                             detail=f"joint{j + 1} velocity {left[j]:+.2f} deg/s before, "
                                    f"{right[j]:+.2f} deg/s after"))
    return out


def _no_stop_point(bounds: GateBounds, la: str, lb: str) -> str | None:
    """What the arm passes at the join ``la | lb`` when it must not stop there (None: it may stop)."""
    no_stop = {(x[0], x[1]): x[2] for x in bounds.no_stop_joins}
    if (la, lb) in no_stop:
        return no_stop[(la, lb)]
    if lb in bounds.no_stop_segments:
        return _LINE_ENDS.get(lb, (f"the start of {lb}",))[0]
    if la in bounds.no_stop_segments:
        return _LINE_ENDS.get(la, (None, f"the end of {la}"))[-1]
    return None


def _no_stop_windows(s: _Series, w: float) -> list:
    """``(name, block, mask, what)``: a window of half-width ``w`` around every join that must not stop,
    and the inside of every no-stop segment longer than two windows (``w`` from each end)."""
    t = s.t
    windows = []
    for (la, ba, _, _), (lb, bb, k, _) in zip(s.runs[:-1], s.runs[1:]):
        point = _no_stop_point(s.bounds, la, lb)
        if point is None or ba != bb:
            continue
        windows.append((f"{la} | {lb}", bb, np.abs(t - t[k]) <= w + 1e-9, f"the arm must not stop at {point}"))
    for lab, b, i0, i1 in s.runs:
        if lab in s.bounds.no_stop_segments and t[i1] - t[i0] > 2 * w:
            m = np.zeros(t.size, bool)
            m[i0:i1 + 1] = (t[i0:i1 + 1] > t[i0] + w) & (t[i0:i1 + 1] < t[i1] - w)
            windows.append((lab, b, m, f"the arm must not stop inside {lab}"))
    return windows


def _stall_findings(s: _Series) -> list:
    """Suction-point speed in every no-stop window (:func:`_no_stop_windows`): its slowest sample, one
    finding each."""
    t = s.t
    joint_speed = np.degrees(np.abs(np.gradient(s.q, s.dt, axis=0))).max(axis=1)
    out = []
    bound = s.bounds.stall_cup_speed_mm_s
    for name, block_no, m, what in _no_stop_windows(s, s.bounds.stall_window_s):
        idx = np.flatnonzero(m)
        if idx.size == 0:
            continue
        i = idx[np.argmin(s.cup_speed[idx])]
        val = float(s.cup_speed[i])
        out.append(s.finding(check="stall", segment=name, block=block_no, joint=None, time=float(t[i]), value=val,
                             bound=bound, passed=val >= bound,
                             detail=f"{what}; fastest joint {joint_speed[i]:.2f} deg/s there"))
    return out


def _oscillation_findings(s: _Series) -> list:
    """How often each joint turns back in every no-stop window (``oscillation_window_s``), worst joint:
    one finding per window."""
    b = s.bounds
    v = np.degrees(np.gradient(s.motion_q, s.dt, axis=0))
    out = []
    for name, block_no, m, what in _no_stop_windows(s, b.oscillation_window_s):
        idx = np.flatnonzero(m)
        if idx.size < 3:
            continue
        n = turn_backs(v[idx], b.oscillation_speed_deg_s)
        j = int(np.argmax(n))
        swing = float(np.abs(v[idx, j]).max())
        out.append(s.finding(check="oscillation", segment=name, block=block_no, joint=j + 1, time=float(s.t[idx[0]]),
                             value=float(n[j]), bound=float(b.oscillation_turns_max),
                             passed=n[j] <= b.oscillation_turns_max,
                             detail=f"joint{j + 1} turns back {n[j]} times (swings beyond +-"
                                    f"{b.oscillation_speed_deg_s:g} deg/s, up to {swing:.1f} deg/s) within "
                                    f"{b.oscillation_window_s:g} s; {what}"))
    return out


def _movements(s: _Series) -> list:
    """The movements: non-dwell runs chained until a dwell or a stop, each a list of run indices; only
    those of more than 10 samples that reach twice the stall speed (the others are not movements)."""
    w = s.bounds.stall_window_s
    movements, cur = [], []
    for r, (lab, b, i0, i1) in enumerate(s.runs):
        if lab in s.bounds.dwell_segments:
            if cur:
                movements.append(cur)
            cur = []
            continue
        if cur:
            near = np.abs(s.t - s.t[i0]) <= w + 1e-9
            if s.cup_speed[near].min() < s.bounds.stall_cup_speed_mm_s:
                movements.append(cur)
                cur = []
        cur.append(r)
    if cur:
        movements.append(cur)
    out = []
    for mv in movements:
        i0, i1 = s.runs[mv[0]][2], s.runs[mv[-1]][3]
        if i1 - i0 < 10 or s.cup_speed[i0:i1 + 1].max() < 2 * s.bounds.stall_cup_speed_mm_s:
            continue
        out.append(mv)
    return out


def _movement_span(s: _Series, mv) -> tuple:
    """``(name, block, i0, i1)`` of a movement: its segment names joined by ``+``, first and last sample."""
    return " + ".join(s.runs[r][0] for r in mv), s.runs[mv[0]][1], s.runs[mv[0]][2], s.runs[mv[-1]][3]


def _sparc_findings(s: _Series, mv) -> list:
    """SPARC of the suction-point speed over one movement (gating)."""
    name, b, i0, i1 = _movement_span(s, mv)
    sp = s.cup_speed[i0:i1 + 1]
    val = sparc(sp, 1.0 / s.dt, fc=s.bounds.sparc_fc_hz, amp_th=s.bounds.sparc_amp_th)
    return [s.finding(check="sparc", segment=name, block=b, joint=None, time=float(s.t[i0]), value=val,
                      bound=s.bounds.sparc_min, passed=val >= s.bounds.sparc_min,
                      detail=f"cup speed over {s.t[i1] - s.t[i0]:.2f} s, peak {sp.max():.0f} mm/s")]


def _ldlj_findings(s: _Series, mv) -> list:
    """LDLJ of the suction-point path over one movement (reported unless ``ldlj_min`` is set)."""
    name, b, i0, i1 = _movement_span(s, mv)
    val = ldlj(s.cup[i0:i1 + 1], s.dt)
    return [s.finding(check="ldlj", segment=name, block=b, joint=None, time=float(s.t[i0]), value=val,
                      bound=s.bounds.ldlj_min, passed=s.bounds.ldlj_min is None or val >= s.bounds.ldlj_min)]


def check_plan(plan, bounds: GateBounds | None = None, control_period: float = 0.01) -> GateReport:
    """Check a :class:`planner.Plan` (sampled at ``control_period``) or :class:`planner.Samples`."""
    from planner import Plan, Samples

    if isinstance(plan, Plan):
        s = plan.sample(control_period)
        arm = plan.arm
    elif isinstance(plan, Samples):
        s, arm = plan, DEFAULT_ARM
    else:
        raise GateError(f"check_plan(plan): expected a Plan or Samples, got {type(plan).__name__}")
    bounds = bounds if bounds is not None else GateBounds(arm=arm)
    rep = check_samples(s.t, s.q, s.labels, s.control_period, bounds=bounds, block=s.block, source="plan")
    rep.name = "smoothness"
    return rep


def check_log(log, bounds: GateBounds | None = None, *, measured: str = "motion") -> GateReport:
    """Check a run log: commanded ``q_cmd`` (gating) and measured ``q`` (smoothed first).

    ``measured``: ``"motion"`` (default: the measured stall and oscillation
    findings gate, the others are in the report and the JUnit file but do not
    fail the gate), ``"report"`` (no measured finding gates), ``"gate"``
    (all do), ``"skip"`` (not checked). A log without ``q_cmd`` columns is
    checked on ``q`` alone, and then ``q`` gates.
    """
    if measured not in MEASURED_MODES:
        raise GateError(f"check_log(measured): expected one of {list(MEASURED_MODES)}, got {measured!r}")
    bounds = bounds if bounds is not None else GateBounds()
    df = log.df
    name = str(getattr(log, "path", "log"))
    t = log.t
    if t.size < 4:
        raise GateError(f"{name}: a log needs at least 4 rows to be checked, got {t.size}")
    if "segment" in df.columns:
        labels = df["segment"].astype(object).where(df["segment"].notna(), "").to_numpy(object)
    else:
        labels = np.full(t.size, "", dtype=object)
    if "block" in df.columns:
        b = df["block"].to_numpy(float)
        block = np.where(np.isfinite(b), b, 0).astype(int)
    else:
        block = np.zeros(t.size, int)
    dt = float(np.median(np.diff(t)))
    jitter = float(np.max(np.abs(np.diff(t) - dt)))
    notes = []
    if jitter > 0.1 * dt:
        notes.append(f"time steps vary by up to {jitter * 1000:.1f} ms around {dt * 1000:.1f} ms; "
                     "the differenced checks assume a fixed period")
    findings = []
    has_cmd = log.has(*[f"q_cmd_{j}" for j in range(1, N_JOINTS + 1)])
    if has_cmd:
        q_cmd = log.joints("q_cmd")
        bad = ~np.isfinite(q_cmd).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise GateError(f"{name}: row {i} (line {i + 2}): q_cmd holds an empty or non-finite value")
        findings += check_samples(t, q_cmd, labels, dt, bounds=bounds, block=block, source="commanded").findings
    else:
        notes.append("no q_cmd columns: the measured q gates")
    if measured != "skip" or not has_cmd:
        qm = log.joints("q")
        qs = smooth(qm, dt, bounds.measured_smoothing_s)
        gating = measured == "gate" or not has_cmd
        found = check_samples(t, qs, labels, dt, bounds=bounds, block=block, source="measured", gating=gating,
                              motion_q=smooth(qm, dt, bounds.oscillation_smoothing_s)).findings
        if measured == "motion" and not gating:
            found = [dataclasses.replace(f, gating=True) if f.check in MOTION_CHECKS else f for f in found]
        findings += found
        which = ("gate" if gating else "stall and oscillation gate, the others are reported only"
                 if measured == "motion" else "are reported only")
        notes.append(f"measured q smoothed with a {bounds.measured_smoothing_s * 1000:.0f} ms Gaussian before "
                     f"differencing ({bounds.oscillation_smoothing_s * 1000:.0f} ms for the oscillation check); "
                     f"measured findings {which}")
    return GateReport(findings=findings, bounds=bounds, name="smoothness", notes=notes)
