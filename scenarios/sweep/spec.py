"""The sweep's data: its constants and errors, the axes, the runs and the validated sweep."""
from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ScenarioError, ScenarioFileError
from ..tomlfile import TomlFile

SWEEP_KEYS = ("name", "description", "base", "seed", "backend", "accuracy", "grid", "random", "expect", "report")
REPORT_KEYS = ("metric", "monotonic", "heatmap", "line")
SWEEP_BACKENDS = ("twin", "kinematic")
AXIS_SECTIONS = ("scene", "task", "timing", "profile")
FAULT_KEY = "sweep.fault"
#: The scenario key the sweep's ``accuracy`` (and ``rig sweep --accuracy``) sets in every run.
ACCURACY_KEY = "timing.accuracy"
FAULTS = ("none", "raise", "exit", "kill")
#: distribution -> (required keys, optional keys); every one also takes ``round``
DISTS = {"uniform": (("low", "high"), ()), "loguniform": (("low", "high"), ()),
         "normal": (("mean", "std"), ("low", "high")), "choice": (("values",), ("p",))}
GRID_RANGE_KEYS = {"start", "stop", "step", "num"}
STATUSES = ("passed", "failed", "error", "lost", "timeout")
#: columns of the result table besides the parameters and the metrics
RUN_COLUMNS = ("run", "run_id", "seed", "status", "passed", "failed", "skipped", "fault", "error", "log",
               "wall_time_s", "cpu_time_s")
#: columns that differ between two executions of the same sweep (timing); everything else is reproducible
NONDETERMINISTIC_COLUMNS = ("wall_time_s", "cpu_time_s")
LOG_POLICIES = ("all", "failed", "none")


class SweepError(ScenarioError):
    """A sweep cannot run (an option, the cluster, the output folder)."""


class SweepFileError(ScenarioFileError, SweepError):
    """A sweep file is malformed: names the file, the key (and line) and what was expected."""


class InjectedFault(RuntimeError):
    """Raised on purpose by a run whose ``sweep.fault`` is ``raise``."""


@dataclass(frozen=True)
class Axis:
    """One swept key: its values (grid) or its distribution (random)."""

    key: str                 # as written in the sweep file (the column name in the results)
    section: str             # "grid" | "random"
    path: tuple              # canonical key path, e.g. ("profile", "servo", "tau_max")
    index: int | None = None  # 1-based list index, e.g. the joint
    values: tuple = ()       # grid values
    dist: dict | None = None  # random: {"dist": ..., parameters}
    line: int | None = None

    @property
    def target(self) -> str:
        """The canonical key path, e.g. ``profile.servo.tau_max[2]``."""
        s = ".".join(self.path)
        return f"{s}[{self.index}]" if self.index is not None else s

    @property
    def numeric(self) -> bool:
        vals = self.values if self.section == "grid" else \
            (self.dist.get("values", [0.0]) if self.dist["dist"] == "choice" else [0.0])
        return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)


@dataclass
class SweepRun:
    """One run of a sweep: its parameters, seed and the scenario overrides that make it."""

    index: int
    run_id: str
    params: dict
    seed: int
    overrides: dict
    fault: str = "none"

    def payload(self, sweep: "Sweep", out: Path, logs: str = "all") -> dict:
        """What a worker needs (plain data, so it pickles and travels to a cluster unchanged)."""
        run_dir = out / "runs" / self.run_id
        return {"index": self.index, "run_id": self.run_id, "params": self.params, "seed": self.seed,
                "base": str(sweep.base_path), "overrides": self.overrides, "expect": sweep.expect,
                "backend": sweep.backend, "run_dir": str(run_dir), "log_rel": f"runs/{self.run_id}/log.csv",
                "fault": self.fault, "logs": logs}


