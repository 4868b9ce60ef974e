"""Running a sweep: the runs not done yet, on local workers or Dask, then the table, the summary and the plots."""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .analysis import summarise
from .cluster import _distributed, check_address, dask_client, run_dask
from .parse import load_sweep
from .plots import make_plots
from .pool import LocalPool
from .results import SweepResult, _write_json, default_out, load_done, results_table, write_table
from .spec import LOG_POLICIES, Sweep, SweepError, SweepFileError


def run_sweep(sweep: Sweep | str | Path, *, out=None, workers: int | None = None, dask=None,
              progress: bool = True, plots: bool = True, retry_failed: bool = False, timeout: float | None = None,
              logs: str = "all", start_method: str | None = None, stream=None) -> SweepResult:
    """Run every run of ``sweep`` not already in ``out`` and write the table, summary and plots.

    ``workers``: local worker processes (default: the number of cores);
    ``dask``: a scheduler address (``tcp://host:port``), a ``distributed``
    cluster or client, instead of local workers. ``retry_failed`` runs again
    the runs that errored, were lost or timed out (not those that failed an
    expectation). ``logs``: keep ``all`` run logs, only those of ``failed``
    runs, or ``none`` (the metrics are in the table either way).
    """
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    plan = plan_sweep(sweep, out=out, workers=workers, dask=dask, retry_failed=retry_failed, timeout=timeout,
                      logs=logs)
    client, own = dask_client(dask) if dask is not None and plan.todo else (None, False)  # before anything is written
    try:
        return _run_planned(sweep, plan, client, progress=progress, plots=plots, start_method=start_method,
                            timeout=timeout, logs=logs, stream=stream)
    finally:
        if own:
            client.close()


def _run_planned(sweep: Sweep, plan, client, *, progress, plots, start_method, timeout, logs, stream) -> SweepResult:
    """:func:`run_sweep` once the plan is checked and the cluster (``client``, or None for local workers) reached."""
    out = _prepare(sweep, plan.out)
    todo, records, skipped, n_workers, where = plan.todo, plan.records, plan.skipped, plan.n_workers, plan.where
    stream = stream if stream is not None else sys.stderr
    if progress:
        stream.write(f"sweep {sweep.name}: {len(sweep.runs)} runs on {sweep.on}, {skipped} already done in "
                     f"{out}, {len(todo)} to run on {where}\n")

    def execute(payloads, on_result):
        if client is not None:
            run_dask(client, payloads, on_result)
        else:
            LocalPool(n_workers, start_method=start_method, timeout=timeout).run(payloads, on_result)

    payloads = [r.payload(sweep, out, logs) for r in todo]
    t0 = time.monotonic()
    try:
        _run_all(sweep, payloads, records, out, execute, stream if progress else None)
    finally:
        table = results_table(sweep, records)
        table_path = write_table(table, out)
    elapsed = time.monotonic() - t0
    summary = summarise(sweep, table, out=out, ran=len(todo), skipped=skipped, elapsed=elapsed,
                        executor=where)
    made = _plots(sweep, table, out, summary, stream) if plots and len(table) else []
    summary["plots"] = [str(p.relative_to(out)) for p in made]
    summary["table"] = table_path.name
    _write_json(out / "summary.json", summary)
    return SweepResult(sweep=sweep, out=out, table=table, summary=summary, table_path=table_path, plots=made,
                       ran=len(todo), skipped=skipped)


@dataclass
class SweepPlan:
    """What :func:`run_sweep` would do, checked as it checks, with nothing written (``rig sweep --dry-run``).

    ``out``: the output folder; ``todo``: the runs it would run (not in ``out`` yet, or errored, lost or timed
    out with ``retry_failed``); ``records``: those already done there; ``skipped``: how many it would skip;
    ``failed_done``: how many of the done ones errored, were lost or timed out (run again or skipped, as
    ``retry_failed`` says); ``n_workers``: local worker processes (None on Dask); ``dask``: the cluster;
    ``where``: the executor in words; ``timeout``, ``logs``, ``retry_failed``: as given."""

    out: Path
    todo: list
    records: dict
    skipped: int
    failed_done: int
    n_workers: int | None
    dask: object
    where: str
    timeout: float | None
    logs: str
    retry_failed: bool


