"""Stream a plan to a robot while every tick is written to a log.

One :func:`record` serves ``rig run`` and ``rig replay`` alike: a fault ends
the stream, is written to the log's metadata and returned, so the log up to
the fault is kept.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from planner import RobotFault, run_plan

from ..progress import Progress
from .format import LogWriter


@dataclass
class Recorded:
    """What :func:`record` leaves: the fault that stopped the stream (None if it ran to the end),
    the backend's own metrics, any extra files it wrote (the twin's snapshot) and its events
    (dicts with ``time``, ``kind``, ``block``, ``message``; empty for a backend that keeps none)."""

    fault: str | None
    metrics: dict
    files: dict
    events: list = field(default_factory=list)
    error: RobotFault | None = None  # the fault itself (``fault`` is its message)
    #: the log as the writer read it back for its Parquet copy (None without one): not parsed a second time
    log: object = None

    def read_log(self, log_path):
        """The log written, read back; the fault itself when it stopped the stream before the first row (a
        log with nothing in it says less than the fault: an SDK's exception on the first tick read as an
        empty log, exit 2)."""
        from ..errors import EmptyRunLogError
        from .format import read_log

        if self.log is not None and self.log.path == Path(log_path):
            return self.log
        try:
            return read_log(log_path)
        except EmptyRunLogError:
            if self.error is not None:
                raise self.error from None
            raise


def record(samples, robot, log_path: Path, meta: dict, label: str, *, progress: bool = True,
           snapshot: Path | None = None, check_limits: bool = True) -> Recorded:
    """Stream ``samples`` to ``robot`` (connected here) while logging every tick to ``log_path``.

    A :class:`RobotFault` ends the stream: it is written to the log's
    metadata (which then says ``complete: false``) and returned, not raised,
    so the log up to the fault is kept and evaluated.
    """
    bar = Progress(len(samples), label, scale=samples.control_period, enabled=progress)
    fault = error = None
    files = {}
    with LogWriter(log_path, meta, live=lambda: {"backend": {"kind": robot.name, **robot.metadata()}}) as writer, \
            robot:
        writer.write_metadata(backend={"kind": robot.name, **robot.metadata()})
        try:
            run_plan(samples, robot, writer, progress=bar, check_limits=check_limits)
        except RobotFault as f:
            fault, error = str(f), f
            writer.incomplete = True
            writer.write_metadata(fault={"message": fault, "kind": f.kind, "segment": f.segment, "time": f.time})
        finally:
            bar.close()
        metrics = dict(robot.metrics())  # the Robot contract: {} from a backend without metrics of its own
        events = [dict(e) for e in getattr(robot, "events", ())]  # the twin keeps them; others none
        writer.write_metadata(backend={"kind": robot.name, **robot.metadata()})
        shot = robot.snapshot(snapshot) if snapshot is not None else None  # None: the backend has no picture
        if shot is not None:
            files["snapshot"] = Path(shot)
    return Recorded(fault, metrics, files, events, error, writer.read_back)
