"""Run a scenario on a backend: plan, execute, record, evaluate, write the run folder.

``run_scenario`` is what ``rig run`` calls; it is a library function so
tests, sweeps and replays use the very same path.
"""
from __future__ import annotations

import json
import math
import platform
import re
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import planner
from planner import DEFAULT_ARM, KinematicRobot, PlanError, RobotFault, build_plan, run_plan

from .errors import ScenarioError
from .log import LogWriter, read_log
from .progress import Progress
from .schema import BACKENDS, Expectation, Scenario

_BLOCK_SUFFIX = re.compile(r"^(.*)_block\d+$")


@dataclass
class ExpectationResult:
    """One expectation checked: ``passed`` is None when this backend does not measure the metric."""

    expectation: Expectation
    actual: object
    passed: bool | None

    @property
    def name(self) -> str:
        return self.expectation.metric

    @property
    def skipped(self) -> bool:
        return self.passed is None

    def to_dict(self) -> dict:
        return {"metric": self.name, "expect": str(self.expectation), "actual": self.actual, "passed": self.passed}


@dataclass
class RunOutcome:
    """What a run produced: where, the metrics, each expectation, and a fault if the run stopped on one."""

    scenario: str
    backend: str
    run_dir: Path
    log_path: Path
    metrics: dict
    expectations: list
    fault: str | None = None
    wall_time: float = 0.0
    files: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return self.fault is None and all(e.passed is not False for e in self.expectations)

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "backend": self.backend, "passed": self.passed, "fault": self.fault,
                "wall_time_s": self.wall_time, "metrics": self.metrics,
                "expectations": [e.to_dict() for e in self.expectations],
                "files": {k: str(v) for k, v in self.files.items()}}


def versions() -> dict:
    out = {"rig": planner.__version__, "numpy": np.__version__, "python": platform.python_version()}
    try:
        import pybullet

        out["pybullet_api"] = pybullet.getAPIVersion()
    except ImportError:
        pass
    return out


def make_robot(scn: Scenario, kind: str, *, port: str | None = None, gui: bool = False):
    """The backend a scenario runs on: ``twin``, ``kinematic`` or ``serial`` (needs ``port``)."""
    if kind == "kinematic":
        return KinematicRobot(DEFAULT_ARM, scn.control_period, q0=scn.task.q0)
    if kind == "twin":
        from twin import TwinRobot

        return TwinRobot(profile=scn.profile(), scene=scn.scene(), physics_step=scn.physics_step,
                         control_period=scn.control_period, q0=scn.task.q0, gui=gui)
    if kind == "serial":
        from hardware import SerialRobot

        url = port or scn.backend.get("port")
        if not url:
            raise ScenarioError(f"{scn.path}: backend 'serial' needs a port: pass --port URL "
                                "(a device path, a pty, socket://host:port) or set backend.port")
        # feedback_timeout None: the adapter's default (twice the control period, at least 20 ms),
        # well inside the firmware watchdog
        return SerialRobot(url, DEFAULT_ARM, control_period=scn.control_period, baudrate=scn.backend["baud"],
                           feedback_timeout=scn.backend.get("timeout"))
    raise ScenarioError(f"unknown backend {kind!r}; expected one of {list(BACKENDS)}")


def line_speed_ratios(log, window: float = 0.1) -> dict:
    """How much the arm slows at the ends of the straight line (seed 3.1: stop and shake).

    For each block's ``A=>B`` segment: the smallest measured joint speed
    (norm of ``qd``) within ``window`` seconds of A and of B, over the mean
    commanded joint speed along the line. Near 0: the arm stops at the join;
    near 1: it goes through at the line's speed.
    """
    df = log.df
    if "segment" not in df.columns or not log.has("qd_cmd_1"):
        return {}
    t = log.t
    seg = df["segment"].astype(str).to_numpy()
    block = df["block"].to_numpy() if "block" in df.columns else np.ones(len(df))
    speed = np.linalg.norm(log.joints("qd"), axis=1)
    cmd_speed = np.linalg.norm(log.joints("qd_cmd"), axis=1)
    out = {}
    for b in np.unique(block[seg == "A=>B"]):
        idx = np.flatnonzero((seg == "A=>B") & (block == b))
        nominal = float(np.mean(cmd_speed[idx]))
        if nominal <= 0:
            continue
        for end, t_end in (("A", t[idx[0]]), ("B", t[idx[-1]])):
            near = np.abs(t - t_end) <= window
            out[f"line_speed_ratio_{end}_block{int(b)}"] = float(speed[near].min() / nominal)
    if out:
        out["line_speed_ratio_min"] = min(out.values())
    return out


