"""Replay a log (hardware or twin) against the twin and say where they disagree.

The twin is driven with the log's commanded trajectory at the log's own
timing: the commands are interpolated onto the twin's control ticks (the
log's median period, rounded to whole physics steps), suction follows the
log, and the state machine streams them exactly as it streams a plan. When
the log has no commands the measured trajectory is used instead, and the
result says so. Then :func:`scenarios.logs.compare.compare_logs` tells the two
apart per joint, at the suction point and per state.

Measured joints carry encoder noise, and differencing it twice for the
acceleration turns a 0.05 deg noise into thousands of deg/s^2. So measured
joints are smoothed before they drive the twin (:func:`smooth_measured`):
a Savitzky-Golay filter, cubic, over ``SMOOTH_WINDOW_S`` (a moving
least-squares cubic fit; it keeps the shape of a move, peaks included). It is
applied centred on each tick: a causal filter of the same width would lag
the motion by half its window (75 ms), and centring it compensates that lag
exactly (zero phase). Commanded angles are never smoothed.

What the hardware did is a fact: the lab's joint-limit check on a replay is
a report (:attr:`ReplayResult.breaches`, listed by ``rig replay``), and only
``check_limits=True`` (``rig replay --check-limits``) refuses a log that
breaks a limit, as ``rig run`` refuses such a plan.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner import N_JOINTS, Samples
from planner.limits import check_limits as lab_limits, raise_if_violated

from .compare import MAX_GRID_PER_ROW, CompareResult, compare_logs, largest_gap
from ..errors import ScenarioError
from .format import Log, read_log
from .record import record


#: The smoothing window of measured joints (s): a cubic fit over it follows a 0.6 s rest-to-rest move
#: to within 0.05 deg, and divides the acceleration that white encoder noise differences into by about
#: twelve (tests/scenarios/logs/test_replay_source.py measures both).
SMOOTH_WINDOW_S = 0.15
#: The cubic of the Savitzky-Golay filter.
SMOOTH_ORDER = 3


class ReplayError(ScenarioError):
    """A log cannot be replayed (too short, no usable trajectory, ...)."""


@dataclass
class ReplaySource:
    """The trajectory taken from a log for the twin: ``samples`` and which columns fed it."""

    samples: Samples
    source: str  # "q_cmd" or "q"
    suction_source: str | None
    t0: float
    #: the log's rows on the replay's clock (s from the first row), jitter removed if it was
    t_log: np.ndarray
    notes: list = field(default_factory=list)

    def reference(self, log: Log) -> Log:
        """``log`` with its rows on the same clock as the replay (jitter removed), for comparing with it."""
        return Log(log.df.assign(t=self.t0 + self.t_log), log.meta, log.path)


def tick_period(log: Log, physics_step: float = 0.001) -> float:
    """The twin's control period for a log: its median period, a whole number of physics steps."""
    t = log.t
    if t.size < 3:
        raise ReplayError(f"{log.path}: {t.size} rows; a replay needs at least 3")
    med = float(np.median(np.diff(t)))
    if med < physics_step / 2:
        raise ReplayError(f"{log.path}: its rows come every {med:.3g} s (the median), under half the twin's "
                          f"physics step ({physics_step * 1000:g} ms): are its times in seconds? (rig import "
                          "--time-unit)")
    n = max(1, int(round(med / physics_step)))
    return n * physics_step


def regular_times(t: np.ndarray, gap_factor: float = 3.0) -> tuple[np.ndarray, float]:
    """Timestamps with their jitter removed: a straight line through each gap-free stretch.

    A logger stamps samples a little early or late, but the samples were taken
    on a fixed tick; interpolating commands at the jittered stamps would turn
    the jitter into acceleration noise. Gaps (steps over ``gap_factor`` times
    the median) are kept: each stretch between them gets its own line.
    Returns the regular times and the largest correction (s).
    """
    t = np.asarray(t, dtype=float)
    if t.size < 3:
        return t.copy(), 0.0
    dt = np.diff(t)
    breaks = np.flatnonzero(dt > gap_factor * np.median(dt)) + 1
    out = np.empty_like(t)
    for a, b in zip(np.r_[0, breaks], np.r_[breaks, t.size]):
        i = np.arange(b - a, dtype=float)
        if b - a >= 3:
            slope, icpt = np.polyfit(i, t[a:b], 1)
            out[a:b] = icpt + slope * i
        else:
            out[a:b] = t[a:b]
    return out, float(np.max(np.abs(out - t)))