@dataclass
class Sweep:
    """A validated sweep: the axes and every run, each run's scenario already built once."""

    path: Path
    name: str
    description: str
    base: str
    base_path: Path
    seed: int
    backend: str
    axes: list
    n_random: int
    expect: dict | None
    report: dict
    runs: list = field(default_factory=list)
    text: str = ""
    #: the twin's accuracy every run is set to (the file's ``accuracy``, or ``--accuracy``); None: each run's
    #: scenario keeps its own ``[timing] accuracy``
    accuracy: str | None = None
    #: what set ``accuracy``, as an error names it: the file's key or the command line's flag
    accuracy_source: str = "accuracy"
    #: the accuracy the runs are made at, as the summary gives it: ``full``, ``fast``, ``per run`` (an axis sweeps
    #: it) or None (the kinematic backend, which has no physics to be accurate about)
    mode: str | None = None

    @property
    def accuracy_by(self) -> str:
        """What set :attr:`accuracy`, as an error names it: the flag or the sweep file's key."""
        return "--accuracy" if self.accuracy_source == "--accuracy" else "the sweep's accuracy key"

    @property
    def on(self) -> str:
        """What the runs run on, as the progress line, the summary and the plots name it: ``twin (fast mode)``."""
        return runs_on(self.backend, self.mode)

    @property
    def param_keys(self) -> list[str]:
        return [a.key for a in self.axes]

    def axis(self, key: str) -> Axis:
        for a in self.axes:
            if a.key == key or a.target == key:
                return a
        raise KeyError(key)

    def expectations(self) -> list:
        """The expectations every run is judged by (the sweep's [expect], else the base scenario's)."""
        from ..schema import parse_expectations, load_scenario

        if self.expect is not None:
            return parse_expectations(self.expect, lambda k, m: SweepFileError(self.path, k, m))
        return list(load_scenario(self.base_path).expect)


def runs_on(backend: str, mode: str | None) -> str:
    """``backend`` with the accuracy ``mode`` of :attr:`Sweep.mode` (``twin (fast mode)``; full says nothing)."""
    if mode == "fast":
        return f"{backend} (fast mode)"
    if mode == "per run":
        return f"{backend} (accuracy per run: {ACCURACY_KEY})"
    return backend


class _File(TomlFile):
    """The sweep file's text, for line numbers in errors (its keys may be quoted or indexed)."""

    def __init__(self, path: Path):
        super().__init__(path, SweepFileError)

    def line(self, section: str | None, key: str) -> int | None:
        lines = self.text.splitlines()
        start = 0
        if section:
            hdr = re.compile(r"^\s*\[\s*" + re.escape(section) + r"(\s*\]|\s*\.)")
            hits = [i for i, ln in enumerate(lines) if hdr.match(ln)]
            if not hits:
                return None
            start = hits[0]
        last = key.split(".")[-1] if "[" not in key else key.rsplit(".", 1)[-1]
        pat = re.compile(r"(^|[\s.\"'])" + re.escape(last) + r"[\"']?\s*=")
        for i in range(start, len(lines)):
            if pat.search(lines[i].split("#", 1)[0]):
                return i + 1
        return start + 1 if section else None

    def error(self, section: str | None, key: str, message: str) -> SweepFileError:
        shown = f"{section}.{key}" if section and key else (section or key)
        return SweepFileError(self.path, shown, message, self.line(section, key))


def _canon(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def _digest(obj, n: int = 12) -> str:
    return hashlib.sha256(_canon(obj).encode()).hexdigest()[:n]


def run_seed(sweep_seed: int, params: dict) -> int:
    """The seed of one run: from the sweep seed and the run's parameters (not its position)."""
    return int(hashlib.sha256(f"{sweep_seed}|{_canon(params)}".encode()).hexdigest()[:8], 16) & 0x7FFFFFFF


def sweep_library_dir():
    from importlib import resources

    return resources.files("scenarios") / "library" / "sweeps"


def sweep_library() -> list[str]:
    d = sweep_library_dir()
    try:
        return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))
    except (FileNotFoundError, NotADirectoryError):
        return []


def _plain(v):
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating, float)):
        return float(v)
    return v


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)