def plan_sweep(sweep: Sweep, *, out=None, workers: int | None = None, dask=None, retry_failed: bool = False,
               timeout: float | None = None, logs: str = "all") -> SweepPlan:
    """Check :func:`run_sweep`'s options and find the runs to do in ``out``, writing nothing and contacting no
    cluster (a Dask address is checked for its form, and the ``distributed`` extra for being installed)."""
    if logs not in LOG_POLICIES:
        raise SweepError(f"logs: expected one of {list(LOG_POLICIES)}, got {logs!r}")
    if workers is not None and dask is not None:
        raise SweepError("give either local workers or a Dask cluster, not both")
    if dask is not None:
        _distributed()  # a missing optional extra fails before anything is written
        check_address(dask)
        if timeout is not None:  # only the local pool stops a run: on Dask it would run on without a word
            raise SweepError(f"--timeout {timeout:g} stops a run on a local worker process, and a Dask cluster "
                             f"(--dask {getattr(dask, 'scheduler_address', None) or dask}) has no such limit "
                             "here: drop --timeout, or run on local workers (--workers N)")
    out = Path(out) if out is not None else default_out(sweep)
    blocker = next((d for d in (out, *out.parents) if d.exists()), None)
    if blocker is not None and not blocker.is_dir():  # (the folder, or one it would be made in, is a file)
        raise SweepError(f"out {out}: {blocker} is a file, and a sweep writes a folder at {out} (summary.json, "
                         "results/, runs/, the plots): give another folder (--out DIR)")
    todo, records = _pending(sweep, out, retry_failed)
    failed_done = sum(1 for rec in records.values() if rec.get("status") in RETRIED)
    n_workers = None if dask is not None else workers if workers is not None else (os.cpu_count() or 1)
    where = f"Dask cluster {getattr(dask, 'scheduler_address', None) or dask}" if dask is not None \
        else f"{min(n_workers, max(len(todo), 1))} local worker process(es)"
    return SweepPlan(out=out, todo=todo, records=records, skipped=len(sweep.runs) - len(todo),
                     failed_done=failed_done, n_workers=n_workers, dask=dask, where=where, timeout=timeout,
                     logs=logs, retry_failed=retry_failed)


def _prepare(sweep: Sweep, out: Path) -> Path:
    """The output folder, made, with the sweep file and the plan of every run in it."""
    out = out.resolve()
    (out / "results").mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    (out / "sweep.toml").write_text(sweep.text, encoding="utf-8")
    _write_json(out / "plan.json", {"sweep": sweep.name, "file": str(sweep.path), "base": str(sweep.base_path),
                                    "backend": sweep.backend, "accuracy": sweep.mode, "seed": sweep.seed,
                                    "runs": [{"run": r.index, "run_id": r.run_id, "seed": r.seed,
                                              "params": r.params} for r in sweep.runs]})
    return out


#: the statuses of a run that ``retry_failed`` runs again (not ``failed``: an expectation failing is a result)
RETRIED = ("error", "lost", "timeout")


def _pending(sweep: Sweep, out: Path, retry_failed: bool) -> tuple[list, dict]:
    """The runs to do (not in ``out`` yet, or errored when ``retry_failed``) and the records of those done."""
    done = load_done(out)
    wanted = {r.run_id for r in sweep.runs}
    redo = RETRIED if retry_failed else ()
    todo = [r for r in sweep.runs if r.run_id not in done or done[r.run_id].get("status") in redo]
    return todo, {k: v for k, v in done.items() if k in wanted}


def _run_all(sweep: Sweep, payloads: list, records: dict, out: Path, execute, stream) -> None:
    """Run ``payloads`` through ``execute``, storing each record as it comes (a progress bar on ``stream``).

    A run whose ``[expect]`` names a metric its backend does not measure
    stops the sweep: a :class:`SweepFileError` at that key, from the
    record's ``expect_error``.
    """
    if not payloads:
        return
    bar = None
    if stream is not None:
        from ..progress import Progress

        bar = Progress(len(payloads), f"sweep {sweep.name}", unit="runs", stream=stream)
    finished = [0]
    abort: list = []

    def on_result(rec):
        rec = dict(rec)
        records[rec["run_id"]] = rec
        _write_json(out / "results" / f"{rec['run_id']}.json", rec)
        finished[0] += 1
        if bar is not None:
            bar.update(finished[0])
        if rec.get("error_kind") == "expect" and not abort:
            abort.append(rec)
            raise _AbortSweep()

    try:
        execute(payloads, on_result)
    except _AbortSweep:
        e = abort[0]["expect_error"]
        raise SweepFileError(sweep.path, f"expect.{e['metric']}",
                             f"runs on {sweep.backend}: [expect] {e['metric']}: {e['reason']}; known metrics: "
                             f"{', '.join(e['known'])}") from None
    finally:
        if bar is not None:
            bar.close()


def _plots(sweep: Sweep, table, out: Path, summary: dict, stream) -> list:
    """The plots, or none and the reason in ``summary["plot_error"]``: a plot never costs the table."""
    try:
        return make_plots(sweep, table, out)
    except Exception as e:  # noqa: BLE001 - a plot must never cost the table and the summary
        summary["plot_error"] = f"{type(e).__name__}: {e}"
        stream.write(f"sweep {sweep.name}: the plots failed ({summary['plot_error']}); the table is complete\n")
        return []


class _AbortSweep(Exception):
    pass