def smooth_measured(q: np.ndarray, control_period: float, window_s: float = SMOOTH_WINDOW_S) -> np.ndarray:
    """Measured joints ``(K, 6)`` on a fixed period, smoothed by the centred cubic Savitzky-Golay filter of the
    module docstring (``window_s`` long, an odd number of ticks; a log shorter than that is left as it is)."""
    from scipy.signal import savgol_filter

    n = int(round(window_s / control_period)) | 1  # odd
    if n <= SMOOTH_ORDER + 1 or q.shape[0] < n:
        return q.copy()
    return savgol_filter(q, n, SMOOTH_ORDER, axis=0, mode="interp")


def log_to_samples(log: Log, control_period: float, *, prefer: str = "q_cmd") -> ReplaySource:
    """Resample a log's trajectory onto a fixed control period (linear in time; suction and labels from the
    row nearest each tick); measured joints are then smoothed (:func:`smooth_measured`).

    Jittered timestamps are regularised first (:func:`regular_times`) when
    the jitter is under a third of the period; the result says by how much.
    """
    df = log.df
    notes = []
    source = prefer if log.has(*[f"{prefer}_{j}" for j in range(1, N_JOINTS + 1)]) else "q"
    if source != prefer:
        notes.append(f"the log has no {prefer} columns: the twin is driven with the measured joints (q)")
    t_log = log.t - log.t[0]
    t_reg, fix = regular_times(t_log)
    if 0 < fix < control_period / 3:
        t_log = t_reg - t_reg[0]
        notes.append(f"timestamps jittered by up to {fix * 1000:.2f} ms were put on their regular tick")
    q_log = log.joints(source)
    ticks = int(round(t_log[-1] / control_period)) + 1  # the last row's tick too
    if ticks > MAX_GRID_PER_ROW * t_log.size + 1000:
        raise ReplayError(f"{log.path}: {largest_gap(log.t)} in a log of {t_log.size} rows ticking every "
                          f"{control_period * 1000:.4g} ms: the twin would run {t_log[-1]:.6g} s ({ticks} ticks) "
                          "through it; cut the log at the gap")
    t = np.arange(ticks) * control_period
    q = np.stack([np.interp(t, t_log, q_log[:, j]) for j in range(N_JOINTS)], axis=1)
    if source == "q":
        q = smooth_measured(q, control_period)
        notes.append(f"the measured joints were smoothed (centred cubic Savitzky-Golay over "
                     f"{SMOOTH_WINDOW_S * 1000:.0f} ms, no lag) before driving the twin")
    qd = np.gradient(q, control_period, axis=0)
    qdd = np.gradient(qd, control_period, axis=0)
    # suction and labels: the row nearest each tick (a regularised row may sit a few us after its tick,
    # and taking the row before would switch the suction a whole tick late)
    held = np.clip(np.searchsorted(t_log, t + 0.5 * control_period, side="right") - 1, 0, len(t_log) - 1)
    suction_col = next((c for c in ("suction_cmd", "suction") if c in df.columns and df[c].notna().any()), None)
    if suction_col is None:
        suction = np.zeros(t.size, bool)
        notes.append("the log has no suction column: suction stays off")
    else:
        suction = df[suction_col].fillna(0).to_numpy(float)[held] > 0.5
    if "segment" in df.columns:
        labels = df["segment"].fillna("").astype(str).to_numpy()[held]
    else:
        labels = np.full(t.size, "replay", dtype=object)
    names, seg = np.unique(labels, return_inverse=True)
    # keep the log's order of first appearance so names read like the plan
    order = np.argsort([np.flatnonzero(seg == i)[0] for i in range(len(names))])
    remap = np.empty_like(order)
    remap[order] = np.arange(len(order))
    block = df["block"].fillna(0).to_numpy()[held].astype(int) if "block" in df.columns else np.zeros(t.size, int)
    samples = Samples(t=t, q=q, qd=qd, qdd=qdd, suction=suction, segment=remap[seg], block=block,
                      segment_names=[str(names[i]) for i in order], control_period=control_period)
    return ReplaySource(samples, source, suction_col, float(log.t[0]), t_log, notes)