def log_metrics(log) -> dict:
    """Metrics any backend's log yields: tracking, cup error, line-end speed, and the smoothness gate."""
    from .smoothness import check_log

    q, qc = log.joints("q"), log.joints("q_cmd")
    err = np.degrees(np.abs(q - qc))
    df = log.df
    cup = df[["cup_x", "cup_y", "cup_z"]].to_numpy(float)
    cmd = df[["cup_cmd_x", "cup_cmd_y", "cup_cmd_z"]].to_numpy(float)
    cup_err = np.linalg.norm(cup - cmd, axis=1) * 1000
    gate = check_log(log)
    return {"duration_s": float(log.t[-1] - log.t[0]), "ticks": float(len(df)),
            "tracking_rms_deg": float(np.sqrt(np.mean(err**2))), "tracking_max_deg": float(err.max()),
            "cup_err_mm_max_log": float(cup_err.max()),
            "smooth": bool(gate.passed), "smooth_failures": float(len(gate.failures)),
            **line_speed_ratios(log)}


def aggregate(metrics: dict) -> dict:
    """Add ``<name>_max`` over blocks for every per-block metric ``<name>_blockN`` (if not already there)."""
    groups: dict[str, list] = {}
    for k, v in metrics.items():
        m = _BLOCK_SUFFIX.match(k)
        if m and isinstance(v, (int, float)) and not (isinstance(v, float) and math.isnan(v)):
            groups.setdefault(m.group(1), []).append(float(v))
    out = dict(metrics)
    for base, vals in groups.items():
        out.setdefault(f"{base}_max", max(vals))
    return out


LOG_METRICS = ("duration_s", "ticks", "tracking_rms_deg", "tracking_max_deg", "cup_err_mm_max_log", "smooth",
               "smooth_failures", "line_speed_ratio_min")


def known_metrics(n_blocks: int) -> set:
    """Every metric name some backend can produce for a task of ``n_blocks`` blocks."""
    from twin import TwinRobot

    names = set(LOG_METRICS) | TwinRobot.metric_names(n_blocks)
    names |= {f"line_speed_ratio_{end}_block{k + 1}" for end in "AB" for k in range(n_blocks)}
    return set(aggregate(dict.fromkeys(names, 0.0)))


def check_expectations(scn: Scenario) -> None:
    """Refuse (before anything runs) an ``[expect]`` metric that no backend produces."""
    import difflib

    known = known_metrics(len(scn.task.picks))
    for e in scn.expect:
        if e.metric not in known:
            close = difflib.get_close_matches(e.metric, known, n=3)
            hint = f" (did you mean {' or '.join(close)}?)" if close else ""
            raise ScenarioError(f"{scn.path}: [expect] {e.metric}: no backend measures such a metric{hint}; "
                                f"known metrics: {', '.join(sorted(known))}")


def evaluate(expectations, metrics: dict, backend: str = "") -> list[ExpectationResult]:
    """Check each expectation; one on a metric this backend does not measure is skipped (passed None)."""
    out = []
    for e in expectations:
        actual = metrics.get(e.metric)
        out.append(ExpectationResult(e, actual, e.holds(actual) if e.metric in metrics else None))
    return out


@dataclass
class Recorded:
    """What :func:`record` leaves: the fault that stopped the stream (None if it ran to the end),
    the backend's own metrics and any extra files it wrote (the twin's snapshot)."""

    fault: str | None
    metrics: dict
    files: dict


