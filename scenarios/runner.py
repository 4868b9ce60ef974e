"""Run a scenario on a backend: plan, execute, record, evaluate, write the run folder.

``run_scenario`` is what ``rig run`` calls; it is a library function so
tests, sweeps and replays use the very same path.
"""
from __future__ import annotations

import platform
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import planner
from planner import DEFAULT_ARM, KinematicRobot, PlanError

from . import rundir
from .errors import ScenarioError
from .files import atomic_write_json
from .logs.format import EVENTS_FILE, write_events
from .logs.record import record
from .metrics import ExpectationResult, aggregate, check_expectations, evaluate, known_metrics, log_metrics
from .schema import BACKENDS, BUS_BACKENDS, Scenario, bus_description, scenario_plan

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
    #: the twin's accuracy ("full" or "fast"; None on another backend)
    accuracy: str | None = None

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
        from twin.bullet import p as pybullet  # quietly: no banner on stdout

        out["pybullet_api"] = pybullet.getAPIVersion()
    except ImportError:
        pass
    return out


def make_robot(scn: Scenario, kind: str, *, port: str | None = None, gui: bool = False):
    """The backend a scenario runs on: ``twin``, ``kinematic``, ``serial`` (needs ``port``) or a servo bus,
    ``dynamixel`` / ``feetech`` (its ``[backend.bus]``, else the rig's arm's description; needs ``port``). The
    serial and bus backends take ``backend.realtime`` (a SCHED_FIFO priority for the control thread, 0: off);
    the simulated ones run in simulated time and have no use for it."""
    rt = scn.backend.get("realtime", 0)
    if kind == "kinematic":
        return KinematicRobot(DEFAULT_ARM, scn.control_period, q0=scn.task.q0)
    if kind == "twin":
        from twin import TwinRobot

        fast = scn.accuracy == "fast"  # the twin sets the step (the ideal control keeps 1 ms)
        return TwinRobot(profile=scn.profile(), scene=scn.scene(), physics_step=None if fast else scn.physics_step,
                         control_period=scn.control_period, q0=scn.task.q0, gui=gui, accuracy=scn.accuracy)
    if kind == "serial":
        from hardware import SerialRobot

        url = port or scn.backend.get("port")
        if not url:
            raise ScenarioError(f"{scn.path}: backend 'serial' needs a port: pass --port URL "
                                "(a device path, a pty, socket://host:port) or set backend.port")
        # feedback_timeout None: the adapter's default (twice the control period, at least 20 ms),
        # well inside the firmware watchdog
        return SerialRobot(url, DEFAULT_ARM, control_period=scn.control_period, baudrate=scn.backend["baud"],
                           feedback_timeout=scn.backend.get("timeout"), realtime=rt)
    if kind in BUS_BACKENDS:
        from hardware.bus.robot import BusRobot

        bus = bus_description(scn, kind, port)
        if not bus.port:
            raise ScenarioError(f"{scn.path}: backend {kind!r} needs a port: pass --port URL (a device path or "
                                "a pty) or set backend.port")
        return BusRobot(bus, DEFAULT_ARM, control_period=scn.control_period, realtime=rt)
    raise ScenarioError(f"unknown backend {kind!r}; expected one of {list(BACKENDS)}")


def default_run_dir(scn: Scenario, backend: str) -> Path:
    """``runs/<name>-<backend>-<UTC time>``, always under ``runs/`` whatever the scenario's name holds."""
    return rundir.default_run_dir(scn.name, backend)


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
    if robot is None and kind != "twin" and (gui or scn.backend["gui"]):  # (rig run says this with its flags)
        asked = "gui=True" if gui else f"{scn.path}: backend.gui = true"
        raise ScenarioError(f"{asked} opens the twin's PyBullet window, and backend {kind!r} has none: run it on "
                            "the twin, or without the GUI")
    t_wall = time.monotonic()
    check_expectations(scn)
    plan = scenario_plan(scn)
    samples = plan.sample(scn.control_period)
    run_dir = Path(out) if out is not None else default_run_dir(scn, kind)
    robot = robot if robot is not None else make_robot(scn, kind, port=port, gui=gui or scn.backend["gui"])
    with rundir.claim(run_dir):  # one run per folder; an earlier run's files are gone before this one writes
        return _execute(scn, kind, plan, samples, run_dir, robot=robot, progress=progress, plots=plots,
                        t_wall=t_wall)


def _execute(scn: Scenario, kind: str, plan, samples, run_dir: Path, *, robot, progress, plots,
             t_wall) -> RunOutcome:
    """The run itself, in a claimed run folder: connect, record, evaluate, plot, summarise."""
    log_path = run_dir / "log.csv"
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
    events = label_events(rec.events, samples)
    files["events"] = write_events(run_dir / EVENTS_FILE, events)
    log = rec.read_log(log_path)  # a fault before the first row is raised: there is nothing to evaluate
    metrics.update(log_metrics(log))
    metrics = aggregate(metrics)
    # after a fault nothing is judged: the run did not do what the expectations are about
    results = evaluate(scn.expect, metrics, kind) if fault is None else \
        [ExpectationResult(e, None, None) for e in scn.expect]
    outcome = RunOutcome(scenario=scn.name, backend=kind, run_dir=run_dir, log_path=log_path, metrics=metrics,
                         expectations=results, fault=fault, files=files,
                         accuracy=scn.accuracy if kind == "twin" else None)
    if plots:
        from .logs.plots import plot_cup_path, plot_run

        files["joints_plot"] = Path(plot_run(log, run_dir / "joints.png", expectations=results, samples=samples,
                                             events=events))
        files["cup_path_plot"] = Path(plot_cup_path(log, run_dir / "cup_path.png", planned=samples))
    outcome.wall_time = time.monotonic() - t_wall
    atomic_write_json(run_dir / "summary.json", outcome.to_dict(), default=_jsonable)
    files["summary"] = run_dir / "summary.json"
    return outcome


def label_events(events, samples) -> list[dict]:
    """The backend's events with the plan segment of the tick each happened in (``segment``).

    A backend's event at time ``t`` comes from the tick that ends at ``t``,
    whose command is sample ``round(t / period) - 1`` of the plan.
    """
    names, n, dt = samples.segment_names, len(samples.t), samples.control_period
    out = []
    for e in events:
        k = min(max(round(float(e["time"]) / dt) - 1, 0), n - 1)
        out.append({**e, "segment": names[int(samples.segment[k])]})
    return out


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