@dataclass
class ReplayResult:
    twin_log: Log
    compare: CompareResult
    source: ReplaySource
    out: Path
    fault: str | None = None
    files: dict = field(default_factory=dict)
    #: the lab's joint limits the replayed trajectory breaks (:class:`planner.Violation`), reported, not refused
    breaches: list = field(default_factory=list)

    def summary(self) -> dict:
        return {"source_columns": self.source.source, "suction_from": self.source.suction_source,
                "notes": self.source.notes, "fault": self.fault,
                "limit_breaches": [{"kind": v.kind, "joint": v.joint + 1, "time": v.time, "value": v.value,
                                    "limit": v.limit, "segment": v.segment} for v in self.breaches],
                "compare": self.compare.to_dict(),
                "files": {k: str(v) for k, v in self.files.items()}}


def replay(log: Log | str | Path, *, profile="nominal", scene=None, out: Path | str, physics_step: float = 0.001,
           progress: bool = True, plots: bool = True, tolerances: dict | None = None,
           make_robot=None, check_limits: bool = False) -> ReplayResult:
    """Drive the twin with ``log``'s trajectory, record the twin's log in ``out``, compare the two.

    ``profile``: a twin profile (name, path or ArmProfile); ``scene``: a
    SceneDescription (the lab layout by default). ``make_robot(dt, q0)`` can
    replace the twin (tests, other backends). The lab's joint limits are
    checked on the trajectory and what it breaks is in ``breaches``; with
    ``check_limits`` a breach refuses the replay (:class:`planner.LimitError`)
    before anything moves.
    """
    hw = log if isinstance(log, Log) else read_log(log)
    out = Path(out)
    dt = tick_period(hw, physics_step)
    src = log_to_samples(hw, dt)
    s = src.samples
    if make_robot is None:
        from twin import TwinRobot

        def make_robot(control_period, q0):
            return TwinRobot(profile=profile, scene=scene, physics_step=physics_step,
                             control_period=control_period, q0=q0)
    robot = make_robot(dt, s.q[0])
    breaches = lab_limits(s.t, s.q, dt, robot.arm, s.segment_names, s.segment, s.block)
    if check_limits:
        raise_if_violated(breaches, f"replay of {hw.path}")
    meta = {"replay": {"of": str(hw.path), "source_columns": src.source, "notes": src.notes,
                       "control_period": dt}, "backend": {"kind": robot.name}}
    rec = record(s, robot, out / "log.csv", meta, f"replay {hw.path.name}", progress=progress, check_limits=False)
    fault = rec.fault
    twin_log = rec.read_log(out / "log.csv")  # a fault before the first row is raised
    # the twin's clock starts at 0 where the log's first row was: put it back on the log's clock
    twin_log.df["t"] = twin_log.df["t"] + src.t0
    hw = src.reference(hw)  # a jittered log is compared on the ticks its samples were taken on
    res = compare_logs(hw, twin_log, tolerances=tolerances)
    result = ReplayResult(twin_log, res, src, out, fault, {"twin_log": out / "log.csv"}, breaches)
    res.to_json(out / "compare.json")
    result.files["compare"] = out / "compare.json"
    if plots:
        from .plots import plot_compare

        result.files["compare_plot"] = plot_compare(hw, twin_log, res, out / "compare.png")
    (out / "replay.json").write_text(json.dumps(result.summary(), indent=2))
    result.files["summary"] = out / "replay.json"
    return result