def record(samples, robot, log_path: Path, meta: dict, label: str, *, progress: bool = True,
           snapshot: Path | None = None) -> Recorded:
    """Stream ``samples`` to ``robot`` (connected here) while logging every tick to ``log_path``.

    A :class:`RobotFault` ends the stream: it is written to the log's
    metadata (which then says ``complete: false``) and returned, not raised,
    so the log up to the fault is kept and evaluated.
    """
    bar = Progress(len(samples), label, scale=samples.control_period, enabled=progress)
    fault = None
    files = {}
    with LogWriter(log_path, meta) as writer, robot:
        writer.write_metadata(backend={"kind": robot.name, **robot.metadata()})
        try:
            run_plan(samples, robot, writer, progress=bar)
        except RobotFault as f:
            fault = str(f)
            writer.incomplete = True
            writer.write_metadata(fault={"message": fault, "kind": f.kind, "segment": f.segment, "time": f.time})
        finally:
            bar.close()
        metrics = dict(robot.metrics()) if hasattr(robot, "metrics") else {}
        writer.write_metadata(backend={"kind": robot.name, **robot.metadata()})
        if snapshot is not None and hasattr(robot, "snapshot"):
            files["snapshot"] = Path(robot.snapshot(snapshot))
    return Recorded(fault, metrics, files)


def default_run_dir(scn: Scenario, backend: str) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{scn.name}-{backend}-{stamp}"


def run_scenario(scn: Scenario, *, backend: str | None = None, port: str | None = None,
                 out: Path | str | None = None, gui: bool = False, progress: bool = True,
                 plots: bool = True, robot=None) -> RunOutcome:
    """Plan, execute, record, evaluate and write the run folder.

    ``backend`` overrides the scenario's; ``robot`` (a connected-on-enter
    :class:`planner.Robot`) overrides both, for tests and embedding.
    Raises :class:`planner.PlanError` (with every violation) when the plan
    is refused; a :class:`planner.RobotFault` during the run ends the run,
    keeps the log up to the fault and is reported in the outcome.
    """
    kind = backend or scn.backend["kind"]
    t_wall = time.monotonic()
    check_expectations(scn)
    plan = build_plan(scn.task, DEFAULT_ARM, control_period=scn.control_period)
    samples = plan.sample(scn.control_period)
    run_dir = Path(out) if out is not None else default_run_dir(scn, kind)
    run_dir.mkdir(parents=True, exist_ok=True)
    log_path = run_dir / "log.csv"
    robot = robot if robot is not None else make_robot(scn, kind, port=port, gui=gui or scn.backend["gui"])
    meta = {"scenario": {"name": scn.name, "path": str(scn.path), "chain": [str(p) for p in scn.chain],
                         "resolved": scn.data},
            "backend": {"kind": kind}, "versions": versions(),
            "started": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "plan": {"duration_s": plan.duration, "control_period": scn.control_period,
                     "segments": [{"name": s.name, "block": s.block, "kind": s.kind, "t0": s.t0,
                                   "duration": s.duration} for s in plan.segments]}}
    rec = record(samples, robot, log_path, meta, f"{scn.name} on {kind}", progress=progress,
                 snapshot=run_dir / "snapshot.png" if plots else None)
    fault, metrics, files = rec.fault, rec.metrics, {"log": log_path, **rec.files}
    log = read_log(log_path)
    metrics.update(log_metrics(log))
    metrics = aggregate(metrics)
    results = evaluate(scn.expect, metrics, kind) if fault is None else \
        [ExpectationResult(e, metrics.get(e.metric), False) for e in scn.expect]
    outcome = RunOutcome(scenario=scn.name, backend=kind, run_dir=run_dir, log_path=log_path, metrics=metrics,
                         expectations=results, fault=fault, files=files)
    if plots:
        from .plots import plot_cup_path, plot_run

        files["joints_plot"] = Path(plot_run(log, run_dir / "joints.png", expectations=results, samples=samples))
        files["cup_path_plot"] = Path(plot_cup_path(log, run_dir / "cup_path.png", planned=samples))
    outcome.wall_time = time.monotonic() - t_wall
    (run_dir / "summary.json").write_text(json.dumps(outcome.to_dict(), indent=2, default=_jsonable))
    files["summary"] = run_dir / "summary.json"
    return outcome


def _jsonable(o):
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


__all__ = ["run_scenario", "RunOutcome", "ExpectationResult", "make_robot", "evaluate", "log_metrics",
           "aggregate", "known_metrics", "check_expectations", "PlanError"]
