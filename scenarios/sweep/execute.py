"""One sweep run, on a worker (local or on a cluster): plain data in, a plain-data record out."""
from __future__ import annotations

import copy
import os
import signal
import socket
import time
import traceback
from pathlib import Path

from ..errors import ExpectationError, ScenarioError
from .spec import InjectedFault, _fmt, _plain


def execute_run(payload: dict) -> dict:
    """Run one sweep run: load the scenario with its overrides, run it, return a plain-data record.

    This is what every worker calls, local or on a cluster; an exception in
    the run is caught and recorded (status ``error``), never raised. An
    ``[expect]`` metric this backend does not measure (an ExpectationError)
    is recorded with ``error_kind`` ``expect`` and its facts in
    ``expect_error`` (``metric``, ``reason``, ``known``): the sweep stops on it.
    """
    t0, cpu0 = time.monotonic(), time.thread_time()
    rec = {"index": payload["index"], "run_id": payload["run_id"], "params": payload["params"],
           "seed": payload["seed"], "status": "error", "passed": False, "failed": "", "fault": None, "error": None,
           "error_kind": None, "expect_error": None, "log": "", "metrics": {}, "expectations": [], "host": socket.gethostname(),
           "pid": os.getpid()}
    run_dir = Path(payload["run_dir"])
    try:
        from ..runner import run_scenario
        from ..schema import parse_expectations, load_scenario

        scn = load_scenario(payload["base"], overrides=payload["overrides"])
        if payload.get("expect") is not None:
            scn.expect = parse_expectations(payload["expect"], lambda k, m: ScenarioError(f"sweep [expect] {k}: {m}"))
            scn.data["expect"] = copy.deepcopy(payload["expect"])
        fault = payload.get("fault", "none")
        if fault == "raise":
            raise InjectedFault("sweep.fault = 'raise': this run raises on purpose")
        if fault == "exit":
            os._exit(17)
        if fault == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        try:
            outcome = run_scenario(scn, backend=payload["backend"], out=run_dir, progress=False, plots=False)
        except ExpectationError as e:
            rec["error_kind"] = "expect"
            rec["expect_error"] = {"metric": e.metric, "reason": e.reason, "known": list(e.known)}
            raise
        rec["status"] = "passed" if outcome.passed else "failed"
        rec["passed"] = bool(outcome.passed)
        rec["fault"] = outcome.fault
        rec["metrics"] = {k: _plain(v) for k, v in outcome.metrics.items()}
        rec["expectations"] = [{k: _plain(v) for k, v in e.to_dict().items()} for e in outcome.expectations]
        rec["failed"] = "; ".join(f"{e.expectation} (actual {_fmt(e.actual)})"
                                  for e in outcome.expectations if e.passed is False)
        rec["skipped"] = "; ".join(str(e.expectation) for e in outcome.expectations if e.passed is None)
        policy = payload.get("logs", "all")
        if policy == "none" or (policy == "failed" and outcome.passed):
            for name in ("log.csv", "log.parquet"):
                (run_dir / name).unlink(missing_ok=True)
        elif (run_dir / "log.csv").exists():
            rec["log"] = payload["log_rel"]
    except Exception as e:  # noqa: BLE001 - a run's failure is data, not a crash of the sweep
        rec["status"] = "error"
        rec["error"] = f"{type(e).__name__}: {e}"
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
            (run_dir / "error.txt").write_text(traceback.format_exc(), encoding="utf-8")
        except OSError:
            pass
    rec["wall_time_s"] = time.monotonic() - t0
    rec["cpu_time_s"] = time.thread_time() - cpu0  # the run's own thread: less than the wall time by its waits
    return rec


def _lost_record(payload: dict, status: str, message: str) -> dict:
    return {"index": payload["index"], "run_id": payload["run_id"], "params": payload["params"],
            "seed": payload["seed"], "status": status, "passed": False, "failed": "", "fault": None,
            "error": message, "error_kind": None, "expect_error": None, "log": "", "metrics": {}, "expectations": [],
            "host": None, "pid": None, "wall_time_s": float("nan"), "cpu_time_s": float("nan")}
